"""Slow, obviously correct references for the sphere-tree kernels (numpy only, small inputs)."""

from itertools import combinations

import numpy as np


def closest_point_on_triangles(p, corners):
    """Closest point of each triangle (F, 3, 3) to p (3,): by projection and edge clamping.

    Returns points (F, 3). Plain geometry: project onto the plane; if the projection falls
    inside (barycentric coordinates >= 0) it is the answer, otherwise the closest point is
    on one of the three edges (each a clamped segment projection).
    """
    a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
    n = np.cross(b - a, c - a)
    nn = np.einsum('ij,ij->i', n, n)
    safe = np.where(nn > 0, nn, 1.0)
    proj = p - (np.einsum('ij,ij->i', p - a, n) / safe)[:, None] * n
    v0, v1, v2 = b - a, c - a, proj - a
    d00 = np.einsum('ij,ij->i', v0, v0)
    d01 = np.einsum('ij,ij->i', v0, v1)
    d11 = np.einsum('ij,ij->i', v1, v1)
    d20 = np.einsum('ij,ij->i', v2, v0)
    d21 = np.einsum('ij,ij->i', v2, v1)
    den = np.where(d00 * d11 - d01 * d01 != 0, d00 * d11 - d01 * d01, 1.0)
    v = (d11 * d20 - d01 * d21) / den
    w = (d00 * d21 - d01 * d20) / den
    inside = (nn > 0) & (v >= 0) & (w >= 0) & (v + w <= 1)
    best = np.full(a.shape[0], np.inf)
    out = np.empty_like(a)
    for u, s in ((a, b), (b, c), (c, a)):
        e = s - u
        t = np.clip(np.einsum('ij,ij->i', p - u, e) / np.maximum(
            np.einsum('ij,ij->i', e, e), 1e-300), 0.0, 1.0)
        q = u + t[:, None] * e
        d = np.sum((q - p) ** 2, axis=1)
        closer = d < best
        best[closer] = d[closer]
        out[closer] = q[closer]
    out[inside] = proj[inside]
    return out


def winding_number(vertices, faces, p):
    """Generalized winding number of the surface at p (van Oosterom-Strackee solid angles)."""
    tri = vertices[faces] - p
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
    det = np.einsum('ij,ij->i', a, np.cross(b, c))
    den = (la * lb * lc + np.einsum('ij,ij->i', a, b) * lc + np.einsum('ij,ij->i', b, c) * la
           + np.einsum('ij,ij->i', c, a) * lb)
    return float(np.arctan2(det, den).sum() / (2.0 * np.pi))


def signed_distance(vertices, faces, points):
    """(P,) exact distance to the closest triangle, negative where the winding number > 1/2."""
    corners = np.asarray(vertices, dtype=float)[np.asarray(faces)]
    out = np.empty(len(points))
    for i, p in enumerate(points):
        d = np.sqrt(np.min(np.sum((closest_point_on_triangles(p, corners) - p) ** 2, axis=1)))
        out[i] = -d if winding_number(np.asarray(vertices, float), faces, p) > 0.5 else d
    return out


def _sphere_through(support):
    """Smallest sphere with every point of the support (1..4 points) on its boundary."""
    pts = np.asarray(support, dtype=float)
    if len(pts) == 1:
        return pts[0], 0.0
    # centre = p0 + sum t_k (p_k - p0), equidistant from all support points (in their span)
    d = pts[1:] - pts[0]
    gram = d @ d.T
    rhs = 0.5 * np.einsum('ij,ij->i', d, d)
    try:
        t = np.linalg.solve(gram, rhs)
    except np.linalg.LinAlgError:
        return None
    centre = pts[0] + t @ d
    return centre, float(np.linalg.norm(pts[0] - centre))


def enclosing_sphere(points):
    """Smallest enclosing sphere by brute force over every support of 1..4 points."""
    pts = np.asarray(points, dtype=float)
    best = None
    for size in range(1, min(4, len(pts)) + 1):
        for support in combinations(range(len(pts)), size):
            ball = _sphere_through(pts[list(support)])
            if ball is None:
                continue
            c, r = ball
            if np.all(np.linalg.norm(pts - c, axis=1) <= r * (1 + 1e-9) + 1e-12):
                if best is None or r < best[1]:
                    best = (c, r)
    return best


def sphere_error(vertices, faces, centre, radius, directions):
    """Largest distance to the surface of a sample point of the sphere lying outside."""
    samples = centre + radius * np.asarray(directions)
    sd = signed_distance(vertices, faces, samples)
    return float(max(0.0, sd.max()))


def heuristic_update(rest_centers, rest_radii, assoc, weights, coarse_rest, coarse_now):
    """Paper Sec. 4.4, one sphere at a time: weighted mean displacement, max distance ratio."""
    centers = np.empty_like(rest_centers)
    radii = np.empty_like(rest_radii)
    for s, (ids, w) in enumerate(zip(assoc, weights)):
        shift = np.sum(np.asarray(w)[:, None] * (coarse_now[ids] - coarse_rest[ids]), axis=0)
        centers[s] = rest_centers[s] + shift
        rest_d = np.linalg.norm(coarse_rest[ids] - rest_centers[s], axis=1)
        new_d = np.linalg.norm(coarse_now[ids] - centers[s], axis=1)
        keep = rest_d > 1e-12
        radii[s] = rest_radii[s] * (np.max(new_d[keep] / rest_d[keep]) if keep.any() else 1.0)
    return centers, radii


def coverage_gaps(points, centers, radii):
    """(P,) min over spheres of |p - c| - r (negative: covered), by full broadcasting."""
    d = np.linalg.norm(np.asarray(points)[:, None, :] - np.asarray(centers)[None], axis=2)
    return np.min(d - np.asarray(radii)[None], axis=1)
