"""Several sensors in one process (``launch.sh --group``, :mod:`dsn_system.container`).

The grouping rule (:func:`dsn_system.run.processes`), the container's command line, and runs:
a grouped run is the same run bit for bit (its bag verifies), and killing a group's process
kills every sensor in it, each one found dead by the robot.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time

import pytest
from test_ros_system import assert_same_run

from dsn_bag.replay import verify
from dsn_core.scenario import load_scenario
from dsn_core.simulate import load_trajectory, simulate
from dsn_msgs_py.messages import Auth
from dsn_runtime.runtime import cached_scenario
from dsn_system import container
from dsn_system.hosts import HostsError
from dsn_system.launch import place
from dsn_system.run import group_size, processes, run_nodes

from helpers import (
    assert_no_node_left,
    finish,
    LAUNCH,
    launch,
    launch_during,
    node_pids,
    PAPER,
    slow_task_1,
)

PREFIX = Path('/venv')


def _processes(size: int | None, host_of: dict[str, str] | None = None,
               **kw: object) -> list[tuple[str, str, list[str]]]:
    sc = cached_scenario(str(PAPER))
    specs = run_nodes(PAPER, sc, **kw)  # type: ignore[arg-type]
    return [(p.name, p.host, [n.name for n in p.nodes])
            for p in processes(specs, sc, size, host_of)]


def test_group_node_keeps_one_process_per_node_in_the_start_order():
    got = _processes(1)
    assert [p[2] for p in got] == [[p[0]] for p in got]
    assert [p[0] for p in got] == ['recorder', *[f'sensor_{i}' for i in range(1, 13)],
                                   'robot', 'plant']


def test_group_network_puts_each_networks_sensors_in_one_process():
    got = _processes(None)
    assert got == [('recorder', '-', ['recorder']),
                   ('sensors_1', '-', ['sensor_1', 'sensor_2', 'sensor_3', 'sensor_4']),
                   ('sensors_2', '-', ['sensor_5', 'sensor_6', 'sensor_7', 'sensor_8']),
                   ('sensors_3', '-', ['sensor_9', 'sensor_10', 'sensor_11', 'sensor_12']),
                   ('robot', '-', ['robot']), ('plant', '-', ['plant'])]


def test_a_group_size_chunks_within_a_network_and_a_faulty_sensor_runs_alone():
    got = _processes(3, crash_at={2: '5:1'}, slow={7: (0.1, 0)})
    assert [p[2] for p in got] == [
        ['recorder'], ['sensor_1', 'sensor_3', 'sensor_4'], ['sensor_2'],
        ['sensor_5', 'sensor_6', 'sensor_8'], ['sensor_7'],
        ['sensor_9', 'sensor_10', 'sensor_11'], ['sensor_12'], ['robot'], ['plant']]
    assert [p[0] for p in got][1:4] == ['sensors_1', 'sensor_2', 'sensors_2']


def test_groups_do_not_span_hosts():
    host_of = {f'sensor_{i}': ('a' if i in (1, 2, 5) else 'b') for i in range(1, 13)}
    got = _processes(None, host_of)
    groups = {p[0]: (p[1], p[2]) for p in got if p[0].startswith('sensors_')}
    assert sorted(groups.values()) == [('a', ['sensor_1', 'sensor_2']),
                                       ('b', ['sensor_3', 'sensor_4']),
                                       ('b', ['sensor_6', 'sensor_7', 'sensor_8']),
                                       ('b', ['sensor_9', 'sensor_10', 'sensor_11',
                                              'sensor_12'])]
    assert ('sensor_5', 'a', ['sensor_5']) in got   # a group of one is the node's own process


def test_a_group_process_runs_the_container_with_each_nodes_own_command_line():
    sc = cached_scenario(str(PAPER))
    specs = run_nodes(PAPER, sc, seed=4)
    proc = processes(specs, sc, None)[1]
    argv = proc.argv(PREFIX)
    assert argv[:3] == [str(PREFIX / 'bin' / 'python'), '-m', 'dsn_system.container']
    parsed = container.parse(argv[3:])
    assert [exe for exe, _ in parsed] == ['sensor_node'] * 4
    for (_, args), spec in zip(parsed, proc.nodes, strict=True):
        assert args == spec.argv(PREFIX)[1:]


@pytest.mark.parametrize(('text', 'size'), [('node', 1), ('network', None), ('1', 1),
                                            ('7', 7)])
def test_group_size_reads_the_option(text, size):
    assert group_size(text) == size


@pytest.mark.parametrize('text', ['0', '-1', 'x', '', '2.5'])
def test_group_size_refuses_anything_else(text):
    with pytest.raises(ValueError, match='--group must be'):
        group_size(text)


@pytest.mark.parametrize(('argv', 'what'), [
    ([], 'empty node command line'), (['sensor_node', '--ros-args', '--node'], 'empty'),
    (['bogus_node', '--ros-args'], 'unknown node executable'),
    (['/x/bin/sensor_node', '-p', 'a:=1'], 'must start with --ros-args')])
def test_the_container_refuses_a_command_line_that_does_not_name_its_nodes(argv, what):
    res = subprocess.run([sys.executable, '-m', 'dsn_system.container', *argv],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('node_container: error:'), res.stderr
    assert what in lines[0]


def test_launch_only_must_name_a_whole_group(tmp_path):
    res = subprocess.run(['bash', str(LAUNCH), '--group', 'network', '--only',
                          'sensor_1,sensor_2', '--out', str(tmp_path / 'run')],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2, res.stdout + res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and 'share one process' in lines[0], res.stderr


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(240)
def test_a_run_with_the_sensors_grouped_by_network_is_the_same_run(tmp_path, ros_domain_id):
    out = tmp_path / 'run'
    rc, log = finish(launch('--group', 'network', '--out', str(out), '--timeout', '180',
                            '--domain-id', str(ros_domain_id)), timeout=220)
    assert rc == 0, log
    assert 'starting 6 processes for the 15 nodes (--group network)' in log
    nodes = json.loads((out / 'nodes.json').read_text())
    assert len(nodes) == 15 and len({d['pid'] for d in nodes.values()}) == 6
    assert {d['process'] for n, d in nodes.items() if n.startswith('sensor_')} == {
        'sensors_1', 'sensors_2', 'sensors_3'}
    assert_no_node_left(node_pids(out))
    sc = load_scenario(PAPER)
    ref = simulate(sc, 1)
    assert_same_run(load_trajectory(out / 'trajectory.npz'), ref.arrays)
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['switch_times'] == ref.switch_times and summary['bag_lost'] == {}
    # Each sensor is still its own node: its own log lines, sent counts and start-up gate.
    text = (out / 'logs' / 'sensors_2.log').read_text()
    for i in (5, 6, 7, 8):
        assert f'[sensor_{i}]' in text
        assert (out / 'counts' / f'sensor_{i}.json').exists()
    report = verify(out / 'bag', key=Auth.from_file(out / '.auth_key').key)
    assert report.steps == ref.steps


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(240)
def test_killing_a_group_process_kills_each_of_its_sensors(tmp_path, ros_domain_id):
    """The process of the next network's four sensors, SIGKILLed during task 1: the robot
    finds all four dead, and the next network has no survivors. Where the mission stops
    depends on when the deaths are confirmed (the kill comes 1 s after the recorder's first
    row, and a loaded recorder lags the run): before the switch, the switch at step 407 finds
    no survivor; after it, the robot, waiting for DSN 2's first estimate x_hat(408), does."""
    out = tmp_path / 'run'
    killed: list[float] = []

    def kill(_: object) -> None:
        killed.append(time.time())
        os.kill(node_pids(out)['sensor_5'], signal.SIGKILL)
    # The kill in task 1 on any machine (slow_task_1).
    rc, log = launch_during(out, kill, '--group', 'network', *slow_task_1(), '--timeout',
                            '150', '--domain-id', str(ros_domain_id), after=1.0, timeout=180)
    assert_no_node_left(node_pids(out))
    assert rc == 1, log
    assert 'process sensors_2 (sensor_5, sensor_6, sensor_7, sensor_8) died' in log
    summary = json.loads((out / 'summary.json').read_text())
    assert sorted(f['sensor'] for f in summary['faults']) == [5, 6, 7, 8]
    assert not summary['mission_complete']
    reason = summary['stop_reason']
    stop = re.match(r'step (407|408): network dsn2: every member is dead \(\[5, 6, 7, 8\]\)$',
                    reason)
    assert stop is not None, reason
    assert summary['steps'] == int(stop.group(1)) - 1   # every row before the stop


def test_static_peers_count_the_processes_of_a_host_not_its_nodes(tmp_path):
    """ROS_STATIC_PEERS reaches 4 participants per address: two hosts of 7 and 8 nodes are
    refused one node per process, and pass with each network's sensors in one process."""
    sc = cached_scenario(str(PAPER))
    specs = run_nodes(PAPER, sc)

    def args(group: str) -> argparse.Namespace:
        return argparse.Namespace(hosts='2', discovery='peers', group=group, link_loss=[],
                                  foxglove=None, run_id='t', out=str(tmp_path))
    with pytest.raises(HostsError, match='each run more than 4 node processes'):
        place(args('node'), specs, sc)
    placed = place(args('network'), specs, sc)
    per_host = {h: {p.name for p in processes(specs, sc, None, placed.of) if p.host == h}
                for h in placed.hosts}
    assert all(1 <= len(v) <= 4 for v in per_host.values()), per_host
    assert json.loads((tmp_path / 'hosts.json').read_text())['discovery'] == 'peers'
