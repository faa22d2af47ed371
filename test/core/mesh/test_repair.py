"""Open and multi-shell meshes: small holes closed, disjoint shells kept, the rest refused."""

from dftc_ros.core.errors import MeshError
from dftc_ros.core.mesh.mesh_io import signed_volume, validate_surface
from dftc_ros.core.mesh.repair import boundary_loops, load_for_tree, prepare_surface
from dftc_ros.core.mesh.shapes import make_shape
import numpy as np
import pytest


def _blob():
    return make_shape('blob')


def _write_obj(path, vertices, faces):
    lines = [f'v {x} {y} {z}' for x, y, z in vertices]
    lines += [f'f {a + 1} {b + 1} {c + 1}' for a, b, c in faces]
    path.write_text('\n'.join(lines) + '\n')


def test_a_small_hole_is_closed_and_reported():
    v, f = _blob()
    hole = np.any(f == 0, axis=1)          # remove the one-ring of vertex 0
    opened = f[~hole]
    with pytest.raises(MeshError, match='not watertight'):
        validate_surface(v, opened, 'scan.obj')
    loops = boundary_loops(opened)
    assert len(loops) == 1 and loops[0].shape[0] == int(hole.sum())
    dense = prepare_surface(v, opened, 'scan.obj')
    assert any('closed 1 holes of this file' in r for r in dense.repairs)
    assert signed_volume(dense.vertices, dense.faces) == pytest.approx(
        signed_volume(v, f), rel=0.01)


def _top_cut(v, f):
    return f[v[f].mean(axis=1)[:, 2] < 0.3 * v[:, 2].max()]   # the top cut away


def test_a_large_hole_without_the_repair_library_is_refused_with_the_fix(monkeypatch):
    from dftc_ros.core.mesh import repair

    monkeypatch.setattr(repair, 'meshfix_available', lambda: False)
    v, f = _blob()
    with pytest.raises(MeshError) as info:
        prepare_surface(v, _top_cut(v, f), 'scan.obj')
    text = str(info.value)
    assert 'scan.obj' in text and 'open surface' in text and 'this file' in text
    assert 'Close Holes' in text and 'dftc_ros[repair]' in text


def test_a_large_hole_is_closed_by_meshfix_into_a_valid_solid():
    pytest.importorskip('pymeshfix')
    v, f = _blob()
    opened = _top_cut(v, f)
    dense = prepare_surface(v, opened, 'scan.obj')
    note = [r for r in dense.repairs if 'MeshFix' in r]
    assert len(note) == 1 and 'closed 1 holes' in note[0]
    validate_surface(dense.vertices, dense.faces, 'again')   # closed, manifold, outward
    # the patch spans the cut: the solid keeps most of the blob's volume, and no more
    assert 0.5 * signed_volume(v, f) < dense.volume() < 1.02 * signed_volume(v, f)


def test_a_large_hole_in_one_of_several_shells_is_refused():
    pytest.importorskip('pymeshfix')
    v, f = _blob()
    width = np.ptp(v[:, 0])
    two_v = np.concatenate([v, v + [2.0 * width, 0, 0]])
    two_f = np.concatenate([_top_cut(v, f), f + v.shape[0]])
    with pytest.raises(MeshError, match='several shells'):
        prepare_surface(two_v, two_f, 'two.obj', several_shells=True)


def test_disjoint_shells_make_one_tree_input_and_overlapping_ones_are_refused(tmp_path):
    v, f = _blob()
    width = np.ptp(v[:, 0])
    apart = np.concatenate([v, v + [2.0 * width, 0, 0]]) * 1000.0   # millimetres: any unit
    faces = np.concatenate([f, f + v.shape[0]])
    path = tmp_path / 'two.obj'
    _write_obj(path, apart, faces)
    dense = load_for_tree(path)
    assert dense.faces.shape[0] == 2 * f.shape[0]
    assert any('2 separate closed shells' in r for r in dense.repairs)
    with pytest.raises(MeshError, match='separate bodies'):
        validate_surface(apart / 1000.0, faces, 'two.obj')      # a scene object: one body
    overlapping = np.concatenate([v, v + [0.3 * width, 0, 0]])
    with pytest.raises(MeshError, match='shells that overlap'):
        prepare_surface(overlapping, faces, 'two.obj', several_shells=True)


def test_holes_meeting_at_a_vertex_are_closed_by_meshfix():
    pytest.importorskip('pymeshfix')
    v, f = _blob()
    a = 0
    shares_one = [i for i in range(1, f.shape[0])
                  if len(set(f[i]) & set(f[a])) == 1]
    b = shares_one[0]
    opened = np.delete(f, [a, b], axis=0)   # two triangular holes touching at one vertex
    with pytest.raises(ValueError, match='starts two boundary edges'):
        boundary_loops(opened)
    dense = prepare_surface(v, opened, 'scan.obj')
    assert any('meeting at vertices' in r and 'MeshFix' in r for r in dense.repairs)
    validate_surface(dense.vertices, dense.faces, 'again')
    assert dense.volume() == pytest.approx(signed_volume(v, f), rel=0.01)


def test_meshfix_closes_a_hole_without_printing_its_stray_warnings(capfd):
    pytest.importorskip('pymeshfix')
    from dftc_ros.core.mesh.repair import meshfix_close
    import trimesh

    box = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    vertices, faces = meshfix_close(box.vertices, box.faces[2:])   # one side opened
    assert boundary_loops(faces) == [] and faces.shape[0] >= 12
    # the library wrote "could not fix everything" to the C stderr for this closed result
    assert capfd.readouterr() == ('', '')
