"""The rigid tree update kernel against the numpy Kabsch reference (core/plan.fit_rigid_pose)."""

from dftc_ros.core.collision.rigid_update import move_rigid_tree
from dftc_ros.core.physics.rigid import quaternion_to_matrix
from dftc_ros.core.plan import fit_rigid_pose
import numpy as np
import pytest


def _reference(rest, current, rest_centers):
    rotation, origin = fit_rigid_pose(rest, current)
    return rest_centers @ rotation.T + origin


@pytest.mark.parametrize('seed', range(5))
def test_moved_centres_equal_the_numpy_fit_for_exact_and_noisy_poses(seed):
    rng = np.random.default_rng(seed)
    rest = rng.normal(size=(40, 3)) * 0.05
    rest_centers = rng.normal(size=(120, 3)) * 0.05
    q = rng.normal(size=4)
    rotation = quaternion_to_matrix(q / np.linalg.norm(q))
    current = rest @ rotation.T + rng.normal(size=3)
    if seed % 2:
        current = current + rng.normal(size=current.shape) * 1e-3  # not exactly rigid
    centers = np.full_like(rest_centers, np.nan)
    move_rigid_tree(rest, current, rest_centers, centers)
    np.testing.assert_allclose(centers, _reference(rest, current, rest_centers),
                               rtol=0, atol=1e-12)
    if not seed % 2:  # an exact rigid motion is recovered exactly
        np.testing.assert_allclose(centers, rest_centers @ rotation.T
                                   + (current - rest @ rotation.T)[0], rtol=0, atol=1e-12)


def test_a_mirrored_state_gives_a_rotation_not_a_reflection():
    rng = np.random.default_rng(7)
    rest = rng.normal(size=(30, 3))
    mirrored = rest * np.array([1.0, 1.0, -1.0])  # no rotation maps rest onto it exactly
    rest_centers = rng.normal(size=(10, 3))
    centers = np.empty_like(rest_centers)
    move_rigid_tree(rest, mirrored, rest_centers, centers)
    np.testing.assert_allclose(centers, _reference(rest, mirrored, rest_centers), atol=1e-12)
    # distances between centres are kept (a rotation), which a reflection would also keep,
    # so check the handedness of three moved centres instead
    before = np.linalg.det(rest_centers[1:4] - rest_centers[0])
    after = np.linalg.det(centers[1:4] - centers[0])
    assert np.sign(before) == np.sign(after)
