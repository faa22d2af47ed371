"""Tests of dftc_ros.core.physics.rigid: mass properties, free motion, ground contact."""

from dftc_ros.core.coarse.tet_grid import boundary_vertices, box_tet_mesh
from dftc_ros.core.errors import DftcError
from dftc_ros.core.physics.ground import GroundPlane
from dftc_ros.core.physics.rigid import mass_properties, quaternion_to_matrix, RigidBody
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

SIZE = np.array([0.2, 0.1, 0.06])


def box(cells=(2, 2, 2), origin=(0.0, 0.0, 0.0)):
    return box_tet_mesh(SIZE, cells, origin)


def test_mass_properties_of_a_box_are_exact():
    rest, tets = box((3, 2, 2), origin=(0.3, -0.1, 0.2))
    props = mass_properties(rest, tets, 800.0)
    a, b, c = SIZE
    mass = 800.0 * a * b * c
    assert props.mass == pytest.approx(mass, rel=1e-12)
    assert np.allclose(props.center, np.array([0.3, -0.1, 0.2]) + SIZE / 2, atol=1e-15)
    expected = mass / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    assert np.allclose(props.inertia, expected, rtol=1e-12, atol=1e-15 * mass)


def test_free_fall_and_pose():
    rest, tets = box()
    rotation = Rotation.from_rotvec([0.2, -0.5, 1.0])
    q = rotation.as_quat()  # x, y, z, w
    body = RigidBody(rest, tets, 800.0, position=(1.0, 2.0, 3.0), orientation=q,
                     linear_velocity=(0.5, 0.0, 0.0))
    assert np.allclose(body.positions, rest @ rotation.as_matrix().T + [1.0, 2.0, 3.0])
    start = body.center.copy()
    for _ in range(100):
        assert body.step(0.01).ok
    t = 1.0
    # semi-implicit Euler: x_n = x_0 + v0 t - g dt^2 n (n + 1) / 2
    expected = start + np.array([0.5 * t, 0.0, -9.81 * 0.01 ** 2 * 100 * 101 / 2])
    assert np.allclose(body.center, expected, atol=1e-12)
    assert np.allclose(quaternion_to_matrix(body.orientation), rotation.as_matrix(),
                       atol=1e-12)
    position, orientation = body.pose
    assert np.allclose(body.positions, rest @ quaternion_to_matrix(orientation).T + position)


def test_torque_free_spin_conserves_angular_momentum_and_energy():
    rest, tets = box()
    body = RigidBody(rest, tets, 800.0, gravity=(0, 0, 0),
                     angular_velocity=(3.0, 0.2, 5.0))  # near the unstable middle axis
    momentum = body.angular_momentum.copy()
    energy = body.energy()
    distances = np.linalg.norm(body.positions[:, None] - body.positions[None], axis=2)
    for _ in range(500):
        body.step(1e-3)
    assert np.allclose(body.angular_momentum, momentum, rtol=0, atol=1e-15)
    assert body.energy() == pytest.approx(energy, rel=2e-3)
    moved = np.linalg.norm(body.positions[:, None] - body.positions[None], axis=2)
    assert np.allclose(moved, distances, atol=1e-12)  # still rigid
    assert np.linalg.norm(body.orientation) == pytest.approx(1.0, abs=1e-12)


def test_vertex_forces_give_force_and_torque():
    rest, tets = box()
    body = RigidBody(rest, tets, 800.0, gravity=(0, 0, 0))
    forces = np.zeros_like(rest)
    forces[0] = [0.0, 0.0, 2.0]
    arm = rest[0] - body.properties.center
    body.step(1e-3, forces)
    assert np.allclose(body.linear_velocity, forces[0] * 1e-3 / body.mass)
    assert np.allclose(body.angular_momentum, np.cross(arm, forces[0]) * 1e-3)
    with pytest.raises(DftcError, match='external_forces'):
        body.step(1e-3, np.zeros((3, 3)))


def test_drop_on_the_ground_settles_without_blowing_up():
    rest, tets = box(origin=(0.0, 0.0, 0.05))
    ground = GroundPlane(0.0, 2e4, 20.0)
    body = RigidBody(rest, tets, 800.0, ground=ground, surface_vertices=boundary_vertices(tets),
                     orientation=Rotation.from_rotvec([0.3, 0.2, 0.0]).as_quat(),
                     position=(0.0, 0.0, 0.03))
    start = body.energy()
    for _ in range(600):
        report = body.step(2e-3)
        assert report.ok
    assert body.energy() < start
    speed = np.linalg.norm(body.linear_velocity)
    assert speed < 0.05 and np.linalg.norm(body.angular_velocity) < 0.5
    lowest = body.positions[:, 2].min()
    assert -0.01 < lowest < 0.0  # resting on the springs


def test_bad_orientation_is_refused():
    rest, tets = box()
    with pytest.raises(DftcError, match='unit quaternion'):
        RigidBody(rest, tets, 800.0, orientation=(0.0, 0.0, 0.0, 2.0))
