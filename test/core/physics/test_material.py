"""Tests of dftc_ros.core.physics.material: Lame parameters, wave speeds, validation messages."""

import math

from dftc_ros.core.errors import DftcError, SceneError
from dftc_ros.core.physics.material import lame_parameters, Material
import pytest


@pytest.mark.parametrize('youngs_modulus,poisson_ratio', [(1e4, 0.0), (2e6, 0.3),
                                                          (5e8, 0.45), (1e9, 0.499)])
def test_lame_parameters_invert_to_the_engineering_constants(youngs_modulus, poisson_ratio):
    lam, mu = lame_parameters(youngs_modulus, poisson_ratio)
    # Classical inverse relations: E = mu (3 lam + 2 mu) / (lam + mu), nu = lam / 2(lam + mu).
    assert mu * (3 * lam + 2 * mu) / (lam + mu) == pytest.approx(youngs_modulus, rel=1e-12)
    assert lam / (2 * (lam + mu)) == pytest.approx(poisson_ratio, rel=1e-12, abs=1e-15)


def test_moduli_and_wave_speeds():
    material = Material(youngs_modulus=3e6, poisson_ratio=0.25, density=1200.0)
    lam, mu = material.lame_lambda, material.lame_mu
    assert material.bulk_modulus == pytest.approx(3e6 / (3 * (1 - 2 * 0.25)), rel=1e-12)
    assert material.p_wave_modulus == pytest.approx(lam + 2 * mu, rel=1e-15)
    assert material.wave_speed == pytest.approx(math.sqrt((lam + 2 * mu) / 1200.0), rel=1e-15)
    assert material.shear_wave_speed == pytest.approx(math.sqrt(mu / 1200.0), rel=1e-15)
    assert material.wave_speed > material.shear_wave_speed


@pytest.mark.parametrize('field,value', [
    ('youngs_modulus', 0.0), ('youngs_modulus', -1.0), ('youngs_modulus', math.inf),
    ('youngs_modulus', math.nan), ('poisson_ratio', -0.1), ('poisson_ratio', 0.5),
    ('poisson_ratio', 0.7), ('density', 0.0), ('density', -5.0), ('damping_phi', -1e-3),
    ('damping_psi', math.inf), ('density', 'heavy'),
])
def test_out_of_range_values_name_the_field(field, value):
    values = {'youngs_modulus': 1e5, 'poisson_ratio': 0.3, 'density': 1000.0,
              'damping_phi': 0.0, 'damping_psi': 1.0}
    values[field] = value
    with pytest.raises(SceneError) as info:
        Material(source='scene.yaml: objects[0].material', **values)
    assert info.value.field == field
    assert 'scene.yaml' in str(info.value) and field in str(info.value)
    assert isinstance(info.value, DftcError)


def test_from_mapping_checks_keys():
    material = Material.from_mapping({'youngs_modulus': 1e5, 'poisson_ratio': 0.2,
                                      'density': 900}, source='m.yaml')
    assert material.density == 900.0 and material.damping_psi == 0.0
    with pytest.raises(SceneError, match='young'):
        Material.from_mapping({'young': 1e5, 'poisson_ratio': 0.2, 'density': 900})
    with pytest.raises(SceneError, match='density'):
        Material.from_mapping({'youngs_modulus': 1e5, 'poisson_ratio': 0.2})
