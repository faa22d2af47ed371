"""Smoke test of ``dftc report stability`` on a few cases: files, columns, no NaN."""

import argparse
import csv

from dftc_ros.reports import stability
import pytest


def test_a_short_study_writes_its_files(tmp_path):
    parser = argparse.ArgumentParser()
    stability.add_arguments(parser)
    args = parser.parse_args(['--out', str(tmp_path), '--duration', '0.02',
                              '--cases', 'pre-inverted,dt100x-no-fallback'])
    assert stability.run(args) == 0
    rows = list(csv.DictReader(open(tmp_path / 'stability.csv')))
    assert [r['case'] for r in rows] == ['pre-inverted'] * 3 + ['dt100x-no-fallback'] * 3
    assert set(rows[0]) == set(stability.COLUMNS)
    assert all(r['nan_seen'] == 'no' for r in rows)
    refused = {r['integrator']: r for r in rows if r['case'] == 'dt100x-no-fallback'}
    assert refused['rk4']['outcome'] == 'refused' and 'max_substeps' in refused['rk4']['reason']
    assert refused['implicit']['outcome'] == 'stable'
    assert all(int(r['inverted_at_end']) == 0 for r in rows if r['case'] == 'pre-inverted')
    assert (tmp_path / 'stability.png').stat().st_size > 0
    assert 'NaN or inf seen in 0 of 6 runs' in (tmp_path / 'stability.md').read_text()


def test_unknown_case_is_reported(tmp_path):
    parser = argparse.ArgumentParser()
    stability.add_arguments(parser)
    args = parser.parse_args(['--out', str(tmp_path), '--cases', 'no-such-case'])
    assert stability.run(args) == 2


@pytest.mark.parametrize('case', stability.CASES, ids=lambda c: c.name)
def test_every_case_builds_a_valid_body(case):
    rest, tets, positions, velocities = case.setup()
    assert positions.shape == rest.shape == velocities.shape
    assert tets.shape[1] == 4
