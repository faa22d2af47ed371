"""``dftc report validation`` on its quick setting: files, columns and the physics it checks."""

import csv

from dftc_ros.cli import main
import pytest


@pytest.fixture(scope='module')
def rows(tmp_path_factory):
    out = tmp_path_factory.mktemp('validation')
    assert main(['report', 'validation', '--out', str(out), '--quick']) == 0
    with open(out / 'validation.csv') as handle:
        reader = csv.DictReader(handle)
        assert tuple(reader.fieldnames) == ('check', 'mesh', 'expected', 'measured', 'ratio')
        table = list(reader)
    markdown = (out / 'validation.md').read_text()
    assert 'too stiff in bending' in markdown
    return {(r['check'], r['mesh']): float(r['ratio']) for r in table}


def ratios(rows, prefix):
    return [ratio for (check, _), ratio in rows.items() if check.startswith(prefix)]


def test_cantilever_converges_to_euler_bernoulli_from_the_stiff_side(rows):
    cantilever = ratios(rows, 'cantilever')
    assert len(cantilever) == 3
    assert cantilever == sorted(cantilever)  # refinement softens towards the theory
    assert 0.2 < cantilever[0] < cantilever[-1] < 1.02


def test_bar_frequency_rotation_and_energy(rows):
    assert ratios(rows, 'axial bar')[0] == pytest.approx(1.0, abs=0.05)
    assert 1.0 < ratios(rows, 'first bending frequency')[0] < 2.0  # too stiff, like bending
    assert ratios(rows, 'bending pair')[0] == pytest.approx(1.0, abs=0.01)  # symmetric mesh
    for ratio in ratios(rows, 'rotation invariance'):
        assert ratio == pytest.approx(1.0, abs=1e-9)
    for ratio in ratios(rows, 'energy after'):
        assert ratio == pytest.approx(1.0, abs=0.05)
    assert ratios(rows, 'implicit 1 ms steps')[0] == pytest.approx(1.0, abs=0.01)


def test_contact_checks(rows):
    # Hertz within a factor 2 (stated in the report), resting contact at the static solution,
    # and a steel ball at 20 m/s stopped by the ground instead of sinking through it.
    assert 0.5 < ratios(rows, 'Hertz')[0] < 2.0
    assert ratios(rows, 'resting contact: ground force')[0] == pytest.approx(1.0, abs=1e-3)
    assert ratios(rows, 'resting contact: sag')[0] == pytest.approx(1.0, abs=0.01)
    assert ratios(rows, 'resting contact: kinetic')[0] == pytest.approx(1.0, abs=1e-6)
    assert ratios(rows, 'steel ball')[0] > 0.9
