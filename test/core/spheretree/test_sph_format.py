from dftc_ros.core.errors import DftcError
from dftc_ros.core.spheretree import sph_format
from dftc_ros.core.spheretree.layout import tree_from_levels, validate_tree
import numpy as np
import pytest
from spheretree_support import SHARED, SHARED_MODELS


def _small_tree():
    rng = np.random.default_rng(0)
    centers = [rng.normal(size=(1, 3)), rng.normal(size=(3, 3)), rng.normal(size=(5, 3))]
    radii = [rng.uniform(0.5, 1.0, 1), rng.uniform(0.1, 0.5, 3), rng.uniform(0.05, 0.1, 5)]
    parents = [np.array([-1]), np.array([0, 0, 0]), np.array([0, 2, 2, 0, 1])]
    return tree_from_levels(centers, radii, parents)


def test_round_trip_keeps_every_sphere_and_the_structure(tmp_path):
    tree = _small_tree()
    sph = sph_format.tree_to_sph(tree, branch=4, trailer='Evaluation :\n\tLevel 0')
    assert sph.levels == 3 and sph.centers.shape[0] == 1 + 4 + 16
    path = tmp_path / 't.sph'
    sph_format.write_sph(path, sph)
    back = sph_format.read_sph(path)
    assert back.trailer == 'Evaluation :\n\tLevel 0'
    again = sph_format.sph_to_tree(back)
    validate_tree(again, require_associations=False)
    assert np.allclose(again.rest_centers, tree.rest_centers, rtol=1e-9, atol=0)
    assert np.allclose(again.rest_radii, tree.rest_radii, rtol=1e-9, atol=0)
    for name in ('level', 'level_offsets', 'parent', 'first_child', 'child_count'):
        assert np.array_equal(getattr(again, name), getattr(tree, name)), name


def test_first_child_of_slot_i_is_at_i_times_branch_plus_one():
    tree = _small_tree()
    sph = sph_format.tree_to_sph(tree, branch=4)
    for i in range(tree.sphere_count):
        if tree.child_count[i] == 0:
            continue
        slot = int(np.flatnonzero(np.all(sph.centers == tree.rest_centers[i], axis=1))[0])
        first = tree.first_child[i]
        assert np.array_equal(sph.centers[slot * 4 + 1], tree.rest_centers[first])


def test_too_many_children_and_malformed_files_are_refused(tmp_path):
    with pytest.raises(DftcError, match='children'):
        sph_format.tree_to_sph(_small_tree(), branch=2)
    bad = tmp_path / 'bad.sph'
    bad.write_text('2 4\n0 0 0 1 1\n0 0 0\n')
    with pytest.raises(DftcError, match='rows'):
        sph_format.read_sph(bad)
    bad.write_text('x y\n')
    with pytest.raises(DftcError, match='line 1'):
        sph_format.read_sph(bad)
    bad.write_text('2 2\n0 0 0 1 1\n0 0 zero 1 1\n1 1 1 1 1\n')
    with pytest.raises(DftcError, match='line 3'):
        sph_format.read_sph(bad)


@pytest.mark.shared_meshes
@pytest.mark.skipif(not SHARED.is_dir(), reason='shared bunny/dragon models absent')
@pytest.mark.parametrize('name', SHARED_MODELS)
def test_toolkit_files_read(name):
    sph = sph_format.read_sph(SHARED / f'{name}.sph')
    assert (sph.levels, sph.branch) == (4, 8)
    assert 'Evaluation' in sph.trailer
    tree = sph_format.sph_to_tree(sph)
    validate_tree(tree, require_associations=False)
    counts = np.diff(tree.level_offsets)
    # the toolkit prints the sphere count of every level in its evaluation; it wrote radii
    # with 6 decimals, so a tiny sphere may read back as r = 0, which counts as empty here
    printed = [int(line.split(':')[1]) for line in sph.trailer.splitlines()
               if line.strip().startswith('Num')]
    first = 0
    for level, count in enumerate(counts):
        slots = sph.radii[first:first + 8 ** level]
        assert printed[level] - np.sum(slots == 0) <= count <= printed[level]
        first += 8 ** level
