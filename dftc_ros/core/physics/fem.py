"""Linear-tetrahedron FEM after O'Brien & Hodgins 1999 (design.md section 2, step 5).

Per tetrahedron with rest vertices ``m_0..m_3`` and current vertices/velocities ``p_i``/``v_i``:

* ``beta = [m_0 .. m_3; 1 1 1 1]^-1`` (4 x 4); ``beta_3`` its first three columns (4 x 3). Row
  ``i`` of ``beta_3`` is the gradient of the linear shape function of vertex ``i``. The kernels
  store the equivalent ``inv_rest_edges = Dm^-1`` with ``Dm = [m_1 - m_0, m_2 - m_0, m_3 - m_0]``
  (rows 1..3 of ``beta_3`` are the rows of ``Dm^-1``; row 0 is minus their sum).
* ``F = P beta_3``, ``Fdot = V beta_3`` (deformation gradient and its rate, 3 x 3).
* O'Brien & Hodgins strain ``eps = F^T F - I`` and strain rate ``nu = F^T Fdot + Fdot^T F``,
  stress ``sigma = lambda tr(eps) I + 2 mu eps + phi tr(nu) I + 2 psi nu``,
  nodal forces ``f = -(vol / 2) F sigma beta_3^T`` (column i acts on vertex i).

Because ``eps`` is twice the usual Green strain ``E = (F^T F - I) / 2``, ``sigma / 2`` is the
second Piola-Kirchhoff stress ``S = lambda tr(E) I + 2 mu E + phi tr(Edot) I + 2 psi Edot`` of a
St. Venant-Kirchhoff solid with Kelvin-Voigt damping, and ``f = -vol F S beta_3^T``: the usual
Lame parameters of the material give the right small-strain Young's modulus. The elastic
energy density is ``mu E:E + lambda tr(E)^2 / 2`` (J/m^3).

Response to inversion: St. Venant-Kirchhoff has no resistance to a reflection (``F^T F = I`` for
an inverted element) and softens under strong compression, so an element can lock up inverted.
This model adds a one-sided volume term with energy density
``kappa / 2 * (J_c - J)^2`` for ``J = det F < J_c`` (zero otherwise; C1 at ``J_c``), which adds
``-kappa (J_c - J) cof(F)`` to the first Piola-Kirchhoff stress and so always pushes a flat or
inverted element back towards positive volume. Defaults: ``J_c = 0.6`` (just above the
uniaxial compression ``1/sqrt(3) = 0.577`` at which the St. Venant-Kirchhoff force starts to
decrease, so the term takes over where the material gives way) and ``kappa = lambda + 2 mu``.
It is conservative, so the energies include it. With ``inversion_stiffness=0`` the plain
O'Brien & Hodgins model is used. Elements above ``J_c`` are plain O'Brien & Hodgins.

Kernels: the force kernel is compiled twice (viscous terms in or out, a compile-time
constant); ``tet_force_kernel`` is the per-element entry and ``accumulate_tet_forces`` the
batch. Each has a plain numpy reference in ``test/reference/naive_fem.py``.

Units: metres, seconds, kilograms, newtons, pascals, joules. Index arrays are int32.
"""

from typing import NamedTuple, Optional

from dftc_ros.core.errors import MeshError, SceneError
from dftc_ros.core.physics.material import Material
from numba import njit
import numpy as np
import scipy.sparse
import scipy.sparse.linalg

INDEX_DTYPE = np.int32
REAL_DTYPE = np.float64

#: fastmath flags of the hot kernels: contraction and reassociation, but NaN/inf are kept
#: (no 'nnan'/'ninf'), so the blow-up checks downstream still see them.
FASTMATH = {'nsz', 'arcp', 'contract', 'afn', 'reassoc'}

#: Default volume ratio below which the inversion term acts.
DEFAULT_INVERSION_THRESHOLD = 0.6


class ElasticParameters(NamedTuple):
    """Scalar coefficients of the element model, SI units.

    lame_lambda, lame_mu: Pa. damping_phi, damping_psi: Pa s.
    inversion_stiffness: kappa, Pa (0 disables the inversion term).
    inversion_threshold: J_c, dimensionless volume ratio in (0, 1].
    """

    lame_lambda: float
    lame_mu: float
    damping_phi: float
    damping_psi: float
    inversion_stiffness: float
    inversion_threshold: float

    @property
    def damped(self) -> bool:
        """Return whether either viscosity is non-zero."""
        return self.damping_phi > 0.0 or self.damping_psi > 0.0


def elastic_parameters(material: Material, inversion_stiffness: Optional[float] = None,
                       inversion_threshold: float = DEFAULT_INVERSION_THRESHOLD
                       ) -> ElasticParameters:
    """Return the element coefficients of ``material``.

    inversion_stiffness: kappa in Pa, default ``lambda + 2 mu``; 0 turns the term off.
    inversion_threshold: J_c in (0, 1].
    """
    lam, mu = material.lame_lambda, material.lame_mu
    kappa = lam + 2.0 * mu if inversion_stiffness is None else float(inversion_stiffness)
    if not np.isfinite(kappa) or kappa < 0.0:
        raise SceneError(material.source, 'inversion_stiffness', 'out of range', kappa,
                         'finite and >= 0 Pa')
    threshold = float(inversion_threshold)
    if not (0.0 < threshold <= 1.0):
        raise SceneError(material.source, 'inversion_threshold', 'out of range', threshold,
                         '0 < J_c <= 1')
    return ElasticParameters(lam, mu, material.damping_phi, material.damping_psi, kappa,
                             threshold)


class TetGeometry(NamedTuple):
    """Rest geometry of a tet mesh, ready for the kernels.

    tets: (T, 4) int32 vertex indices. inv_rest_edges: (T, 3, 3) float64, 1/m, ``Dm^-1``.
    rest_volumes: (T,) float64, m^3, > 0. gradient_norms: (T,) float64, 1/m^2, the largest
    eigenvalue of ``sum_i g_i g_i^T`` over the four shape-function gradients ``g_i`` (used by
    the stable time step bound).
    """

    tets: np.ndarray
    inv_rest_edges: np.ndarray
    rest_volumes: np.ndarray
    gradient_norms: np.ndarray


def _as_positions(positions, name: str, source: str) -> np.ndarray:
    array = np.asarray(positions, dtype=REAL_DTYPE)
    if array.ndim != 2 or array.shape[1] != 3:
        raise MeshError(source, f'{name} has shape {array.shape}', 'expected (N, 3)')
    if not np.all(np.isfinite(array)):
        row = int(np.argwhere(~np.isfinite(array))[0, 0])
        raise MeshError(source, f'{name}[{row}] is not finite', 'expected finite metres')
    return np.ascontiguousarray(array)


def prepare_tets(rest_positions: np.ndarray, tets: np.ndarray, source: str = 'tet mesh',
                 min_relative_volume: float = 1e-12) -> TetGeometry:
    """Validate a tet mesh and precompute its rest geometry.

    rest_positions: (M, 3) float64, metres. tets: (T, 4) integer vertex indices; either
    orientation is accepted (the force does not depend on it).
    Raises MeshError naming ``source`` and the first bad tet or vertex: indices out of range,
    repeated vertices, a tet whose volume is below ``min_relative_volume`` times the cube of
    the mean edge length, or a vertex that belongs to no tet (it would have no mass).
    """
    positions = _as_positions(rest_positions, 'rest positions', source)
    tets_in = np.asarray(tets)
    if tets_in.ndim != 2 or tets_in.shape[1] != 4 or tets_in.shape[0] == 0:
        raise MeshError(source, f'tets have shape {tets_in.shape}', 'expected (T, 4), T >= 1')
    if not np.issubdtype(tets_in.dtype, np.integer):
        raise MeshError(source, f'tets have dtype {tets_in.dtype}', 'expected integers')
    count = positions.shape[0]
    bad = np.argwhere((tets_in < 0) | (tets_in >= count))
    if bad.size:
        t = int(bad[0, 0])
        raise MeshError(source, f'tet {t} has vertex index {int(tets_in[t, bad[0, 1]])}',
                        f'expected 0 <= index < {count}')
    tets32 = np.ascontiguousarray(tets_in, dtype=INDEX_DTYPE)
    sorted_tets = np.sort(tets32, axis=1)
    repeated = np.flatnonzero(np.any(sorted_tets[:, 1:] == sorted_tets[:, :-1], axis=1))
    if repeated.size:
        t = int(repeated[0])
        raise MeshError(source, f'tet {t} repeats a vertex {tets32[t].tolist()}',
                        'expected four distinct vertices')
    used = np.zeros(count, dtype=bool)
    used[tets32.ravel()] = True
    if not used.all():
        v = int(np.flatnonzero(~used)[0])
        raise MeshError(source, f'vertex {v} belongs to no tet ({int((~used).sum())} such)',
                        'remove unreferenced vertices')
    corners = positions[tets32]
    edges = np.stack([corners[:, k] - corners[:, 0] for k in (1, 2, 3)], axis=2)
    det = np.linalg.det(edges)
    all_edges = np.concatenate([corners[:, j] - corners[:, i]
                                for i in range(4) for j in range(i + 1, 4)])
    mean_edge = float(np.mean(np.linalg.norm(all_edges, axis=1)))
    volumes = np.abs(det) / 6.0
    floor = min_relative_volume * mean_edge ** 3
    flat = np.flatnonzero(~(volumes > floor))
    if flat.size:
        t = int(flat[0])
        raise MeshError(source, f'tet {t} has rest volume {volumes[t]:.3e} m^3 '
                        f'({flat.size} such)', f'expected > {floor:.3e} m^3 (not degenerate)')
    inv = np.linalg.inv(edges)
    grads = np.empty((tets32.shape[0], 4, 3))
    grads[:, 1:, :] = inv
    grads[:, 0, :] = -inv.sum(axis=1)
    gram = np.einsum('tai,taj->tij', grads, grads)
    gradient_norms = np.linalg.eigvalsh(gram)[:, -1]
    return TetGeometry(tets32, np.ascontiguousarray(inv), np.ascontiguousarray(volumes),
                       np.ascontiguousarray(gradient_norms))


def lumped_masses(geometry: TetGeometry, density: float, vertex_count: int) -> np.ndarray:
    """Return (M,) float64 vertex masses in kg: each tet gives rho * vol / 4 to its vertices."""
    masses = np.zeros(vertex_count)
    np.add.at(masses, geometry.tets.ravel(),
              np.repeat(density * geometry.rest_volumes / 4.0, 4))
    return masses


def _make_force_kernel(damped: bool):
    """Return the range kernel with the viscous terms compiled in or out (a constant)."""

    @njit(cache=True, nogil=True, fastmath=FASTMATH)
    def kernel(first, last, positions, velocities, tets, inv_rest_edges, rest_volumes, lam,
               mu, phi, psi, kappa, j_threshold, forces):
        for t in range(first, last):
            i0 = tets[t, 0]
            i1 = tets[t, 1]
            i2 = tets[t, 2]
            i3 = tets[t, 3]
            ax = positions[i1, 0] - positions[i0, 0]
            ay = positions[i1, 1] - positions[i0, 1]
            az = positions[i1, 2] - positions[i0, 2]
            bx = positions[i2, 0] - positions[i0, 0]
            by = positions[i2, 1] - positions[i0, 1]
            bz = positions[i2, 2] - positions[i0, 2]
            cx = positions[i3, 0] - positions[i0, 0]
            cy = positions[i3, 1] - positions[i0, 1]
            cz = positions[i3, 2] - positions[i0, 2]
            b00 = inv_rest_edges[t, 0, 0]
            b01 = inv_rest_edges[t, 0, 1]
            b02 = inv_rest_edges[t, 0, 2]
            b10 = inv_rest_edges[t, 1, 0]
            b11 = inv_rest_edges[t, 1, 1]
            b12 = inv_rest_edges[t, 1, 2]
            b20 = inv_rest_edges[t, 2, 0]
            b21 = inv_rest_edges[t, 2, 1]
            b22 = inv_rest_edges[t, 2, 2]
            # F = Ds Dm^-1, Ds = [a b c] as columns.
            f00 = ax * b00 + bx * b10 + cx * b20
            f01 = ax * b01 + bx * b11 + cx * b21
            f02 = ax * b02 + bx * b12 + cx * b22
            f10 = ay * b00 + by * b10 + cy * b20
            f11 = ay * b01 + by * b11 + cy * b21
            f12 = ay * b02 + by * b12 + cy * b22
            f20 = az * b00 + bz * b10 + cz * b20
            f21 = az * b01 + bz * b11 + cz * b21
            f22 = az * b02 + bz * b12 + cz * b22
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
            if damped:
                uax = velocities[i1, 0] - velocities[i0, 0]
                uay = velocities[i1, 1] - velocities[i0, 1]
                uaz = velocities[i1, 2] - velocities[i0, 2]
                ubx = velocities[i2, 0] - velocities[i0, 0]
                uby = velocities[i2, 1] - velocities[i0, 1]
                ubz = velocities[i2, 2] - velocities[i0, 2]
                ucx = velocities[i3, 0] - velocities[i0, 0]
                ucy = velocities[i3, 1] - velocities[i0, 1]
                ucz = velocities[i3, 2] - velocities[i0, 2]
                d00 = uax * b00 + ubx * b10 + ucx * b20
                d01 = uax * b01 + ubx * b11 + ucx * b21
                d02 = uax * b02 + ubx * b12 + ucx * b22
                d10 = uay * b00 + uby * b10 + ucy * b20
                d11 = uay * b01 + uby * b11 + ucy * b21
                d12 = uay * b02 + uby * b12 + ucy * b22
                d20 = uaz * b00 + ubz * b10 + ucz * b20
                d21 = uaz * b01 + ubz * b11 + ucz * b21
                d22 = uaz * b02 + ubz * b12 + ucz * b22
                # Edot = sym(F^T Fdot).
                g00 = f00 * d00 + f10 * d10 + f20 * d20
                g11 = f01 * d01 + f11 * d11 + f21 * d21
                g22 = f02 * d02 + f12 * d12 + f22 * d22
                g01 = 0.5 * (f00 * d01 + f10 * d11 + f20 * d21 + f01 * d00 + f11 * d10 + f21 * d20)
                g02 = 0.5 * (f00 * d02 + f10 * d12 + f20 * d22 + f02 * d00 + f12 * d10 + f22 * d20)
                g12 = 0.5 * (f01 * d02 + f11 * d12 + f21 * d22 + f02 * d01 + f12 * d11 + f22 * d21)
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
            c00 = f11 * f22 - f12 * f21
            c01 = f12 * f20 - f10 * f22
            c02 = f10 * f21 - f11 * f20
            det = f00 * c00 + f01 * c01 + f02 * c02
            if det < j_threshold and kappa > 0.0:
                scale = kappa * (j_threshold - det)
                p00 -= scale * c00
                p01 -= scale * c01
                p02 -= scale * c02
                p10 -= scale * (f02 * f21 - f01 * f22)
                p11 -= scale * (f00 * f22 - f02 * f20)
                p12 -= scale * (f01 * f20 - f00 * f21)
                p20 -= scale * (f01 * f12 - f02 * f11)
                p21 -= scale * (f02 * f10 - f00 * f12)
                p22 -= scale * (f00 * f11 - f01 * f10)
            # f_i = -vol P g_i, g_i = row i-1 of Dm^-1 for i = 1..3; f_0 = -(f_1 + f_2 + f_3).
            w = -rest_volumes[t]
            h0x = w * (p00 * b00 + p01 * b01 + p02 * b02)
            h0y = w * (p10 * b00 + p11 * b01 + p12 * b02)
            h0z = w * (p20 * b00 + p21 * b01 + p22 * b02)
            h1x = w * (p00 * b10 + p01 * b11 + p02 * b12)
            h1y = w * (p10 * b10 + p11 * b11 + p12 * b12)
            h1z = w * (p20 * b10 + p21 * b11 + p22 * b12)
            h2x = w * (p00 * b20 + p01 * b21 + p02 * b22)
            h2y = w * (p10 * b20 + p11 * b21 + p12 * b22)
            h2z = w * (p20 * b20 + p21 * b21 + p22 * b22)
            forces[i1, 0] += h0x
            forces[i1, 1] += h0y
            forces[i1, 2] += h0z
            forces[i2, 0] += h1x
            forces[i2, 1] += h1y
            forces[i2, 2] += h1z
            forces[i3, 0] += h2x
            forces[i3, 1] += h2y
            forces[i3, 2] += h2z
            forces[i0, 0] -= h0x + h1x + h2x
            forces[i0, 1] -= h0y + h1y + h2y
            forces[i0, 2] -= h0z + h1z + h2z

    return kernel


_forces_damped = _make_force_kernel(True)
_forces_undamped = _make_force_kernel(False)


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
                       lam, mu, phi, psi, kappa, j_threshold, forces)
    else:
        _forces_undamped(t, t + 1, positions, velocities, tets, inv_rest_edges, rest_volumes,
                         lam, mu, phi, psi, kappa, j_threshold, forces)


@njit(cache=True, nogil=True)
def accumulate_tet_forces(positions, velocities, tets, inv_rest_edges, rest_volumes, lam, mu,
                          phi, psi, kappa, j_threshold, damped, forces):
    """Add the forces of every tet to ``forces`` ((M, 3) float64, N); see tet_force_kernel."""
    count = tets.shape[0]
    if damped:
        _forces_damped(0, count, positions, velocities, tets, inv_rest_edges, rest_volumes,
                       lam, mu, phi, psi, kappa, j_threshold, forces)
    else:
        _forces_undamped(0, count, positions, velocities, tets, inv_rest_edges, rest_volumes,
                         lam, mu, phi, psi, kappa, j_threshold, forces)


def tet_forces(positions: np.ndarray, velocities: np.ndarray, geometry: TetGeometry,
               params: ElasticParameters, out: Optional[np.ndarray] = None) -> np.ndarray:
    """Return the internal (elastic + viscous + inversion) nodal forces, (M, 3) float64, N.

    positions: (M, 3) float64 m; velocities: (M, 3) float64 m/s. ``out`` is overwritten.
    """
    positions = np.ascontiguousarray(positions, dtype=REAL_DTYPE)
    velocities = np.ascontiguousarray(velocities, dtype=REAL_DTYPE)
    if out is None:
        out = np.zeros_like(positions)
    else:
        out[:] = 0.0
    accumulate_tet_forces(positions, velocities, geometry.tets, geometry.inv_rest_edges,
                          geometry.rest_volumes, params.lame_lambda, params.lame_mu,
                          params.damping_phi, params.damping_psi, params.inversion_stiffness,
                          params.inversion_threshold, params.damped, out)
    return out


def element_forces(element_positions: np.ndarray, element_velocities: np.ndarray,
                   rest_element: np.ndarray, params: ElasticParameters) -> np.ndarray:
    """Return the (4, 3) float64 forces (N) of one tet: the per-element kernel on its own.

    element_positions, element_velocities, rest_element: (4, 3) float64 (m, m/s, m).
    """
    geometry = prepare_tets(rest_element, np.arange(4).reshape(1, 4), 'element')
    return tet_forces(element_positions, element_velocities, geometry, params)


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


def elastic_energy(positions: np.ndarray, geometry: TetGeometry,
                   params: ElasticParameters) -> float:
    """Return the stored elastic energy (J) of the mesh at ``positions`` ((M, 3) m)."""
    out = np.empty(geometry.tets.shape[0])
    return float(tet_elastic_energies(np.ascontiguousarray(positions, dtype=REAL_DTYPE),
                                      geometry.tets, geometry.inv_rest_edges,
                                      geometry.rest_volumes, params.lame_lambda,
                                      params.lame_mu, params.inversion_stiffness,
                                      params.inversion_threshold, out))


def kinetic_energy(masses: np.ndarray, velocities: np.ndarray) -> float:
    """Return sum m |v|^2 / 2 (J); masses (M,) kg, velocities (M, 3) m/s."""
    return float(0.5 * np.dot(masses, np.einsum('ij,ij->i', velocities, velocities)))


def gravity_energy(masses: np.ndarray, positions: np.ndarray, gravity: np.ndarray) -> float:
    """Return the potential -sum m g . x (J) relative to the origin; gravity (3,) m/s^2."""
    return float(-np.dot(masses, positions @ np.asarray(gravity, dtype=REAL_DTYPE)))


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
    """

    min_volume_ratio: float
    inverted_count: int
    omega_squared_bound: float
    damping_rate_bound: float
    stiffness_factor: float
    stretch_factor: float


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


def element_health(positions: np.ndarray, geometry: TetGeometry, params: ElasticParameters,
                   density: float) -> ElementHealth:
    """Return the ElementHealth of the mesh at ``positions`` ((M, 3) float64, m)."""
    result = tet_state_bounds(np.ascontiguousarray(positions, dtype=REAL_DTYPE), geometry.tets,
                              geometry.inv_rest_edges, geometry.gradient_norms, float(density),
                              params.lame_lambda, params.lame_mu, params.damping_phi,
                              params.damping_psi, params.inversion_stiffness,
                              params.inversion_threshold)
    return ElementHealth(float(result[0]), int(result[1]), float(result[2]), float(result[3]),
                         float(result[4]), float(result[5]))


def volume_ratios(positions: np.ndarray, geometry: TetGeometry) -> np.ndarray:
    """Return (T,) float64 J = det F of every tet (current volume / rest volume, signed)."""
    corners = np.asarray(positions, dtype=REAL_DTYPE)[geometry.tets]
    edges = np.stack([corners[:, k] - corners[:, 0] for k in (1, 2, 3)], axis=2)
    return np.linalg.det(edges @ geometry.inv_rest_edges)


# --- Linearization for the implicit integrator ------------------------------------------


@njit(cache=True, nogil=True)
def _shape_gradients(t, inv_rest_edges, out):
    """Write the four shape-function gradients of tet ``t`` into ``out`` (4, 3), 1/m."""
    for c in range(3):
        out[0, c] = -(inv_rest_edges[t, 0, c] + inv_rest_edges[t, 1, c]
                      + inv_rest_edges[t, 2, c])
        for k in range(3):
            out[k + 1, c] = inv_rest_edges[t, k, c]


@njit(cache=True, nogil=True)
def _symmetric_psd(m):
    """Return True if the symmetric 3x3 matrix ``m`` is positive semi-definite (minors)."""
    if m[0, 0] < 0.0 or m[1, 1] < 0.0 or m[2, 2] < 0.0:
        return False
    if m[0, 0] * m[1, 1] - m[0, 1] * m[0, 1] < 0.0:
        return False
    if m[0, 0] * m[2, 2] - m[0, 2] * m[0, 2] < 0.0:
        return False
    if m[1, 1] * m[2, 2] - m[1, 2] * m[1, 2] < 0.0:
        return False
    return _det3(m) >= 0.0


@njit(cache=True, nogil=True)
def _clamp_negative_eigenvalues(m, out):
    """Write the positive part of the symmetric 3x3 ``m`` (negative eigenvalues set to 0).

    Eigenvalues by the closed-form trigonometric method; the eigenvector of a simple negative
    eigenvalue from the largest cross product of two rows of ``m - lambda I``; LAPACK only
    when that is ill-conditioned (repeated eigenvalues).
    """
    p1 = m[0, 1] * m[0, 1] + m[0, 2] * m[0, 2] + m[1, 2] * m[1, 2]
    q = (m[0, 0] + m[1, 1] + m[2, 2]) / 3.0
    p2 = (m[0, 0] - q) ** 2 + (m[1, 1] - q) ** 2 + (m[2, 2] - q) ** 2 + 2.0 * p1
    out[:, :] = m
    if p2 <= 1e-30 * (q * q + 1e-300):
        if q < 0.0:
            out[:, :] = 0.0
        return
    p = np.sqrt(p2 / 6.0)
    b = np.empty((3, 3))
    for r in range(3):
        for c in range(3):
            b[r, c] = (m[r, c] - (q if r == c else 0.0)) / p
    half_det = 0.5 * _det3(b)
    half_det = min(1.0, max(-1.0, half_det))
    phi = np.arccos(half_det) / 3.0
    largest = q + 2.0 * p * np.cos(phi)
    smallest = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    values = (largest, 3.0 * q - largest - smallest, smallest)
    if smallest >= 0.0:
        return
    if largest < 0.0:
        out[:, :] = 0.0
        return
    shifted = np.empty((3, 3))
    scale = abs(largest) + abs(smallest)
    for k in range(1, 3):
        value = values[k]
        if value >= 0.0:
            continue
        if min(abs(value - values[k - 1]), abs(value - values[(k + 1) % 3])) < 1e-6 * scale:
            full_values, vectors = np.linalg.eigh(m)
            out[:, :] = 0.0
            for j in range(3):
                if full_values[j] > 0.0:
                    for r in range(3):
                        for c in range(3):
                            out[r, c] += full_values[j] * vectors[r, j] * vectors[c, j]
            return
        for r in range(3):
            for c in range(3):
                shifted[r, c] = m[r, c] - (value if r == c else 0.0)
        best = -1.0
        vx = 0.0
        vy = 0.0
        vz = 0.0
        for i, j in ((0, 1), (0, 2), (1, 2)):
            cx = shifted[i, 1] * shifted[j, 2] - shifted[i, 2] * shifted[j, 1]
            cy = shifted[i, 2] * shifted[j, 0] - shifted[i, 0] * shifted[j, 2]
            cz = shifted[i, 0] * shifted[j, 1] - shifted[i, 1] * shifted[j, 0]
            norm = cx * cx + cy * cy + cz * cz
            if norm > best:
                best = norm
                vx = cx
                vy = cy
                vz = cz
        inv = 1.0 / np.sqrt(best)
        vx *= inv
        vy *= inv
        vz *= inv
        vec = (vx, vy, vz)
        for r in range(3):
            for c in range(3):
                out[r, c] -= value * vec[r] * vec[c]


@njit(cache=True, nogil=True)
def tet_tangent_blocks(positions, velocities, tets, inv_rest_edges, rest_volumes, lam, mu,
                       phi, psi, kappa, j_threshold, project, stiffness_out, damping_out):
    """Write each tet's force Jacobians, (T, 12, 12) float64 each; return the filtered count.

    stiffness_out[t, 3a + i, 3b + j] = d f_(a, i) / d x_(b, j) (N/m) of the elastic and
    inversion forces; damping_out the same derivative with respect to velocities (N s/m) of
    the viscous force. The derivative of the viscous force with respect to positions is left
    out (both blocks are then symmetric).

    With ``project`` true the stiffness is made negative semi-definite by construction (a
    definite linear system for the implicit step): the geometric term ``dF S`` uses the
    positive part of the stress S (eigenvalues clamped at 0) and the inversion term keeps only
    its ``kappa cof(F) (x) cof(F)`` part. The number of tets so filtered is returned.
    """
    f = np.empty((3, 3))
    s = np.empty((3, 3))
    s_geo = np.empty((3, 3))
    grads = np.empty((4, 3))
    cof = np.empty((3, 3))
    cof_plus = np.empty((3, 3))
    moved = np.empty((3, 3))
    dp = np.empty((3, 3))
    de = np.empty((3, 3))
    filtered = 0
    for t in range(tets.shape[0]):
        _deformation_gradient(t, positions, tets, inv_rest_edges, f)
        _elastic_stress(f, lam, mu, s)
        _shape_gradients(t, inv_rest_edges, grads)
        det = _det3(f)
        active = det < j_threshold and kappa > 0.0
        if active:
            _cofactor3(f, cof)
        s_geo[:, :] = s
        if project and not _symmetric_psd(s):
            _clamp_negative_eigenvalues(s, s_geo)
            filtered += 1
        elif project and active:
            filtered += 1
        vol = rest_volumes[t]
        for b in range(4):
            g = grads[b]
            for j in range(3):
                # Stiffness column: dF = e_j g_b^T, dE = sym(F^T dF), dP = dF S + F dS.
                for r in range(3):
                    for c in range(3):
                        de[r, c] = 0.5 * (f[j, r] * g[c] + f[j, c] * g[r])
                trace = de[0, 0] + de[1, 1] + de[2, 2]
                for r in range(3):
                    for c in range(3):
                        value = 0.0
                        for k in range(3):
                            ds = 2.0 * mu * de[k, c]
                            if k == c:
                                ds += lam * trace
                            value += f[r, k] * ds
                        if r == j:
                            for k in range(3):
                                value += g[k] * s_geo[k, c]
                        dp[r, c] = value
                if active:
                    # d(-kappa (J_c - J) cof F) = kappa dJ cof F - kappa (J_c - J) d cof F;
                    # cof is quadratic and cof(dF) = 0 for rank-one dF, so
                    # d cof F = cof(F + dF) - cof(F).
                    d_det = 0.0
                    for c in range(3):
                        d_det += cof[j, c] * g[c]
                    for r in range(3):
                        for c in range(3):
                            dp[r, c] += kappa * d_det * cof[r, c]
                    if not project:
                        moved[:, :] = f
                        for c in range(3):
                            moved[j, c] += g[c]
                        _cofactor3(moved, cof_plus)
                        weight = kappa * (j_threshold - det)
                        for r in range(3):
                            for c in range(3):
                                dp[r, c] -= weight * (cof_plus[r, c] - cof[r, c])
                for a in range(4):
                    for r in range(3):
                        value = 0.0
                        for c in range(3):
                            value += dp[r, c] * grads[a, c]
                        stiffness_out[t, 3 * a + r, 3 * b + j] = -vol * value
                # Damping column: dFdot = e_j g_b^T, dEdot = sym(F^T dFdot), dP = F dS_v.
                trace = 0.0
                for r in range(3):
                    trace += f[j, r] * g[r]
                for r in range(3):
                    for c in range(3):
                        value = 0.0
                        for k in range(3):
                            ds = psi * (f[j, k] * g[c] + f[j, c] * g[k])
                            if k == c:
                                ds += phi * trace
                            value += f[r, k] * ds
                        dp[r, c] = value
                for a in range(4):
                    for r in range(3):
                        value = 0.0
                        for c in range(3):
                            value += dp[r, c] * grads[a, c]
                        damping_out[t, 3 * a + r, 3 * b + j] = -vol * value
    return filtered


class TangentAssembler:
    """Assemble the global (3M, 3M) CSR Jacobians of a tet mesh on a fixed sparsity pattern.

    DOF ``3 v + i`` is coordinate ``i`` of vertex ``v``.
    """

    def __init__(self, geometry: TetGeometry, vertex_count: int):
        self.geometry = geometry
        self.vertex_count = vertex_count
        size = 3 * vertex_count
        dofs = (3 * geometry.tets[:, :, None] + np.arange(3)).reshape(-1, 12).astype(np.int64)
        rows = np.repeat(dofs, 12, axis=1).ravel()
        cols = np.tile(dofs, (1, 12)).ravel()
        diagonal = np.arange(size, dtype=np.int64)
        keys = np.concatenate([rows * size + cols, diagonal * size + diagonal])
        unique = np.unique(keys)
        self._slots = np.searchsorted(unique, rows * size + cols)
        self.indptr = np.searchsorted(unique // size, np.arange(size + 1)).astype(np.int64)
        self.indices = (unique % size).astype(np.int64)
        self.diagonal_slots = np.searchsorted(unique, diagonal * size + diagonal)
        #: CSR slot of each (vertex, i, j) entry of the vertex's own 3x3 block.
        vi = np.arange(vertex_count, dtype=np.int64)[:, None, None]
        block_rows = 3 * vi + np.arange(3)[None, :, None]
        block_cols = 3 * vi + np.arange(3)[None, None, :]
        self.vertex_block_slots = np.searchsorted(unique, (block_rows * size + block_cols))
        self.nnz = unique.size
        count = geometry.tets.shape[0]
        self._stiffness_blocks = np.empty((count, 12, 12))
        self._damping_blocks = np.empty((count, 12, 12))

    def matrix(self, data: np.ndarray) -> scipy.sparse.csr_matrix:
        """Wrap ``data`` (nnz,) as a CSR matrix on the pattern."""
        size = 3 * self.vertex_count
        return scipy.sparse.csr_matrix((data, self.indices, self.indptr), shape=(size, size))

    def assemble(self, positions: np.ndarray, velocities: np.ndarray,
                 params: ElasticParameters, project: bool = True):
        """Return (stiffness data, damping data, filtered tet count) on the pattern.

        Both data arrays are (nnz,) float64 (N/m and N s/m); see tet_tangent_blocks.
        """
        projected = tet_tangent_blocks(
            np.ascontiguousarray(positions, dtype=REAL_DTYPE),
            np.ascontiguousarray(velocities, dtype=REAL_DTYPE), self.geometry.tets,
            self.geometry.inv_rest_edges, self.geometry.rest_volumes, params.lame_lambda,
            params.lame_mu, params.damping_phi, params.damping_psi,
            params.inversion_stiffness, params.inversion_threshold, project,
            self._stiffness_blocks, self._damping_blocks)
        stiffness = np.bincount(self._slots, weights=self._stiffness_blocks.ravel(),
                                minlength=self.nnz)
        damping = np.bincount(self._slots, weights=self._damping_blocks.ravel(),
                              minlength=self.nnz)
        return stiffness, damping, int(projected)


def rest_spectrum(rest_positions: np.ndarray, geometry: TetGeometry, masses: np.ndarray,
                  params: ElasticParameters):
    """Return (omega^2 max in rad^2/s^2, damping rate max in 1/s) of the free mesh at rest.

    The largest eigenvalues of ``M^-1 K`` and ``M^-1 D`` (K, D the stiffness and viscous
    damping matrices at the rest shape, lumped masses (M,) kg), dense for small meshes and by
    Lanczos (scipy eigsh) otherwise, inflated by 0.1 % for the solver tolerance.
    """
    count = masses.shape[0]
    assembler = TangentAssembler(geometry, count)
    rest = np.ascontiguousarray(rest_positions, dtype=REAL_DTYPE)
    stiffness, damping, _ = assembler.assemble(rest, np.zeros_like(rest), params,
                                               project=False)
    scaling = scipy.sparse.diags(1.0 / np.sqrt(np.repeat(masses, 3)))

    def largest(data):
        if not np.any(data):
            return 0.0
        matrix = scaling @ assembler.matrix(-data) @ scaling
        if matrix.shape[0] <= 900:
            value = float(np.linalg.eigvalsh(matrix.toarray())[-1])
        else:
            value = float(scipy.sparse.linalg.eigsh(matrix, k=1, which='LA', tol=1e-6,
                                                    return_eigenvectors=False)[0])
        return max(value, 0.0) * 1.001

    return largest(stiffness), largest(damping)
