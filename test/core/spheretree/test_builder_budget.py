"""Tables grown on demand, remembered pole signs, candidates pruned from a cover."""

from dftc_ros.core.mesh.mesh_io import load_shape
from dftc_ros.core.spheretree.distance_field import make_distance_grid
from dftc_ros.core.spheretree.medial_axis import Candidates, Context, ensure_tables, \
    inner_poles, make_candidates, MedialOptions, radius_for_budget
from dftc_ros.core.spheretree.medial_cover import expand_cover
from dftc_ros.core.spheretree.mesh_query import build_mesh_query
from dftc_ros.core.spheretree.sampling import face_areas, sample_surface, sphere_directions
import numpy as np


def _context(name, samples=3000):
    dense = load_shape(name)
    q = build_mesh_query(dense.vertices, dense.faces, name)
    points, _ = sample_surface(dense.vertices, dense.faces, samples, 0, seed=4)
    key = np.random.default_rng(4).random(points.shape[0])
    spacing = float(np.sqrt(face_areas(dense.vertices, dense.faces).sum() / points.shape[0]))
    extent = float(np.ptp(dense.vertices, axis=0).max())
    grid = make_distance_grid(dense.vertices, 48)
    return Context(q, grid, sphere_directions(1), sphere_directions(1), points, key, spacing,
                   extent, MedialOptions())


def test_capped_tables_grown_on_demand_read_as_full_tables():
    ctx = _context('blob')
    samples = np.sort(np.argsort(ctx.key)[:400])
    centres, medial = inner_poles(ctx.q, ctx.points[samples])
    # the lazy grid answers a point from the coarse or the fine nodes depending on what is
    # filled already: fill it with a first full pass, then compare on the same nodes
    make_candidates(ctx, centres, medial, 0.25, np.inf)
    full = make_candidates(ctx, centres, medial, 0.25, np.inf)
    capped = make_candidates(ctx, centres, medial, 0.25, 0.004)
    assert np.isinf(capped.table_e).any() and np.isfinite(full.table_e).all()
    want = np.empty(centres.shape[0])
    got = np.empty(centres.shape[0])
    for budget in np.array([0.001, 0.003, 0.01, 0.05, 0.2]) * ctx.extent:
        ensure_tables(ctx, capped, None, budget)
        radius_for_budget(full.table_r, full.table_e, budget, want)
        radius_for_budget(capped.table_r, capped.table_e, budget, got)
        np.testing.assert_array_equal(got, want)
        done = np.isfinite(capped.table_e)
        np.testing.assert_array_equal(capped.table_e[done], full.table_e[done])
    # a listed subset grows alone
    again = make_candidates(ctx, centres, medial, 0.25, 0.004)
    rows = np.arange(0, centres.shape[0], 3, dtype=np.int64)
    ensure_tables(ctx, again, rows, 0.2 * ctx.extent)
    others = np.setdiff1d(np.arange(centres.shape[0]), rows)
    np.testing.assert_array_equal(again.table_e[rows], full.table_e[rows])
    assert np.isinf(again.table_e[others]).any()


def test_remembered_pole_signs_give_the_same_poles():
    ctx = _context('torus')
    order = np.argsort(ctx.key)
    memo = {}
    first = np.sort(order[:500])
    grown = np.sort(order[:900])
    inner_poles(ctx.q, ctx.points[first], first, memo)
    assert memo['keys'].shape[0] > 0
    remembered = inner_poles(ctx.q, ctx.points[grown], grown, memo)
    fresh = inner_poles(ctx.q, ctx.points[grown])
    for a, b in zip(remembered, fresh):
        np.testing.assert_array_equal(a, b)


def test_candidates_that_reach_no_point_change_no_cover():
    ctx = _context('capsule')
    samples = np.sort(np.argsort(ctx.key)[:500])
    cand = make_candidates(ctx, *inner_poles(ctx.q, ctx.points[samples]))
    # the same candidates, each followed by a copy far outside the object (holds nothing)
    far = Candidates(cand.centers + 10.0 * ctx.extent, cand.medial_radius, cand.table_r,
                     cand.table_e)
    mixed = Candidates(*(np.ascontiguousarray(np.stack([a, b], axis=1).reshape(
        (-1,) + a.shape[1:])) for a, b in zip(cand, far)))
    ids = np.sort(np.argsort(ctx.key)[:800])
    for limit in (2, 8, 32):
        plain = expand_cover(ctx, cand, ids, limit)
        padded = expand_cover(ctx, mixed, ids, limit)
        assert padded.budget == plain.budget
        np.testing.assert_array_equal(padded.centers, plain.centers)
        np.testing.assert_array_equal(padded.radii, plain.radii)
        np.testing.assert_array_equal(padded.hard_points, plain.hard_points)


def _rows(a):
    return {tuple(v) for v in np.round(a, 12)}


def test_poles_of_wanted_samples_are_theirs_in_the_whole_diagram():
    ctx = _context('sphere')
    samples = np.sort(np.argsort(ctx.key)[:900])
    whole, whole_r = inner_poles(ctx.q, ctx.points[samples])
    wanted = np.zeros(samples.shape[0], dtype=bool)
    wanted[::3] = True
    some, some_r = inner_poles(ctx.q, ctx.points[samples], wanted=wanted)
    rest, _ = inner_poles(ctx.q, ctx.points[samples], wanted=~wanted)
    assert 0 < some.shape[0] < whole.shape[0]
    assert _rows(some) <= _rows(whole)
    assert _rows(some) | _rows(rest) == _rows(whole)
    at = {v: i for i, v in enumerate(map(tuple, np.round(whole, 12)))}
    for centre, radius in zip(map(tuple, np.round(some, 12)), some_r):
        assert radius == whole_r[at[centre]]
