"""The tree builder's fast kernels against plain numpy / Python references.

Each shortcut (filtered memberships, bounded sphere errors, neighbour-helped distance nodes,
Delaunay poles, hull-vertex growths, capped tables) must give what the plain computation gives.
"""

from dftc_ros.core.mesh.mesh_io import load_shape
from dftc_ros.core.spheretree.distance_field import grid_signed_distances, \
    grid_sphere_error_bounded, grid_sphere_error_refined, make_distance_grid
from dftc_ros.core.spheretree.medial_axis import circumcenters, inner_poles, REFINE_ROUNDS, \
    REFINE_STEP
from dftc_ros.core.spheretree.medial_cover import ball_members, filter_members, \
    lazy_greedy_cover, lazy_greedy_ranges, member_distances, point_cells
from dftc_ros.core.spheretree.medial_link import _csr, growth_matrix, hull_members
from dftc_ros.core.spheretree.medial_refit import _cover_radius, optimise_center
from dftc_ros.core.spheretree.mesh_query import build_mesh_query, signed_distance
from dftc_ros.core.spheretree.sampling import sample_surface, sphere_directions
import numpy as np
import pytest


def _ball_sets(points, centers, radii):
    d2 = ((points[None, :, :] - centers[:, None, :]) ** 2).sum(axis=2)
    return [set(np.flatnonzero(row <= r * r)) if r > 0 else set()
            for row, r in zip(d2, radii)]


def _lists(cells, centers, radii):
    return ball_members(cells.points, cells.cell_start, cells.cell_items, cells.origin,
                        cells.h, cells.dims, centers, radii)


def test_filtered_stored_lists_are_the_smaller_balls():
    rng = np.random.default_rng(3)
    points = rng.random((3000, 3))
    centers = rng.random((60, 3))
    outer = rng.uniform(0.05, 0.3, 60)
    outer[:3] = -1.0   # over budget: no points
    cells = point_cells(points, 12)
    start, members = _lists(cells, centers, outer)
    d2 = member_distances(points, centers, start, members)
    np.testing.assert_allclose(
        d2, ((points[members] - np.repeat(centers, np.diff(start), axis=0)) ** 2).sum(axis=1))
    inner = outer * rng.uniform(0.0, 1.0, 60)
    inner[5] = -1.0
    small_start, small = filter_members(start, members, d2, inner)
    direct_start, direct = _lists(cells, centers, inner)
    np.testing.assert_array_equal(small_start, direct_start)
    np.testing.assert_array_equal(small, direct)   # same points, same order
    expected = _ball_sets(points, centers, inner)
    for c in range(60):
        assert set(small[small_start[c]:small_start[c + 1]]) == expected[c], c


def test_ball_lists_scan_only_reached_cells_and_keep_the_cell_order():
    """Balls nearly inscribed in a shell (a smooth shape's poles) and balls off the grid."""
    rng = np.random.default_rng(11)
    shell = rng.normal(size=(4000, 3))
    shell *= (1.0 + 0.2 * rng.random(4000))[:, None] / np.linalg.norm(shell, axis=1)[:, None]
    centers = np.concatenate([rng.normal(0.0, 0.05, (40, 3)), rng.uniform(-2.5, 2.5, (40, 3))])
    radii = np.concatenate([rng.uniform(0.95, 1.25, 40), rng.uniform(0.0, 1.5, 40)])
    radii[::9] = -1.0
    for per_side in (6, 17, 48):
        cells = point_cells(shell, per_side)
        start, members = _lists(cells, centers, radii)
        for c in range(centers.shape[0]):
            d2 = ((cells.points - centers[c]) ** 2).sum(axis=1)
            expected = cells.cell_items[np.flatnonzero(d2 <= radii[c] ** 2)] \
                if radii[c] > 0 else np.zeros(0, dtype=np.int64)
            np.testing.assert_array_equal(members[start[c]:start[c + 1]], expected)


def _replay_is_greedy(sets, n, chosen, count):
    """Every pick has the largest gain of all candidates at its step (exact greedy)."""
    covered = np.zeros(n, dtype=bool)
    for c in chosen[:count]:
        gains = [len([p for p in s if not covered[p]]) for s in sets]
        assert gains[c] == max(gains) > 0
        covered[list(sets[c])] = True
    assert covered.all()


def test_greedy_cover_is_an_exact_greedy_and_ranges_match_lists():
    rng = np.random.default_rng(5)
    points = rng.random((800, 3))
    centers = points.copy()   # every point is a candidate centre: a cover exists
    radii = rng.uniform(0.1, 0.3, 800)
    cells = point_cells(points, 8)
    start, members = _lists(cells, centers, radii)
    chosen, count = lazy_greedy_cover(start, members, 800, 800)
    assert count < 100
    _replay_is_greedy(_ball_sets(points, centers, radii), 800, chosen, count)
    same = lazy_greedy_ranges(start[:-1].copy(), start[1:].copy(), members, 800, 800)
    np.testing.assert_array_equal(same[0], chosen)
    # too small a limit is reported as limit + 1, and so are points in no set
    assert lazy_greedy_cover(start, members, 800, 5)[1] == 6
    empty = np.zeros(4, dtype=np.int64)
    assert lazy_greedy_cover(empty, np.zeros(0, dtype=np.int64), 5, 3)[1] == 4


@pytest.fixture(scope='module')
def blob():
    dense = load_shape('blob')
    q = build_mesh_query(dense.vertices, dense.faces)
    return dense, q


def test_grid_nodes_are_exact_signed_distances(blob):
    dense, q = blob
    g = make_distance_grid(dense.vertices, 40)
    points, _ = sample_surface(dense.vertices, dense.faces, 3000, 0, seed=1)
    rng = np.random.default_rng(2)
    extent = float(np.ptp(dense.vertices, axis=0).max())
    grid_signed_distances(q, g, points + rng.normal(0.0, 0.08 * extent, points.shape))
    for values, slot in ((g.fine, 0), (g.coarse, 1)):
        origin, h = g.frame[4 * slot:4 * slot + 3], g.frame[4 * slot + 3]
        nx, ny, nz = g.dims[3 * slot:3 * slot + 3]
        done = np.flatnonzero(~np.isnan(values))
        assert done.size > 100
        ijk = np.column_stack(np.unravel_index(done, (nx, ny, nz)))
        exact = signed_distance(q, origin + ijk * h)
        np.testing.assert_allclose(values[done], exact, rtol=0, atol=1e-12)


def _plain_pattern_search(q, g, directions, points, members, center, max_evals, tie):
    """optimise_center with every trial's error computed in full (the reference)."""
    c = center.copy()
    r = _cover_radius(points, members, c[0], c[1], c[2])
    e = grid_sphere_error_refined(q, g, directions, c[0], c[1], c[2], r, REFINE_STEP,
                                  REFINE_ROUNDS)
    best, step, min_step, evals = e + tie * r, 0.25 * r + 1e-12, 2e-3 * r, 1
    while step > min_step and evals < max_evals:
        improved = False
        for axis in range(3):
            for sign in (-1.0, 1.0):
                trial = c.copy()
                trial[axis] += sign * step
                rr = _cover_radius(points, members, trial[0], trial[1], trial[2])
                ee = grid_sphere_error_refined(q, g, directions, trial[0], trial[1],
                                               trial[2], rr, REFINE_STEP, REFINE_ROUNDS)
                evals += 1
                if ee + tie * rr < best:
                    best, c, r, e, improved = ee + tie * rr, trial, rr, ee, True
        if not improved:
            step *= 0.5
    return c, r, e


def test_bounded_errors_and_the_pattern_search_agree_with_full_errors(blob):
    dense, q = blob
    g = make_distance_grid(dense.vertices, 48)
    dirs = sphere_directions(2)
    points, _ = sample_surface(dense.vertices, dense.faces, 4000, 0, seed=4)
    rng = np.random.default_rng(8)
    stopped_count = 0
    for _ in range(40):
        c = points[rng.integers(points.shape[0])] * rng.uniform(0.5, 1.0)
        r = rng.uniform(0.05, 0.6)
        full = grid_sphere_error_refined(q, g, dirs, c[0], c[1], c[2], r, REFINE_STEP,
                                         REFINE_ROUNDS)
        same, _, stopped = grid_sphere_error_bounded(q, g, dirs, c[0], c[1], c[2], r,
                                                     REFINE_STEP, REFINE_ROUNDS, 0, 0.0,
                                                     np.inf)
        assert same == full and not stopped
        limit = full * rng.uniform(0.3, 1.5)
        bound, _, stopped = grid_sphere_error_bounded(q, g, dirs, c[0], c[1], c[2], r,
                                                      REFINE_STEP, REFINE_ROUNDS,
                                                      int(rng.integers(162)), 0.001, limit)
        if stopped:
            stopped_count += 1
            assert full >= bound and bound + 0.001 >= limit
        else:
            assert bound + 0.001 < limit
    assert stopped_count > 5
    for seed in range(6):
        members = np.sort(np.random.default_rng(seed).choice(points.shape[0], 60,
                                                             replace=False))
        start = points[members].mean(axis=0)
        fast = optimise_center(q, g, dirs, points, members, start, 60, 1e-3)
        plain = _plain_pattern_search(q, g, dirs, points, members, start, 60, 1e-3)
        np.testing.assert_allclose(fast[0], plain[0], atol=1e-12)
        assert fast[1] == pytest.approx(plain[1], abs=1e-12)
        assert fast[2] == pytest.approx(plain[2], abs=1e-12)


def test_inner_poles_are_the_farthest_inside_voronoi_vertices(blob):
    from scipy.spatial import Voronoi

    dense, q = blob
    samples, _ = sample_surface(dense.vertices, dense.faces, 600, 0, seed=6)
    centres, medial = inner_poles(q, samples)
    # reference: scipy's Voronoi diagram, every vertex's exact signed distance
    vor = Voronoi(samples)
    sd = signed_distance(q, vor.vertices)
    lo, hi = samples.min(axis=0), samples.max(axis=0)
    inside = (sd < 0) & np.all((vor.vertices >= lo) & (vor.vertices <= hi), axis=1)
    expected = []
    for s, region in enumerate(vor.point_region):
        cell = [v for v in vor.regions[region] if v >= 0 and inside[v]]
        if cell:
            far = max(cell, key=lambda v: np.sum((vor.vertices[v] - samples[s]) ** 2))
            expected.append(vor.vertices[far])
    expected = np.unique(np.round(np.asarray(expected), 9), axis=0)
    got = np.unique(np.round(centres, 9), axis=0)
    assert got.shape == expected.shape
    np.testing.assert_allclose(got, expected, atol=1e-8)
    np.testing.assert_allclose(medial, -signed_distance(q, centres), atol=1e-12)
    assert np.all(medial > 0)


def test_circumcenters_are_equidistant_from_the_corners():
    rng = np.random.default_rng(11)
    points = rng.random((50, 3))
    tets = np.array([rng.choice(50, 4, replace=False) for _ in range(30)])
    c = circumcenters(points, tets)
    d = np.linalg.norm(points[tets] - c[:, None, :], axis=2)
    np.testing.assert_allclose(d, d[:, :1].repeat(4, axis=1), rtol=1e-9)


def test_growth_matrix_and_hull_members_match_numpy():
    rng = np.random.default_rng(12)
    points = rng.normal(size=(2000, 3))
    owned = [np.sort(rng.choice(2000, int(rng.integers(3, 200)), replace=False))
             for _ in range(30)]
    parent_c = rng.normal(size=(7, 3))
    parent_r = rng.uniform(0.1, 2.0, 7)
    expected = np.array([np.sqrt(((points[m][:, None, :] - parent_c[None]) ** 2).sum(axis=2)
                                 .max(axis=0)) - parent_r for m in owned])
    start, flat = _csr(owned)
    np.testing.assert_allclose(growth_matrix(points, start, flat, parent_c, parent_r),
                               expected, rtol=0, atol=1e-12)
    hulls = [hull_members(points, m) for m in owned]
    assert sum(h.size for h in hulls) < sum(m.size for m in owned)
    start, flat = _csr(hulls)
    np.testing.assert_allclose(growth_matrix(points, start, flat, parent_c, parent_r),
                               expected, rtol=0, atol=1e-12)
    # a flat set keeps every point
    flat_set = np.arange(40)
    plane = points.copy()
    plane[:40, 2] = 0.0
    np.testing.assert_array_equal(hull_members(plane, flat_set), flat_set)


def test_capped_error_tables_give_the_same_radius_below_the_cap(blob):
    from dftc_ros.core.spheretree.medial_axis import error_table, radius_for_budget

    dense, q = blob
    extent = float(np.ptp(dense.vertices, axis=0).max())
    g = make_distance_grid(dense.vertices, 40)
    samples, _ = sample_surface(dense.vertices, dense.faces, 800, 0, seed=7)
    centres, medial = inner_poles(q, samples)
    dirs = sphere_directions(1)
    cap = 0.3 * extent
    # the lazy grid answers a point from the coarse or the fine nodes depending on what is
    # filled already: fill it with a first full pass, then compare on the same nodes
    error_table(q, g, dirs, centres, medial, 1e-3 * extent, extent, 28, np.inf)
    full_r, full_e = error_table(q, g, dirs, centres, medial, 1e-3 * extent, extent, 28, np.inf)
    cut_r, cut_e = error_table(q, g, dirs, centres, medial, 1e-3 * extent, extent, 28, cap)
    assert np.isinf(cut_e).any() and np.isfinite(full_e).all()
    finite = np.isfinite(cut_e)
    np.testing.assert_array_equal(cut_e[finite], full_e[finite])
    a, b = np.empty(centres.shape[0]), np.empty(centres.shape[0])
    for budget in np.linspace(0.001, 0.999, 25) * cap:
        radius_for_budget(full_r, full_e, budget, a)
        radius_for_budget(cut_r, cut_e, budget, b)
        np.testing.assert_array_equal(a, b)


def _plain_error_table(q, g, dirs, centres, radii, cap):
    """Every sample of every tabulated sphere looked up: running maximum, +inf past the cap."""
    points = centres[:, None, None, :] + radii[:, :, None, None] * dirs[None, None, :, :]
    values = grid_signed_distances(q, g, points.reshape(-1, 3)).reshape(points.shape[:3])
    errors = np.maximum.accumulate(np.maximum(values.max(axis=2), 0.0), axis=1)
    past = np.zeros_like(errors, dtype=bool)
    past[:, 1:] = errors[:, :-1] > cap   # the first column past the cap is still evaluated
    return np.where(past, np.inf, errors)


@pytest.mark.parametrize('cap_share', [np.inf, 0.05])
def test_error_tables_skipping_samples_match_every_sample_looked_up(blob, cap_share):
    from dftc_ros.core.spheretree.medial_axis import error_table, extend_rows

    dense, q = blob
    extent = float(np.ptp(dense.vertices, axis=0).max())
    g = make_distance_grid(dense.vertices, 40)
    samples, _ = sample_surface(dense.vertices, dense.faces, 800, 0, seed=5)
    centres, medial = inner_poles(q, samples)
    dirs = sphere_directions(1)
    cap = cap_share * extent
    radii, _ = error_table(q, g, dirs, centres, medial, 1e-3 * extent, extent, 28, cap)
    step = 1e-3 * extent * (1000.0 ** (1.0 / 27)) ** np.arange(28)
    np.testing.assert_allclose(radii, medial[:, None] + step[None], rtol=1e-12)
    # fill every grid cell a sample can fall in, so both read the same nodes
    _plain_error_table(q, g, dirs, centres, radii, cap)
    _, errors = error_table(q, g, dirs, centres, medial, 1e-3 * extent, extent, 28, cap)
    expected = _plain_error_table(q, g, dirs, centres, radii, cap)
    np.testing.assert_array_equal(errors, expected)
    if np.isfinite(cap):
        assert np.isinf(errors).any()
        wider = 4.0 * cap
        rows = np.arange(centres.shape[0], dtype=np.int64)
        extend_rows(q, g, dirs, centres, radii, errors, rows, wider)
        np.testing.assert_array_equal(errors, _plain_error_table(q, g, dirs, centres, radii,
                                                                 wider))
