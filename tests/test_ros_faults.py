"""Crash faults of node processes (issue 6): SIGKILL a node of a running ``scripts/launch.sh``.

Each case checks the outcome (the mission goes on, reproduced bit for bit by
``simulate(faults=...)`` with the faults the run recorded, or it stops with the reason and a
non-zero exit), the wall time from the kill to the detection (the recorder's receipt of the
robot's announcement, or of the lost liveliness), that no process is left behind and that the
bag opens. The detection times are printed (``-s``) for docs/RELIABILITY.md.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
import signal
import time

import numpy as np
import pytest
from test_ros_system import assert_same_run

from dsn_bag.errors import VerifyError
from dsn_bag.reader import RunBag
from dsn_bag.replay import analyze, verify
from dsn_core.faults import Fault
from dsn_core.scenario import load_scenario
from dsn_core.simulate import load_trajectory, simulate

from helpers import (
    assert_no_node_left,
    finish,
    launch,
    launch_during,
    node_pids,
    PAPER,
    slow_task_1,
)

pytestmark = [pytest.mark.ros, pytest.mark.slow]

#: Detection bound asserted here. By design a death is confirmed at most the liveliness lease
#: (0.25 s) + runtime.LIVELINESS_CONFIRM (0.75 s) + two checks (0.2 s) after it, 1.2 s; measured
#: on a quiet machine 0.9-1.1 s (docs/RELIABILITY.md). The margin is for a loaded 2-core machine.
DETECTION_LIMIT_S = 2.0


def _run_and_kill(tmp_path: Path, domain: int, victims: list[str], *, after: float = 1.0,
                  sig: int = signal.SIGKILL) -> tuple[int, str, Path, float]:
    out = tmp_path / 'run'
    killed: list[float] = []

    def kill(_: object) -> None:
        nodes = node_pids(out)
        killed.append(time.time())
        for name in victims:
            os.kill(nodes[name], sig)
    rc, log = launch_during(out, kill, '--scenario', str(PAPER), '--seed', '1', '--timeout',
                            '150', '--domain-id', str(domain), *slow_task_1(victims),
                            after=after, timeout=180)
    killed_at = killed[0]
    nodes = node_pids(out)
    assert_no_node_left(nodes)
    with RunBag(out / 'bag') as rb:               # the bag is finalized and readable
        assert rb.finished, log
    return rc, log, out, killed_at


def _same_as_simulate(out: Path, summary: dict) -> None:
    sc = load_scenario(PAPER)
    faults = [Fault.from_record(f) for f in summary['faults']]
    ref = simulate(sc, 1, faults=faults)
    got = load_trajectory(out / 'trajectory.npz')
    want = {k: v.copy() for k, v in ref.arrays.items()}
    ids = list(want['sensor_ids'])
    # An estimate a killed sensor computed but never sent (dsn_bag.rows): NaN in the
    # distributed run, so the row's est_error is over the others; everything else is equal.
    for lost in summary['estimates_lost']:
        k, q = lost['t'] - 1, ids.index(lost['sensor'])
        assert np.isnan(got['xhat'][k, q]).all()
        want['xhat'][k, q] = np.nan
        assert got['est_error'][k] <= want['est_error'][k]
        want['est_error'][k] = got['est_error'][k]
    for key, w in want.items():
        assert got[key].shape == w.shape, key
        assert np.array_equal(got[key], w, equal_nan=True), key
    assert summary['switch_times'] == ref.switch_times
    assert summary['mission_complete'] == ref.mission_complete
    assert summary['stop_reason'] == ref.extra['stop_reason']


def _detection(summary: dict, killed_at: float) -> float:
    first = min(f['announced_wall'] for f in summary['faults'])
    return first - killed_at


@pytest.mark.timeout(240)
@pytest.mark.parametrize(('victim', 'sig'), [
    ('sensor_2', signal.SIGKILL), ('sensor_4', signal.SIGKILL), ('sensor_6', signal.SIGKILL),
    ('sensor_3', signal.SIGSTOP)], ids=['non-reporting', 'reporting', 'next-network', 'hung'])
def test_a_killed_sensor_is_left_out_and_the_mission_goes_on(tmp_path, ros_domain_id, victim,
                                                             sig):
    """SIGSTOP stands for a hung process: its DDS threads stop too, so its liveliness ends."""
    rc, log, out, killed_at = _run_and_kill(tmp_path, ros_domain_id, [victim], sig=sig)
    assert rc == 0, log
    summary = json.loads((out / 'summary.json').read_text())
    sensor = int(victim.split('_')[1])
    assert [f['sensor'] for f in summary['faults']] == [sensor]
    assert summary['mission_complete'] and summary['stop_reason'] is None
    assert summary['bound_violations'] == 0
    _same_as_simulate(out, summary)
    detected = _detection(summary, killed_at)
    t = summary['faults'][0]['t']
    print(f'\n[fault] {signal.Signals(sig).name} {victim}: found while waiting for x_hat({t}), '
          f'detected after {detected:.3f} s; switch times {summary["switch_times"]}')
    assert 0 < detected <= DETECTION_LIMIT_S
    if victim == 'sensor_4':   # the bag replays to the same trajectory; verify says it cannot
        again = analyze(out / 'bag').arrays
        rec = load_trajectory(out / 'trajectory.npz')
        for key, arr in rec.items():
            assert np.array_equal(again[key], arr, equal_nan=True), key
        with pytest.raises(VerifyError, match='fault-free runs only'):
            verify(out / 'bag')
    if victim == 'sensor_6':   # the network of task 2 starts without it
        a = load_trajectory(out / 'trajectory.npz')
        ids = list(a['sensor_ids'])
        assert np.isnan(a['xhat'][summary['switch_times'][0]:, ids.index(6)]).all()


@pytest.mark.timeout(240)
@pytest.mark.parametrize('pair', [(1, 3), (5, 7)], ids=['active-network', 'next-network'])
def test_two_killed_sensors_that_disconnect_a_network_stop_the_mission(tmp_path,
                                                                       ros_domain_id, pair):
    """DSN 1 at once; DSN 2 (killed during task 1, found there) at its switch, step 407."""
    rc, log, out, killed_at = _run_and_kill(tmp_path, ros_domain_id,
                                            [f'sensor_{i}' for i in pair])
    assert rc == 1, log
    assert 'mission stopped' in log and 'not connected' in log
    summary = json.loads((out / 'summary.json').read_text())
    assert sorted(f['sensor'] for f in summary['faults']) == list(pair)
    assert not summary['mission_complete'] and 'not connected' in summary['stop_reason']
    if pair == (5, 7):
        assert summary['stop_reason'].startswith('step 407: network dsn2')
        assert summary['steps'] == 406
    _same_as_simulate(out, summary)
    detected = _detection(summary, killed_at)
    print(f'\n[fault] kill sensors {pair}: {summary["stop_reason"]}; detected after '
          f'{detected:.3f} s')
    assert 0 < detected <= DETECTION_LIMIT_S


def _run_with_crash(tmp_path: Path, domain: int, *crashes: str) -> tuple[int, str, dict]:
    """A run in which sensors kill themselves at a protocol point (``--crash-at``)."""
    out = tmp_path / 'run'
    args = [a for c in crashes for a in ('--crash-at', c)]
    proc = launch('--scenario', str(PAPER), '--seed', '1', '--out', str(out), '--timeout', '150',
                  '--domain-id', str(domain), *args)
    rc, log = finish(proc, timeout=180)
    assert_no_node_left(node_pids(out))
    with RunBag(out / 'bag') as rb:
        assert rb.finished, log
    summary = json.loads((out / 'summary.json').read_text())
    _same_as_simulate(out, summary)
    return rc, log, summary


@pytest.mark.timeout(240)
def test_survivors_stuck_a_step_behind_the_report_redo_from_there(tmp_path, ros_domain_id):
    """Sensor 2 dies after round 3 of step 123 (L = 5): its neighbours 1 and 3 cannot finish
    the step, but the reporting sensor 4, two hops away, can; the robot decides step 124 and
    waits for x_hat(125) when it finds 2 dead. The survivors redo from step 123 (what CI once
    caught as a stall). x_hat(124) of 1 and 3 (never computed) and of 2 are lost."""
    rc, log, summary = _run_with_crash(tmp_path, ros_domain_id, '2:123:3')
    assert rc == 0, log
    assert summary['mission_complete'] and summary['bound_violations'] == 0
    assert [(f['t'], f['sensor'], f['redo']) for f in summary['faults']] == [(125, 2, 123)]
    assert summary['estimates_lost'] == [{'t': 124, 'sensor': i} for i in (1, 2, 3)]


@pytest.mark.timeout(240)
def test_a_hang_that_keeps_its_liveliness_is_found_by_the_round_timeout(tmp_path,
                                                                        ros_domain_id):
    """Sensor 2 hangs (a busy loop: its DDS threads, and so its liveliness, go on) where the
    previous test kills it. No liveliness event comes; after probe_after (2 s) without a
    decision the robot halts DSN 1, sensor 2 does not answer within answer_timeout (1 s), and
    the run goes on exactly as after the kill."""
    t0 = time.time()
    rc, log, summary = _run_with_crash(tmp_path, ros_domain_id, '2:123:3:hang')
    assert rc == 0, log
    assert summary['mission_complete'] and summary['bound_violations'] == 0
    assert [(f['t'], f['sensor'], f['redo']) for f in summary['faults']] == [(125, 2, 123)]
    assert summary['faults'][0]['announced_wall'] > t0
    robot = (tmp_path / 'run' / 'logs' / 'robot.log').read_text()
    assert 'asking the network' in robot and 'no answer from [2]' in robot


@pytest.mark.timeout(240)
def test_a_sensor_dead_right_at_the_start_is_found(tmp_path, ros_domain_id):
    """Sensor 2 dies right after its first consensus value (step 1, round 0), before its
    liveliness may have reached the robot: liveliness or the round timeout finds it."""
    rc, log, summary = _run_with_crash(tmp_path, ros_domain_id, '2:1:0')
    assert rc == 0, log
    assert summary['mission_complete'] and summary['bound_violations'] == 0
    assert [(f['t'], f['sensor']) for f in summary['faults']] == [(2, 2)]


@pytest.mark.timeout(240)
def test_two_sensors_dead_mid_step_stop_with_every_row_before_the_stop(tmp_path, ros_domain_id):
    """Sensors 1 and 3 (DSN 1 disconnects) die after round 3 of step 123: the mission stops,
    and the rows up to the stop are all there (the lost estimates are listed)."""
    rc, log, summary = _run_with_crash(tmp_path, ros_domain_id, '1:123:3', '3:123:3')
    assert rc == 1, log
    assert 'not connected' in summary['stop_reason']
    t = summary['faults'][0]['t']
    assert summary['steps'] == t - 1
    assert {f['sensor'] for f in summary['faults']} == {1, 3}


@pytest.mark.timeout(240)
@pytest.mark.parametrize('victim', ['plant', 'robot'])
def test_a_killed_plant_or_robot_ends_the_run_with_the_reason(tmp_path, ros_domain_id, victim):
    rc, log, out, killed_at = _run_and_kill(tmp_path, ros_domain_id, [victim])
    assert rc == 1, log
    assert f'{victim} process died' in log
    summary = json.loads((out / 'summary.json').read_text())
    assert not summary['mission_complete'] and f'{victim} process died' in summary['stop_reason']
    detected = summary['liveliness_lost'][victim] - killed_at
    print(f'\n[fault] kill {victim}: {summary["stop_reason"]}; detected after {detected:.3f} s')
    assert 0 < detected <= DETECTION_LIMIT_S
    assert summary['steps'] > 0


#: How long the pause test stops a process: past the 0.25 s lease (its liveliness is lost, and
#: the watcher has 0.3 s to see it), well short of the verdict (0.25 s lease + 0.75 s
#: runtime.LIVELINESS_CONFIRM from its last announcement, at most 1/6 s before the stop: the
#: resumed process has 0.38 s or more to be heard again). 0.65 s left 0.28 s, and CI on a loaded
#: machine once took the paused sensor for dead.
PAUSE_S = 0.55


def _stopped_for(pid: int, seconds: float) -> float:
    """SIGSTOP ``pid``, SIGCONT it ``seconds`` later; returns how long it was stopped. The
    pausing thread runs at real-time priority where the system allows it, so that a loaded
    machine does not stretch the pause the test names (the test's own sleep overshooting was a
    second way to fail besides the system under test)."""
    try:
        before = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
    except (OSError, AttributeError):  # (not permitted: an ordinary pause)
        before = None
    try:
        os.kill(pid, signal.SIGSTOP)
        t0 = time.monotonic()
        time.sleep(seconds)
        os.kill(pid, signal.SIGCONT)
        return time.monotonic() - t0
    finally:
        if before is not None:
            os.sched_setscheduler(0, *before)


@pytest.mark.timeout(240)
@pytest.mark.parametrize('victim', ['sensor_3', 'robot'])
def test_a_node_paused_past_its_lease_is_suspected_not_taken_for_dead(tmp_path, ros_domain_id,
                                                                      victim):
    """SIGSTOP for PAUSE_S, then SIGCONT (a process a loaded machine did not run for that
    long): its watcher sees the liveliness lost, then back, and the run is the clean one, bit
    for bit. A lost lease is a suspicion to confirm, not a verdict (issue 13)."""
    out = tmp_path / 'run'
    stopped: list[float] = []

    def pause(_: object) -> None:
        stopped.append(_stopped_for(node_pids(out)[victim], PAUSE_S))
    rc, log = launch_during(out, pause, '--scenario', str(PAPER), '--seed', '1', '--timeout',
                            '150', '--domain-id', str(ros_domain_id), *slow_task_1([victim]),
                            after=1.0, timeout=180)
    nodes = node_pids(out)
    assert_no_node_left(nodes)
    watcher_log = (out / 'logs' / ('recorder.log' if victim == 'robot' else 'robot.log'))
    text = watcher_log.read_text()
    assert rc == 0, f'{victim} stopped {stopped} s\n{log}\n{watcher_log.name}:\n{text[-3000:]}'
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['mission_complete'] and summary.get('faults', []) == [], summary
    ref = simulate(load_scenario(PAPER), 1)
    assert_same_run(load_trajectory(out / 'trajectory.npz'), ref.arrays)
    assert summary['switch_times'] == ref.switch_times
    assert f'{victim}: liveliness lost' in text and f'{victim}: alive again after' in text, text
    print(f'\n[pause] {victim} stopped {stopped[0]:.3f} s: suspicions that cleared (robot and '
          f'plant, seen by the recorder): {summary.get("liveliness_suspicions", [])}')
    if victim == 'robot':  # (others may show too: a live plant was once seen lost here)
        assert 'robot' in {s['role'] for s in summary['liveliness_suspicions']}
