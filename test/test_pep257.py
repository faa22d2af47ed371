"""ament_pep257 (docstring conventions) over the whole package.

The checked codes are the project's rule (``--convention=pep257`` plus the ignores below, the
command in the engineering notes), run through ament's wheel so CI uses ament's tool. ament's
own default convention would also demand ROS-style docstrings (summary on the second line,
D213) and numpy-style section underlines (D406/D407), which contradict the Google-style
``Args:``/``Returns:`` sections the project writes.
"""

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
PROJECT_RULE = ['--convention', 'pep257', '--add-ignore', 'D100', 'D101', 'D102', 'D103',
                'D104', 'D105', 'D106', 'D107', 'D203', 'D212', 'D404']


@pytest.mark.pep257
@pytest.mark.linter
def test_pep257(monkeypatch):
    main = pytest.importorskip('ament_pep257.main').main
    monkeypatch.chdir(REPO_ROOT)  # the paths below are relative to the package root
    excludes = [name for name in ('build', 'install', 'log') if os.path.isdir(name)]
    argv = PROJECT_RULE + (['--exclude'] + excludes if excludes else []) + ['--', '.', 'test']
    rc = main(argv=argv)
    assert rc == 0, 'Found docstring style errors (see the output above)'
