"""A time reserve learned from recent samples that one preempted sample cannot inflate.

The deadline of a query has to leave room for the work after the traversal (packaging the
lists, the penalty response). That room is learned from what that work took lately, as a
*high quantile over a window* of samples, capped: a single sample taken while the process
lost the CPU (milliseconds instead of microseconds) moves neither the median nor the p90 of
the last 32, so it cannot starve the following traversals; only a lasting slow-down moves the
estimate, and never past the cap.
"""

from typing import List, Optional, Tuple

from dftc_ros.core.errors import DftcError


def outliers_tolerated(count: int) -> int:
    """Return how many of ``count`` samples may be outliers the quantile never picks.

    Two (preempted samples come in bursts: a loaded machine stalled two of three responses
    in a row), one in 16 beyond 32 samples; but always at least one sample (the smallest)
    is taken.
    """
    return max(2, count // 16)


class RobustReserve:
    """Quantile over the last ``window`` samples (seconds per unit of work), capped.

    initial: value before any sample; cap: largest value ever returned; quantile in (0, 1];
    window: samples kept (>= 1); factor >= 1: the quantile is multiplied by it (a margin for
    work whose overrun makes the deadline late: with the p90 alone one run in ten overruns).
    ``value`` is recomputed every ``refresh`` samples, when it is next read: :meth:`add` only
    stores the sample (a query adds its samples after its answer is ready, where every
    microsecond counts against its deadline; the next query reads the values before its
    traversal, whose timer sees that time).
    """

    def __init__(self, initial: float, cap: float, quantile: float = 0.9, window: int = 32,
                 refresh: int = 4, factor: float = 1.0):
        if not (0.0 <= initial <= cap) or not 0.0 < quantile <= 1.0 or window < 1 \
                or refresh < 1 or not factor >= 1.0:
            raise DftcError(f'RobustReserve: need 0 <= initial <= cap, 0 < quantile <= 1, '
                            f'window, refresh >= 1, factor >= 1; got {initial!r}, {cap!r}, '
                            f'{quantile!r}, {window!r}, {refresh!r}, {factor!r}')
        self.initial = float(initial)
        self.cap = float(cap)
        self.quantile = float(quantile)
        self.window = int(window)
        self.refresh = int(refresh)
        self.factor = float(factor)
        self._value = self.initial
        self._stale: Optional[Tuple[float, ...]] = None   # samples of a refresh due
        self._samples: List[float] = []
        self._next = 0
        self._since = 0

    @property
    def value(self) -> float:
        """Seconds per unit of work: the factor times the quantile, at most the cap.

        The quantile leaves out the :func:`outliers_tolerated` largest samples: the p90 of a
        window of ten or fewer is its largest sample, so before, the first few samples of a
        rare kind of work (PAIRLIST leaves, taken only in contact) let one preempted sample
        set the value; at the cap it stopped every later traversal before its first test,
        none of them gave a sample again, and the contact was lost for good.
        """
        if self._stale is not None:
            ordered = sorted(self._stale)
            self._stale = None
            count = len(ordered)
            index = min(int(self.quantile * count), count - 1 - outliers_tolerated(count))
            self._value = min(ordered[max(0, index)] * self.factor, self.cap)
        return self._value

    @value.setter
    def value(self, seconds: float) -> None:
        """Override the value until the next refresh (tests, a caller's own estimate)."""
        self._value = float(seconds)
        self._stale = None

    def add(self, sample: float) -> None:
        """Record one sample (negative or non-finite samples are ignored)."""
        if not sample >= 0.0 or sample == float('inf'):
            return
        if len(self._samples) < self.window:
            self._samples.append(float(sample))
        else:
            self._samples[self._next] = float(sample)
            self._next = (self._next + 1) % self.window
        self._since += 1
        if self._since >= self.refresh or len(self._samples) <= self.refresh:
            self._since = 0
            self._stale = tuple(self._samples)   # the window the value is taken over

    def reset(self) -> None:
        """Forget every sample (back to ``initial``)."""
        self._samples.clear()
        self._next = 0
        self._since = 0
        self._value = self.initial
        self._stale = None

    @property
    def samples(self) -> int:
        return len(self._samples)


class MissRateMargin:
    """A share of the deadline held back so that at most ``target`` of the queries end late.

    The reserves above learn what the work after the traversal costs; what they cannot learn
    is the platform's tail: a thread stalled or preempted near the end of a query (a VM's
    steal, an interrupt) makes it late by more than any p90 of the work. This margin follows
    the late queries themselves, as a stochastic estimate of the quantile that gives the
    target miss rate: after a late query it grows by ``step * (1 - target)`` of the deadline,
    after one on time it shrinks by ``step * target``. Where misses are rarer than ``target``
    it settles at 0 (no cost on a quiet machine); where they are more frequent it grows until
    they are not, never past ``cap`` of the deadline (the traversal keeps the rest). One late
    query moves it by ``step`` of the deadline at most, which ``(1 - target) / target`` queries
    on time take back. As a share of the deadline it carries over when the deadline changes.
    """

    def __init__(self, target: float = 0.01, step: float = 0.05, cap: float = 0.25):
        if not (0.0 < target < 1.0 and 0.0 < step <= 1.0 and 0.0 <= cap < 1.0):
            raise DftcError(f'MissRateMargin: need 0 < target < 1, 0 < step <= 1, '
                            f'0 <= cap < 1; got {target!r}, {step!r}, {cap!r}')
        self.target = float(target)
        self.step = float(step)
        self.cap = float(cap)
        self.share = 0.0       # of the deadline, in [0, cap]
        self.peak = 0.0        # the largest share since the last reset (statistics)
        self.late = 0          # queries recorded late (statistics)
        self.recorded = 0      # queries recorded

    def seconds(self, deadline: float) -> float:
        """Return the seconds of ``deadline`` to hold back from the traversal."""
        return self.share * deadline

    def record(self, late: bool) -> None:
        """Note whether the last query with a deadline ended after it."""
        self.recorded += 1
        if late:
            self.late += 1
            self.share = min(self.cap, self.share + self.step * (1.0 - self.target))
            self.peak = max(self.peak, self.share)
        else:
            self.share = max(0.0, self.share - self.step * self.target)

    def reset(self) -> None:
        """Forget the learned share (back to 0) and the statistics."""
        self.share = 0.0
        self.peak = 0.0
        self.late = 0
        self.recorded = 0
