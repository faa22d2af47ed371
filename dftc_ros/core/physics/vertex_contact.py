"""Contact springs re-evaluated in every explicit substep, per vertex, with backward Euler.

A force held over the whole cycle ``dt`` carries at most ``m / dt^2`` of stiffness on a mass
m (collision.contact_model), so light contacts sank through thin parts. The collision answer
therefore also carries per coarse vertex a linear spring and dashpot (collision
.contact_springs: spring force ``s`` N, stiffness k N/m, damping c N s/m and ``k`` times
the other side's speed along the force), turned into a moving plane per vertex at the
query state x_q (contact_springs.spring_planes: normal ``n = s / |s|``, offset ``plane =
|s| / k + n . x_q``, speed ``p = springs[5] / k`` along n, the form the scene_forces message
carries too). :func:`load_contact_planes` loads them at the step start, ``elapsed`` s after
the query state (0 in lockstep); at elapsed time t of the step the vertex penetrates
``plane + p (elapsed + t) - n . x``. (The plane does not follow the vertex:
one moving at ``u + n . v0`` followed the vertex's own vibration and pumped energy in.)

Each substep treats that plane like the ground (ground.vertex_ground_correction): the last
substep's contact force ``push`` is applied as a constant force in the integrator's stages
(:func:`add_contact_push`) and :func:`vertex_contact_correction` applies the rest after the
substep, implicit in the end state on the vertex's own mass for the one-sided spring and
dashpot, from the free state (the substep without its push: depth ``d_f``, normal speed
``v_f``): ``f (1 + dt c / m + theta dt^2 k / m) = k d_f - c (v_f - p)``, ``f >= 0``, moving
the vertex by ``theta dt^2 f / m`` and changing its normal speed by ``dt f / m`` in all,
push included, as the integrator does with a constant force (theta 1 after leapfrog:
backward Euler; 1/2 after RK4: Newmark gamma 1, beta 1/2, whose step matrix has
determinant ``1 / (1 + theta dt^2 k / m)``: it only dissipates), so the static solution
``k d = load`` is its fixed point. (A rewrite of the normal speed to its mean over the
substep after RK4 halved the normal acceleration of every pushed vertex and created energy
the balance did not see: two blobs froze on the energy check; moving the vertex by
``dt^2 f / m`` after RK4 broke the static balance with gravity's ``dt^2 g / 2``.) The work
counted for the energy balance is the force times the vertex's normal
displacement over the substep. Whether the vertex touches its plane is judged without the
substep's own push (a light vertex's push alone can carry it off: letting go there kept a
vertex with ``k dt^2 / m ~ 6`` in a push / release two-cycle at 5x its static depth). That
is stable for any k and c on any mass, so the static stiffness is the material's k (a
resting body settles where ``k depth`` carries its weight, exactly, with no velocity left),
and a vertex sinking further within the cycle feels more force at once.
The spring's mass is the vertex's: the V_i weights spread k like the force (by vertex mass),
so every vertex of a V_i sees the same ``k / m`` as V_i as a whole.

The rows live in explicit_step's vertex_rows (ROW_CONTACT + the C_* offsets below).
"""

import math

from numba import njit

#: Columns of one object's contact planes ((S, PLANE_FIELDS) float64 with (S,) int32 vertex
#: ids; collision.contact_springs.spring_planes, the scene_forces message): the plane normal
#: times the stiffness (N/m, 3), the plane's offset along the normal at the query state (m:
#: the vertex penetrates by ``offset - n . x``), the damping (N s/m) and the plane's speed
#: along the normal (m/s, the other side's).
PLANE_FIELDS = 6
P_KNX, P_KNY, P_KNZ, P_OFFSET, P_DAMPING, P_SPEED = range(PLANE_FIELDS)
# rows of a contact block (CONTACT_ROWS, M), by offset.
(C_STIFFNESS, C_DAMPING, C_PLANE, C_SPEED, C_PUSH, C_SAVED_PUSH, C_IMPULSE, C_NX, C_NY,
 C_NZ) = range(10)
CONTACT_ROWS = 10
#: contact_clock entries: elapsed time of the step (s) and the contact work of the run (J).
CLOCK_ELAPSED = 0
CLOCK_WORK = 1


@njit(cache=True, nogil=True, inline='always')
def push_along_normal(x, v, i, nx, ny, nz, change, move_per_speed):
    """Change vertex i's speed along the unit normal by ``change`` (m/s).

    Its position moves by ``move_per_speed * change`` along the normal (theta dt: the
    end-state weight of the implicit push).
    """
    move = move_per_speed * change
    x[i, 0] += move * nx
    x[i, 1] += move * ny
    x[i, 2] += move * nz
    v[i, 0] += change * nx
    v[i, 1] += change * ny
    v[i, 2] += change * nz


@njit(cache=True, nogil=True)
def load_contact_planes(rows, vertex_ids, planes, elapsed, inv_masses):
    """Load one object's contact planes into ``rows`` ((CONTACT_ROWS, M)); return how many.

    vertex_ids: (S,) int32 local vertex indices; planes: (S, PLANE_FIELDS) float64, see
    PLANE_FIELDS (the offset at the query state); elapsed: s from the query state to the
    step start (the offset moves on by the plane's speed times it). Every other vertex
    loses its plane. A vertex keeps the push of its last substep when it had a plane in
    the previous step (a resting body stays balanced); a new contact starts without one.
    Driven vertices, ids out of range and rows without a positive stiffness get no plane.
    """
    count = rows.shape[1]
    for i in range(count):
        if rows[C_STIFFNESS, i] > 0.0:
            rows[C_STIFFNESS, i] = -1.0   # had a plane: keeps its push if loaded again
    for j in range(vertex_ids.shape[0]):
        i = vertex_ids[j]
        if i < 0 or i >= count or not inv_masses[i] > 0.0:
            continue
        kx = planes[j, P_KNX]
        ky = planes[j, P_KNY]
        kz = planes[j, P_KNZ]
        k = math.sqrt(kx * kx + ky * ky + kz * kz)
        if not (k > 0.0 and k < math.inf):
            continue
        if rows[C_STIFFNESS, i] == 0.0:
            rows[C_PUSH, i] = 0.0
        c = planes[j, P_DAMPING]
        speed = planes[j, P_SPEED]
        rows[C_STIFFNESS, i] = k
        rows[C_DAMPING, i] = c if c > 0.0 else 0.0
        rows[C_PLANE, i] = planes[j, P_OFFSET] + speed * elapsed
        rows[C_SPEED, i] = speed
        rows[C_NX, i] = kx / k
        rows[C_NY, i] = ky / k
        rows[C_NZ, i] = kz / k
    loaded = 0
    for i in range(count):
        if rows[C_STIFFNESS, i] < 0.0:
            rows[C_STIFFNESS, i] = 0.0
            rows[C_PUSH, i] = 0.0
        elif rows[C_STIFFNESS, i] > 0.0:
            loaded += 1
    return loaded


@njit(cache=True, nogil=True)
def clear_contact_springs(rows):
    """Remove every vertex's spring (no contact this step)."""
    for i in range(rows.shape[1]):
        rows[C_STIFFNESS, i] = 0.0
        rows[C_PUSH, i] = 0.0


@njit(cache=True, nogil=True)
def contact_force_bound(rows, x, v, i):
    """Return vertex i's contact force (N) at (x, v): spring, dashpot and push (the bounds)."""
    k = rows[C_STIFFNESS, i]
    if k <= 0.0:
        return 0.0
    nx = rows[C_NX, i]
    ny = rows[C_NY, i]
    nz = rows[C_NZ, i]
    depth = rows[C_PLANE, i] - (nx * x[i, 0] + ny * x[i, 1] + nz * x[i, 2])
    closing = rows[C_SPEED, i] - (nx * v[i, 0] + ny * v[i, 1] + nz * v[i, 2])
    return max(rows[C_PUSH, i], k * max(depth, 0.0) + rows[C_DAMPING, i] * abs(closing))


@njit(cache=True, nogil=True)
def add_contact_push(rows, forces):
    """Add every vertex's push (N along its plane normal) to ``forces`` ((M, 3))."""
    for i in range(forces.shape[0]):
        push = rows[C_PUSH, i]
        if push != 0.0:
            forces[i, 0] += push * rows[C_NX, i]
            forces[i, 1] += push * rows[C_NY, i]
            forces[i, 2] += push * rows[C_NZ, i]


@njit(cache=True, nogil=True)
def vertex_contact_correction(x, v, inv_masses, dt, elapsed, rows, theta, starts, consistent):
    """Apply the contact planes over one substep of ``dt`` s ending ``elapsed`` s into the step.

    theta: how far the integrator moves a vertex by a constant force f over the substep,
    ``theta dt^2 f / m`` (1 after leapfrog, 1/2 after RK4); the correction moves it so for
    the substep's contact force (module docstring). consistent: ``starts`` ((M, 3)) are the
    positions at the substep start (RK4); else the substep's displacement is ``dt v`` at its
    end (leapfrog's drift). The total
    force of each vertex becomes its next push; its impulse (N s) is added to
    rows[C_IMPULSE]. Returns the work (J) the contact forces did on the body over the
    substep (force times normal displacement).
    """
    work = 0.0
    for i in range(x.shape[0]):
        k = rows[C_STIFFNESS, i]
        if k <= 0.0:
            continue
        inv_m = inv_masses[i]
        nx = rows[C_NX, i]
        ny = rows[C_NY, i]
        nz = rows[C_NZ, i]
        depth = rows[C_PLANE, i] + rows[C_SPEED, i] * elapsed - (
            nx * x[i, 0] + ny * x[i, 1] + nz * x[i, 2])
        pushed = rows[C_PUSH, i]
        # the depth without this substep's push: a light vertex's push alone can carry it
        # off the plane, which is no reason to let go
        free_depth = depth + theta * dt * dt * inv_m * pushed
        if free_depth <= 0.0 and pushed <= 0.0:
            rows[C_PUSH, i] = 0.0
            continue
        total = 0.0   # the contact force of the substep (N): 0 off the plane, never a pull
        if free_depth > 0.0:
            # implicit in the end state, from the free state (the substep without its
            # push): the force moves the vertex by theta dt^2 f / m, its speed by dt f / m
            free_speed = nx * v[i, 0] + ny * v[i, 1] + nz * v[i, 2] - dt * inv_m * pushed
            c = rows[C_DAMPING, i]
            total = max(0.0, (k * free_depth - c * (free_speed - rows[C_SPEED, i])) / (
                1.0 + dt * c * inv_m + theta * dt * dt * k * inv_m))
        push_along_normal(x, v, i, nx, ny, nz, dt * inv_m * (total - pushed), theta * dt)
        rows[C_IMPULSE, i] += total * dt
        if consistent:
            work += total * (nx * (x[i, 0] - starts[i, 0]) + ny * (x[i, 1] - starts[i, 1])
                             + nz * (x[i, 2] - starts[i, 2]))
        else:
            work += total * dt * (nx * v[i, 0] + ny * v[i, 1] + nz * v[i, 2])
        rows[C_PUSH, i] = total
    return work
