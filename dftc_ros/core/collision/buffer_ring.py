"""Buffers handed to answers, taken back once nothing holds them any more.

An answer owns the arrays it hands out: a later query never writes into them. A query that
allocated every output afresh paid a numpy allocation for each (a dozen a query, 0.3-0.6 us
each on the 2-core machine) inside its deadline. A :class:`BufferRing` keeps the last few
sets of buffers it handed out and gives a set back out only when nothing but the ring holds
any of its arrays (a view of an array holds the array, so an answer's slices count): the
buffers of an answer the caller has dropped are reused, those of one it keeps never are.
"""

import sys
from typing import Callable, Hashable, List, Tuple

import numpy as np

# references to an array that only the ring holds, as unreferenced() counts them: the set's
# tuple, the loop's name and getrefcount's own argument
_RING_ONLY = 3


def unreferenced(arrays: Tuple[np.ndarray, ...]) -> bool:
    """Tell whether nothing but the tuple ``arrays`` holds any of its arrays."""
    for array in arrays:
        if sys.getrefcount(array) > _RING_ONLY:
            return False
    return True


class BufferRing:
    """Up to ``size`` sets of buffers made by ``make(key)``, reused when no longer held.

    make: returns a tuple of new arrays for ``key`` (e.g. the capacities they need);
    :meth:`take` returns a kept set made for the same key that nothing holds any more, else
    a new one (which replaces the oldest kept set; its holders keep theirs).
    """

    def __init__(self, make: Callable[[Hashable], Tuple[np.ndarray, ...]], size: int = 3):
        self._make = make
        self._size = int(size)
        self._sets: List[Tuple[Hashable, Tuple[np.ndarray, ...]]] = []
        self._oldest = 0
        #: sets made (the rest of the takes reused one)
        self.made = 0

    def take(self, key: Hashable) -> Tuple[np.ndarray, ...]:
        """Return a set of buffers for ``key`` that no answer holds (contents undefined)."""
        for kept_key, arrays in self._sets:
            if kept_key == key and unreferenced(arrays):
                return arrays
        arrays = self._make(key)
        self.made += 1
        if len(self._sets) < self._size:
            self._sets.append((key, arrays))
        else:
            self._sets[self._oldest] = (key, arrays)
            self._oldest = (self._oldest + 1) % self._size
        return arrays
