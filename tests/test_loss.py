"""Receipt patterns (issues 6, 15): the directional receipt stream, masks, the partial rounds
over the received values, the engines under loss, the sweep and its command line."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
import zlib

import numpy as np
import pytest

from dsn_core import design
from dsn_core.cli import main
from dsn_core.errors import DsnCoreError, LossModelError
from dsn_core.estimator import consensus_round
from dsn_core.loss import (
    ALL_RECEIVED,
    check_masks,
    emulated_masks,
    full_masks,
    LossModel,
    lost_any,
    mask_bytes,
    mask_of,
    receipt_uniform,
    received_neighbours,
    RecordedReceipts,
    round_matrices,
    step_matrices,
)
from dsn_core.montecarlo import run_montecarlo
from dsn_core.simulate import simulate
from dsn_core.sweep import loss_sweep

from helpers import assert_close, MIXED

M64 = 2 ** 64 - 1


def _reference_uniform(seed: int, t: int, rnd: int, i: int, j: int) -> float:
    """The documented hash in plain Python integers (an independent implementation)."""
    def mix(z: int) -> int:
        z = (z + 0x9E3779B97F4A7C15) & M64
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & M64
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & M64
        return z ^ (z >> 31)

    h = mix(seed ^ zlib.crc32(b'dsn_nav/receipt'))
    for v in (t, rnd, i, j):
        h = mix(h ^ v)
    return (h >> 11) * 2.0 ** -53


# --- the receipt stream ---------------------------------------------------------------------

def test_receipt_uniform_is_the_documented_hash_directional_and_in_unit_interval():
    gen = np.random.default_rng(0)
    differ = 0
    for _ in range(200):
        seed = int(gen.integers(0, 2 ** 63))
        t, rnd, a, b = (int(v) for v in gen.integers(0, 10_000, size=4))
        u = receipt_uniform(seed, t, rnd, a, b)
        assert isinstance(u, float) and 0.0 <= u < 1.0
        assert u == _reference_uniform(seed, t, rnd, a, b)
        differ += u != receipt_uniform(seed, t, rnd, b, a)
    assert differ >= 195                       # the two directions are separate draws
    assert receipt_uniform(M64, 1, 1, 1, 2) == _reference_uniform(M64, 1, 1, 1, 2)


def test_receipt_uniform_vectorised_equals_scalar_in_any_order():
    gen = np.random.default_rng(1)
    n = 500
    seeds = gen.integers(0, 2 ** 63, size=n)
    t, rnd, a, b = (gen.integers(0, 3000, size=n) for _ in range(4))
    vec = receipt_uniform(seeds, t, rnd, a, b)
    perm = gen.permutation(n)
    assert np.array_equal(vec[perm], receipt_uniform(seeds[perm], t[perm], rnd[perm], a[perm],
                                                     b[perm]))
    scal = [receipt_uniform(int(s), int(x), int(y), int(p), int(q))
            for s, x, y, p, q in zip(seeds, t, rnd, a, b, strict=True)]
    assert np.array_equal(vec, np.array(scal))


@pytest.mark.parametrize('p', [0.05, 0.2, 0.5])
def test_empirical_loss_rate_matches_p_and_directions_are_independent(p):
    n = 200_000
    k = np.arange(n)
    u = receipt_uniform(7, 1 + k // 20, 1 + k % 5, 3 + k % 4, 4 + k % 4)
    assert abs(float(np.mean(u < p)) - p) < 5 * math.sqrt(p * (1 - p) / n)
    v = receipt_uniform(7, 1 + k, 2, 3, 4) < p
    w = receipt_uniform(7, 1 + k, 2, 4, 3) < p        # the other direction of the same link
    assert abs(float(np.mean(v & w)) - p * p) < 5 * math.sqrt(p * p * (1 - p * p) / n)


def test_the_receipt_stream_depends_on_every_argument():
    base = receipt_uniform(1, 10, 2, 3, 4)
    assert len({base, receipt_uniform(2, 10, 2, 3, 4), receipt_uniform(1, 11, 2, 3, 4),
                receipt_uniform(1, 10, 3, 3, 4), receipt_uniform(1, 10, 2, 3, 5),
                receipt_uniform(1, 10, 2, 4, 3)}) == 6


@pytest.mark.parametrize('kwargs,field', [
    ({'probability': -0.1, 'seed': 1}, 'probability'),
    ({'probability': 1.0, 'seed': 1}, 'probability'),
    ({'probability': float('nan'), 'seed': 1}, 'probability'),
    ({'probability': '0.1', 'seed': 1}, 'probability'),
    ({'probability': 0.1, 'seed': -1}, 'seed'),
    ({'probability': 0.1, 'seed': 2 ** 63}, 'seed'),
    ({'probability': 0.1, 'seed': 1.5}, 'seed'),
])
def test_loss_model_is_validated_naming_the_field(kwargs, field):
    with pytest.raises(LossModelError) as info:
        LossModel(**kwargs)
    assert info.value.field == field
    assert isinstance(info.value, ValueError) and isinstance(info.value, DsnCoreError)
    assert str(info.value).startswith(f'{field}: ')


def test_negative_counters_are_refused():
    with pytest.raises(LossModelError, match='^t: '):
        receipt_uniform(1, -1, 1, 1, 2)


# --- masks ------------------------------------------------------------------------------------

@pytest.mark.parametrize('which', ['paper', 'mixed'])
def test_masks_say_who_received_whom(which, paper, mixed):
    sc = paper if which == 'paper' else mixed
    loss = LossModel(0.4, 11)
    for task in sc.tasks:
        net = task.network
        seeds = np.array([11, 12, 13])
        for t in range(1, 30):
            M = loss.masks(net, t)
            assert M.shape == (net.L, net.size) and M.dtype == np.uint64
            check_masks(net, M, t)
            batch = emulated_masks(net, seeds, t, 0.4)
            for r, s in enumerate(seeds):
                assert np.array_equal(batch[r], LossModel(0.4, int(s)).masks(net, t))
            for rnd in range(1, net.L + 1):
                for a, i in enumerate(net.members):
                    got = received_neighbours(net, i, int(M[rnd - 1, a]))
                    assert got == tuple(j for j in net.neighbours(i)
                                        if loss.received(t, rnd, i, j))
                    assert mask_of(net, i, got) == int(M[rnd - 1, a])
        assert np.array_equal(LossModel(0.0, 3).masks(net, 5), full_masks(net))
        assert not lost_any(net, full_masks(net))


def test_bad_masks_are_refused(paper):
    net = paper.task(1).network
    with pytest.raises(LossModelError, match='shape'):
        check_masks(net, np.zeros((net.L + 1, net.size), dtype=np.uint64), 3)
    bad = full_masks(net).copy()
    bad[0, 0] = 4                                   # a third neighbour on a ring
    with pytest.raises(LossModelError, match='degree'):
        check_masks(net, bad, 3)
    with pytest.raises(LossModelError, match='non-negative'):
        RecordedReceipts({1: np.array([[-1]])})


def test_per_network_arrays_are_kept_per_network_and_read_only(paper, mixed):
    """check_masks, lost_any and round_matrices reuse a network's full masks and slots: each
    network gets its own, callers cannot change them, full_masks stays a fresh array."""
    for sc in (paper, mixed):
        for task in sc.tasks:
            net = task.network
            full = full_masks(net)
            full[0, 0] = 0                             # the caller's copy only
            assert not lost_any(net, full_masks(net)) and lost_any(net, full)
            lossless = np.linalg.matrix_power(np.eye(net.size) - net.alpha * net.laplacian,
                                              net.L)
            first = step_matrices(net, full_masks(net))
            for _ in range(2):                         # computed, then reused
                again = step_matrices(net, full_masks(net))
                assert np.array_equal(again, first)
                assert np.allclose(again, lossless, rtol=0, atol=1e-14)
                check_masks(net, full_masks(net), 1)
    big = full_masks(mixed.task(1).network)
    if big.shape != full_masks(paper.task(1).network).shape:
        with pytest.raises(LossModelError):
            check_masks(paper.task(1).network, big, 2)


def test_recorded_receipts_round_trip_and_unknown_steps(paper, mixed):
    rec = RecordedReceipts()
    rec.record(3, LossModel(0.3, 1).masks(paper.task(1).network, 3))
    rec.record(9, LossModel(0.3, 1).masks(mixed.task(2).network, 9))
    back = RecordedReceipts.from_arrays(rec.to_arrays())
    assert back.steps() == [3, 9] == rec.steps()
    for (t, a), (u, b) in zip(rec, back, strict=True):
        assert t == u and np.array_equal(a, b)
    assert back.masks(paper.task(1).network, 4) is None          # unknown
    assert np.array_equal(mask_bytes(paper.task(1).network) * np.ones(1), [5])  # 4 x 2 x 5 bits


# --- the partial round ------------------------------------------------------------------------

@pytest.mark.parametrize('which', ['paper', 'mixed'])
def test_the_partial_round_is_the_alpha_rule_over_the_received_values(which, paper, mixed):
    sc = paper if which == 'paper' else mixed
    gen = np.random.default_rng(3)
    for task in sc.tasks:
        net = task.network
        # Nothing lost: exactly I - alpha L, on every graph (the star and the path too).
        full = round_matrices(net, full_masks(net)[0])
        assert np.array_equal(full, np.eye(net.size) - net.alpha * net.laplacian)
        assert np.allclose(step_matrices(net, full_masks(net)),
                           design.consensus_matrix(net.laplacian, net.alpha, net.L),
                           rtol=0, atol=1e-14)
        for t in range(1, 40):
            loss = LossModel(float(gen.choice([0.0, 0.3, 0.6, 0.9])), int(gen.integers(0, 99)))
            M = loss.masks(net, t)
            X = {i: gen.normal(scale=50.0, size=sc.n) for i in net.members}
            new = {i: consensus_round(X[i], [(j, X[j]) for j in
                                             received_neighbours(net, i, int(M[0, a]))],
                                      net.alpha)
                   for a, i in enumerate(net.members)}
            W = round_matrices(net, M[0])
            assert np.allclose(W.sum(axis=1), 1.0, rtol=0, atol=1e-15)   # row-stochastic
            Xm = np.stack([X[i] for i in net.members])
            assert np.allclose(W @ Xm, np.stack([new[i] for i in net.members]), rtol=1e-13,
                               atol=1e-11)


@pytest.mark.parametrize('which', ['paper', 'mixed'])
def test_nothing_lost_is_the_lossless_run_bit_for_bit(which, paper, mixed):
    sc = paper if which == 'paper' else mixed
    ref = simulate(sc, 4)
    for pattern in (ALL_RECEIVED, LossModel(0.0, 4)):
        got = simulate(sc, 4, receipts=pattern)
        assert got.switch_times == ref.switch_times and got.steps == ref.steps
        for name, arr in ref.arrays.items():
            assert np.array_equal(got.arrays[name], arr, equal_nan=True), name
        assert got.summary()['uncertified_steps'] == 0
    assert ref.receipts is None and 'loss_probability' not in ref.summary()


@pytest.mark.parametrize('which,p', [('paper', 0.3), ('mixed', 0.5)])
def test_a_recorded_pattern_reproduces_the_run_bit_for_bit(which, p, paper, mixed, tmp_path):
    sc = paper if which == 'paper' else mixed
    run = simulate(sc, 5, receipts=LossModel(p, 5), horizon=260)
    assert run.receipts is not None and run.receipts.steps() == list(range(1, 261))
    assert any(lost_any(sc.task(1).network, m) for t, m in run.receipts if t < 200)
    run.write(tmp_path)
    with np.load(tmp_path / 'receipts.npz') as data:
        loaded = RecordedReceipts.from_arrays({k: np.array(data[k]) for k in data.files})
    for pattern in (run.receipts, loaded):
        again = simulate(sc, 5, receipts=pattern, horizon=260)
        assert again.switch_times == run.switch_times
        for name, arr in run.arrays.items():
            assert np.array_equal(again.arrays[name], arr, equal_nan=True), name
    short = RecordedReceipts({t: m for t, m in run.receipts if t != 17})
    with pytest.raises(LossModelError, match='step 17'):
        simulate(sc, 5, receipts=short, horizon=30)


# --- the engines under loss ------------------------------------------------------------------

@pytest.mark.parametrize('which,p,window', [('paper', 0.3, 100), ('mixed', 0.3, 40),
                                            ('mixed', 0.0, 100)])
def test_reference_loop_equals_vectorised_engine_under_loss(which, p, window, paper, mixed):
    sc = paper if which == 'paper' else mixed
    runs = 2
    loss = LossModel(p, 100)
    H = 450 if which == 'paper' else 330            # past the first switch (and m > K)
    mc = run_montecarlo(sc, runs, seed=sc.seed, loss=loss, record_xhat=True, horizon=H,
                        window=window)
    assert mc.loss == loss
    for j in range(runs):
        ref = simulate(sc, sc.seed + j, receipts=loss.for_run(j), horizon=H, window=window)
        a = ref.arrays
        S = ref.steps
        assert S == mc.steps[j]
        assert ref.switch_times == [int(t) for t in mc.switch_times[j] if t >= 0]
        assert_close(a['x'], mc.x[:S, j])
        assert_close(a['xhat'], mc.xhat[:S, :, j])
        assert_close(a['u'], mc.u[:S, j])
        for name in ('est_error', 'track_error', 'f', 'hbar_e', 'hbar_c'):
            assert_close(a[name], getattr(mc, name)[:S, j])
        assert ref.violations() == {
            'estimation': int(np.sum(mc.est_error[:S, j] > mc.hbar_e[:S, j])),
            'tracking': int(np.sum(mc.track_error[:S, j] > mc.hbar_c[:S, j]))}


def test_loss_changes_the_run_and_the_summary_says_what_is_certified(mixed):
    ref = simulate(mixed, 7, horizon=200)
    got = simulate(mixed, 7, horizon=200, receipts=LossModel(0.3, 7))
    assert not np.allclose(got.arrays['xhat'], ref.arrays['xhat'], equal_nan=True)
    s = got.summary()
    assert s['loss_probability'] == 0.3 and s['loss_seed'] == 7 and s['window'] == 100
    assert 'certified for the realised receipt pattern' in s['bounds_note']
    assert s['bound_violations'] == 0
    assert 'loss_probability' not in ref.summary()          # the lossless summary is unchanged


# --- the sweep and the command line ----------------------------------------------------------

def test_loss_sweep_rows(mixed):
    res = loss_sweep(mixed, [0.3, 0.1], 3, seed=5, horizon=520, window=60)
    assert res['probabilities'] == [0.0, 0.1, 0.3]        # p = 0 added, sorted
    assert 'certified for the realised receipt pattern' in res['bounds_note']
    assert res['window'] == 60
    for key in ('scenario', 'runs', 'seeds', 'loss_seeds', 'consensus_weights', 'rows'):
        assert key in res
    for r in res['rows']:
        for key in ('p', 'success_rate', 'delay', 'violation_run_fraction', 'violating_steps',
                    'violating_steps_by_kind', 'bound_certified', 'switch_time_mean',
                    'false_target_claims', 'false_accomplishments', 'verified_success_rate',
                    'max_estimation_error'):
            assert key in r
        assert set(r['delay']) == {'task_1', 'task_2'}
        assert r['violating_steps'] == 0 and r['false_target_claims']['steps'] == 0
        assert r['bound_certified'] and r['run_steps_per_second'] > 0
    zero = res['rows'][0]
    assert zero['false_accomplishments']['tasks'] == 0 and zero['verified_success_rate'] == 1.0
    assert all(d['mean'] == 0.0 and d['paired_runs'] == 3 for d in zero['delay'].values())


_SPEED = ('wall_seconds', 'run_steps_per_second')


def test_loss_sweep_in_chunks_is_the_sweep_in_one_batch(mixed):
    kw = {'seed': 5, 'horizon': 520, 'window': 60}
    whole = loss_sweep(mixed, [0.3], 5, chunk=5, **kw)
    parts = loss_sweep(mixed, [0.3], 5, chunk=2, **kw)       # chunks of 2, 2 and 1 runs
    assert (whole['chunk'], parts['chunk']) == (5, 2)
    zero, lossy = ({k: v for k, v in r.items() if k not in _SPEED} for r in parts['rows'])
    zero_1, lossy_1 = ({k: v for k, v in r.items() if k not in _SPEED} for r in whole['rows'])
    assert zero == zero_1                                      # lossless: bit for bit
    assert lossy['switch_time_mean'] == lossy_1['switch_time_mean']
    assert lossy['delay'] == lossy_1['delay'] and lossy['delay']['task_1']['paired_runs'] > 0
    # Under loss the realised-pattern bounds are batched through BLAS: rounding only.
    for kind in ('estimation', 'tracking'):
        assert lossy['max_error_over_bound'][kind] == pytest.approx(
            lossy_1['max_error_over_bound'][kind], rel=1e-12)
    assert lossy['max_window_gain'] == pytest.approx(lossy_1['max_window_gain'], rel=1e-12)
    same = {k for k in lossy if k not in ('max_error_over_bound', 'max_window_gain')}
    assert {k: lossy[k] for k in same} == {k: lossy_1[k] for k in same}
    assert lossy['runs'] == 5


def test_losssweep_command_writes_json_csv_and_figure(tmp_path: Path, capsys):
    out = tmp_path / 'sweep'
    assert main(['losssweep', str(MIXED), '--runs', '2', '--p', '0,0.2', '--seed', '3',
                 '--horizon', '150', '--window', '40', '--out', str(out)]) == 0
    stdout = capsys.readouterr().out
    assert 'certified for the realised receipt pattern' in stdout
    res = json.loads((out / 'loss_sweep.json').read_text())
    assert [r['p'] for r in res['rows']] == [0.0, 0.2] and res['runs'] == 2
    with open(out / 'loss_sweep.csv', newline='') as fh:
        rows = list(csv.DictReader(fh))
    assert [float(r['p']) for r in rows] == [0.0, 0.2]
    assert float(rows[1]['success_rate']) == res['rows'][1]['success_rate']
    assert (out / 'loss_sweep.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_simulate_and_montecarlo_take_loss_and_recorded_receipts(tmp_path: Path, capsys):
    assert main(['simulate', str(MIXED), '--loss', '0.2', '--horizon', '50', '--window', '20',
                 '--out', str(tmp_path / 's')]) == 0
    s = json.loads((tmp_path / 's' / 'summary.json').read_text())
    assert s['loss_probability'] == 0.2 and s['window'] == 20
    assert 'certified for the realised' in s['bounds_note']
    assert main(['simulate', str(MIXED), '--receipts', str(tmp_path / 's' / 'receipts.npz'),
                 '--horizon', '50', '--window', '20', '--out', str(tmp_path / 'r')]) == 0
    a = np.load(tmp_path / 's' / 'trajectory.npz')
    b = np.load(tmp_path / 'r' / 'trajectory.npz')
    for name in a.files:
        assert np.array_equal(a[name], b[name], equal_nan=True), name
    assert main(['montecarlo', str(MIXED), '--loss', '0.2', '--runs', '2', '--no-figures',
                 '--horizon', '50', '--out', str(tmp_path / 'm')]) == 0
    m = json.loads((tmp_path / 'm' / 'summary.json').read_text())
    assert m['loss_probability'] == 0.2 and m['bound_violations'] == 0
    assert main(['simulate', str(MIXED), '--horizon', '5', '--out', str(tmp_path / 'n')]) == 0
    n = json.loads((tmp_path / 'n' / 'summary.json').read_text())
    assert n['loss_probability'] == 0.0 and n['bounds_note'] is None
    assert not (tmp_path / 'n' / 'receipts.npz').exists()
    assert 'without a certificate' in capsys.readouterr().out


@pytest.mark.parametrize('argv,words', [
    (['losssweep', str(MIXED), '--p', '0,1'], '--p'),
    (['losssweep', str(MIXED), '--p', '-0.1'], '--p'),
    (['losssweep', str(MIXED), '--p', 'abc'], '--p'),
    (['losssweep', str(MIXED), '--p', '0.1,,0.2'], '--p'),
    (['losssweep', str(MIXED), '--p', 'nan'], '--p'),
    (['losssweep', str(MIXED), '--runs', '0'], '--runs'),
    (['simulate', str(MIXED), '--loss', '1.5'], '--loss'),
    (['montecarlo', str(MIXED), '--loss', 'x'], '--loss'),
    (['losssweep', str(MIXED), '--window', '0'], '--window'),
    (['simulate', str(MIXED), '--window', '1.5'], '--window'),
    (['montecarlo', str(MIXED), '--window', '-3'], '--window'),
    (['simulate', str(MIXED), '--receipts', '/nonexistent/receipts.npz'], '--receipts'),
    (['simulate', str(MIXED), '--receipts', str(MIXED)], '--receipts'),
    (['simulate', str(MIXED), '--loss', '0.1', '--receipts', str(MIXED)], '--receipts'),
])
def test_bad_loss_flags_are_one_line_exit_2(argv, words, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith('dsn-nav: error: ')
    assert words in err
    assert err.count('\n') == 1


def test_a_deferred_decision_is_the_decision_bit_for_bit():
    """TaskSwitchController.step(defer=True) + complete() (the real-time robot: control out
    before the bounds) gives every step's decision, bounds and f bit for bit as step(), on a
    lossy pattern through all three switches."""
    import dataclasses

    from dsn_core.controller import DEFERRED, TaskSwitchController
    from dsn_core.scenario import load_scenario

    from helpers import PAPER
    sc = load_scenario(PAPER)
    run = simulate(sc, 1, receipts=LossModel(0.2, 1))
    plain = TaskSwitchController(sc, lossy=True)
    lazy = TaskSwitchController(sc, lossy=True)
    deferred = 0
    for k, t in enumerate(run.arrays['t'].tolist()):
        xhat = run.arrays['x'][k]  # any estimate sequence: the same for both
        a = plain.step(t, xhat)
        b = lazy.step(t, xhat, defer=True)
        deferred += b.bounds is DEFERRED
        b = lazy.complete(b)
        assert dataclasses.astuple(a.bounds) == dataclasses.astuple(b.bounds)
        assert (a.f, a.hit, a.eta_next, a.dwell_count, a.mission_complete) == \
            (b.f, b.hit, b.eta_next, b.dwell_count, b.mission_complete)
        assert a.u.tobytes() == b.u.tobytes()
        if a.mission_complete:
            break
        net = plain.network
        for c in (plain, lazy):
            c.receive_masks(t, run.receipts.masks(net, t))
    assert plain.switch_times == lazy.switch_times and len(plain.switch_times) == 3
    assert deferred > 500
