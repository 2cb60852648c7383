"""SPEC 5.6: the bound certified for the realised receipt pattern.

Properties, not magic numbers: the norm bounds dominate the exact norms (and are close); the
recursion equals SPEC 5.2 on the lossless pattern and a naive implementation of SPEC 5.6's
formula on any pattern; the true errors never exceed it (many seeds, p up to 0.5, both
scenarios) and the trigger never claims a target the robot has not reached; an unknown mask
or a non-finite bound is no certificate; the hand-over carries the certified bounds.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dsn_core.bounds import (
    _lambda_squarings,
    check_window,
    error_system,
    GRAM_SQUARINGS,
    norm_bound,
    psd_lambda_max_bound,
    RealisedRecursion,
    RealisedRun,
    selectors,
    SHARP_TERMS,
    tight_coefficients,
    TightBounds,
)
from dsn_core.controller import TaskSwitchController
from dsn_core.errors import DsnCoreError
from dsn_core.loss import full_masks, LossModel, step_matrices
from dsn_core.montecarlo import run_montecarlo
from dsn_core.simulate import simulate
from dsn_core.sweep import sweep_row, SweepCounts

# --- norm bounds ------------------------------------------------------------------------------

@pytest.mark.parametrize('c', [1, 2, 3, 4, 5, 8, 20])
def test_lambda_max_bound_dominates_and_is_close(c):
    gen = np.random.default_rng(c)
    B = 400
    X = gen.normal(size=(B, c + 2, c)) * np.exp(gen.normal(scale=3.0, size=(B, 1, c)))
    G = np.transpose(X, (0, 2, 1)) @ X                                   # (B, c, c) PSD
    exact = np.linalg.eigvalsh(G)[:, -1]
    got = psd_lambda_max_bound(np.moveaxis(G, 0, -1))
    assert np.all(got >= exact * (1 - 1e-13))
    assert np.all(got <= exact * c ** (1 / 2 ** (GRAM_SQUARINGS + 1)) * (1 + 1e-10))
    # Rank one: exact (to rounding); zero: zero.
    v = gen.normal(size=(B, c, 1))
    G1 = v @ np.transpose(v, (0, 2, 1))
    assert np.allclose(psd_lambda_max_bound(np.moveaxis(G1, 0, -1)),
                       np.sum(v * v, axis=(1, 2)), rtol=1e-10, atol=0)
    assert np.all(psd_lambda_max_bound(np.zeros((c, c, 3))) == 0.0)


@pytest.mark.parametrize('c', [3, 4, 5, 6, 7, 16, 20])
def test_lambda_squarings_equals_the_lambda_max_bound(c):
    """The single run's bound (normalised once, batch first) is psd_lambda_max_bound's to
    rounding: so it dominates lambda_max and is as close; scale does not matter."""
    gen = np.random.default_rng(50 + c)
    B = 300
    X = gen.normal(size=(B, c + 2, c)) * np.exp(gen.normal(scale=3.0, size=(B, 1, c)))
    G = np.transpose(X, (0, 2, 1)) @ X
    exact = np.linalg.eigvalsh(G)[:, -1]
    Ge = np.moveaxis(G, 0, -1)                                          # (c, c, B)
    ref = psd_lambda_max_bound(Ge)
    got = _lambda_squarings(Ge)
    assert np.allclose(got, ref, rtol=1e-12, atol=0)
    assert np.all(got >= exact * (1 - 1e-13))
    for scale in (1e-290, 1e290):                 # no overflow, no underflow
        big = _lambda_squarings(Ge[..., :20] * scale)
        assert np.all(np.isfinite(big)) and np.all(big >= exact[:20] * scale * (1 - 1e-13))
    assert np.all(_lambda_squarings(np.zeros((c, c, 3))) == 0.0)
    bad = Ge[..., :3].copy()
    bad[0, 0, 0], bad[1, 0, 1], bad[0, 0, 2] = np.inf, np.nan, 1e308 * 10
    assert np.all(np.isposinf(_lambda_squarings(bad)))
    # One matrix at a time (the single run's whole-state Grams take a scalar path for c > 6).
    for k in range(3):
        one = _lambda_squarings(Ge[..., k:k + 1])
        assert one.shape == (1,) and one[0] == pytest.approx(ref[k], rel=1e-12)
        assert np.isposinf(_lambda_squarings(bad[..., k:k + 1]))[0]
    assert _lambda_squarings(Ge[..., :1] * 1e-300)[0] >= exact[0] * 1e-300 * (1 - 1e-13)


@pytest.mark.parametrize('r,c', [(1, 4), (4, 1), (2, 4), (4, 4), (20, 4), (4, 16), (20, 20)])
def test_norm_bound_dominates_the_spectral_norm(r, c):
    gen = np.random.default_rng(r * 100 + c)
    X = gen.normal(size=(300, r, c))
    exact = np.linalg.norm(X, 2, axis=(1, 2))
    got = norm_bound(np.moveaxis(X, 0, -1))
    assert np.all(got >= exact * (1 - 1e-13))
    assert np.all(got <= exact * 1.05)


# --- the recursion ----------------------------------------------------------------------------

def _naive(system, D, Ws, eps0, c0, q_w, q_v, K, *, independent):
    """SPEC 5.6 literally: products from scratch, exact 2-norms (np.linalg.norm)."""
    dim, N = system.dim, system.N
    J_E = system.J_E_indep if independent else system.J_E_same
    sels = {s.name: (np.eye(dim)[s.rows] if s.D is None else s.D @ np.eye(dim)[s.rows])
            for s in selectors(system, D)}
    Psi = [system.psi(W) for W in Ws]
    Jv = [system.j_v(W) for W in Ws]
    cols = system.v_cols

    def phi(t, s):
        P = np.eye(dim)
        for k in range(s, t):
            P = Psi[k] @ P
        return P

    def nrm(X):
        return float(np.linalg.norm(X, 2))

    out, Z = [], []
    for m in range(len(Ws) + 1):
        row = {}
        for name, S in sels.items():
            k = min(m, K)
            noise = 0.0
            for j in range(1, k + 1):
                P = S @ phi(m, m - j + 1)
                v = P @ Jv[m - j]
                noise += nrm(P @ system.J_w) * q_w + min(
                    math.sqrt(N) * nrm(v),
                    sum(nrm(v[:, cols[i]:cols[i + 1]]) for i in range(N))) * q_v
            if m <= K:
                P = S @ phi(m, 0)
                row[name] = nrm(P @ J_E) * eps0 + nrm(P @ system.J_c) * c0 + noise
            else:
                row[name] = nrm(S @ phi(m, m - K)) * Z[m - K] + noise
        Z.append(row['z'])
        out.append(row)
    return out


@pytest.mark.parametrize('which,eta,K', [('paper', 1, 5), ('mixed', 2, 4), ('mixed', 1, 30)])
def test_recursion_equals_spec_formula_on_random_patterns(which, eta, K, paper, mixed):
    sc = paper if which == 'paper' else mixed
    net = sc.task(eta).network
    system = error_system(sc, eta)
    D = sc.task(eta).D
    steps = 3 * K + 4                 # several window transfers
    Ws = [step_matrices(net, LossModel(0.5, 3).masks(net, t)) for t in range(1, steps + 1)]
    indep = eta == 1
    eps0, c0 = 7.0, 0.3
    ref = _naive(system, D, Ws, eps0, c0, sc.q_w, sc.q_v, K, independent=indep)
    rec = RealisedRecursion(system, D, independent=indep, eps0=np.array([eps0]),
                            c0=np.array([c0]), q_w=sc.q_w, q_v=sc.q_v, window=K)
    one = RealisedRun(system, D, independent=indep, eps0=eps0, c0=c0, q_w=sc.q_w, q_v=sc.q_v,
                      window=K)
    got = [rec.bounds]
    got_one = [(one.bounds, one.z)]
    for W in Ws:
        got.append(rec.push(W[None]))
        got_one.append((one.push(W), one.z))
    worst = 1.0
    for m, (r, b, (o, oz)) in enumerate(zip(ref, got, got_one, strict=True)):
        exact = {'c': r['c'], 'De_s': r['De_s'], 'Dc': r['Dc'], 'z': r['z'],
                 'e': max(r[f'e{k}'] for k in range(net.size))}
        ours = {'c': b.hbar_c[0], 'De_s': b.h_e[0], 'Dc': b.h_c[0], 'z': b.z[0],
                'e': b.hbar_e[0]}
        single = {'c': o.hbar_c, 'De_s': o.h_e, 'Dc': o.h_c, 'z': oz, 'e': o.hbar_e}
        for name, x in exact.items():
            # Never below the formula; within the norm bounds' slack above it (the window
            # terms compound it through Z, a few percent). Both implementations.
            for impl, y in (('batched', ours[name]), ('single', single[name])):
                assert y >= x * (1 - 1e-12), (impl, m, name)
                assert y <= x * 1.15 + 1e-15, (impl, m, name, y / x)
                worst = max(worst, y / x if x > 0 else 1.0)
            # The single run computes the same terms with the same norm bounds.
            assert single[name] == pytest.approx(ours[name], rel=1e-12, abs=1e-300), (m, name)
    assert worst < 1.15


@pytest.mark.parametrize('impl', ['batched', 'single'])
@pytest.mark.parametrize('which', ['paper', 'mixed'])
def test_lossless_pattern_recursion_equals_spec_5_2(which, impl, paper, mixed):
    sc = paper if which == 'paper' else mixed
    for eta in (1, 2):
        net = sc.task(eta).network
        system = error_system(sc, eta)
        coef = tight_coefficients(sc, eta)
        W = step_matrices(net, full_masks(net))
        eps0, c0 = (math.sqrt(net.size) * sc.q_x, sc.q_r) if eta == 1 else (0.2, 0.3)
        kw = dict(independent=(eta == 1), q_w=sc.q_w, q_v=sc.q_v, window=60)
        rec = RealisedRecursion(system, sc.task(eta).D, eps0=np.array([eps0]),
                                c0=np.array([c0]), **kw)
        one = RealisedRun(system, sc.task(eta).D, eps0=eps0, c0=c0, **kw)
        for m in range(0, 130):
            if m:
                if impl == 'batched':
                    rec.push(W[None])
                else:
                    one.push(W)
            ref = coef.bounds(m, eps0, c0)
            b = rec.bounds.row(0) if impl == 'batched' else one.bounds
            for name in ('hbar_e', 'hbar_c', 'h_e', 'h_c', 'e_s'):
                x, y = getattr(ref, name), getattr(b, name)
                assert y >= x * (1 - 1e-9), (eta, m, name)
                # m <= K: the same sums (the norm bounds' slack only: SHARP_TERMS recent terms
                # within 2.2 %, the older ones tiny); m > K: the window form, close.
                assert y <= x * (1.025 if m <= SHARP_TERMS else 1.03), (eta, m, name, y / x)


def test_tracker_uses_the_coefficients_until_the_first_loss(paper):
    sc = paper
    net = sc.task(1).network
    lossless = TightBounds(sc)
    lossy = TightBounds(sc, lossy=True)
    full = step_matrices(net, full_masks(net))
    for m in range(12):
        lossy.record(m, full, lost=False)
    for m in range(13):
        assert lossy.at(m) == lossless.at(m)                  # the very same floats
    assert lossy.at(14) == lossy.at(40)                       # beyond the known steps: none
    assert math.isinf(lossy.at(14).h_c) and not lossy.certified(14)
    lost = LossModel(0.5, 2).masks(net, 13)
    lossy.record(12, step_matrices(net, lost), lost=True)
    assert lossy.at(12) == lossless.at(12)                    # z(12) does not see W_L(12)
    assert lossy.at(13) != lossless.at(13) and lossy.certified(13)


def test_an_unknown_mask_blocks_every_later_step_until_it_arrives(paper):
    sc = paper
    net = sc.task(1).network
    loss = LossModel(0.4, 9)
    Ws = [step_matrices(net, loss.masks(net, t)) for t in range(1, 31)]
    ref = TightBounds(sc, lossy=True)
    late = TightBounds(sc, lossy=True)
    for m, W in enumerate(Ws):
        ref.record(m, W, lost=True)
        if m != 7:
            late.record(m, W, lost=True)
    late.record(7, None, lost=False)                          # said to be unknown
    for m in range(8):
        assert late.at(m) == ref.at(m)
    for m in range(8, 31):
        assert not late.certified(m)
    late.record(7, Ws[7], lost=True)                          # arrives late
    for m in range(31):
        assert late.at(m) == ref.at(m)


def test_a_missing_mask_stops_the_trigger(paper):
    """Replay a lossy run's estimates through a fresh robot that misses one mask shortly
    before the first switch: no switch while it is missing, and none on a false claim."""
    sc = paper
    run = simulate(sc, 3, receipts=LossModel(0.2, 3), horizon=430)
    t_sw = run.switch_times[0]
    rep = sc.task(1).network.reporting
    col = list(run.arrays['sensor_ids']).index(rep)
    robot = TaskSwitchController(sc, lossy=True)
    masks = dict(run.receipts)
    for t in range(1, t_sw + 1):
        dec = robot.step(t, run.arrays['xhat'][t - 1, col])
        assert dec.handover is None
        if t < t_sw - 5 or t > t_sw - 5:
            robot.receive_masks(t, masks[t] if t != t_sw - 5 else None)
        if t >= t_sw - 4:
            assert math.isinf(dec.f) or t == t_sw - 4
            assert not dec.hit
    # The same robot with every mask switches exactly where the run did.
    robot2 = TaskSwitchController(sc, lossy=True)
    for t in range(1, t_sw + 1):
        dec = robot2.step(t, run.arrays['xhat'][t - 1, col])
        robot2.receive_masks(t, masks[t])
    assert dec.handover is not None and dec.t == t_sw


def test_non_finite_is_no_certificate(paper):
    sc = paper
    system = error_system(sc, 1)
    rec = RealisedRecursion(system, sc.task(1).D, independent=True, eps0=np.array([20.0]),
                            c0=np.array([0.1]), q_w=sc.q_w, q_v=sc.q_v, window=3)
    huge = np.full((1, 4, 4), 1e150)
    for _ in range(8):
        b = rec.push(huge)
    for name in ('hbar_e', 'hbar_c', 'h_e', 'h_c', 'e_s', 'z'):
        assert np.all(np.isposinf(getattr(b, name))), name
    assert np.isposinf(b.window_gain[0])
    one = RealisedRun(system, sc.task(1).D, independent=True, eps0=20.0, c0=0.1, q_w=sc.q_w,
                      q_v=sc.q_v, window=3)
    for _ in range(8):
        o = one.push(huge[0])
    for name in ('hbar_e', 'hbar_c', 'h_e', 'h_c', 'e_s'):
        assert math.isinf(getattr(o, name)) and getattr(o, name) > 0, name
    assert math.isinf(one.z) and math.isinf(one.window_gain)
    # A robot whose bound is inf never counts the step as inside the target.
    robot = TaskSwitchController(sc, lossy=True)
    dec = robot.step(1, sc.task(1).reference.r[0])
    robot.tracker.record(0, huge[0], lost=True)
    for t in range(2, 6):
        robot.tracker.record(t - 1, huge[0], lost=True)
        dec = robot.step(t, np.array([*sc.task(1).center[:1], 0, sc.task(1).center[1], 0]))
        assert not dec.hit and dec.dwell_count == 0


@pytest.mark.parametrize('bad', [0, -1, 1.5, True, '100', None])
def test_window_is_validated(bad, paper):
    with pytest.raises(DsnCoreError, match='window'):
        check_window(bad)
    with pytest.raises(DsnCoreError, match='window'):
        TaskSwitchController(paper, lossy=True, window=bad)
    with pytest.raises(DsnCoreError, match='window'):
        run_montecarlo(paper, 1, horizon=3, loss=LossModel(0.1, 1), window=bad)


@pytest.mark.parametrize('which,eta,K', [('paper', 1, 100), ('mixed', 2, 30), ('mixed', 1, 7)])
def test_batched_runs_equal_single_runs(which, eta, K, paper, mixed):
    """R > 1 (the Monte Carlo engine): every row is the single run's recursion for its own
    pattern, also for a run that enters later and after another one left."""
    sc = paper if which == 'paper' else mixed
    net = sc.task(eta).network
    system = error_system(sc, eta)
    D = sc.task(eta).D
    kw = dict(independent=(eta == 1), q_w=sc.q_w, q_v=sc.q_v, window=K)
    loss = [LossModel(p, 40 + r) for r, p in enumerate((0.1, 0.3, 0.5))]
    eps0, c0 = np.array([3.0, 1.0, 0.5]), np.array([0.2, 0.3, 0.4])
    rec = RealisedRecursion(system, D, eps0=eps0[:2], c0=c0[:2], **kw)
    ones = [RealisedRun(system, D, eps0=float(eps0[r]), c0=float(c0[r]), **kw)
            for r in range(3)]
    alive = [0, 1]
    steps = 2 * K + 20
    for t in range(1, steps + 1):
        if t == 6:                                 # run 2 enters at its m = 0
            rec.add(eps0[2:], c0[2:])
            alive.append(2)
        if t == steps // 2:                        # run 0 leaves
            rec.keep(np.array([False, True, True]))
            alive.remove(0)
        Ws = [step_matrices(net, loss[r].masks(net, t)) for r in alive]
        b = rec.push(np.stack(Ws))
        for row, (r, W) in enumerate(zip(alive, Ws, strict=True)):
            o = ones[r].push(W)
            for name in ('hbar_e', 'hbar_c', 'h_e', 'h_c', 'e_s'):
                assert getattr(o, name) == pytest.approx(getattr(b, name)[row], rel=1e-12), (
                    t, r, name)
            assert ones[r].z == pytest.approx(b.z[row], rel=1e-12)
            if ones[r].m > K:
                assert ones[r].window_gain == pytest.approx(b.window_gain[row], rel=1e-12)
            else:
                assert math.isnan(ones[r].window_gain) and math.isnan(b.window_gain[row])


# --- the certificate holds --------------------------------------------------------------------

@pytest.mark.parametrize('which,p,window', [
    ('paper', 0.1, 100), ('paper', 0.3, 100), ('paper', 0.5, 100), ('paper', 0.5, 25),
    ('mixed', 0.1, 100), ('mixed', 0.3, 100), ('mixed', 0.5, 100), ('mixed', 0.5, 25)])
def test_the_bound_holds_at_every_step_for_many_seeds(which, p, window, paper, mixed):
    sc = paper if which == 'paper' else mixed
    runs = 8
    seed = 1000 + int(100 * p) + window
    H = 440 if which == 'paper' else 300           # task 1, its switch, and m > K
    mc = run_montecarlo(sc, runs, seed=seed, loss=LossModel(p, seed), horizon=H,
                        window=window)
    assert mc.violations() == {'estimation': 0, 'tracking': 0}
    row = sweep_row(SweepCounts.of(mc), mc.switch_times, p, 1.0, certified=True)
    assert row['false_target_claims']['steps'] == 0
    assert row['false_accomplishments']['tasks'] == 0
    # The bound is not vacuous: it is finite and the errors come within reach of it.
    with np.errstate(invalid='ignore'):
        ratio = mc.est_error / mc.hbar_e
    assert np.nanmax(ratio) > 0.05
    assert np.all(np.isfinite(mc.hbar_c[~np.isnan(mc.hbar_c)]))


@pytest.mark.parametrize('which', ['paper', 'mixed'])
def test_whole_missions_under_loss_hold_the_bound_and_hand_over_certified_bounds(which, paper,
                                                                                   mixed):
    sc = paper if which == 'paper' else mixed
    p = 0.5 if which == 'paper' else 0.3
    run = simulate(sc, 21, receipts=LossModel(p, 21))
    assert run.violations() == {'estimation': 0, 'tracking': 0}
    assert run.mission_complete
    # Every accomplishment had the true position inside the target.
    a = run.arrays
    for k, t in enumerate(run.switch_times):
        task = sc.task(k + 1)
        assert np.linalg.norm(task.D @ a['x'][t - 1] - task.center) <= task.radius
    # The hand-over: the next task's chain starts from the certified bounds at the switch.
    robot = TaskSwitchController(sc, lossy=True)
    rep = sc.task(1).network.reporting
    col = list(a['sensor_ids']).index(rep)
    t_sw = run.switch_times[0]
    masks = dict(run.receipts)
    for t in range(1, t_sw + 1):
        dec = robot.step(t, a['xhat'][t - 1, col])
        robot.receive_masks(t, masks[t])
    assert dec.handover is not None
    jump = float(np.linalg.norm(sc.task(2).reference.r[0] - dec.r_eval))
    assert robot.tracker.eps0 == dec.bounds.e_s
    assert robot.tracker.c0 == dec.bounds.hbar_c + jump
