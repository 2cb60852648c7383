"""dsn_bag.rows: how the collector (live and replayed) puts a row together."""

from __future__ import annotations

import numpy as np
import pytest

from dsn_bag import rows
from dsn_msgs_py.errors import DecodeError
from dsn_msgs_py.messages import Estimate, ReconfigMessage, TriggerStatus

X = np.arange(4.0)


def _diag(t: int, gen: int = 0, members: tuple[int, ...] = ()) -> TriggerStatus:
    return TriggerStatus(t=t, eta=1, eta_next=1, m=t - 1, f=1.0, radius=5.0, h_e=1.0, h_c=1.0,
                       g_e=1.0, g_c=1.0, hbar_e=1.0, hbar_c=1.0, dwell=0, hit=False,
                       mission_complete=False, r=X, gen=gen, members=members)


def _rc(phase: str, *, t: int = 10, gen: int = 0, seq: int = 1, members=(1, 3, 4),
        dead=(2,), redo: int = 0, progress=()) -> ReconfigMessage:
    return ReconfigMessage(t=t, eta=1, gen=gen, phase=phase, seq=seq,
                           reporting=4 if phase == 'go' else 0,
                           members=() if phase == 'stop' else members, dead=dead, redo=redo,
                           progress=progress)


def test_estimates_are_kept_by_generation(paper):
    store: rows.EstimateStore = {}
    rows.keep_estimate(store, Estimate(t=5, sender=1, epoch=1, xhat=X, gen=0))
    rows.keep_estimate(store, Estimate(t=5, sender=1, epoch=1, xhat=X + 1, gen=1))
    assert np.array_equal(store[5][1][0], X) and np.array_equal(store[5][1][1], X + 1)
    with pytest.raises(DecodeError, match='already received') as info:
        rows.keep_estimate(store, Estimate(t=5, sender=1, epoch=1, xhat=X, gen=1))
    assert info.value.code == 'duplicate'


def test_a_row_needs_every_member_of_the_generation_in_force(paper):
    store: rows.EstimateStore = {}
    for i in (1, 2, 3, 4):
        rows.keep_estimate(store, Estimate(t=7, sender=i, epoch=1, xhat=X + i))
    assert set(rows.row_estimates(paper, _diag(7), store)) == {1, 2, 3, 4}
    # after a reconfiguration at 7 the survivors send x_hat(7) again: gen 0 is not enough
    assert rows.row_estimates(paper, _diag(7, gen=1, members=(1, 3, 4)), store) is None
    for i in (1, 3, 4):
        rows.keep_estimate(store, Estimate(t=7, sender=i, epoch=1, xhat=X - i, gen=1))
    got = rows.row_estimates(paper, _diag(7, gen=1, members=(1, 3, 4)), store)
    assert set(got) == {1, 3, 4} and np.array_equal(got[3], X - 3)
    # ... and the row decided before it keeps its own generation's values
    assert np.array_equal(rows.row_estimates(paper, _diag(7), store)[3], X + 3)


def test_only_estimates_the_progress_allows_may_be_lost(paper):
    got = rows.Collected()
    for t in (8, 9):
        for i in (1, 3, 4):   # sensor 2 died before sending x_hat(9); 1 is stuck in step 8
            if (t, i) != (9, 1):
                rows.keep_estimate(got.estimates, Estimate(t=t, sender=i, epoch=1, xhat=X))
    rows.keep_estimate(got.estimates, Estimate(t=8, sender=2, epoch=1, xhat=X))
    assert rows.row_estimates(paper, _diag(9), got.estimates, got.recoveries) is None
    new = got.note_reconfig(_rc('halt'))                  # found awaiting x_hat(10)
    assert new == [{'t': 10, 'sensor': 2, 'recovery': 1}]
    assert rows.row_estimates(paper, _diag(9), got.estimates, got.recoveries) is None
    got.note_reconfig(_rc('go', gen=1, redo=8, progress=((1, 8), (3, 9), (4, 10))))
    assert got.faults == [{'t': 10, 'sensor': 2, 'recovery': 1, 'redo': 8}]
    est = rows.row_estimates(paper, _diag(9), got.estimates, got.recoveries)
    assert set(est) == {3, 4} and rows.lost_estimates(paper, _diag(9), est) == [1, 2]
    # row 8: everybody had completed step 7, and the dead sensor's x_hat(8) is in
    assert set(rows.row_estimates(paper, _diag(8), got.estimates, got.recoveries)) == \
        {1, 2, 3, 4}
    # a row of the new generation waits for everybody's redone estimate
    assert rows.row_estimates(paper, _diag(9, gen=1, members=(1, 3, 4)), got.estimates,
                              got.recoveries) is None


def test_a_stop_without_answers_allows_only_the_dead_sensors_last_estimate(paper):
    got = rows.Collected()
    for t in (8, 9):
        for i in (1, 3, 4):
            rows.keep_estimate(got.estimates, Estimate(t=t, sender=i, epoch=1, xhat=X))
    got.note_reconfig(_rc('stop', dead=(2,)))
    assert got.faults == [{'t': 10, 'sensor': 2, 'recovery': 1}]
    assert set(rows.row_estimates(paper, _diag(9), got.estimates, got.recoveries)) == {1, 3, 4}
    assert rows.row_estimates(paper, _diag(8), got.estimates, got.recoveries) is None  # 2's


def test_a_lost_estimate_is_nan_and_left_out_of_the_error(paper):
    from dsn_core.simulate import Recorder
    rec = Recorder(paper)
    x = np.zeros(4)
    est = {1: X, 3: X * 0.5, 4: X * 0.25}            # 2 is a member but its estimate is lost
    rec.add_row(9, x, est, np.zeros(paper.p), 1, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, x, 0)
    a = rec.arrays()
    ids = list(a['sensor_ids'])
    assert np.isnan(a['xhat'][0, ids.index(2)]).all()
    assert a['est_error'][0] == pytest.approx(np.linalg.norm(X))


def test_the_states_of_a_step_come_from_its_row_or_the_decision_before(paper):
    """What the recorder checks for finiteness at the start of step t (simulate's rule):
    x(t) and the members' x_hat_i(t); the members from row t's decision or, while it is
    missing (refused on the wire: a term overflowed), from the decision at t - 1."""
    got = rows.Collected()
    members = paper.task(1).network.members
    assert got.step_states(paper, 1) is None                  # nothing yet
    got.truth[1] = X
    assert got.step_states(paper, 1) is None                  # estimates missing
    for i in members:
        rows.keep_estimate(got.estimates, Estimate(t=1, sender=i, epoch=1, xhat=X + i))
    x, xhat = got.step_states(paper, 1)                       # no decision yet: task 1
    assert np.array_equal(x, X) and sorted(xhat) == sorted(members)
    got.truth[2] = 2 * X
    for i in members:
        rows.keep_estimate(got.estimates, Estimate(t=2, sender=i, epoch=1, xhat=X - i))
    assert got.step_states(paper, 2) is None                  # no decision at 1 or 2
    got.diags[1] = _diag(1)
    x, xhat = got.step_states(paper, 2)                       # from the decision at 1
    assert np.array_equal(x, 2 * X) and np.array_equal(xhat[members[0]], X - members[0])
    got.diags[2] = _diag(2, members=tuple(members[:2]))       # row 2's own members win
    assert sorted(got.step_states(paper, 2)[1]) == sorted(members[:2])
    del got.diags[2]
    got.faults.append({'t': 2, 'sensor': members[-1], 'recovery': 1})
    assert got.step_states(paper, 2) is None                  # with faults: the row's own


def test_the_receipt_pattern_keeps_each_configurations_attempt_over_its_network():
    """Step 10 computed over DSN 1 (generation 0), then redone without the dead sensor 2
    (generation 1): both attempts, each over its network, the redo last. Step 11 has only
    survivors' masks of generation 0 (sensor 2 died in it and the mission stopped there, no
    redo): no masks, and the real-time summary still adds up (CI once saw the recorder take
    those masks for the survivors' network and crash)."""
    from types import SimpleNamespace

    from dsn_bag.timing import RealTimeLog
    from dsn_core.faults import survivor_network
    from dsn_core.scenario import load_scenario

    from helpers import PAPER
    sc = load_scenario(PAPER)
    dsn1 = sc.task(1).network
    without_2 = survivor_network(sc, dsn1, {2})
    rt = RealTimeLog()
    for i in dsn1.members:
        rt.receipts[(10, i, 0)] = (3,) * dsn1.L
    for i in without_2.members:
        rt.receipts[(10, i, 1)] = (1,) * dsn1.L
        rt.receipts[(11, i, 0)] = (3,) * dsn1.L
    diags = {t: SimpleNamespace(t=t, masks_through=t - 1, mission_complete=False, eta_next=1)
             for t in (10, 11)}
    pattern = rt.pattern(sc, diags, lambda t, g: {2} if g == 1 else set())
    assert pattern.steps() == [10]
    assert pattern.masks(without_2, 10).shape == (dsn1.L, 3)
    assert pattern.masks(dsn1, 10).shape == (dsn1.L, 4)
    summary = rt.summary(sc, diags, rate=0.25, dead=lambda t, g: set())
    assert summary['deadline_misses']['consensus_values'] == 0
    assert summary['steps_without_masks'] == 1               # step 11: what it missed is unknown
    for t in (10, 11, 12):
        rt.keep_timing(SimpleNamespace(t=t, release=0.04 * t, control_in=0.04 * t + 0.01,
                                       control_late=False))
    summary = rt.summary(sc, diags, rate=0.25, dead=lambda t, g: set())
    assert summary['steps_judged'] == 2 and summary['steps_on_time'] == 1  # 10, not 11
