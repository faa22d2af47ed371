"""``dftc report realtime`` on the tiny blobs: files, exact columns, sane numbers, skips."""

import csv
import math

from dftc_ros import cli
from dftc_ros.reports import realtime
import pytest
from report_scenes import write_tiny_blobs


@pytest.fixture(scope='module')
def report(tmp_path_factory):
    folder = tmp_path_factory.mktemp('realtime')
    scene = write_tiny_blobs(folder)
    out = folder / 'out'
    code = cli.main(['report', 'realtime', '--out', str(out), '--scenes', str(scene),
                     'no_such_scene_here', '--duration', '0.06', '--warmup', '2',
                     '--cache-dir', str(folder / 'cache')])
    return code, out


def test_rows_have_exactly_the_columns_and_sane_values(report):
    code, out = report
    assert code == 0
    with open(out / 'realtime.csv') as handle:
        reader = csv.DictReader(handle)
        assert tuple(reader.fieldnames) == realtime.COLUMNS
        rows = list(reader)
    assert [r['integrator'] for r in rows] == list(realtime.EXPLICIT_INTEGRATORS)
    for row in rows:
        assert row['scene'] == 'tiny_blobs' and int(row['objects']) == 2
        assert int(row['coarse_vertices']) > 8 and int(row['tets']) > 8
        assert 0.0 < float(row['min_radius_ratio']) <= 1.0
        assert float(row['substeps_mean']) >= 1.0
        assert 0.0 < float(row['core_rtf']) < 1e4
        fraction = float(row['monitoring_fraction'])
        assert math.isnan(fraction) or 0.0 < fraction < 1.0
        assert int(row['blowups']) == 0 and int(row['refused_steps']) == 0


def test_markdown_has_the_table_targets_and_the_skipped_scene(report):
    _, out = report
    text = (out / 'realtime.md').read_text()
    assert '| scene | objects |' in text and 'tiny_blobs' in text
    assert 'blowups 0 everywhere: met' in text
    assert 'default rk4: core_rtf >= 2: not measured' in text
    assert 'no_such_scene_here: skipped' in text
    medians = [line for line in text.splitlines() if line.startswith('- tiny_blobs ')
               and line.count(':') == 1]
    assert len(medians) == len(realtime.EXPLICIT_INTEGRATORS)
    assert all(0.0 < float(line.split(': ')[1]) < 1.0 for line in medians)


def test_procedural_scenes_scale_the_blobs():
    small, _ = realtime.load_variant('blobs_1cm', 'symplectic')
    big, _ = realtime.load_variant('blobs_1m', 'rk4')
    assert small.name == 'blobs_1cm' and big.name == 'blobs_1m'
    assert {o.integrator for o in small.objects} == {'symplectic'}
    assert small.objects[0].shape['radius'] == pytest.approx(0.005)
    assert big.objects[0].shape['radius'] == pytest.approx(0.5)
    assert small.contact.stiffness == 'auto' and big.contact.damping == 'auto'
