"""Contact springs re-evaluated in every explicit substep, per vertex, with backward Euler.

A force held over the whole cycle ``dt`` carries at most ``m / dt^2`` of stiffness on a mass
m (collision.contact_model), so light contacts sank through thin parts. The collision answer
therefore also carries per coarse vertex a linear spring and dashpot (collision
.contact_springs: spring force ``s`` N, stiffness k N/m, damping c N s/m, damping force
``c u`` N at the queried state). :func:`load_contact_springs` turns them at the step start
into a moving plane per vertex: normal ``n = s / |s|``, depth ``d0 = |s| / k`` at the step
start position ``x0``, the other side's normal speed ``p = u + n . v0``; at elapsed time t of
the step the vertex penetrates ``plane + p t - n . x`` with ``plane = d0 + n . x0``.

Each substep treats that plane like the ground (ground.vertex_ground_correction): the last
substep's contact force ``push`` is applied as a constant force in the integrator's stages
(:func:`add_contact_push`) and :func:`vertex_contact_correction` applies the rest after the
substep, backward Euler on the vertex's own mass for the one-sided spring and dashpot,
``dv (1 + dt c / m + theta dt^2 k / m) = dt / m (k depth - c (n . v - p) - push)``, the total
force kept >= 0. Whether the vertex touches its plane is judged without the substep's own
push (a light vertex's push alone can carry it off: letting go there kept a vertex with
``k dt^2 / m ~ 6`` in a push / release two-cycle at 5x its static depth). That is stable
for any k and c on any mass, so the static stiffness is the material's k (a resting body settles where ``k depth`` carries its weight, exactly, with no
velocity left), and a vertex sinking further within the cycle feels more force at once.
The spring's mass is the vertex's: the V_i weights spread k like the force (by vertex mass),
so every vertex of a V_i sees the same ``k / m`` as V_i as a whole.

The rows live in explicit_step's vertex_rows (ROW_CONTACT + the C_* offsets below).
"""

import math

from numba import njit

# rows of a contact block (CONTACT_ROWS, M), by offset.
(C_STIFFNESS, C_DAMPING, C_PLANE, C_SPEED, C_PUSH, C_SAVED_PUSH, C_IMPULSE, C_NX, C_NY,
 C_NZ) = range(10)
CONTACT_ROWS = 10
#: contact_clock entries: elapsed time of the step (s) and the contact work of the run (J).
CLOCK_ELAPSED = 0
CLOCK_WORK = 1


@njit(cache=True, nogil=True)
def load_contact_springs(rows, springs, x, v, inv_masses):
    """Load the answer's springs ((M, 6), collision.contact_springs) into ``rows``.

    rows: (CONTACT_ROWS, M). A vertex keeps the push of its last substep when it was in
    contact at the end of the previous step (a resting body stays balanced); a new contact
    starts without one. Driven vertices get no spring. Returns the vertices with a spring.
    """
    count = 0
    for i in range(x.shape[0]):
        k = springs[i, 3]
        sx = springs[i, 0]
        sy = springs[i, 1]
        sz = springs[i, 2]
        size = math.sqrt(sx * sx + sy * sy + sz * sz)
        if not (k > 0.0 and size > 0.0 and inv_masses[i] > 0.0):
            rows[C_STIFFNESS, i] = 0.0
            rows[C_PUSH, i] = 0.0
            continue
        nx = sx / size
        ny = sy / size
        nz = sz / size
        c = springs[i, 4]
        u = springs[i, 5] / c if c > 0.0 else 0.0
        if rows[C_STIFFNESS, i] <= 0.0:
            rows[C_PUSH, i] = 0.0
        rows[C_STIFFNESS, i] = k
        rows[C_DAMPING, i] = c if c > 0.0 else 0.0
        rows[C_PLANE, i] = size / k + nx * x[i, 0] + ny * x[i, 1] + nz * x[i, 2]
        rows[C_SPEED, i] = u + nx * v[i, 0] + ny * v[i, 1] + nz * v[i, 2]
        rows[C_NX, i] = nx
        rows[C_NY, i] = ny
        rows[C_NZ, i] = nz
        count += 1
    return count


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

    theta and consistent as ground.vertex_ground_correction (1 / False after leapfrog, 1/2 /
    True after RK4, starts: (M, 3) positions at the substep start). The total force of each
    vertex becomes its next push; its impulse (N s) is added to rows[C_IMPULSE]. Returns the
    work (J) the contact forces did on the body over the substep.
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
        normal_speed = nx * v[i, 0] + ny * v[i, 1] + nz * v[i, 2]
        if free_depth <= 0.0:
            change = -dt * inv_m * pushed  # off the plane: take the push back
            total = 0.0
        else:
            relative = normal_speed - rows[C_SPEED, i]
            c = rows[C_DAMPING, i]
            change = dt * inv_m * (k * depth - c * relative - pushed) / (
                1.0 + dt * c * inv_m + theta * dt * dt * k * inv_m)
            total = pushed + change / (inv_m * dt)
            if total < 0.0:
                change = -dt * inv_m * pushed  # the contact lets go: no pull
                total = 0.0
        move = theta * dt * change
        x[i, 0] += move * nx
        x[i, 1] += move * ny
        x[i, 2] += move * nz
        if consistent and free_depth > 0.0 and change != 0.0:
            # the normal velocity of a pushed vertex: its mean over the substep (RK4)
            change = (nx * (x[i, 0] - starts[i, 0]) + ny * (x[i, 1] - starts[i, 1])
                      + nz * (x[i, 2] - starts[i, 2])) / dt - normal_speed
        v[i, 0] += change * nx
        v[i, 1] += change * ny
        v[i, 2] += change * nz
        rows[C_IMPULSE, i] += total * dt
        work += total * dt * (nx * v[i, 0] + ny * v[i, 1] + nz * v[i, 2])
        rows[C_PUSH, i] = total
    return work
