"""Timing helper shared by the benchmarks and the reports that time kernels."""

import time

import numpy as np


def median_time(function, repeats: int, inner: int = 1) -> float:
    """Return the median wall time (s) of ``inner`` calls of ``function`` over ``repeats``.

    One untimed call first (numba compilation, caches).
    """
    function()
    times = []
    for _ in range(repeats):
        began = time.perf_counter()
        for _ in range(inner):
            function()
        times.append((time.perf_counter() - began) / inner)
    return float(np.median(times))
