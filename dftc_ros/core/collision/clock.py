"""Clocks readable inside numba kernels, so a kernel can honour its own deadline.

:func:`clock_seconds` calls libc's ``clock_gettime`` from nopython code (an LLVM call to the
``clock_gettime`` symbol, so kernels that use it stay cacheable). Two clocks:

- ``CLOCK_MONOTONIC`` (the clock of ``time.perf_counter`` and ``time.monotonic`` on Linux):
  wall time, tens of nanoseconds a read;
- ``CLOCK_THREAD_CPUTIME_ID`` (the clock of ``time.thread_time``): CPU time of the calling
  thread, so preemption by other processes does not count. Reading it is a system call
  (microseconds on a virtual machine), so :func:`time_left` reads it only when the cheap
  wall clock says the CPU deadline may be near: a thread's CPU time never advances faster
  than the wall clock, so ``cpu at the last read + wall time since`` bounds it from above.

:func:`kernel_clock` maps a Python clock callable to the kernel clock that reads the same
time base (or -1 for any other callable, e.g. an injected test clock: those keep the chunked
Python driver of :class:`~dftc_ros.core.collision.traversal.Traverser`).
"""

import time

from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic
import numpy as np

CLOCK_MONOTONIC = 1
CLOCK_THREAD_CPUTIME_ID = 3
NO_KERNEL_CLOCK = -1

# Slots of the float64 ``timer`` array handed to the timed kernels.
TIMER_CLOCK = 0       # kernel clock id (as a float), or -1: no clock, never stop on time
TIMER_END = 1         # absolute deadline on that clock, seconds
TIMER_WALL_BASE = 2   # CPU clock only: wall reading of the last CPU read
TIMER_CPU_BASE = 3    # CPU clock only: the last CPU read
TIMER_READ_COST = 4   # CPU clock only: seconds one CPU read costs (learned)
TIMER_READS = 5       # clock reads made (statistics)
TIMER_SPHERE_COST = 6  # seconds the lazy sphere update takes per sphere (set by the caller)
TIMER_ROW_COST = 7    # seconds of work after the response's stop per row it took (spreading
#                       the row's force; set by the caller, 0: none counted)
TIMER_MOVE_SECONDS = 8  # seconds the timed lazy sphere moves took (kernels add to it)
TIMER_MOVED = 9       # spheres those moves computed (kernels add to it)
TIMER_LENGTH = 10


@intrinsic
def _clock_nanoseconds(typingctx, clock_id):
    """Return clock_gettime(clock_id) in integer nanoseconds (0 when the call fails)."""
    signature = types.int64(types.int32)

    def codegen(context, builder, sig, args):
        i32 = ir.IntType(32)
        i64 = ir.IntType(64)
        timespec = ir.LiteralStructType([i64, i64])
        function = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(i32, [i32, timespec.as_pointer()]),
            'clock_gettime')
        slot = cgutils.alloca_once(builder, timespec)
        builder.store(ir.Constant(timespec, [0, 0]), slot)
        builder.call(function, [args[0], slot])
        zero = ir.Constant(i32, 0)
        seconds = builder.load(builder.gep(slot, [zero, zero]))
        nanoseconds = builder.load(builder.gep(slot, [zero, ir.Constant(i32, 1)]))
        return builder.add(builder.mul(seconds, ir.Constant(i64, 1000000000)), nanoseconds)

    return signature, codegen


@njit(cache=True, nogil=True)
def clock_seconds(clock_id):
    """Read kernel clock ``clock_id`` (CLOCK_MONOTONIC or CLOCK_THREAD_CPUTIME_ID), seconds."""
    return _clock_nanoseconds(np.int32(clock_id)) * 1e-9


@njit(cache=True, nogil=True)
def time_left(timer, needed):
    """Return seconds left before ``timer[TIMER_END]`` on the timer's clock (inf: no clock).

    needed: seconds the caller wants left. For the CPU clock the returned value is a lower
    bound of what is left, exact after a real CPU read; a real read happens only when the
    bound falls below ``needed`` plus twice the cost of a read.
    """
    clock_id = int(timer[0])
    if clock_id < 0:
        return np.inf
    if clock_id != CLOCK_THREAD_CPUTIME_ID:
        timer[5] += 1.0
        return timer[1] - clock_seconds(clock_id)
    wall = clock_seconds(CLOCK_MONOTONIC)
    timer[5] += 1.0
    bound = timer[1] - (timer[3] + (wall - timer[2]))
    if bound > needed + 2.0 * timer[4]:
        return bound
    cpu = clock_seconds(CLOCK_THREAD_CPUTIME_ID)
    timer[2] = clock_seconds(CLOCK_MONOTONIC)
    timer[3] = cpu
    timer[5] += 2.0
    return timer[1] - cpu


@njit(cache=True, nogil=True, inline='always')
def add_move(timer, started, spheres):
    """Count a lazy sphere move that began at CLOCK_MONOTONIC ``started`` (seconds)."""
    timer[TIMER_MOVE_SECONDS] += clock_seconds(CLOCK_MONOTONIC) - started
    timer[TIMER_MOVED] += spheres


@njit(cache=True, nogil=True)
def start_timer(timer, clock_id, end, read_cost):
    """Fill ``timer`` for a deadline ``end`` (absolute seconds on ``clock_id``)."""
    timer[0] = clock_id
    timer[1] = end
    timer[4] = read_cost
    timer[5] = 0.0
    if clock_id == CLOCK_THREAD_CPUTIME_ID:
        timer[3] = clock_seconds(CLOCK_THREAD_CPUTIME_ID)
        timer[2] = clock_seconds(CLOCK_MONOTONIC)
    else:
        timer[2] = 0.0
        timer[3] = 0.0


def _same_clock(callable_, name: str, clock_name: str) -> bool:
    try:
        info = time.get_clock_info(name)
    except ValueError:
        return False
    return callable_ is getattr(time, name) and clock_name in info.implementation


_KNOWN = {}


def kernel_clock(clock) -> int:
    """Return the kernel clock id reading the same time as Python clock ``clock``, or -1.

    None means ``time.perf_counter``.
    """
    known = _KNOWN.get(clock)
    if known is not None:
        return known
    found = _kernel_clock(clock)
    if clock is None or clock in (time.perf_counter, time.monotonic, time.thread_time):
        _KNOWN[clock] = found
    return found


def _kernel_clock(clock) -> int:
    if clock is None:
        clock = time.perf_counter
    for name in ('perf_counter', 'monotonic'):
        if _same_clock(clock, name, 'CLOCK_MONOTONIC'):
            return CLOCK_MONOTONIC
    if _same_clock(clock, 'thread_time', 'CLOCK_THREAD_CPUTIME_ID'):
        return CLOCK_THREAD_CPUTIME_ID
    return NO_KERNEL_CLOCK


@njit(cache=True, nogil=True)
def _read_cost(clock_id, repeats):
    start = clock_seconds(CLOCK_MONOTONIC)
    for _ in range(repeats):
        clock_seconds(clock_id)
    return (clock_seconds(CLOCK_MONOTONIC) - start) / repeats


def measure_read_cost(clock_id: int, repeats: int = 50) -> float:
    """Seconds one read of kernel clock ``clock_id`` costs here (median of 5 runs)."""
    return float(np.median([_read_cost(clock_id, repeats) for _ in range(5)]))


def new_timer() -> np.ndarray:
    """Return a float64 timer array with no clock (kernels never stop on time)."""
    timer = np.zeros(TIMER_LENGTH)
    timer[TIMER_CLOCK] = NO_KERNEL_CLOCK
    return timer
