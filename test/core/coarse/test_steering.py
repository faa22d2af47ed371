"""Tests of dftc_ros.core.coarse.steering: rigid links (Eq. 1-10) and barycentric embedding."""

from dftc_ros.core.coarse import steering
from dftc_ros.core.coarse.tet_grid import boundary_vertices, box_tet_mesh
from dftc_ros.core.errors import PreparationError
import numpy as np
import pytest
from reference import naive_steering
from scipy.spatial.transform import Rotation


def coarse_box():
    rest, tets = box_tet_mesh((0.12, 0.1, 0.08), (3, 3, 2), origin=(-0.06, -0.05, -0.04))
    return rest, tets, boundary_vertices(tets)


def dense_points(count=400, seed=0, scale=1.0):
    """Return points on and around a bumpy surface near the box boundary."""
    rng = np.random.default_rng(seed)
    directions = rng.standard_normal((count, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    box = np.array([0.06, 0.05, 0.04])
    on_box = directions / np.max(np.abs(directions) / box, axis=1, keepdims=True)
    return scale * (on_box + 0.004 * rng.standard_normal((count, 3)))


def smooth_deformation(points):
    """Return the points bent and twisted: a smooth map that is not affine."""
    x, y, z = points.T
    angle = 3.0 * z
    return np.column_stack([x * np.cos(angle) - y * np.sin(angle) + 2.0 * z * z,
                            x * np.sin(angle) + y * np.cos(angle),
                            z + 3.0 * x * x])


def test_rest_positions_are_reproduced_to_round_off():
    coarse, _, surface = coarse_box()
    dense = dense_points()
    links = steering.bind_rigid_links(dense, coarse, surface)
    out, degenerate = steering.steer_rigid_links(links, coarse)
    assert degenerate == 0
    assert np.max(np.abs(out - dense)) < 1e-15 * 10
    assert np.allclose(links.weights.sum(axis=1), 1.0, rtol=0, atol=1e-15)
    assert np.all(links.weights > 0)


def test_rigid_motion_moves_the_dense_mesh_rigidly():
    coarse, _, surface = coarse_box()
    dense = dense_points()
    links = steering.bind_rigid_links(dense, coarse, surface)
    for seed in range(3):
        rotation = Rotation.random(random_state=seed).as_matrix()
        shift = np.array([0.5, -1.0, 2.0]) * seed
        out, _ = steering.steer_rigid_links(links, coarse @ rotation.T + shift)
        assert np.max(np.abs(out - (dense @ rotation.T + shift))) < 1e-14 * 10


def test_matches_the_literal_equations_under_deformation():
    coarse, _, surface = coarse_box()
    dense = dense_points(150, seed=1)
    links = steering.bind_rigid_links(dense, coarse, surface)
    deformed = smooth_deformation(coarse)
    ours, _ = steering.steer_rigid_links(links, deformed)
    closest = 0
    for n, p in enumerate(dense):
        ids = list(links.triples[links.vertex_triple[n]])
        if links.choice_rank[n] == 0:  # the three closest, closest first (as printed)
            assert ids == naive_steering.closest_three(p, coarse, surface)
            closest += 1
        link = naive_steering.bind_vertex(p, *coarse[ids])
        ref = naive_steering.steer_vertex(*deformed[ids], *link)
        assert np.max(np.abs(ours[n] - ref)) < 1e-13
    assert closest > 0.8 * len(dense)


def test_link_lengths_never_change():
    coarse, _, surface = coarse_box()
    dense = dense_points()
    links = steering.bind_rigid_links(dense, coarse, surface)
    lengths = steering.link_lengths(links)
    for deformed in (smooth_deformation(coarse), coarse * np.array([2.0, 0.5, 1.0])):
        out, _ = steering.steer_rigid_links(links, deformed)
        q = deformed[links.triples[links.vertex_triple]]
        origin = np.einsum('ni,nij->nj', links.weights, q)
        assert np.allclose(np.linalg.norm(out - origin, axis=1), lengths, rtol=1e-12,
                           atol=1e-15)


def test_degenerate_triples_are_replaced():
    # Surface vertices on a line plus two off the line: the three nearest to p are collinear.
    line = np.array([[0.0, 0, 0], [0.01, 0, 0], [0.02, 0, 0], [0.03, 0, 0]])
    off = np.array([[0.01, 0.05, 0.0], [0.02, 0.0, 0.05]])
    coarse = np.vstack([line, off])
    p = np.array([[0.012, 0.001, 0.001]])
    links = steering.bind_rigid_links(p, coarse, np.arange(len(coarse)))
    assert links.choice_rank[0] > 0
    chosen = coarse[links.triples[links.vertex_triple[0]]]
    assert steering.triangle_quality(*chosen) >= 0.05
    out, _ = steering.steer_rigid_links(links, coarse)
    assert np.allclose(out, p, atol=1e-16)
    with pytest.raises(PreparationError, match='collinear'):
        steering.bind_rigid_links(p, line, np.arange(len(line)))


def test_a_crushed_triple_falls_back_without_nan():
    coarse, _, surface = coarse_box()
    dense = dense_points(100)
    links = steering.bind_rigid_links(dense, coarse, surface)
    flat = coarse.copy()
    flat[:, 2] = 0.0
    flat[:, 1] = 0.0  # everything on a line: every triple degenerate
    out, degenerate = steering.steer_rigid_links(links, flat)
    assert degenerate == len(links.triples)
    assert np.all(np.isfinite(out))


def test_barycentric_embedding():
    coarse, tets, _ = coarse_box()
    dense = dense_points(200, seed=2)
    embedding = steering.bind_barycentric(dense, coarse, tets)
    assert np.allclose(embedding.weights.sum(axis=1), 1.0)
    for n in range(0, len(dense), 7):
        tet, weights = naive_steering.barycentric_brute_force(dense[n], coarse, tets)
        ours = embedding.weights[n]
        assert ours.min() == pytest.approx(weights.min(), abs=1e-12)  # same best score
        assert embedding.inside[n] == (weights.min() >= -1e-12)
    assert np.max(np.abs(steering.steer_embedded(embedding, coarse) - dense)) < 1e-15 * 10
    rotation = Rotation.random(random_state=4).as_matrix()
    moved = steering.steer_embedded(embedding, coarse @ rotation.T + 1.0)
    assert np.max(np.abs(moved - (dense @ rotation.T + 1.0))) < 1e-14 * 10
    inner = np.array([[0.0, 0.0, 0.0], [0.01, 0.02, -0.01]])
    assert steering.bind_barycentric(inner, coarse, tets).inside.all()


def test_both_embeddings_follow_a_smooth_bend():
    # Under a smooth bend both reproduce the exactly mapped points approximately (the error
    # is of the order of the coarse cell size times the curvature, ~1 cm here).
    coarse, tets, surface = coarse_box()
    dense = dense_points(300, seed=3)
    exact = smooth_deformation(dense)
    links = steering.bind_rigid_links(dense, coarse, surface)
    linked, _ = steering.steer_rigid_links(links, smooth_deformation(coarse))
    embedding = steering.bind_barycentric(dense, coarse, tets)
    embedded = steering.steer_embedded(embedding, smooth_deformation(coarse))
    link_error = np.linalg.norm(linked - exact, axis=1)
    bary_error = np.linalg.norm(embedded - exact, axis=1)
    assert np.all(np.isfinite(link_error)) and np.all(np.isfinite(bary_error))
    assert np.median(link_error) < 0.02 and np.median(bary_error) < 0.02


def test_bad_inputs_are_refused():
    coarse, tets, surface = coarse_box()
    with pytest.raises(PreparationError, match='surface vertex'):
        steering.bind_rigid_links(dense_points(5), coarse, surface[:2])
    with pytest.raises(PreparationError, match='NaN'):
        steering.bind_rigid_links(np.full((2, 3), np.nan), coarse, surface)
    with pytest.raises(PreparationError, match='shape'):
        steering.bind_barycentric(np.zeros((3, 2)), coarse, tets)
