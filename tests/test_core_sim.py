"""Simulation properties: reference loop == vectorised engine, bounds never exceeded, the
trigger, determinism, and the per-node functions."""

from __future__ import annotations

import dataclasses
import zlib

import numpy as np
import pytest

from dsn_core import rng
from dsn_core.controller import TaskSwitchController, update_dwell, vector_norm
from dsn_core.errors import DsnCoreError
from dsn_core.estimator import (
    consensus_round,
    feedback_control,
    HandOver,
    local_update,
    network_round,
    SensorEstimator,
)
from dsn_core.loss import received_neighbours, round_slots
from dsn_core.montecarlo import run_montecarlo
from dsn_core.scenario import load_scenario, scenario_from_dict, with_noise
from dsn_core.simulate import simulate

from helpers import assert_close, PAPER, raw, variant


@pytest.mark.parametrize('which,bounds,horizon', [
    ('paper', 'tight', None), ('mixed', 'tight', None), ('paper', 'oracle', None),
    ('mixed', 'paper', 300)])
def test_reference_loop_equals_vectorised_engine(which, bounds, horizon, paper, mixed):
    sc = paper if which == 'paper' else mixed
    runs = 3
    mc = run_montecarlo(sc, runs, seed=sc.seed, bounds=bounds, horizon=horizon,
                        record_xhat=True)
    for j in range(runs):
        ref = simulate(sc, sc.seed + j, bounds=bounds, horizon=horizon)
        a = ref.arrays
        S = ref.steps
        assert S == mc.steps[j]
        assert ref.switch_times == [int(t) for t in mc.switch_times[j] if t >= 0]
        assert_close(a['x'], mc.x[:S, j])
        assert_close(a['u'], mc.u[:S, j])
        assert_close(a['xhat'], mc.xhat[:S, :, j])
        for name in ('f', 'hbar_e', 'hbar_c', 'h_e', 'h_c', 'est_error', 'track_error'):
            assert_close(a[name], getattr(mc, name)[:S, j])
        np.testing.assert_array_equal(a['eta'], mc.eta[:S, j])


def _check_never_exceeded(sc, runs, chunk=250):
    done = 0
    while done < runs:
        k = min(chunk, runs - done)
        mc = run_montecarlo(sc, k, seed=1000 + done)
        v = mc.violations()
        assert v == {'estimation': 0, 'tracking': 0}, v
        assert mc.complete.all(), np.array(mc.seeds)[~mc.complete]
        # the bounds really are used by the trigger, so they must not be vacuous
        assert np.nanmin(mc.h_e) < 0.1
        done += k


@pytest.mark.slow
def test_tight_bounds_never_exceeded_uniform_noise_1000_runs(paper):
    _check_never_exceeded(paper, 1000)


@pytest.mark.slow
def test_tight_bounds_never_exceeded_noise_at_its_bounds_1000_runs():
    sc = variant(PAPER, process='corner', measurement='corner', initial_error='corner')
    nz = rng.draw_noise(sc, 5, horizon=10)
    assert np.linalg.norm(nz.w, axis=1) == pytest.approx(sc.q_w)   # really at the bound
    assert np.linalg.norm(nz.e0[1]) == pytest.approx(sc.q_x)
    _check_never_exceeded(sc, 1000)


def test_noise_above_its_bound_is_counted_not_clipped():
    d = raw(PAPER)
    d['bounds']['q_w'] = 1e-5            # the real process noise is 1000x larger
    d['bounds']['q_v'] = 1e-5
    sc = scenario_from_dict(d)
    res = simulate(sc, 1, horizon=300)
    assert sum(res.violations().values()) > 0
    assert res.summary()['bound_violations'] > 0


def test_tight_switches_within_a_few_steps_of_the_oracle(paper):
    tight = run_montecarlo(paper, 200, seed=1, bounds='tight')
    oracle = run_montecarlo(paper, 200, seed=1, bounds='oracle')
    assert tight.complete.all() and oracle.complete.all()
    delay = tight.switch_times - oracle.switch_times
    # until the first switch both runs see the same trajectory and f_tight >= the true
    # distance, so the certified trigger can only be later
    assert (delay[:, 0] >= 0).all()
    assert np.abs(delay).max() <= 5, np.abs(delay).max()


def test_paper_bounds_are_astronomical_and_never_fire(paper):
    res = simulate(paper, 1, bounds='paper', horizon=400)
    a = res.arrays
    assert not res.mission_complete and res.switch_times == []
    assert 1e9 < a['hbar_e'][10] < 1e13          # order 1e10..1e11 (SPEC 5.1)
    assert (a['f'][2:] > 1e9).all() and a['f'][1] > 1e5
    assert res.violations() == {'estimation': 0, 'tracking': 0}


def test_a_seed_fixes_every_number(paper):
    a = simulate(paper, 3, horizon=200).arrays
    b = simulate(paper, 3, horizon=200).arrays
    c = simulate(paper, 4, horizon=200).arrays
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    assert not np.array_equal(a['x'], c['x'])


def test_named_streams_are_independent(paper):
    e_before = rng.initial_error(paper, 9, 3)
    rng.process_noise(paper, 9, 100)            # drawing elsewhere changes nothing
    np.testing.assert_array_equal(rng.initial_error(paper, 9, 3), e_before)
    assert not np.array_equal(rng.initial_error(paper, 9, 4), e_before)
    w = rng.process_noise(paper, 9, 50)
    assert (np.abs(w) <= paper.process_noise.half_width).all()
    np.testing.assert_array_equal(rng.process_noise(paper, 9, 10), w[:10])


@pytest.mark.parametrize('name', ['process', 'measurement/3', 'initial/12', ''])
def test_batched_stream_states_are_numpys(name):
    seeds = [0, 1, 7, 2 ** 31, 2 ** 32 - 1, 2 ** 32, 2 ** 64 + 3, 2 ** 127 + 11, 2 ** 128 - 1]
    got = rng._pcg64_states(seeds, zlib.crc32(name.encode('utf-8')))
    for s, (state, inc) in zip(seeds, got, strict=True):
        want = rng.stream(s, name).bit_generator.state
        assert want['state'] == {'state': state, 'inc': inc}, s
        assert (want['has_uint32'], want['uinteger']) == (0, 0)


@pytest.mark.parametrize('distribution', ['uniform', 'corner'])
@pytest.mark.parametrize('which', ['paper', 'mixed'])
def test_batched_draws_are_the_streams_draws(which, distribution, paper, mixed):
    sc = with_noise(paper if which == 'paper' else mixed, distribution)
    seeds = [2 ** 32 - 2, 2 ** 32 - 1, 2 ** 32, 5, 5, 2 ** 130]  # the last: draw_noise's path
    for s, got in zip(seeds, rng.draw_noise_runs(sc, seeds, horizon=40), strict=True):
        want = rng.draw_noise(sc, s, horizon=40)
        assert got.w.tobytes() == want.w.tobytes()
        for i in sorted(sc.sensors):
            assert got.v[i].tobytes() == want.v[i].tobytes()
            assert got.e0[i].tobytes() == want.e0[i].tobytes()
    with pytest.raises(ValueError):                  # as SeedSequence raises for stream()
        list(rng.draw_noise_runs(sc, [3, -1], horizon=40))


@pytest.mark.parametrize('distribution', ['uniform', 'corner'])
def test_streams_drawn_in_blocks_are_one_draw(distribution, mixed):
    sc = with_noise(mixed, distribution)               # sensor 3 measures M = 2
    seeds = [4, 2 ** 64 + 1]
    st = rng.RunStreams(sc, seeds)
    for j, s in enumerate(seeds):
        want = rng.draw_noise(sc, s, horizon=40)
        blocks = (1, 3, 7, 29)                          # odd: corner keeps a 32-bit half
        w = np.concatenate([st.process(j, b) for b in blocks])
        assert w.tobytes() == want.w.tobytes()
        for i in sorted(sc.sensors):
            v = np.concatenate([st.measurement(j, i, b) for b in blocks])
            assert v.tobytes() == want.v[i].tobytes()
            assert st.initial(j, i).tobytes() == want.e0[i].tobytes()


def test_consensus_round_sums_neighbours_in_ascending_id():
    own = np.array([1.0, 2.0])
    nb = [(7, np.array([0.1, 0.2])), (2, np.array([3.0, -1.0]))]
    got = consensus_round(own, nb, 0.25)
    want = own - 0.25 * ((own - nb[1][1]) + (own - nb[0][1]))
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(consensus_round(own, nb[::-1], 0.25), got)


def test_consensus_round_has_the_bits_of_numpys_elementwise_expression():
    """The component-by-component round is numpy's ``own - alpha * sum_j (own - x_j)`` (zero
    accumulator, ascending ids) to the bit, on arrays and tuples alike."""
    rs = np.random.default_rng(5)
    for k in range(3000):
        n, deg = 1 + k % 6, k % 4
        scale = 10.0 ** rs.integers(-200, 200)
        own = rs.standard_normal(n) * scale
        own[rs.random(n) < 0.1] = -0.0
        nb = [(int(j), rs.standard_normal(n) * scale) for j in rs.permutation(9)[:deg]]
        alpha = float(rs.uniform(0.01, 0.5))
        acc = np.zeros(n)
        for _, xj in sorted(nb, key=lambda p: p[0]):
            acc = acc + (own - xj)
        want = (own - alpha * acc).tobytes()
        assert np.array(consensus_round(own, nb, alpha)).tobytes() == want
        as_tuples = [(j, tuple(x.tolist())) for j, x in nb]
        assert np.array(consensus_round(tuple(own.tolist()), as_tuples, alpha)).tobytes() == want
    with pytest.raises(ValueError, match='3 components, expected 2'):
        consensus_round((1.0, 2.0), [(1, (1.0, 2.0, 3.0))], 0.25)


def test_network_round_is_every_members_consensus_round_to_the_bit(paper):
    """The batched rounds of the ROS-free loop (``network_round`` over ``round_slots``) are
    each member's own ``consensus_round`` over the neighbours its mask says arrived: random
    graphs (isolated members, irregular and regular degrees), masks or none, -0.0, infinities
    and values over 400 decades."""
    rs = np.random.default_rng(11)
    base = paper.task(1).network
    for k in range(400):
        N = 1 + k % 9
        ids = tuple(sorted(int(i) for i in rs.choice(40, size=N, replace=False)))
        pairs = [(a, b) for x, a in enumerate(ids) for b in ids[x + 1:]]
        keep = rs.random(len(pairs)) < (1.0 if k % 5 == 0 else rs.uniform(0.1, 0.9))
        net = dataclasses.replace(base, name=f'g{k}', members=ids, L=1 + k % 3,
                                  edges=tuple(p for p, y in zip(pairs, keep, strict=True) if y),
                                  alpha=float(rs.uniform(0.01, 0.5)))
        n = 1 + k % 4
        x = rs.standard_normal((N, n)) * 10.0 ** rs.integers(-200, 200, size=(N, 1))
        x[rs.random((N, n)) < 0.1] = -0.0
        if k % 7 == 0:
            x[rs.integers(N), rs.integers(n)] = rs.choice([np.inf, -np.inf])
        deg = [len(net.neighbours(i)) for i in ids]
        masks = None if k % 2 else np.array(
            [[int(rs.integers(0, 2 ** d)) for d in deg] for _ in range(net.L)], dtype=np.uint64)
        index, heard = round_slots(net, masks)
        want = {i: tuple(x[a].tolist()) for a, i in enumerate(ids)}
        got = x
        for rnd in range(net.L):
            with np.errstate(invalid='ignore'):      # inf - inf, as the scalar round does
                got = network_round(got, index, heard[rnd], net.alpha)
            want = {i: consensus_round(want[i], [
                (j, want[j]) for j in (net.neighbours(i) if masks is None else
                                       received_neighbours(net, i, int(masks[rnd, a])))],
                net.alpha) for a, i in enumerate(ids)}
            assert got.tobytes() == np.array([want[i] for i in ids]).tobytes(), (k, rnd)


def test_vector_norm_has_the_bits_of_numpys_norm():
    rs = np.random.default_rng(3)
    for k in range(2000):
        v = rs.standard_normal(1 + k % 6) * 10.0 ** rs.integers(-150, 150)
        assert vector_norm(v) == float(np.linalg.norm(v))
    assert vector_norm(np.array([-0.0, 0.0])) == 0.0


def test_network_neighbours_are_the_edges_of_each_member(paper, mixed):
    for sc in (paper, mixed):
        for task in sc.tasks:
            net = task.network
            for i in [*net.members, 99]:
                want = sorted({b for a, b in net.edges if a == i}
                              | {a for a, b in net.edges if b == i})
                assert net.neighbours(i) == tuple(want)


def test_sensor_class_matches_the_pure_functions(paper):
    s = SensorEstimator(paper, 2, paper.x1 + 1.0)
    y = np.array([20.3])
    t = 5
    r, u_r = paper.task(1).reference.at(t - 1)
    u_hat = feedback_control(paper.K, s.xhat, r, u_r)
    want = local_update(paper.A, paper.B, paper.task(1).network.gains[2], paper.sensors[2].C,
                        s.xhat, u_hat, y)
    np.testing.assert_array_equal(s.local_update(t, y), want)


def test_handover_overwrites_and_deactivates(paper):
    old = SensorEstimator(paper, 1, paper.x1)
    new = SensorEstimator(paper, 5, paper.x1 + 3.0)
    assert old.active and not new.active
    msg = HandOver(eta=2, t=400, xhat=np.arange(4.0), reporting=5,
                   recipients=(1, 2, 3, 4, 5, 6, 7, 8))
    old.receive_handover(msg)
    new.receive_handover(msg)
    assert not old.active
    assert new.active and new.eta == 2 and new.t_start == 400 and new.is_reporting
    np.testing.assert_array_equal(new.xhat, np.arange(4.0))
    np.testing.assert_array_equal(new.reference_at(400)[0], paper.task(2).reference.r[0])


def test_simulated_handover_gives_every_new_member_the_reporting_estimate(mixed):
    res = simulate(mixed, 7)
    a = res.arrays
    t_sw = res.switch_times[0]
    ids = list(a['sensor_ids'])
    k = t_sw - 1
    s_old = mixed.task(1).network.reporting
    # after the switch only the new network's members carry estimates
    after = a['xhat'][k + 1]
    active = {ids[q] for q in range(len(ids)) if not np.isnan(after[q, 0])}
    assert active == set(mixed.task(2).network.members)
    # and sensor 3 (in both networks) was not skipped: it kept running through the switch
    assert not np.isnan(a['xhat'][k, ids.index(3), 0])
    assert a['eta'][k] == 1 and a['eta'][k + 1] == 2
    assert s_old in mixed.task(1).network.members


def test_dwell_modes():
    assert update_dwell(1, True, 'consecutive') == 2
    assert update_dwell(5, False, 'consecutive') == 0
    assert update_dwell(5, False, 'cumulative') == 5


def test_cumulative_dwell_never_later_than_consecutive():
    d = raw(PAPER)
    d['trigger']['dwell_mode'] = 'cumulative'
    cum = simulate(scenario_from_dict(d), 2)
    con = simulate(load_scenario(PAPER), 2)
    assert cum.mission_complete
    assert cum.switch_times[0] <= con.switch_times[0]


def test_oracle_needs_the_true_state(paper):
    robot = TaskSwitchController(paper, bounds='oracle')
    with pytest.raises(DsnCoreError, match='true state'):
        robot.step(1, paper.x1)
    with pytest.raises(DsnCoreError, match='bounds must be one of'):
        TaskSwitchController(paper, bounds='loose')


def test_trajectory_difference_finds_a_single_flipped_bit(paper):
    from dsn_core.simulate import trajectory_difference
    a = simulate(paper, 3, horizon=30).arrays
    b = {k: v.copy() for k, v in a.items()}
    assert np.isnan(a['xhat']).any()  # inactive sensors: NaN equals NaN
    assert trajectory_difference(a, b) is None
    b['h_e'][7] = np.nextafter(b['h_e'][7], np.inf)
    assert trajectory_difference(a, b) == 'h_e differs at [[7]]'
    b = {k: v.copy() for k, v in a.items()}
    b['eta'] = b['eta'].astype(np.int32)
    assert 'eta' in (trajectory_difference(a, b) or '')
    del b['eta']
    assert trajectory_difference(a, b) is not None
