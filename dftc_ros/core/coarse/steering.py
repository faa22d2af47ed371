"""Dense-mesh steering: rigid links (paper Sec. 3.1-3.2, Eq. 1-10) and barycentric embedding.

Rigid links. Each dense vertex ``p`` is bound off-line to a triple ``(q0, q1, q2)`` of coarse
*surface* vertices, normally its three closest:

* origin weights from the rest distances ``d_i = |q_i - p|`` (Eq. 2-3), normalized so that
  they sum to one (the printed Eq. 3 sums to two): ``a_0 = (d_1 + d_2) / (2 sum d)``, ...;
  origin ``O = sum a_i q_i`` (Eq. 1);
* frame (Eq. 4-6) ``e_0 = n / |n|`` with ``n = (q1 - q0) x (q2 - q0)``,
  ``e_1 = (q0 - q1) / |q0 - q1|``, ``e_2 = (q1 - q0) x n / |...| = e_0 x e_1``: orthonormal
  and right-handed;
* link coordinates ``c_i = (p - O) . e_i`` (Eq. 7-8: the signed projections).

At run time (Eq. 9-10) ``p = O_new + sum c_i e_i_new`` with the frame rebuilt from the deformed
triple. So the rest mesh is reproduced to round-off, a rigid motion of the coarse mesh moves
the dense mesh rigidly, and the link length ``|p - O|`` never changes.

Degenerate triples. A triple whose triangle quality ``4 sqrt(3) area / (sum of squared
edges)`` (1 for equilateral, 0 for collinear or coincident points) is below ``min_quality``
has no reliable normal. Binding then walks the ``candidates`` nearest surface vertices and
takes the first triple of good quality in the order (0, 1, 2), (0, 1, 3), (0, 2, 3),
(1, 2, 3), (0, 1, 4), ... of distance ranks (closest vertices first); if none qualifies, the
best-quality triple among them. If a triple becomes degenerate during a simulation (crushed
coarse mesh), steering falls back to the triple's rest frame for that step and counts it.

Barycentric embedding. Each dense vertex gets the barycentric coordinates of its containing
coarse tet (or, outside the coarse mesh, of the tet that it is least outside of: the largest
smallest coordinate among the nearest tets, extrapolating); ``p = sum w_i x_i``. Also exact at
rest and under rigid motion (an affine map), but not smooth across tet faces.
"""

from itertools import combinations
from typing import NamedTuple

from dftc_ros.core.errors import PreparationError
from numba import njit
import numpy as np
import scipy.spatial

INDEX_DTYPE = np.int32
REAL_DTYPE = np.float64
_CHUNK = 20000  # dense vertices per binding batch (bounds the temporary arrays)


class RigidLinks(NamedTuple):
    """Rigid links of N dense vertices onto U distinct coarse surface triples.

    triples: (U, 3) int32 coarse vertex indices (q0, q1, q2) of each triple.
    vertex_triple: (N,) int32 triple of each dense vertex.
    weights: (N, 3) float64 origin weights a_i (sum 1).
    coords: (N, 3) float64, metres, link coordinates along (e0, e1, e2).
    rest_frames: (U, 3, 3) float64 rows e0, e1, e2 of each triple at rest.
    choice_rank: (N,) int16, 0 when the three closest surface vertices were used, else the
    position of the chosen triple in the candidate order (a degenerate triple was replaced).
    """

    triples: np.ndarray
    vertex_triple: np.ndarray
    weights: np.ndarray
    coords: np.ndarray
    rest_frames: np.ndarray
    choice_rank: np.ndarray


class BarycentricEmbedding(NamedTuple):
    """Barycentric embedding of N dense vertices in coarse tets.

    tet_ids: (N,) int32 tet of each vertex. weights: (N, 4) float64 barycentric coordinates
    (sum 1; negative entries mean the vertex lies outside that tet). inside: (N,) bool.
    tets: (T, 4) int32 the coarse tets (copied so that steering needs nothing else).
    """

    tet_ids: np.ndarray
    weights: np.ndarray
    inside: np.ndarray
    tets: np.ndarray


def _points(array, name: str, source: str) -> np.ndarray:
    values = np.asarray(array, dtype=REAL_DTYPE)
    if values.ndim != 2 or values.shape[1] != 3 or values.shape[0] == 0:
        raise PreparationError(source, 'bind', f'{name} has shape {values.shape}; '
                               'expected (N, 3), N >= 1')
    if not np.all(np.isfinite(values)):
        raise PreparationError(source, 'bind', f'{name} contains NaN or inf')
    return np.ascontiguousarray(values)


def _candidate_order(k: int):
    """Return the triples of k ranks, closest first: sorted by (max rank, ranks)."""
    return sorted(combinations(range(k), 3), key=lambda c: (c[2], c))


def triangle_quality(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Return 4 sqrt(3) area / (sum of squared edges) of triangles (..., 3): 1 equilateral."""
    area2 = np.linalg.norm(np.cross(b - a, c - a), axis=-1)
    edges = np.sum((b - a) ** 2, axis=-1) + np.sum((c - b) ** 2, axis=-1) \
        + np.sum((a - c) ** 2, axis=-1)
    with np.errstate(invalid='ignore', divide='ignore'):
        quality = 2.0 * np.sqrt(3.0) * area2 / edges
    return np.where(edges > 0.0, quality, 0.0)


def _frames(q0, q1, q2):
    """Rows (e0, e1, e2) of the link frames of triples, (..., 3, 3)."""
    normal = np.cross(q1 - q0, q2 - q0)
    e0 = normal / np.linalg.norm(normal, axis=-1, keepdims=True)
    e1 = (q0 - q1) / np.linalg.norm(q0 - q1, axis=-1, keepdims=True)
    e2 = np.cross(e0, e1)
    return np.stack([e0, e1, e2], axis=-2)


def bind_rigid_links(dense_rest: np.ndarray, coarse_rest: np.ndarray,
                     surface_vertex_ids: np.ndarray, candidates: int = 8,
                     min_quality: float = 0.05, source: str = 'object') -> RigidLinks:
    """Bind every dense vertex to a triple of coarse surface vertices (see module doc).

    dense_rest: (N, 3) float64 m. coarse_rest: (M, 3) float64 m. surface_vertex_ids: (K,)
    indices into coarse_rest, K >= 3. candidates: nearest surface vertices searched for a
    good triple (>= 3). min_quality: smallest acceptable triangle quality in (0, 1).
    Raises PreparationError naming ``source`` when no usable triple exists.
    """
    dense = _points(dense_rest, 'dense rest positions', source)
    coarse = _points(coarse_rest, 'coarse rest positions', source)
    surface = np.unique(np.asarray(surface_vertex_ids, dtype=np.int64).reshape(-1))
    if surface.size < 3 or surface[0] < 0 or surface[-1] >= coarse.shape[0]:
        raise PreparationError(source, 'bind', f'{surface.size} surface vertex ids in range '
                               f'[{surface.min() if surface.size else 0}, '
                               f'{surface.max() if surface.size else 0}]; expected >= 3 '
                               f'distinct ids in [0, {coarse.shape[0]})')
    k = int(min(max(3, candidates), surface.size))
    tree = scipy.spatial.cKDTree(coarse[surface])
    order = np.array(_candidate_order(k))
    chosen = np.empty((dense.shape[0], 3), dtype=np.int64)
    choice = np.empty(dense.shape[0], dtype=np.int64)
    for start in range(0, dense.shape[0], _CHUNK):
        block = dense[start:start + _CHUNK]
        _, nearest = tree.query(block, k=k)
        nearest = surface[np.asarray(nearest).reshape(block.shape[0], k)]
        first = coarse[nearest[:, :3]]
        pick = np.zeros(block.shape[0], dtype=np.int64)
        triple = nearest[:, :3].copy()
        poor = np.flatnonzero(triangle_quality(first[:, 0], first[:, 1], first[:, 2])
                              < min_quality)
        if poor.size:  # search the other candidate triples, closest first
            ids = nearest[poor][:, order]  # (p, C, 3)
            pts = coarse[ids]
            quality = triangle_quality(pts[..., 0, :], pts[..., 1, :], pts[..., 2, :])
            good = quality >= min_quality
            best = np.where(good.any(axis=1), np.argmax(good, axis=1),
                            np.argmax(quality, axis=1))
            rows = np.arange(poor.size)
            if np.any(quality[rows, best] < 1e-9):
                bad = start + int(poor[np.flatnonzero(quality[rows, best] < 1e-9)[0]])
                raise PreparationError(source, 'bind', f'dense vertex {bad}: its {k} nearest '
                                       'coarse surface vertices are all collinear or '
                                       'coincident')
            pick[poor] = best
            triple[poor] = ids[rows, best]
        chosen[start:start + block.shape[0]] = triple
        choice[start:start + block.shape[0]] = pick
    triples, vertex_triple = np.unique(chosen, axis=0, return_inverse=True)
    q = coarse[chosen]
    d = np.linalg.norm(q - dense[:, None, :], axis=2)
    total = d.sum(axis=1, keepdims=True)
    weights = np.stack([d[:, 1] + d[:, 2], d[:, 0] + d[:, 2], d[:, 0] + d[:, 1]],
                       axis=1) / (2.0 * total)
    origin = np.einsum('ni,nij->nj', weights, q)
    rest_frames = _frames(coarse[triples[:, 0]], coarse[triples[:, 1]], coarse[triples[:, 2]])
    vertex_triple = vertex_triple.reshape(-1)
    coords = np.einsum('nij,nj->ni', rest_frames[vertex_triple], dense - origin)
    return RigidLinks(np.ascontiguousarray(triples, dtype=INDEX_DTYPE),
                      np.ascontiguousarray(vertex_triple, dtype=INDEX_DTYPE),
                      np.ascontiguousarray(weights), np.ascontiguousarray(coords),
                      np.ascontiguousarray(rest_frames), choice.astype(np.int16))


@njit(cache=True, nogil=True, fastmath={'nsz', 'arcp', 'contract', 'afn', 'reassoc'})
def steer_dense(links, coarse_positions, out):
    """Write the steered dense positions (N, 3) float64 (m) into ``out``; Eq. 1 and 9-10.

    links: RigidLinks. coarse_positions: (M, 3) float64 m. Returns the number of triples
    that were degenerate in this configuration (they used their rest frame).
    """
    triples = links.triples
    count = triples.shape[0]
    frames = np.empty((count, 9))
    degenerate = 0
    for u in range(count):
        i0 = triples[u, 0]
        i1 = triples[u, 1]
        i2 = triples[u, 2]
        ax = coarse_positions[i1, 0] - coarse_positions[i0, 0]
        ay = coarse_positions[i1, 1] - coarse_positions[i0, 1]
        az = coarse_positions[i1, 2] - coarse_positions[i0, 2]
        bx = coarse_positions[i2, 0] - coarse_positions[i0, 0]
        by = coarse_positions[i2, 1] - coarse_positions[i0, 1]
        bz = coarse_positions[i2, 2] - coarse_positions[i0, 2]
        nx = ay * bz - az * by
        ny = az * bx - ax * bz
        nz = ax * by - ay * bx
        n_sq = nx * nx + ny * ny + nz * nz
        a_sq = ax * ax + ay * ay + az * az
        b_sq = bx * bx + by * by + bz * bz
        if not (n_sq > 1e-20 * a_sq * b_sq and a_sq > 0.0):
            degenerate += 1
            for r in range(3):
                for c in range(3):
                    frames[u, 3 * r + c] = links.rest_frames[u, r, c]
            continue
        inv_n = 1.0 / np.sqrt(n_sq)
        inv_a = 1.0 / np.sqrt(a_sq)
        e0x = nx * inv_n
        e0y = ny * inv_n
        e0z = nz * inv_n
        e1x = -ax * inv_a
        e1y = -ay * inv_a
        e1z = -az * inv_a
        frames[u, 0] = e0x
        frames[u, 1] = e0y
        frames[u, 2] = e0z
        frames[u, 3] = e1x
        frames[u, 4] = e1y
        frames[u, 5] = e1z
        frames[u, 6] = e0y * e1z - e0z * e1y
        frames[u, 7] = e0z * e1x - e0x * e1z
        frames[u, 8] = e0x * e1y - e0y * e1x
    weights = links.weights
    coords = links.coords
    vertex_triple = links.vertex_triple
    for n in range(vertex_triple.shape[0]):
        u = vertex_triple[n]
        i0 = triples[u, 0]
        i1 = triples[u, 1]
        i2 = triples[u, 2]
        w0 = weights[n, 0]
        w1 = weights[n, 1]
        w2 = weights[n, 2]
        c0 = coords[n, 0]
        c1 = coords[n, 1]
        c2 = coords[n, 2]
        for d in range(3):
            out[n, d] = (w0 * coarse_positions[i0, d] + w1 * coarse_positions[i1, d]
                         + w2 * coarse_positions[i2, d] + c0 * frames[u, d]
                         + c1 * frames[u, 3 + d] + c2 * frames[u, 6 + d])
    return degenerate


def steer_rigid_links(links: RigidLinks, coarse_positions: np.ndarray, out=None):
    """Return ((N, 3) float64 dense positions in m, degenerate triple count).

    coarse_positions: (M, 3) float64 m. ``out`` (N, 3) float64 is reused when given.
    """
    coarse = np.ascontiguousarray(coarse_positions, dtype=REAL_DTYPE)
    if out is None:
        out = np.empty((links.vertex_triple.shape[0], 3))
    degenerate = steer_dense(links, coarse, out)
    return out, int(degenerate)


def link_lengths(links: RigidLinks) -> np.ndarray:
    """Return (N,) float64 link lengths |p - O| in metres (constant by construction)."""
    return np.linalg.norm(links.coords, axis=1)


def bind_barycentric(dense_rest: np.ndarray, coarse_rest: np.ndarray, tets: np.ndarray,
                     candidates: int = 16, source: str = 'object') -> BarycentricEmbedding:
    """Embed every dense vertex in its containing (or least-outside nearby) coarse tet.

    dense_rest: (N, 3) float64 m; coarse_rest: (M, 3) float64 m; tets: (T, 4) indices.
    candidates: tets (nearest by centroid) examined per vertex; vertices not inside any of
    them are searched once more among 4x as many, then keep the least-outside tet found.
    """
    dense = _points(dense_rest, 'dense rest positions', source)
    coarse = _points(coarse_rest, 'coarse rest positions', source)
    tets = np.ascontiguousarray(np.asarray(tets), dtype=INDEX_DTYPE)
    if tets.ndim != 2 or tets.shape[1] != 4 or tets.shape[0] == 0:
        raise PreparationError(source, 'bind', f'tets have shape {tets.shape}; expected (T, 4)')
    corners = coarse[tets]
    edges = np.stack([corners[:, k] - corners[:, 0] for k in (1, 2, 3)], axis=2)
    if np.any(np.abs(np.linalg.det(edges)) <= 0.0):
        raise PreparationError(source, 'bind', 'a coarse tet has zero volume')
    inverse = np.linalg.inv(edges)
    tree = scipy.spatial.cKDTree(corners.mean(axis=1))
    tet_ids = np.zeros(dense.shape[0], dtype=INDEX_DTYPE)
    weights = np.zeros((dense.shape[0], 4))
    score = np.full(dense.shape[0], -np.inf)
    pending = np.arange(dense.shape[0])
    k = min(candidates, tets.shape[0])
    while pending.size:
        for start in range(0, pending.size, max(1, _CHUNK * 16 // k)):
            ids = pending[start:start + max(1, _CHUNK * 16 // k)]
            _, near = tree.query(dense[ids], k=k)
            near = np.asarray(near).reshape(ids.size, k)
            local = np.einsum('nkij,nkj->nki', inverse[near],
                              dense[ids, None, :] - corners[near, 0])
            bary = np.concatenate([1.0 - local.sum(axis=2, keepdims=True), local], axis=2)
            smallest = bary.min(axis=2)
            pick = np.argmax(smallest, axis=1)
            rows = np.arange(ids.size)
            better = smallest[rows, pick] > score[ids]
            update = ids[better]
            tet_ids[update] = near[rows, pick][better]
            weights[update] = bary[rows, pick][better]
            score[update] = smallest[rows, pick][better]
        if k >= min(tets.shape[0], 4 * candidates):
            break  # outside the coarse mesh: keep the least-outside tet found
        pending = pending[score[pending] < -1e-12]
        k = min(4 * k, tets.shape[0])
    return BarycentricEmbedding(tet_ids, weights, score >= -1e-12, tets)


@njit(cache=True, nogil=True, fastmath={'nsz', 'arcp', 'contract', 'afn', 'reassoc'})
def steer_barycentric(embedding, coarse_positions, out):
    """Write p = sum_i w_i x_(tet_i) (N, 3) float64 m into ``out``; coarse (M, 3) m."""
    tets = embedding.tets
    weights = embedding.weights
    tet_ids = embedding.tet_ids
    for n in range(tet_ids.shape[0]):
        t = tet_ids[n]
        for d in range(3):
            out[n, d] = (weights[n, 0] * coarse_positions[tets[t, 0], d]
                         + weights[n, 1] * coarse_positions[tets[t, 1], d]
                         + weights[n, 2] * coarse_positions[tets[t, 2], d]
                         + weights[n, 3] * coarse_positions[tets[t, 3], d])


def steer_embedded(embedding: BarycentricEmbedding, coarse_positions: np.ndarray, out=None):
    """Return (N, 3) float64 dense positions (m) of a barycentric embedding."""
    coarse = np.ascontiguousarray(coarse_positions, dtype=REAL_DTYPE)
    if out is None:
        out = np.empty((embedding.tet_ids.shape[0], 3))
    steer_barycentric(embedding, coarse, out)
    return out
