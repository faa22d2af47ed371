"""Ctrl-C and SIGTERM end every dftc_ros program quietly, with status 128 + signal number.

:class:`Interrupts` is a context manager for a program's ``main``: while it is active the
first SIGINT or SIGTERM raises :class:`KeyboardInterrupt` where the program is (rclpy chains
its own handler to this one, so a spinning node gets it too) and later ones are only recorded,
so the clean-up is not interrupted again. After it, :attr:`Interrupts.status` is 130 for
SIGINT, 143 for SIGTERM, or None when no signal came; the program returns that status and
prints one line instead of a traceback.

Two places where a raised :class:`KeyboardInterrupt` does harm are handled:

* While a node spins (:meth:`Interrupts.recording_only`), rclpy's own handler shuts the
  context down and the spin ends by itself; raising as well could land inside rclpy's
  executor (half-made tasks whose ``__del__`` then prints a traceback), so the signal is only
  recorded there.
* An interrupt that lands inside a ctypes callback (numba and llvmlite call back into Python
  while compiling) is swallowed by ctypes and reported as an "unraisable" exception. That
  report is silenced and the interrupt raised again at the next chance, so Ctrl-C during a
  start-up that compiles still stops it.
"""

import _thread
import contextlib
import signal
import sys
import threading
import time
from typing import List, Optional

SIGNALS = (signal.SIGINT, signal.SIGTERM)
#: How often an interrupt swallowed by a ctypes callback is raised again before giving up.
MAX_RERAISES = 1000
#: Seconds between the attempts to raise a swallowed interrupt again in the main thread.
RERAISE_AFTER_S = 0.001


class Interrupts:
    """Record SIGINT / SIGTERM while active; the first one raises KeyboardInterrupt."""

    def __init__(self):
        self.received: List[int] = []
        #: False while :meth:`recording_only` is active: signals are recorded, not raised.
        self.raising = True
        self._reraise = False
        self._in_hook = False
        self._previous = {}
        self._previous_hook = None

    def _handle(self, signum, frame):
        if self._reraise:  # the interrupt a ctypes callback swallowed, raised again
            if self._in_hook:
                return  # not from inside the hook: the re-raising thread tries again
            self._reraise = False
            if self.raising:
                raise KeyboardInterrupt
            return
        self.received.append(signum)
        if len(self.received) == 1 and self.raising:
            raise KeyboardInterrupt

    def _unraisable(self, unraisable) -> None:
        if not isinstance(unraisable.exc_value, KeyboardInterrupt) or not self.received:
            self._previous_hook(unraisable)
            return
        self._in_hook = True
        try:
            if self.raising and not self._reraise:
                self._reraise = True
                threading.Thread(target=self._raise_again, daemon=True).start()
        finally:
            self._in_hook = False

    def _raise_again(self) -> None:
        """Interrupt the main thread until the handler has raised (after ctypes returned)."""
        for _ in range(MAX_RERAISES):
            time.sleep(RERAISE_AFTER_S)
            if not self._reraise:
                return
            _thread.interrupt_main(self.received[0])
        self._reraise = False

    @property
    def status(self) -> Optional[int]:
        """Return 128 + the first signal's number, or None when none came."""
        return 128 + int(self.received[0]) if self.received else None

    @contextlib.contextmanager
    def recording_only(self):
        """Only record signals inside this block (rclpy's handler ends the spin itself)."""
        raising, self.raising = self.raising, False
        try:
            yield self
        finally:
            self.raising = raising

    def __enter__(self) -> 'Interrupts':
        """Install the handlers (main thread only; elsewhere nothing is installed)."""
        for signum in SIGNALS:
            try:
                self._previous[signum] = signal.signal(signum, self._handle)
            except ValueError:  # not the main thread: leave the handlers alone
                break
        if self._previous:
            self._previous_hook = sys.unraisablehook
            sys.unraisablehook = self._unraisable
        return self

    def __exit__(self, *exc) -> bool:
        """Restore the previous handlers; never swallow an exception."""
        for signum, previous in self._previous.items():
            signal.signal(signum, previous)
        self._previous.clear()
        if self._previous_hook is not None:
            sys.unraisablehook = self._previous_hook
            self._previous_hook = None
        return False
