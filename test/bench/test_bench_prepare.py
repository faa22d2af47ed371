"""``dftc bench prepare``: one row per mesh with exactly the issue's columns."""

import csv

from dftc_ros.bench.prepare import COLUMNS
from dftc_ros.cli import main


def test_bench_prepare_writes_the_csv_with_its_columns(tmp_path, capsys):
    assert main(['bench', 'prepare', '--out', str(tmp_path), '--quick', '--models',
                 'shape-sphere,shape-torus']) == 0
    printed = capsys.readouterr().out
    assert 'compiled or loaded' in printed and 'target' in printed
    with open(tmp_path / 'prepare.csv') as handle:
        reader = csv.DictReader(handle)
        assert reader.fieldnames == COLUMNS
        rows = list(reader)
    assert [row['mesh'] for row in rows] == ['shape-sphere', 'shape-torus']
    for row in rows:
        assert int(row['faces']) > 100
        assert float(row['tree_s']) > 0.0 and float(row['compile_s']) >= 0.0
        assert 0.0 < float(row['leaf_mean']) <= float(row['leaf_worst'])
        assert float(row['uncovered']) == 0.0
