"""Where dftc_ros keeps prepared objects and compiled kernels."""

import os
from pathlib import Path
import sys


def default_cache_dir() -> Path:
    """Return the cache root: ``$DFTC_CACHE_DIR``, else ``$XDG_CACHE_HOME/dftc_ros``.

    Falls back to ``~/.cache/dftc_ros``. The directory is not created here.
    """
    explicit = os.environ.get('DFTC_CACHE_DIR')
    if explicit:
        return Path(explicit).expanduser()
    xdg = os.environ.get('XDG_CACHE_HOME')
    base = Path(xdg).expanduser() if xdg else Path.home() / '.cache'
    return base / 'dftc_ros'


def configure_numba_cache() -> None:
    """Send numba's ``cache=True`` files to ``<cache root>/numba`` unless the user chose."""
    if os.environ.get('NUMBA_CACHE_DIR'):
        return
    target = default_cache_dir() / 'numba'
    try:
        target.mkdir(parents=True, exist_ok=True)
    except OSError:
        return  # numba falls back to __pycache__ next to the sources
    os.environ['NUMBA_CACHE_DIR'] = str(target)
    if 'numba' in sys.modules:  # numba read its configuration already: make it read again
        from numba.core import config
        config.reload_config()
