"""Per-vertex contact springs of a response (collision.contact_springs)."""

from dftc_ros.core.collision.contact_springs import (contact_springs,
                                                     contact_springs_reference,
                                                     SPRING_FIELDS, spring_planes)
from dftc_ros.core.collision.response import penalty_response
from dftc_ros.core.collision.traversal import Traverser, TreeSet
import numpy as np
import pytest
from reference.naive_collision import blob_tree


def two_blobs():
    trees, coarse = [], []
    for k, offset in enumerate([(0.0, 0.0, 0.0), (0.12, 0.01, 0.0)]):
        tree, vertices = blob_tree(3 + k, offset, 4, 3)
        trees.append(tree)
        coarse.append(vertices)
    trees = TreeSet(trees, [c.shape[0] for c in coarse])
    return trees, coarse, Traverser(trees).run([[0, 1]])


def springs_of(trees, response, stiffness, damping, velocities, inverse, limits):
    packed = trees.packed
    count = int(packed.vertex_offsets[-1])
    out = np.zeros((count, SPRING_FIELDS))
    weights = np.zeros(packed.assoc_vertices.shape[0])
    for s in range(trees.sphere_count):
        start, stop = packed.assoc_start[s], packed.assoc_start[s + 1]
        weights[start:stop] = 1.0 / (stop - start)
    args = (response.contacts, response.depth, response.normal, np.array([stiffness]),
            np.array([damping]), packed.assoc_start, packed.assoc_vertices, weights,
            inverse, limits, velocities)
    touched = contact_springs(*args, np.zeros(count), out)
    return out, contact_springs_reference(*args, count), touched


@pytest.mark.parametrize('auto', [False, True])
def test_springs_match_the_reference_and_the_plain_penalty(auto):
    trees, coarse, traversal = two_blobs()
    rng = np.random.default_rng(2)
    velocities = [rng.normal(scale=0.2, size=c.shape) for c in coarse]
    joined = np.concatenate(velocities)
    k, c = 300.0, 0.4
    inverse = np.full(trees.sphere_count, 5.0) if auto else np.zeros(0)
    limits = np.array([1e-3, 10.0, 3e-3, 0.6, 1.0 if auto else 0.0])
    response = penalty_response(trees, traversal, coarse, k, c, coarse_velocities=velocities)
    assert response.contacts.shape[0] > 3
    springs, reference, touched = springs_of(trees, response, k, c, joined, inverse, limits)
    np.testing.assert_allclose(springs, reference, rtol=1e-10, atol=1e-14)
    assert touched == int((springs[:, 3] > 0).sum()) and touched > 0
    # the spring and damping forces are the averaged plain penalty k d + c u (no held cap)
    if not auto:
        plain = penalty_response(trees, traversal, coarse, k, 0.0).vertex_forces
        np.testing.assert_allclose(springs[:, :3], plain, rtol=1e-9, atol=1e-12)
    # equal and opposite: the springs push the two bodies apart with zero net force
    net = springs[:, :3].sum(axis=0)
    assert np.abs(net).max() < 1e-9 * np.abs(springs[:, :3]).sum()


def test_no_contact_no_spring():
    trees, coarse, traversal = two_blobs()
    response = penalty_response(trees, traversal, coarse, 100.0)
    empty = response._replace(contacts=response.contacts[:0], depth=response.depth[:0],
                              normal=response.normal[:0])
    count = int(trees.packed.vertex_offsets[-1])
    springs, reference, touched = springs_of(trees, empty, 100.0, 0.0, np.zeros((count, 3)),
                                             np.zeros(0), np.zeros(5))
    assert touched == 0 and not springs.any() and not reference.any()


def test_spring_planes_give_back_the_spring_force_at_the_query_state():
    trees, coarse, traversal = two_blobs()
    response = penalty_response(trees, traversal, coarse, 300.0)
    count = int(trees.packed.vertex_offsets[-1])
    rng = np.random.default_rng(5)
    velocities = rng.normal(scale=0.1, size=(count, 3))
    springs, _, touched = springs_of(trees, response, 300.0, 0.2, velocities, np.zeros(0),
                                     np.zeros(5))
    positions = np.concatenate(coarse)
    ids, planes = spring_planes(springs, positions)
    assert ids.dtype == np.int32 and ids.shape[0] == touched == planes.shape[0]
    stiffness = np.linalg.norm(planes[:, :3], axis=1)
    normal = planes[:, :3] / stiffness[:, None]
    depth = planes[:, 3] - np.einsum('ij,ij->i', normal, positions[ids])
    # at the query state the plane pushes with the spring force k d n, damping and speed kept
    np.testing.assert_allclose((stiffness * depth)[:, None] * normal, springs[ids, :3],
                               rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(stiffness, springs[ids, 3], rtol=1e-12)
    np.testing.assert_allclose(planes[:, 4], springs[ids, 4], rtol=1e-12)
    np.testing.assert_allclose(planes[:, 5] * stiffness, springs[ids, 5], rtol=1e-9,
                               atol=1e-12)
    without = np.setdiff1d(np.arange(count), ids)
    assert not springs[without, 3].any()
