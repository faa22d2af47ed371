"""``dftc bench soak`` writes one row per minute with exactly the issue's columns."""

import argparse
import csv
import os
import signal
import struct
import threading
import time

import pytest

pytest.importorskip('rclpy')

from dftc_ros.bench import soak  # noqa: E402, I100
from nodes.node_scenes import tool_scene, write_scene  # noqa: E402 (test/ is on sys.path)

pytestmark = [pytest.mark.ros, pytest.mark.integration]


def test_minute_rows_are_differences_of_the_counters():
    before = {'a': {'sim_time_s': 1.0, 'queries': 100.0, 'met': 90.0, 'dropped': 2.0,
                    'internal_errors': 0.0, 'rss_mb': 100.0},
              'b': {'sim_time_s': 2.0, 'queries': 50.0, 'met': 50.0, 'dropped': 0.0,
                    'internal_errors': 1.0, 'rss_mb': 50.0}}
    after = {'a': {'sim_time_s': 31.0, 'queries': 200.0, 'met': 180.0, 'dropped': 5.0,
                   'internal_errors': 0.0, 'rss_mb': 110.0},
             'b': {'sim_time_s': 14.0, 'queries': 150.0, 'met': 140.0, 'dropped': 1.0,
                   'internal_errors': 1.0, 'rss_mb': 55.0}}
    row = soak._rows(before, after, 60.0, 3)
    assert tuple(row) == soak.COLUMNS
    assert row == {'minute': 3, 'rss_mb': 165.0, 'rtf': 0.2, 'deadline_met': 90.0,
                   'dropped': 4, 'internal_errors': 0}


def stable_tool_scene():
    """Return the node tests' tool scene with the contact penalty the material carries.

    Its fixed 800 N/m exceeds what the block's contact mass carries over one 1 ms step: the
    press then rings, and ringing vertices get forces above max_force_per_vertex that the
    physics node drops; a soak has to see none.
    """
    scene = tool_scene()
    scene['contact'] = {'stiffness': 'auto', 'damping': 'auto'}
    return scene


def soak_arguments(tmp_path, scene, minutes, out):
    """Return parsed ``dftc bench soak`` options for one scene file, written to ``out``."""
    parser = argparse.ArgumentParser()
    soak.add_arguments(parser)
    return parser.parse_args(['--minutes', minutes, '--out', str(out), '--scenes', str(scene),
                              '--cache-dir', str(tmp_path / 'cache')])


def test_a_short_soak_writes_soak_csv(tmp_path, capsys):
    scene = write_scene(tmp_path, stable_tool_scene())
    out = tmp_path / 'soak'
    args = soak_arguments(tmp_path, scene, '0.1', out)
    assert soak.run(args) == 0
    with open(out / 'soak.csv') as handle:
        rows = list(csv.DictReader(handle))
    assert list(rows[0]) == list(soak.COLUMNS) and len(rows) == 1
    row = rows[0]
    assert float(row['rss_mb']) > 50.0 and float(row['rtf']) > 0.0
    assert int(row['internal_errors']) == 0 and int(row['dropped']) == 0
    text = capsys.readouterr().out
    assert 'RSS growth after minute 1' in text and 'node exit codes [130, 130]' in text
    sent = int(text.split('pose commands sent ')[1].split(',')[0])
    assert sent > 0  # the pose driver drove the tool, and the physics node took it all
    physics_log = (out / 'test_tool_physics_node.log').read_text()
    assert 'Traceback' not in physics_log and 'dropped a message' not in physics_log
    with open(out / 'listeners.csv') as handle:
        listened = {row['topic']: row for row in csv.DictReader(handle)}
    # every streamed output of both objects was listened to; the per-object state and
    # force clouds (published only while subscribed) arrived, well-formed, finite, in order
    for name in ('block', 'tool'):
        for leaf in ('coarse_state', 'contact_forces', 'wrench', 'pose', 'dense_points',
                     'surface_marker', 'spheres'):
            assert f'{name}/{leaf}' in listened
        for leaf in ('coarse_state', 'contact_forces'):
            row = listened[f'{name}/{leaf}']
            assert int(row['messages']) > 10, row
            assert int(row['refused']) == 0 and int(row['stamps_backwards']) == 0, row
    assert 'refused on' not in text


def test_the_listener_counts_refusals_and_stamps_that_go_back():
    from dftc_ros.nodes import codec

    topic = 'block/contact_forces'
    writer = codec.CloudWriter(codec.FORCE_LAYOUT, 3, 'world', topic)
    listener = soak._Listener(soak._cloud_check(codec.FORCE_LAYOUT, topic))
    writer.floats[:] = 1.25
    listener(writer.serialize(2_000_000))
    listener(writer.serialize(1_000_000))      # stamped before the previous one
    listener(writer.serialize(3_000_000)[:-20])  # truncated
    assert (listener.messages, listener.refused, listener.stamps_backwards) == (3, 1, 1)
    assert 'MessageError' in listener.first_refusal
    one = struct.pack('<d', 1.25)
    with_nan = writer.serialize(4_000_000).replace(one, struct.pack('<d', float('nan')), 1)
    listener(with_nan)
    assert (listener.messages, listener.refused) == (4, 2)
    listener(writer.serialize(5_000_000))
    assert (listener.messages, listener.refused, listener.stamps_backwards) == (5, 2, 1)


def test_a_node_that_dies_stops_the_soak_with_its_status(tmp_path, capsys, monkeypatch):
    started = []

    class WatchedRun(soak._SceneRun):

        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            started.append(self)

    def kill_physics_once_driving():
        deadline = time.monotonic() + 300.0
        while time.monotonic() < deadline and not (started and started[0].driving):
            time.sleep(0.1)
        time.sleep(2.0)
        physics = started[0].nodes[1]
        os.killpg(physics.process.pid, signal.SIGKILL)

    monkeypatch.setattr(soak, '_SceneRun', WatchedRun)
    scene = write_scene(tmp_path, stable_tool_scene())
    out = tmp_path / 'soak'
    args = soak_arguments(tmp_path, scene, '2', out)
    killer = threading.Thread(target=kill_physics_once_driving, daemon=True)
    killer.start()
    begun = time.monotonic()
    assert soak.run(args) == 1
    assert time.monotonic() - begun < 100.0  # stopped at once, not after two minutes
    killer.join(timeout=5.0)
    text = capsys.readouterr().out
    assert 'soak: stopped in minute 1: test_tool_physics_node ended with status -9' in text
    with open(out / 'soak.csv') as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 1  # the partial minute, written
