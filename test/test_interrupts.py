"""Ctrl-C and SIGTERM end ``dftc`` quietly (issue 11 D2, D9): status 130 / 143, no traceback."""

import ctypes
import os
import signal
import time

from dftc_ros.interrupts import Interrupts
import pytest
import yaml


def test_interrupts_turn_the_first_signal_into_a_status():
    with Interrupts() as interrupts:
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1.0)
        os.kill(os.getpid(), signal.SIGINT)  # a second signal is only recorded
        time.sleep(0.01)
    assert interrupts.status == 143 and interrupts.received == [15, 2]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_signals_inside_recording_only_are_recorded_not_raised():
    with Interrupts() as interrupts:
        with interrupts.recording_only():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)  # no KeyboardInterrupt in here: rclpy's handler ends a spin
        assert interrupts.raising and interrupts.status == 130


def test_an_interrupt_swallowed_by_a_ctypes_callback_is_raised_again(capfd):
    @ctypes.CFUNCTYPE(None)
    def callback():  # what numba/llvmlite do while compiling: C calling back into Python
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(100000):  # the handler runs in here; ctypes swallows its exception
            pass

    with Interrupts() as interrupts:
        with pytest.raises(KeyboardInterrupt):
            callback()
            time.sleep(1.0)
    assert interrupts.received == [signal.SIGINT]
    assert 'Exception ignored' not in capfd.readouterr().err


def _busy_scene(tmp_path):
    """Return a scene whose preparation takes a while: two blobs with rich sphere trees."""
    tree = {'surface_samples': 200000, 'medial_samples': 50000}
    scene = {'name': 'busy', 'objects': [
        {'name': name, 'shape': {'type': 'blob', 'radius': 0.05, 'subdivisions': 5,
                                 'seed': seed},
         'pose': {'position': [x, 0.0, 0.0]}, 'sphere_tree': tree}
        for name, seed, x in (('ball', 1, -0.06), ('other', 2, 0.06))]}
    path = tmp_path / 'busy.yaml'
    path.write_text(yaml.safe_dump(scene))
    return path


@pytest.mark.parametrize('sig, code', [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_dftc_prepare_interrupted_ends_quietly(ros_process, tmp_path, sig, code):
    prepare = ros_process.start('dftc', ['prepare', str(_busy_scene(tmp_path)), '--no-cache'])
    assert prepare.wait_for_log(r'ball: estimate', 120.0), prepare.log()
    time.sleep(3.0)  # inside the preparation now (the trees take minutes)
    assert prepare.running(), prepare.log()
    os.killpg(prepare.pid, sig)
    assert prepare.process.wait(timeout=60.0) == code
    log = prepare.log()
    assert 'Traceback' not in log and 'dftc prepare: interrupted' in log


def test_dftc_prepare_refuses_a_huge_build_at_once_with_the_estimate(ros_process, tmp_path):
    scene = {'name': 'huge', 'objects': [{'name': 'slab', 'shape': {
        'type': 'box', 'extents': [0.12, 0.12, 0.06], 'resolution': 1e-4}}]}
    path = tmp_path / 'huge.yaml'
    path.write_text(yaml.safe_dump(scene))
    started = time.monotonic()
    prepare = ros_process.start('dftc', ['prepare', str(path), '--no-cache'])
    assert prepare.process.wait(timeout=120.0) == 2
    log = prepare.log()
    assert 'objects[0].shape: build too large' in log and '5760002 dense vertices' in log
    assert 'limits.max_dense_vertices' in log and 'Traceback' not in log
    assert time.monotonic() - started < 120.0
