"""scripts/launch.sh end to end: every node its own OS process, same numbers as simulate()."""

from __future__ import annotations

import json
import os
import signal
import subprocess

import pytest
from test_ros_system import assert_same_run
import yaml

from dsn_bag import replay
from dsn_core.bounds import NO_RECONFIGURATION
from dsn_core.errors import UnstableErrorSystemWarning
from dsn_core.scenario import load_scenario
from dsn_core.simulate import load_trajectory, simulate
from dsn_msgs_py.messages import Auth

from helpers import (
    assert_no_node_left,
    fast_overflow,
    finish,
    LAUNCH,
    launch,
    launch_during,
    MIXED,
    node_pids,
    PAPER,
)

pytestmark = [pytest.mark.ros, pytest.mark.slow]


@pytest.mark.timeout(240)
@pytest.mark.parametrize(('path', 'seed', 'bounds', 'flags'), [
    (PAPER, 1, 'tight', ()), (MIXED, 3, 'oracle', ('--no-auth', '--no-record'))],
    ids=['paper-tight', 'mixed-oracle-no-auth-no-record'])
def test_launch_runs_every_node_as_a_process_and_equals_simulate(tmp_path, ros_domain_id, path,
                                                                 seed, bounds, flags):
    out = tmp_path / 'run'
    proc = launch('--scenario', str(path), '--seed', str(seed), '--bounds', bounds, '--out',
                   str(out), '--timeout', '180', '--domain-id', str(ros_domain_id), *flags)
    rc, log = finish(proc, timeout=220)
    assert rc == 0, log
    sc = load_scenario(path)
    nodes = node_pids(out)
    assert set(nodes) == {'recorder', 'robot', 'plant'} | {f'sensor_{i}' for i in sc.sensor_ids}
    assert len(set(nodes.values())) == len(nodes)  # one OS process per node
    assert_no_node_left(nodes)
    ref = simulate(sc, seed, bounds=bounds)
    summary = json.loads((out / 'summary.json').read_text())
    want = json.loads(json.dumps(ref.summary()))
    for k, v in want.items():
        if k != 'scenario_file':
            assert summary[k] == v, k
    assert summary['wall_seconds'] > 0
    assert summary['message_counts']['control'] == ref.steps
    assert_same_run(load_trajectory(out / 'trajectory.npz'), ref.arrays)
    assert 'mission complete' in log
    robot_log = (out / 'logs' / 'robot.log').read_text()
    if '--no-auth' in flags:
        assert 'authentication: off' in robot_log
    else:
        assert 'authentication: HMAC-SHA256' in robot_log
    assert (out / 'bag').exists() == ('--no-record' not in flags)


@pytest.mark.timeout(120)
def test_launch_sigterm_stops_every_node_and_writes_what_it_has(tmp_path, ros_domain_id):
    out = tmp_path / 'run'
    # paper bounds never fire: the run would go on to the horizon (3000 steps); 1 s after the
    # start lets some steps run.
    rc, log = launch_during(out, lambda proc: proc.send_signal(signal.SIGTERM), '--bounds',
                            'paper', '--scenario', str(MIXED), '--domain-id', str(ros_domain_id),
                            after=1.0, timeout=60)
    nodes = node_pids(out)
    assert rc == 143, log
    assert_no_node_left(nodes)
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['run_finished'] is False and summary['mission_complete'] is False
    traj = load_trajectory(out / 'trajectory.npz')
    k = summary['steps']
    assert k > 0 and traj['t'].tolist() == list(range(1, k + 1))
    ref = simulate(load_scenario(MIXED), 1, bounds='paper', horizon=k)  # launch.sh: seed 1
    assert_same_run(traj, ref.arrays)


@pytest.mark.parametrize('args', [['--bogus'], ['--seed', 'x'], ['--bounds', 'loose'],
                                  ['--timeout', '-1'], ['--domain-id', '999'],
                                  ['--scenario', '/nonexistent.yaml'], ['--out'],
                                  ['--rate', '2'], ['--realtime', '--rate', '0'],
                                  ['--realtime', '--rate', 'fast'], ['--loss', '1'],
                                  ['--loss', '-0.1'], ['--slow', '2'], ['--slow', 'a:0.1'],
                                  ['--slow', '2:0.1:x'],
                                  ['--realtime', '--crash-at', '2:5:1'], ['--window', '0'],
                                  ['--loss', '0.1', '--window', 'x'], ['--window', '50'],
                                  ['--loss', '0.1', '--window', '1000000'],
                                  ['--params', '/nonexistent.yaml'], ['--params'],
                                  ['--group', '0'], ['--group', 'nets'], ['--group']])
def test_launch_bad_arguments_give_one_line_and_exit_2(args):
    res = subprocess.run(['bash', str(LAUNCH), *args], capture_output=True, text=True,
                         timeout=30)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('launch.sh: error:'), res.stderr
    assert res.stdout == ''


@pytest.mark.timeout(120)
def test_launch_stops_the_mission_when_the_bound_mode_cannot_follow_a_dead_sensor(
        tmp_path, ros_domain_id):
    """The paper bounds have no survivor version: a killed sensor stops the mission with that
    reason (tests/test_ros_faults.py has the cases where it goes on)."""
    out = tmp_path / 'run'
    # Not within the first lease after the start: a writer killed before its liveliness
    # ever reached the robot is not reported lost (docs/RELIABILITY.md, "Detection").
    rc, log = launch_during(out, lambda _: os.kill(node_pids(out)['sensor_3'], signal.SIGKILL),
                            '--bounds', 'paper', '--scenario', str(MIXED), '--domain-id',
                            str(ros_domain_id), after=1.0, timeout=60)
    nodes = node_pids(out)
    assert rc == 1, log
    assert 'FAILED: mission stopped: step ' in log and NO_RECONFIGURATION in log
    assert_no_node_left(nodes)
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['stop_reason'].endswith(NO_RECONFIGURATION)
    assert [f['sensor'] for f in summary['faults']] == [3]
    assert not summary['mission_complete']


@pytest.mark.timeout(60)
def test_a_timeout_during_start_up_still_leaves_a_summary(tmp_path, ros_domain_id):
    """The deadline passes before any node is up (0.5 s): the recorder never wrote the run,
    so launch.sh writes the summary of the stopped run itself; no traceback in the logs."""
    out = tmp_path / 'run'
    rc, log = finish(launch('--out', str(out), '--timeout', '0.5', '--domain-id',
                              str(ros_domain_id)), timeout=45)
    assert rc == 1, log
    assert 'FAILED: timeout: the mission did not end within 0.5 s' in log
    assert 'wrote' in log and 'for the stopped run' in log
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['stop_reason'] == 'timeout: the mission did not end within 0.5 s'
    assert (summary['steps'], summary['mission_complete'], summary['run_finished']) == \
        (0, False, False)
    assert_no_node_left(node_pids(out))
    assert not [f.name for f in (out / 'logs').glob('*.log') if 'Traceback' in f.read_text()]


@pytest.mark.timeout(120)
def test_launch_timeout_fails_with_a_reason_and_still_writes_a_summary(tmp_path, ros_domain_id):
    out = tmp_path / 'run'
    # paper bounds never fire: the mission would run 2000 steps, and with sensor 1's values
    # 10 ms late (3 rounds a step) they take at least 60 s, far beyond 8 s on any machine (a
    # fast one ran all 2000 in under 8 s).
    rc, log = finish(launch('--scenario', str(MIXED), '--bounds', 'paper', '--out', str(out),
                            '--slow', '1:0.01', '--timeout', '8',
                            '--domain-id', str(ros_domain_id)), timeout=90)
    assert rc == 1, log
    assert 'FAILED: timeout: the mission did not end within 8 s' in log
    assert_no_node_left(node_pids(out))
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['mission_complete'] is False and summary['run_finished'] is False


@pytest.mark.timeout(240)
def test_a_diverging_run_stops_where_simulate_stops_and_its_bag_verifies(tmp_path,
                                                                         ros_domain_id):
    """A scenario whose error system is unstable at its L: launch.sh warns once, as one
    line, and runs it; the recorder stops the run at the first step whose states are not
    finite, with simulate's reason and rows bit for bit (instead of computing on infinities
    until a refused message stalls it), and replay verify checks the stop."""
    path = tmp_path / 'fast.yaml'
    path.write_text(yaml.safe_dump(fast_overflow(), sort_keys=False), encoding='utf-8')
    out = tmp_path / 'run'
    proc = launch('--scenario', str(path), '--out', str(out), '--timeout', '180',
                  '--domain-id', str(ros_domain_id))
    rc, log = finish(proc, timeout=220)
    assert rc == 1, log
    warned = [ln for ln in log.splitlines() if 'warning' in ln.lower()]
    assert len(warned) == 1 and warned[0].startswith('[launch] warning: '), log
    assert 'unstable at L = 1' in warned[0] and 'Traceback' not in log
    assert_no_node_left(node_pids(out))
    with pytest.warns(UnstableErrorSystemWarning):
        ref = simulate(load_scenario(path), 1)
    assert ref.extra['diverged'] and ref.steps == 163
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['stop_reason'] == ref.extra['stop_reason'] and summary['diverged'], summary
    assert summary['steps'] == ref.steps and not summary['mission_complete']
    assert summary['bound_violations'] == 0
    assert_same_run(load_trajectory(out / 'trajectory.npz'), ref.arrays)
    assert f"mission stopped: {ref.extra['stop_reason']}" in log
    # the nodes sent on until they were stopped: sent minus recorded is not a loss count
    assert summary['bag_lost'] is None and 'the run was stopped' in summary['bag_check']
    with pytest.warns(UnstableErrorSystemWarning):     # the bag's own copy of the scenario
        v = replay.verify(out / 'bag', key=Auth.from_file(out / '.auth_key').key)
    assert v.stop_reason == ref.extra['stop_reason'] and v.steps == ref.steps
    assert v.checked['control'] == ref.steps
