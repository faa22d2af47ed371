"""Slow, obviously-correct references for traversal, response and exact contact.

Nothing here is fast or clever: plain loops and whole-array numpy, written to be read. The
tests compare the numba kernels of ``dftc_ros.core.collision.traversal``, ``response`` and
``exact_contact`` against these functions.
"""

from dftc_ros.core.spheretree.layout import tree_from_levels
import numpy as np


# --------------------------------------------------------------------------------------------
# A small deterministic sphere-tree builder for tests (top-down split of surface points).

def blob_points(seed, count=300, radius=0.1, wobble=0.3):
    """Return (count, 3) points on a bumpy closed surface around the origin, metres."""
    rng = np.random.default_rng(seed)
    direction = rng.normal(size=(count, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    bump = 1.0 + wobble * np.sin(3.0 * direction[:, 0]) * np.cos(2.0 * direction[:, 1])
    return radius * bump[:, None] * direction


def blob_tree(seed, offset=(0.0, 0.0, 0.0), branching=4, depth=3, nested=True, min_points=3,
              count=300):
    """Return (tree, coarse vertices (M, 3)) of a blob moved by ``offset``, metres."""
    points = blob_points(seed, count) + np.asarray(offset, dtype=float)
    coarse = points[::7].copy()
    tree = build_test_tree(points, coarse, branching=branching, depth=depth, nested=nested,
                           min_points=min_points)
    return tree, coarse


def build_test_tree(points, coarse_vertices, branching=4, depth=3, nested=True,
                    min_points=3, vertices_per_sphere=3):
    """Build a sphere tree over ``points`` by recursive splitting into ``branching`` groups.

    points: (P, 3) float -- surface samples, metres.
    coarse_vertices: (M, 3) float -- coarse rest vertices for the V_i associations.
    branching, depth: children per node and levels below the root.
    nested: True makes every parent enclose its children's spheres (then a leaf pair can only
        overlap if all its ancestor pairs do); False fits each sphere to its own points only
        (a wrapped hierarchy: children may stick out of the parent).
    min_points: a group with fewer points stays a leaf (leaves at several levels).
    vertices_per_sphere: |V_i|, the closest coarse vertices to the sphere centre.

    Groups are cut along the longest axis of their bounding box into ``branching`` slices of
    equal point count. Each sphere is centred on its group's bounding-box centre.
    """
    points = np.asarray(points, dtype=float)
    coarse_vertices = np.asarray(coarse_vertices, dtype=float)
    groups = [[np.arange(points.shape[0])]]   # per level: list of point-index arrays
    parents = [[-1]]
    for _ in range(depth):
        next_groups, next_parents = [], []
        for parent_index, group in enumerate(groups[-1]):
            if group.shape[0] < max(min_points, branching):
                continue
            extent = points[group].max(axis=0) - points[group].min(axis=0)
            axis = int(np.argmax(extent))
            ordered = group[np.argsort(points[group, axis], kind='stable')]
            for piece in np.array_split(ordered, branching):
                if piece.shape[0]:
                    next_groups.append(piece)
                    next_parents.append(parent_index)
        if not next_groups:
            break
        groups.append(next_groups)
        parents.append(next_parents)
    centers = [[] for _ in groups]
    radii = [[] for _ in groups]
    for lvl in range(len(groups) - 1, -1, -1):
        for index, group in enumerate(groups[lvl]):
            box_low = points[group].min(axis=0)
            box_high = points[group].max(axis=0)
            center = 0.5 * (box_low + box_high)
            radius = float(np.max(np.linalg.norm(points[group] - center, axis=1)))
            if nested and lvl + 1 < len(groups):
                for child, parent_index in enumerate(parents[lvl + 1]):
                    if parent_index == index:
                        reach = (np.linalg.norm(centers[lvl + 1][child] - center)
                                 + radii[lvl + 1][child])
                        radius = max(radius, float(reach))
            centers[lvl].append(center)
            radii[lvl].append(max(radius, 1e-9))
    assoc = []
    for lvl in range(len(groups)):
        level_assoc = []
        for center in centers[lvl]:
            dist = np.linalg.norm(coarse_vertices - center, axis=1)
            level_assoc.append(np.argsort(dist, kind='stable')[:vertices_per_sphere])
        assoc.append(level_assoc)
    return tree_from_levels([np.array(c) for c in centers], [np.array(r) for r in radii],
                            [np.array(p) for p in parents], assoc, coarse_vertices)


# --------------------------------------------------------------------------------------------
# Traversal references.

def spheres_overlap(center_a, radius_a, center_b, radius_b):
    """Return True when two closed balls intersect (touching counts)."""
    return float(np.sum((center_a - center_b) ** 2)) <= (radius_a + radius_b) ** 2


def leaves(tree):
    """Local indices of the leaves of ``tree``."""
    return [i for i in range(tree.sphere_count) if tree.child_count[i] == 0]


def ancestor_chain(tree, sphere):
    """[root, ..., sphere]: local indices from the root down to ``sphere``."""
    chain = [sphere]
    while tree.parent[chain[-1]] >= 0:
        chain.append(int(tree.parent[chain[-1]]))
    return chain[::-1]


def brute_force_leaf_pairs(tree_a, centers_a, radii_a, tree_b, centers_b, radii_b):
    """Set of (leaf of a, leaf of b) local index pairs whose spheres overlap."""
    found = set()
    for la in leaves(tree_a):
        for lb in leaves(tree_b):
            if spheres_overlap(centers_a[la], radii_a[la], centers_b[lb], radii_b[lb]):
                found.add((la, lb))
    return found


def descent_path(tree_a, tree_b, leaf_a, leaf_b):
    """List the sphere pairs the alternating traversal tests on its way to (leaf_a, leaf_b).

    Returns a list of (sphere of a, sphere of b) local pairs, root pair first. The rule: the
    pair is (first, second); the second descends while it has children and the child moves to
    the first slot; when the second is a leaf the first descends in place.
    """
    chain_a = ancestor_chain(tree_a, leaf_a)
    chain_b = ancestor_chain(tree_b, leaf_b)
    chain = {'a': chain_a, 'b': chain_b}
    depth = {'a': 0, 'b': 0}
    first, second = 'a', 'b'
    path = []
    while True:
        path.append((chain_a[depth['a']], chain_b[depth['b']]))
        first_leaf = depth[first] == len(chain[first]) - 1
        second_leaf = depth[second] == len(chain[second]) - 1
        if first_leaf and second_leaf:
            return path
        if not second_leaf:
            depth[second] += 1
            first, second = second, first
        else:
            depth[first] += 1


def traversal_leaf_pairs(tree_a, centers_a, radii_a, tree_b, centers_b, radii_b):
    """Set of leaf pairs an exhaustive traversal must report: every pair on the path overlaps."""
    found = set()
    for la, lb in brute_force_leaf_pairs(tree_a, centers_a, radii_a,
                                         tree_b, centers_b, radii_b):
        path = descent_path(tree_a, tree_b, la, lb)
        if all(spheres_overlap(centers_a[x], radii_a[x], centers_b[y], radii_b[y])
               for x, y in path):
            found.add((la, lb))
    return found


# --------------------------------------------------------------------------------------------
# Penalty response reference (Eq. 11 with the averaging of dftc_ros.core.collision.response).

def leaves_beneath(first_child, child_count, sphere):
    """Global leaves in the subtree of global ``sphere`` (packed first_child / child_count)."""
    if child_count[sphere] == 0:
        return [int(sphere)]
    found = []
    for k in range(child_count[sphere]):
        found += leaves_beneath(first_child, child_count, first_child[sphere] + k)
    return found


def pending_depth_cap(a, b, centers, radii, first_child, child_count):
    """Deepest any leaf pair beneath (a, b) could be: min(h_a + h_b - |O_b - O_a|, r_a + r_b).

    h: support of the leaves along the centre line; r: the largest leaf radius on each side.
    """
    offset = centers[b] - centers[a]
    distance = float(np.linalg.norm(offset))
    normal = offset / distance
    leaves_a = leaves_beneath(first_child, child_count, a)
    leaves_b = leaves_beneath(first_child, child_count, b)
    h_a = max(float(np.dot(normal, centers[u] - centers[a])) + radii[u] for u in leaves_a)
    h_b = max(float(np.dot(-normal, centers[v] - centers[b])) + radii[v] for v in leaves_b)
    return min(h_a + h_b - distance, max(radii[leaves_a]) + max(radii[leaves_b]))


def penalty_forces(contacts, centers, radii, owner, assoc, vertex_owner, positions,
                   stiffness, damping=0.0, velocities=None, centers_of_mass=None,
                   averaging=True, depth_caps=None):
    """Per-vertex penalty forces, written as plainly as possible.

    contacts: list of (sphere a, sphere b) global sphere indices (a from the first object).
    centers: (S, 3); radii: (S,); owner: (S,) object of each sphere.
    assoc: list of lists: V_i of each sphere as global coarse vertex indices.
    vertex_owner: (M,) object of each coarse vertex; positions: (M, 3) metres.
    stiffness: N/m; damping: N s/m (along the normal, only with velocities (M, 3) m/s).
    centers_of_mass: (N, 3) used as the fallback direction for coincident centres.
    averaging: divide each contact by how many contacts of its object pair share its
        vertices (see response).
    depth_caps: optional list, per contact, of the largest depth it may have (None: no cap).

    Returns (forces (M, 3) N, list of (a, b, depth, normal, magnitude) of active contacts).
    """
    active = []
    for index, (a, b) in enumerate(contacts):
        offset = centers[b] - centers[a]
        distance = float(np.linalg.norm(offset))
        depth = radii[a] + radii[b] - distance
        if depth_caps is not None and depth_caps[index] is not None and depth > 0.0:
            depth = min(depth, depth_caps[index])
        if depth <= 0.0:
            continue
        if distance > 0.0:
            normal = offset / distance
        else:
            normal = centers_of_mass[owner[b]] - centers_of_mass[owner[a]]
            norm = np.linalg.norm(normal)
            normal = normal / norm if norm > 0.0 else np.array([0.0, 0.0, 1.0])
        magnitude = stiffness * depth
        if damping > 0.0 and velocities is not None:
            v_a = np.mean([velocities[v] for v in assoc[a]], axis=0)
            v_b = np.mean([velocities[v] for v in assoc[b]], axis=0)
            magnitude -= damping * float(np.dot(v_b - v_a, normal))
        magnitude = max(magnitude, 0.0)
        active.append([a, b, depth, normal, magnitude])
    # sharing is counted among the contacts of the same object pair
    uses = {}
    for a, b, _, _, _ in active:
        mine = uses.setdefault(frozenset((owner[a], owner[b])), np.zeros(positions.shape[0]))
        for v in assoc[a]:
            mine[v] += 1
        for v in assoc[b]:
            mine[v] += 1
    forces = np.zeros_like(positions, dtype=float)
    for row in active:
        a, b, depth, normal, magnitude = row
        if averaging:
            mine = uses[frozenset((owner[a], owner[b]))]
            sharing = 0.5 * (np.mean([mine[v] for v in assoc[a]])
                             + np.mean([mine[v] for v in assoc[b]]))
            magnitude = magnitude / sharing
        row[4] = magnitude
        for v in assoc[b]:
            forces[v] += magnitude * normal / len(assoc[b])
        for v in assoc[a]:
            forces[v] -= magnitude * normal / len(assoc[a])
    return forces, active


# --------------------------------------------------------------------------------------------
# Exact contact references.

def triangles_intersect_sat(p, q):
    """Separating-axis test of two triangles p, q: (3, 3) arrays. Touching counts as contact.

    Candidate axes: both normals, the nine edge-edge cross products and the in-plane edge
    normals of both triangles (needed when they are coplanar). Two convex sets are disjoint
    exactly when one of these axes separates them.
    """
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    edges_p = [p[1] - p[0], p[2] - p[1], p[0] - p[2]]
    edges_q = [q[1] - q[0], q[2] - q[1], q[0] - q[2]]
    normal_p = np.cross(edges_p[0], edges_p[1])
    normal_q = np.cross(edges_q[0], edges_q[1])
    axes = [normal_p, normal_q]
    axes += [np.cross(e, f) for e in edges_p for f in edges_q]
    axes += [np.cross(normal_p, e) for e in edges_p]
    axes += [np.cross(normal_q, f) for f in edges_q]
    scale = max(np.abs(p).max(), np.abs(q).max(), 1e-300)
    for axis in axes:
        if np.linalg.norm(axis) <= 1e-12 * scale * scale:
            continue
        proj_p = p @ axis
        proj_q = q @ axis
        if proj_p.max() < proj_q.min() or proj_q.max() < proj_p.min():
            return False
    return True


def intersecting_triangle_pairs(vertices_a, faces_a, vertices_b, faces_b):
    """Set of (face of a, face of b) pairs that intersect, by testing every pair."""
    found = set()
    tri_a = vertices_a[faces_a]
    tri_b = vertices_b[faces_b]
    low_a, high_a = tri_a.min(axis=1), tri_a.max(axis=1)
    low_b, high_b = tri_b.min(axis=1), tri_b.max(axis=1)
    for i in range(tri_a.shape[0]):
        boxes = np.all((low_b <= high_a[i]) & (high_b >= low_a[i]), axis=1)
        for j in np.nonzero(boxes)[0]:
            if triangles_intersect_sat(tri_a[i], tri_b[j]):
                found.add((i, int(j)))
    return found


def winding_numbers(points, vertices, faces):
    """Generalized winding number of a closed triangle mesh at each point (1 inside, 0 out).

    Sum of the signed solid angles of all triangles (Van Oosterom & Strackee), over 4 pi.
    """
    points = np.asarray(points, dtype=float)
    tri = vertices[faces]
    total = np.zeros(points.shape[0])
    for i, point in enumerate(points):
        a = tri[:, 0] - point
        b = tri[:, 1] - point
        c = tri[:, 2] - point
        la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
        numerator = np.einsum('ij,ij->i', a, np.cross(b, c))
        denominator = (la * lb * lc + np.einsum('ij,ij->i', a, b) * lc
                       + np.einsum('ij,ij->i', b, c) * la + np.einsum('ij,ij->i', c, a) * lb)
        total[i] = np.sum(2.0 * np.arctan2(numerator, denominator)) / (4.0 * np.pi)
    return total


def point_triangle_distances(point, tri):
    """Distance from ``point`` (3,) to each triangle of ``tri`` (T, 3, 3), by cases.

    Where the foot of the point on the triangle's plane lies inside the triangle: the distance
    to the plane; otherwise the smallest distance to the three edge segments.
    """
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    normal = np.cross(b - a, c - a)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    height = np.einsum('ij,ij->i', point - a, normal)
    foot = point - height[:, None] * normal
    inside = np.ones(tri.shape[0], dtype=bool)
    edge_distance = np.full(tri.shape[0], np.inf)
    for u, v in ((a, b), (b, c), (c, a)):
        side = np.einsum('ij,ij->i', np.cross(v - u, foot - u), normal)
        inside &= side >= 0.0
        t = np.clip(np.einsum('ij,ij->i', point - u, v - u)
                    / np.einsum('ij,ij->i', v - u, v - u), 0.0, 1.0)
        nearest = u + t[:, None] * (v - u)
        edge_distance = np.minimum(edge_distance, np.linalg.norm(point - nearest, axis=1))
    return np.where(inside, np.abs(height), edge_distance)


def penetration_depths(points, vertices, faces):
    """Depth of each point inside a closed mesh (distance to the surface), 0 outside."""
    inside = winding_numbers(points, vertices, faces) > 0.5
    depth = np.zeros(len(points))
    tri = vertices[faces]
    for i in np.nonzero(inside)[0]:
        depth[i] = point_triangle_distances(points[i], tri).min()
    return depth


# --------------------------------------------------------------------------------------------
# Broad-phase reference.

def brute_force_box_pairs(lower, upper, allowed_pairs=None):
    """Set of (i, j), i < j, whose closed boxes overlap and whose pair is allowed."""
    allowed = None if allowed_pairs is None else {tuple(sorted(p)) for p in allowed_pairs}
    found = set()
    for i in range(len(lower)):
        for j in range(i + 1, len(lower)):
            if np.all(lower[i] <= upper[j]) and np.all(lower[j] <= upper[i]):
                if allowed is None or (i, j) in allowed:
                    found.add((i, j))
    return found
