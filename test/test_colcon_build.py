"""Build the package with colcon in a temporary workspace and run it from the install space.

What ROS users do: ``colcon build`` a workspace holding ``src/dftc_ros``, source
``install/setup.bash`` and run an executable. ``ros2 run`` does not exist on these machines,
so the executables are run by their installed path. The workspace's Python path must be the
one that finds the package: the source tree is not on it and the command runs elsewhere.
"""

import os
from pathlib import Path
import shutil
import subprocess
import sys

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
PACKAGE = 'dftc_ros'
#: Console scripts setup.py declares; all must be installed under lib/dftc_ros.
EXECUTABLES = ('physics_node', 'collision_node', 'simulation', 'dftc')
#: What a colcon workspace needs of the package (tests and caches are left out).
PACKAGE_ITEMS = ('package.xml', 'setup.py', 'setup.cfg', 'resource', 'dftc_ros', 'config',
                 'README.md', 'LICENSE')


def _colcon() -> str:
    beside = Path(sys.executable).parent / 'colcon'
    if beside.is_file():
        return str(beside)
    found = shutil.which('colcon')
    if found is None:
        pytest.skip('colcon is not installed (pip install colcon-common-extensions colcon-ros)')
    return found


def _clean_environment(tmp_path: Path) -> dict:
    """Return an environment without the source tree on PYTHONPATH and private caches."""
    env = dict(os.environ)
    source = str(REPO_ROOT)
    kept = [entry for entry in env.get('PYTHONPATH', '').split(os.pathsep)
            if entry and Path(entry).resolve() != REPO_ROOT]
    if kept:
        env['PYTHONPATH'] = os.pathsep.join(kept)
    else:
        env.pop('PYTHONPATH', None)
    assert source not in env.get('PYTHONPATH', '')
    env['COLCON_HOME'] = str(tmp_path / 'colcon_home')  # ignore the user's colcon defaults
    env['DFTC_CACHE_DIR'] = str(tmp_path / 'cache')
    env['PYTHONDONTWRITEBYTECODE'] = '1'
    # colcon writes bash scripts that call python3: make it the same interpreter.
    env['PATH'] = str(Path(sys.executable).parent) + os.pathsep + env.get('PATH', '')
    return env


@pytest.fixture(scope='module')
def workspace(tmp_path_factory):
    """Copy the package into ``src/dftc_ros`` of a new workspace and colcon-build it."""
    colcon = _colcon()
    root = tmp_path_factory.mktemp('colcon_ws')
    source = root / 'src' / PACKAGE
    source.mkdir(parents=True)
    ignore = shutil.ignore_patterns('__pycache__', '*.pyc', '*.egg-info', 'build', 'install',
                                    'log', '.*')
    for item in PACKAGE_ITEMS:
        path = REPO_ROOT / item
        if path.is_dir():
            shutil.copytree(path, source / item, ignore=ignore)
        elif path.is_file():
            shutil.copy2(path, source / item)
    env = _clean_environment(root)
    completed = subprocess.run(
        [colcon, 'build', '--base-paths', 'src', '--event-handlers', 'console_cohesion+'],
        cwd=root, env=env, capture_output=True, text=True, timeout=600)
    assert completed.returncode == 0, (
        f'colcon build failed:\n{completed.stdout}\n{completed.stderr}')
    return root, env


def test_executables_and_ament_index_marker_are_installed(workspace):
    root, _ = workspace
    install = root / 'install' / PACKAGE
    for name in EXECUTABLES:
        script = install / 'lib' / PACKAGE / name
        assert script.is_file(), f'{script} missing'
        assert os.access(script, os.X_OK), f'{script} is not executable'
    marker = install / 'share' / 'ament_index' / 'resource_index' / 'packages' / PACKAGE
    assert marker.is_file()
    assert (install / 'share' / PACKAGE / 'package.xml').is_file()
    for scene in sorted((REPO_ROOT / 'config').glob('*.yaml')):
        assert (install / 'share' / PACKAGE / 'config' / scene.name).is_file(), scene.name
    assert (root / 'install' / 'setup.bash').is_file()


def test_sourced_workspace_finds_the_installed_package(workspace, tmp_path):
    root, env = workspace
    script = f"""
        set -e
        source "{root}/install/setup.bash"
        "{sys.executable}" -c "import dftc_ros; print(dftc_ros.__file__)"
    """
    completed = subprocess.run(['bash', '-c', script], cwd=tmp_path, env=env,
                               capture_output=True, text=True, timeout=120)
    assert completed.returncode == 0, completed.stderr
    location = Path(completed.stdout.strip().splitlines()[-1]).resolve()
    assert (root / 'install').resolve() in location.parents
    assert REPO_ROOT not in location.parents


def test_installed_dftc_runs_after_sourcing(workspace, tmp_path):
    root, env = workspace
    executable = root / 'install' / PACKAGE / 'lib' / PACKAGE / 'dftc'
    script = f"""
        set -e
        source "{root}/install/setup.bash"
        "{executable}" --help
    """
    completed = subprocess.run(['bash', '-c', script], cwd=tmp_path, env=env,
                               capture_output=True, text=True, timeout=300)
    assert completed.returncode == 0, (
        f'installed dftc --help failed:\n{completed.stdout}\n{completed.stderr}')
    assert 'usage: dftc' in completed.stdout
    for command in ('prepare', 'report', 'bench'):
        assert command in completed.stdout
