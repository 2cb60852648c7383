"""dsn_msgs_py.rows: how the collector (live and replayed) puts a row together."""

from __future__ import annotations

import numpy as np
import pytest

from dsn_msgs_py import rows
from dsn_msgs_py.errors import DecodeError
from dsn_msgs_py.messages import Diagnostics, Estimate

X = np.arange(4.0)


def _diag(t: int, gen: int = 0, members: tuple[int, ...] = ()) -> Diagnostics:
    return Diagnostics(t=t, eta=1, eta_next=1, m=t - 1, f=1.0, h_e=1.0, h_c=1.0, g_e=1.0,
                       g_c=1.0, hbar_e=1.0, hbar_c=1.0, dwell=0, hit=False,
                       mission_complete=False, r=X, gen=gen, members=members)


def test_a_later_generation_supersedes_and_an_earlier_one_is_dropped(paper):
    store: rows.EstimateStore = {}
    rows.keep_estimate(store, Estimate(t=5, sender=1, epoch=1, xhat=X, gen=0))
    rows.keep_estimate(store, Estimate(t=5, sender=1, epoch=1, xhat=X + 1, gen=1))
    rows.keep_estimate(store, Estimate(t=5, sender=1, epoch=1, xhat=X + 2, gen=0))  # late
    assert store[5][1][0] == 1 and np.array_equal(store[5][1][1], X + 1)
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


def test_only_the_estimate_before_a_fault_may_be_lost(paper):
    store: rows.EstimateStore = {}
    for i in (1, 3, 4):   # sensor 2 died before sending x_hat(9)
        rows.keep_estimate(store, Estimate(t=9, sender=i, epoch=1, xhat=X))
    assert rows.row_estimates(paper, _diag(9), store) is None
    got = rows.row_estimates(paper, _diag(9), store, dead={2: 10})   # found awaiting x_hat(10)
    assert set(got) == {1, 3, 4} and rows.lost_estimates(paper, _diag(9), got) == [2]
    assert rows.row_estimates(paper, _diag(9), store, dead={2: 12}) is None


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
