"""Which shard answers which collision pair: the rule of ``shard: [k, n]``.

n collision nodes answer one scene together; each computes the same split on its own from
the scene and the prepared objects (no messages between them), so every pair is answered by
exactly one shard. A shard pays for the objects of its pairs: it moves the whole sphere tree
of an object only when it traverses one of its pairs, but every pair it holds costs a root
update and a place in its broad phase. Splitting the pair list modulo n (pair i to shard
i mod n) halves the pairs but gives every shard a share of every object's contacts, so every
shard moves every tree in contact: in a 64-blob crowd both shards moved all 64 trees.

``'spatial'`` (the default) cuts the scene into slabs instead:

1. every object in a pair gets its place at the start, the centre and radius of its root
   sphere (the object's pose applied to the prepared tree);
2. the objects are ordered along the axis on which these places spread most (ties by scene
   index), and each pair is owned by its object that comes first in that order;
3. a pair's expected cost is 1 when its root spheres overlap at the start (it reaches the
   traversal and the response, which is where a query's time goes), ``NEAR_COST`` when they
   overlap only grown by half (it may come into contact), 0 otherwise (the broad phase rules
   it out for the cost of a root sphere); when every pair costs 0, every pair costs 1;
4. the ordered objects are cut into n runs owning about the same cost, and shard k answers
   the pairs owned by the objects of run k.

So a shard traverses the contacts of one region of the scene (and of the next region's
boundary layer), and the objects whose trees it moves are that region's. With every pair of
a crowd allowed one shard must hold every object (two shards cannot cover all pairs of a set
of objects unless one holds them all), but the far pairs cost it only their root spheres.
The layout at the start decides; objects that travel far from their region still have their
pairs answered (by the shard that owns them), only the balance suffers. ``'modulo'`` is the
former rule, kept for comparison (``dftc bench scale --shard-split modulo``).
"""

from typing import List, Sequence, Tuple

from dftc_ros.core.errors import DftcError
from dftc_ros.core.plan import pose_matrix
import numpy as np

SPLITS = ('spatial', 'modulo')
#: root spheres grown by this factor that overlap at the start make a near pair
NEAR_GROWTH = 1.5
#: expected cost of a near pair whose root spheres do not overlap (1: overlapping roots)
NEAR_COST = 0.1


def scene_layout(scene, prepared) -> Tuple[np.ndarray, np.ndarray]:
    """Return (centres (N, 3), radii (N,)) metres: each object's root sphere at the start.

    scene: the Scene; prepared: its PreparedObjects (scene order). Objects without a tree
    get their pose position and radius 0.
    """
    centers = np.zeros((len(scene.objects), 3))
    radii = np.zeros(len(scene.objects))
    for i, (spec, prep) in enumerate(zip(scene.objects, prepared)):
        position = np.asarray(spec.pose.position, dtype=np.float64)
        tree = getattr(prep, 'tree', None)
        if tree is None:
            centers[i] = position
            continue
        rotation = pose_matrix(spec.pose.orientation)
        centers[i] = position + rotation @ np.asarray(tree.rest_centers[0], dtype=np.float64)
        radii[i] = float(tree.rest_radii[0])
    return centers, radii


def split_pairs(pairs: Sequence[Tuple[int, int]], shards: int, centers=None, radii=None,
                rule: str = 'spatial') -> List[int]:
    """Return the shard (0 .. shards - 1) of every pair, in the order of ``pairs``.

    pairs: (a, b) scene indices; centers (N, 3), radii (N,): :func:`scene_layout` (needed
    by 'spatial'); rule: one of :data:`SPLITS`.
    """
    if not isinstance(shards, (int, np.integer)) or shards < 1:
        raise DftcError(f'shard count {shards!r}: expected an integer >= 1')
    pairs = [(int(a), int(b)) for a, b in pairs]
    if rule == 'modulo':
        return [i % shards for i in range(len(pairs))]
    if rule != 'spatial':
        raise DftcError(f'shard split {rule!r}: expected one of {SPLITS}')
    if shards == 1 or not pairs:
        return [0] * len(pairs)
    if centers is None or radii is None:
        raise DftcError("shard split 'spatial' needs the objects' centres and radii")
    centers = np.asarray(centers, dtype=np.float64)
    radii = np.asarray(radii, dtype=np.float64)
    objects = sorted({o for pair in pairs for o in pair})
    if objects[0] < 0 or objects[-1] >= centers.shape[0] or radii.shape != centers.shape[:1]:
        raise DftcError(f'shard split: pair objects {objects[0]}..{objects[-1]} outside the '
                        f'{centers.shape[0]} centres / {radii.shape[0]} radii given')
    places = centers[objects]
    axis = int(np.argmax(places.max(axis=0) - places.min(axis=0)))
    order = sorted(objects, key=lambda o: (float(centers[o, axis]), o))
    rank = {o: r for r, o in enumerate(order)}
    first = np.array([rank[a] if rank[a] < rank[b] else rank[b] for a, b in pairs])
    ends = np.array(pairs)
    gap = np.linalg.norm(centers[ends[:, 0]] - centers[ends[:, 1]], axis=1)
    reach = radii[ends[:, 0]] + radii[ends[:, 1]]
    cost = np.where(gap <= reach, 1.0, np.where(gap <= NEAR_GROWTH * reach, NEAR_COST, 0.0))
    if not cost.any():
        cost = np.ones(len(pairs))
    owned = np.bincount(first, weights=cost, minlength=len(order))
    cumulative = np.cumsum(owned)
    # run k takes the ranks whose cumulative cost ends nearest to (k + 1) / n of the total
    cuts = []
    for k in range(1, shards):
        target = cumulative[-1] * k / shards
        r = int(np.searchsorted(cumulative, target))
        if r > 0 and target - cumulative[r - 1] <= cumulative[r] - target:
            r -= 1
        cuts.append(max(r + 1, cuts[-1] if cuts else 0))
    run = np.searchsorted(np.array(cuts), np.arange(len(order)), side='right')
    shard_of = [int(run[r]) for r in first]
    if len(pairs) >= shards and len(set(shard_of)) < shards:
        return [i % shards for i in range(len(pairs))]   # a run owns no pair: no regions
    return shard_of


def shard_pairs(pairs, shard: int, shards: int, centers=None, radii=None,
                rule: str = 'spatial') -> List[Tuple[int, int]]:
    """Return the pairs (in the order of ``pairs``) that shard ``shard`` of ``shards`` answers."""
    if not 0 <= shard < shards:
        raise DftcError(f'shard {shard!r} of {shards!r}: expected 0 <= k < n')
    owner = split_pairs(pairs, shards, centers, radii, rule)
    return [tuple(pair) for pair, k in zip(pairs, owner) if k == shard]


def scene_shard_pairs(scene, prepared, pairs, shard: int, shards: int,
                      rule: str = 'spatial') -> List[Tuple[int, int]]:
    """Return shard ``shard``'s pairs of a scene's ``pairs`` (what ``shard: [k, n]`` answers)."""
    if shards == 1:
        return [tuple(pair) for pair in pairs]
    centers, radii = scene_layout(scene, prepared)
    return shard_pairs(pairs, shard, shards, centers, radii, rule)
