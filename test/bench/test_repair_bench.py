"""``dftc bench repair`` on the procedural blob: every repairer gets a row, ours closes it."""

import argparse
import csv

from dftc_ros.bench import repair as bench_repair
import pytest


def test_repair_bench_writes_a_row_per_case_and_repairer(tmp_path, capsys):
    pytest.importorskip('pymeshfix')
    args = argparse.Namespace(out=str(tmp_path), meshes=str(tmp_path / 'none'), repeats=1)
    assert bench_repair.run(args) == 0
    rows = list(csv.DictReader(open(tmp_path / 'repair.csv')))
    assert list(rows[0].keys()) == bench_repair.COLUMNS
    assert {(r['case'], r['repairer']) for r in rows} == {
        (c, n) for c in ('small holes', 'open base')
        for n in ('dftc_ros', 'fan', 'trimesh', 'meshfix')}
    ours = {r['case']: r for r in rows if r['repairer'] == 'dftc_ros'}
    assert ours['small holes']['accepted'] == 'yes' and ours['open base']['accepted'] == 'yes'
    assert float(ours['small holes']['volume_error']) < 0.01
    assert 'MeshFix could not' not in capsys.readouterr().out
