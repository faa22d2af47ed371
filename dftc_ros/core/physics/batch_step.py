"""Step the deformable bodies of a scene at the same time, one thread per body.

Within one physics cycle the bodies are independent (their contact forces are constant over
the step), and step_state.step_explicit_state releases the GIL, so :func:`step_bodies` runs the
bodies' kernels concurrently: the calling thread and persistent worker threads take whole
bodies, no shared writes. Bodies are claimed, not assigned (:class:`_Claims`): the calling
thread steps bodies from the first on, each worker from the last back, and every thread
takes the next body nobody has claimed. So the work balances itself (a scene of many
bodies no longer leaves the calling thread idle after its one body), and a worker that has
not started yet (other processes hold the cores) costs nothing: the calling thread steps its
bodies too and waits only for bodies a worker is actually stepping, so the step is never
much slower than the serial one. A worker that starts after the step is over finds every
body claimed and returns at once.
(A numba ``prange`` over the bodies does not compile: parfors take no tuples of arrays.)
It pays when the bodies are large enough for the hand-over to a thread (tens of us) to vanish
against their steps and the machine has a core to spare: the scene's explicit deformable
bodies must hold at least PARALLEL_MIN_TETS tets together (bunny_dragon: 2625; the small
default scenes stay serial, leaving the second core to the collision node and the ROS
threads), there must be at least two of them and two threads allowed: ``DFTC_FEM_THREADS`` (read at
import; default the number of cores, 1 keeps every step serial, e.g. when the collision node
runs free on the other core). Measured with ``dftc report realtime`` on a 2-core machine,
bunny_dragon rk4 core_rtf: idle (load 0.3) 0.82 / 0.90 with it against 0.78 / 0.73 serial;
with other processes holding both cores (load ~3.5) 0.43 / 0.49 against 0.44 / 0.63. The
default scene's cycle was 1.12-1.25x slower with it, hence the tet threshold (the small
scenes stay serial and are unaffected).
Each body's report is the one DeformableBody.step would give (same kernel, same rules);
bodies that need the fallback continue in Python afterwards, one by one.
"""

from concurrent.futures import ThreadPoolExecutor
import os
import threading
import time
from typing import Dict, List, Optional, Sequence

from dftc_ros.core.errors import DftcError
from dftc_ros.core.physics.step_state import step_explicit_state
import numpy as np

#: Fewest tets, summed over the explicit deformable bodies, for the concurrent step.
PARALLEL_MIN_TETS = 2000


def _fem_threads(raw: str) -> int:
    try:
        wanted = int(raw or 0)
    except ValueError:
        raise DftcError(f'environment variable DFTC_FEM_THREADS={raw!r} is not a whole '
                        'number (expected 1 for serial steps, 2 or more for concurrent ones, '
                        'or unset for the number of cores)') from None
    return max(1, wanted or (os.cpu_count() or 1))


#: Threads the concurrent step may use (DFTC_FEM_THREADS, default the cores; 1: serial).
FEM_THREADS = _fem_threads(os.environ.get('DFTC_FEM_THREADS', ''))

_POOL = None
_POOL_LOCK = threading.Lock()


def _pool() -> ThreadPoolExecutor:
    global _POOL
    with _POOL_LOCK:
        if _POOL is None:
            _POOL = ThreadPoolExecutor(max_workers=max(1, FEM_THREADS - 1),
                                       thread_name_prefix='dftc-fem')
        return _POOL


class _Claims:
    """The bodies of one concurrent step, each stepped by the first thread that claims it.

    jobs: per body (its step_state.ExplicitState, external); ``results``: what
    step_explicit_state returned for each. ``claimed`` locks are taken once, without
    blocking, by the thread that steps the body; ``running`` locks are held from the start
    until that body's kernel returned.
    """

    def __init__(self, jobs, dt):
        self.jobs = jobs
        self.dt = dt
        self.claimed = [threading.Lock() for _ in jobs]
        self.running = [threading.Lock() for _ in jobs]
        for lock in self.running:
            lock.acquire()
        self.errors = [None] * len(jobs)
        self.results = [None] * len(jobs)

    def run(self, order):
        """Step every body of ``order`` (indices) that no other thread claimed first."""
        for k in order:
            if not self.claimed[k].acquire(blocking=False):
                continue
            try:
                state, external = self.jobs[k]
                self.results[k] = step_explicit_state(state, external, self.dt)
            except BaseException as error:  # re-raised by the calling thread
                self.errors[k] = error
            finally:
                self.running[k].release()

    def wait(self) -> None:
        """Wait until every body was stepped; then re-raise the first error of a kernel."""
        for lock in self.running:
            lock.acquire()
        for error in self.errors:
            if error is not None:
                raise error


def concurrent_bodies(bodies: Sequence, min_tets: Optional[int] = None) -> List[int]:
    """Return the indices of the bodies step_bodies would step together ([]: none).

    The explicit DeformableBody instances, when there are two or more, FEM_THREADS allows
    two threads and they hold at least ``min_tets`` (default PARALLEL_MIN_TETS) tets. It
    depends only on the bodies and the settings, so a world asks once (core.world).
    """
    from dftc_ros.core.physics.deformable import DeformableBody

    chosen = [i for i, body in enumerate(bodies)
              if isinstance(body, DeformableBody) and body.explicit]
    if len(chosen) < 2 or FEM_THREADS < 2:
        return []
    if sum(bodies[i].geometry.tets.shape[0] for i in chosen) < (
            PARALLEL_MIN_TETS if min_tets is None else min_tets):
        return []
    return chosen


def step_bodies(bodies: Sequence, forces: Optional[Sequence[Optional[np.ndarray]]], dt: float,
                min_tets: Optional[int] = None,
                chosen: Optional[Sequence[int]] = None) -> Dict[int, object]:
    """Step the explicit deformable bodies among ``bodies`` together; return {index: report}.

    bodies: a scene's bodies (anything; only DeformableBody instances with an explicit
    integrator take part). forces: per body an (M, 3) float64 array of N or None (as for
    DeformableBody.step). Returns {} (nothing stepped) when the parallel step does not
    apply (see the module docstring); the caller then steps every body itself.
    min_tets: default PARALLEL_MIN_TETS. chosen: concurrent_bodies(bodies, min_tets) when
    the caller has it already.
    """
    dt = float(dt)
    if chosen is None:
        chosen = concurrent_bodies(bodies, min_tets)
    if not chosen or not (0.0 < dt < np.inf):
        return {}
    began = time.perf_counter()
    jobs = []
    for i in chosen:
        body = bodies[i]
        jobs.append((body.prepare_step(),
                     body.batch_external(None if forces is None else forces[i])))
    claims = _Claims(jobs, dt)
    share = (time.perf_counter() - began) / len(chosen)  # the Python before the kernels
    pool = _pool()
    backwards = range(len(chosen) - 1, -1, -1)
    for _ in range(min(FEM_THREADS - 1, len(chosen) - 1)):
        pool.submit(claims.run, backwards)
    claims.run(range(len(chosen)))
    claims.wait()
    reports = {}
    for k, i in enumerate(chosen):
        has_external = forces is not None and forces[i] is not None
        reports[i] = bodies[i].finish_batched_step(share, dt, jobs[k][1], has_external,
                                                   claims.results[k])
    return reports
