"""dftc_ros: time-critical collision detection for deformable objects.

Importing the package points numba's on-disk kernel cache at a user-writable directory
(``$DFTC_CACHE_DIR/numba``, see :mod:`dftc_ros.core.cache_dir`) unless ``NUMBA_CACHE_DIR`` is
already set, so ``cache=True`` kernels work from read-only install trees too.
"""

from dftc_ros.core.cache_dir import configure_numba_cache

__version__ = '0.1.0'

configure_numba_cache()
