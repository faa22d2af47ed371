"""Numba kernels of the penalty contact response (see :mod:`dftc_ros.core.collision.response`).

``response_kernel`` takes the leaf pairs, then PAIRLIST from its end, under the query's timer;
``penalty_kernel`` computes each contact's depth, normal and force (Eq. 11) and spreads it over
the spheres' associated coarse vertices; ``summary_kernel`` sums the net force and torque per
object. The Python entry point and the answer type are in ``response.py``.
"""

from dftc_ros.core.collision.clock import (add_move, CLOCK_MONOTONIC, clock_seconds, time_left,
                                           TIMER_ROW_COST, TIMER_SPHERE_COST)
from dftc_ros.core.collision.packed_update import move_lazy_rows
from dftc_ros.core.collision.pending_bound import pending_depth_bound
from numba import njit
import numpy as np


@njit(cache=True, nogil=True)
def held_contact_force(stiffness, damping, depth, approach, inverse_mass, dt):
    """Return the normal force (N, >= 0) of one contact, held over the cycle ``dt``.

    depth: penetration, metres; approach: closing rate along the normal, m/s (positive when
    the spheres move into each other); inverse_mass: 1 / the reduced mass of the two sides,
    1/kg. With ``inverse_mass * dt > 0`` it is the backward-Euler force of the spring and
    damper on that mass over the cycle, ``(k d + (k dt + c) ddot) / (1 + (k dt^2 + c dt) / m)``
    (stable for every k, c >= 0: contact_model's docstring); otherwise the plain penalty
    ``k d + c ddot`` (nothing the force could move).
    """
    if inverse_mass > 0.0 and dt > 0.0:
        f = (stiffness * depth + (stiffness * dt + damping) * approach) / (
            1.0 + (stiffness * dt + damping) * dt * inverse_mass)
    else:
        f = stiffness * depth + damping * approach
    return f if f > 0.0 else 0.0


@njit(cache=True, nogil=True)
def penalty_kernel(collisions, pending, rows, centers, radii, owner, assoc_start,
                   assoc_vertices, assoc_weights, velocities, use_velocity, stiffness, damping,
                   inverse_mass, limits, centers_of_mass, averaging, depth, normal, magnitude,
                   active, uses, forces, leaf_order, leaf_start, leaf_stop, timer, reserve,
                   leaf_cost, lazy):
    """Compute Eq. 11 penalty forces of sphere-pair contacts and spread them on coarse vertices.

    collisions: (C, 3) int32 -- COLLISIONLIST; pending: (Q, 3) int32 -- PAIRLIST rows used
        (assumed colliding); both (sphere a, sphere b, object pair), global sphere indices.
        Processed in this order: every COLLISIONLIST row (leaf level), then PAIRLIST from
        its end (the deepest, most refined generation) to its start.
    rows: (C + Q, 3) int32 out -- the rows in processing order.
    leaf_order, leaf_start, leaf_stop: the TreeSet's leaf ranges: a pending row's depth is
        capped by :func:`~dftc_ros.core.collision.pending_bound.pending_depth_bound`.
    timer: clock timer (:mod:`dftc_ros.core.collision.clock`); the kernel stops when less
        than ``reserve`` seconds plus the next row's estimated cost are left (later rows are
        skipped): it reads the clock every 32 rows and whenever the estimated cost of the
        rows since the last reading uses up the time that reading left. Every row is
        estimated at ``timer[TIMER_ROW_COST]`` seconds (its share of the spreading after the
        stop), a PAIRLIST row also at ``leaf_cost`` seconds per leaf beneath its two spheres
        (a root row costs a pass over both trees' leaves) and, when its objects' spheres are
        not current yet, at ``timer[TIMER_SPHERE_COST]`` seconds per sphere they move.
    lazy: the lazy sphere update (:mod:`~dftc_ros.core.collision.packed_update`): the
        spheres of PAIRLIST rows and their leaves are made current before they are read
        (COLLISIONLIST spheres were read, hence made current, by the traversal).
    centers: (S, 3) float64, metres; radii: (S,) float64, metres.
    owner: (S,) int32 -- object of each sphere.
    assoc_start: (S + 1,) int64; assoc_vertices: (A,) int32 -- V_i, global vertex indices.
    assoc_weights: (A,) float64 -- share of sphere i's force on each vertex of V_i (sums to 1
        over V_i; 1 / |V_i| is the paper's even split); also weighs V_i's mean velocity.
    velocities: (M, 3) float64, m/s -- coarse vertex velocities, read only when use_velocity.
    stiffness, damping: (P,) float64 -- N/m and N s/m per object pair.
    inverse_mass: (S,) float64, 1/kg -- 1 / mass of each sphere's V_i (0: cannot move), or
        empty for the plain penalty; limits: (5,) float64 -- (cycle dt s, inverse-mass factor,
        floor of c per unit k s, 2 zeta, damping auto 1/0): a contact of spheres whose
        inverse masses sum to u > 0 takes :func:`held_contact_force` over dt with the inverse
        mass w = limits[1] u and, when damping is auto, c = max(limits[2] k,
        limits[3] sqrt(k / u)) (contact_model.contact_limits).
    centers_of_mass: (N, 3) float64, metres -- fallback direction for coincident centres.
    averaging: divide each contact by its vertex sharing within its object pair
        (:func:`spread_shared`, see the response module's docstring).
    depth: (K,) float64 out, metres; normal: (K, 3) float64 out, unit, a -> b.
    magnitude: (K,) float64 out, N -- force on b along normal after sharing.
    active: (K,) bool out -- spheres overlap (depth > 0).
    uses: (M,) float64 scratch out -- active contacts using each vertex.
    forces: (M, 3) float64 out, N -- force on every coarse vertex.

    Returns (rows processed (the first ones of ``rows``), leaves beneath the PAIRLIST rows
    processed, seconds those rows took on CLOCK_MONOTONIC (sphere moves included; the moves
    are also added to ``timer[TIMER_MOVE_SECONDS]``), the CLOCK_MONOTONIC reading when the
    rows were done, and the reading when their forces were spread: the spreading grows with
    the rows processed, ``timer[TIMER_ROW_COST]`` per row).
    """
    collision_count = collisions.shape[0]
    pending_count = pending.shape[0]
    count = collision_count + pending_count
    for v in range(forces.shape[0]):
        uses[v] = 0.0
        forces[v, 0] = 0.0
        forces[v, 1] = 0.0
        forces[v, 2] = 0.0
    object_stamp, epochs, object_start, object_stop, sphere_owner = (
        lazy[0], lazy[1], lazy[2], lazy[3], lazy[4])
    epoch = epochs[0]
    lazy_on = object_stamp.shape[0] > 0
    computed = 0
    processed = count
    credit = 0.0        # seconds the last clock reading left, less the rows' estimates since
    leaves = 0
    pending_start = 0.0
    row_cost = timer[TIMER_ROW_COST]
    sphere_cost = timer[TIMER_SPHERE_COST]
    for k in range(count):
        cost = row_cost
        span = 0
        if k < collision_count:
            a = collisions[k, 0]
            b = collisions[k, 1]
            pair = collisions[k, 2]
        else:
            q = pending_count - 1 - (k - collision_count)
            a = pending[q, 0]
            b = pending[q, 1]
            pair = pending[q, 2]
            span = leaf_stop[a] - leaf_start[a] + leaf_stop[b] - leaf_start[b]
            cost += leaf_cost * span
            if lazy_on:   # spheres this row would move first
                o = sphere_owner[a]
                if object_stamp[o] != epoch:
                    cost += sphere_cost * (object_stop[o] - object_start[o])
                o_b = sphere_owner[b]
                if o_b != o and object_stamp[o_b] != epoch:
                    cost += sphere_cost * (object_stop[o_b] - object_start[o_b])
        if (k & 31) == 0 or cost > credit:
            # after the stop: the reserve and the spreading of the k rows taken so far
            after = reserve + row_cost * k
            credit = time_left(timer, after + cost) - after
            if k > 0 or cost > 0.0:
                if credit < cost:
                    processed = k
                    break
        credit -= cost
        if k >= collision_count:
            if k == collision_count:
                pending_start = clock_seconds(CLOCK_MONOTONIC)
            leaves += span
            if lazy_on:   # the bound reads the leaves: their objects must be current
                for s in (a, b):
                    o = sphere_owner[s]
                    if object_stamp[o] != epoch:
                        object_stamp[o] = epoch
                        moving = clock_seconds(CLOCK_MONOTONIC)
                        moved = move_lazy_rows(lazy, object_start[o], object_stop[o],
                                               centers, radii)
                        add_move(timer, moving, moved)
                        computed += moved
        rows[k, 0] = a
        rows[k, 1] = b
        rows[k, 2] = pair
        dx = centers[b, 0] - centers[a, 0]
        dy = centers[b, 1] - centers[a, 1]
        dz = centers[b, 2] - centers[a, 2]
        distance = np.sqrt(dx * dx + dy * dy + dz * dz)
        d = radii[a] + radii[b] - distance
        depth[k] = d
        active[k] = d > 0.0
        if d <= 0.0:
            normal[k, 0] = 0.0
            normal[k, 1] = 0.0
            normal[k, 2] = 0.0
            magnitude[k] = 0.0
            continue
        if distance > 0.0:
            normal[k, 0] = dx / distance
            normal[k, 1] = dy / distance
            normal[k, 2] = dz / distance
        else:
            ox = centers_of_mass[owner[b], 0] - centers_of_mass[owner[a], 0]
            oy = centers_of_mass[owner[b], 1] - centers_of_mass[owner[a], 1]
            oz = centers_of_mass[owner[b], 2] - centers_of_mass[owner[a], 2]
            length = np.sqrt(ox * ox + oy * oy + oz * oz)
            if length > 0.0:
                normal[k, 0] = ox / length
                normal[k, 1] = oy / length
                normal[k, 2] = oz / length
            else:
                normal[k, 0] = 0.0
                normal[k, 1] = 0.0
                normal[k, 2] = 1.0
        if k >= collision_count:
            # untested pair: no deeper than its leaves could be (pending_bound)
            bound = pending_depth_bound(a, b, normal[k, 0], normal[k, 1], normal[k, 2],
                                        distance, centers, radii, leaf_order, leaf_start,
                                        leaf_stop)
            if bound < d:
                d = bound
                depth[k] = d
            if d <= 0.0:
                active[k] = False
                normal[k, 0] = 0.0
                normal[k, 1] = 0.0
                normal[k, 2] = 0.0
                magnitude[k] = 0.0
                continue
        k_c = stiffness[pair]
        c_c = damping[pair]
        w = 0.0
        if inverse_mass.shape[0] > 0:
            u = inverse_mass[a] + inverse_mass[b]
            w = u * limits[1]
            if w > 0.0 and limits[4] > 0.0:
                c_c = max(limits[2] * k_c, limits[3] * np.sqrt(k_c / u))
        approach = 0.0
        if use_velocity and (c_c > 0.0 or w > 0.0):
            for side in range(2):
                s = a if side == 0 else b
                sign = 1.0 if side == 0 else -1.0
                start = assoc_start[s]
                stop = assoc_start[s + 1]
                for j in range(start, stop):
                    v = assoc_vertices[j]
                    approach += sign * assoc_weights[j] * (
                        velocities[v, 0] * normal[k, 0] + velocities[v, 1] * normal[k, 1]
                        + velocities[v, 2] * normal[k, 2])
        magnitude[k] = held_contact_force(k_c, c_c, d, approach, w,
                                          limits[0] if w > 0.0 else 0.0)
        for s in (a, b):
            for j in range(assoc_start[s], assoc_start[s + 1]):
                uses[assoc_vertices[j]] += 1.0
    epochs[1] += computed
    stopped = clock_seconds(CLOCK_MONOTONIC)
    pending_seconds = 0.0
    if processed > collision_count:
        pending_seconds = stopped - pending_start
    for k in range(processed, count):
        active[k] = False
    if averaging:
        spread_shared(rows, processed, active, magnitude, normal, assoc_start, assoc_vertices,
                      assoc_weights, stiffness.shape[0], uses, forces)
        return processed, leaves, pending_seconds, stopped, clock_seconds(CLOCK_MONOTONIC)
    for k in range(processed):
        if active[k]:
            spread_row(k, rows, magnitude[k], normal, assoc_start, assoc_vertices,
                       assoc_weights, forces)
    return processed, leaves, pending_seconds, stopped, clock_seconds(CLOCK_MONOTONIC)


@njit(cache=True, nogil=True, inline='always')
def spread_row(k, rows, f, normal, assoc_start, assoc_vertices, assoc_weights, forces):
    """Add row ``k``'s force ``f`` (N, on b along ``normal[k]``, -f on a) to its V_i."""
    a = rows[k, 0]
    b = rows[k, 1]
    for s in (a, b):
        for j in range(assoc_start[s], assoc_start[s + 1]):
            v = assoc_vertices[j]
            share = (f if s == b else -f) * assoc_weights[j]
            forces[v, 0] += share * normal[k, 0]
            forces[v, 1] += share * normal[k, 1]
            forces[v, 2] += share * normal[k, 2]


@njit(cache=True, nogil=True, inline='always')
def row_sharing(k, rows, assoc_start, assoc_vertices, uses):
    """Return the mean over row ``k``'s two V_i of the active rows using each vertex."""
    sharing = 0.0
    for side in range(2):
        s = rows[k, side]
        start = assoc_start[s]
        stop = assoc_start[s + 1]
        total = 0.0
        for j in range(start, stop):
            total += uses[assoc_vertices[j]]
        sharing += 0.5 * total / (stop - start)
    return sharing


@njit(cache=True, nogil=True)
def spread_shared(rows, processed, active, magnitude, normal, assoc_start, assoc_vertices,
                  assoc_weights, pair_count, uses, forces):
    """Spread the active rows' forces, each divided by its sharing within its object pair.

    A row's sharing is the mean, over both spheres' V_i, of how many active rows *of the
    same object pair* use each vertex (see the response module's docstring): the rows of
    one pair are counted, divided and spread together, so a pair's forces do not depend on
    the other pairs and collision shards holding disjoint pairs sum to the one-node answer.
    rows (K, 3) int32, active (K,), magnitude (K,) N (divided in place), normal (K, 3):
    the first ``processed`` rows; pair_count: object pairs (rows[:, 2] < pair_count);
    uses (M,): every active row's uses of each vertex (all pairs; used as they are when
    only one pair has active rows, the common case); forces (M, 3) N, added to.
    """
    first = -1
    several = False
    for k in range(processed):
        if active[k]:
            if first < 0:
                first = rows[k, 2]
            elif rows[k, 2] != first:
                several = True
                break
    if not several:   # one pair in contact: its uses are all the uses
        for k in range(processed):
            if active[k]:
                magnitude[k] = magnitude[k] / row_sharing(k, rows, assoc_start,
                                                          assoc_vertices, uses)
                spread_row(k, rows, magnitude[k], normal, assoc_start, assoc_vertices,
                           assoc_weights, forces)
        return
    head = np.full(pair_count, -1, dtype=np.int64)
    after = np.empty(max(processed, 1), dtype=np.int64)
    for k in range(processed - 1, -1, -1):   # per pair its rows, in processing order
        if active[k]:
            pair = rows[k, 2]
            after[k] = head[pair]
            head[pair] = k
    pair_uses = np.zeros(forces.shape[0])
    counted_for = np.full(forces.shape[0], -1, dtype=np.int64)  # pair pair_uses[v] counts
    for pair in range(pair_count):
        if head[pair] < 0:
            continue
        k = head[pair]
        while k >= 0:   # the pair's uses (a vertex last counted for another pair restarts)
            for side in range(2):
                s = rows[k, side]
                for j in range(assoc_start[s], assoc_start[s + 1]):
                    v = assoc_vertices[j]
                    if counted_for[v] != pair:
                        counted_for[v] = pair
                        pair_uses[v] = 0.0
                    pair_uses[v] += 1.0
            k = after[k]
        k = head[pair]
        while k >= 0:
            magnitude[k] = magnitude[k] / row_sharing(k, rows, assoc_start, assoc_vertices,
                                                      pair_uses)
            spread_row(k, rows, magnitude[k], normal, assoc_start, assoc_vertices,
                       assoc_weights, forces)
            k = after[k]


@njit(cache=True, nogil=True, fastmath={'reassoc'})
def _zero_when_finite(values):
    """Return 0.0 when every entry of an (M, 3) array is finite, else NaN.

    The sum of every entry times 0: a NaN or an infinity makes it NaN. Only reassociation is
    allowed (not 'nnan'/'ninf', which would let the compiler assume the answer), so the sum
    vectorizes: a pass over a crowd's coarse rows is several times faster than the scan.
    """
    total = 0.0
    for i in range(values.shape[0]):
        total += values[i, 0] * 0.0 + values[i, 1] * 0.0 + values[i, 2] * 0.0
    return total


@njit(cache=True, nogil=True)
def first_non_finite(values):
    """Return the first row of an (M, 3) array holding a NaN or inf, or -1."""
    if _zero_when_finite(values) == 0.0:
        return -1
    for i in range(values.shape[0]):
        for k in range(3):
            if not np.isfinite(values[i, k]):
                return i
    return -1


@njit(cache=True, nogil=True)
def mean_positions(positions, vertex_offsets, out):
    """Mean of each object's coarse vertices: positions (M, 3), offsets (N + 1,), out (N, 3)."""
    for o in range(vertex_offsets.shape[0] - 1):
        start = vertex_offsets[o]
        stop = vertex_offsets[o + 1]
        # one pass over the rows, each axis summed in row order (as three passes would)
        x = 0.0
        y = 0.0
        z = 0.0
        for v in range(start, stop):
            x += positions[v, 0]
            y += positions[v, 1]
            z += positions[v, 2]
        count = max(stop - start, 1)
        out[o, 0] = x / count
        out[o, 1] = y / count
        out[o, 2] = z / count


@njit(cache=True, nogil=True)
def summary_kernel(rows, depth, normal, magnitude, active, forces, positions, vertex_owner,
                   centers_of_mass, collision_count, uses, net_force, net_torque, pair_force,
                   pair_max_depth, contacts, from_pending, in_contact):
    """Net wrenches, per-pair totals, and the active contacts moved to the front.

    rows (K, 3) int32; depth, magnitude (K,); normal (K, 3); active (K,) bool -- from
    :func:`penalty_kernel` (depth, normal and magnitude are compacted in place: the first
    ``return value`` entries are the active contacts). forces, positions: (M, 3);
    vertex_owner: (M,) int32; centers_of_mass: (N, 3); collision_count: rows below it came
    from COLLISIONLIST; uses: (M,) from penalty_kernel. Outputs: net_force, net_torque (N, 3)
    N and N m; pair_force (P, 3) N (on pairs[p, 1]); pair_max_depth (P,) metres; contacts
    (K, 3) int32 and from_pending (K,) bool (first entries); in_contact (M,) bool.
    """
    net_force[:] = 0.0
    net_torque[:] = 0.0
    pair_force[:] = 0.0
    pair_max_depth[:] = 0.0
    for v in range(forces.shape[0]):
        in_contact[v] = uses[v] > 0.0
        fx = forces[v, 0]
        fy = forces[v, 1]
        fz = forces[v, 2]
        if fx == 0.0 and fy == 0.0 and fz == 0.0:
            continue
        o = vertex_owner[v]
        rx = positions[v, 0] - centers_of_mass[o, 0]
        ry = positions[v, 1] - centers_of_mass[o, 1]
        rz = positions[v, 2] - centers_of_mass[o, 2]
        net_force[o, 0] += fx
        net_force[o, 1] += fy
        net_force[o, 2] += fz
        net_torque[o, 0] += ry * fz - rz * fy
        net_torque[o, 1] += rz * fx - rx * fz
        net_torque[o, 2] += rx * fy - ry * fx
    count = 0
    for k in range(rows.shape[0]):
        if not active[k]:
            continue
        pair = rows[k, 2]
        for axis in range(3):
            pair_force[pair, axis] += magnitude[k] * normal[k, axis]
            normal[count, axis] = normal[k, axis]
            contacts[count, axis] = rows[k, axis]
        if depth[k] > pair_max_depth[pair]:
            pair_max_depth[pair] = depth[k]
        depth[count] = depth[k]
        magnitude[count] = magnitude[k]
        from_pending[count] = k >= collision_count
        count += 1
    return count


@njit(cache=True, nogil=True)
def response_kernel(collisions, pending, rows, centers, radii, owner, assoc_start,
                    assoc_vertices, assoc_weights, vertex_offsets, vertex_owner, positions,
                    velocities, use_velocity, stiffness, damping, inverse_mass, limits,
                    centers_of_mass, com_given, averaging,
                    depth, normal, magnitude, active, uses, forces, net_force, net_torque,
                    pair_force, pair_max_depth, contacts, from_pending, in_contact,
                    leaf_order, leaf_start, leaf_stop, timer, reserve, leaf_cost, lazy):
    """Run the whole response in one call (see the three kernels it chains).

    Returns (code, value, processed, leaves, seconds, stopped, spread): (0, active rows, rows
    processed, ...) on success; (1, row, 0, ...) when positions row is not finite, (2, row, 0,
    ...) for velocities, (3, -1, 0, ...) when a force came out non-finite. Rows past
    ``processed`` were skipped: the timer ran out. leaves, seconds, stopped, spread: as
    :func:`penalty_kernel` returns.
    """
    row = first_non_finite(positions)
    if row >= 0:
        return 1, row, 0, 0, 0.0, 0.0, 0.0
    if use_velocity:
        row = first_non_finite(velocities)
        if row >= 0:
            return 2, row, 0, 0, 0.0, 0.0, 0.0
    return checked_response_kernel(
        collisions, pending, rows, centers, radii, owner, assoc_start, assoc_vertices,
        assoc_weights, vertex_offsets, vertex_owner, positions, velocities, use_velocity,
        stiffness, damping, inverse_mass, limits, centers_of_mass, com_given, averaging, depth,
        normal, magnitude, active, uses, forces, net_force, net_torque, pair_force,
        pair_max_depth, contacts, from_pending, in_contact, leaf_order, leaf_start, leaf_stop,
        timer, reserve, leaf_cost, lazy)


@njit(cache=True, nogil=True)
def checked_response_kernel(collisions, pending, rows, centers, radii, owner, assoc_start,
                            assoc_vertices, assoc_weights, vertex_offsets, vertex_owner,
                            positions, velocities, use_velocity, stiffness, damping,
                            inverse_mass, limits, centers_of_mass, com_given, averaging,
                            depth, normal, magnitude, active, uses, forces, net_force,
                            net_torque, pair_force, pair_max_depth, contacts, from_pending,
                            in_contact, leaf_order, leaf_start, leaf_stop, timer, reserve,
                            leaf_cost, lazy):
    """:func:`response_kernel` on positions and velocities the caller checked are finite.

    The fused query checks them in its front stage; checking them again after the traversal
    would spend two passes over every coarse vertex of a crowd on time the deadline needs
    for the answer. Returns as :func:`response_kernel` (code 3 when a force is not finite).
    A non-finite vertex force makes its object's net force non-finite (a sum with a NaN or
    an infinity never becomes finite again), so the net forces and torques (one row per
    object) are checked instead of every vertex force.
    """
    if not com_given:
        mean_positions(positions, vertex_offsets, centers_of_mass)
    processed, leaves, seconds, stopped, spread = penalty_kernel(
        collisions, pending, rows, centers, radii, owner, assoc_start, assoc_vertices,
        assoc_weights, velocities, use_velocity, stiffness, damping, inverse_mass, limits,
        centers_of_mass, averaging, depth, normal, magnitude, active, uses, forces, leaf_order,
        leaf_start, leaf_stop, timer, reserve, leaf_cost, lazy)
    kept = summary_kernel(rows, depth, normal, magnitude, active, forces, positions,
                          vertex_owner, centers_of_mass, collisions.shape[0], uses, net_force,
                          net_torque, pair_force, pair_max_depth, contacts, from_pending,
                          in_contact)
    if first_non_finite(net_force) >= 0 or first_non_finite(net_torque) >= 0:
        return 3, -1, 0, leaves, seconds, stopped, spread
    return 0, kept, processed, leaves, seconds, stopped, spread
