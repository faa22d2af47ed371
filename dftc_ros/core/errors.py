"""Errors that name what is wrong: the file, the field, the value and what was expected."""

from typing import Optional


class DftcError(Exception):
    """Base class of every error dftc_ros raises on purpose."""


class MeshError(DftcError):
    """A mesh file or procedural shape cannot be used: names the source and the defect."""

    def __init__(self, source: str, defect: str, hint: Optional[str] = None):
        self.source = source
        self.defect = defect
        self.hint = hint
        message = f'{source}: {defect}'
        if hint:
            message += f' ({hint})'
        super().__init__(message)


class SceneError(DftcError):
    """A scene file is invalid: names the file, the field path, the value and the allowed range."""

    def __init__(self, path: str, field: str, problem: str, value=None, expected: str = ''):
        self.path = path
        self.field = field
        self.problem = problem
        self.value = value
        self.expected = expected
        message = f'{path}: {field}: {problem}'
        if value is not None:
            message += f' (got {value!r})'
        if expected:
            message += f'; expected {expected}'
        super().__init__(message)


class PreparationError(DftcError):
    """The coarse model or sphere tree of an object cannot be built: names object and stage."""

    def __init__(self, source: str, stage: str, defect: str):
        self.source = source
        self.stage = stage
        self.defect = defect
        super().__init__(f'{source}: {stage}: {defect}')


class ParameterRangeError(DftcError, ValueError):
    """A parameter object got a value outside its range: names the field and the range."""

    def __init__(self, field: str, value, expected: str):
        self.field = field
        self.value = value
        self.expected = expected
        super().__init__(f'{field} = {value!r}: expected {expected}')
