"""Slow, literal reference of the rigid links of the paper, Sec. 3.1-3.2, Eq. 1-10.

One dense vertex at a time, with the three closest coarse surface vertices found by sorting
all distances; the weights of Eq. 3 are divided by two (as printed they sum to two); the
projections and signs of Eq. 7-8 are kept as separate magnitudes and signs.
"""

import numpy as np


def closest_three(p, coarse, surface_ids):
    """Return the indices of the three surface vertices closest to p, closest first."""
    distances = np.linalg.norm(coarse[surface_ids] - p, axis=1)
    return [int(surface_ids[i]) for i in np.argsort(distances, kind='stable')[:3]]


def _axes(q0, q1, q2):
    n = np.cross(q1 - q0, q2 - q0)  # Eq. 4
    a = np.cross(q1 - q0, n)  # Eq. 5
    return [n, q0 - q1, a]  # Eq. 6


def bind_vertex(p, q0, q1, q2):
    """Return (weights a_i, signs x_i, magnitudes |Pr_i|) of the rigid link of p."""
    d = [np.linalg.norm(q - p) for q in (q0, q1, q2)]  # Eq. 2
    total = sum(d)
    weights = np.array([(d[1] + d[2]) / total, (d[0] + d[2]) / total,
                        (d[1] + d[0]) / total]) / 2.0  # Eq. 3, normalized
    origin = weights[0] * q0 + weights[1] * q1 + weights[2] * q2  # Eq. 1
    link = p - origin
    signs, magnitudes = [], []
    for e in _axes(q0, q1, q2):
        projection = (link @ e) / (e @ e) * e
        magnitude = np.linalg.norm(projection)
        signs.append(np.sign(e @ projection) if magnitude > 0 else 1.0)  # Eq. 7
        magnitudes.append(magnitude)
    return weights, np.array(signs), np.array(magnitudes)


def steer_vertex(q0, q1, q2, weights, signs, magnitudes):
    """Return the steered position of one dense vertex: Eq. 1, 9 and 10."""
    origin = weights[0] * q0 + weights[1] * q1 + weights[2] * q2
    link = np.zeros(3)
    for sign, magnitude, e in zip(signs, magnitudes, _axes(q0, q1, q2)):
        link += sign * magnitude * e / np.linalg.norm(e)  # Eq. 9
    return origin + link  # Eq. 10


def steer_all(dense_rest, coarse_rest, surface_ids, coarse_now):
    """Bind every dense vertex to its three closest surface vertices and steer it."""
    out = np.zeros_like(np.asarray(dense_rest, dtype=float))
    for n, p in enumerate(dense_rest):
        ids = closest_three(p, coarse_rest, surface_ids)
        link = bind_vertex(p, *coarse_rest[ids])
        out[n] = steer_vertex(*coarse_now[ids], *link)
    return out


def barycentric_brute_force(p, coarse, tets):
    """Return (tet index, barycentric weights (4,)) of p in its best tet.

    The best tet has the largest smallest barycentric coordinate, searched over every tet.
    """
    best, best_weights, best_score = -1, None, -np.inf
    for t, tet in enumerate(tets):
        q = coarse[tet]
        local = np.linalg.solve(np.column_stack([q[1] - q[0], q[2] - q[0], q[3] - q[0]]),
                                p - q[0])
        weights = np.concatenate([[1.0 - local.sum()], local])
        if weights.min() > best_score:
            best, best_weights, best_score = t, weights, weights.min()
    return best, best_weights
