"""Simple sphere trees to compare the medial builder against.

Both split the cover points top-down and wrap every node's points in their smallest enclosing
sphere (:mod:`enclosing`), so each level covers every cover point and children cover exactly
their parent's points:

- ``octree``: a node's cube is split into its eight octants (empty octants dropped);
- ``kmeans``: a node's points are split into ``branching`` clusters by k-means (k-means++
  seeding from a fixed seed, Lloyd iterations).
"""

from typing import List, NamedTuple

from dftc_ros.core.spheretree.enclosing import enclosing_sphere
import numpy as np


class BaselineLevels(NamedTuple):
    """Per-level results, root first (same fields as :class:`medial.MedialLevels`)."""

    centers: list
    radii: list
    parents: list
    owned: list


def _wrap(points: np.ndarray, key: np.ndarray, groups: List[np.ndarray]):
    centers, radii = [], []
    for ids in groups:
        c, r = enclosing_sphere(points, np.ascontiguousarray(ids, dtype=np.int64), key)
        centers.append(c)
        radii.append(r)
    return np.asarray(centers).reshape(-1, 3), np.asarray(radii)


def octree_levels(points: np.ndarray, key: np.ndarray, depth: int) -> BaselineLevels:
    """Octree over the cover points (P, 3), ``depth`` levels below the root."""
    lo = points.min(axis=0)
    side = float(np.ptp(points, axis=0).max()) * (1.0 + 1e-9) + 1e-300
    all_ids = np.arange(points.shape[0], dtype=np.int64)
    c0, r0 = _wrap(points, key, [all_ids])
    levels = BaselineLevels([c0], [r0], [np.full(1, -1)], [[all_ids]])
    cells = [(lo, side)]
    for _ in range(depth):
        groups, parents, new_cells = [], [], []
        for node, (ids, (corner, size)) in enumerate(zip(levels.owned[-1], cells)):
            half = 0.5 * size
            octant = np.floor((points[ids] - corner) / half).clip(0, 1).astype(np.int64)
            code = octant[:, 0] * 4 + octant[:, 1] * 2 + octant[:, 2]
            for k in np.unique(code):
                groups.append(ids[code == k])
                parents.append(node)
                new_cells.append((corner + half * np.array([k // 4, (k // 2) % 2, k % 2]),
                                  half))
        c, r = _wrap(points, key, groups)
        levels.centers.append(c)
        levels.radii.append(r)
        levels.parents.append(np.asarray(parents))
        levels.owned.append(groups)
        cells = new_cells
    return levels


def kmeans_split(points: np.ndarray, k: int, seed: int, iterations: int = 25) -> np.ndarray:
    """Cluster label (n,) int64 of each point (n, 3); k-means++ seeding, Lloyd iterations."""
    n = points.shape[0]
    k = min(k, n)
    rng = np.random.default_rng(seed)
    centres = [points[rng.integers(n)]]
    d2 = np.sum((points - centres[0]) ** 2, axis=1)
    for _ in range(1, k):
        total = d2.sum()
        pick = rng.choice(n, p=d2 / total) if total > 0 else rng.integers(n)
        centres.append(points[pick])
        d2 = np.minimum(d2, np.sum((points - points[pick]) ** 2, axis=1))
    centres = np.asarray(centres)
    label = np.zeros(n, dtype=np.int64)
    for _ in range(iterations):
        dist = ((points[:, None, :] - centres[None, :, :]) ** 2).sum(axis=2)
        new = np.argmin(dist, axis=1)
        if np.array_equal(new, label) and _ > 0:
            break
        label = new
        for c in range(k):
            mine = label == c
            if np.any(mine):
                centres[c] = points[mine].mean(axis=0)
    return label


def kmeans_levels(points: np.ndarray, key: np.ndarray, branching: int, depth: int,
                  seed: int = 0) -> BaselineLevels:
    """Top-down k-means tree over the cover points (P, 3)."""
    all_ids = np.arange(points.shape[0], dtype=np.int64)
    c0, r0 = _wrap(points, key, [all_ids])
    levels = BaselineLevels([c0], [r0], [np.full(1, -1)], [[all_ids]])
    for level in range(depth):
        groups, parents = [], []
        for node, ids in enumerate(levels.owned[-1]):
            label = kmeans_split(points[ids], branching, seed + 7919 * level + node)
            for k in np.unique(label):
                groups.append(ids[label == k])
                parents.append(node)
        c, r = _wrap(points, key, groups)
        levels.centers.append(c)
        levels.radii.append(r)
        levels.parents.append(np.asarray(parents))
        levels.owned.append(groups)
    return levels
