"""Sphere updates from the coarse mesh, every cycle (paper Sec. 4.4), and a conservative variant.

Both kernels read the current coarse positions (M, 3) and write the updated centres (S, 3)
and radii (S,) into caller-provided arrays; neither touches the dense mesh.

Heuristic (the paper): the centre moves by the (weighted) mean displacement of its associated
coarse vertices V_i; the radius is scaled by the largest ratio of new to rest distance from the
centre to those vertices. The paper's plain mean (``weights='mean'``) moves a sphere rigidly
only under translations: rotated about a far axis, the mean displacement of V_i is not the
displacement of the centre unless the centre is V_i's centroid. ``weights='affine'`` (the
default) uses the weights closest to the plain mean that reproduce the centre as an affine
combination of V_i, which makes every rigid motion exact and equals the paper's mean when the
centre is the centroid.

Conservative: the centre is bound to three coarse surface vertices by a rigid link, exactly
like a dense vertex (:func:`dftc_ros.core.coarse.steering.bind_rigid_links`); that link's frame
gives a rotation R and origin O'. Every coarse vertex j that steers the dense surface inside
the sphere (the triples of the vertices of every triangle touching it) has a non-rigid
residual delta_j = q'_j - O' - R (q_j - O); with Delta their largest norm, a dense vertex p
moves relative to the sphere by at most

    |p' - c' - R (p - c)| <= W Delta + min(2 l, sqrt(2) (K_a Delta + K_m Delta + K_q Delta^2))

(W = sum of |weights| of its origin, 1 for rigid links; l its link length; K_a, K_m, K_q from
its triple's rest edge lengths and area: the frame's edge direction turns by at most
4 Delta / |q1 - q0| and its normal by at most (4 Delta (|a| + |b|) + 8 Delta^2) / |a x b|,
each as a chord, and a length-l link moves by at most l times the frame change, never more
than 2 l). Points of a triangle are convex combinations of its vertices, so the rest
surface inside sphere (c, r) lies inside (c', r + E_i) after the deformation, with E_i the
largest bound over the sphere's dense vertices. Every level covers the whole rest surface
(certified at build time), hence every updated level covers the whole deformed surface, for
any deformation, as long as the dense mesh is steered by the same links (rigid links or a
barycentric embedding, ``l = 0``). Rigid motions give Delta = 0: spheres move rigidly.
"""

from typing import NamedTuple

from dftc_ros.core.coarse.steering import BarycentricEmbedding, bind_rigid_links, RigidLinks
from dftc_ros.core.spheretree.layout import SphereTree
from dftc_ros.core.spheretree.mesh_query import closest_on_triangle
from numba import njit
import numpy as np

HEURISTIC_WEIGHTS = ('affine', 'mean')
_MIN_REST_DISTANCE = 1e-12  # metres: associations closer to the centre do not scale radii


class HeuristicBinding(NamedTuple):
    """Data of the paper's update (pass straight into :func:`update_heuristic_kernel`).

    rest_centers: (S, 3) float64 m; rest_radii: (S,) float64 m; assoc_start: (S + 1,) int64;
    assoc_vertices: (K,) int32; assoc_weight: (K,) float64 (sum 1 per sphere);
    assoc_inverse_sq: (K,) float64 1/m^2, 1 / rest distance^2 (0 for an association at the
    centre, which cannot scale the radius); rest_coarse: (M, 3) float64 m.
    """

    rest_centers: np.ndarray
    rest_radii: np.ndarray
    assoc_start: np.ndarray
    assoc_vertices: np.ndarray
    assoc_weight: np.ndarray
    assoc_inverse_sq: np.ndarray
    rest_coarse: np.ndarray


def affine_weights(points: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Return the weights (k,) closest to 1/k with sum 1 and sum w_j points_j = target.

    points: (k, 3); target: (3,). Least squares when the points do not span 3-D.
    """
    k = points.shape[0]
    base = np.full(k, 1.0 / k)
    a = np.vstack([points.T, np.ones((1, k))])          # (4, k)
    b = np.concatenate([target, [1.0]])
    correction = np.linalg.pinv(a, rcond=1e-10) @ (b - a @ base)
    return base + correction


def bind_heuristic(tree: SphereTree, coarse_rest: np.ndarray,
                   weights: str = 'affine') -> HeuristicBinding:
    """Precompute the heuristic update of ``tree`` (uses its associations V_i)."""
    if weights not in HEURISTIC_WEIGHTS:
        raise ValueError(f'weights {weights!r}, expected one of {HEURISTIC_WEIGHTS}')
    coarse = np.ascontiguousarray(coarse_rest, dtype=np.float64)
    start = tree.assoc_start
    w = np.empty(tree.assoc_vertices.shape[0])
    for s in range(tree.sphere_count):
        ids = tree.assoc_vertices[start[s]:start[s + 1]]
        if weights == 'mean':
            w[start[s]:start[s + 1]] = 1.0 / ids.shape[0]
        else:
            w[start[s]:start[s + 1]] = affine_weights(coarse[ids], tree.rest_centers[s])
    rest = tree.assoc_rest_distance
    inverse_sq = np.where(rest > _MIN_REST_DISTANCE,
                          1.0 / np.maximum(rest, _MIN_REST_DISTANCE) ** 2, 0.0)
    return HeuristicBinding(np.ascontiguousarray(tree.rest_centers),
                            np.ascontiguousarray(tree.rest_radii),
                            np.ascontiguousarray(start), np.ascontiguousarray(
                                tree.assoc_vertices),
                            w, np.ascontiguousarray(inverse_sq), coarse)


@njit(cache=True, nogil=True, fastmath=True)
def coarse_displacement(coarse, rest_coarse, out):
    """Write coarse - rest_coarse into out, (M, 3) float64 metres (once, not per V_i)."""
    for v in range(coarse.shape[0]):
        out[v, 0] = coarse[v, 0] - rest_coarse[v, 0]
        out[v, 1] = coarse[v, 1] - rest_coarse[v, 1]
        out[v, 2] = coarse[v, 2] - rest_coarse[v, 2]


@njit(cache=True, nogil=True, fastmath=True)
def heuristic_sphere(s, rest_centers, rest_radii, start, vertices, weight, inverse_sq,
                     displacement, coarse):
    """Return (cx, cy, cz, r) of sphere ``s`` after the paper's Sec. 4.4 update.

    c' = c + sum w_j (q'_j - q_j); r' = r * max_j |q'_j - c'| / d_j (inverse_sq = 1 / d_j^2);
    a sphere whose every association sits at its centre keeps its radius.
    displacement: (M, 3) q' - q (:func:`coarse_displacement`); coarse: (M, 3) q'.
    """
    first = start[s]
    stop = start[s + 1]
    cx = rest_centers[s, 0]
    cy = rest_centers[s, 1]
    cz = rest_centers[s, 2]
    for k in range(first, stop):
        j = vertices[k]
        w = weight[k]
        cx += w * displacement[j, 0]
        cy += w * displacement[j, 1]
        cz += w * displacement[j, 2]
    ratio_sq = 0.0
    for k in range(first, stop):
        j = vertices[k]
        d_sq = ((coarse[j, 0] - cx) ** 2 + (coarse[j, 1] - cy) ** 2
                + (coarse[j, 2] - cz) ** 2)
        ratio_sq = max(ratio_sq, d_sq * inverse_sq[k])
    ratio = np.sqrt(ratio_sq) if ratio_sq > 0.0 else 1.0
    return cx, cy, cz, ratio * rest_radii[s]


@njit(cache=True, nogil=True, fastmath=True)
def update_heuristic_kernel(b, coarse, out_centers, out_radii):
    """Paper Sec. 4.4 for every sphere of a binding (:func:`heuristic_sphere`).

    b: HeuristicBinding; coarse: (M, 3) float64 m current positions; out_centers (S, 3),
    out_radii (S,) float64 m.
    """
    displacement = np.empty_like(coarse)
    coarse_displacement(coarse, b.rest_coarse, displacement)
    for s in range(b.rest_centers.shape[0]):
        cx, cy, cz, r = heuristic_sphere(s, b.rest_centers, b.rest_radii, b.assoc_start,
                                         b.assoc_vertices, b.assoc_weight,
                                         b.assoc_inverse_sq, displacement, coarse)
        out_centers[s, 0] = cx
        out_centers[s, 1] = cy
        out_centers[s, 2] = cz
        out_radii[s] = r


class ConservativeBinding(NamedTuple):
    """Data of the conservative update (see the module docstring).

    rest_radii: (S,) float64 m. center_triple: (S, 3) int32 coarse surface vertices of each
    centre's rigid link; center_weight: (S, 3) float64 origin weights; center_coords:
    (S, 3) float64 m link coordinates; center_rest_frame: (S, 3, 3) rows e0, e1, e2 at rest.
    support_start: (S + 1,) int64 CSR into support_vertex / support_local: the coarse
    vertices steering the sphere's surface and their rest coordinates (metres) in the
    centre's rest frame, relative to the link origin. constants: (S, 5) float64 -- W,
    2 l_max (m), K_a, K_m (1), K_q (1/m).
    """

    rest_radii: np.ndarray
    center_triple: np.ndarray
    center_weight: np.ndarray
    center_coords: np.ndarray
    center_rest_frame: np.ndarray
    support_start: np.ndarray
    support_vertex: np.ndarray
    support_local: np.ndarray
    constants: np.ndarray


@njit(cache=True)
def _touching_kernel(corners, candidates, cx, cy, cz, radius, out):
    """out[k] = candidates[k] touches the sphere: closest point within the radius."""
    r2 = radius * radius * (1.0 + 1e-9)
    for k in range(candidates.shape[0]):
        x, y, z, _ = closest_on_triangle(cx, cy, cz, corners, candidates[k])
        out[k] = (x - cx) ** 2 + (y - cy) ** 2 + (z - cz) ** 2 <= r2


def _faces_touching(corners: np.ndarray, center: np.ndarray, radius: float) -> np.ndarray:
    """Faces (indices) that have a point inside or on the sphere (exact test)."""
    mid = corners.mean(axis=1)
    reach = np.max(np.linalg.norm(corners - mid[:, None, :], axis=2), axis=1)
    near = np.flatnonzero(np.linalg.norm(mid - center, axis=1) <= radius + reach)
    hit = np.empty(near.shape[0], dtype=np.bool_)
    _touching_kernel(corners, near.astype(np.int64), float(center[0]), float(center[1]),
                     float(center[2]), float(radius), hit)
    return near[hit]


def _dense_steering(steering, coarse: np.ndarray):
    """Return the per-dense-vertex data of the motion bound.

    For a RigidLinks or BarycentricEmbedding: coarse vertex ids (N, 4) (-1 padded), sum |w|
    (N,), link length (N,), K_a (N,), K_m (N,), K_q (N,).
    """
    if isinstance(steering, RigidLinks) or hasattr(steering, 'vertex_triple'):
        tri = steering.triples[steering.vertex_triple].astype(np.int64)
        n = tri.shape[0]
        ids = np.full((n, 4), -1, dtype=np.int64)
        ids[:, :3] = tri
        wsum = np.abs(steering.weights).sum(axis=1)
        length = np.linalg.norm(steering.coords, axis=1)
        q0, q1, q2 = coarse[tri[:, 0]], coarse[tri[:, 1]], coarse[tri[:, 2]]
        a = np.linalg.norm(q1 - q0, axis=1)
        b = np.linalg.norm(q2 - q0, axis=1)
        m = np.linalg.norm(np.cross(q1 - q0, q2 - q0), axis=1)
        with np.errstate(divide='ignore', invalid='ignore'):
            k_a = np.where(a > 0, 4.0 * length / a, np.inf)
            k_m = np.where(m > 0, 4.0 * length * (a + b) / m, np.inf)
            k_q = np.where(m > 0, 8.0 * length / m, np.inf)
        return ids, wsum, length, k_a, k_m, k_q
    if isinstance(steering, BarycentricEmbedding) or hasattr(steering, 'tet_ids'):
        ids = steering.tets[steering.tet_ids].astype(np.int64)
        n = ids.shape[0]
        zero = np.zeros(n)
        return ids, np.abs(steering.weights).sum(axis=1), zero, zero, zero, zero
    raise TypeError('steering must be RigidLinks or BarycentricEmbedding')


def bind_conservative(tree: SphereTree, dense_rest: np.ndarray, dense_faces: np.ndarray,
                      coarse_rest: np.ndarray, surface_vertex_ids: np.ndarray,
                      steering) -> ConservativeBinding:
    """Precompute the conservative update of ``tree`` for a dense mesh steered by ``steering``.

    dense_rest: (N, 3) float64 m; dense_faces: (F, 3); coarse_rest: (M, 3) float64 m;
    surface_vertex_ids: coarse surface vertices (the centres' links use them); steering: the
    RigidLinks or BarycentricEmbedding that moves the dense mesh.
    """
    coarse = np.ascontiguousarray(coarse_rest, dtype=np.float64)
    dense = np.asarray(dense_rest, dtype=np.float64)
    faces = np.asarray(dense_faces, dtype=np.int64)
    links = bind_rigid_links(tree.rest_centers, coarse, surface_vertex_ids,
                             source='sphere centres')
    triple = links.triples[links.vertex_triple]
    frames = links.rest_frames[links.vertex_triple]          # (S, 3, 3) rows
    origin = np.einsum('si,sij->sj', links.weights, coarse[triple])
    ids, wsum, length, k_a, k_m, k_q = _dense_steering(steering, coarse)
    corners = np.ascontiguousarray(dense[faces])
    s_count = tree.sphere_count
    starts = np.zeros(s_count + 1, dtype=np.int64)
    support, local = [], []
    constants = np.zeros((s_count, 5))
    for s in range(s_count):
        touching = _faces_touching(corners, tree.rest_centers[s], tree.rest_radii[s])
        verts = np.unique(faces[touching]) if touching.size else np.zeros(0, dtype=np.int64)
        coarse_ids = np.unique(ids[verts].reshape(-1))
        coarse_ids = coarse_ids[coarse_ids >= 0]
        coarse_ids = np.union1d(coarse_ids, triple[s])
        support.append(coarse_ids)
        local.append((coarse[coarse_ids] - origin[s]) @ frames[s].T)
        starts[s + 1] = starts[s] + coarse_ids.shape[0]
        if verts.size:
            constants[s] = (wsum[verts].max(), 2.0 * length[verts].max(), k_a[verts].max(),
                            k_m[verts].max(), k_q[verts].max())
        else:
            constants[s, 0] = 1.0
    if not np.all(np.isfinite(constants)):
        raise ValueError('a dense vertex is steered by a degenerate coarse triple')
    return ConservativeBinding(np.ascontiguousarray(tree.rest_radii),
                               np.ascontiguousarray(triple.astype(np.int32)),
                               np.ascontiguousarray(links.weights),
                               np.ascontiguousarray(links.coords),
                               np.ascontiguousarray(frames), starts,
                               np.concatenate(support).astype(np.int32),
                               np.ascontiguousarray(np.concatenate(local)), constants)


@njit(cache=True, nogil=True, fastmath=True)
def update_conservative_kernel(b, coarse, out_centers, out_radii):
    """Conservative update: rigid-link centre, radius grown by the motion bound E_i.

    b: ConservativeBinding; coarse: (M, 3) float64 m; out_centers (S, 3), out_radii (S,).
    """
    triple = b.center_triple
    cweight = b.center_weight
    ccoords = b.center_coords
    rest_frame = b.center_rest_frame
    sstart = b.support_start
    svertex = b.support_vertex
    slocal = b.support_local
    constants = b.constants
    rest_radii = b.rest_radii
    for s in range(rest_radii.shape[0]):
        i0 = triple[s, 0]
        i1 = triple[s, 1]
        i2 = triple[s, 2]
        ox = (cweight[s, 0] * coarse[i0, 0] + cweight[s, 1] * coarse[i1, 0]
              + cweight[s, 2] * coarse[i2, 0])
        oy = (cweight[s, 0] * coarse[i0, 1] + cweight[s, 1] * coarse[i1, 1]
              + cweight[s, 2] * coarse[i2, 1])
        oz = (cweight[s, 0] * coarse[i0, 2] + cweight[s, 1] * coarse[i1, 2]
              + cweight[s, 2] * coarse[i2, 2])
        ax = coarse[i1, 0] - coarse[i0, 0]
        ay = coarse[i1, 1] - coarse[i0, 1]
        az = coarse[i1, 2] - coarse[i0, 2]
        bx = coarse[i2, 0] - coarse[i0, 0]
        by = coarse[i2, 1] - coarse[i0, 1]
        bz = coarse[i2, 2] - coarse[i0, 2]
        nx = ay * bz - az * by
        ny = az * bx - ax * bz
        nz = ax * by - ay * bx
        n_sq = nx * nx + ny * ny + nz * nz
        a_sq = ax * ax + ay * ay + az * az
        if n_sq > 1e-20 * a_sq * (bx * bx + by * by + bz * bz) and a_sq > 0.0:
            inv_n = 1.0 / np.sqrt(n_sq)
            inv_a = 1.0 / np.sqrt(a_sq)
            e0x, e0y, e0z = nx * inv_n, ny * inv_n, nz * inv_n
            e1x, e1y, e1z = -ax * inv_a, -ay * inv_a, -az * inv_a
        else:  # degenerate now: the rest frame (any rotation keeps the bound valid)
            e0x, e0y, e0z = (rest_frame[s, 0, 0], rest_frame[s, 0, 1],
                             rest_frame[s, 0, 2])
            e1x, e1y, e1z = (rest_frame[s, 1, 0], rest_frame[s, 1, 1],
                             rest_frame[s, 1, 2])
        e2x = e0y * e1z - e0z * e1y
        e2y = e0z * e1x - e0x * e1z
        e2z = e0x * e1y - e0y * e1x
        c0 = ccoords[s, 0]
        c1 = ccoords[s, 1]
        c2 = ccoords[s, 2]
        out_centers[s, 0] = ox + c0 * e0x + c1 * e1x + c2 * e2x
        out_centers[s, 1] = oy + c0 * e0y + c1 * e1y + c2 * e2y
        out_centers[s, 2] = oz + c0 * e0z + c1 * e1z + c2 * e2z
        worst = 0.0
        for k in range(sstart[s], sstart[s + 1]):
            j = svertex[k]
            l0 = slocal[k, 0]
            l1 = slocal[k, 1]
            l2 = slocal[k, 2]
            dx = coarse[j, 0] - ox - (l0 * e0x + l1 * e1x + l2 * e2x)
            dy = coarse[j, 1] - oy - (l0 * e0y + l1 * e1y + l2 * e2y)
            dz = coarse[j, 2] - oz - (l0 * e0z + l1 * e1z + l2 * e2z)
            worst = max(worst, dx * dx + dy * dy + dz * dz)
        delta = np.sqrt(worst)
        turn = np.sqrt(2.0) * ((constants[s, 2] + constants[s, 3]) * delta
                               + constants[s, 4] * delta * delta)
        out_radii[s] = rest_radii[s] + constants[s, 0] * delta + min(constants[s, 1], turn)


def update_heuristic(binding: HeuristicBinding, coarse_positions: np.ndarray,
                     out_centers: np.ndarray, out_radii: np.ndarray) -> None:
    """Check dtypes and shapes, then run :func:`update_heuristic_kernel`."""
    _check_out(binding.rest_radii.shape[0], binding.rest_coarse.shape[0], coarse_positions,
               out_centers, out_radii)
    update_heuristic_kernel(binding, coarse_positions, out_centers, out_radii)


def update_conservative(binding: ConservativeBinding, coarse_positions: np.ndarray,
                        out_centers: np.ndarray, out_radii: np.ndarray) -> None:
    """Check dtypes and shapes, then run :func:`update_conservative_kernel`."""
    top = int(max(binding.support_vertex.max(initial=0), binding.center_triple.max(initial=0)))
    _check_out(binding.rest_radii.shape[0], top + 1, coarse_positions, out_centers, out_radii,
               at_least=True)
    update_conservative_kernel(binding, coarse_positions, out_centers, out_radii)


def _check_out(spheres, vertices, coarse, centers, radii, at_least=False):
    for name, array, shape in (('coarse_positions', coarse, (vertices, 3)),
                               ('out_centers', centers, (spheres, 3)),
                               ('out_radii', radii, (spheres,))):
        if not isinstance(array, np.ndarray) or array.dtype != np.float64 \
                or not array.flags.c_contiguous:
            raise TypeError(f'{name} must be a C-contiguous float64 numpy array')
        ok = (array.shape[0] >= shape[0] and array.shape[1:] == shape[1:]) if (
            at_least and name == 'coarse_positions') else array.shape == shape
        if not ok:
            raise ValueError(f'{name} has shape {array.shape}, expected {shape}')
