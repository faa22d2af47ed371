"""Element kernels of the linear-tetrahedron FEM (see fem.py for the model and its formulas).

The force kernel is compiled six times: viscous terms in or out and monitoring off, light or
full (compile-time constants). The fully monitored variant folds the state's elastic energy,
element health and stable-step bounds into the same pass over the tets (health.py documents
the bounds), so a step can monitor its end state at the cost of a force evaluation it reuses
as the first stage of the next step. The light variant folds in only what the blow-up checks
need every step and the scalars that say when the bounds must be recomputed: elastic energy,
min J, inverted count and the largest squared stretch (integrators.finish_run decides).
Every variant takes the tets TET_BLOCK at a time, gathered into structure-of-arrays rows,
so LLVM vectorizes the element formulas (see _make_force_kernel; 1.5x the per-tet loop).
F and Fdot come from one inlined helper (_edges_times_inverse): the same ns per tet as the
products written out (thread CPU time, 720 and 4320 tets, plain / light / full passes:
0.96-1.04x), so the vectorization survives it.
Plain numpy references in ``test/reference/naive_fem.py``.
"""

from numba import njit
import numpy as np

INDEX_DTYPE = np.int32
REAL_DTYPE = np.float64

#: fastmath flags of the hot kernels: contraction and reassociation, but NaN/inf are kept
#: (no 'nnan'/'ninf'), so the blow-up checks downstream still see them.
FASTMATH = {'nsz', 'arcp', 'contract', 'afn', 'reassoc'}

#: What accumulate_tet_forces_monitored writes into ``stats``, in order: elastic energy (J),
#: min volume ratio J, inverted tets, omega^2 bound (rad^2/s^2), damping-rate bound (1/s),
#: stiffness factor, stretch factor (health.ElementHealth).
MONITOR_FIELDS = ('elastic_energy', 'min_volume_ratio', 'inverted_count',
                  'omega_squared_bound', 'damping_rate_bound', 'stiffness_factor',
                  'stretch_factor')
MONITOR_SIZE = len(MONITOR_FIELDS)
#: The fields a light pass writes (the others keep the values of the last full pass).
LIGHT_FIELDS = (0, 1, 2, 6)


#: Tets per block of the force kernels: gathered into BLOCK_ROWS x TET_BLOCK scratch rows,
#: computed in one fixed-length loop over the block (LLVM vectorizes it), then scattered.
TET_BLOCK = 8
# scratch rows of a block, each TET_BLOCK long: edges a, b, c (x, y, z each), their velocity
# differences, Dm^-1 row-major, rest volume, gradient norm, then what the compute loop writes:
# the forces on vertices 1..3 (x, y, z each) and the monitoring of each tet.
_ROW_EDGES = 0
_ROW_RATES = 9
_ROW_INVERSE = 18
_ROW_VOLUME = 27
_ROW_GRADIENT = 28
_ROW_FORCES = 29
_ROW_ENERGY = 38
_ROW_DET = 39
_ROW_STRETCH = 40
_ROW_MODULUS = 41
BLOCK_ROWS = 42


@njit(cache=True, nogil=True, fastmath=FASTMATH, inline='always')
def _edges_times_inverse(ax, ay, az, bx, by, bz, cx, cy, cz, b00, b01, b02, b10, b11, b12,
                         b20, b21, b22):
    """Return [a b c] B row-major: the edge vectors a, b, c as columns times B (3, 3).

    F = Ds Dm^-1 from the edges and Fdot = Vs Dm^-1 from their velocity differences; inlined
    into the force kernels' vectorized block loop (the same ns per tet as written out).
    """
    return (ax * b00 + bx * b10 + cx * b20, ax * b01 + bx * b11 + cx * b21,
            ax * b02 + bx * b12 + cx * b22, ay * b00 + by * b10 + cy * b20,
            ay * b01 + by * b11 + cy * b21, ay * b02 + by * b12 + cy * b22,
            az * b00 + bz * b10 + cz * b20, az * b01 + bz * b11 + cz * b21,
            az * b02 + bz * b12 + cz * b22)


def _make_force_kernel(damped: bool, monitored: bool, full: bool = True):
    """Return the range kernel; viscous terms and monitoring compiled in or out (constants).

    With ``monitored`` the kernel also folds every tet into ``stats`` (see MONITOR_FIELDS):
    elastic energy, min J, inverted count, the largest squared stretch and, when ``full``,
    the stable-step bounds of health.tet_state_bounds (same formulas), from the F, E and S it
    computes anyway. A light pass (``full`` false) leaves stats[3:6] as they were.

    Layout: the tets are taken TET_BLOCK at a time. A block's vertex data is gathered into
    rows of a small scratch array (structure of arrays), the element formulas run over the
    block in one branch-free loop of fixed length that LLVM turns into SIMD code (the
    inversion term is selected, not branched: a zero scale where it is off adds exactly 0),
    and the block's forces are added to the vertices and its monitoring folded in tet order,
    serially, with the same expressions as a per-tet loop. The scatter of one block and the
    gather of the next share a loop (two scratch blocks), so their loads and stores overlap.
    The last block repeats its last tet in the unused lanes (computed, never scattered).
    """

    @njit(cache=True, nogil=True, fastmath=FASTMATH)
    def kernel(first, last, positions, velocities, tets, inv_rest_edges, rest_volumes, lam,
               mu, phi, psi, kappa, j_threshold, forces, gradient_norms, density, stats):
        rest_modulus = 3.0 * lam + 2.0 * mu
        kappa_on = kappa > 0.0
        # monitoring accumulators (locals: the stats array is written once at the end)
        energy = 0.0
        min_det = np.inf
        inverted = 0
        max_modulus_gradient = 0.0
        max_stretch_gradient = 0.0
        max_modulus = 0.0
        max_stretch = 0.0
        blocks = max(0, (last - first + TET_BLOCK - 1) // TET_BLOCK)
        scratch = np.empty((2, BLOCK_ROWS, TET_BLOCK))
        for k in range(blocks + 1):
            base = first + k * TET_BLOCK
            size = min(TET_BLOCK, last - base)
            buf = scratch[k % 2]
            previous = base - TET_BLOCK
            previous_size = min(TET_BLOCK, last - previous)
            done = scratch[(k + 1) % 2]
            for lane in range(TET_BLOCK):
                if k < blocks:
                    # gather tet base + lane of this block
                    t = base + min(lane, size - 1)
                    i0 = tets[t, 0]
                    i1 = tets[t, 1]
                    i2 = tets[t, 2]
                    i3 = tets[t, 3]
                    for d in range(3):
                        origin = positions[i0, d]
                        buf[_ROW_EDGES + d, lane] = positions[i1, d] - origin
                        buf[_ROW_EDGES + 3 + d, lane] = positions[i2, d] - origin
                        buf[_ROW_EDGES + 6 + d, lane] = positions[i3, d] - origin
                    if damped:
                        for d in range(3):
                            origin = velocities[i0, d]
                            buf[_ROW_RATES + d, lane] = velocities[i1, d] - origin
                            buf[_ROW_RATES + 3 + d, lane] = velocities[i2, d] - origin
                            buf[_ROW_RATES + 6 + d, lane] = velocities[i3, d] - origin
                    for r in range(3):
                        for c in range(3):
                            buf[_ROW_INVERSE + 3 * r + c, lane] = inv_rest_edges[t, r, c]
                    buf[_ROW_VOLUME, lane] = rest_volumes[t]
                    if monitored and full:
                        buf[_ROW_GRADIENT, lane] = gradient_norms[t]
                if k > 0 and lane < previous_size:
                    # scatter tet previous + lane of the block computed last
                    t = previous + lane
                    i0 = tets[t, 0]
                    i1 = tets[t, 1]
                    i2 = tets[t, 2]
                    i3 = tets[t, 3]
                    for d in range(3):
                        h0 = done[_ROW_FORCES + d, lane]
                        h1 = done[_ROW_FORCES + 3 + d, lane]
                        h2 = done[_ROW_FORCES + 6 + d, lane]
                        forces[i1, d] += h0
                        forces[i2, d] += h1
                        forces[i3, d] += h2
                        forces[i0, d] -= h0 + h1 + h2
                    if monitored:
                        det = done[_ROW_DET, lane]
                        stretch_sq = done[_ROW_STRETCH, lane]
                        energy += done[_ROW_ENERGY, lane]
                        min_det = min(min_det, det)
                        if det <= 0.0:
                            inverted += 1
                        max_stretch = max(max_stretch, stretch_sq)
                        if full:
                            gradient = done[_ROW_GRADIENT, lane]
                            modulus = done[_ROW_MODULUS, lane]
                            max_modulus_gradient = max(max_modulus_gradient,
                                                       gradient * modulus)
                            max_stretch_gradient = max(max_stretch_gradient,
                                                       gradient * stretch_sq)
                            max_modulus = max(max_modulus, modulus)
            if k < blocks:
                for lane in range(TET_BLOCK):
                    ax = buf[_ROW_EDGES, lane]
                    ay = buf[_ROW_EDGES + 1, lane]
                    az = buf[_ROW_EDGES + 2, lane]
                    bx = buf[_ROW_EDGES + 3, lane]
                    by = buf[_ROW_EDGES + 4, lane]
                    bz = buf[_ROW_EDGES + 5, lane]
                    cx = buf[_ROW_EDGES + 6, lane]
                    cy = buf[_ROW_EDGES + 7, lane]
                    cz = buf[_ROW_EDGES + 8, lane]
                    b00 = buf[_ROW_INVERSE, lane]
                    b01 = buf[_ROW_INVERSE + 1, lane]
                    b02 = buf[_ROW_INVERSE + 2, lane]
                    b10 = buf[_ROW_INVERSE + 3, lane]
                    b11 = buf[_ROW_INVERSE + 4, lane]
                    b12 = buf[_ROW_INVERSE + 5, lane]
                    b20 = buf[_ROW_INVERSE + 6, lane]
                    b21 = buf[_ROW_INVERSE + 7, lane]
                    b22 = buf[_ROW_INVERSE + 8, lane]
                    # F = Ds Dm^-1, Ds = [a b c] as columns.
                    (f00, f01, f02, f10, f11, f12, f20, f21, f22) = _edges_times_inverse(
                        ax, ay, az, bx, by, bz, cx, cy, cz,
                        b00, b01, b02, b10, b11, b12, b20, b21, b22)
                    # Green strain E = (F^T F - I) / 2 (symmetric).
                    e00 = 0.5 * (f00 * f00 + f10 * f10 + f20 * f20 - 1.0)
                    e11 = 0.5 * (f01 * f01 + f11 * f11 + f21 * f21 - 1.0)
                    e22 = 0.5 * (f02 * f02 + f12 * f12 + f22 * f22 - 1.0)
                    e01 = 0.5 * (f00 * f01 + f10 * f11 + f20 * f21)
                    e02 = 0.5 * (f00 * f02 + f10 * f12 + f20 * f22)
                    e12 = 0.5 * (f01 * f02 + f11 * f12 + f21 * f22)
                    trace = lam * (e00 + e11 + e22)
                    s00 = 2.0 * mu * e00
                    s11 = 2.0 * mu * e11
                    s22 = 2.0 * mu * e22
                    s01 = 2.0 * mu * e01
                    s02 = 2.0 * mu * e02
                    s12 = 2.0 * mu * e12
                    s_norm = 0.0
                    energy_density = 0.0
                    stretch_sq = 0.0
                    if monitored:
                        tr_e = e00 + e11 + e22
                        if full:
                            # Elastic S = 2 mu E + lam tr(E) I, before the viscous part is added.
                            m00 = s00 + trace
                            m11 = s11 + trace
                            m22 = s22 + trace
                            s_norm = np.sqrt(m00 * m00 + m11 * m11 + m22 * m22
                                             + 2.0 * (s01 * s01 + s02 * s02 + s12 * s12))
                        energy_density = mu * (e00 * e00 + e11 * e11 + e22 * e22 + 2.0 * (
                            e01 * e01 + e02 * e02 + e12 * e12)) + 0.5 * lam * tr_e * tr_e
                        # Gershgorin bound of the largest eigenvalue of C = F^T F = 2 E + I.
                        stretch_sq = max(abs(2.0 * e00 + 1.0) + 2.0 * (abs(e01) + abs(e02)),
                                         abs(2.0 * e11 + 1.0) + 2.0 * (abs(e01) + abs(e12)),
                                         abs(2.0 * e22 + 1.0) + 2.0 * (abs(e02) + abs(e12)))
                    if damped:
                        uax = buf[_ROW_RATES, lane]
                        uay = buf[_ROW_RATES + 1, lane]
                        uaz = buf[_ROW_RATES + 2, lane]
                        ubx = buf[_ROW_RATES + 3, lane]
                        uby = buf[_ROW_RATES + 4, lane]
                        ubz = buf[_ROW_RATES + 5, lane]
                        ucx = buf[_ROW_RATES + 6, lane]
                        ucy = buf[_ROW_RATES + 7, lane]
                        ucz = buf[_ROW_RATES + 8, lane]
                        # Fdot = Vs Dm^-1, Vs the velocity differences as columns.
                        (d00, d01, d02, d10, d11, d12, d20, d21, d22) = _edges_times_inverse(
                            uax, uay, uaz, ubx, uby, ubz, ucx, ucy, ucz,
                            b00, b01, b02, b10, b11, b12, b20, b21, b22)
                        # Edot = sym(F^T Fdot).
                        g00 = f00 * d00 + f10 * d10 + f20 * d20
                        g11 = f01 * d01 + f11 * d11 + f21 * d21
                        g22 = f02 * d02 + f12 * d12 + f22 * d22
                        g01 = 0.5 * (f00 * d01 + f10 * d11 + f20 * d21
                                     + f01 * d00 + f11 * d10 + f21 * d20)
                        g02 = 0.5 * (f00 * d02 + f10 * d12 + f20 * d22
                                     + f02 * d00 + f12 * d10 + f22 * d20)
                        g12 = 0.5 * (f01 * d02 + f11 * d12 + f21 * d22
                                     + f02 * d01 + f12 * d11 + f22 * d21)
                        trace += phi * (g00 + g11 + g22)
                        s00 += 2.0 * psi * g00
                        s11 += 2.0 * psi * g11
                        s22 += 2.0 * psi * g22
                        s01 += 2.0 * psi * g01
                        s02 += 2.0 * psi * g02
                        s12 += 2.0 * psi * g12
                    s00 += trace
                    s11 += trace
                    s22 += trace
                    # First Piola-Kirchhoff stress P = F S.
                    p00 = f00 * s00 + f01 * s01 + f02 * s02
                    p01 = f00 * s01 + f01 * s11 + f02 * s12
                    p02 = f00 * s02 + f01 * s12 + f02 * s22
                    p10 = f10 * s00 + f11 * s01 + f12 * s02
                    p11 = f10 * s01 + f11 * s11 + f12 * s12
                    p12 = f10 * s02 + f11 * s12 + f12 * s22
                    p20 = f20 * s00 + f21 * s01 + f22 * s02
                    p21 = f20 * s01 + f21 * s11 + f22 * s12
                    p22 = f20 * s02 + f21 * s12 + f22 * s22
                    # cof(F) = det(F) F^-T
                    c00 = f11 * f22 - f12 * f21
                    c01 = f12 * f20 - f10 * f22
                    c02 = f10 * f21 - f11 * f20
                    c10 = f02 * f21 - f01 * f22
                    c11 = f00 * f22 - f02 * f20
                    c12 = f01 * f20 - f00 * f21
                    c20 = f01 * f12 - f02 * f11
                    c21 = f02 * f10 - f00 * f12
                    c22 = f00 * f11 - f01 * f10
                    det = f00 * c00 + f01 * c01 + f02 * c02
                    # the inversion term acts below J_c (not for a NaN J: as the old branch)
                    gap = j_threshold - det
                    active = (det < j_threshold) & kappa_on
                    scale = kappa * gap
                    scale = scale if active else 0.0
                    volume = buf[_ROW_VOLUME, lane]
                    if monitored:
                        energy_density += 0.5 * scale * gap  # exactly 0 where inactive
                        buf[_ROW_ENERGY, lane] = volume * energy_density
                        buf[_ROW_DET, lane] = det
                        buf[_ROW_STRETCH, lane] = stretch_sq
                        if full:
                            modulus = s_norm + rest_modulus * stretch_sq
                            cof_sq = (c00 * c00 + c01 * c01 + c02 * c02 + c10 * c10
                                      + c11 * c11 + c12 * c12
                                      + c20 * c20 + c21 * c21 + c22 * c22)
                            f_norm = np.sqrt(f00 * f00 + f01 * f01 + f02 * f02 + f10 * f10
                                             + f11 * f11
                                             + f12 * f12 + f20 * f20 + f21 * f21 + f22 * f22)
                            extra = kappa * (cof_sq + 2.0 * gap * f_norm)
                            modulus += extra if active else 0.0
                            buf[_ROW_MODULUS, lane] = modulus
                    p00 -= scale * c00
                    p01 -= scale * c01
                    p02 -= scale * c02
                    p10 -= scale * c10
                    p11 -= scale * c11
                    p12 -= scale * c12
                    p20 -= scale * c20
                    p21 -= scale * c21
                    p22 -= scale * c22
                    # f_i = -vol P g_i, g_i = row i-1 of Dm^-1 (i = 1..3); f_0 = -sum f_i.
                    w = -volume
                    buf[_ROW_FORCES, lane] = w * (p00 * b00 + p01 * b01 + p02 * b02)
                    buf[_ROW_FORCES + 1, lane] = w * (p10 * b00 + p11 * b01 + p12 * b02)
                    buf[_ROW_FORCES + 2, lane] = w * (p20 * b00 + p21 * b01 + p22 * b02)
                    buf[_ROW_FORCES + 3, lane] = w * (p00 * b10 + p01 * b11 + p02 * b12)
                    buf[_ROW_FORCES + 4, lane] = w * (p10 * b10 + p11 * b11 + p12 * b12)
                    buf[_ROW_FORCES + 5, lane] = w * (p20 * b10 + p21 * b11 + p22 * b12)
                    buf[_ROW_FORCES + 6, lane] = w * (p00 * b20 + p01 * b21 + p02 * b22)
                    buf[_ROW_FORCES + 7, lane] = w * (p10 * b20 + p11 * b21 + p12 * b22)
                    buf[_ROW_FORCES + 8, lane] = w * (p20 * b20 + p21 * b21 + p22 * b22)
        if monitored and last > first:
            # element bounds (health.tet_state_bounds): omega^2 <= 4 |G|^2 |A| / rho, damping
            # rate <= 4 |G|^2 (3 phi + 2 psi) s^2 / rho
            bound = 4.0 / density
            stats[0] += energy
            stats[1] = min(stats[1], min_det)
            stats[2] += inverted
            if full:
                stats[3] = max(stats[3], bound * max_modulus_gradient)
                stats[4] = max(stats[4],
                               bound * (3.0 * phi + 2.0 * psi) * max_stretch_gradient)
                stats[5] = max(stats[5], max_modulus / rest_modulus)
            stats[6] = max(stats[6], max_stretch)

    return kernel


_forces_damped = _make_force_kernel(True, False)
_forces_undamped = _make_force_kernel(False, False)
_forces_damped_monitored = _make_force_kernel(True, True)
_forces_undamped_monitored = _make_force_kernel(False, True)
_forces_damped_light = _make_force_kernel(True, True, False)
_forces_undamped_light = _make_force_kernel(False, True, False)
_NO_GRADIENTS = np.zeros(1)
_NO_STATS = np.zeros(len(MONITOR_FIELDS))


@njit(cache=True, nogil=True)
def tet_force_kernel(t, positions, velocities, tets, inv_rest_edges, rest_volumes, lam, mu,
                     phi, psi, kappa, j_threshold, damped, forces):
    """Add the elastic, viscous and inversion forces of tet ``t`` to ``forces`` (N).

    The per-element kernel. positions: (M, 3) float64 m; velocities: (M, 3) float64 m/s (read
    only if ``damped``); tets: (T, 4) int32; inv_rest_edges: (T, 3, 3) float64;
    rest_volumes: (T,) float64 m^3; lam, mu: Pa; phi, psi: Pa s; kappa: Pa; j_threshold: J_c;
    forces: (M, 3) float64. The viscous terms are compiled out when ``damped`` is false.
    """
    if damped:
        _forces_damped(t, t + 1, positions, velocities, tets, inv_rest_edges, rest_volumes,
                       lam, mu, phi, psi, kappa, j_threshold, forces, _NO_GRADIENTS, 1.0,
                       _NO_STATS)
    else:
        _forces_undamped(t, t + 1, positions, velocities, tets, inv_rest_edges, rest_volumes,
                         lam, mu, phi, psi, kappa, j_threshold, forces, _NO_GRADIENTS, 1.0,
                         _NO_STATS)


@njit(cache=True, nogil=True)
def accumulate_tet_forces(positions, velocities, tets, inv_rest_edges, rest_volumes, lam, mu,
                          phi, psi, kappa, j_threshold, damped, forces):
    """Add the forces of every tet to ``forces`` ((M, 3) float64, N); see tet_force_kernel."""
    count = tets.shape[0]
    if damped:
        _forces_damped(0, count, positions, velocities, tets, inv_rest_edges, rest_volumes,
                       lam, mu, phi, psi, kappa, j_threshold, forces, _NO_GRADIENTS, 1.0,
                       _NO_STATS)
    else:
        _forces_undamped(0, count, positions, velocities, tets, inv_rest_edges, rest_volumes,
                         lam, mu, phi, psi, kappa, j_threshold, forces, _NO_GRADIENTS, 1.0,
                         _NO_STATS)


@njit(cache=True, nogil=True)
def accumulate_tet_forces_monitored(positions, velocities, tets, inv_rest_edges, rest_volumes,
                                    gradient_norms, density, lam, mu, phi, psi, kappa,
                                    j_threshold, damped, forces, stats, full=True):
    """Add every tet's forces to ``forces`` and write the MONITOR_FIELDS into ``stats``.

    Same forces as accumulate_tet_forces. gradient_norms: (T,) 1/m^2 (TetGeometry);
    density: kg/m^3; stats: (>= len(MONITOR_FIELDS),) float64, its MONITOR_FIELDS
    overwritten (only LIGHT_FIELDS unless ``full``). One pass gives the forces and the
    monitoring (energy, health, stable-step bounds) of the state.
    """
    if full:
        for k in range(MONITOR_SIZE):
            stats[k] = 0.0
    else:
        stats[0] = 0.0
        stats[2] = 0.0
        stats[6] = 0.0
    stats[1] = np.inf
    count = tets.shape[0]
    if full:
        if damped:
            _forces_damped_monitored(0, count, positions, velocities, tets, inv_rest_edges,
                                     rest_volumes, lam, mu, phi, psi, kappa, j_threshold,
                                     forces, gradient_norms, density, stats)
        else:
            _forces_undamped_monitored(0, count, positions, velocities, tets, inv_rest_edges,
                                       rest_volumes, lam, mu, phi, psi, kappa, j_threshold,
                                       forces, gradient_norms, density, stats)
    elif damped:
        _forces_damped_light(0, count, positions, velocities, tets, inv_rest_edges,
                             rest_volumes, lam, mu, phi, psi, kappa, j_threshold, forces,
                             gradient_norms, density, stats)
    else:
        _forces_undamped_light(0, count, positions, velocities, tets, inv_rest_edges,
                               rest_volumes, lam, mu, phi, psi, kappa, j_threshold, forces,
                               gradient_norms, density, stats)


@njit(cache=True, nogil=True)
def _deformation_gradient(t, positions, tets, inv_rest_edges, out):
    """Write F of tet ``t`` into ``out`` (3, 3)."""
    i0 = tets[t, 0]
    for r in range(3):
        for c in range(3):
            value = 0.0
            for k in range(3):
                value += (positions[tets[t, k + 1], r] - positions[i0, r]) \
                    * inv_rest_edges[t, k, c]
            out[r, c] = value


@njit(cache=True, nogil=True)
def _det3(m):
    return (m[0, 0] * (m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1])
            - m[0, 1] * (m[1, 0] * m[2, 2] - m[1, 2] * m[2, 0])
            + m[0, 2] * (m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0]))


@njit(cache=True, nogil=True)
def _cofactor3(m, out):
    """Write cof(m) = det(m) m^-T into ``out`` (3, 3)."""
    out[0, 0] = m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1]
    out[0, 1] = m[1, 2] * m[2, 0] - m[1, 0] * m[2, 2]
    out[0, 2] = m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0]
    out[1, 0] = m[0, 2] * m[2, 1] - m[0, 1] * m[2, 2]
    out[1, 1] = m[0, 0] * m[2, 2] - m[0, 2] * m[2, 0]
    out[1, 2] = m[0, 1] * m[2, 0] - m[0, 0] * m[2, 1]
    out[2, 0] = m[0, 1] * m[1, 2] - m[0, 2] * m[1, 1]
    out[2, 1] = m[0, 2] * m[1, 0] - m[0, 0] * m[1, 2]
    out[2, 2] = m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]


@njit(cache=True, nogil=True)
def _elastic_stress(f, lam, mu, out):
    """Write the elastic second Piola-Kirchhoff stress S(F) (Pa) into ``out`` (3, 3)."""
    trace = 0.0
    for r in range(3):
        for c in range(3):
            value = 0.0
            for k in range(3):
                value += f[k, r] * f[k, c]
            if r == c:
                value -= 1.0
            out[r, c] = mu * value
            if r == c:
                trace += 0.5 * value
    for r in range(3):
        out[r, r] += lam * trace


@njit(cache=True, nogil=True)
def tet_elastic_energies(positions, tets, inv_rest_edges, rest_volumes, lam, mu, kappa,
                         j_threshold, out):
    """Write each tet's stored energy (J) into ``out`` (T,) and return their sum.

    Energy = vol * (mu E:E + lam tr(E)^2 / 2 + [J < J_c] kappa (J_c - J)^2 / 2).
    """
    f = np.empty((3, 3))
    total = 0.0
    for t in range(tets.shape[0]):
        _deformation_gradient(t, positions, tets, inv_rest_edges, f)
        trace = 0.0
        squared = 0.0
        for r in range(3):
            for c in range(3):
                value = 0.0
                for k in range(3):
                    value += f[k, r] * f[k, c]
                if r == c:
                    value -= 1.0
                    trace += 0.5 * value
                squared += 0.25 * value * value
        density = mu * squared + 0.5 * lam * trace * trace
        det = _det3(f)
        if det < j_threshold and kappa > 0.0:
            density += 0.5 * kappa * (j_threshold - det) ** 2
        out[t] = rest_volumes[t] * density
        total += out[t]
    return total
