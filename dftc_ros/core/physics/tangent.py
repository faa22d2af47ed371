"""Linearization of the tet FEM for the implicit integrator and the rest spectrum.

tet_tangent_blocks writes each tet's force Jacobians (optionally projected to be definite),
TangentAssembler puts them on a fixed global CSR pattern, rest_spectrum gives the highest
frequency and damping rate of the free mesh at rest. The model is described in fem.py.
"""

from dftc_ros.core.physics.elements import (_cofactor3, _deformation_gradient, _det3,
                                            _elastic_stress, REAL_DTYPE)
from numba import njit
import numpy as np
import scipy.sparse
import scipy.sparse.linalg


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


@njit(cache=True, nogil=True, inline='always')
def _remove_eigenpair(m, value, out):
    """Subtract ``value v v^T`` from ``out``, v the unit eigenvector of ``m`` for ``value``.

    The eigenvector is the largest cross product of two rows of ``m - value I`` (a simple
    eigenvalue: the rows span a plane).
    """
    r00 = m[0, 0] - value
    r11 = m[1, 1] - value
    r22 = m[2, 2] - value
    r01 = m[0, 1]
    r02 = m[0, 2]
    r12 = m[1, 2]
    # rows 0 x 1, 0 x 2, 1 x 2 of the symmetric shifted matrix
    ax, ay, az = r01 * r12 - r02 * r11, r02 * r01 - r00 * r12, r00 * r11 - r01 * r01
    bx, by, bz = r01 * r22 - r02 * r12, r02 * r02 - r00 * r22, r00 * r12 - r01 * r02
    cx, cy, cz = r11 * r22 - r12 * r12, r12 * r02 - r01 * r22, r01 * r12 - r11 * r02
    na = ax * ax + ay * ay + az * az
    nb = bx * bx + by * by + bz * bz
    nc = cx * cx + cy * cy + cz * cz
    if nb > na and nb >= nc:
        ax, ay, az, na = bx, by, bz, nb
    elif nc > na:
        ax, ay, az, na = cx, cy, cz, nc
    inv = 1.0 / np.sqrt(na)
    ax *= inv
    ay *= inv
    az *= inv
    out[0, 0] -= value * ax * ax
    out[0, 1] -= value * ax * ay
    out[0, 2] -= value * ax * az
    out[1, 0] -= value * ay * ax
    out[1, 1] -= value * ay * ay
    out[1, 2] -= value * ay * az
    out[2, 0] -= value * az * ax
    out[2, 1] -= value * az * ay
    out[2, 2] -= value * az * az


@njit(cache=True, nogil=True)
def _clamp_negative_eigenvalues(m, out):
    """Write the positive part of the symmetric 3x3 ``m`` (negative eigenvalues set to 0).

    Eigenvalues by the closed-form trigonometric method; the eigenvector of a simple negative
    eigenvalue from the largest cross product of two rows of ``m - lambda I``; LAPACK only
    when that is ill-conditioned (repeated eigenvalues). Allocates nothing on that path.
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
    b00 = (m[0, 0] - q) / p
    b11 = (m[1, 1] - q) / p
    b22 = (m[2, 2] - q) / p
    b01 = m[0, 1] / p
    b02 = m[0, 2] / p
    b12 = m[1, 2] / p
    half_det = 0.5 * (b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02)
                      + b02 * (b01 * b12 - b11 * b02))
    half_det = min(1.0, max(-1.0, half_det))
    phi = np.arccos(half_det) / 3.0
    largest = q + 2.0 * p * np.cos(phi)
    smallest = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    middle = 3.0 * q - largest - smallest
    if smallest >= 0.0:
        return
    if largest < 0.0:
        out[:, :] = 0.0
        return
    scale = abs(largest) + abs(smallest)
    if abs(smallest - middle) < 1e-6 * scale or (middle < 0.0 and
                                                 abs(middle - largest) < 1e-6 * scale):
        full_values, vectors = np.linalg.eigh(m)
        out[:, :] = 0.0
        for j in range(3):
            if full_values[j] > 0.0:
                for r in range(3):
                    for c in range(3):
                        out[r, c] += full_values[j] * vectors[r, j] * vectors[c, j]
        return
    if middle < 0.0:
        _remove_eigenpair(m, middle, out)
    _remove_eigenpair(m, smallest, out)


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

    def __init__(self, geometry, vertex_count: int):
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

    @property
    def block_slots(self) -> np.ndarray:
        """(T, 12, 12) int64: the CSR slot of entry (3a + i, 3b + j) of each tet's block."""
        return self._slots.reshape(-1, 12, 12)

    def matrix(self, data: np.ndarray) -> scipy.sparse.csr_matrix:
        """Wrap ``data`` (nnz,) as a CSR matrix on the pattern."""
        size = 3 * self.vertex_count
        return scipy.sparse.csr_matrix((data, self.indices, self.indptr), shape=(size, size))

    def assemble(self, positions: np.ndarray, velocities: np.ndarray,
                 params, project: bool = True):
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


def rest_spectrum(rest_positions: np.ndarray, geometry, masses: np.ndarray,
                  params):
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
