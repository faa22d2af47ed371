"""Structured box meshes: conforming, positive, and isotropic in bending (issue 9, 4c)."""

from dftc_ros.core.coarse.coarse import boundary_faces, tet_radius_ratio, tet_signed_volumes
from dftc_ros.core.coarse.tet_grid import box_tet_mesh, SPLITS
from dftc_ros.core.physics.fem import (elastic_parameters, lumped_masses, prepare_tets,
                                       TangentAssembler)
from dftc_ros.core.physics.material import Material
import numpy as np
import pytest
import scipy.linalg
import scipy.sparse.linalg

MATERIAL = Material(youngs_modulus=1e5, poisson_ratio=0.3, density=1000.0)


@pytest.mark.parametrize('split', sorted(SPLITS))
def test_split_is_conforming_positive_and_well_shaped(split):
    cells = (3, 4, 2)
    size = (0.3, 0.4, 0.2)
    vertices, tets = box_tet_mesh(size, cells, split=split)
    assert tets.shape[0] == SPLITS[split] * np.prod(cells)
    volumes = tet_signed_volumes(vertices, tets)
    assert np.all(volumes > 0)
    assert volumes.sum() == pytest.approx(np.prod(size))
    assert tet_radius_ratio(vertices, tets).min() > 0.7
    # conforming: the boundary is the box's surface, two triangles per boundary square
    squares = 2 * (cells[0] * cells[1] + cells[1] * cells[2] + cells[0] * cells[2])
    assert boundary_faces(tets).shape[0] == 2 * squares


def cantilever(cells, split):
    """Return (sideways / vertical tip deflection, relative split of the two bending modes)."""
    length = 0.1
    width = length * cells[1] / cells[0]
    rest, tets = box_tet_mesh((length, width, width), cells, (0.0, -width / 2, -width / 2),
                              split=split)
    geometry = prepare_tets(rest, tets)
    assembler = TangentAssembler(geometry, rest.shape[0])
    data, _, _ = assembler.assemble(rest, np.zeros_like(rest), elastic_parameters(MATERIAL),
                                    project=False)
    stiffness = -assembler.matrix(data).tocsc()
    clamped = np.flatnonzero(rest[:, 0] < 1e-12)
    free = np.setdiff1d(np.arange(3 * rest.shape[0]),
                        (3 * clamped[:, None] + np.arange(3)).ravel())
    k_free = stiffness[free][:, free]
    tip = np.flatnonzero(rest[:, 0] > length - 1e-12)
    load = np.zeros(3 * rest.shape[0])
    load[3 * tip + 2] = -1e-3 / tip.size
    u = np.zeros(3 * rest.shape[0])
    u[free] = scipy.sparse.linalg.spsolve(k_free, load[free])
    tip_u = u.reshape(-1, 3)[tip].mean(axis=0)
    masses = np.repeat(lumped_masses(geometry, MATERIAL.density, rest.shape[0]), 3)[free]
    eigen = scipy.linalg.eigh(k_free.toarray(), np.diag(masses), eigvals_only=True,
                              subset_by_index=[0, 1])
    first, second = np.sqrt(eigen)
    return abs(tip_u[1] / tip_u[2]), second / first - 1.0


@pytest.mark.parametrize('cells, sideways, modes', [
    ((10, 1, 1), 0.04, 0.05), ((10, 2, 2), 1e-9, 1e-9), ((12, 3, 3), 0.002, 0.002)])
def test_square_cantilever_bends_straight_with_degenerate_modes(cells, sideways, modes):
    side, split = cantilever(cells, 'five')
    assert side < sideways
    assert split < modes


def test_single_diagonal_split_is_the_anisotropic_one():
    # the regression the symmetric split fixes: 24 % sideways, modes 27 % apart
    side, split = cantilever((10, 1, 1), 'uniform')
    assert side > 0.15 and split > 0.15
