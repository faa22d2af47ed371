"""Ctrl-C and SIGTERM end every dftc_ros program quietly, with status 128 + signal number.

:class:`Interrupts` is a context manager for a program's ``main``: while it is active the
first SIGINT or SIGTERM raises :class:`KeyboardInterrupt` where the program is (rclpy chains
its own handler to this one, so a spinning node gets it too) and later ones are only recorded,
so the clean-up is not interrupted again. After it, :attr:`Interrupts.status` is 130 for
SIGINT, 143 for SIGTERM, or None when no signal came; the program returns that status and
prints one line instead of a traceback.
"""

import signal
from typing import List, Optional

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupts:
    """Record SIGINT / SIGTERM while active; the first one raises KeyboardInterrupt."""

    def __init__(self):
        self.received: List[int] = []
        self._previous = {}

    def _handle(self, signum, frame):
        self.received.append(signum)
        if len(self.received) == 1:
            raise KeyboardInterrupt

    @property
    def status(self) -> Optional[int]:
        """Return 128 + the first signal's number, or None when none came."""
        return 128 + int(self.received[0]) if self.received else None

    def __enter__(self) -> 'Interrupts':
        """Install the handlers (main thread only; elsewhere nothing is installed)."""
        for signum in SIGNALS:
            try:
                self._previous[signum] = signal.signal(signum, self._handle)
            except ValueError:  # not the main thread: leave the handlers alone
                break
        return self

    def __exit__(self, *exc) -> bool:
        """Restore the previous handlers; never swallow an exception."""
        for signum, previous in self._previous.items():
            signal.signal(signum, previous)
        self._previous.clear()
        return False
