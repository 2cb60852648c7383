"""Honest at scale (issue 13, part 5): the error system's stability in L, the loading warning,
certify's search over L, and simulate stopping when a state stops being finite."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
import warnings

import numpy as np
import pytest
import yaml

from dsn_core import design, stability
from dsn_core.bounds import error_system, running_time_bounds, tight_coefficients
from dsn_core.certify import certify, format_certify
from dsn_core.cli import EXIT_DIVERGED, main
from dsn_core.errors import UnstableErrorSystemWarning
from dsn_core.scenario import load_scenario, Scenario, scenario_from_dict
from dsn_core.simulate import non_finite, simulate

from helpers import fast_overflow, MIXED, PAPER, ring


def _load_quietly(doc: dict) -> Scenario:
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', UnstableErrorSystemWarning)
        return scenario_from_dict(doc, source='ring.yaml')


def _rho(sc: Scenario, eta: int, L: int) -> float:
    """``rho(Psi)`` straight from the eigenvalues of :func:`error_system`'s ``Psi``."""
    net = dataclasses.replace(sc.task(eta).network, L=L)
    return float(np.max(np.abs(np.linalg.eigvals(error_system(sc, eta, net).psi()))))


def _with_L(sc: Scenario, L: int) -> Scenario:
    """``sc`` (one network) with ``L`` rounds everywhere, as a designed scenario."""
    net = stability.with_rounds(sc.task(1).network, L)
    return dataclasses.replace(sc, networks={net.name: net},
                               tasks=tuple(dataclasses.replace(t, network=net)
                                           for t in sc.tasks))


@pytest.fixture(scope='module')
def ring12() -> Scenario:
    return _load_quietly(ring(12, L=5))


@pytest.mark.parametrize('path', [PAPER, MIXED], ids=['paper', 'mixed'])
def test_shipped_scenarios_load_without_a_warning_and_certify_stable(path):
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        sc = load_scenario(path)
    rep = certify(sc)
    for task, t in zip(sc.tasks, rep['tasks'], strict=True):
        es = t['error_system']
        assert es['spectral_radius'] == pytest.approx(_rho(sc, task.index, task.network.L))
        assert es['stable'] and es['spectral_radius'] < 1
        assert es['trigger_can_fire'] and t['running_time_bound']['tight'] is not None
        assert es['L_search'] is None       # not asked and not needed: not run


def test_search_on_a_stable_scenario_finds_an_L_no_larger_than_the_configured_one():
    sc = load_scenario(PAPER)
    rep = certify(sc, search_L=True)
    for task, t in zip(sc.tasks, rep['tasks'], strict=True):
        srch = t['error_system']['L_search']
        L_s, L_f = srch['smallest_stable_L'], srch['smallest_firing_L']
        assert L_s <= L_f <= task.network.L
        assert all(_rho(sc, task.index, L) >= 1 - design.STABILITY_MARGIN for L in range(1, L_s))
        assert _rho(sc, task.index, L_s) < 1


def test_twelve_ring_warns_once_naming_the_network_its_radius_and_a_stable_L():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        sc = scenario_from_dict(ring(12, L=5), source='ring12.yaml')
    assert [type(w.message) for w in caught] == [UnstableErrorSystemWarning]
    w = caught[0].message
    rho = _rho(sc, 1, 5)
    assert w.network == 'ring12' and w.L == 5 and rho > 1
    assert w.spectral_radius == pytest.approx(rho)
    L_s = w.smallest_stable_L
    assert L_s is not None and 5 < L_s <= w.L_max
    assert all(_rho(sc, 1, L) >= 1 for L in range(1, L_s)) and _rho(sc, 1, L_s) < 1
    text = str(w)
    assert 'ring12' in text and f'{rho:.4g}' in text and f'smallest stable L is {L_s}' in text
    assert '\n' not in text
    # The advice holds: at that L the scenario loads without a warning.
    d = ring(12, L=L_s)
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        scenario_from_dict(d, source='ring12.yaml')


def test_twelve_ring_certifies_unstable_and_the_L_it_names_finishes_every_task(ring12):
    rep = certify(ring12)
    firing = set()
    for t in rep['tasks']:
        es = t['error_system']
        assert not es['stable'] and not es['trigger_can_fire']
        assert t['running_time_bound']['tight'] is None
        srch = es['L_search']
        assert srch['smallest_stable_L'] == stability.smallest_stable_L(ring12, 1)[0]
        assert srch['smallest_firing_L'] >= srch['smallest_stable_L']
        firing.add(srch['smallest_firing_L'])
    # Theorem 2 (the chained running-time bound) agrees: every task finishes at that L.
    L_f = max(firing)
    assert all(r.delta_t is not None for r in running_time_bounds(_with_L(ring12, L_f), 'tight'))
    text = format_certify(rep)
    assert 'UNSTABLE' in text and f'smallest L at which the trigger can fire = {L_f}' in text


def test_search_says_none_up_to_L_max_honestly(ring12):
    L_s = stability.smallest_stable_L(ring12, 1)[0]
    found = stability.search_L(ring12, 1, L_max=L_s - 1)
    assert found.smallest_stable_L is None and found.smallest_firing_L is None
    rep = certify(ring12, L_max=L_s - 1)
    assert f'none up to L_max = {L_s - 1}' in format_certify(rep)


def test_the_screen_of_large_psi_skips_only_what_the_dense_eigenvalues_call_unstable(
        monkeypatch):
    """A 40-sensor ring (Psi of 164 rows, screened): the search over L finds the same L and
    radius with the ARPACK screen as with the dense eigenvalues of every L, and the screen
    did skip the unstable L before it; it never calls the stable L or a small Psi unstable."""
    sc = _load_quietly(ring(40))
    assert (sc.task(1).network.size + 1) * sc.n >= stability.SCREEN_MIN_DIM
    screened = []
    real = stability.clearly_unstable

    def spy(Psi: np.ndarray) -> bool:
        screened.append(real(Psi))
        return screened[-1]

    monkeypatch.setattr(stability, 'clearly_unstable', spy)
    found = stability.smallest_stable_L(sc, 1, L_max=400)
    assert found is not None and len(screened) == found[0]
    assert sum(screened) >= found[0] // 2 and not screened[-1]
    monkeypatch.setattr(stability, 'SCREEN_MIN_DIM', 10 ** 9)       # dense for every L
    assert stability.smallest_stable_L(sc, 1, L_max=400) == found
    assert _rho(sc, 1, found[0] - 1) >= 1 - design.STABILITY_MARGIN
    monkeypatch.setattr(stability, 'SCREEN_MIN_DIM', 160)
    assert not real(stability._psi(sc, 1, found[0]))
    assert not real(stability._psi(_load_quietly(ring(12)), 1, 1))  # 52 rows: not screened

def test_twelve_ring_diverges_without_violations_counted(ring12):
    res = simulate(ring12, 1, horizon=150)
    err = res.arrays['est_error']
    assert np.isfinite(err).all() and err[-1] > 1e20 * err[0]    # grows ~rho^t
    assert not res.mission_complete and res.summary()['bound_violations'] == 0


def test_a_run_that_overflows_stops_with_a_reason_and_keeps_its_rows():
    sc = _load_quietly(fast_overflow())
    res = simulate(sc, 1)
    s = res.summary()
    assert not s['mission_complete'] and s['diverged']
    assert 'not finite' in s['stop_reason'] and s['steps'] < sc.horizon
    a = res.arrays
    for k in ('x', 'est_error', 'track_error', 'u'):
        assert np.isfinite(a[k]).all()
    assert s['bound_violations'] == 0 and np.isfinite(s['max_estimation_error'])
    # The rows kept are the run's own: a run stopped by its horizon there has the same bits.
    short = simulate(sc, 1, horizon=res.steps)
    for k, v in short.arrays.items():
        np.testing.assert_array_equal(a[k], v)
    # One step further: the step it stopped at would hold an overflowing norm.
    assert s['stop_reason'].startswith(f'step {res.steps + 1}: ')


def test_non_finite_names_the_state_or_the_sensors():
    x = np.zeros(2)
    xhat = {1: np.array([0.0, 0.0]), 2: np.array([np.nan, 0.0]), 3: np.array([np.inf, 0.0]),
            4: np.array([1e200, 0.0])}
    assert non_finite(x, xhat, [1]) is None
    assert non_finite(np.array([np.inf, 0]), xhat, [1]) == 'the true state x'
    assert non_finite(x, xhat, [1, 2, 3]) == 'the estimate of sensors [2, 3]'
    assert non_finite(x, xhat, [1, 4]) == 'the estimation error of sensor [4]'
    assert non_finite(np.array([1e200, 1e200]), xhat, [1]) == 'the norm of the true state x'


def _write(tmp_path: Path, doc: dict, name: str) -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(doc, sort_keys=False), encoding='utf-8')
    return path


def test_cli_certify_prints_the_warning_once_as_one_line(tmp_path: Path, capsys):
    path = _write(tmp_path, ring(12, L=5, horizon=300), 'ring12.yaml')
    assert main(['certify', str(path), '--json']) == 0
    cap = capsys.readouterr()
    lines = cap.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith('dsn-nav: warning: ')
    assert 'network ring12' in lines[0] and 'Traceback' not in cap.err
    rep = json.loads(cap.out)
    srch = rep['tasks'][0]['error_system']['L_search']
    assert f"smallest stable L is {srch['smallest_stable_L']}" in lines[0]


def test_cli_simulate_of_a_diverging_run_exits_3_with_the_reason(tmp_path: Path, capsys):
    path = _write(tmp_path, fast_overflow(), 'fast.yaml')
    out = tmp_path / 'run'
    assert main(['simulate', str(path), '--out', str(out)]) == EXIT_DIVERGED == 3
    cap = capsys.readouterr()
    warned = [ln for ln in cap.err.splitlines() if 'warning' in ln.lower()]
    assert len(warned) == 1 and warned[0].startswith('dsn-nav: warning: ')
    assert 'network ring4' in warned[0]
    assert 'RuntimeWarning' not in cap.err and 'Traceback' not in cap.err
    s = json.loads((out / 'summary.json').read_text())
    assert s['diverged'] and 'not finite' in s['stop_reason']
    assert f"mission stopped: {s['stop_reason']}" in cap.out


def test_a_stable_task_that_cannot_finish_is_searched_only_when_asked():
    d = ring(4, L=5, horizon=300)       # the seed's dsn1 alone, with a radius below its bound
    d['tasks'][0]['radius'] = 0.01
    sc = scenario_from_dict(d, source='tiny.yaml')
    t = certify(sc)['tasks'][0]
    es = t['error_system']
    assert es['stable'] and not es['trigger_can_fire'] and es['L_search'] is None
    assert t['tight_h_c_steady'] > 0.01 and t['running_time_bound']['tight'] is None
    assert '--search-L' in format_certify(certify(sc))


@pytest.mark.parametrize('radius', [5.0, 1e4], ids=['never-fires', 'fires-in-the-transient'])
def test_certify_stops_an_unstable_tasks_powers_where_no_bound_can_decide_any_more(radius):
    """``tight_coefficients(stop_above=R)`` (what certify asks for) keeps the entries up to
    where the noise sums of ``h_e`` and ``h_c`` pass ``R`` bit for bit and none after; at a
    radius the transient bound meets (1e4: Theorem 2 finds a running time) and at one it does
    not, the running times are those of the full sequence."""
    d = ring(12, L=2)
    for task in d['tasks']:
        task['radius'] = radius
    sc = _load_quietly(d)
    assert not stability.is_stable(_rho(sc, 1, 2))
    full = tight_coefficients(sc, 1)
    cut = tight_coefficients(sc, 1, stop_above=radius)
    k = cut.length - 1                          # the first entry without a certificate
    assert 0 < k < full.length - 1              # it stopped, and well before 1e100
    for name in ('c', 'De_s', 'Dc', 'e_s', 'e'):
        for got, want in ((cut.a, full.a), (cut.b, full.b), (cut.g, full.g)):
            assert got[name][..., :k].tobytes() == want[name][..., :k].tobytes(), name
        assert np.all(cut.g[name][..., k] == np.inf)
    assert full.g['De_s'][k - 1] > radius and full.g['Dc'][k - 1] > radius
    chained = running_time_bounds(sc, 'tight', coefficients=[
        tight_coefficients(sc, t.index, stop_above=radius) for t in sc.tasks])
    assert chained == running_time_bounds(sc, 'tight')
    assert (chained[0].delta_t is not None) == (radius == 1e4)
