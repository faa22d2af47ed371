from dftc_ros.core.coarse import steering
from dftc_ros.core.spheretree import build, update
from dftc_ros.core.spheretree.coverage import coverage, sample_positions, surface_samples
import numpy as np
import pytest
from reference import naive_spheretree
from scipy.spatial.transform import Rotation
from spheretree_support import QUICK


@pytest.fixture(scope='module')
def scene(objects):
    """Build a blob with its coarse model, rigid links, barycentric embedding and tree."""
    dense, coarse = objects('blob')
    tree = build.build_sphere_tree(dense.vertices, dense.faces, coarse.vertices, QUICK)
    links = steering.bind_rigid_links(dense.vertices, coarse.vertices, coarse.surface_vertices)
    embedding = steering.bind_barycentric(dense.vertices, coarse.vertices, coarse.tets)
    return dense, coarse, tree, links, embedding


def _smooth_field(points, rng, amplitude):
    """Return a random smooth displacement field: a few long-wave sinusoids plus a bend."""
    out = np.zeros_like(points)
    size = np.ptp(points, axis=0).max()
    for _ in range(4):
        k = rng.normal(size=3) * 2.0 / size
        direction = rng.normal(size=3)
        out += np.sin(points @ k + rng.uniform(0, 2 * np.pi))[:, None] * direction
    out *= amplitude * size / np.abs(out).max()
    bend = rng.uniform(-1.0, 1.0) / size
    out[:, 2] += bend * points[:, 0] ** 2
    return out


def _updated(binding, kernel, coarse_positions):
    s = binding.rest_radii.shape[0]
    centers, radii = np.empty((s, 3)), np.empty(s)
    kernel(binding, np.ascontiguousarray(coarse_positions), centers, radii)
    return centers, radii


def test_heuristic_matches_the_reference(scene):
    _, coarse, tree, _, _ = scene
    rng = np.random.default_rng(4)
    moved = coarse.vertices + _smooth_field(coarse.vertices, rng, 0.1)
    for weights in update.HEURISTIC_WEIGHTS:
        b = update.bind_heuristic(tree, coarse.vertices, weights)
        centers, radii = _updated(b, update.update_heuristic, moved)
        assoc = [b.assoc_vertices[b.assoc_start[s]:b.assoc_start[s + 1]]
                 for s in range(tree.sphere_count)]
        w = [b.assoc_weight[b.assoc_start[s]:b.assoc_start[s + 1]]
             for s in range(tree.sphere_count)]
        ref_c, ref_r = naive_spheretree.heuristic_update(tree.rest_centers, tree.rest_radii,
                                                         assoc, w, coarse.vertices, moved)
        assert np.allclose(centers, ref_c, atol=1e-12)
        assert np.allclose(radii, ref_r, atol=1e-12)


def test_both_variants_move_spheres_rigidly_under_rigid_motion(scene):
    dense, coarse, tree, links, _ = scene
    rotation = Rotation.from_euler('xyz', [0.7, -1.1, 2.3]).as_matrix()
    shift = np.array([0.3, -0.2, 0.15])
    moved = coarse.vertices @ rotation.T + shift
    expected = tree.rest_centers @ rotation.T + shift
    heuristic = update.bind_heuristic(tree, coarse.vertices, 'affine')
    conservative = update.bind_conservative(tree, dense.vertices, dense.faces, coarse.vertices,
                                            coarse.surface_vertices, links)
    for binding, kernel in ((heuristic, update.update_heuristic),
                            (conservative, update.update_conservative)):
        centers, radii = _updated(binding, kernel, moved)
        assert np.allclose(centers, expected, atol=1e-12)
        assert np.allclose(radii, tree.rest_radii, rtol=1e-9, atol=1e-13)
        centers, radii = _updated(binding, kernel, coarse.vertices)  # rest: nothing moves
        assert np.allclose(centers, tree.rest_centers, atol=1e-13)
        assert np.allclose(radii, tree.rest_radii, atol=1e-13)


def test_the_papers_plain_mean_is_rigid_only_for_translations(scene):
    _, coarse, tree, _, _ = scene
    b = update.bind_heuristic(tree, coarse.vertices, 'mean')
    centers, radii = _updated(b, update.update_heuristic, coarse.vertices + [0.1, 0.2, -0.3])
    assert np.allclose(centers, tree.rest_centers + [0.1, 0.2, -0.3], atol=1e-12)
    assert np.allclose(radii, tree.rest_radii, rtol=1e-12)
    rotation = Rotation.from_euler('z', 1.0).as_matrix()
    centers, _ = _updated(b, update.update_heuristic, coarse.vertices @ rotation.T)
    off = np.linalg.norm(centers - tree.rest_centers @ rotation.T, axis=1)
    assert off.max() > 1e-4  # a centre away from its V_i centroid drifts


@pytest.mark.parametrize('amplitude', [0.05, 0.2])
@pytest.mark.parametrize('steer', ['links', 'barycentric'])
def test_conservative_update_keeps_covering_the_steered_surface(scene, steer, amplitude):
    dense, coarse, tree, links, embedding = scene
    steered = links if steer == 'links' else embedding
    binding = update.bind_conservative(tree, dense.vertices, dense.faces, coarse.vertices,
                                       coarse.surface_vertices, steered)
    samples = surface_samples(dense.vertices, dense.faces, 30000)
    rng = np.random.default_rng(int(amplitude * 100) + len(steer))
    worst_heuristic = 0.0
    heuristic = update.bind_heuristic(tree, coarse.vertices)
    for _ in range(4):
        moved = coarse.vertices + _smooth_field(coarse.vertices, rng, amplitude)
        if steer == 'links':
            dense_now, _ = steering.steer_rigid_links(links, moved)
        else:
            dense_now = steering.steer_embedded(embedding, moved)
            dense_now = dense_now[0] if isinstance(dense_now, tuple) else dense_now
        points = sample_positions(samples, dense_now, dense.faces)
        centers, radii = _updated(binding, update.update_conservative, moved)
        h_centers, h_radii = _updated(heuristic, update.update_heuristic, moved)
        for level in range(tree.depth + 1):
            a, b = tree.level_offsets[level], tree.level_offsets[level + 1]
            result = coverage(points, centers[a:b], radii[a:b])
            assert result.outside_fraction == 0.0, (level, result)
            worst_heuristic = max(worst_heuristic,
                                  coverage(points, h_centers[a:b], h_radii[a:b]).worst_outside)
    if amplitude >= 0.2:  # the heuristic is not a guarantee: big smooth deformations break it
        assert worst_heuristic > 0.0


def test_wrappers_refuse_wrong_arrays(scene):
    _, coarse, tree, _, _ = scene
    b = update.bind_heuristic(tree, coarse.vertices)
    s = tree.sphere_count
    with pytest.raises(TypeError):
        update.update_heuristic(b, coarse.vertices.astype(np.float32), np.empty((s, 3)),
                                np.empty(s))
    with pytest.raises(ValueError, match='out_radii'):
        update.update_heuristic(b, np.ascontiguousarray(coarse.vertices), np.empty((s, 3)),
                                np.empty(s + 1))
