"""Tests of the exact dense contact against slow references, analytic cases and python-fcl."""

from dftc_ros.core.collision.exact_contact import (ClosedSurface, coarse_contact_mask,
                                                   dense_contact, intersecting_triangles,
                                                   recall_precision)
from dftc_ros.core.collision.triangle_bvh import build_bvh
from dftc_ros.core.collision.triangle_geometry import triangles_intersect
from dftc_ros.core.errors import MeshError
from dftc_ros.core.mesh import shapes
import numpy as np
import pytest
from reference.naive_collision import (intersecting_triangle_pairs, penetration_depths,
                                       triangles_intersect_sat, winding_numbers)


def random_triangle_pairs(seed, count):
    rng = np.random.default_rng(seed)
    pairs = []
    for k in range(count):
        p = rng.uniform(-1.0, 1.0, size=(3, 3))
        q = rng.uniform(-1.0, 1.0, size=(3, 3)) * rng.uniform(0.2, 1.0)
        kind = k % 4
        if kind == 1:  # exactly coplanar (z = 0.25)
            p[:, 2] = 0.25
            q[:, 2] = 0.25
        elif kind == 2:  # q close to p: many near-misses and shallow crossings
            q = p + rng.normal(scale=0.3, size=(3, 3))
        elif kind == 3:  # a shared corner: touching counts
            q[0] = p[rng.integers(3)]
        pairs.append((p, q))
    return pairs


@pytest.mark.parametrize('seed', range(2))
def test_triangle_test_equals_separating_axis_reference(seed):
    hits = 0
    for p, q in random_triangle_pairs(seed, 1200):
        expected = triangles_intersect_sat(p, q)
        got = triangles_intersect(tuple(p[0]), tuple(p[1]), tuple(p[2]),
                                  tuple(q[0]), tuple(q[1]), tuple(q[2]))
        assert got == expected, (p.tolist(), q.tolist())
        hits += expected
    assert 120 < hits < 1080


def test_degenerate_triangle_never_intersects():
    flat = (0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (2.0, 0.0, 0.0)
    other = (0.5, -1.0, -1.0), (0.5, 1.0, -1.0), (0.5, 0.0, 1.0)
    assert not triangles_intersect(*flat, *other)


def moved(surface, offset, turn=0.0):
    vertices, faces = surface
    c, s = np.cos(turn), np.sin(turn)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return vertices @ rot.T + np.asarray(offset), faces


@pytest.mark.parametrize('offset', [(0.15, 0.02, 0.01), (0.19, 0.0, 0.03), (0.4, 0.0, 0.0)])
def test_triangle_pairs_equal_brute_force(offset):
    va, fa = shapes.blob(0.1, 0.3, seed=1, subdivisions=2)
    vb, fb = moved(shapes.torus(0.08, 0.03, 20, 10), offset, 0.4)
    a = ClosedSurface(va, fa, 'blob')
    b = ClosedSurface(vb, fb, 'torus')
    found = {tuple(p) for p in intersecting_triangles(a, b, capacity=3)}
    assert found == intersecting_triangle_pairs(va, fa, vb, fb)
    if offset[0] < 0.3:
        assert len(found) > 10


def test_triangle_pairs_agree_with_python_fcl():
    fcl = pytest.importorskip('fcl')
    va, fa = shapes.blob(0.1, 0.3, seed=2, subdivisions=3)
    vb, fb = moved(shapes.blob(0.1, 0.25, seed=5, subdivisions=3), (0.16, 0.03, 0.0), 0.3)

    def fcl_object(v, f):
        model = fcl.BVHModel()
        model.beginModel(v.shape[0], f.shape[0])
        model.addSubModel(v, f.astype(np.int32))
        model.endModel()
        return fcl.CollisionObject(model, fcl.Transform())

    request = fcl.CollisionRequest(num_max_contacts=1_000_000, enable_contact=True)
    result = fcl.CollisionResult()
    fcl.collide(fcl_object(va, fa), fcl_object(vb, fb), request, result)
    oracle = {(c.b1, c.b2) for c in result.contacts}
    ours = {tuple(p) for p in intersecting_triangles(ClosedSurface(va, fa), ClosedSurface(vb, fb))}
    assert len(oracle) > 20
    assert ours == oracle


@pytest.mark.parametrize('kind', ['torus', 'blob'])
def test_penetration_depths_equal_reference(kind):
    if kind == 'torus':
        vb, fb = shapes.torus(0.1, 0.04, 24, 12)
    else:
        vb, fb = shapes.blob(0.1, 0.4, seed=3, subdivisions=2)
    rng = np.random.default_rng(4)
    points = rng.uniform(-0.15, 0.15, size=(400, 3)) * [1.0, 1.0, 0.5]
    surface = ClosedSurface(vb, fb, kind)
    distance, closest, face, inside = surface.closest_points(points)
    winding = winding_numbers(points, vb, fb)
    clear = np.abs(winding - 0.5) > 0.1
    assert clear.all()
    np.testing.assert_array_equal(inside, winding > 0.5)
    assert 40 < inside.sum() < 360
    depth = penetration_depths(points, vb, fb)
    np.testing.assert_allclose(np.where(inside, distance, 0.0), depth, rtol=1e-9, atol=1e-12)
    # the closest point lies on the reported face
    tri = vb[fb[face]]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    off_plane = np.einsum('ij,ij->i', closest - tri[:, 0], normal)
    np.testing.assert_allclose(off_plane, 0.0, atol=1e-12)


def box_signed_distance(points, half):
    q = np.abs(points) - half
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    inside = np.minimum(q.max(axis=1), 0.0)
    return outside + inside


def test_signed_distance_of_a_box_is_analytic_at_faces_edges_and_corners():
    half = np.array([0.1, 0.05, 0.05])
    vb, fb = shapes.box(2 * half, resolution=0.025)
    surface = ClosedSurface(vb, fb, 'box')
    rng = np.random.default_rng(8)
    points = rng.uniform(-0.2, 0.2, size=(3000, 3))
    np.testing.assert_allclose(surface.signed_distance(points),
                               box_signed_distance(points, half), atol=1e-12)


def test_refit_follows_deformation_like_a_rebuild():
    va, fa = shapes.blob(0.1, 0.3, seed=7, subdivisions=3)
    vb, fb = moved(shapes.blob(0.1, 0.3, seed=9, subdivisions=3), (0.2, 0.0, 0.0))
    a = ClosedSurface(va, fa)
    b = ClosedSurface(vb, fb)
    refit_pairs = []
    for step in range(1, 4):
        squash = va * [1.0 + 0.15 * step, 1.0, 1.0 - 0.05 * step]
        a.update(squash)
        fresh = ClosedSurface(squash, fa)
        pairs = intersecting_triangles(a, b)
        np.testing.assert_array_equal(pairs, intersecting_triangles(fresh, b))
        refit_pairs.append(pairs.shape[0])
        tri = squash[fa[a.bvh.order]]
        leaf_of = np.repeat(np.arange(a.bvh.left.shape[0]), 1)
        assert leaf_of.size and np.all(a.bvh.lower[0] <= tri.min(axis=(0, 1)))
        contact = dense_contact(a, b)
        expected = penetration_depths(squash, vb, fb)
        np.testing.assert_allclose(contact.depth_a, expected, rtol=1e-9, atol=1e-12)
    assert refit_pairs[0] < refit_pairs[-1]


def test_bvh_boxes_contain_their_triangles():
    vertices, faces = shapes.blob(0.1, 0.3, seed=11, subdivisions=3)
    bvh = build_bvh(vertices, faces.astype(np.int32), leaf_size=3)
    tri = vertices[faces]
    covered = np.zeros(faces.shape[0], dtype=int)
    for node in range(bvh.left.shape[0]):
        if bvh.left[node] >= 0:
            for child in (bvh.left[node], bvh.right[node]):
                assert child > node
                assert np.all(bvh.lower[node] <= bvh.lower[child])
                assert np.all(bvh.upper[node] >= bvh.upper[child])
            continue
        assert 1 <= bvh.count[node] <= 3
        members = bvh.order[bvh.start[node]:bvh.start[node] + bvh.count[node]]
        covered[members] += 1
        assert np.all(bvh.lower[node] <= tri[members].min(axis=(0, 1)))
        assert np.all(bvh.upper[node] >= tri[members].max(axis=(0, 1)))
    assert np.all(covered == 1)


def test_dense_contact_regions_and_force_directions():
    va, fa = shapes.sphere(0.1, 3)
    vb, fb = moved(shapes.sphere(0.1, 3), (0.17, 0.0, 0.0))
    a = ClosedSurface(va, fa)
    b = ClosedSurface(vb, fb)
    contact = dense_contact(a, b)
    assert contact.in_contact
    assert contact.max_depth == pytest.approx(0.03, rel=0.1)  # 0.1 - (0.17 - 0.1)
    assert np.all(va[contact.touching_a, 0] > 0.05)
    assert np.all(vb[contact.touching_b, 0] < 0.12)
    force_a, force_b = contact.penalty_forces(1e6, a.vertex_areas(), b.vertex_areas())
    assert force_a[0] < 0.0 < force_b[0]
    np.testing.assert_allclose(force_a, -force_b, rtol=0.05, atol=1e-9 * abs(force_a[0]))
    far = ClosedSurface(*moved(shapes.sphere(0.1, 3), (0.5, 0.0, 0.0)))
    apart = dense_contact(a, far)
    assert not apart.in_contact and apart.max_depth == 0.0


def test_open_or_broken_surfaces_are_refused():
    vertices, faces = shapes.sphere(0.1, 1)
    with pytest.raises(MeshError, match='exactly 2'):
        ClosedSurface(vertices, faces[1:], 'open sphere')
    surface = ClosedSurface(vertices, faces, 'sphere')
    broken = vertices.copy()
    broken[3, 0] = np.inf
    with pytest.raises(MeshError, match='vertex 3 is not finite'):
        surface.update(broken)
    with pytest.raises(MeshError, match='keep their shape'):
        surface.update(vertices[:-1])


def test_coarse_mask_and_scores():
    touching = np.array([True, False, True, False])
    links = np.array([[0, 1, 2], [2, 3, 4], [4, 5, 0], [6, 6, 6]])
    mask = coarse_contact_mask(touching, links, 8)
    np.testing.assert_array_equal(np.nonzero(mask)[0], [0, 1, 2, 4, 5])
    nearest = coarse_contact_mask(touching, np.array([7, 1, 3, 2]), 8)
    np.testing.assert_array_equal(np.nonzero(nearest)[0], [3, 7])
    predicted = np.array([1, 1, 0, 0], dtype=bool)
    recall, precision = recall_precision(predicted, np.array([1, 0, 1, 0], dtype=bool))
    assert (recall, precision) == (0.5, 0.5)
    assert recall_precision(np.zeros(3, bool), np.zeros(3, bool)) == (1.0, 1.0)
    assert recall_precision(np.ones(3, bool), np.zeros(3, bool)) == (1.0, 0.0)
