"""dftc_ros.core must not import rclpy or any ROS message package, at import time or later.

Two checks: every module of the package is imported in a fresh interpreter with a meta path
finder that raises on any ROS module (so a transitive import is caught too), and the source of
every core module is scanned for import statements of ROS modules (so an import hidden inside
a function is caught before it ever runs).
"""

import ast
import json
from pathlib import Path
import subprocess
import sys

REPO_ROOT = Path(__file__).resolve().parents[1]
CORE = REPO_ROOT / 'dftc_ros' / 'core'

#: Top-level modules that are ROS client code or messages; plus every name ending in one of
#: ROS_SUFFIXES. (ament_index_python, a pure-Python file lookup with no rclpy or messages, is
#: allowed: core.scene uses it to find the installed config folder and falls back without it.)
ROS_MODULES = ('rclpy', 'rcl', 'rmw', 'rosidl', 'rosidl_runtime_py', 'rosidl_parser',
               'rosidl_pycommon', 'rpyutils', 'launch', 'launch_ros', 'builtin_interfaces',
               'rcl_interfaces', 'rosgraph_msgs', 'tf2_ros', 'message_filters', 'cv_bridge')
ROS_SUFFIXES = ('_msgs', '_srvs', '_interfaces', '_actions')

_CHILD = r"""
import importlib, importlib.abc, json, pkgutil, sys, traceback

BLOCKED = set(json.loads(sys.argv[1]))
SUFFIXES = tuple(json.loads(sys.argv[2]))
attempts = []

class BlockRos(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        top = name.split('.')[0]
        if top in BLOCKED or top.endswith(SUFFIXES):
            attempts.append(name)
            raise ImportError(f'dftc_ros.core must stay ROS-free: tried to import {name!r}')
        return None

sys.meta_path.insert(0, BlockRos())
failures = {}
import dftc_ros.core as core
names = ['dftc_ros.core'] + [info.name for info in pkgutil.walk_packages(
    core.__path__, prefix='dftc_ros.core.', onerror=lambda name: failures.setdefault(
        name, traceback.format_exc()))]
for name in names:
    try:
        importlib.import_module(name)
    except BaseException:
        failures[name] = traceback.format_exc()
print(json.dumps({'modules': names, 'failures': failures, 'attempts': attempts}))
"""


def _is_ros(name: str) -> bool:
    top = name.split('.')[0]
    return top in ROS_MODULES or top.endswith(ROS_SUFFIXES)


def test_every_core_module_imports_with_ros_blocked():
    completed = subprocess.run(
        [sys.executable, '-c', _CHILD, json.dumps(ROS_MODULES), json.dumps(ROS_SUFFIXES)],
        cwd=REPO_ROOT, capture_output=True, text=True, timeout=300)
    assert completed.returncode == 0, completed.stderr
    result = json.loads(completed.stdout.strip().splitlines()[-1])
    expected = {'dftc_ros.core.' + '.'.join(path.relative_to(CORE).with_suffix('').parts)
                for path in CORE.rglob('*.py') if path.name != '__init__.py'}
    assert expected <= set(result['modules']), 'walk_packages missed modules'
    assert result['attempts'] == [], f'ROS imports attempted: {result["attempts"]}'
    assert result['failures'] == {}, '\n'.join(
        f'{name}:\n{trace}' for name, trace in result['failures'].items())


def test_no_core_source_mentions_a_ros_import():
    offenders = []
    for path in sorted(CORE.rglob('*.py')):
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            offenders += [f'{path.relative_to(REPO_ROOT)}:{node.lineno}: {name}'
                          for name in names if _is_ros(name)]
    assert offenders == []


def test_the_blocker_catches_a_ros_import():
    """The child script must really refuse a ROS import (else the first test proves nothing)."""
    probe = _CHILD.replace('import dftc_ros.core as core',
                           'import std_msgs\nimport dftc_ros.core as core')
    completed = subprocess.run(
        [sys.executable, '-c', probe, json.dumps(ROS_MODULES), json.dumps(ROS_SUFFIXES)],
        cwd=REPO_ROOT, capture_output=True, text=True, timeout=300)
    assert completed.returncode != 0
    assert 'must stay ROS-free' in completed.stderr
