"""A monotonic clock readable inside numba kernels (libc clock_gettime through ctypes).

Lets a kernel time part of its own work (the step monitor measures its share this way)
without returning to Python; about 40 ns a call. The ctypes function is passed to the
kernel as an argument (``CLOCK``), so the kernel's address-free code can be cached on disk.
"""

import ctypes
import ctypes.util

from numba import njit
import numpy as np

_CLOCK_MONOTONIC = 1
_libc = ctypes.CDLL(ctypes.util.find_library('c'))
#: libc clock_gettime(clock id, struct timespec *), to pass to kernels that call seconds().
CLOCK = _libc.clock_gettime
CLOCK.argtypes = [ctypes.c_int, ctypes.c_void_p]
CLOCK.restype = ctypes.c_int


@njit(cache=True, nogil=True)
def seconds(clock):
    """Return the monotonic clock, s (float64); ``clock`` is CLOCK."""
    buffer = np.zeros(2, dtype=np.int64)
    clock(_CLOCK_MONOTONIC, buffer.ctypes.data)
    return buffer[0] + 1e-9 * buffer[1]
