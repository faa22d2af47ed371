"""dftc_ros: time-critical collision detection for deformable objects.

Importing the package

* points numba's on-disk kernel cache at ``$DFTC_CACHE_DIR/numba/<source hash>`` unless
  ``NUMBA_CACHE_DIR`` is set (see :mod:`dftc_ros.core.cache_dir`), so ``cache=True`` kernels
  work from read-only install trees and never outlive the code they were compiled from;
* asks BLAS for one thread (``OPENBLAS_NUM_THREADS``, ``OMP_NUM_THREADS``, ``MKL_NUM_THREADS``
  default to 1 when unset and numpy is not loaded yet): our solves are small, and BLAS threads
  spinning against the physics and collision loops slowed a 375x375 Cholesky 400x on a
  two-core machine. Set the variables yourself to override.
"""

import os
import sys

if 'numpy' not in sys.modules:
    for _variable in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
        os.environ.setdefault(_variable, '1')

from dftc_ros.core.cache_dir import configure_numba_cache  # noqa: E402

__version__ = '0.1.0'

configure_numba_cache()
