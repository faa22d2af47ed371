"""Lattice coarse models: no slivers on any closed mesh, one body, steerable, fast to step."""

from dftc_ros.core.coarse.coarse import (boundary_faces, build_coarse_model, build_tetgen,
                                         coarse_quality, CoarseParams, lattice_cells_for,
                                         tet_radius_ratio,
                                         tet_signed_volumes)
from dftc_ros.core.coarse.lattice import _fix_critical, SNAP_MIN_RADIUS_RATIO
from dftc_ros.core.coarse.quality import step_against_regular
from dftc_ros.core.coarse.steering import (bind_barycentric, bind_rigid_links, steer_embedded,
                                           steer_rigid_links)
from dftc_ros.core.mesh import shapes
from dftc_ros.core.mesh.mesh_io import load_mesh, load_shape, shared_mesh_folder
import numpy as np
import pytest
import scipy.sparse
import scipy.sparse.csgraph

SHARED = shared_mesh_folder()
THIN = {'plate': ('box', {'extents': (0.1, 0.1, 0.001), 'resolution': 0.01}),
        'thin_torus': ('torus', {'major_radius': 0.05, 'minor_radius': 0.002,
                                 'major_sections': 64, 'minor_sections': 12})}


def face_components(tets):
    """Count the groups of tets connected through shared faces."""
    faces = np.sort(tets[:, [[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]]].reshape(-1, 3), axis=1)
    _, inverse = np.unique(faces, axis=0, return_inverse=True)
    owner = np.repeat(np.arange(tets.shape[0]), 4)
    incidence = scipy.sparse.csr_matrix((np.ones(owner.size), (owner, inverse.reshape(-1))))
    count, _ = scipy.sparse.csgraph.connected_components(incidence @ incidence.T)
    return count


def check_lattice(model, dense, min_ratio=SNAP_MIN_RADIUS_RATIO):
    volumes = tet_signed_volumes(model.vertices, model.tets)
    assert np.all(volumes > 0)
    assert tet_radius_ratio(model.vertices, model.tets).min() >= min_ratio - 1e-9
    assert model.min_radius_ratio >= 0.1
    k = model.surface_vertices.shape[0]
    boundary = boundary_faces(model.tets)
    np.testing.assert_array_equal(np.unique(boundary), np.arange(k))
    np.testing.assert_array_equal(np.unique(model.tets), np.arange(model.vertices.shape[0]))
    edges = np.sort(boundary[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert np.all(counts == 2)  # closed 2-manifold boundary: cells meet through full faces
    assert face_components(model.tets) == 1
    assert volumes.sum() * model.density_scale == pytest.approx(dense.volume())
    # the lattice's box is the dense box within a cell (snapping may pull it in a little)
    h = float(np.ptp(dense.vertices, axis=0).max()) / lattice_cells_for(dense, CoarseParams())
    lo, hi = model.vertices.min(axis=0), model.vertices.max(axis=0)
    np.testing.assert_allclose(lo, dense.vertices.min(axis=0), atol=h)
    np.testing.assert_allclose(hi, dense.vertices.max(axis=0), atol=h)


@pytest.mark.parametrize('kind', sorted(shapes.SHAPES))
def test_each_shape_gets_a_sliver_free_lattice(kind):
    dense = load_shape(kind)
    model = build_coarse_model(dense)
    check_lattice(model, dense)
    # the predicted stable explicit step is within 2x of a regular lattice of as many vertices
    assert step_against_regular(model).ratio >= 0.5


@pytest.mark.parametrize('name', sorted(THIN))
def test_thin_parts_survive_where_tetgen_slivers(name):
    kind, params = THIN[name]
    dense = load_shape(kind, **params)
    model = build_coarse_model(dense)
    check_lattice(model, dense)
    assert step_against_regular(model).ratio >= 0.5
    quality = coarse_quality(model)
    assert quality['tets'] == model.tets.shape[0] and quality['min_radius_ratio'] >= 0.3
    if name == 'thin_torus':
        tetgen = build_tetgen(dense, CoarseParams(method='tetgen'))
        assert tetgen.min_radius_ratio < 0.01  # what the lattice replaces
        assert step_against_regular(tetgen).ratio < 0.2


def test_a_box_on_the_grid_is_meshed_exactly():
    dense = load_shape('box', extents=(0.12, 0.12, 0.06), resolution=0.015)
    model = build_coarse_model(dense, CoarseParams(cells=12))
    # 12 x 12 x 6 cells; the box corners that are the apex of a lone corner tet lose it
    assert 5 * 12 * 12 * 6 - 8 <= model.tets.shape[0] < 5 * 12 * 12 * 6
    assert model.min_radius_ratio == pytest.approx(0.732, abs=1e-3)
    assert model.density_scale == pytest.approx(1.0, rel=0.01)
    np.testing.assert_allclose(model.vertices.min(axis=0), dense.vertices.min(axis=0),
                               atol=1e-12)


def test_cells_meeting_at_an_edge_or_corner_are_joined_through_faces():
    for second in ((1, 1, 0), (1, 1, 1)):
        grid = np.zeros((4, 4, 4), dtype=bool)
        grid[1, 1, 1] = True
        grid[tuple(np.add((1, 1, 1), second))] = True
        assert _fix_critical(grid) >= 1
        cells = np.argwhere(grid)
        # face-connected now, and no new critical configuration left
        assert _fix_critical(grid.copy()) == 0
        adjacency = (np.abs(cells[:, None] - cells[None]).sum(axis=2) == 1)
        count, _ = scipy.sparse.csgraph.connected_components(adjacency)
        assert count == 1


@pytest.mark.parametrize('snap', [False, True])
def test_dense_mesh_follows_a_lattice_by_links_and_embedding(snap):
    dense = load_shape('torus')
    model = build_coarse_model(dense, CoarseParams(snap=snap))
    embedding = bind_barycentric(dense.vertices, model.vertices, model.tets)
    if snap:  # the snapped boundary cuts chords: vertices just outside extrapolate a little
        assert embedding.inside.mean() > 0.5 and embedding.weights.min() > -0.25
    else:  # the unsnapped lattice holds every dense vertex
        assert embedding.inside.all()
    links = bind_rigid_links(dense.vertices, model.vertices, model.surface_vertices)
    rotation = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    moved = model.vertices @ rotation.T + 0.01
    np.testing.assert_allclose(steer_embedded(embedding, moved),
                               dense.vertices @ rotation.T + 0.01, atol=1e-12)
    steered, degenerate = steer_rigid_links(links, moved)
    assert degenerate == 0
    np.testing.assert_allclose(steered, dense.vertices @ rotation.T + 0.01, atol=1e-12)


@pytest.mark.shared_meshes
@pytest.mark.skipif(not SHARED.is_dir(), reason='shared bunny/dragon models absent')
@pytest.mark.parametrize('name, scale', [('bunny-5000', 1.0), ('dragon-5000', 0.2)])
def test_shared_models_get_sliver_free_lattices(name, scale):
    dense = load_mesh(SHARED / f'{name}.obj', scale=scale)
    model = build_coarse_model(dense)
    check_lattice(model, dense)
    assert step_against_regular(model).ratio >= 0.5


def test_the_tet_check_never_refuses_a_lattice():
    # the strictest threshold the parameters allow: snapping stops short of it
    dense = load_shape('torus', minor_radius=0.01)
    model = build_coarse_model(dense, CoarseParams(min_radius_ratio=0.5))
    assert model.min_radius_ratio >= 0.5
    check_lattice(model, dense, min_ratio=0.5)
