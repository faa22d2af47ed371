"""A monotonic clock readable inside numba kernels.

Lets a kernel time part of its own work (the step monitor measures its share this way)
without returning to Python. :func:`monotonic_seconds` calls libc's ``clock_gettime`` as an
external symbol, resolved by name when the kernel is loaded, so kernels that use it can be
cached on disk and need no clock argument (passing a ctypes function to a kernel cost ~3 us
of dispatch a call). :data:`CLOCK` and :func:`seconds` are the ctypes form of the same clock,
for callers that pass it explicitly.
"""

import ctypes
import ctypes.util

from numba import njit, types
import numpy as np

_CLOCK_MONOTONIC = 1
_libc = ctypes.CDLL(ctypes.util.find_library('c'))
#: libc clock_gettime(clock id, struct timespec *), to pass to kernels that call seconds().
CLOCK = _libc.clock_gettime
CLOCK.argtypes = [ctypes.c_int, ctypes.c_void_p]
CLOCK.restype = ctypes.c_int

#: libc clock_gettime bound by symbol name inside kernels (the pointer passed as an integer).
_clock_gettime = types.ExternalFunction('clock_gettime', types.int32(types.int32, types.intp))


@njit(cache=True, nogil=True)
def seconds(clock):
    """Return the monotonic clock, s (float64); ``clock`` is CLOCK."""
    buffer = np.zeros(2, dtype=np.int64)
    clock(_CLOCK_MONOTONIC, buffer.ctypes.data)
    return buffer[0] + 1e-9 * buffer[1]


@njit(cache=True, nogil=True)
def monotonic_seconds():
    """Return the monotonic clock (CLOCK_MONOTONIC), s (float64); ~40 ns a call."""
    buffer = np.zeros(2, dtype=np.int64)
    _clock_gettime(_CLOCK_MONOTONIC, buffer.ctypes.data)
    return buffer[0] + 1e-9 * buffer[1]
