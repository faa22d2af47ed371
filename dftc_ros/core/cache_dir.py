"""Where dftc_ros keeps prepared objects and compiled kernels."""

import hashlib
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


def source_fingerprint() -> str:
    """Return a short hash of every dftc_ros source file and of the numba version.

    numba's ``cache=True`` only checks the file that defines a kernel, not the files of the
    kernels it calls: after an edit (or a package upgrade) a cached caller would keep the old
    callee. Keying the kernel cache folder on all sources makes every change start afresh.
    """
    package = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256()
    try:
        from importlib.metadata import version
        digest.update(version('numba').encode())
    except Exception:  # numba not installed as a distribution: the sources still key it
        digest.update(b'numba-unknown')
    for path in sorted(package.rglob('*.py')):
        digest.update(str(path.relative_to(package)).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def configure_numba_cache() -> None:
    """Send numba's ``cache=True`` files to ``<cache root>/numba/<source fingerprint>``.

    Nothing changes when the user set ``NUMBA_CACHE_DIR`` already.
    """
    if os.environ.get('NUMBA_CACHE_DIR'):
        return
    target = default_cache_dir() / 'numba' / source_fingerprint()
    try:
        target.mkdir(parents=True, exist_ok=True)
    except OSError:
        return  # numba falls back to __pycache__ next to the sources
    os.environ['NUMBA_CACHE_DIR'] = str(target)
    if 'numba' in sys.modules:  # numba read its configuration already: make it read again
        from numba.core import config
        config.reload_config()
