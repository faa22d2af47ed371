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

Modules: elements.py holds the numba kernels (``tet_force_kernel`` the per-element entry,
``accumulate_tet_forces`` the batch, ``accumulate_tet_forces_monitored`` the batch that also
returns energy and health), health.py the element health and stable-step bounds, tangent.py
the linearization for the implicit integrator; this module the model's parameters, the rest
geometry and the numpy-facing entry points (re-exporting the others). Each kernel has a
plain numpy reference in ``test/reference/naive_fem.py``.

Units: metres, seconds, kilograms, newtons, pascals, joules. Index arrays are int32.
"""

from typing import NamedTuple, Optional

from dftc_ros.core.errors import MeshError, SceneError
from dftc_ros.core.physics.elements import (  # noqa: F401 (re-exported)
    _cofactor3, _deformation_gradient, _det3, _elastic_stress, accumulate_tet_forces,
    accumulate_tet_forces_monitored, FASTMATH, INDEX_DTYPE, MONITOR_FIELDS, REAL_DTYPE,
    tet_elastic_energies, tet_force_kernel)
from dftc_ros.core.physics.health import (  # noqa: F401 (re-exported)
    element_health, ElementHealth, tet_state_bounds, volume_ratios)
from dftc_ros.core.physics.material import Material
from dftc_ros.core.physics.tangent import (  # noqa: F401 (re-exported)
    _clamp_negative_eigenvalues, rest_spectrum, TangentAssembler, tet_tangent_blocks)
import numpy as np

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
