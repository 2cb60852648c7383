"""Emulated message loss (issue 6): the seeded link stream, Metropolis weights, the engines under
loss, the sweep and its command line."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
import zlib

import numpy as np
import pytest

from dsn_core.cli import main
from dsn_core.errors import DsnCoreError, LossModelError
from dsn_core.loss import (
    link_mask,
    link_uniform,
    LossModel,
    lossy_consensus_round,
    metropolis_equals_alpha,
    metropolis_matrices,
    metropolis_round,
    used_degrees,
    used_links,
    used_neighbours,
)
from dsn_core.montecarlo import run_montecarlo
from dsn_core.simulate import simulate
from dsn_core.sweep import loss_sweep

from helpers import assert_close, MIXED

M64 = 2 ** 64 - 1


def _reference_uniform(seed: int, t: int, rnd: int, a: int, b: int) -> float:
    """The documented hash in plain Python integers (an independent implementation)."""
    def mix(z: int) -> int:
        z = (z + 0x9E3779B97F4A7C15) & M64
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & M64
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & M64
        return z ^ (z >> 31)

    h = mix(seed ^ zlib.crc32(b'dsn_nav/loss'))
    for v in (t, rnd, min(a, b), max(a, b)):
        h = mix(h ^ v)
    return (h >> 11) * 2.0 ** -53


# --- the link stream ------------------------------------------------------------------------

def test_link_uniform_is_the_documented_hash_symmetric_and_in_unit_interval():
    gen = np.random.default_rng(0)
    for _ in range(200):
        seed = int(gen.integers(0, 2 ** 63))
        t, rnd, a, b = (int(v) for v in gen.integers(0, 10_000, size=4))
        u = link_uniform(seed, t, rnd, a, b)
        assert isinstance(u, float) and 0.0 <= u < 1.0
        assert u == _reference_uniform(seed, t, rnd, a, b)
        assert u == link_uniform(seed, t, rnd, b, a)
    assert link_uniform(M64, 1, 1, 1, 2) == _reference_uniform(M64, 1, 1, 1, 2)


def test_link_uniform_vectorised_equals_scalar_in_any_order():
    gen = np.random.default_rng(1)
    n = 500
    seeds = gen.integers(0, 2 ** 63, size=n)
    t, rnd, a, b = (gen.integers(0, 3000, size=n) for _ in range(4))
    vec = link_uniform(seeds, t, rnd, a, b)
    perm = gen.permutation(n)
    vec_perm = link_uniform(seeds[perm], t[perm], rnd[perm], b[perm], a[perm])
    assert np.array_equal(vec[perm], vec_perm)
    scal = [link_uniform(int(s), int(x), int(y), int(p), int(q))
            for s, x, y, p, q in zip(seeds, t, rnd, a, b, strict=True)]
    assert np.array_equal(vec, np.array(scal))
    grid = link_uniform(seeds[:7, None], t[0], rnd[0], a[None, :5], b[None, :5])
    assert grid.shape == (7, 5)
    assert grid[3, 2] == link_uniform(int(seeds[3]), int(t[0]), int(rnd[0]), int(a[2]),
                                      int(b[2]))


@pytest.mark.parametrize('p', [0.05, 0.1, 0.2, 0.3, 0.5])
def test_empirical_drop_rate_matches_p(p):
    n = 200_000
    k = np.arange(n)
    u = link_uniform(7, 1 + k // 20, 1 + k % 5, 3 + k % 4, 4 + k % 4)
    dropped = float(np.mean(u < p))
    sigma = math.sqrt(p * (1 - p) / n)
    assert abs(dropped - p) < 5 * sigma
    # Consecutive rounds of a link are independent: both dropped about p^2 of the time.
    v = link_uniform(7, 1 + k, 2, 3, 4) < p
    w = link_uniform(7, 1 + k, 3, 3, 4) < p
    assert abs(float(np.mean(v & w)) - p * p) < 5 * math.sqrt(p * p * (1 - p * p) / n)


def test_the_loss_stream_depends_on_every_argument():
    base = link_uniform(1, 10, 2, 3, 4)
    assert len({base, link_uniform(2, 10, 2, 3, 4), link_uniform(1, 11, 2, 3, 4),
                link_uniform(1, 10, 3, 3, 4), link_uniform(1, 10, 2, 3, 5)}) == 5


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
        link_uniform(1, -1, 1, 1, 2)


def test_both_ends_agree_and_receivers_know_whom_to_wait_for(mixed):
    net = mixed.task(2).network
    loss = LossModel(0.4, 11)
    for t in range(1, 40):
        for rnd in range(1, net.L + 1):
            links = used_links(net, loss, t, rnd)
            for a, b in net.edges:
                assert loss.link_used(t, rnd, a, b) == loss.link_used(t, rnd, b, a)
                assert loss.link_used(t, rnd, a, b) == ((min(a, b), max(a, b)) in links)
            for i in net.members:
                nb = used_neighbours(net, i, loss, t, rnd)
                assert all(loss.link_used(t, rnd, i, j) for j in nb)
                assert set(nb) <= set(net.neighbours(i))
                assert used_degrees(net, links)[i] == len(nb)


# --- Metropolis weights ----------------------------------------------------------------------

@pytest.mark.parametrize('which', ['paper', 'mixed'])
def test_metropolis_keeps_the_network_sum_under_drops(which, paper, mixed):
    sc = paper if which == 'paper' else mixed
    gen = np.random.default_rng(3)
    for task in sc.tasks:
        net = task.network
        for t in range(1, 60):
            loss = LossModel(float(gen.choice([0.0, 0.3, 0.6, 0.9])), int(gen.integers(0, 99)))
            X = {i: gen.normal(scale=50.0, size=sc.n) for i in net.members}
            links = used_links(net, loss, t, 1)
            deg = used_degrees(net, links)
            new = {i: lossy_consensus_round(i, X[i], X, net, loss, t, 1) for i in net.members}
            # Same as the pure round given the used neighbours and degrees only.
            for i in net.members:
                nb = [(j, X[j]) for j in used_neighbours(net, i, loss, t, 1)]
                assert np.array_equal(new[i], metropolis_round(i, X[i], nb, deg))
            before = np.sum([X[i] for i in net.members], axis=0)
            after = np.sum([new[i] for i in net.members], axis=0)
            assert np.allclose(after, before, rtol=0, atol=1e-12 * 50 * net.size)
            # ... and the matrix form: symmetric, doubly stochastic, nonnegative.
            mask = link_mask(net, loss.seed, t, 1, loss.probability)
            W = metropolis_matrices(net, mask)
            assert np.allclose(W, W.T, atol=0) and np.all(W >= 0)
            assert np.allclose(W.sum(axis=1), 1.0, atol=1e-15)
            Xm = np.stack([X[i] for i in net.members])
            assert np.allclose(W @ Xm, np.stack([new[i] for i in net.members]), rtol=1e-13,
                               atol=1e-12)


def test_a_node_needs_exactly_the_values_over_used_links(mixed):
    net = mixed.task(2).network                        # star centred on 3
    loss = LossModel(0.5, 2)
    t, rnd = next((t, r) for t in range(1, 200) for r in range(1, 8)
                  if 0 < len(used_neighbours(net, 3, loss, t, r)) < 3)
    used = used_neighbours(net, 3, loss, t, rnd)
    got = {j: np.full(4, float(j)) for j in used}
    out = lossy_consensus_round(3, np.zeros(4), got, net, loss, t, rnd)
    dropped = [j for j in net.neighbours(3) if j not in used]
    extra = {**got, dropped[0]: np.full(4, 1e9)}        # a value over a dropped link is ignored
    assert np.array_equal(out, lossy_consensus_round(3, np.zeros(4), extra, net, loss, t, rnd))
    with pytest.raises(LossModelError, match='used neighbour'):
        lossy_consensus_round(3, np.zeros(4), {}, net, loss, t, rnd)


def test_without_drops_metropolis_is_alpha_on_the_rings_not_on_the_star(paper, mixed):
    for task in paper.tasks:
        net = task.network
        assert net.alpha == pytest.approx(1 / 3)
        assert metropolis_equals_alpha(net)
        W = metropolis_matrices(net, np.ones(len(net.edges), dtype=bool))
        assert np.allclose(W, np.eye(4) - net.laplacian / 3, rtol=0, atol=1e-15)
    assert not metropolis_equals_alpha(mixed.task(1).network)  # path: alpha 1/2, weights 1/3
    assert not metropolis_equals_alpha(mixed.task(2).network)  # star: alpha 0.3, weights 1/4


def test_p_zero_on_the_seed_rings_is_the_lossless_run(paper):
    ref = simulate(paper, 4)
    got = simulate(paper, 4, loss=LossModel(0.0, 4))
    assert got.switch_times == ref.switch_times and got.steps == ref.steps
    for name in ('x', 'xhat', 'u', 'f', 'est_error'):
        assert_close(got.arrays[name], ref.arrays[name])
    assert got.summary()['loss_probability'] == 0.0


# --- the engines under loss ------------------------------------------------------------------

@pytest.mark.parametrize('which,p', [('paper', 0.3), ('mixed', 0.3), ('mixed', 0.0)])
def test_reference_loop_equals_vectorised_engine_under_loss(which, p, paper, mixed):
    sc = paper if which == 'paper' else mixed
    runs = 2
    loss = LossModel(p, 100)
    mc = run_montecarlo(sc, runs, seed=sc.seed, loss=loss, record_xhat=True)
    assert mc.loss == loss
    for j in range(runs):
        ref = simulate(sc, sc.seed + j, loss=loss.for_run(j))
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


def test_loss_changes_the_run_and_the_summary_says_the_bound_is_not_certified(mixed):
    ref = simulate(mixed, 7, horizon=200)
    got = simulate(mixed, 7, horizon=200, loss=LossModel(0.3, 7))
    assert not np.allclose(got.arrays['xhat'], ref.arrays['xhat'], equal_nan=True)
    s = got.summary()
    assert s['loss_probability'] == 0.3 and s['loss_seed'] == 7
    assert 'NOT certified' in s['bounds_note']
    assert 'loss_probability' not in ref.summary()          # the lossless summary is unchanged


# --- the sweep and the command line ----------------------------------------------------------

def test_loss_sweep_rows(mixed):
    res = loss_sweep(mixed, [0.3, 0.1], 3, seed=5)
    assert res['probabilities'] == [0.0, 0.1, 0.3]        # p = 0 added, sorted
    assert 'NOT certified' in res['bounds_note']
    assert res['metropolis_equals_alpha'] == {'task_1': False, 'task_2': False}
    for key in ('scenario', 'runs', 'seeds', 'loss_seeds', 'consensus_weights', 'rows'):
        assert key in res
    for r in res['rows']:
        for key in ('p', 'success_rate', 'delay', 'violation_run_fraction', 'violating_steps',
                    'violating_steps_by_kind', 'bound_certified', 'switch_time_mean',
                    'false_target_claims', 'false_accomplishments', 'verified_success_rate',
                    'max_estimation_error'):
            assert key in r
        assert set(r['delay']) == {'task_1', 'task_2'}
        assert 0.0 <= r['violation_run_fraction'] <= 1.0
        assert not r['bound_certified']        # mixed's Metropolis weights are not alpha's
    zero = res['rows'][0]
    assert zero['false_accomplishments']['tasks'] == 0 and zero['verified_success_rate'] == 1.0
    assert all(d['mean'] == 0.0 and d['paired_runs'] == 3 for d in zero['delay'].values())


def test_losssweep_command_writes_json_csv_and_figure(tmp_path: Path, capsys):
    out = tmp_path / 'sweep'
    assert main(['losssweep', str(MIXED), '--runs', '2', '--p', '0,0.2', '--seed', '3',
                 '--out', str(out)]) == 0
    stdout = capsys.readouterr().out
    assert 'NOT certified' in stdout
    res = json.loads((out / 'loss_sweep.json').read_text())
    assert [r['p'] for r in res['rows']] == [0.0, 0.2] and res['runs'] == 2
    with open(out / 'loss_sweep.csv', newline='') as fh:
        rows = list(csv.DictReader(fh))
    assert [float(r['p']) for r in rows] == [0.0, 0.2]
    assert float(rows[1]['success_rate']) == res['rows'][1]['success_rate']
    assert (out / 'loss_sweep.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_simulate_and_montecarlo_take_loss(tmp_path: Path, capsys):
    assert main(['simulate', str(MIXED), '--loss', '0.2', '--horizon', '50',
                 '--out', str(tmp_path / 's')]) == 0
    s = json.loads((tmp_path / 's' / 'summary.json').read_text())
    assert s['loss_probability'] == 0.2 and 'NOT certified' in s['bounds_note']
    assert main(['montecarlo', str(MIXED), '--loss', '0.2', '--runs', '2', '--no-figures',
                 '--horizon', '50', '--out', str(tmp_path / 'm')]) == 0
    m = json.loads((tmp_path / 'm' / 'summary.json').read_text())
    assert m['loss_probability'] == 0.2 and 'NOT certified' in m['bounds_note']
    assert main(['simulate', str(MIXED), '--horizon', '5', '--out', str(tmp_path / 'n')]) == 0
    n = json.loads((tmp_path / 'n' / 'summary.json').read_text())
    assert n['loss_probability'] == 0.0 and n['bounds_note'] is None
    assert 'NOT certified' in capsys.readouterr().out


@pytest.mark.parametrize('argv,words', [
    (['losssweep', str(MIXED), '--p', '0,1'], '--p'),
    (['losssweep', str(MIXED), '--p', '-0.1'], '--p'),
    (['losssweep', str(MIXED), '--p', 'abc'], '--p'),
    (['losssweep', str(MIXED), '--p', '0.1,,0.2'], '--p'),
    (['losssweep', str(MIXED), '--p', 'nan'], '--p'),
    (['losssweep', str(MIXED), '--runs', '0'], '--runs'),
    (['simulate', str(MIXED), '--loss', '1.5'], '--loss'),
    (['montecarlo', str(MIXED), '--loss', 'x'], '--loss'),
])
def test_bad_loss_flags_are_one_line_exit_2(argv, words, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith('dsn-nav: error: ')
    assert words in err
    assert err.count('\n') == 1
