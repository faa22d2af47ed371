"""Fixtures of the node tests (scenes and helpers are in ``node_scenes.py``)."""

import pytest


@pytest.fixture(scope='session')
def node_cache(tmp_path_factory) -> str:
    """Return a prepared-object cache root shared by every node test of the session."""
    return str(tmp_path_factory.mktemp('dftc_node_cache'))
