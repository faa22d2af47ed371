"""Contact planes re-evaluated in the explicit substeps (physics.vertex_contact)."""

from dftc_ros.core.physics.vertex_contact import (add_contact_push, C_IMPULSE, C_PLANE,
                                                  C_PUSH, C_SPEED, C_STIFFNESS,
                                                  CONTACT_ROWS,
                                                  load_contact_planes, PLANE_FIELDS,
                                                  vertex_contact_correction)
import numpy as np
import pytest


def one_vertex(mass, k, c, depth, normal=(0.0, 0.0, 1.0)):
    """Return the rows of one vertex at the origin ``depth`` m deep in a static plane."""
    n = np.asarray(normal, dtype=np.float64)
    planes = np.zeros((1, PLANE_FIELDS))
    planes[0, :3] = k * n
    planes[0, 3] = depth   # the offset along n: the origin is depth deep
    planes[0, 4] = c
    rows = np.zeros((CONTACT_ROWS, 1))
    x = np.zeros((1, 3))
    v = np.zeros((1, 3))
    inv = np.array([1.0 / mass])
    assert load_contact_planes(rows, np.zeros(1, dtype=np.int32), planes, 0.0, inv) == 1
    return rows, x, v, inv


def run(rows, x, v, inv, weight, dt, substeps, theta=1.0, energies=None):
    """Run substeps of a point mass under gravity (-z) and its plane.

    theta 1: leapfrog's kick-drift (the correction sees the drift velocity); 1/2: RK4 of a
    constant force (exact: ``x += v dt + a dt^2 / 2``, ``v += a dt``), then the correction
    with the substep start. energies: a list to append ``m v^2 / 2 + m g z + k d^2 / 2``.
    """
    elapsed = 0.0
    mass = 1.0 / inv[0]
    for _ in range(substeps):
        force = np.array([[0.0, 0.0, -weight]])
        add_contact_push(rows, force)
        starts = x.copy()
        if theta == 1.0:
            v += dt * inv[:, None] * force
            x += dt * v
        else:
            x += dt * v + 0.5 * dt * dt * inv[:, None] * force
            v += dt * inv[:, None] * force
        elapsed += dt
        vertex_contact_correction(x, v, inv, dt, elapsed, rows, theta, starts, theta != 1.0)
        if energies is not None:
            depth = max(rows[C_PLANE, 0] + rows[C_SPEED, 0] * elapsed - x[0, 2], 0.0)
            energies.append(0.5 * mass * float(v[0] @ v[0]) + weight * x[0, 2]
                            + 0.5 * rows[C_STIFFNESS, 0] * depth ** 2)


@pytest.mark.parametrize('theta', [1.0, 0.5])
@pytest.mark.parametrize('mass', [1e-6, 1e-3, 1.0])
def test_a_resting_vertex_settles_at_the_static_depth_for_any_mass(mass, theta):
    # k dt^2 / m from 1e-1 to 1e5: backward Euler on the vertex mass is stable for all
    k, dt, g = 100.0, 2.5e-4, 9.81
    rows, x, v, inv = one_vertex(mass, k, 0.6 * np.sqrt(k * mass), 1e-6)  # zeta 0.3
    run(rows, x, v, inv, mass * g, dt, 20000 if mass == 1.0 else 4000, theta)
    static = mass * g / k
    # the plane is 1 um above the start (its depth there): rest k d = m g below it
    assert abs(1e-6 - x[0, 2] - static) < 0.02 * static, (x[0, 2], static)
    assert abs(v[0, 2]) < 0.05 * np.sqrt(g * static) + 1e-9
    assert rows[C_PUSH, 0] == pytest.approx(mass * g, rel=0.02)


def test_the_plane_never_pulls_and_lets_go():
    rows, x, v, inv = one_vertex(1e-3, 1e3, 0.1, 1e-3)
    v[0, 2] = 5.0   # leaving fast
    for _ in range(50):
        run(rows, x, v, inv, 0.0, 1e-4, 1)
        assert rows[C_PUSH, 0] >= 0.0
    assert rows[C_PUSH, 0] == 0.0 and x[0, 2] > 1e-3


def test_work_and_impulse_of_a_push():
    rows, x, v, inv = one_vertex(1e-2, 1e3, 0.0, 1e-3)
    rows[C_IMPULSE] = 0.0
    dt = 1e-4
    starts = x.copy()
    work = vertex_contact_correction(x, v, inv, dt, dt, rows, 1.0, starts, False)
    force = rows[C_PUSH, 0]
    # backward Euler: f = k (d - dt^2 f / m)  ->  f = k d / (1 + k dt^2 / m)
    assert force == pytest.approx(1e3 * 1e-3 / (1.0 + 1e3 * dt * dt / 1e-2))
    assert rows[C_IMPULSE, 0] == pytest.approx(force * dt)
    assert work == pytest.approx(force * dt * v[0, 2])


def test_a_driven_or_springless_vertex_gets_no_plane_and_old_planes_go():
    rows = np.zeros((CONTACT_ROWS, 4))
    planes = np.zeros((4, PLANE_FIELDS))
    planes[:, 2] = 100.0
    planes[2, 2] = 0.0   # no stiffness
    ids = np.array([0, 1, 2, 7], dtype=np.int32)   # 7: out of range
    inv = np.array([0.0, 1.0, 1.0, 1.0])
    rows[C_STIFFNESS, 3] = 5.0   # vertex 3 had a plane: it loses it
    rows[C_PUSH, 3] = 2.0
    assert load_contact_planes(rows, ids, planes, 0.0, inv) == 1
    assert rows[C_STIFFNESS].tolist() == [0.0, 100.0, 0.0, 0.0]
    assert rows[C_PUSH, 3] == 0.0


def test_a_kept_contact_keeps_its_push_and_a_late_plane_moves_on():
    # a vertex with a plane in the last step keeps its push (a resting body stays
    # balanced), a new one starts without; the offset moves by speed x age of the answer
    rows = np.zeros((CONTACT_ROWS, 2))
    rows[C_STIFFNESS, 0] = 50.0
    rows[C_PUSH] = [3.0, 4.0]
    planes = np.zeros((2, PLANE_FIELDS))
    planes[:, 0] = 200.0   # along +x, k 200 N/m
    planes[:, 3] = [1e-3, 2e-3]
    planes[:, 5] = [0.5, -0.25]
    load_contact_planes(rows, np.array([0, 1], dtype=np.int32), planes, 4e-3,
                        np.ones(2))
    assert rows[C_PUSH].tolist() == [3.0, 0.0]
    assert rows[C_STIFFNESS].tolist() == [200.0, 200.0]
    np.testing.assert_allclose(rows[C_PLANE], [1e-3 + 2e-3, 2e-3 - 1e-3], rtol=1e-12)


@pytest.mark.parametrize('theta', [1.0, 0.5])
@pytest.mark.parametrize('mass', [1e-6, 1e-3, 1.0])
def test_a_bouncing_vertex_never_gains_energy(mass, theta):
    # undamped spring, k dt^2 / m from 6e-4 to 6e2: dropped from 1 mm at 0.1 m/s, the
    # energy (kinetic, gravity, spring) only falls, and the vertex does not leave faster
    # than it came (the old RK4 correction, dt^2 f / 2m with the mean-speed rewrite,
    # halved the normal acceleration and let two blobs gain energy)
    k, dt, g = 100.0, 2.5e-4, 9.81
    rows, x, v, inv = one_vertex(mass, k, 0.0, 1e-9)
    x[0, 2] = 1e-3
    v[0, 2] = -0.1
    energies = []
    run(rows, x, v, inv, mass * g, dt, 4000, theta, energies)
    start = 0.5 * mass * 0.01 + mass * g * 1e-3
    assert max(energies) <= start * (1.0 + 1e-9), (max(energies), start)


def test_the_plane_moves_with_the_other_side_not_with_the_vertex():
    # springs[:, 5] / k is the other side's speed along the force: a static side (0) gives
    # a plane that stays put whatever the vertex's own velocity
    from dftc_ros.core.collision.contact_springs import spring_planes

    rows, x, v, inv = one_vertex(1e-3, 1e3, 0.1, 1e-3)
    assert rows[C_SPEED, 0] == 0.0
    springs = np.array([[0.0, 0.0, 1.0, 1e3, 0.1, 1e3 * 0.05]])
    v[0, 2] = -0.3
    ids, planes = spring_planes(springs, x)
    load_contact_planes(rows, ids, planes, 0.0, inv)
    assert rows[C_SPEED, 0] == pytest.approx(0.05)
    assert rows[C_PLANE, 0] == pytest.approx(1e-3)   # |s| / k deep at the query state
