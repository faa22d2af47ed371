"""Slow, literal reference of the FEM: O'Brien & Hodgins 1999 written exactly as printed.

Per tet: beta = [m_0 .. m_3; 1 1 1 1]^-1, F = P beta_3, eps = F^T F - I,
nu = F^T Fdot + Fdot^T F, sigma = lambda tr(eps) I + 2 mu eps + phi tr(nu) I + 2 psi nu,
f = -(vol / 2) F sigma beta_3^T; plus the one-sided volume term of dftc_ros.core.physics.fem
(first Piola-Kirchhoff stress -kappa (J_c - J) det(F) F^-T for J < J_c). Plain numpy, one tet at
a time, no shortcuts shared with the kernels.
"""

import numpy as np


def beta_matrix(rest_corners):
    """Return the 4x4 beta = [m_0..m_3; 1 1 1 1]^-1 of one tet; rest_corners (4, 3)."""
    homogeneous = np.vstack([np.asarray(rest_corners, dtype=float).T, np.ones(4)])
    return np.linalg.inv(homogeneous)


def tet_volume(corners):
    """Return the unsigned volume (m^3) of one tet; corners (4, 3)."""
    c = np.asarray(corners, dtype=float)
    return abs(np.dot(c[1] - c[0], np.cross(c[2] - c[0], c[3] - c[0]))) / 6.0


def element_forces(rest_corners, corners, corner_velocities, lam, mu, phi=0.0, psi=0.0,
                   kappa=0.0, j_threshold=0.6):
    """Return the (4, 3) nodal forces (N) of one tet by the printed O'Brien & Hodgins formula."""
    beta3 = beta_matrix(rest_corners)[:, :3]
    p = np.asarray(corners, dtype=float).T
    v = np.asarray(corner_velocities, dtype=float).T
    f = p @ beta3
    fdot = v @ beta3
    eye = np.eye(3)
    eps = f.T @ f - eye
    nu = f.T @ fdot + fdot.T @ f
    sigma = lam * np.trace(eps) * eye + 2.0 * mu * eps + phi * np.trace(nu) * eye \
        + 2.0 * psi * nu
    vol = tet_volume(rest_corners)
    forces = -(vol / 2.0) * f @ sigma @ beta3.T
    det = np.linalg.det(f)
    if kappa > 0.0 and det < j_threshold:
        piola = -kappa * (j_threshold - det) * det * np.linalg.inv(f).T
        forces += -vol * piola @ beta3.T
    return forces.T


def element_energy(rest_corners, corners, lam, mu, kappa=0.0, j_threshold=0.6):
    """Return the stored energy (J) of one tet: vol (mu/4 eps:eps + lam/8 tr(eps)^2 + ...)."""
    beta3 = beta_matrix(rest_corners)[:, :3]
    f = np.asarray(corners, dtype=float).T @ beta3
    eps = f.T @ f - np.eye(3)
    density = mu / 4.0 * np.sum(eps * eps) + lam / 8.0 * np.trace(eps) ** 2
    det = np.linalg.det(f)
    if kappa > 0.0 and det < j_threshold:
        density += kappa / 2.0 * (j_threshold - det) ** 2
    return tet_volume(rest_corners) * density


def mesh_forces(rest, tets, positions, velocities, lam, mu, phi=0.0, psi=0.0, kappa=0.0,
                j_threshold=0.6):
    """Return the (M, 3) internal forces of a mesh, tet by tet."""
    forces = np.zeros((len(rest), 3))
    for tet in tets:
        forces[list(tet)] += element_forces(rest[tet], positions[tet], velocities[tet], lam,
                                            mu, phi, psi, kappa, j_threshold)
    return forces


def mesh_energy(rest, tets, positions, lam, mu, kappa=0.0, j_threshold=0.6):
    """Return the stored elastic energy (J) of a mesh."""
    return sum(element_energy(rest[t], positions[t], lam, mu, kappa, j_threshold)
               for t in tets)


def lumped_masses(rest, tets, density):
    """Return (M,) masses: each tet gives a quarter of rho * vol to each of its corners."""
    masses = np.zeros(len(rest))
    for tet in tets:
        for corner in tet:
            masses[corner] += density * tet_volume(rest[tet]) / 4.0
    return masses


def finite_difference_jacobian(function, point, step):
    """Return d function / d point by central differences; point (M, 3) -> (3M, 3M)."""
    flat = np.asarray(point, dtype=float).ravel()
    size = flat.size
    jac = np.zeros((size, size))
    for k in range(size):
        plus = flat.copy()
        minus = flat.copy()
        plus[k] += step
        minus[k] -= step
        jac[:, k] = (function(plus.reshape(-1, 3)).ravel()
                     - function(minus.reshape(-1, 3)).ravel()) / (2.0 * step)
    return jac


def rk4_step(x, v, dt, acceleration):
    """One classical RK4 step of x' = v, v' = acceleration(x, v); returns (x, v)."""
    k1x, k1v = v, acceleration(x, v)
    k2x, k2v = v + dt / 2 * k1v, acceleration(x + dt / 2 * k1x, v + dt / 2 * k1v)
    k3x, k3v = v + dt / 2 * k2v, acceleration(x + dt / 2 * k2x, v + dt / 2 * k2v)
    k4x, k4v = v + dt * k3v, acceleration(x + dt * k3x, v + dt * k3v)
    return (x + dt / 6 * (k1x + 2 * k2x + 2 * k3x + k4x),
            v + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v))


def symplectic_euler_step(x, v, dt, acceleration):
    """One symplectic Euler step: v += dt a(x, v); x += dt v. Returns (x, v)."""
    v = v + dt * acceleration(x, v)
    return x + dt * v, v


def leapfrog_run(x, v, dt, substeps, acceleration, after_drift):
    """Run ``substeps`` leapfrog steps (kick dt/2, drift dt, kick dt/2). Returns (x, v).

    Consecutive half kicks merge into symplectic_euler_step on (x, the half-step velocity),
    so the damped force of a kick sees the velocity before it. after_drift(x, v) -> (x, v)
    runs after each drift (the ground correction).
    """
    a = acceleration(x, v)
    kick = 0.5 * dt
    for _ in range(substeps):
        v = v + kick * a
        x, v = after_drift(x + dt * v, v)
        a = acceleration(x, v)
        kick = dt
    return x, v + 0.5 * dt * a


def ground_forces(positions, velocities, normal, height, stiffness, damping):
    """Return (M, 3) penalty ground forces: max(0, k d - c n.v) n where d = h - n.x > 0."""
    normal = np.asarray(normal, dtype=float)
    forces = np.zeros((len(positions), 3))
    for i, (x, v) in enumerate(zip(positions, velocities)):
        depth = height - normal @ x
        if depth > 0:
            forces[i] = max(0.0, stiffness * depth - damping * (normal @ v)) * normal
    return forces


def implicit_ground_correction(positions, velocities, inv_masses, dt, normal, height,
                               stiffness, damping):
    """Backward Euler of each vertex's one-sided ground spring after an explicit step.

    For a penetrating vertex, finds the normal velocity change dv with
    m dv = dt F(dv), F = max(0, k d' - c (v_n + dv)) while the end penetration
    d' = d - dt dv is positive and F = 0 once the vertex is out; m dv - dt F(dv) increases with
    dv, so bisection finds its root (possibly at the jump where the vertex ends on the plane).
    Returns corrected copies (positions, velocities).
    """
    normal = np.asarray(normal, dtype=float)
    x = np.array(positions, dtype=float)
    v = np.array(velocities, dtype=float)
    for i in range(len(x)):
        depth = height - normal @ x[i]
        if inv_masses[i] <= 0 or depth <= 0:
            continue
        mass = 1.0 / inv_masses[i]
        speed = normal @ v[i]

        def residual(change):
            end_depth = depth - dt * change
            force = max(0.0, stiffness * end_depth - damping * (speed + change)) \
                if end_depth > 0 else 0.0
            return mass * change - dt * force

        low, high = 0.0, 10.0 * (depth / dt + abs(speed)) + 1.0
        if residual(low) >= 0:
            continue
        for _ in range(200):
            middle = 0.5 * (low + high)
            if residual(middle) < 0:
                low = middle
            else:
                high = middle
        change = high
        v[i] += change * normal
        x[i] += dt * change * normal
    return x, v


def vertex_ground_correction(positions, velocities, inv_masses, dt, normal, height,
                             stiffness, damping, theta, push=None):
    """Per-vertex ground after an explicit step that applied ``push`` as a constant force.

    stiffness, damping: (M,) per vertex; push: (M,) the ground force (N) the explicit step
    already applied (default 0). From the free state (the step without the push: depth
    d_f = d + theta dt^2 P / m, normal speed v_f = v_n - dt P / m) the ground force f is the
    root of f = max(0, k d_e - c v_e) in the end state d_e = d_f - theta dt^2 f / m,
    v_e = v_f + dt f / m, found by bisection (0 when d_f <= 0); a root that ends past the
    plane is replaced by the force that ends the step on it. The vertex then moves by
    theta dt^2 (f - P) / m and its speed changes by dt (f - P) / m. Returns corrected
    copies (positions, velocities, normal impulses f dt, next push: f, 0 when it ends
    off or on the plane).
    """
    normal = np.asarray(normal, dtype=float)
    x = np.array(positions, dtype=float)
    v = np.array(velocities, dtype=float)
    count = len(x)
    pushed_all = np.zeros(count) if push is None else np.asarray(push, dtype=float)
    impulses = np.zeros(count)
    next_push = np.zeros(count)
    for i in range(count):
        pushed = pushed_all[i]
        if inv_masses[i] <= 0:
            continue
        mass = 1.0 / inv_masses[i]
        reach = theta * dt * dt / mass
        free_depth = height - normal @ x[i] + reach * pushed
        free_speed = normal @ v[i] - dt * pushed / mass
        if free_depth <= 0 and pushed <= 0:
            continue
        force = 0.0
        if free_depth > 0:
            k, c = stiffness[i], damping[i]

            def residual(f):
                return f - max(0.0, k * (free_depth - reach * f)
                               - c * (free_speed + dt * f / mass))

            low, high = 0.0, 1.0
            while residual(high) < 0:
                high *= 2.0
            for _ in range(200):
                middle = 0.5 * (low + high)
                if residual(middle) < 0:
                    low = middle
                else:
                    high = middle
            force = high
            if free_depth - reach * force < 0:
                force = free_depth / reach
        change = dt * (force - pushed) / mass
        x[i] += theta * dt * change * normal
        v[i] += change * normal
        impulses[i] = force * dt
        next_push[i] = force if free_depth - reach * force > 0 else 0.0
    return x, v, impulses, next_push
