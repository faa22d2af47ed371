"""``dftc report error-vs-time`` on a tiny procedural scene, and its metric helpers."""

import argparse
import csv
import math

from dftc_ros.core.errors import DftcError
from dftc_ros.core.prepare import PreparedCache
from dftc_ros.core.scene import load_scene
from dftc_ros.core.world import Simulation
from dftc_ros.reports import _recording, error_vs_time
import numpy as np
import pytest
from report_scenes import blob, write_tiny_blobs
import yaml

REQUIRED = ['scene', 'deadline_s', 'elapsed_p50_s', 'elapsed_p99_s', 'overshoot_p99_s',
            'sphere_tests', 'pairlist', 'collisionlist', 'level_reached',
            'interrupted_fraction', 'force_error_rel', 'net_force_error_rel', 'contact_recall',
            'contact_precision', 'max_penetration_error', 'order']


def read_rows(path):
    with open(path) as handle:
        return list(csv.DictReader(handle))


def numbers(row, skip=('scene', 'order', 'grid', 'clock')):
    return {k: float(v) for k, v in row.items() if k not in skip}


@pytest.fixture(scope='module')
def report(tmp_path_factory):
    folder = tmp_path_factory.mktemp('error_vs_time')
    scene = write_tiny_blobs(folder)
    parser = argparse.ArgumentParser()
    error_vs_time.add_arguments(parser)
    args = parser.parse_args([
        '--out', str(folder / 'out'), '--scenes', str(scene), '--states', '5',
        '--deadlines', '1e-6,5e-4,1', '--test-budgets', '0,1,3,10,30,100000',
        '--repeats', '1', '--refine', '2', '--cycles', '80', '--cache', str(folder / 'cache')])
    assert error_vs_time.run(args) == 0
    out = folder / 'out'
    return {'out': out, 'rows': read_rows(out / 'error_vs_time.csv'),
            'binned': read_rows(out / 'error_vs_time_binned.csv'),
            'tests': read_rows(out / 'error_vs_tests.csv'),
            'states': read_rows(out / 'states.csv')}


def by_order(rows, order, key):
    return sorted((r for r in rows if r['order'] == order and r.get('grid', 'log') == 'log'),
                  key=lambda r: float(r[key]))


def test_files_columns_and_no_nan(report):
    rows = report['rows']
    assert set(REQUIRED) <= set(rows[0])
    assert {r['order'] for r in rows} == {'breadth_first', 'depth_first'}
    grid = sorted({float(r['deadline_s']) for r in rows if r['grid'] == 'log'})
    assert grid == [1e-6, 5e-4, 1.0]
    refined = [r for r in rows if r['grid'] == 'refined']
    assert len(refined) <= 4 and len(refined) % 2 == 0   # both orders, up to 2 deadlines
    floor = min(float(r['elapsed_p50_s']) for r in rows)
    complete = np.median([float(s['exhaustive_elapsed_s']) for s in report['states']])
    for row in refined:
        assert 0.9 * floor <= float(row['deadline_s']) <= 1.35 * complete
    deadlines = [float(r['deadline_s']) for r in rows]
    assert deadlines == sorted(deadlines)
    for row in rows + report['tests']:
        for name, value in numbers(row).items():
            assert math.isfinite(value), (name, row)
        for name in ('contact_recall', 'contact_precision', 'dense_recall', 'dense_precision',
                     'interrupted_fraction'):
            assert 0.0 <= float(row[name]) <= 1.0
        assert float(row['max_penetration_error']) >= abs(float(row['max_penetration_bias']))
    states = report['states']
    assert 1 <= len(states) <= 5
    depths = [float(s['dense_depth_m']) for s in states]
    assert depths == sorted(depths)   # kept shallow to deep
    assert max(int(s['exhaustive_tests']) for s in states) > 1
    for order in ('breadth_first', 'depth_first'):
        bins = [r for r in report['binned'] if r['order'] == order]
        measured = sum(int(r['queries']) for r in rows if r['order'] == order)
        assert bins and sum(int(r['queries']) for r in bins) <= measured
        for row in bins:
            assert int(row['queries']) >= 4
            low, mid, high = (float(row[k]) for k in ('elapsed_low_s', 'elapsed_median_s',
                                                      'elapsed_high_s'))
            assert low <= mid <= high
            assert all(math.isfinite(v) for v in numbers(row).values())
    for name in ('error_vs_time.png', 'overshoot.png', 'error_vs_tests.png'):
        assert (report['out'] / name).stat().st_size > 1000
    text = (report['out'] / 'error_vs_time.md').read_text()
    assert 'isolates the collision error from diverging dynamics' in text
    assert '### tiny_blobs' in text and 'Query floor' in text


@pytest.mark.parametrize('order', ['breadth_first', 'depth_first'])
def test_wall_clock_trends(report, order):
    rows = by_order(report['rows'], order, 'deadline_s')
    tests = [float(r['sphere_tests']) for r in rows]
    assert tests == sorted(tests)                # more time, never fewer tests
    assert tests[0] == 0.0                       # 1 us is below the whole query's floor
    assert float(rows[0]['no_test_fraction']) == 1.0
    largest = rows[-1]                           # 1 s: the complete answer
    mean_exhaustive = np.mean([int(s['exhaustive_tests']) for s in report['states']])
    assert float(largest['interrupted_fraction']) == 0.0
    assert float(largest['pairlist']) == 0.0
    assert tests[-1] == pytest.approx(mean_exhaustive)
    if order == 'breadth_first':   # the same traversal order as the reference: identical
        assert float(largest['force_error_rel']) == 0.0
        assert float(largest['net_force_error_rel']) == 0.0
    else:                          # same contacts, summed in another order
        assert float(largest['force_error_rel']) < 1e-9
    assert float(rows[0]['force_error_rel']) > 0.0   # the root-pair answer is not exact


@pytest.mark.parametrize('order', ['breadth_first', 'depth_first'])
def test_test_budget_rows_are_exact(report, order):
    rows = by_order(report['tests'], order, 'test_budget')
    exhaustive = np.array([int(s['exhaustive_tests']) for s in report['states']])
    for row in rows:
        budget = int(row['test_budget'])
        assert float(row['sphere_tests']) == pytest.approx(np.minimum(exhaustive, budget).mean())
        interrupted = np.mean(exhaustive > budget)
        assert float(row['interrupted_fraction']) == pytest.approx(interrupted)
    last = rows[-1]
    assert int(last['test_budget']) >= exhaustive.max()
    assert float(last['force_error_rel']) < 1e-9 and float(last['pairlist']) == 0.0
    if order == 'breadth_first':
        # FIFO: a larger budget runs a longer prefix of the same tests
        for key in ('collisionlist', 'level_reached'):
            values = [float(r[key]) for r in rows]
            assert values == sorted(values), key
    first = [float(r['force_error_rel']) for r in rows if int(r['test_budget']) <= 1]
    assert all(value > 0.0 for value in first)


def outcome(**values):
    base = dict.fromkeys(_recording.Outcome._fields, 0)
    base.update(values)
    return _recording.Outcome(**base)


def test_aggregate_follows_its_definitions():
    outcomes = [outcome(force_error=3.0, force_norm=4.0, net_error=1.0, net_norm=2.0, hits=1,
                        truth=2, claimed=4, dense_hits=3, dense_truth=3, dense_claimed=6,
                        sphere_depth=0.004, dense_depth=0.001, tests=10, elapsed_s=2e-4,
                        overshoot_s=1e-4, interrupted=True),
                outcome(force_error=0.0, force_norm=0.0, net_error=0.0, net_norm=0.0, hits=2,
                        truth=2, claimed=2, sphere_depth=0.0, dense_depth=0.002, tests=0,
                        elapsed_s=4e-4)]
    a = _recording.aggregate(outcomes)
    assert a['force_error_rel'] == pytest.approx(3.0 / 4.0)
    assert a['force_error_rel_median'] == pytest.approx(0.75)   # only states with a force
    assert a['net_force_error_rel'] == pytest.approx(0.5)
    assert a['contact_recall'] == pytest.approx(3 / 4)
    assert a['contact_precision'] == pytest.approx(3 / 6)
    assert a['dense_recall'] == 1.0 and a['dense_precision'] == 0.5
    assert a['max_penetration_error'] == pytest.approx((0.003 + 0.002) / 2)
    assert a['max_penetration_bias'] == pytest.approx((0.003 - 0.002) / 2)
    assert a['interrupted_fraction'] == 0.5 and a['no_test_fraction'] == 0.5
    assert a['missed_fraction'] == 0.5 and a['elapsed_p50_s'] == pytest.approx(3e-4)
    with pytest.raises(DftcError, match='undefined'):
        _recording.aggregate([outcome(force_error=1.0, force_norm=0.0, net_norm=1.0)])
    with pytest.raises(DftcError, match='non-finite'):
        _recording.format_value(float('nan'))


def test_dense_follower_matches_the_physics(tmp_path):
    scene = load_scene(write_tiny_blobs(tmp_path))
    sim = Simulation(scene, cache=PreparedCache(tmp_path / 'cache'))
    for _ in range(5):
        sim.physics.step()
    follower = _recording.DenseFollower(scene, sim.prepared, [0, 1])
    for obj in (0, 1):
        positions = sim.physics.coarse_positions(obj)
        np.testing.assert_allclose(follower.dense(obj, positions),
                                   sim.physics.dense_vertices(obj), atol=1e-12)
        assert follower.owners[obj].max() < positions.shape[0]


def test_scenes_without_their_models_are_skipped(tmp_path):
    missing = tmp_path / 'missing.yaml'
    spec = blob('far', 0.0, 0.0, 1)
    del spec['shape']
    spec['mesh'] = str(tmp_path / 'nowhere' / 'bunny-5000.obj')
    missing.write_text(yaml.safe_dump({'name': 'missing', 'objects': [spec]}))
    scenes, skipped = _recording.resolve_scenes([str(write_tiny_blobs(tmp_path)), str(missing)])
    assert [s.name for s in scenes] == ['tiny_blobs']
    assert len(skipped) == 1 and 'bunny-5000.obj not found' in skipped[0]
    parser = argparse.ArgumentParser()
    error_vs_time.add_arguments(parser)
    args = parser.parse_args(['--out', str(tmp_path / 'out'), '--scenes', str(missing)])
    with pytest.raises(DftcError, match='no scene left'):
        error_vs_time.run(args)
