"""ament_flake8 over the whole package, as ``colcon test`` runs it (ament's configuration)."""

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8(monkeypatch):
    main_with_errors = pytest.importorskip('ament_flake8.main').main_with_errors
    monkeypatch.chdir(REPO_ROOT)  # ament_flake8 checks the current folder
    excludes = [name for name in ('build', 'install', 'log') if os.path.isdir(name)]
    rc, errors = main_with_errors(argv=['--exclude'] + excludes if excludes else [])
    assert rc == 0, f'Found {len(errors)} code style errors / warnings:\n' + '\n'.join(errors)
