"""``dftc report table1`` on a tiny procedural scene: columns, trends, pictures, no NaN."""

import argparse
import csv
import math

from dftc_ros.reports import table1
import pytest
from report_scenes import write_tiny_blobs


@pytest.fixture(scope='module')
def report(tmp_path_factory):
    folder = tmp_path_factory.mktemp('table1')
    scene = write_tiny_blobs(folder)
    parser = argparse.ArgumentParser()
    table1.add_arguments(parser)
    args = parser.parse_args(['--out', str(folder / 'out'), '--scenes', str(scene),
                              '--critical-times', '1e-6,1', '--cycles', '90', '--settle', '10',
                              '--clock', 'cpu', '--cache', str(folder / 'cache')])
    assert table1.run(args) == 0
    with open(folder / 'out' / 'table1.csv') as handle:
        rows = list(csv.DictReader(handle))
    return {'out': folder / 'out', 'rows': {float(r['critical_time_s']): r for r in rows}}


def test_columns_and_no_nan(report):
    rows = report['rows']
    assert sorted(rows) == [1e-6, 1.0]
    for row in rows.values():
        assert list(row) == table1.COLUMNS
        assert row['clock'] == 'cpu'   # deadlines on this thread's CPU time
        for name, value in row.items():
            if name in ('scene', 'clock', 'touched', 'interrupted') or name.startswith('paper_'):
                continue
            assert math.isfinite(float(value)), (name, value)
        assert row['paper_pairlist'] == ''            # not one of the paper's scenes
        assert float(row['fps']) > 0.0 and float(row['fps_contact']) > 0.0
        assert int(row['contact_cycles']) >= 1
        assert int(row['cycles']) <= 90


def test_largest_critical_time_gives_the_complete_answer(report):
    row = report['rows'][1.0]
    assert row['touched'] == 'yes'
    assert float(row['interrupted_fraction']) == 0.0
    assert int(row['pairlist']) == 0
    assert int(row['collisionlist']) > 0
    assert int(row['level_reached']) == 2            # leaf level of the depth-2 trees
    # a complete traversal tests every pair it ever queued
    assert int(row['pairs_queued']) == int(row['sphere_tests'])
    assert int(row['peak_pairlist']) >= 1 and int(row['spheres_used']) > 0


def test_smallest_critical_time_never_reaches_a_leaf(report):
    small, large = report['rows'][1e-6], report['rows'][1.0]
    assert int(small['sphere_tests']) == 0           # 1 us is below the query's own floor
    assert float(small['no_test_fraction']) == 1.0
    assert float(small['interrupted_fraction']) == 1.0
    assert int(small['collisionlist']) == 0 and float(small['collisionlist_mean']) == 0.0
    assert int(small['pairlist']) >= 1               # the untested root pair
    assert float(small['collisionlist_mean']) < float(large['collisionlist_mean'])


def test_pictures_and_markdown(report):
    for critical_time in (1e-6, 1.0):
        assert (report['out'] / table1.figure_name(critical_time)).stat().st_size > 5000
    text = (report['out'] / 'table1.md').read_text()
    assert 'tiny_blobs (ours only)' in text
    assert 'deepest contact' in text and 'Why our numbers differ' in text


def test_paper_table_is_complete():
    for scene in ('dragon_dragon', 'bunny_bunny', 'bunny_dragon'):
        for critical_time in table1.CRITICAL_TIMES:
            values = [table1.paper_value(scene, critical_time, i) for i in range(3)]
            assert all(isinstance(v, int) and v >= 0 for v in values)
    assert table1.paper_value('default', 1.0, 0) is None
