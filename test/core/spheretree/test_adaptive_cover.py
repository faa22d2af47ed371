"""The adaptive rounds of the medial cover: capped tables of the poles they add."""

from dftc_ros.core.mesh.mesh_io import load_shape
from dftc_ros.core.spheretree.distance_field import make_distance_grid
from dftc_ros.core.spheretree.medial_axis import Context, inner_poles, make_candidates, \
    MedialOptions
from dftc_ros.core.spheretree.medial_cover import adaptive_cover
from dftc_ros.core.spheretree.mesh_query import build_mesh_query
from dftc_ros.core.spheretree.sampling import face_areas, sample_surface, sphere_directions
import numpy as np


def _context(dense, q, options):
    points, _ = sample_surface(dense.vertices, dense.faces, 3000, 0, seed=4)
    key = np.random.default_rng(4).random(points.shape[0])
    spacing = float(np.sqrt(face_areas(dense.vertices, dense.faces).sum() / points.shape[0]))
    extent = float(np.ptp(dense.vertices, axis=0).max())
    grid = make_distance_grid(dense.vertices, 48)
    return Context(q, grid, sphere_directions(1), sphere_directions(1), points, key, spacing,
                   extent, options)


def _cover(dense, q, fresh_cap):
    options = MedialOptions(initial_samples=400, adaptive_rounds=2, adaptive_samples=600,
                            fresh_table_cap=fresh_cap)
    ctx = _context(dense, q, options)
    samples = np.sort(np.argsort(ctx.key)[:options.initial_samples])
    centres, medial = inner_poles(q, ctx.points[samples])
    cand = make_candidates(ctx, centres, medial)
    ids = np.arange(ctx.points.shape[0], dtype=np.int64)
    result, grown, grown_samples = adaptive_cover(ctx, cand, samples, ids, 64)
    return ctx, cand, result, grown, grown_samples


def test_added_poles_tables_stop_past_the_cap_and_the_cover_is_the_same():
    dense = load_shape('blob')
    q = build_mesh_query(dense.vertices, dense.faces, 'blob')
    _, cand, full, full_grown, full_samples = _cover(dense, q, np.inf)
    _, _, capped, grown, samples = _cover(dense, q, 8.0)
    assert grown.centers.shape[0] > cand.centers.shape[0]   # the rounds added poles
    np.testing.assert_array_equal(samples, full_samples)
    np.testing.assert_array_equal(grown.centers, full_grown.centers)
    added = slice(cand.centers.shape[0], None)
    # the first rows are uncapped; the added ones stop (inf) past 8x a budget of the level
    assert np.isfinite(grown.table_e[:cand.centers.shape[0]]).all()
    assert np.isinf(grown.table_e[added]).any()
    assert np.isfinite(full_grown.table_e).all()
    # the same cover: the budgets the rounds search stay far below the cap
    assert capped.budget == full.budget
    np.testing.assert_array_equal(capped.centers, full.centers)
    np.testing.assert_array_equal(capped.radii, full.radii)


def test_cover_of_candidate_rows_is_the_cover_of_the_copied_rows():
    from dftc_ros.core.spheretree.medial_axis import Candidates
    from dftc_ros.core.spheretree.medial_cover import expand_cover

    dense = load_shape('capsule')
    q = build_mesh_query(dense.vertices, dense.faces, 'capsule')
    ctx = _context(dense, q, MedialOptions())
    samples = np.sort(np.argsort(ctx.key)[:500])
    cand = make_candidates(ctx, *inner_poles(q, ctx.points[samples]))
    rows = np.random.default_rng(2).permutation(cand.centers.shape[0])[:200]
    ids = np.sort(np.argsort(ctx.key)[:800])
    for limit in (2, 8):
        copied = expand_cover(ctx, Candidates(*(x[rows] for x in cand)), ids, limit, 0.0, 5)
        read = expand_cover(ctx, cand, ids, limit, 0.0, 5, rows)
        assert read.budget == copied.budget
        assert read.centers.shape[0] <= limit
        np.testing.assert_array_equal(read.centers, copied.centers)
        np.testing.assert_array_equal(read.radii, copied.radii)
        np.testing.assert_array_equal(read.hard_points, copied.hard_points)
