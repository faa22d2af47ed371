"""Procedural shapes and the dense-mesh loader: valid inputs load, every defect is named."""

from pathlib import Path

from dftc_ros.core.errors import MeshError
from dftc_ros.core.mesh import shapes
from dftc_ros.core.mesh.mesh_io import load_mesh, load_shape, read_obj, signed_volume
import numpy as np
import pytest

SHARED = Path(__file__).resolve().parents[4] / 'shared' / 'meshes'


def write_obj(path, vertices, faces, extra=''):
    lines = [extra] + [f'v {float(x)!r} {float(y)!r} {float(z)!r}' for x, y, z in vertices]
    lines += ['f ' + ' '.join(str(i + 1) for i in f) for f in faces]
    path.write_text('\n'.join(lines) + '\n')
    return path


def tetrahedron():
    v = np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1]], dtype=float)
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    return v, f


@pytest.mark.parametrize('kind', sorted(shapes.SHAPES))
def test_each_procedural_shape_is_a_valid_closed_outward_body(kind):
    mesh = load_shape(kind)
    assert mesh.repairs == ()  # generators produce clean surfaces, nothing to repair
    assert mesh.volume() > 0
    assert np.all(np.isfinite(mesh.vertices))
    assert 0.05 < mesh.extent < 1.0


def test_shape_volumes_match_analytic_values():
    assert load_shape('box', extents=(0.2, 0.1, 0.1)).volume() == pytest.approx(0.002)
    r = 0.1
    assert load_shape('sphere', radius=r, subdivisions=4).volume() == pytest.approx(
        4 / 3 * np.pi * r ** 3, rel=0.01)
    torus = load_shape('torus', major_radius=0.1, minor_radius=0.03, major_sections=96,
                       minor_sections=48)
    assert torus.volume() == pytest.approx(2 * np.pi ** 2 * 0.1 * 0.03 ** 2, rel=0.01)


def test_unknown_shape_and_bad_parameters_are_named():
    with pytest.raises(MeshError, match='unknown procedural shape'):
        shapes.make_shape('cube')
    with pytest.raises(MeshError, match='bad parameters'):
        shapes.make_shape('sphere', radious=1)
    with pytest.raises(MeshError, match='noise'):
        shapes.make_shape('blob', noise=0.9)


def test_obj_parser_reads_polygons_slashes_and_negative_indices(tmp_path):
    path = tmp_path / 'quad.obj'
    path.write_text('o thing\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\n'
                    'f 1/1/1 2/1/1 3/1/1 4/1/1\nf -4 -2 -1\n')
    vertices, faces = read_obj(path)
    assert vertices.shape == (4, 3)
    assert faces.tolist() == [[0, 1, 2], [0, 2, 3], [0, 2, 3]]


def test_round_trip_through_each_supported_format(tmp_path):
    import trimesh
    source = load_shape('blob', subdivisions=3)
    for suffix in ('.obj', '.stl', '.ply', '.off'):
        path = tmp_path / f'blob{suffix}'
        trimesh.Trimesh(source.vertices, source.faces, process=False).export(path)
        mesh = load_mesh(path)
        assert mesh.faces.shape == source.faces.shape, suffix
        assert mesh.volume() == pytest.approx(source.volume(), rel=1e-5), suffix
    # STL stores separate corners per triangle: the loader must have merged them
    assert any('merged' in r for r in load_mesh(tmp_path / 'blob.stl').repairs)


def test_duplicate_vertices_are_merged_and_order_kept(tmp_path):
    v, f = tetrahedron()
    v2 = np.vstack([v, v[1:2]])  # vertex 4 duplicates vertex 1
    f2 = f.copy()
    f2[3] = [4, 2, 3]
    mesh = load_mesh(write_obj(tmp_path / 'dup.obj', v2, f2))
    np.testing.assert_array_equal(mesh.vertices, v)
    np.testing.assert_array_equal(mesh.faces, f)
    assert mesh.repairs == ('merged 1 duplicate vertices',)


def test_inconsistent_and_inward_winding_are_fixed(tmp_path):
    v, f = tetrahedron()
    flipped_one = f.copy()
    flipped_one[2] = flipped_one[2, ::-1]
    blob = load_shape('blob', subdivisions=3)
    scrambled = blob.faces.copy()
    scrambled[::3] = scrambled[::3, ::-1]
    fixed = load_mesh(write_obj(tmp_path / 'scrambled.obj', blob.vertices, scrambled))
    assert fixed.volume() == pytest.approx(blob.volume())
    np.testing.assert_array_equal(fixed.vertices, blob.vertices)
    mesh = load_mesh(write_obj(tmp_path / 'wind.obj', v, flipped_one))
    assert 'made triangle winding consistent' in mesh.repairs
    assert mesh.volume() > 0
    inward = load_mesh(write_obj(tmp_path / 'inward.obj', v, f[:, ::-1]))
    assert inward.repairs == ('flipped inward winding to outward',)
    assert signed_volume(inward.vertices, inward.faces) > 0


def test_open_mesh_is_refused_naming_the_file(tmp_path):
    v, f = tetrahedron()
    path = write_obj(tmp_path / 'open.obj', v, np.vstack([f[:3], f[:1]]))
    with pytest.raises(MeshError, match=r'open\.obj.*') as info:
        load_mesh(path)
    assert 'not watertight' in str(info.value) or 'degenerate' in str(info.value)
    sphere = load_shape('sphere', subdivisions=2)
    path = write_obj(tmp_path / 'open2.obj', sphere.vertices, sphere.faces[1:])
    with pytest.raises(MeshError, match='not watertight: 3 boundary edges'):
        load_mesh(path, repair=False)
    closed = load_mesh(path)   # a one-triangle hole is small: closed and reported
    assert closed.faces.shape[0] == sphere.faces.shape[0]
    assert any('closed 1 holes' in r for r in closed.repairs)


def test_nan_coordinates_are_refused(tmp_path):
    v, f = tetrahedron()
    v[2, 1] = np.nan
    with pytest.raises(MeshError, match='non-finite coordinates.*vertex 2'):
        load_mesh(write_obj(tmp_path / 'nan.obj', v, f))


def test_missing_unsupported_corrupted_and_empty_files(tmp_path):
    with pytest.raises(MeshError, match='does not exist'):
        load_mesh(tmp_path / 'missing.obj')
    (tmp_path / 'mesh.dae').write_text('<xml/>')
    with pytest.raises(MeshError, match="unsupported format '.dae'"):
        load_mesh(tmp_path / 'mesh.dae')
    (tmp_path / 'bad.obj').write_text('v 0 0 zero\n')
    with pytest.raises(MeshError, match='line 1: vertex record'):
        load_mesh(tmp_path / 'bad.obj')
    (tmp_path / 'bad.stl').write_bytes(b'solid x\nfacet normal nonsense\n')
    with pytest.raises(MeshError, match=r'bad\.stl'):
        load_mesh(tmp_path / 'bad.stl')
    (tmp_path / 'empty.obj').write_text('# nothing\n')
    with pytest.raises(MeshError, match='holds no triangles'):
        load_mesh(tmp_path / 'empty.obj')


def test_two_bodies_degenerate_faces_and_scale_are_refused(tmp_path):
    v, f = tetrahedron()
    two = write_obj(tmp_path / 'two.obj', np.vstack([v, v + 0.5]), np.vstack([f, f + 4]))
    with pytest.raises(MeshError, match='2 separate bodies'):
        load_mesh(two)
    flat = v.copy()
    flat[3] = [0.05, 0.05, 0.0]  # apex in the base plane: every face touching it is fine,
    with pytest.raises(MeshError, match='encloses no volume|degenerate'):
        load_mesh(write_obj(tmp_path / 'flat.obj', flat, f))
    degenerate = np.vstack([v, [[0.05, 0, 0]]])  # a point on edge 0-1
    faces = np.array([[0, 2, 4], [4, 2, 1], [0, 4, 3], [4, 1, 3], [0, 3, 2], [1, 2, 3],
                      [0, 4, 1]])
    with pytest.raises(MeshError):
        load_mesh(write_obj(tmp_path / 'degenerate.obj', degenerate, faces))
    with pytest.raises(MeshError, match='outside the sane range'):
        load_mesh(write_obj(tmp_path / 'mm.obj', v * 1e4, f))
    assert load_mesh(write_obj(tmp_path / 'mm2.obj', v * 1e3, f), scale=1e-3).extent == \
        pytest.approx(0.1)


@pytest.mark.shared_meshes
@pytest.mark.skipif(not SHARED.is_dir(), reason='shared bunny/dragon models absent')
@pytest.mark.parametrize('name', ['bunny-1500', 'bunny-5000', 'dragon-1500', 'dragon-5000'])
def test_shared_models_and_their_textured_versions_load(name):
    clean = load_mesh(SHARED / f'{name}.obj')
    textured = load_mesh(SHARED / f'{name}-textured.obj')  # texture coords, groups, no Pillow
    assert clean.faces.shape == textured.faces.shape
    assert textured.volume() == pytest.approx(clean.volume(), rel=1e-4)
    assert clean.repairs == ()
