"""Properties of the comparison baselines (dsn_core.baselines, SPEC section 7)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from dsn_core import baselines as bl
from dsn_core import rng
from dsn_core.errors import DsnCoreError
from dsn_core.scenario import load_scenario, Scenario, scenario_from_dict

PAPER = Path(__file__).resolve().parents[1] / 'scenarios' / 'paper.yaml'


def _variant(zero: tuple[str, ...]) -> Scenario:
    data: dict[str, Any] = yaml.safe_load(PAPER.read_text(encoding='utf-8'))
    for name in zero:
        data['noise'][name]['distribution'] = 'zero'
    return scenario_from_dict(data, source=f'paper.yaml with zero {zero}')


@pytest.fixture(scope='module')
def paper() -> Scenario:
    return load_scenario(PAPER)


@pytest.fixture(scope='module')
def quiet() -> Scenario:
    """No process or measurement noise, random initial estimation errors."""
    return _variant(('process', 'measurement'))


@pytest.fixture(scope='module')
def silent() -> Scenario:
    """No noise at all (every sensor starts with the true state)."""
    return _variant(('process', 'measurement', 'initial_error'))


def test_compare_task1_keys_shapes_and_common_start(paper: Scenario) -> None:
    eps = bl.compare_task1(paper, 3, seed=2, steps=40)
    assert tuple(eps) == bl.BASELINES
    r1 = paper.task(1).reference.at(0)[0]
    for name, e in eps.items():
        assert e.shape == (40,), name
        assert e.dtype == np.float64
        # Every method starts from the same true state x(1).
        assert e[0] == pytest.approx(np.linalg.norm(paper.x1 - r1), rel=1e-12), name
    for name in ('ours', 'CKFFC', 'reference input'):
        assert np.all(np.isfinite(eps[name])), name


def test_reference_input_is_open_loop_propagation_plus_noise(paper: Scenario) -> None:
    seed, steps = 7, 120
    run = bl.reference_input_run(paper, 1, seed=seed, steps=steps)
    w = rng.draw_noise(paper, seed, horizon=steps).w
    c = paper.x1 - paper.task(1).reference.at(0)[0]
    expected = []
    for k in range(steps):
        expected.append(np.linalg.norm(c))
        c = paper.A @ c + w[k]                    # c(t+1) = A c(t) + w(t)
    np.testing.assert_allclose(run.track_error[:, 0], expected, rtol=1e-9, atol=1e-10)
    assert run.xhat is None and run.est_error is None


def test_same_seed_same_draws_different_seed_differs(paper: Scenario) -> None:
    a = bl.reference_input_run(paper, 4, seed=3, steps=50).epsilon
    b = bl.reference_input_run(paper, 4, seed=3, steps=50).epsilon
    c = bl.reference_input_run(paper, 4, seed=4, steps=50).epsilon
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a[1:], c[1:])


@pytest.mark.parametrize('method', [bl.ckffc_run, bl.csgefc_run, bl.reference_input_run])
def test_run_j_uses_seed_plus_j(paper: Scenario, method: Any) -> None:
    many = method(paper, 3, seed=5, steps=30)
    one = method(paper, 1, seed=6, steps=30)
    np.testing.assert_allclose(many.track_error[:, 1], one.track_error[:, 0], rtol=1e-12)


def test_ckffc_starts_from_the_reporting_sensors_initial_estimate(paper: Scenario) -> None:
    run = bl.ckffc_run(paper, 2, seed=9, steps=5, control_estimate='predicted')
    s = paper.task(1).network.reporting
    assert run.xhat is not None
    for j in range(2):
        np.testing.assert_array_equal(run.xhat[0, j], rng.initial_estimate(paper, 9 + j, s))


def test_ckffc_covariances_are_uniform_variances(paper: Scenario) -> None:
    Q, R, P0 = bl.ckffc_covariances(paper)
    M = sum(paper.sensors[i].C.shape[0] for i in paper.task(1).network.members)
    np.testing.assert_allclose(Q, np.eye(paper.n) * paper.process_noise.half_width ** 2 / 3)
    np.testing.assert_allclose(R, np.eye(M) * paper.measurement_noise.half_width ** 2 / 3)
    np.testing.assert_allclose(P0, np.eye(paper.n) * paper.initial_error.half_width ** 2 / 3)


@pytest.mark.parametrize('control_estimate', ['filtered', 'predicted'])
def test_ckffc_matches_a_plain_kalman_loop(paper: Scenario, control_estimate: str) -> None:
    """The vectorised filter equals a textbook one-run loop (standard-form covariance)."""
    seed, steps = 11, 60
    run = bl.ckffc_run(paper, 1, seed=seed, steps=steps, control_estimate=control_estimate)
    net = paper.task(1).network
    tr = rng.draw_noise(paper, seed, horizon=steps)
    A, B, K = paper.A, paper.B, paper.K
    C = np.vstack([paper.sensors[i].C for i in net.members])
    Q, R, P = bl.ckffc_covariances(paper)
    x = paper.x1.copy()
    xh = paper.x1 + tr.e0[net.reporting]
    errs = []
    for k in range(steps):
        r, ur = paper.task(1).reference.at(k)
        errs.append(np.linalg.norm(x - r))
        y = C @ x + np.concatenate([tr.v[i][k] for i in net.members])
        gain = np.linalg.solve(C @ P @ C.T + R, C @ P).T
        xf = xh + gain @ (y - C @ xh)
        P = (np.eye(paper.n) - gain @ C) @ P
        u = K @ ((xf if control_estimate == 'filtered' else xh) - r) + ur
        xh = A @ xf + B @ u
        P = A @ P @ A.T + Q
        x = A @ x + B @ u + tr.w[k]
    np.testing.assert_allclose(run.track_error[:, 0], errs, rtol=1e-7, atol=1e-9)


def test_ckffc_noise_free_estimate_and_navigation_error_vanish(quiet: Scenario,
                                                                silent: Scenario) -> None:
    run = bl.ckffc_run(quiet, 3, seed=1, steps=400)
    assert run.est_error is not None
    assert np.all(run.est_error[-1] < 1e-3 * run.est_error[0])
    assert np.all(run.est_error[-1] < 1e-3)
    assert run.epsilon[-1] < 1e-4 * run.epsilon.max()
    exact = bl.ckffc_run(silent, 2, seed=1, steps=400)
    assert exact.est_error is not None
    assert np.max(exact.est_error) < 1e-9
    assert exact.epsilon[-1] < 1e-9 * exact.epsilon[0]


def test_csgefc_gamma_minimises_spectral_radius_on_grid(paper: Scenario) -> None:
    beta, gamma = bl.csgefc_gains(paper)
    assert beta == paper.task(1).network.alpha
    grid = bl.csgefc_gamma_grid(paper)
    k = int(np.argmin(np.abs(grid - gamma)))
    assert grid[k] == gamma
    rho = bl.csgefc_spectral_radius(paper, beta, gamma)
    for j in (k - 1, k + 1):
        if 0 <= j < grid.size:
            assert rho <= bl.csgefc_spectral_radius(paper, beta, float(grid[j])) + 1e-12
    coarse = grid[::20]
    assert rho <= min(bl.csgefc_spectral_radius(paper, beta, float(g)) for g in coarse) + 1e-12
    # Documented finding: the scalar-gain design cannot be stabilised on the seed scenario.
    assert rho > 1.0


def test_csgefc_custom_grid(paper: Scenario) -> None:
    grid = [0.9, 0.1, 0.5]
    rhos = [bl.csgefc_spectral_radius(paper, paper.task(1).network.alpha, g) for g in grid]
    assert bl.csgefc_gains(paper, grid=grid)[1] == grid[int(np.argmin(rhos))]
    with pytest.raises(DsnCoreError):
        bl.csgefc_gains(paper, grid=[])


def test_csgefc_error_matrix_is_the_simulated_error_dynamics(paper: Scenario) -> None:
    """z = [E; c] follows z(t+1) = Psi z(t) + (noise terms of the docstring), run by run."""
    seed, steps, runs = 4, 10, 2
    net = paper.task(1).network
    N, n = net.size, paper.n
    beta, gamma = 0.2, 0.3
    run = bl.csgefc_run(paper, runs, seed=seed, steps=steps, gains=(beta, gamma),
                        record_all=True)
    assert run.xhat_all is not None
    Psi = bl.csgefc_error_matrix(paper, beta, gamma)
    assert Psi.shape == ((N + 1) * n, (N + 1) * n)
    for j in range(runs):
        tr = rng.draw_noise(paper, seed + j, horizon=steps)
        for k in range(steps - 1):
            def z(kk: int, j: int = j) -> np.ndarray:
                r = paper.task(1).reference.at(kk)[0]
                x = run.x[kk, j]
                assert run.xhat_all is not None
                return np.concatenate([(run.xhat_all[kk, :, j] - x).ravel(), x - r])
            noise = np.concatenate(
                [gamma * paper.A @ paper.sensors[i].C.T @ tr.v[i][k] - tr.w[k]
                 for i in net.members] + [tr.w[k]])
            pred = Psi @ z(k) + noise
            np.testing.assert_allclose(z(k + 1), pred, rtol=1e-8,
                                       atol=1e-8 * max(1.0, float(np.abs(pred).max())))


def test_csgefc_diverges_as_documented(paper: Scenario) -> None:
    run = bl.csgefc_run(paper, 2, seed=1, steps=80)
    assert run.epsilon[-1] > 1e6 * run.epsilon[0]


def test_invalid_arguments(paper: Scenario) -> None:
    with pytest.raises(DsnCoreError):
        bl.compare_task1(paper, 0)
    with pytest.raises(DsnCoreError):
        bl.reference_input_run(paper, 2, steps=0)
    with pytest.raises(DsnCoreError):
        bl.ckffc_run(paper, 1, steps=3, control_estimate='smoothed')
    nz = bl.task1_noise(paper, 2, seed=1, steps=5)
    with pytest.raises(DsnCoreError):
        bl.ckffc_run(paper, 3, steps=5, noise=nz)
