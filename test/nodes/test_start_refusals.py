"""Start-up refusals of the real executables: exit status 2 and one line naming the culprit.

Probe of 2026-12-18: a ``cache_dir`` that cannot hold the cache and ``use_sim_time:=yes``
ended in a Python traceback with status 1; a refused cross-field rule named every parameter
of the table. doc/reliability.md (``start-up``) says what each start-up refusal prints.
"""

import pytest

pytest.importorskip('rclpy')

pytestmark = [pytest.mark.ros, pytest.mark.integration]


def _refused(ros_process, executable, **parameters) -> str:
    process = ros_process.start(executable, parameters=parameters)
    assert process.process.wait(timeout=180.0) == 2, process.log()
    log = process.log()
    assert 'Traceback' not in log, log
    return log


@pytest.mark.parametrize('cache_dir', ['/proc/self', '/etc/hostname'])
def test_a_cache_dir_that_cannot_hold_the_cache_is_refused_naming_it(ros_process, cache_dir):
    log = _refused(ros_process, 'physics_node', cache_dir=cache_dir)
    assert f"physics_node: error: parameter 'cache_dir': '{cache_dir}' cannot hold" in log
    assert f'{cache_dir}/prepared is not a writable folder' in log


def test_use_sim_time_of_the_wrong_type_is_refused_with_its_reason(ros_process):
    log = _refused(ros_process, 'physics_node', use_sim_time='yes')
    assert 'physics_node: error:' in log and "'use_sim_time'" in log and 'BOOL' in log


def test_a_refused_cross_field_rule_names_only_the_offending_parameter(ros_process):
    log = _refused(ros_process, 'physics_node', frame_id='x' * 300)
    line = next(text for text in log.splitlines() if 'error:' in text)
    assert line.startswith("physics_node: error: physics_node: parameter 'frame_id': has 300 "
                           'characters'), line
    assert "'scene, " not in line
