"""Element health and stable-step bounds of a deformed tet mesh; the per-step monitor.

tet_state_bounds is the stand-alone pass (elements.accumulate_tet_forces_monitored computes
the same figures inside a force evaluation). vertex_monitor is the per-vertex half of a step's
monitoring: kinetic, gravity and ground energy, largest speed and the extent of the body.
top_mode_estimate estimates the highest squared frequency of the deformed mesh itself (power
iteration on its stiffness, warm-started): the element bounds scale the rest spectrum by the
stiffening of the worst element, which a body resting on the ground raises 2.5-2.9x on the
bunny and dragon models while the true highest frequency moves by under 2 %.
"""

from typing import NamedTuple

from dftc_ros.core.physics.elements import (_cofactor3, _deformation_gradient, _det3,
                                            _elastic_stress, accumulate_tet_forces, REAL_DTYPE)
from numba import njit
import numpy as np


class ElementHealth(NamedTuple):
    """Health and stiffness of the deformed mesh.

    min_volume_ratio: smallest J = det F (current / rest volume, negative when inverted).
    inverted_count: tets with J <= 0.
    omega_squared_bound: upper bound of the squared highest angular frequency (rad^2/s^2) of
    the linearized undamped element dynamics with lumped masses.
    damping_rate_bound: upper bound of the largest eigenvalue of M^-1 D (1/s), D the viscous
    damping matrix.
    stiffness_factor: largest ratio over tets of the tangent-modulus bound at the current
    deformation to its rest value ``3 lambda + 2 mu`` (1 at rest).
    stretch_factor: largest squared principal stretch bound over tets (1 at rest); the
    viscous damping matrix scales with it.
    omega_squared_estimate: rad^2/s^2, the converged estimate of the highest eigenvalue of
    ``M^-1 K`` at the state where it was last refreshed (top_mode_estimate), 0 when none.
    """

    min_volume_ratio: float
    inverted_count: int
    omega_squared_bound: float
    damping_rate_bound: float
    stiffness_factor: float
    stretch_factor: float
    omega_squared_estimate: float = 0.0


@njit(cache=True, nogil=True)
def tet_state_bounds(positions, tets, inv_rest_edges, gradient_norms, density, lam, mu, phi,
                     psi, kappa, j_threshold):
    """Return (min J, inverted, omega^2 bound, damping-rate bound, stiffness and stretch factors).

    For one tet with lumped masses rho vol / 4, the element stiffness is
    ``vol G^T A(F) G`` with ``|G|^2 = gradient_norm``, so omega_e^2 <= 4 gradient_norm |A| / rho
    with ``|A| <= |S|_F + (3 lam + 2 mu) s^2 [+ kappa (|cof F|_F^2 + 2 (J_c - J) |F|_F)]``,
    ``s^2 >= lambda_max(F^T F)`` (Gershgorin). Likewise the damping rate is at most
    ``4 gradient_norm (3 phi + 2 psi) s^2 / rho``. The global bound is the largest element bound.
    """
    f = np.empty((3, 3))
    s = np.empty((3, 3))
    cof = np.empty((3, 3))
    min_ratio = np.inf
    inverted = 0
    omega_sq = 0.0
    damping_rate = 0.0
    max_factor = 0.0
    max_stretch = 0.0
    rest_modulus = 3.0 * lam + 2.0 * mu
    for t in range(tets.shape[0]):
        _deformation_gradient(t, positions, tets, inv_rest_edges, f)
        det = _det3(f)
        if det < min_ratio:
            min_ratio = det
        if det <= 0.0:
            inverted += 1
        _elastic_stress(f, lam, mu, s)
        s_norm = 0.0
        f_norm = 0.0
        for r in range(3):
            for c in range(3):
                s_norm += s[r, c] * s[r, c]
                f_norm += f[r, c] * f[r, c]
        s_norm = np.sqrt(s_norm)
        f_norm = np.sqrt(f_norm)
        stretch_sq = 0.0
        for r in range(3):
            row = 0.0
            for c in range(3):
                value = 0.0
                for k in range(3):
                    value += f[k, r] * f[k, c]
                row += abs(value)
            if row > stretch_sq:
                stretch_sq = row
        modulus = s_norm + (3.0 * lam + 2.0 * mu) * stretch_sq
        if det < j_threshold and kappa > 0.0:
            _cofactor3(f, cof)
            cof_sq = 0.0
            for r in range(3):
                for c in range(3):
                    cof_sq += cof[r, c] * cof[r, c]
            modulus += kappa * (cof_sq + 2.0 * (j_threshold - det) * f_norm)
        scale = 4.0 * gradient_norms[t] / density
        if scale * modulus > omega_sq:
            omega_sq = scale * modulus
        rate = scale * (3.0 * phi + 2.0 * psi) * stretch_sq
        if rate > damping_rate:
            damping_rate = rate
        if modulus > max_factor * rest_modulus:
            max_factor = modulus / rest_modulus
        if stretch_sq > max_stretch:
            max_stretch = stretch_sq
    return min_ratio, inverted, omega_sq, damping_rate, max_factor, max_stretch


def element_health(positions: np.ndarray, geometry, params,
                   density: float) -> ElementHealth:
    """Return the ElementHealth of the mesh at ``positions`` ((M, 3) float64, m)."""
    result = tet_state_bounds(np.ascontiguousarray(positions, dtype=REAL_DTYPE), geometry.tets,
                              geometry.inv_rest_edges, geometry.gradient_norms, float(density),
                              params.lame_lambda, params.lame_mu, params.damping_phi,
                              params.damping_psi, params.inversion_stiffness,
                              params.inversion_threshold)
    return ElementHealth(float(result[0]), int(result[1]), float(result[2]), float(result[3]),
                         float(result[4]), float(result[5]))


def volume_ratios(positions: np.ndarray, geometry) -> np.ndarray:
    """Return (T,) float64 J = det F of every tet (current volume / rest volume, signed)."""
    corners = np.asarray(positions, dtype=REAL_DTYPE)[geometry.tets]
    edges = np.stack([corners[:, k] - corners[:, 0] for k in (1, 2, 3)], axis=2)
    return np.linalg.det(edges @ geometry.inv_rest_edges)


#: What vertex_monitor writes into ``out``, in order.
VERTEX_FIELDS = ('kinetic_energy', 'gravity_energy', 'ground_energy', 'max_speed', 'centre_x',
                 'centre_y', 'centre_z', 'radius', 'finite')


@njit(cache=True, nogil=True)
def vertex_monitor(x, v, masses, gravity, has_ground, normal, height, stiffness, out):
    """Write the VERTEX_FIELDS of the state (x, v) into ``out`` (9,) float64.

    kinetic energy, gravity potential ``-sum m g . x`` and ground spring energy (J), the
    largest vertex speed (m/s), the vertex centroid (m), the largest distance of a vertex
    from it (m) and 1.0 if every coordinate is finite (else 0.0 and the rest undefined).
    stiffness: (M,) N/m per-vertex ground springs (read only if has_ground).
    """
    kinetic = 0.0
    potential = 0.0
    ground = 0.0
    speed_sq = 0.0
    cx = 0.0
    cy = 0.0
    cz = 0.0
    finite = True
    count = x.shape[0]
    for i in range(count):
        s = v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1] + v[i, 2] * v[i, 2]
        kinetic += 0.5 * masses[i] * s
        if s > speed_sq:
            speed_sq = s
        potential -= masses[i] * (gravity[0] * x[i, 0] + gravity[1] * x[i, 1]
                                  + gravity[2] * x[i, 2])
        cx += x[i, 0]
        cy += x[i, 1]
        cz += x[i, 2]
        if has_ground:
            depth = height - (normal[0] * x[i, 0] + normal[1] * x[i, 1] + normal[2] * x[i, 2])
            if depth > 0.0:
                ground += 0.5 * stiffness[i] * depth * depth
        if not (np.isfinite(s) and np.isfinite(x[i, 0] + x[i, 1] + x[i, 2])):
            finite = False
    cx /= count
    cy /= count
    cz /= count
    radius_sq = 0.0
    for i in range(count):
        r = (x[i, 0] - cx) ** 2 + (x[i, 1] - cy) ** 2 + (x[i, 2] - cz) ** 2
        if r > radius_sq:
            radius_sq = r
    out[0] = kinetic
    out[1] = potential
    out[2] = ground
    out[3] = np.sqrt(speed_sq)
    out[4] = cx
    out[5] = cy
    out[6] = cz
    out[7] = np.sqrt(radius_sq)
    out[8] = 1.0 if finite else 0.0


#: Rows of top_mode_estimate's ``rows`` ((MODE_ROWS, M, 3)): the mass-weighted mode vector
#: (kept between calls: the warm start), the elastic forces at the state, the product of the
#: mode and the probe positions.
MODE_ROWS = 4
#: Relative size of the probe displacement (times the body radius): the forces are
#: differenced, so it must be small against the deformation and large against roundoff.
PROBE_SCALE = 1e-7


@njit(cache=True, nogil=True)
def _stiffness_product(x, vector, out, base, shifted, tets, inv_rest_edges, rest_volumes, lam,
                       mu, kappa, j_threshold, inv_masses, radius):
    """Write ``M^-1/2 K M^-1/2 vector`` into ``out`` (a difference of the elastic forces).

    base: the undamped tet forces at x. Returns False when the vector is zero.
    """
    count = x.shape[0]
    largest = 0.0
    for i in range(count):
        root = np.sqrt(inv_masses[i])
        for d in range(3):
            largest = max(largest, abs(root * vector[i, d]))
    if not largest > 0.0:
        return False
    step = PROBE_SCALE * radius / largest
    for i in range(count):
        root = np.sqrt(inv_masses[i])
        for d in range(3):
            shifted[i, d] = x[i, d] + step * root * vector[i, d]
    out[:] = 0.0
    accumulate_tet_forces(shifted, shifted, tets, inv_rest_edges, rest_volumes, lam, mu, 0.0,
                          0.0, kappa, j_threshold, False, out)
    for i in range(count):
        root = np.sqrt(inv_masses[i])
        for d in range(3):
            out[i, d] = -root * (out[i, d] - base[i, d]) / step
    return True


@njit(cache=True, nogil=True)
def top_mode_estimate(x, tets, inv_rest_edges, rest_volumes, lam, mu, kappa, j_threshold,
                      inv_masses, radius, rows, previous, iterations, tolerance):
    """Return (omega^2 estimate, relative change of the last iteration) of the state ``x``.

    Power iteration on ``A = M^-1/2 K M^-1/2`` (K the elastic stiffness at x, its products
    taken as differences of the undamped tet forces: one force evaluation per product plus
    one at x), from the mode vector in rows[0] (seeded with a fixed pseudo-random vector
    when it is zero), left there one power step ahead for the next call. Every estimate is
    a Rayleigh quotient: a lower bound of the highest eigenvalue, converging to it as the
    iterations add up over calls (slowly for a mode that has just become the highest from
    a small component: the caller plans with a margin and only from settled estimates).
    Driven vertices (inv_masses 0) take no part. rows: (MODE_ROWS, M, 3) float64; radius:
    m, sets the probe size (0: the extent of x); previous: the estimate the first
    iteration's change is taken against (0: none); iterations: the most; it stops once the
    change is at most ``tolerance``.
    """
    count = x.shape[0]
    mode = rows[0]
    base = rows[1]
    product = rows[2]
    shifted = rows[3]
    for i in range(count):
        if inv_masses[i] == 0.0:
            mode[i] = 0.0
    norm_sq = np.sum(mode * mode)
    if not (norm_sq > 0.0 and np.isfinite(norm_sq)):
        for i in range(count):
            for d in range(3):
                value = ((i * 7919 + d * 104729 + 31) % 1013) / 1013.0 - 0.5
                mode[i, d] = value if inv_masses[i] > 0.0 else 0.0
        norm_sq = np.sum(mode * mode)
        if norm_sq == 0.0:
            return 0.0, 0.0
    if not radius > 0.0:
        for i in range(count):
            for d in range(3):
                radius = max(radius, abs(x[i, d] - x[0, d]))
        radius = radius if radius > 0.0 else 1.0
    base[:] = 0.0
    accumulate_tet_forces(x, x, tets, inv_rest_edges, rest_volumes, lam, mu, 0.0, 0.0, kappa,
                          j_threshold, False, base)
    estimate = previous
    change = np.inf
    for _ in range(iterations):
        mode /= np.sqrt(norm_sq)
        if not _stiffness_product(x, mode, product, base, shifted, tets, inv_rest_edges,
                                  rest_volumes, lam, mu, kappa, j_threshold, inv_masses,
                                  radius):
            return 0.0, 0.0
        quotient = np.sum(mode * product)
        mode[:] = product
        norm_sq = np.sum(mode * mode)
        if not (norm_sq > 0.0 and np.isfinite(norm_sq)):
            return 0.0, 0.0
        change = abs(quotient - estimate) / abs(quotient) if quotient != 0.0 else np.inf
        estimate = quotient
        if change <= tolerance:
            break
    return estimate, change
