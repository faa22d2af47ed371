"""Penalty parameters that stay stable for the masses they act on (contact_model)."""

import math
from types import SimpleNamespace

from dftc_ros.core.collision import contact_model as cm
from dftc_ros.core.collision.response import even_weights, mass_weights
from dftc_ros.core.physics.material import Material
import numpy as np
import pytest


def held_spring_energy_ratio(k, c, m, dt, cycles=2000, implicit=False):
    """Energy after / before of one mass on a spring whose force is held over each cycle.

    implicit: the backward-Euler force of the response kernel, else the plain penalty.
    """
    x, v = 1e-3, 0.0
    start = 0.5 * k * x * x
    for _ in range(cycles):
        if implicit:
            f = (k * x + (k * dt + c) * v) / (1.0 + (k * dt + c) * dt / m)
        else:
            f = k * x + c * v
        a = -f / m
        x, v = x + v * dt + 0.5 * a * dt * dt, v + a * dt
    return (0.5 * k * x * x + 0.5 * m * v * v) / start


def test_held_force_theory_the_bounds_rest_on():
    m, dt, k = 0.01, 1e-3, 0.1 * 0.01 / 1e-6
    # the plain penalty held over a cycle gains energy without enough damping, and nothing
    # holds it once k dt^2 / m >= 4 or c dt / m >= 2
    assert held_spring_energy_ratio(k, 0.0, m, dt) > 1.5
    assert held_spring_energy_ratio(k, 0.4 * k * dt, m, dt) > 1.0
    assert not held_spring_energy_ratio(k, 2.5 * m / dt, m, dt, 200) < 1e3
    assert not held_spring_energy_ratio(5.0 * m / dt ** 2, 1.0 * m / dt, m, dt, 200) < 1e3
    # the backward-Euler force loses energy for every stiffness and damping
    for a in (1e-3, 0.1, 1.0, 4.0, 100.0, 1e6):
        for b in (0.0, 0.1, 2.5, 100.0):
            ratio = held_spring_energy_ratio(a * m / dt ** 2, b * m / dt, m, dt, 300, True)
            assert ratio < 1.0, (a, b, ratio)


@pytest.mark.parametrize('a, b', [(1e-4, 0.0), (0.05, 0.01), (1.0, 0.5), (50.0, 0.0),
                                  (1e6, 1e3)])
def test_the_held_force_map_is_stable_with_the_determinant_of_the_docstring(a, b):
    # per-cycle map of (x, u dt) under the held backward-Euler force, m = dt = 1
    d = 1.0 + a + b
    step = np.array([[1.0 - 0.5 * a / d, 1.0 - 0.5 * (a + b) / d], [-a / d, 1.0 / d]])
    assert np.linalg.det(step) == pytest.approx((1.0 + 0.5 * a) / d)
    assert np.abs(np.linalg.eigvals(step)).max() < 1.0
    assert (a + b) / d < 1.0  # the effective damping never overshoots


def fake_tree(radii, starts, vertices, leaves=None):
    radii = np.asarray(radii, dtype=np.float64)
    child_count = np.zeros(radii.size, dtype=np.int32) if leaves is None else \
        np.where(leaves, 0, 1).astype(np.int32)
    return SimpleNamespace(rest_radii=radii, child_count=child_count,
                           assoc_start=np.asarray(starts, dtype=np.int64),
                           assoc_vertices=np.asarray(vertices, dtype=np.int32))


def test_sphere_set_masses_and_weights_match_a_plain_loop():
    tree = fake_tree([0.1, 0.05, 0.05], [0, 3, 5, 7], [0, 1, 2, 0, 1, 2, 3])
    masses = np.array([1.0, 2.0, 3.0, 4.0])
    np.testing.assert_allclose(cm.sphere_set_masses(tree, masses), [6.0, 3.0, 7.0])
    weights = mass_weights(tree.assoc_start, tree.assoc_vertices, masses)
    np.testing.assert_allclose(weights, [1 / 6, 2 / 6, 3 / 6, 1 / 3, 2 / 3, 3 / 7, 4 / 7])
    np.testing.assert_allclose(even_weights(tree.assoc_start), [1 / 3] * 3 + [0.5] * 4)


def test_lumped_masses_of_a_unit_tet():
    vertices = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    masses = cm.lumped_vertex_masses(vertices, np.array([[0, 1, 2, 3]]), 600.0)
    np.testing.assert_allclose(masses, [25.0] * 4)  # 600 kg/m^3 * 1/6 m^3 / 4


def pair(scale, stiffness='auto', damping='auto', dt=1e-3, dynamics=('fem', 'fem')):
    """Two soft spheres of leaf radius 5 mm x scale, contact masses 0.1 kg x scale^3."""
    material = Material(youngs_modulus=3e4, poisson_ratio=0.3, density=1000.0)
    tree = fake_tree([0.005 * scale] * 4, [0, 1, 2, 3, 4], [0, 1, 2, 3])
    masses = [0.1 * scale ** 3] * 2
    return cm.pair_contact((0, 1), dynamics, [material] * 2, [tree] * 2, masses, dt,
                           stiffness, damping)


def test_auto_stiffness_follows_the_material_and_sphere_size():
    c = pair(1.0)
    e_star = 3e4 / (2 * (1 - 0.3 ** 2))
    assert c.material_stiffness == pytest.approx(cm.SERIES_FACTOR * cm.PUNCH * e_star * 0.0025)
    assert c.stiffness == pytest.approx(c.material_stiffness)
    assert (c.stiffness_source, c.damping_source) == ('auto', 'auto')
    assert pair(10.0).material_stiffness == pytest.approx(10.0 * c.material_stiffness)
    # a kinematic tool counts as rigid: only the soft side is compliant
    tool = pair(1.0, dynamics=('fem', 'kinematic'))
    assert tool.material_stiffness == pytest.approx(2.0 * c.material_stiffness)
    assert tool.mass == pytest.approx(0.1 * cm.MASS_SHARE)
    # with an FEM side the mesh is the compliance, the penalty is SERIES_FACTOR stiffer; two
    # rigid kinds have no mesh to deform: they take the punch estimate itself
    rigid = pair(1.0, dynamics=('rigid', 'kinematic'))
    assert rigid.material_stiffness == pytest.approx(
        tool.material_stiffness / cm.SERIES_FACTOR)


@pytest.mark.parametrize('scale', [0.01, 0.1, 1.0, 10.0])
def test_auto_parameters_respect_every_bound_at_every_size(scale):
    c = pair(scale)
    m, dt = c.mass, 1e-3
    assert c.stiffness == pytest.approx(c.material_stiffness)  # no ceiling: the material
    assert c.held_stiffness <= min(c.stiffness, m / dt ** 2) * (1 + 1e-12)
    assert cm.DISSIPATION * c.stiffness * dt * (1 - 1e-12) <= c.damping
    real = m / cm.MASS_SHARE  # the damping ratio is asked of the real contact mass
    assert c.damping >= 2.0 * cm.ZETA * math.sqrt(c.stiffness * real) * (1 - 1e-12)
    # and the held-force map of that spring on that mass loses energy
    assert held_spring_energy_ratio(c.stiffness, c.damping, m, dt, implicit=True) < 0.5
    assert (cm.contact_warnings([c], ['a', 'b'], dt) == []) == (
        c.held_stiffness >= 0.5 * c.stiffness)


def test_small_contact_masses_hold_less_than_the_material_and_say_so():
    c = pair(0.01)  # 1e-7 kg: 1 ms is far too long for the material stiffness
    assert c.stiffness == pytest.approx(c.material_stiffness)
    assert c.held_stiffness < c.mass / 1e-6 < 0.5 * c.material_stiffness
    text = ' '.join(cm.contact_warnings([c], ['a', 'b'], 1e-3))
    assert 'a-b: contacts on the lightest sphere sets hold a static stiffness of' in text
    assert 'shorter time_step' in text


def test_explicit_values_are_used_as_given_and_warned_about():
    c = pair(0.1, stiffness=400.0, damping=0.1)
    assert (c.stiffness, c.damping) == (400.0, 0.1)
    assert (c.stiffness_source, c.damping_source) == ('scene', 'scene')
    # 400 N/m on two 1e-4 kg sides (reduced mass 5e-5 kg, counted at MASS_SHARE) over 1 ms
    m = 5e-5 * cm.MASS_SHARE
    assert c.mass == pytest.approx(m)
    assert c.held_stiffness == pytest.approx(400.0 / (1.0 + (0.4 + 0.1) * 1e-3 / m))
    text = '\n'.join(cm.contact_warnings([c], ['a', 'b'], 1e-3))
    assert 'of the 400 N/m asked (scene)' in text
    assert cm.contact_warnings([pair(0.1, stiffness=1.0, damping=0.0)], ['a', 'b'], 1e-3) == []


def test_two_immovable_sides_keep_finite_parameters():
    c = pair(1.0, dynamics=('kinematic', 'static'))
    assert math.isinf(c.mass) and math.isfinite(c.stiffness) and math.isfinite(c.damping)
    assert c.held_stiffness == c.stiffness  # the plain penalty: nothing to hold it over


def test_pairs_of_objects_prepared_without_trees_are_left_out():
    # a physics node prepares no sphere trees: no parameters, no failure
    material = Material(youngs_modulus=3e4, poisson_ratio=0.3, density=1000.0)
    scene = SimpleNamespace(objects=[SimpleNamespace(material=material)] * 2, time_step=1e-3,
                            contact=SimpleNamespace(stiffness='auto', damping='auto'))
    plan = SimpleNamespace(objects=[SimpleNamespace(dynamics='fem')] * 2, pairs=((0, 1),))
    prepared = [SimpleNamespace(tree=None, coarse=None)] * 2
    assert cm.pair_contacts(scene, prepared, plan) == []
