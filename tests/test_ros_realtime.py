"""Real time and message loss over ROS (issue 15): every node its own process (launch.sh).

What is asserted holds whatever the machine's load does to the timing: a real-time run's
numbers are a function of its recorded receipt pattern (which values arrived in time, which
masks the robot had), so the run must equal ``simulate()`` fed that pattern, bit for bit, its
bag must verify, and the certificate must hold (no bound violation) for the pattern that
actually happened. How *many* deadlines are met is load-dependent and measured by
``scripts/bench_realtime.sh``, not asserted here.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
import signal

import numpy as np
import pytest
from test_ros_system import assert_same_run

from dsn_bag import replay
from dsn_bag.reader import RunBag
from dsn_core.bounds import DEFAULT_WINDOW
from dsn_core.faults import Fault
from dsn_core.loss import full_masks, LossModel, RecordedReceipts
from dsn_core.scenario import load_scenario
from dsn_core.simulate import load_trajectory, simulate

from helpers import assert_no_node_left, finish, launch, launch_during, node_pids, PAPER

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def _run(tmp_path: Path, domain: int, *flags: str) -> tuple[Path, dict]:
    out = tmp_path / 'run'
    proc = launch('--scenario', str(PAPER), '--seed', '1', '--out', str(out), '--timeout',
                  '200', '--domain-id', str(domain), *flags)
    rc, log = finish(proc, timeout=240)
    assert rc == 0, log
    assert_no_node_left(node_pids(out))
    return out, json.loads((out / 'summary.json').read_text())


def _pattern(out: Path) -> RecordedReceipts:
    with np.load(out / 'receipts.npz') as f:
        return RecordedReceipts.from_arrays(dict(f))


def _assert_reproduced(out: Path, summary: dict, pattern: object, *,
                       window: int = DEFAULT_WINDOW) -> None:
    """The run equals simulate() with ``pattern`` (and the bound's ``window``, and the faults
    the robot found, if any), the certificate held at every step, and its bag verifies (tags
    included; verify reads the window from the bag) or, with faults, which verify does not
    recompute, replays to the same rows."""
    sc = load_scenario(PAPER)
    faults = [Fault.from_record(f) for f in summary.get('faults') or ()]
    ref = simulate(sc, 1, receipts=pattern, window=window,  # type: ignore[arg-type]
                   faults=faults)
    assert summary['window'] == window
    assert_same_run(load_trajectory(out / 'trajectory.npz'), ref.arrays)
    assert summary['switch_times'] == ref.switch_times
    assert summary['mission_complete'] and summary['bound_violations'] == 0
    if faults:
        assert_same_run(replay.analyze(out / 'bag').arrays, ref.arrays)
        return
    rep = replay.verify(out / 'bag', key=(out / '.auth_key').read_bytes())
    assert rep.mission_complete and rep.steps == ref.steps and rep.tags_checked > 0


@pytest.mark.timeout(300)
def test_lockstep_with_emulated_loss_equals_simulate_with_the_same_pattern(tmp_path,
                                                                          ros_domain_id):
    """--loss 0.2: the sensors drop values by the hash of dsn_core.loss (and still wait for
    every value, so the run is deterministic): the run is simulate(receipts=LossModel). With
    --window 30, not the default 100 (the bounds differ by up to ~1e-4 here, so a verify that
    assumed the default would find the first difference)."""
    out, summary = _run(tmp_path, ros_domain_id, '--loss', '0.2', '--window', '30')
    model = LossModel(0.2, 1)
    _assert_reproduced(out, summary, model, window=30)
    # The masks the sensors reported are the model's own.
    sc = load_scenario(PAPER)
    rec = _pattern(out)
    assert len(rec) == summary['steps'] - 1
    switches = summary['switch_times'][:-1]
    for t, masks in rec:
        net = sc.task(1 + sum(s <= t for s in switches)).network  # in force during step t
        assert np.array_equal(masks, model.masks(net, t)), t
    assert summary['uncertified_steps'] == 0


@pytest.mark.timeout(300)
def test_realtime_seed_mission_is_certified_and_reproduced_from_its_pattern(tmp_path,
                                                                           ros_domain_id):
    """--realtime at half the scenario's rate (50 Hz: this 2-core machine meets 99 % of the
    deadlines only up to about a third, docs/PERFORMANCE.md, so values are lost): the mission
    completes with no bound violation, the realtime summary is filled in, and the bag's
    pattern reproduces the run."""
    out, summary = _run(tmp_path, ros_domain_id, '--realtime', '--rate', '0.5')
    rt = summary['realtime']
    assert rt['rate'] == 0.5 and rt['steps_released'] == summary['steps']
    assert rt['steps_judged'] == summary['steps'] - 1
    assert 0 <= rt['on_time_fraction'] <= 1
    assert rt['step_latency_s']['p50'] > 0 and rt['achieved_steps_per_second'] > 0
    _assert_reproduced(out, summary, _pattern(out))


@pytest.mark.timeout(300)
def test_a_slow_sensor_loses_its_values_but_the_certificate_holds(tmp_path, ros_domain_id):
    """Sensor 2's last consensus value of each step (round 4, which its neighbours need for
    their round 5) goes out 30 ms late at a quarter of real time (40 ms steps, the rounds
    within 28 ms): its neighbours 1 and 3 always close round 5 without it, whatever the load.
    The bound follows the realised pattern, the mission completes, and sensor 2 stays alive
    (never taken for dead).

    (Were *all* of sensor 2's values lost, the estimates would diverge: the network's gains
    were designed for the lossless graph, and SPEC 5.6 does not promise stability under loss;
    `simulate` with such a pattern never completes, with the bound honestly following the
    errors up. A uniform delay cannot make the loss partial regardless of load: the first
    round's deadline, 2/5 of the budget, is earlier than the last round's value arrives.)"""
    out, summary = _run(tmp_path, ros_domain_id, '--realtime', '--rate', '0.25', '--slow',
                        '2:0.03:4')
    pattern = _pattern(out)
    sc = load_scenario(PAPER)
    net = sc.task(1).network
    full = full_masks(net)
    last_from_2 = lost_from_2 = lost_other = 0
    first_switch = summary['switch_times'][0]
    for t, masks in pattern:
        if t >= first_switch:
            break
        gap = full & ~masks
        for a, i in enumerate(net.members):
            for k, j in enumerate(net.neighbours(i)):
                bits = (gap[:, a] >> np.uint64(k)) & np.uint64(1)
                if j == 2:
                    lost_from_2 += int(np.sum(bits))
                    last_from_2 += int(bits[-1])
                else:
                    lost_other += int(np.sum(bits))
    # Round 5 lost at both neighbours at every step of task 1 (bar the first few, whose
    # values may still be queued from start-up).
    assert last_from_2 >= 2 * (first_switch - 1) - 10, (last_from_2, lost_from_2, lost_other)
    assert lost_from_2 > lost_other  # its neighbours lose it most
    assert summary['realtime']['late_values'] > 0
    assert 'faults' not in summary or summary['faults'] == []
    log = (out / 'logs' / 'robot.log').read_text()
    assert 'not alive any more' not in log
    _assert_reproduced(out, summary, pattern)


@pytest.mark.timeout(300)
def test_a_sensor_killed_in_real_time_stops_the_mission_it_can_no_longer_certify(
        tmp_path, ros_domain_id):
    """Sensor 2 SIGKILLed 3 s into a run at a quarter of real time. Its neighbours close their
    rounds without it until the robot finds it dead (about 1 s, some 25 steps), so from the
    step it died in on the masks are never complete: those decisions have no certificate, and
    the survivors' bound chain could only restart from no bound (a redo from the step the dead
    sensor died in is not sound: the decisions since then stand, made from the estimates the
    redo would replace). The robot stops the mission with that reason instead of running
    uncertified to the horizon, with 0 bound violations; the trajectory keeps the rows whose
    estimates all came (up to the death), the finalized bag every message."""
    out = tmp_path / 'run'
    rc, log = launch_during(out, lambda _: os.kill(node_pids(out)['sensor_2'], signal.SIGKILL),
                            '--scenario', str(PAPER), '--seed', '1', '--timeout', '200',
                            '--domain-id', str(ros_domain_id), '--realtime', '--rate', '0.25',
                            after=3.0, timeout=240)
    assert rc == 1, log
    assert_no_node_left(node_pids(out))
    summary = json.loads((out / 'summary.json').read_text())
    assert [f['sensor'] for f in summary['faults']] == [2], summary['faults']
    assert not summary['mission_complete'] and 'not certified' in summary['stop_reason'], \
        summary['stop_reason']
    assert 'FAILED: mission stopped: ' in log and 'not certified' in log
    assert summary['bound_violations'] == 0 and summary['steps'] > 0
    with RunBag(out / 'bag') as rb:               # finalized and readable
        assert rb.finished, log
