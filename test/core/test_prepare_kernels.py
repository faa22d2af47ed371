"""``dftc prepare``: the kernel compile is timed apart from the stage that needed it."""

import time

from dftc_ros.core import prepare
from dftc_ros.core.prepare import PreparedCache
import numpy as np


def test_the_warm_up_runs_outside_the_stage_timing_and_only_on_a_miss(tmp_path):
    cache = PreparedCache(tmp_path)
    stages = {}

    def warm():
        time.sleep(0.3)   # stands for a compile
        return 0.3

    def build():
        return {'x': np.arange(3)}

    prepare._cached(cache, 'tree', 'k1', build, stages, warm)
    assert stages['_kernels'].seconds == 0.3
    assert stages['tree'].seconds < 0.25 and not stages['tree'].cache_hit
    again = {}
    prepare._cached(cache, 'tree', 'k1', build, again, warm)   # a hit compiles nothing
    assert '_kernels' not in again and again['tree'].cache_hit


def test_warm_up_kernels_is_once_per_process_and_stage(monkeypatch):
    calls = []
    monkeypatch.setattr(prepare, '_WARM', set())
    monkeypatch.setattr(prepare, 'build_coarse_model', lambda *a: calls.append(a))
    first = prepare.warm_up_kernels('coarse')
    assert first >= 0.0 and len(calls) == 1
    assert prepare.warm_up_kernels('coarse') == 0.0 and len(calls) == 1
