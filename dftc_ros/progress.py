"""Progress on stderr for long commands: a bar on a terminal, plain percentage lines elsewhere.

:class:`Progress` is called as ``progress(fraction, text)``. On a terminal the bar is redrawn
in place at most five times a second; otherwise (a log file, CI) one line is written per
``step`` of progress (default 10 %) and whenever the stage text changes after the stage has
run for ``quiet_s`` seconds, so a log shows every stage that took long and nothing else.
"""

import sys
import time


class Progress:
    """A progress reporter: ``progress(fraction in [0, 1], text)``; ``done(text)`` at the end."""

    def __init__(self, label: str, stream=None, step: float = 0.1, quiet_s: float = 2.0,
                 enabled: bool = True):
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.interactive = bool(getattr(self.stream, 'isatty', lambda: False)())
        self.step = step
        self.quiet_s = quiet_s
        self.enabled = enabled
        self.started = time.perf_counter()
        self._drawn = 0.0
        self._last_step = -1
        self._stage = None
        self._stage_start = self.started
        self.stages = []   # (text, seconds) of every stage, in order

    def _close_stage(self, now: float) -> None:
        if self._stage is not None:
            self.stages.append((self._stage, now - self._stage_start))

    def __call__(self, fraction: float, text: str) -> None:
        now = time.perf_counter()
        fraction = min(max(float(fraction), 0.0), 1.0)
        new_stage = text != self._stage
        if new_stage:
            long_stage = self._stage is not None and now - self._stage_start >= self.quiet_s
            self._close_stage(now)
            self._stage, self._stage_start = text, now
        else:
            long_stage = False
        if not self.enabled:
            return
        if self.interactive:
            if not new_stage and now - self._drawn < 0.2:
                return
            self._drawn = now
            width = 30
            filled = int(round(width * fraction))
            self.stream.write(f'\r{self.label} [{"#" * filled}{"." * (width - filled)}] '
                              f'{100 * fraction:5.1f}% {text[:60]:<60}')
            self.stream.flush()
            return
        tick = int(fraction / self.step)
        if tick != self._last_step or long_stage:
            self._last_step = tick
            self.stream.write(f'{self.label}: {100 * fraction:5.1f}% {text} '
                              f'({now - self.started:.1f} s)\n')
            self.stream.flush()

    def done(self, text: str = 'done') -> float:
        """Finish the bar; return the seconds since the start."""
        now = time.perf_counter()
        self._close_stage(now)
        self._stage = None
        total = now - self.started
        if self.enabled:
            end = '\r' if self.interactive else ''
            self.stream.write(f'{end}{self.label}: {text} in {total:.1f} s'
                              + (' ' * 70 if self.interactive else '') + '\n')
            self.stream.flush()
        return total
