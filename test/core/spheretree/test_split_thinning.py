"""Splits of levels of many spheres try a thinned candidate set (medial_refit.split_worst)."""

from dftc_ros.core.spheretree import medial_refit
from dftc_ros.core.spheretree.medial_axis import inner_poles, make_candidates
from dftc_ros.core.spheretree.medial_cover import expand_cover
from dftc_ros.core.spheretree.medial_refit import refit_level, split_worst, thin_candidates
import numpy as np
from test_builder_budget import _context


def test_thinning_keeps_small_sets_and_the_smallest_keys_of_big_ones():
    key = np.random.default_rng(1).random(500)
    rows = np.arange(3, 400, 2, dtype=np.int64)
    np.testing.assert_array_equal(thin_candidates(rows, key, rows.shape[0]), rows)
    kept = thin_candidates(rows, key, 50)
    assert kept.shape[0] == 50
    assert np.all(np.diff(kept) > 0) and np.isin(kept, rows).all()
    dropped = np.setdiff1d(rows, kept)
    assert key[kept].max() < key[dropped].min()


def test_splits_of_many_sphere_levels_try_at_most_the_cap(monkeypatch):
    ctx = _context('blob')
    samples = np.sort(np.argsort(ctx.key)[:1500])
    centres, medial = inner_poles(ctx.q, ctx.points[samples])
    cand = make_candidates(ctx, centres, medial)
    ids = np.arange(ctx.points.shape[0], dtype=np.int64)
    cover = expand_cover(ctx, cand, ids, 12)
    c, r, owned, err = refit_level(ctx, ids, cover.centers, cover.radii, 1)
    tried = []
    real = medial_refit.expand_cover

    def spy(ctx_, cand_, chosen, limit, start, steps, rows):
        tried.append(rows.copy())
        return real(ctx_, cand_, chosen, limit, start, steps, rows)

    cap = 200
    monkeypatch.setattr(medial_refit, 'expand_cover', spy)
    monkeypatch.setattr(medial_refit, 'SPLIT_CANDIDATES', cap)
    split_worst(ctx, cand, c, r, owned, err, medial_refit.SPLIT_THIN_ABOVE)
    assert tried and max(t.shape[0] for t in tried) > cap   # a few spheres: every candidate
    tried.clear()
    out_c, out_r, out_owned, out_err = split_worst(ctx, cand, c, r, owned, err, 40)
    assert tried and max(t.shape[0] for t in tried) <= cap
    assert out_c.shape[0] > c.shape[0]   # the thinned candidates still split spheres
    for members, centre, radius in zip(out_owned, out_c, out_r):
        reach = np.linalg.norm(ctx.points[members] - centre, axis=1)
        assert reach.max() <= radius * (1 + 1e-9) + 1e-12
