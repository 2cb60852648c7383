"""Crash faults in the ROS-free core: survivor networks, reconfiguration, stopping cleanly."""

from __future__ import annotations

import numpy as np
import pytest

from dsn_core.bounds import NO_RECONFIGURATION
from dsn_core.controller import TaskSwitchController
from dsn_core.errors import ReconfigurationError
from dsn_core.faults import Fault, survivor_network
from dsn_core.scenario import scenario_from_dict
from dsn_core.simulate import simulate

from helpers import PAPER, raw


def test_survivor_network_is_redesigned_on_the_requested_poles(paper):
    net = paper.task(1).network
    sub = survivor_network(paper, net, {2})
    assert sub.members == (1, 3, 4)
    assert sub.edges == ((3, 4), (1, 4))
    assert sub.reporting == 4 and sub.L == net.L
    assert 0 < sub.alpha < 2 / sub.spectrum.lambda_max
    np.testing.assert_allclose(np.sort(sub.observer_poles_achieved.real),
                               np.sort(net.observer_poles_requested), atol=1e-8)
    assert survivor_network(paper, net, {7, 8}) is net          # nobody of this network died
    again = survivor_network(paper, net, {2})
    for i in sub.members:                                       # deterministic: bit-identical
        np.testing.assert_array_equal(again.gains[i], sub.gains[i])


def test_dead_reporting_sensor_is_replaced_by_the_lowest_survivor(paper):
    assert survivor_network(paper, paper.task(1).network, {4}).reporting == 1


def test_survivors_that_are_not_connected_or_not_detectable_are_refused(paper):
    with pytest.raises(ReconfigurationError, match='not connected'):
        survivor_network(paper, paper.task(1).network, {1, 3})
    d = raw(PAPER)
    d['networks'][0]['edges'] = [[1, 2], [1, 3], [1, 4], [2, 3], [2, 4], [3, 4]]   # K4
    sc = scenario_from_dict(d)
    with pytest.raises(ReconfigurationError, match='detectable'):
        survivor_network(sc, sc.task(1).network, {2, 4})       # 1 and 3 both measure p_x
    with pytest.raises(ReconfigurationError, match='every member is dead'):
        survivor_network(paper, paper.task(1).network, {1, 2, 3, 4})


@pytest.mark.parametrize('dead', [2, 4], ids=['non-reporting', 'reporting'])
def test_mission_goes_on_without_a_sensor_of_the_active_network(paper, dead):
    res = simulate(paper, 3, faults=[Fault(t=150, sensor=dead)])
    a = res.arrays
    ids = list(a['sensor_ids'])
    assert res.mission_complete and res.extra['stop_reason'] is None
    assert res.violations() == {'estimation': 0, 'tracking': 0}
    assert np.isnan(a['xhat'][149:, ids.index(dead)]).all()     # gone from t = 150 on
    assert not np.isnan(a['xhat'][148, ids.index(dead)]).any()
    clean = simulate(paper, 3)
    np.testing.assert_array_equal(a['x'][:150], clean.arrays['x'][:150])
    assert abs(res.switch_times[0] - clean.switch_times[0]) <= 10


def test_a_dead_sensor_of_a_future_network_is_left_out_at_its_switch(paper):
    res = simulate(paper, 3, faults=[Fault(t=20, sensor=6)])
    a = res.arrays
    ids = list(a['sensor_ids'])
    assert res.mission_complete and res.violations() == {'estimation': 0, 'tracking': 0}
    assert np.isnan(a['xhat'][:, ids.index(6)]).all()
    t1 = res.switch_times[0]
    after = {ids[q] for q in range(len(ids)) if not np.isnan(a['xhat'][t1, q, 0])}
    assert after == {5, 7, 8}


def test_survivors_that_cannot_go_on_stop_the_mission_with_the_reason(paper):
    res = simulate(paper, 3, faults=[Fault(t=100, sensor=1), Fault(t=100, sensor=3)])
    assert not res.mission_complete
    assert res.steps == 99
    assert 'step 100' in res.extra['stop_reason']
    assert 'not connected' in res.extra['stop_reason']
    assert res.summary()['stop_reason'] == res.extra['stop_reason']
    late = simulate(paper, 3, faults=[Fault(t=30, sensor=5), Fault(t=30, sensor=7)])
    first = simulate(paper, 3).switch_times[0]    # task 1 is done there, task 2 cannot start
    assert not late.mission_complete and late.switch_times == [] and late.steps == first - 1
    assert late.extra['stop_reason'].startswith(f'step {first}: network dsn2')


def test_reconfigured_bounds_hold_over_many_runs(paper):
    for seed in range(10, 30):
        k = 2 + seed % 3
        res = simulate(paper, seed, faults=[Fault(t=5 + 10 * (seed % 7), sensor=k)])
        assert res.mission_complete
        assert res.violations() == {'estimation': 0, 'tracking': 0}, seed


def test_paper_bounds_do_not_support_reconfiguration(paper):
    res = simulate(paper, 1, bounds='paper', horizon=50, faults=[Fault(t=10, sensor=2)])
    assert not res.mission_complete and res.steps == 9
    assert res.extra['stop_reason'] == 'step 10: ' + NO_RECONFIGURATION
    with pytest.raises(ReconfigurationError, match='tight and oracle'):
        TaskSwitchController(paper, bounds='paper').reconfigure(10, [2])


def test_cli_simulate_with_faults(tmp_path, capsys):
    import json

    from dsn_core.cli import main
    out = tmp_path / 'f'
    assert main(['simulate', str(PAPER), '--fault', '100:1', '--fault', '100:3',
                 '--out', str(out)]) == 0
    s = json.loads((out / 'summary.json').read_text())
    assert not s['mission_complete'] and 'not connected' in s['stop_reason']
    assert 'mission stopped' in capsys.readouterr().out
    assert main(['simulate', str(PAPER), '--fault', '100']) == 2
    assert 'T:SENSOR' in capsys.readouterr().err
    assert main(['simulate', str(PAPER), '--fault', '100:99']) == 2
    assert 'unknown sensor' in capsys.readouterr().err


def test_redo_from_an_earlier_step_recomputes_the_survivors_steps(paper):
    """A survivor stuck one step behind the robot: Fault(T, s, redo=T - 2) rolls the survivors
    back to x_hat(T - 2) and redoes steps T - 2 and T - 1 over the survivor network; the
    robot's decisions before T stand."""
    from dsn_core import rng
    from dsn_core.estimator import consensus_round, feedback_control, local_update, measure

    T, dead = 150, 2
    default = simulate(paper, 3, faults=[Fault(T, dead)]).arrays['xhat']
    assert np.array_equal(simulate(paper, 3, faults=[Fault(T, dead, redo=T - 1)]).arrays['xhat'],
                          default, equal_nan=True)
    res = simulate(paper, 3, faults=[Fault(T, dead, redo=T - 2)])
    clean = simulate(paper, 3)
    a, c = res.arrays, clean.arrays
    assert res.mission_complete and res.violations() == {'estimation': 0, 'tracking': 0}
    assert res.extra['faults'] == [{'t': T, 'sensor': dead, 'redo': T - 2}]
    for key in ('x', 'u', 'xhat', 'f'):                     # rows before T as decided
        assert np.array_equal(a[key][:T - 1], c[key][:T - 1], equal_nan=True), key
    # x_hat(T) by hand: steps T-2 and T-1 from the clean x_hat(T-2), survivor network
    net = survivor_network(paper, paper.task(1).network, {dead})
    nz = rng.draw_noise(paper, 3)
    ids = list(a['sensor_ids'])
    xh = {i: c['xhat'][T - 3, ids.index(i)] for i in net.members}
    for t in (T - 2, T - 1):
        r, u_r = paper.task(1).reference.at(t - 1)
        vals = {i: local_update(paper.A, paper.B, net.gains[i], paper.sensors[i].C, xh[i],
                                feedback_control(paper.K, xh[i], r, u_r),
                                measure(paper.sensors[i].C, c['x'][t - 1], nz.v[i][t - 1]))
                for i in net.members}
        for _ in range(net.L):
            vals = {i: consensus_round(vals[i], [(j, vals[j]) for j in net.neighbours(i)],
                                       net.alpha) for i in net.members}
        xh = vals
    for i in net.members:
        assert np.array_equal(a['xhat'][T - 1, ids.index(i)], xh[i]), i
    assert not np.array_equal(a['xhat'][T - 1], default[T - 1], equal_nan=True)


def test_a_redo_step_outside_the_task_before_the_fault_is_refused(paper):
    from dsn_core.errors import DsnCoreError
    for redo in (150, 0):
        with pytest.raises(DsnCoreError, match='outside'):
            simulate(paper, 3, faults=[Fault(150, 2, redo=redo)])
    ctl = TaskSwitchController(paper)
    with pytest.raises(DsnCoreError, match=r'outside \[1, 9\]'):
        ctl.reconfigure(10, [2], redo=10)


def test_the_network_in_force_leaves_out_the_sensors_dead_by_its_redo_step(paper):
    """What a receipt mask of step t is over: the task's network without the sensors whose
    fault's redo step is t or earlier (a future network's dead member too, after its
    switch); a summary's fault record is the same Fault."""
    from dsn_core.faults import network_in_force
    faults = [Fault.from_record({'t': 150, 'sensor': 2, 'recovery': 1, 'redo': 147}),
              Fault.from_record({'t': 150, 'sensor': 6, 'recovery': 1, 'redo': 147})]
    assert faults[0] == Fault(150, 2, redo=147, recovery=1)
    assert network_in_force(paper, 1, faults, 146) is paper.task(1).network
    assert network_in_force(paper, 1, faults, 147).members == (1, 3, 4)
    assert network_in_force(paper, 2, faults, 500).members == (5, 7, 8)
    assert network_in_force(paper, 3, faults, 700) is paper.task(3).network
    with pytest.raises(ReconfigurationError):       # DSN 1 without 1 and 3: disconnected
        network_in_force(paper, 1, [Fault(150, 1), Fault(150, 3)], 149)


def test_a_fault_under_loss_with_late_masks_is_reproduced_from_the_masks_it_used(paper):
    """Emulated loss and masks the robot had late before a fault: the reconfiguration hands
    them over first, the survivors' masks of the redone step are over the survivor network,
    the certificate holds, and feeding the masks used (and when they were known) back
    reproduces the run bit for bit."""
    from dsn_core.loss import LossModel, RecordedReceipts
    T, dead, late_from = 150, 2, 145
    faults = [Fault(T, dead)]                                   # redo T - 1
    model = simulate(paper, 3, receipts=LossModel(0.2, 3), faults=faults)
    pattern = RecordedReceipts.from_arrays(model.receipts.to_arrays())   # a receipts.npz
    for t in range(late_from + 2, T):
        pattern.note_known(t, late_from - 1)
    first = simulate(paper, 3, receipts=pattern, faults=faults)
    assert first.mission_complete and first.violations() == {'estimation': 0, 'tracking': 0}
    assert not np.isfinite(first.arrays['h_c'][late_from + 1:T - 2]).any()  # masks still late
    assert np.isfinite(first.arrays['h_c'][T:T + 50]).all()   # certified again after the redo
    used = first.receipts
    assert dict(iter(used))[T - 1].shape == (5, 3)              # the redo's, over (1, 3, 4)
    assert used.masks(paper.task(1).network, T - 2).shape == (5, 4)      # the last before
    again = simulate(paper, 3, receipts=used, faults=faults)
    for key, arr in first.arrays.items():
        assert np.array_equal(again.arrays[key], arr, equal_nan=True), key


def test_a_redo_over_decisions_made_without_a_certificate_stops_the_mission(paper):
    """A redo from the first step whose masks were late: the decisions after it were made from
    estimates with no certified bound (their masks are superseded by the redo, in real time
    the dead sensor's never come), so nothing bounds the controls they applied, and the
    mission stops with the reason instead of restarting the survivors' chain; the stopped run
    is reproduced bit for bit from the masks it used."""
    from dsn_core.loss import LossModel, RecordedReceipts
    T, dead, late_from = 150, 2, 145
    faults = [Fault(T, dead, redo=late_from)]
    model = simulate(paper, 3, receipts=LossModel(0.2, 3), faults=faults)
    pattern = RecordedReceipts.from_arrays(model.receipts.to_arrays())
    for t in range(late_from + 2, T):
        pattern.note_known(t, late_from - 1)
    first = simulate(paper, 3, receipts=pattern, faults=faults)
    assert not first.mission_complete and first.steps == T - 1
    assert 'had no certified estimate' in first.extra['stop_reason']
    assert first.violations() == {'estimation': 0, 'tracking': 0}
    again = simulate(paper, 3, receipts=first.receipts, faults=faults)
    for key, arr in first.arrays.items():
        assert np.array_equal(again.arrays[key], arr, equal_nan=True), key


def _without_the_decisions(monkeypatch):
    """Reconfigurations that restart the chain as before the decisions were modelled."""
    from dsn_core import bounds
    plain = bounds.TightBounds.reconfigure
    monkeypatch.setattr(bounds.TightBounds, 'reconfigure',
                        lambda self, net, m, now, decisions=(): plain(self, net, m, now))


def test_a_redo_from_before_the_last_decision_is_certified_for_the_controls_applied(
        paper, monkeypatch):
    """The decisions of the steps a redo goes back over stand: their controls came from
    estimates the survivors' redo replaces. The restarted chain bounds the difference (the
    used estimate's bound plus the new reporting sensor's, through B K, as one extra
    process-noise term), so its bounds hold; a chain that ignored it (as before) is violated
    a dozen steps back and holds only by luck nearer."""
    T = 100
    deep = [simulate(paper, seed, faults=[Fault(T, 2, redo=88)]) for seed in (1, 2)]
    assert all(r.violations() == {'estimation': 0, 'tracking': 0} for r in deep)
    assert all(r.mission_complete for r in deep)          # the kicks die out (their tail decays)
    near = simulate(paper, 1, faults=[Fault(125, 2, redo=123)])     # the kill tests' T - 2
    assert near.mission_complete and near.violations() == {'estimation': 0, 'tracking': 0}
    reporting = simulate(paper, 1, faults=[Fault(T, 4)])          # x_hat(99) was sensor 4's
    assert reporting.mission_complete
    assert reporting.violations() == {'estimation': 0, 'tracking': 0}
    kept = simulate(paper, 1, faults=[Fault(T, 2)])               # sensor 4 keeps x_hat(99)
    with monkeypatch.context() as mp:
        _without_the_decisions(mp)
        blind = [simulate(paper, seed, faults=[Fault(T, 2, redo=88)]) for seed in (1, 2)]
        assert all(sum(r.violations().values()) > 0 for r in blind)
        plain_near = simulate(paper, 1, faults=[Fault(125, 2, redo=123)])
        plain_reporting = simulate(paper, 1, faults=[Fault(T, 4)])
        plain_kept = simulate(paper, 1, faults=[Fault(T, 2)])
    for key, arr in kept.arrays.items():                          # nothing to model
        assert np.array_equal(plain_kept.arrays[key], arr, equal_nan=True), key
    for res, plain, enters in ((near, plain_near, 124), (reporting, plain_reporting, T - 1)):
        a, b = res.arrays, plain.arrays
        for key in ('hbar_e', 'hbar_c', 'h_e', 'h_c'):
            assert np.array_equal(a[key][:enters], b[key][:enters]), key   # before x_hat(T)
            assert (a[key][enters:enters + 20] > b[key][enters:enters + 20]).all(), key
            assert (a[key][enters:400] >= b[key][enters:400]).all(), key


def test_a_redo_further_back_than_the_simulator_keeps_is_refused(paper, capsys):
    from dsn_core.cli import main
    from dsn_core.errors import DsnCoreError
    with pytest.raises(DsnCoreError, match='further back than the simulator keeps'):
        simulate(paper, 1, faults=[Fault(100, 2, redo=80)])
    assert main(['simulate', str(PAPER), '--fault', '100:2:80']) == 2
    assert 'redo step 80 is further back than the simulator keeps' in capsys.readouterr().err


def test_a_reconfiguration_whose_bounds_at_the_redo_step_are_uncertified_is_refused(paper):
    """A lossy robot that lacks the masks of a step before the redo step (in real time: those
    a dead sensor never sent) cannot restart the survivors' chain from a bound: it refuses the
    reconfiguration (the mission stops with the reason) instead of going on uncertified."""
    from dsn_core.loss import full_masks

    def robot(masks_of: list[int]) -> TaskSwitchController:
        ctl = TaskSwitchController(paper, lossy=True)
        for t in range(1, 6):
            ctl.step(t, paper.x1)
            if t in masks_of:
                ctl.receive_masks(t, full_masks(paper.task(1).network))
        return ctl
    with pytest.raises(ReconfigurationError, match=r'not certified .* \(redo step 5\)'):
        robot([1, 2, 3]).reconfigure(6, [2], redo=5)
    assert robot([1, 2, 3, 4]).reconfigure(6, [2], redo=5).members == (1, 3, 4)


def test_under_loss_the_decisions_a_redo_goes_back_over_are_certified_too(paper, monkeypatch):
    """The same under emulated loss: each such decision's part runs through a noise-free
    realised-pattern recursion over the survivors' masks; the bounds hold, are above the old
    chain's from x_hat(T) on and equal before, and the run is reproduced from its masks."""
    from dsn_core.loss import LossModel
    loss = LossModel(0.2, 5)
    cases = [(Fault(150, 2, redo=148), 149), (Fault(150, 4), 149)]
    runs = [simulate(paper, 5, receipts=loss, faults=[f]) for f, _ in cases]
    with monkeypatch.context() as mp:
        _without_the_decisions(mp)
        plain = [simulate(paper, 5, receipts=loss, faults=[f]) for f, _ in cases]
    for res, old, (f, enters) in zip(runs, plain, cases, strict=True):
        assert res.mission_complete, f
        assert res.violations() == {'estimation': 0, 'tracking': 0}, f
        a, b = res.arrays, old.arrays
        assert np.array_equal(a['h_c'][:enters], b['h_c'][:enters], equal_nan=True)
        both = np.isfinite(a['h_c'][enters:400]) & np.isfinite(b['h_c'][enters:400])
        assert both[:10].all()
        assert (a['h_c'][enters:400][both] >= b['h_c'][enters:400][both]).all()
        assert (a['h_c'][enters:enters + 10] > b['h_c'][enters:enters + 10]).all()
        again = simulate(paper, 5, receipts=res.receipts, faults=[f])
        for key, arr in a.items():
            assert np.array_equal(again.arrays[key], arr, equal_nan=True), key
