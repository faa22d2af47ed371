from dftc_ros.core.mesh.shapes import make_shape
from dftc_ros.core.mesh.winding import build_winding_tree, inside_mask, winding_numbers
import numpy as np
from reference.naive_winding import winding_number


def _torus():
    return make_shape('torus')


def test_kernel_matches_the_numpy_reference():
    v, f = _torus()
    rng = np.random.default_rng(3)
    points = rng.uniform(-0.1, 0.1, size=(40, 3))
    got = winding_numbers(v, f, points, exact=True)
    want = [winding_number(v, f, p) for p in points]
    np.testing.assert_allclose(got, want, atol=1e-9)


def test_closed_surface_gives_one_inside_and_zero_outside():
    v, f = _torus()
    rng = np.random.default_rng(4)
    points = rng.uniform(v.min(axis=0) * 1.3, v.max(axis=0) * 1.3, size=(2000, 3))
    w = winding_numbers(v, f, points, exact=True)
    # a closed surface: every number is 0 or 1 (away from the surface itself)
    assert np.all((np.abs(w) < 1e-6) | (np.abs(w - 1.0) < 1e-6))
    assert 0 < np.count_nonzero(w > 0.5) < points.shape[0]


def test_clustered_answer_agrees_with_the_exact_sum_and_the_inside_test():
    v, f = make_shape('blob')
    rng = np.random.default_rng(5)
    points = rng.uniform(v.min(axis=0) * 1.5, v.max(axis=0) * 1.5, size=(3000, 3))
    exact = winding_numbers(v, f, points, exact=True)
    fast = winding_numbers(v, f, points, tree=build_winding_tree(v, f))
    assert np.max(np.abs(fast - exact)) < 0.02
    np.testing.assert_array_equal(inside_mask(v, f, points), exact > 0.5)


def test_open_surface_with_a_hole_still_separates_inside_from_outside():
    v, f = make_shape('blob')
    # cut a hole: drop every triangle touching the top cap
    top = v[:, 2] > 0.8 * v[:, 2].max()
    keep = ~np.any(top[f], axis=1)
    assert keep.sum() < f.shape[0]
    rng = np.random.default_rng(6)
    points = rng.uniform(v.min(axis=0) * 1.4, v.max(axis=0) * 1.4, size=(2000, 3))
    closed = winding_numbers(v, f, points, exact=True) > 0.5
    opened = inside_mask(v, f[keep], points)
    # away from the hole the answer is unchanged
    far = points[:, 2] < 0.4 * v[:, 2].max()
    np.testing.assert_array_equal(opened[far], closed[far])
    assert np.mean(opened == closed) > 0.97


def test_two_overlapping_shells_count_their_union_as_inside():
    v, f = make_shape('blob')
    shift = np.array([0.6 * np.ptp(v[:, 0]), 0.0, 0.0])
    vv = np.concatenate([v, v + shift])
    ff = np.concatenate([f, f + v.shape[0]])
    rng = np.random.default_rng(7)
    lo, hi = vv.min(axis=0), vv.max(axis=0)
    points = rng.uniform(lo, hi, size=(2000, 3))
    in_a = winding_numbers(v, f, points, exact=True) > 0.5
    in_b = winding_numbers(v + shift, f, points, exact=True) > 0.5
    np.testing.assert_array_equal(inside_mask(vv, ff, points), in_a | in_b)
