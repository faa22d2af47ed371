"""``dftc bench scale`` and the whole-query overshoot of ``dftc bench collision`` end to end."""

import argparse

from dftc_ros.bench import collision, scale
import yaml

BLOB = {'kind': 'deformable',
        'shape': {'type': 'blob', 'radius': 0.03, 'noise': 0.2, 'seed': 7, 'subdivisions': 3},
        'material': {'youngs_modulus': 3.0e4, 'poisson_ratio': 0.3, 'density': 1000.0,
                     'damping_psi': 2.0},
        'coarse': {'target_faces': 120},
        'sphere_tree': {'method': 'kmeans', 'branching': 8, 'depth': 2,
                        'surface_samples': 3000}}


def tiny_scene(folder):
    objects = []
    for k, (x, vx) in enumerate(((-0.033, 0.3), (0.033, -0.3))):
        objects.append(dict(BLOB, name=f'blob_{k}', pose={'position': [x, 0.0, 0.0]},
                            velocity={'linear': [vx, 0.0, 0.0]}))
    path = folder / 'tiny_pair.yaml'
    path.write_text(yaml.safe_dump({
        'name': 'tiny_pair', 'time_step': 1e-3, 'duration': 0.06, 'gravity': [0, 0, 0],
        'contact': {'stiffness': 400.0, 'damping': 1.0},
        'collision': {'deadline': 1e-3, 'budget_mode': 'wall', 'pairs': 'all'},
        'objects': objects}))
    return path


def parse(module, argv):
    parser = argparse.ArgumentParser()
    module.add_arguments(parser)
    return parser.parse_args(argv)


def test_scale_writes_exactly_its_columns_and_a_plot(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv('DFTC_CACHE_DIR', str(tmp_path / 'cache'))
    scene = tiny_scene(tmp_path)
    args = parse(scale, ['--sizes', '2,4', '--queries', '10', '--template', str(scene),
                         '--shards', '1,2', '--clock', 'cpu', '--out', str(tmp_path / 'out')])
    assert scale.run(args) == 0
    lines = (tmp_path / 'out' / 'scale.csv').read_text().splitlines()
    assert lines[0] == ('objects,pairs,shards,query_ms_p50,query_ms_p99,'
                        'deadline_met_fraction,floor_ms')
    rows = [line.split(',') for line in lines[1:]]
    # two objects have one pair: no second shard; four have six, split over two processes
    assert [(int(r[0]), int(r[2])) for r in rows] == [(2, 1), (4, 1), (4, 2)]
    assert rows[2][1] == rows[1][1]   # the shards together traverse the same pairs
    assert all(float(r[3]) > 0.0 and float(r[4]) >= float(r[3]) for r in rows)
    assert all(0.0 <= float(r[5]) <= 1.0 for r in rows)
    assert int(rows[1][1]) >= int(rows[0][1]) >= 1   # the 2x2 grid has more touching pairs
    output = capsys.readouterr().out
    assert 'skipped: a shard would get no pair' in output
    assert '2 shards: complete answer of the slowest shard' in output
    complete = (tmp_path / 'out' / 'scale_complete.csv').read_text().splitlines()
    assert complete[0] == lines[0] and len(complete) == len(lines)
    # the same sizes and shard counts, answered without a deadline
    assert [c.split(',')[:3] for c in complete[1:]] == [r[:3] for r in rows]
    assert all(float(c.split(',')[3]) > 0.0 for c in complete[1:])
    assert (tmp_path / 'out' / 'scale.png').read_bytes().startswith(b'\x89PNG')
    assert 'deadline met in' in output and '(cpu clock)' in output


def test_query_overshoot_writes_exactly_its_columns(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv('DFTC_CACHE_DIR', str(tmp_path / 'cache'))
    scene = tiny_scene(tmp_path)
    args = parse(collision, ['--only-overshoot', '--scenes', str(scene), '--repeats', '5',
                             '--query-deadlines', '1e-4,1e-3', '--out', str(tmp_path / 'out')])
    assert collision.run(args) == 0
    lines = (tmp_path / 'out' / 'overshoot.csv').read_text().splitlines()
    assert lines[0] == ('scene,clock,deadline_s,overshoot_p50_s,overshoot_p99_s,'
                        'overshoot_max_s,interrupted_fraction')
    rows = [line.split(',') for line in lines[1:]]
    assert {(r[0], r[1], float(r[2])) for r in rows} == {
        ('tiny_pair', clock, deadline) for clock in ('wall', 'cpu') for deadline in (1e-4, 1e-3)}
    for r in rows:
        assert 0.0 <= float(r[3]) <= float(r[4]) <= float(r[5])
        assert 0.0 <= float(r[6]) <= 1.0
    output = capsys.readouterr().out
    assert 'worst over scenes' in output
    # the late queries are split into stall-explained and structural ones
    assert 'structural overshoot' in output and 'late' in output


def test_the_bench_splits_the_pairs_as_the_collision_node_does():
    # one rule for both: shard_split.scene_shard_pairs on the scene and its prepared objects
    from pathlib import Path

    from dftc_ros.core.collision import shard_split

    assert scale.scene_shard_pairs is shard_split.scene_shard_pairs
    node = Path(scale.__file__).resolve().parents[1] / 'nodes' / 'collision_node.py'
    assert 'scene_shard_pairs(' in node.read_text()
    assert 'scene_shard_pairs(scene, prepared, pairs, k, shards, split)' in \
        Path(scale.__file__).read_text()
