"""The error every message parser and builder raises: it names topic, field, value, expectation."""

from typing import Any

from dftc_ros.core.errors import DftcError


class MessageError(DftcError):
    """A message cannot be used (or built): names topic, field, value and what was expected."""

    def __init__(self, topic: str, field: str, problem: str, value: Any = None,
                 expected: str = ''):
        self.topic = topic
        self.field = field
        self.problem = problem
        self.value = value
        self.expected = expected
        message = f'{topic or "<message>"}: {field}: {problem}'
        if value is not None:
            message += f' (got {value!r})'
        if expected:
            message += f'; expected {expected}'
        super().__init__(message)
