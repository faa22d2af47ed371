"""Offline preparation: stages are cached by content and reloaded identically."""

from dftc_ros.core.prepare import prepare_object, PreparedCache
from dftc_ros.core.scene import scene_from_mapping
import numpy as np


def blob_spec(**shape):
    params = {'type': 'blob', 'radius': 0.05, 'seed': 3, 'subdivisions': 3}
    params.update(shape)
    raw = {'objects': [{'name': 'a', 'shape': params, 'coarse': {'target_faces': 200}}]}
    return scene_from_mapping(raw).objects[0]


def test_second_preparation_hits_the_cache_and_returns_the_same_arrays(tmp_path):
    cache = PreparedCache(tmp_path)
    first = prepare_object(blob_spec(), needs_tree=False, cache=cache)
    assert not any(s.cache_hit for s in first.stages.values())
    second = prepare_object(blob_spec(), needs_tree=False, cache=cache)
    assert all(s.cache_hit for s in second.stages.values())
    np.testing.assert_array_equal(first.coarse.tets, second.coarse.tets)
    np.testing.assert_array_equal(first.dense.vertices, second.dense.vertices)
    assert first.coarse.min_radius_ratio == second.coarse.min_radius_ratio


def test_changed_inputs_miss_the_cache(tmp_path):
    cache = PreparedCache(tmp_path)
    prepare_object(blob_spec(), needs_tree=False, cache=cache)
    other = prepare_object(blob_spec(seed=4), needs_tree=False, cache=cache)
    assert not other.stages['dense'].cache_hit


def test_mesh_file_key_follows_content_not_name(tmp_path):
    from dftc_ros.core.mesh.mesh_io import load_shape
    import trimesh

    mesh = load_shape('sphere', subdivisions=2)
    path = tmp_path / 'ball.obj'
    trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).export(path)
    raw = {'objects': [{'name': 'a', 'mesh': str(path), 'coarse': {'target_faces': 100}}]}
    spec = scene_from_mapping(raw).objects[0]
    cache = PreparedCache(tmp_path / 'cache')
    prepare_object(spec, needs_tree=False, cache=cache)
    assert prepare_object(spec, needs_tree=False, cache=cache).stages['dense'].cache_hit
    trimesh.Trimesh(mesh.vertices * 1.1, mesh.faces, process=False).export(path)
    assert not prepare_object(spec, needs_tree=False, cache=cache).stages['dense'].cache_hit


def test_corrupted_cache_entry_is_rebuilt(tmp_path):
    cache = PreparedCache(tmp_path)
    prepare_object(blob_spec(), needs_tree=False, cache=cache)
    for entry in tmp_path.glob('coarse-*.npz'):
        entry.write_bytes(b'not an npz file')
    again = prepare_object(blob_spec(), needs_tree=False, cache=cache)
    assert not again.stages['coarse'].cache_hit
    assert prepare_object(blob_spec(), needs_tree=False, cache=cache).stages['coarse'].cache_hit
