from dftc_ros.core.mesh.shapes import make_shape
from dftc_ros.core.spheretree import distance_field, mesh_query
import numpy as np
import pytest
from reference import naive_spheretree


@pytest.mark.parametrize('kind', ['torus', 'blob', 'box'])
def test_signed_distance_matches_brute_force(kind):
    vertices, faces = make_shape(kind)
    q = mesh_query.build_mesh_query(vertices, faces)
    rng = np.random.default_rng(3)
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    span = hi - lo
    far = rng.uniform(lo - 0.3 * span, hi + 0.3 * span, size=(40, 3))
    near = vertices[rng.integers(vertices.shape[0], size=40)] + rng.normal(
        scale=0.02 * span.max(), size=(40, 3))
    points = np.vstack([far, near])
    expected = naive_spheretree.signed_distance(vertices, faces, points)
    got = mesh_query.signed_distance(q, points)
    assert np.allclose(got, expected, rtol=0, atol=1e-12)
    assert (got < 0).any() and (got > 0).any()


def test_closest_points_lie_on_their_faces():
    vertices, faces = make_shape('blob')
    q = mesh_query.build_mesh_query(vertices, faces)
    points = np.random.default_rng(0).normal(scale=0.15, size=(50, 3))
    closest, face = mesh_query.closest_points(q, points)
    corners = vertices[faces[face]]
    normal = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    assert np.allclose(np.einsum('ij,ij->i', closest - corners[:, 0], normal), 0, atol=1e-12)
    assert np.allclose(np.linalg.norm(closest - points, axis=1),
                       np.abs(mesh_query.signed_distance(q, points)), atol=1e-12)


def test_folded_surface_sign_follows_the_winding_number():
    # a cube whose top face is pushed down through the bottom: a fold, where the nearest
    # face's normal points the wrong way for points inside the pocket
    vertices, faces = make_shape('box', extents=(0.2, 0.2, 0.2), resolution=0.05)
    top = vertices[:, 2] > 0.099
    middle = top & (np.abs(vertices[:, 0]) < 0.06) & (np.abs(vertices[:, 1]) < 0.06)
    folded = vertices.copy()
    folded[middle, 2] = -0.15
    q = mesh_query.build_mesh_query(folded, faces)
    points = np.array([[0.0, 0.0, -0.12], [0.0, 0.0, 0.05], [0.08, 0.08, 0.05],
                       [0.0, 0.0, -0.2], [0.3, 0.0, 0.0]])
    expected = naive_spheretree.signed_distance(folded, faces, points)
    assert np.array_equal(np.sign(mesh_query.signed_distance(q, points)), np.sign(expected))


def test_distance_grid_approximates_exact_distance():
    vertices, faces = make_shape('blob')
    q = mesh_query.build_mesh_query(vertices, faces)
    g = distance_field.make_distance_grid(vertices, cells=96)
    rng = np.random.default_rng(5)
    points = vertices[rng.integers(vertices.shape[0], size=300)] + rng.normal(
        scale=0.01, size=(300, 3))
    far = rng.normal(scale=0.5, size=(50, 3))
    exact = mesh_query.signed_distance(q, np.vstack([points, far]))
    approx = distance_field.grid_signed_distances(q, g, np.vstack([points, far]))
    h = g.frame[3]
    assert np.abs(approx[:300] - exact[:300]).max() < 0.5 * h
    assert np.abs(approx[300:] - exact[300:]).max() < 0.5 * g.frame[7]
    assert np.all(np.sign(approx[300:]) == np.sign(exact[300:]))
