"""The linear system of the implicit step, assembled in one pass, and its block-Jacobi CG.

The backward-Euler step (implicit.py) solves ``(M - dt D - dt^2 K) dv = dt (f + dt K v)``.
tangent.tet_tangent_blocks writes every tet's 12 x 12 Jacobians column by column (12 columns
of 3 x 3 products each, then a bincount onto the CSR pattern): 2.9 ms + 1.3 ms a step on the
bunny's 1376 tets. For the St. Venant-Kirchhoff tet (P = F S, S = 2 mu E + lam tr(E) I) with
shape gradients g_a, w_a = F g_a, B = F F^T, the blocks have a closed form:

    K_ab = -V [(g_a . S+ g_b) I + mu (g_a . g_b) B + mu w_b w_a^T + lam w_a w_b^T
               + kappa c_a c_b^T]
    D_ab = -V [psi (g_a . g_b) B + psi w_b w_a^T + phi w_a w_b^T]

(S+ the positive part of S in the geometric term, c_a = cof(F) g_a and the inversion term
only below the inversion threshold: the definite projection of tet_tangent_blocks), so
:func:`assemble_implicit_system` writes the system matrix straight into the CSR data of the
fixed pattern (the 16 blocks of a tet scattered through a precomputed slot map), with the
masses on the diagonal, and ``K v`` for the right-hand side, in one pass over the tets.
test_implicit_system checks it against tet_tangent_blocks.

:func:`block_jacobi_cg` is conjugate gradients preconditioned by the inverses of the
vertices' own 3 x 3 diagonal blocks (:func:`invert_vertex_blocks`), started from the caller's
guess (the last step's solution). Its iterations grow with the square root of the stiffness
(as RK4's substeps do): on stiff bodies :func:`factored_cg` preconditions by the exact sparse
factor of an earlier system instead (:func:`factor_system`: SuperLU with a minimum-degree
ordering on the symmetric pattern; L holds 3.1x the entries of A's lower triangle on the
bunny), kept while the system drifts: the factor of the current system converges in one
iteration, that of a system tens of steps older in a few.
"""

from typing import NamedTuple, Optional

from dftc_ros.core.physics.elements import (_cofactor3, _deformation_gradient, _det3,
                                            _elastic_stress, FASTMATH)
from dftc_ros.core.physics.tangent import _clamp_negative_eigenvalues, _symmetric_psd
from numba import njit
import numpy as np
import scipy.sparse
import scipy.sparse.linalg


@njit(cache=True, nogil=True, fastmath=FASTMATH)
def assemble_implicit_system(positions, velocities, tets, inv_rest_edges, rest_volumes, lam,
                             mu, phi, psi, kappa, j_threshold, dt, dof_masses, block_slots,
                             diagonal_slots, data, stiffness_velocity):
    """Write ``M - dt D - dt^2 K`` into ``data`` and ``K v`` into ``stiffness_velocity``.

    positions, velocities: (M, 3) float64; the geometry arrays are fem.TetGeometry's; lam,
    mu (Pa), phi, psi (Pa s), kappa (Pa), j_threshold: fem.ElasticParameters; dt: s;
    dof_masses: (3M,) kg; block_slots: (T, 12, 12) int64 CSR slot of entry (3a + i, 3b + j)
    of tet t; diagonal_slots: (3M,) int64; data: (nnz,) float64 overwritten; and
    stiffness_velocity: (M, 3) float64 overwritten with K v (N/s), K the definite stiffness
    (see the module). Returns the number of tets whose stiffness was made definite.

    The blocks are symmetric pairs (A_ba = A_ab^T): the 10 pairs a <= b are computed, each
    written twice. ``K v`` per tet without the blocks: with dF = Fdot (the velocities' F),
    ``(K v)_a = -V Q g_a``, ``Q = dF S+ + mu (B dF + F dF^T F) + lam (F : dF) F
    + kappa (cof : dF) cof``.
    """
    f = np.empty((3, 3))
    fd = np.empty((3, 3))
    s = np.empty((3, 3))
    s_geo = np.empty((3, 3))
    b = np.empty((3, 3))
    cof = np.zeros((3, 3))
    q = np.empty((3, 3))
    g = np.empty((4, 3))
    w = np.empty((4, 3))
    c = np.empty((4, 3))
    sg = np.empty((4, 3))
    wa = np.empty((4, 3))
    wb = np.empty((4, 3))
    bv = np.empty((3, 3))
    data[:] = 0.0
    stiffness_velocity[:, :] = 0.0
    dt2 = dt * dt
    alpha = dt * psi + dt2 * mu
    beta = dt * phi + dt2 * lam
    gamma = dt2 * kappa
    filtered = 0
    for t in range(tets.shape[0]):
        _deformation_gradient(t, positions, tets, inv_rest_edges, f)
        _deformation_gradient(t, velocities, tets, inv_rest_edges, fd)
        _elastic_stress(f, lam, mu, s)
        det = _det3(f)
        active = det < j_threshold and kappa > 0.0
        s_geo[:, :] = s
        if not _symmetric_psd(s):
            _clamp_negative_eigenvalues(s, s_geo)
            filtered += 1
        elif active:
            filtered += 1
        for col in range(3):
            g[0, col] = -(inv_rest_edges[t, 0, col] + inv_rest_edges[t, 1, col]
                          + inv_rest_edges[t, 2, col])
            for k in range(3):
                g[k + 1, col] = inv_rest_edges[t, k, col]
        for r in range(3):
            for col in range(3):
                b[r, col] = f[r, 0] * f[col, 0] + f[r, 1] * f[col, 1] + f[r, 2] * f[col, 2]
        if active:
            _cofactor3(f, cof)
        else:
            cof[:, :] = 0.0  # no inversion term: c_a = 0
        # Q of K v (docstring): dF S+ + mu (B dF + F dF^T F) + lam (F : dF) F + kappa ...
        f_fd = 0.0
        cof_fd = 0.0
        for r in range(3):
            for col in range(3):
                f_fd += f[r, col] * fd[r, col]
                cof_fd += cof[r, col] * fd[r, col]
        for r in range(3):
            for col in range(3):
                value = lam * f_fd * f[r, col] + kappa * cof_fd * cof[r, col]
                for k in range(3):
                    # (F dF^T F)_rc = sum_k F_rk (dF^T F)_kc, (dF^T F)_kc = sum_m dF_mk F_mc
                    ftf = fd[0, k] * f[0, col] + fd[1, k] * f[1, col] + fd[2, k] * f[2, col]
                    value += fd[r, k] * s_geo[k, col] + mu * (b[r, k] * fd[k, col]
                                                              + f[r, k] * ftf)
                q[r, col] = value
        vol = rest_volumes[t]
        for a in range(4):
            ia = tets[t, a]
            for r in range(3):
                w[a, r] = f[r, 0] * g[a, 0] + f[r, 1] * g[a, 1] + f[r, 2] * g[a, 2]
                sg[a, r] = dt2 * vol * (s_geo[r, 0] * g[a, 0] + s_geo[r, 1] * g[a, 1]
                                        + s_geo[r, 2] * g[a, 2])
                c[a, r] = cof[r, 0] * g[a, 0] + cof[r, 1] * g[a, 1] + cof[r, 2] * g[a, 2]
                wa[a, r] = vol * alpha * w[a, r]
                wb[a, r] = vol * beta * w[a, r]
                stiffness_velocity[ia, r] -= vol * (q[r, 0] * g[a, 0] + q[r, 1] * g[a, 1]
                                                    + q[r, 2] * g[a, 2])
        for r in range(3):
            for j in range(3):
                bv[r, j] = vol * alpha * b[r, j]
        cv = vol * gamma  # c is 0 when the inversion term is off
        for a in range(4):
            for bb in range(a, 4):
                gg = g[a, 0] * g[bb, 0] + g[a, 1] * g[bb, 1] + g[a, 2] * g[bb, 2]
                gsg = g[a, 0] * sg[bb, 0] + g[a, 1] * sg[bb, 1] + g[a, 2] * sg[bb, 2]
                for r in range(3):
                    for j in range(3):
                        value = gg * bv[r, j] + wa[bb, r] * w[a, j] + wb[a, r] * w[bb, j]
                        if active:
                            value += cv * c[a, r] * c[bb, j]
                        if r == j:
                            value += gsg
                        data[block_slots[t, 3 * a + r, 3 * bb + j]] += value
                        if bb != a:
                            data[block_slots[t, 3 * bb + j, 3 * a + r]] += value
    for i in range(diagonal_slots.shape[0]):
        data[diagonal_slots[i]] += dof_masses[i]
    return filtered


@njit(cache=True, nogil=True)
def invert_vertex_blocks(data, vertex_block_slots, out):
    """Write the inverse of every vertex's 3 x 3 diagonal block into ``out`` (M, 3, 3).

    vertex_block_slots: (M, 3, 3) int64 CSR slots of the blocks. A block that is not
    positive definite (a driven vertex's is the identity) falls back to the inverse of its
    diagonal (1 where that is not positive). Returns the count of such blocks.
    """
    fallbacks = 0
    m = np.empty((3, 3))
    inv = np.empty((3, 3))
    for v in range(vertex_block_slots.shape[0]):
        for r in range(3):
            for col in range(3):
                m[r, col] = data[vertex_block_slots[v, r, col]]
        det = _det3(m)
        minor = m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]
        if m[0, 0] > 0.0 and minor > 0.0 and det > 0.0:
            _cofactor3(m, inv)  # symmetric: cof(m) / det is the inverse
            for r in range(3):
                for col in range(3):
                    out[v, r, col] = inv[r, col] / det
        else:
            fallbacks += 1
            out[v, :, :] = 0.0
            for r in range(3):
                out[v, r, r] = 1.0 / m[r, r] if m[r, r] > 0.0 else 1.0
    return fallbacks


def has_vertex_blocks(indptr: np.ndarray, indices: np.ndarray) -> bool:
    """Say whether a (3M, 3M) CSR pattern is made of whole 3 x 3 vertex blocks.

    True when the three rows of every vertex hold the same columns, in runs of the three
    coordinates of one vertex (what TangentAssembler builds): block_jacobi_cg needs it.
    """
    lengths = np.diff(indptr)
    if lengths.size % 3 or np.any(lengths % 3):
        return False
    runs = indices.reshape(-1, 3)
    if not (np.all(runs[:, 0] % 3 == 0) and np.all(runs[:, 1] == runs[:, 0] + 1)
            and np.all(runs[:, 2] == runs[:, 0] + 2)):
        return False
    for v in range(lengths.size // 3):
        first = indices[indptr[3 * v]:indptr[3 * v + 1]]
        for i in (1, 2):
            if not np.array_equal(first, indices[indptr[3 * v + i]:indptr[3 * v + i + 1]]):
                return False
    return True


@njit(cache=True, nogil=True, fastmath=FASTMATH)
def _block_matvec(indptr, indices, data, x, out):
    """Write A x into ``out`` for a pattern of whole vertex blocks; return x . A x.

    The three rows of a vertex share their columns: each run of three columns is read once
    and x's three coordinates of that vertex loaded once for the three rows.
    """
    xax = 0.0
    for v in range(indptr.shape[0] // 3):
        s0 = indptr[3 * v]
        s1 = indptr[3 * v + 1]
        s2 = indptr[3 * v + 2]
        y0 = 0.0
        y1 = 0.0
        y2 = 0.0
        for k in range(0, s1 - s0, 3):
            col = indices[s0 + k]
            x0 = x[col]
            x1 = x[col + 1]
            x2 = x[col + 2]
            y0 += data[s0 + k] * x0 + data[s0 + k + 1] * x1 + data[s0 + k + 2] * x2
            y1 += data[s1 + k] * x0 + data[s1 + k + 1] * x1 + data[s1 + k + 2] * x2
            y2 += data[s2 + k] * x0 + data[s2 + k + 1] * x1 + data[s2 + k + 2] * x2
        out[3 * v] = y0
        out[3 * v + 1] = y1
        out[3 * v + 2] = y2
        xax += x[3 * v] * y0 + x[3 * v + 1] * y1 + x[3 * v + 2] * y2
    return xax


@njit(cache=True, nogil=True, fastmath=FASTMATH)
def _update(x, r, p, q, z, alpha, inverse_blocks):
    """Apply x += alpha p, r -= alpha q, z = P^-1 r; return (r . z, r . r)."""
    rz = 0.0
    rr = 0.0
    for v in range(inverse_blocks.shape[0]):
        for i in range(3):
            k = 3 * v + i
            x[k] += alpha * p[k]
            r[k] -= alpha * q[k]
        r0 = r[3 * v]
        r1 = r[3 * v + 1]
        r2 = r[3 * v + 2]
        for i in range(3):
            zi = inverse_blocks[v, i, 0] * r0 + inverse_blocks[v, i, 1] * r1 \
                + inverse_blocks[v, i, 2] * r2
            z[3 * v + i] = zi
        rz += r0 * z[3 * v] + r1 * z[3 * v + 1] + r2 * z[3 * v + 2]
        rr += r0 * r0 + r1 * r1 + r2 * r2
    return rz, rr


@njit(cache=True, nogil=True)
def block_jacobi_cg(indptr, indices, data, inverse_blocks, rhs, x, tolerance, max_iterations):
    """Solve the SPD system A x = rhs by block-Jacobi-preconditioned conjugate gradients.

    indptr, indices, data: CSR of A (3M x 3M) on a pattern of whole vertex blocks
    (has_vertex_blocks); inverse_blocks: (M, 3, 3) inverses of its vertex blocks
    (invert_vertex_blocks); rhs: (3M,); x: (3M,) start value, overwritten with the solution.
    Stops when |r| <= tolerance |rhs|. Returns (iterations, |r| / |rhs|); iterations ==
    max_iterations means not converged (or A not definite along a direction).
    """
    n = rhs.shape[0]
    r = np.empty(n)
    z = np.empty(n)
    p = np.empty(n)
    q = np.empty(n)
    _block_matvec(indptr, indices, data, x, q)
    norm_b = 0.0
    for i in range(n):
        r[i] = rhs[i] - q[i]
        norm_b += rhs[i] * rhs[i]
    norm_b = np.sqrt(norm_b)
    if norm_b == 0.0:
        x[:] = 0.0
        return 0, 0.0
    p[:] = 0.0
    q[:] = 0.0
    rz, rr = _update(x, r, p, q, z, 0.0, inverse_blocks)
    p[:] = z
    limit = (tolerance * norm_b) ** 2
    for iteration in range(max_iterations):
        if rr <= limit:
            return iteration, np.sqrt(rr) / norm_b
        pq = _block_matvec(indptr, indices, data, p, q)
        if not (pq > 0.0):
            return max_iterations, np.sqrt(rr) / norm_b  # not definite here: give up
        rz_new, rr = _update(x, r, p, q, z, rz / pq, inverse_blocks)
        beta = rz_new / rz
        rz = rz_new
        for i in range(n):
            p[i] = z[i] + beta * p[i]
    return max_iterations, np.sqrt(rr) / norm_b


class SystemFactor(NamedTuple):
    """A sparse factor ``Pr A Pc = L U`` of a system, as the arrays :func:`factored_cg` takes.

    lower_*: CSC of L below its unit diagonal; upper_*: CSC of U above its diagonal;
    inverse_diagonal: 1 / diag(U); row_order, column_order: perm_r and perm_c of SuperLU
    (row i of A is row row_order[i] of Pr A; column j of A Pc is column column_order[j] of A).
    """

    lower_indptr: np.ndarray
    lower_indices: np.ndarray
    lower_data: np.ndarray
    upper_indptr: np.ndarray
    upper_indices: np.ndarray
    upper_data: np.ndarray
    inverse_diagonal: np.ndarray
    row_order: np.ndarray
    column_order: np.ndarray

    @property
    def nnz(self) -> int:
        """Return the stored entries of L and U (their diagonals included)."""
        return int(self.lower_data.size + self.upper_data.size + 2 * self.inverse_diagonal.size)


def _off_diagonal(matrix):
    """Return (indptr, indices, data, diagonal) of a square CSC matrix without its diagonal."""
    matrix = scipy.sparse.csc_matrix(matrix)
    columns = np.repeat(np.arange(matrix.shape[1]), np.diff(matrix.indptr))
    on_diagonal = matrix.indices == columns
    diagonal = np.zeros(matrix.shape[0])
    diagonal[columns[on_diagonal]] = matrix.data[on_diagonal]
    keep = ~on_diagonal
    indptr = np.zeros(matrix.shape[1] + 1, dtype=np.int64)
    np.cumsum(np.bincount(columns[keep], minlength=matrix.shape[1]), out=indptr[1:])
    return (indptr, matrix.indices[keep].astype(np.int64),
            matrix.data[keep].astype(np.float64), diagonal)


def factor_system(matrix) -> Optional[SystemFactor]:
    """Return the sparse LU factor of the SPD ``matrix`` (scipy sparse), or None if it fails.

    Symmetric mode with diagonal pivots (no row exchanges: an SPD matrix needs none), the
    minimum-degree ordering of ``A^T + A``. None when SuperLU finds the matrix singular or a
    pivot is not positive and finite (the matrix is not definite, or holds NaN).
    """
    try:
        lu = scipy.sparse.linalg.splu(scipy.sparse.csc_matrix(matrix),
                                      permc_spec='MMD_AT_PLUS_A', diag_pivot_thresh=0.0,
                                      options={'SymmetricMode': True})
    except (RuntimeError, ValueError):
        return None
    lower_indptr, lower_indices, lower_data, _ = _off_diagonal(lu.L)
    upper_indptr, upper_indices, upper_data, diagonal = _off_diagonal(lu.U)
    if not (np.all(np.isfinite(diagonal) & (diagonal > 0.0)) and np.all(np.isfinite(lower_data))
            and np.all(np.isfinite(upper_data))):
        return None
    return SystemFactor(lower_indptr, lower_indices, lower_data, upper_indptr, upper_indices,
                        upper_data,
                        1.0 / diagonal, lu.perm_r.astype(np.int64), lu.perm_c.astype(np.int64))


@njit(cache=True, nogil=True, fastmath=FASTMATH)
def apply_factor(lower_indptr, lower_indices, lower_data, upper_indptr, upper_indices,
                 upper_data, inverse_diagonal, row_order, column_order, r, work, out):
    """Write ``A^-1 r`` into ``out`` for the factor ``Pr A Pc = L U`` (SystemFactor's arrays).

    work: (n,) scratch. Forward substitution with the unit L, back substitution with U,
    both column by column on their CSC parts.
    """
    n = r.shape[0]
    for i in range(n):
        work[row_order[i]] = r[i]
    for j in range(n):
        y = work[j]
        for k in range(lower_indptr[j], lower_indptr[j + 1]):
            work[lower_indices[k]] -= lower_data[k] * y
    for j in range(n - 1, -1, -1):
        y = work[j] * inverse_diagonal[j]
        work[j] = y
        for k in range(upper_indptr[j], upper_indptr[j + 1]):
            work[upper_indices[k]] -= upper_data[k] * y
    for j in range(n):
        out[j] = work[column_order[j]]


@njit(cache=True, nogil=True, fastmath=FASTMATH)
def _factored_update(x, r, p, q, alpha):
    """Apply x += alpha p, r -= alpha q; return r . r."""
    rr = 0.0
    for k in range(x.shape[0]):
        x[k] += alpha * p[k]
        r[k] -= alpha * q[k]
        rr += r[k] * r[k]
    return rr


@njit(cache=True, nogil=True)
def factored_cg(indptr, indices, data, lower_indptr, lower_indices, lower_data, upper_indptr,
                upper_indices, upper_data, inverse_diagonal, row_order, column_order, rhs, x,
                tolerance, max_iterations):
    """Solve the SPD system A x = rhs by CG preconditioned with the factor of a nearby system.

    indptr, indices, data: CSR of A on a pattern of whole vertex blocks; the factor arrays:
    :class:`SystemFactor` of an SPD matrix (any: the closer to A, the fewer iterations);
    rhs, x, tolerance, max_iterations and the result as :func:`block_jacobi_cg`.
    """
    n = rhs.shape[0]
    r = np.empty(n)
    z = np.empty(n)
    p = np.empty(n)
    q = np.empty(n)
    work = np.empty(n)
    _block_matvec(indptr, indices, data, x, q)
    norm_b = 0.0
    rr = 0.0
    for i in range(n):
        r[i] = rhs[i] - q[i]
        norm_b += rhs[i] * rhs[i]
        rr += r[i] * r[i]
    norm_b = np.sqrt(norm_b)
    if norm_b == 0.0:
        x[:] = 0.0
        return 0, 0.0
    limit = (tolerance * norm_b) ** 2
    if rr <= limit:
        return 0, np.sqrt(rr) / norm_b
    apply_factor(lower_indptr, lower_indices, lower_data, upper_indptr, upper_indices,
                 upper_data, inverse_diagonal, row_order, column_order, r, work, z)
    rz = 0.0
    for i in range(n):
        p[i] = z[i]
        rz += r[i] * z[i]
    for iteration in range(max_iterations):
        pq = _block_matvec(indptr, indices, data, p, q)
        if not (pq > 0.0 and rz > 0.0):
            return max_iterations, np.sqrt(rr) / norm_b  # not definite here: give up
        rr = _factored_update(x, r, p, q, rz / pq)
        if rr <= limit:
            return iteration + 1, np.sqrt(rr) / norm_b
        apply_factor(lower_indptr, lower_indices, lower_data, upper_indptr, upper_indices,
                     upper_data, inverse_diagonal, row_order, column_order, r, work, z)
        rz_new = 0.0
        for i in range(n):
            rz_new += r[i] * z[i]
        beta = rz_new / rz
        rz = rz_new
        for i in range(n):
            p[i] = z[i] + beta * p[i]
    return max_iterations, np.sqrt(rr) / norm_b
