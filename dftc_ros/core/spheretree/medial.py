"""Adaptive medial-axis sphere trees (after Bradshaw and O'Sullivan, ACM TOG 2004).

Vocabulary:

- *cover points*: dense samples of the surface (and its vertices) that every level must
  contain. Each sphere owns a subset; a parent owns the union of its children's points, so
  the hierarchy is *wrapped* (children are fitted to their own points and need not lie inside
  their parent, but every parent covers everything its children cover).
- *medial candidates*: sphere centres on an approximation of the medial axis, the inner poles
  of a Voronoi diagram of surface samples (Amenta et al.): for each sample, the vertex of its
  Voronoi cell farthest from it that lies inside the object. A candidate's *medial radius* is
  its exact distance to the surface. A deep centre reaches the surface it covers with little of
  the sphere sticking out.
- *error* of a sphere: the toolkit's measure, the largest distance to the surface of a point of
  the sphere lying outside the object (sampled on the sphere; the builder reads distances from
  the lazy grid of :mod:`distance_field`).

Every level is first solved on its own, as a cover of the whole surface by at most its
sphere budget (``branching ** level``) with the smallest worst error:

- ``expand`` (Bradshaw's *expand*, with a set-cover selection): each candidate grows until its
  error reaches a budget e (looked up in a per-candidate table of error against radius); a
  lazy greedy set cover picks candidates until every point is covered; e is bisected to the
  smallest budget that needs no more spheres than allowed;
- ``merge``: start from the leaf-sized expand solution and repeatedly merge the adjacent pair
  (spheres owning neighbouring points) whose merged sphere has the least error;
- ``burst``: start the same way and repeatedly remove the sphere whose points its neighbours
  absorb with the least error;
- ``best``: all three, keeping the lowest (worst, mean) error.

The *adaptive* medial axis: points that no candidate can cover within e / ``error_reduction``
(the toolkit's erFact) mark where the approximation is too coarse; the cover points around
them join the Voronoi samples, new poles are added and the level is solved again.

Each solution is *refitted*: points are reassigned to the sphere they sit deepest in and every
centre is moved by a pattern search minimising its error while covering its points; unused
budget is spent splitting the worst spheres. Levels are then linked bottom-up: each sphere is
given to the parent (of the level above) that needs to grow least to cover it, with at most
``branching`` children per parent, and parents are refitted to their children's points.
"""

from typing import NamedTuple

from dftc_ros.core.spheretree.enclosing import enclosing_sphere
from dftc_ros.core.spheretree.medial_axis import candidate_key, Candidates, Context, \
    FIRST_BUDGET, inner_poles, make_candidates, MedialOptions, REDUCTIONS
from dftc_ros.core.spheretree.medial_cover import adaptive_cover, expand_cover
from dftc_ros.core.spheretree.medial_link import _split_seeds, close_gaps, link_level
from dftc_ros.core.spheretree.medial_reduce import _greedy_partition, burst_reduce, \
    merge_reduce
from dftc_ros.core.spheretree.medial_refit import _cover_radius, optimise_center, \
    refit_level, split_worst
import numpy as np

__all__ = ['Candidates', 'Context', 'MedialLevels', 'MedialOptions', 'REDUCTIONS',
           'medial_levels', 'solve_level']


class MedialLevels(NamedTuple):
    """Per-level results, root first.

    centers, radii: lists of (S_l, 3) / (S_l,) arrays, metres. parents: list of (S_l,) int64
    (index in the level above; -1 for the root). owned: list (per level) of lists of cover
    point index arrays. errors: list of (S_l,) builder errors, metres. budgets: per level the
    error budget of its stand-alone cover (metres; nan for the root).
    """

    centers: list
    radii: list
    parents: list
    owned: list
    errors: list
    budgets: list


def _candidate_key(cand: Candidates) -> np.ndarray:
    """Return a deterministic pseudo-random key per candidate (from its coordinates)."""
    return candidate_key(cand.centers)


def solve_level(ctx: Context, cand: Candidates, samples: np.ndarray, limit: int,
                start_budget: float = 0.0, memo=None):
    """Cover the whole surface with at most ``limit`` spheres (the configured reduction).

    Levels of fewer spheres are selected on a subset of the points (their spheres are big:
    thousands of points each) and of the candidates; the refit uses every point. memo: a
    dict kept across levels -- the subset's error table is reused while the candidate set is
    unchanged (it is the same table). Returns centres, radii, owned lists, errors, budget,
    grown candidates and samples.
    """
    memo = {} if memo is None else memo
    o = ctx.options
    n = ctx.points.shape[0]
    all_ids = np.arange(n, dtype=np.int64)
    share = min(1.0, limit / 512.0)
    select_n = max(o.level_points, int(n * share))
    select_ids = all_ids if select_n >= n else np.sort(np.argsort(ctx.key)[:select_n])
    use = cand
    if limit < 512:  # big spheres: a subset of the candidates, tabulated to larger radii
        if memo.get('subset_of') is cand:
            use = memo['subset']
        else:
            pick = np.sort(np.argsort(_candidate_key(cand))[:o.level_candidates])
            # tabulated up to fresh_table_cap x the first budget asked, extended on demand
            cap = o.fresh_table_cap * max(start_budget / ctx.extent, FIRST_BUDGET)
            use = make_candidates(ctx, cand.centers[pick], cand.medial_radius[pick], 1.0,
                                  min(cap, o.upper_table_cap))
            memo.update(subset_of=cand, subset=use)
    known = None if use is cand else cand   # a new pole of a leaf candidate reuses its row
    poles = memo.setdefault('poles', {})
    try:
        cover, grown, samples = adaptive_cover(ctx, use, samples, select_ids, limit,
                                               start_budget, known, poles)
    except RuntimeError:   # the capped error tables were too short: tabulate in full
        full = make_candidates(ctx, use.centers, use.medial_radius,
                               0.25 if use is cand else 1.0, np.inf)
        cand = full if use is cand else cand
        use = full
        cover, grown, samples = adaptive_cover(ctx, use, samples, select_ids, limit,
                                               start_budget, None if use is cand else cand,
                                               poles)
    if use is cand:
        cand = grown
    use = grown   # the candidates this level selected from, refined
    results = []
    if o.reduction in ('expand', 'best'):
        c, r, owned, err = refit_level(ctx, all_ids, cover.centers, cover.radii,
                                       o.refit_rounds)
        results.append(split_worst(ctx, cand, c, r, owned, err, limit))
    if o.reduction in ('merge', 'burst', 'best'):
        # a finer cover (three times the budget) to reduce from
        fine = expand_cover(ctx, use, select_ids, min(3 * limit, n), 0.5 * cover.budget)
        fc, fowned = _greedy_partition(ctx, fine.centers, fine.radii)
        for name, reduce in (('merge', merge_reduce), ('burst', burst_reduce)):
            if o.reduction not in (name, 'best'):
                continue
            rc, rowned = reduce(ctx, fc, fowned, limit)
            if len(rowned) > limit:  # separate pieces left over: this reduction failed
                continue
            rr = np.asarray([_cover_radius(ctx.points, m, x[0], x[1], x[2])
                             for x, m in zip(rc, rowned)])
            c, r, owned, err = refit_level(ctx, all_ids, rc, rr, o.refit_rounds)
            results.append(split_worst(ctx, cand, c, r, owned, err, limit))
    if not results:  # merge or burst alone failed: fall back to expand
        c, r, owned, err = refit_level(ctx, all_ids, cover.centers, cover.radii,
                                       o.refit_rounds)
        results.append(split_worst(ctx, cand, c, r, owned, err, limit))
    c, r, owned, err = min(results, key=lambda t: (float(np.max(t[3])), float(np.mean(t[3]))))
    return c, r, owned, err, cover.budget, cand, samples


def medial_levels(ctx: Context, branching: int, depth: int, budgets=None,
                  surface=None, progress=None) -> MedialLevels:
    """Build every level of the tree (see the module docstring).

    budgets: spheres allowed per level 1..depth (default branching ** level); each must fit
    under the level above (<= branching x the previous budget). surface: optional
    (vertices, faces, min_edge) -- then every level is refitted to close the gaps between
    its cover points (:func:`close_gaps`). progress: optional ``progress(fraction, text)``
    (fractions 0.02 .. 0.9).
    """
    def report(fraction, text):
        if progress is not None:
            progress(fraction, text)

    o = ctx.options
    n = ctx.points.shape[0]
    samples = np.sort(np.argsort(ctx.key)[:min(o.initial_samples, n)])
    report(0.02, 'medial axis (Voronoi poles)')
    memo = {'poles': {}}
    centers, medial = inner_poles(ctx.q, ctx.points[samples], samples, memo['poles'])
    report(0.05, f'error tables of {centers.shape[0]} medial candidates')
    # the tables start capped at fresh_table_cap x the first budget tried and grow as the
    # budget searches ask (smooth shapes' budgets are tiny: most columns are never needed)
    cand = make_candidates(ctx, centers, medial, 0.25,
                           min(o.fresh_table_cap * FIRST_BUDGET, o.table_cap))
    solved = []
    budget = 0.0
    if budgets is None:
        budgets = [branching ** level for level in range(1, depth + 1)]
    for level in range(depth, 0, -1):
        report(0.1 + 0.55 * (depth - level) / depth,
               f'level {level}: cover by {budgets[level - 1]} spheres')
        c, r, owned, err, budget, cand, samples = solve_level(ctx, cand, samples,
                                                              budgets[level - 1], 2.0 * budget,
                                                              memo)
        solved.append([c, r, owned, err, budget])
    solved.reverse()    # solved[l - 1] is level l
    # link bottom-up: children keep their spheres, parents are refitted to their children
    parents = [None] * (depth + 1)
    for level in range(depth, 1, -1):
        report(0.65 + 0.15 * (depth - level) / max(depth - 1, 1),
               f'linking level {level} to level {level - 1}')
        child_c, _, child_owned, _, _ = solved[level - 1]
        pc, pr, powned, perr, budget = solved[level - 2]
        need = -(-child_c.shape[0] // branching)
        if pc.shape[0] < need:  # the level above came out smaller: make room
            pc, pr, powned, perr = split_worst(ctx, cand, pc, pr, powned, perr, need, True)
            if pc.shape[0] < need:
                raise RuntimeError(f'{child_c.shape[0]} spheres on level {level} need '
                                   f'{need} parents, level {level - 1} has {pc.shape[0]}')
        weights = np.array([len(v) for v in child_owned], dtype=np.float64)
        seeds = [(pc, pr)]
        k = pc.shape[0]
        seeds.append((_split_seeds(child_c, weights, k), np.zeros(k)))
        if k <= min(16, child_c.shape[0]):  # few parents: cheap to try more starts
            rng = np.random.default_rng(level)
            for _ in range(o.link_restarts):
                pick = rng.choice(child_c.shape[0], size=k, replace=False)
                seeds.append((child_c[pick].copy(), np.zeros(k)))
        pc, pr, powned, perr, parent = link_level(ctx, seeds, child_c, child_owned, branching,
                                                  o.link_rounds, o.link_swaps)
        solved[level - 2] = [pc, pr, powned, perr, budget]
        parents[level] = parent
    all_ids = np.arange(n, dtype=np.int64)
    c0, r0 = enclosing_sphere(ctx.points, all_ids, ctx.key)
    c0, r0, e0 = optimise_center(ctx.q, ctx.g, ctx.fine_dirs, ctx.points, all_ids, c0,
                                 2 * o.refit_evals, o.tie)
    parents[0] = np.full(1, -1, dtype=np.int64)
    parents[1] = np.zeros(solved[0][0].shape[0], dtype=np.int64) if depth else None
    if surface is not None:
        vertices, faces, min_edge = surface
        report(0.82, 'closing gaps between cover points')
        for entry in solved:
            entry[0], entry[1] = close_gaps(ctx, vertices, faces, entry[0], entry[1], entry[2],
                                            min_edge)
    return MedialLevels([c0[None]] + [s[0] for s in solved],
                        [np.array([r0])] + [s[1] for s in solved],
                        parents[:depth + 1],
                        [[all_ids]] + [s[2] for s in solved],
                        [np.array([e0])] + [s[3] for s in solved],
                        [float('nan')] + [s[4] for s in solved])
