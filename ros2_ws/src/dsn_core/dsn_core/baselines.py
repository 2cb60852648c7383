"""Baselines of the paper's comparison figure (Fig. 6 'compare'; SPEC section 7).

Task 1 only, ``t = 1..steps`` (default 400), no task switching; the metric is the average
navigation error ``epsilon(t) = mean_runs ||x(t) - r(t)||``. Methods (:data:`BASELINES`):

``ours``
    Algorithms 1-2 (two-time-scale distributed estimator, ``L`` consensus rounds per step), run by
    :func:`dsn_core.montecarlo.run_montecarlo` with ``switching=False``.
``CKFFC``
    A centralised Kalman filter over the stacked measurements of task 1's network, with the same
    feedback controller (:func:`ckffc_run`).
``CSGEFC``
    A single-time-scale consensus + innovations estimator with two scalar gains after Khan and
    Jadbabaie's CSGE (one exchange per step), with the same feedback controller and the sensors'
    predicted control (:func:`csgefc_run`).
``reference input``
    Open loop ``u = u_r`` (:func:`reference_input_run`).

Every method sees the same random draws: run ``j`` uses seed ``seed + j`` and the named streams
of :func:`dsn_core.rng.draw_noise` (``w``, ``v_i`` and ``x_hat_i(1) - x(1)`` per sensor id), as
the Monte Carlo engine does. Index convention: arrays are 0-based in time, row ``k`` is step
``t = k + 1``; the reference at step ``t`` is ``task(1).reference.at(t - 1)``.

Per step ``t`` every closed-loop method does, in this order: record ``||x(t) - r(t)||``; the
robot applies ``u(t) = K (x_hat(t) - r(t)) + u_r(t)`` with the estimate it holds; the estimator
consumes ``y_i(t) = C_i x(t) + v_i(t)``; the plant moves, ``x(t+1) = A x(t) + B u(t) + w(t)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dsn_core import rng
from dsn_core.errors import DsnCoreError
from dsn_core.montecarlo import run_montecarlo
from dsn_core.scenario import Scenario

Array = NDArray[np.float64]

#: The methods of the comparison, in the order the figure lists them.
BASELINES = ('ours', 'CKFFC', 'CSGEFC', 'reference input')

#: Number of points of the 1-d grid over the CSGE innovation gain ``gamma``.
GAMMA_GRID_POINTS = 400


@dataclass(frozen=True)
class Task1Noise:
    """The random draws of ``runs`` runs restricted to task 1's network.

    Attributes
    ----------
    seeds : tuple of int
        ``seed + j`` for run ``j``.
    w : (R, H, n) array
        Process noise, ``w[j, k] = w(k + 1)`` of run ``j``.
    v : dict member id -> (R, H, M_i) array
        Measurement noise, ``v[i][j, k] = v_i(k + 1)``.
    e0 : dict member id -> (R, n) array
        Initial estimation error ``x_hat_i(1) - x(1)``.
    """

    seeds: tuple[int, ...]
    w: Array
    v: dict[int, Array]
    e0: dict[int, Array]


@dataclass(frozen=True)
class BaselineRun:
    """Per-step, per-run trajectories of one method (index ``[k, run]``, ``k = t - 1``).

    Attributes
    ----------
    track_error : (steps, R) array
        ``||x(t) - r(t)||``.
    x : (steps, R, n) array
        True state ``x(t)``.
    xhat : (steps, R, n) array or None
        The estimate the robot's controller used at ``t`` (None for the open loop).
    est_error : (steps, R) array or None
        ``||x_hat(t) - x(t)||`` of that estimate (None for the open loop).
    xhat_all : (steps, N, R, n) array or None
        Every member's estimate (CSGEFC with ``record_all=True`` only), members ascending.
    """

    track_error: Array
    x: Array
    xhat: Array | None = None
    est_error: Array | None = None
    xhat_all: Array | None = None

    @property
    def epsilon(self) -> Array:
        """``epsilon(t) = mean_runs ||x(t) - r(t)||``, shape (steps,)."""
        return np.asarray(np.mean(self.track_error, axis=1), dtype=np.float64)


def _check(runs: int, steps: int) -> None:
    if runs < 1:
        msg = f'runs must be >= 1, got {runs}'
        raise DsnCoreError(msg)
    if steps < 1:
        msg = f'steps must be >= 1, got {steps}'
        raise DsnCoreError(msg)


def task1_noise(scenario: Scenario, runs: int, *, seed: int = 1, steps: int = 400) -> Task1Noise:
    """Draw the noise of runs ``seed .. seed + runs - 1`` for task 1's members.

    Uses :func:`dsn_core.rng.draw_noise` with ``horizon=steps``, i.e. exactly the draws of
    :func:`dsn_core.montecarlo.run_montecarlo` with the same seed and horizon.
    """
    _check(runs, steps)
    members = scenario.task(1).network.members
    seeds = tuple(seed + j for j in range(runs))
    traces = [rng.draw_noise(scenario, s, horizon=steps) for s in seeds]
    return Task1Noise(
        seeds=seeds,
        w=np.stack([tr.w for tr in traces]),
        v={i: np.stack([tr.v[i] for tr in traces]) for i in members},
        e0={i: np.stack([tr.e0[i] for tr in traces]) for i in members})


def _reference_table(scenario: Scenario, steps: int) -> tuple[Array, Array]:
    """``r(t), u_r(t)`` of task 1 for ``t = 1..steps`` as (steps, n), (steps, p) arrays."""
    ref = scenario.task(1).reference
    rows = [ref.at(k) for k in range(steps)]
    return (np.array([r for r, _ in rows], dtype=np.float64),
            np.array([u for _, u in rows], dtype=np.float64))


def _row_norm(a: Array) -> Array:
    """Euclidean norm over the last axis, without overflowing for huge (diverged) entries.

    Entries that overflowed (inf or NaN from ``inf - inf``) report ``inf``.
    """
    scale = np.max(np.abs(a), axis=-1)
    with np.errstate(invalid='ignore', divide='ignore', over='ignore'):
        out = scale * np.sqrt(np.sum((a / scale[..., None]) ** 2, axis=-1))
    out = np.where(scale > 0, out, 0.0)
    return np.asarray(np.where(np.isfinite(out), out, np.inf), dtype=np.float64)


def _noise_for(scenario: Scenario, runs: int, seed: int, steps: int,
               noise: Task1Noise | None) -> Task1Noise:
    if noise is None:
        return task1_noise(scenario, runs, seed=seed, steps=steps)
    if noise.w.shape[0] != runs or noise.w.shape[1] < steps:
        msg = (f'noise holds {noise.w.shape[0]} runs x {noise.w.shape[1]} steps, '
               f'need {runs} x {steps}')
        raise DsnCoreError(msg)
    return noise


# --------------------------------------------------------------------------------------
# Reference input (open loop).


def reference_input_run(scenario: Scenario, runs: int, *, seed: int = 1, steps: int = 400,
                        noise: Task1Noise | None = None) -> BaselineRun:
    """Open loop ``u(t) = u_r(t)``.

    Solves ``x(t+1) = A x(t) + B u_r(t) + w(t)``, ``x(1) = x1``. Because the reference satisfies
    ``r(t+1) = A r(t) + B u_r(t)``, the deviation ``c = x - r`` obeys ``c(t+1) = A c(t) + w(t)``
    from ``c(1) = x1 - r(1)``: nothing corrects it, so with the seed scenario's marginally stable
    ``A`` (double integrators) it drifts.

    Returns
    -------
    BaselineRun
        ``track_error`` (steps, runs); ``xhat`` and ``est_error`` are None.
    """
    nz = _noise_for(scenario, runs, seed, steps, noise)
    A_T, B_T = scenario.A.T, scenario.B.T
    r, ur = _reference_table(scenario, steps)
    X = np.tile(scenario.x1, (runs, 1))
    xs = np.empty((steps, runs, scenario.n))
    for k in range(steps):
        xs[k] = X
        X = X @ A_T + ur[k] @ B_T + nz.w[:, k]
    return BaselineRun(track_error=_row_norm(xs - r[:, None, :]), x=xs)


# --------------------------------------------------------------------------------------
# CKFFC: centralised Kalman filter + the feedback controller.


def ckffc_covariances(scenario: Scenario) -> tuple[Array, Array, Array]:
    """``Q`` (n x n), ``R`` (M x M) and ``P_0`` (n x n) of the centralised Kalman filter.

    Element-wise uniform noise on ``[-a, a]`` has variance ``a^2 / 3``, so
    ``Q = (a_w^2 / 3) I_n``, ``R = (a_v^2 / 3) I_M`` (``M`` = rows of the stacked ``C``) and
    ``P_0 = (a_x^2 / 3) I_n``, with ``a`` the scenario's half widths (used even when a noise is
    configured as ``zero``, so that the filter stays well defined).
    """
    n = scenario.n
    net = scenario.task(1).network
    M = sum(scenario.sensors[i].C.shape[0] for i in net.members)
    Q = np.eye(n) * scenario.process_noise.half_width ** 2 / 3.0
    R = np.eye(M) * scenario.measurement_noise.half_width ** 2 / 3.0
    P0 = np.eye(n) * scenario.initial_error.half_width ** 2 / 3.0
    return Q, R, P0


def ckffc_run(scenario: Scenario, runs: int, *, seed: int = 1, steps: int = 400,
              noise: Task1Noise | None = None, control_estimate: str = 'filtered') -> BaselineRun:
    """Centralised Kalman filter over task 1's active sensors, with the same feedback controller.

    With ``C~ = [C_i]_{i in V_1}`` (rows, members ascending), ``y~ = [y_i]`` and
    :func:`ckffc_covariances`, per step ``t`` (the covariances and gains are the same for every
    run, so they are computed once per step):

    * measurement update: ``S = C~ P(t|t-1) C~^T + R``, ``F = P(t|t-1) C~^T S^+``,
      ``x_hat(t|t) = x_hat(t|t-1) + F (y~(t) - C~ x_hat(t|t-1))``,
      ``P(t|t) = (I - F C~) P(t|t-1) (I - F C~)^T + F R F^T`` (Joseph form);
    * control: ``u(t) = K (x_hat(t|t) - r(t)) + u_r(t)`` (``control_estimate='filtered'``, the
      default: the centre has ``y(t)`` before it acts) or with ``x_hat(t|t-1)``
      (``'predicted'``: the same information as the reporting sensor in our method);
    * time update with the real input: ``x_hat(t+1|t) = A x_hat(t|t) + B u(t)``,
      ``P(t+1|t) = A P(t|t) A^T + Q``.

    Start: ``x_hat(1|0) = x1 + e0[s]`` (the reporting sensor's initial estimate of the same run),
    ``P(1|0) = P_0``.

    Returns
    -------
    BaselineRun
        ``track_error``, ``x``; ``xhat`` / ``est_error`` of the estimate the controller used.
    """
    if control_estimate not in ('filtered', 'predicted'):
        msg = f"control_estimate must be 'filtered' or 'predicted', got {control_estimate!r}"
        raise DsnCoreError(msg)
    nz = _noise_for(scenario, runs, seed, steps, noise)
    sc = scenario
    net = sc.task(1).network
    n = sc.n
    A, B, K = sc.A, sc.B, sc.K
    C = np.vstack([sc.sensors[i].C for i in net.members])                 # (M, n)
    Q, Rm, P = ckffc_covariances(sc)
    V = np.concatenate([nz.v[i][:, :steps] for i in net.members], axis=2)   # (R, H, M)
    r, ur = _reference_table(sc, steps)
    X = np.tile(sc.x1, (runs, 1))
    Xh = sc.x1 + nz.e0[net.reporting]                                      # x_hat(1|0), (R, n)
    xs = np.empty((steps, runs, n))
    xh_used = np.empty((steps, runs, n))
    eye = np.eye(n)
    filtered = control_estimate == 'filtered'
    for k in range(steps):
        xs[k] = X
        Y = X @ C.T + V[:, k]
        S = C @ P @ C.T + Rm
        F = P @ C.T @ np.linalg.pinv(S, hermitian=True)
        Xf = Xh + (Y - Xh @ C.T) @ F.T
        IF = eye - F @ C
        P = IF @ P @ IF.T + F @ Rm @ F.T
        xc = Xf if filtered else Xh
        xh_used[k] = xc
        U = (xc - r[k]) @ K.T + ur[k]
        Xh = Xf @ A.T + U @ B.T
        P = A @ P @ A.T + Q
        X = X @ A.T + U @ B.T + nz.w[:, k]
    return BaselineRun(track_error=_row_norm(xs - r[:, None, :]), x=xs, xhat=xh_used,
                       est_error=_row_norm(xh_used - xs))


# --------------------------------------------------------------------------------------
# CSGEFC: single-time-scale consensus + innovations with scalar gains.


def csgefc_error_matrix(scenario: Scenario, beta: float, gamma: float) -> Array:
    """The noise-free collective error dynamics ``Psi`` of CSGEFC on task 1.

    With ``e_i = x_hat_i - x`` (members ascending), ``E = [e_i]``, ``c = x - r``, ``z = [E; c]``
    and ``s`` the reporting sensor, the CSGEFC update (:func:`csgefc_run`) gives

    ``E(t+1) = Phi E(t) + gamma (I_N (x) A) blkdiag_i(C_i^T) V(t) - 1_N (x) w(t)``,
    ``c(t+1) = (A + B K) c(t) + B K e_s(t) + w(t)``, with

    ``Phi = (I_N (x) A) (I_{Nn} - beta (Lap (x) I_n) - gamma blkdiag_i(C_i^T C_i))
    + (I_N - 1_N e_s^T) (x) (B K)``,

    the last term from the predicted control ``u_hat_i - u = K (e_i - e_s)``. Returned is

    ``Psi = [[Phi, 0], [e_s^T (x) (B K), A + B K]]``, shape ((N + 1) n, (N + 1) n),

    so ``z(t+1) = Psi z(t)`` without noise and ``rho(Psi) = max(rho(Phi), rho(A + B K))``.
    """
    sc = scenario
    net = sc.task(1).network
    N, n = net.size, sc.n
    A, BK = sc.A, sc.B @ sc.K
    DC = np.zeros((N * n, N * n))
    for a, i in enumerate(net.members):
        C = sc.sensors[i].C
        DC[a * n:(a + 1) * n, a * n:(a + 1) * n] = C.T @ C
    es = np.zeros(N)
    es[net.index(net.reporting)] = 1.0
    Phi = (np.kron(np.eye(N), A)
           @ (np.eye(N * n) - beta * np.kron(net.laplacian, np.eye(n)) - gamma * DC)
           + np.kron(np.eye(N) - np.outer(np.ones(N), es), BK))
    Psi = np.zeros(((N + 1) * n, (N + 1) * n))
    Psi[:N * n, :N * n] = Phi
    Psi[N * n:, :N * n] = np.kron(es[None, :], BK)
    Psi[N * n:, N * n:] = A + BK
    return Psi


def csgefc_spectral_radius(scenario: Scenario, beta: float, gamma: float) -> float:
    """``rho(Psi)`` of :func:`csgefc_error_matrix` (< 1 iff the noise-free errors decay)."""
    return float(np.max(np.abs(np.linalg.eigvals(csgefc_error_matrix(scenario, beta, gamma)))))


def csgefc_gamma_grid(scenario: Scenario, *, points: int = GAMMA_GRID_POINTS) -> Array:
    """The grid ``gamma_k = k gamma_max / points``, ``k = 1..points``, searched by the design.

    ``gamma_max = 2 / max_i ||C_i||^2`` is where the local innovation step
    ``I - gamma C_i^T C_i`` stops contracting the measured subspace. ``gamma = 0`` (an estimator
    that ignores its measurements) is excluded.
    """
    net = scenario.task(1).network
    c2 = max(float(np.linalg.norm(scenario.sensors[i].C, 2)) ** 2 for i in net.members)
    return np.arange(1, points + 1, dtype=np.float64) * (2.0 / c2) / points


def csgefc_gains(scenario: Scenario, *, grid: Sequence[float] | Array | None = None
                 ) -> tuple[float, float]:
    """The two scalar gains ``(beta, gamma)`` of CSGEFC on task 1.

    ``beta`` is the network's consensus step ``alpha = 2 / (lambda_2 + lambda_max)``; ``gamma``
    minimises ``rho(Psi(beta, gamma))`` (:func:`csgefc_error_matrix`) over ``grid`` (default
    :func:`csgefc_gamma_grid`), first minimiser on ties.

    On the seed scenario this design cannot be stabilised: ``rho(Psi)`` increases with
    ``gamma`` from about 2.487 (so the grid's first point is chosen), and a 2-d scan over
    ``beta in [0, 0.5]``, ``gamma in [0, 2]`` finds no pair with ``rho < 1``: the smallest
    value, 1 (marginal) to rounding, is attained only on the degenerate edges ``beta = 0`` (no
    communication) or ``gamma = 0`` with small ``beta`` (measurements ignored). Two structural
    reasons: (i) a scalar innovation ``gamma C_i^T (y_i - C_i x_hat_i)`` only corrects the
    measured positions, never the velocities, which only the consensus term touches, so even
    with the true ``u`` known the network average of the velocity error is never corrected
    (``rho = 1``); (ii) with the
    predicted control the sensors' disagreement enters through ``B K (e_i - e_s)``, and with
    ``||K|| ~ 1e4`` one exchange per step cannot suppress it (our method uses ``L = 5``).
    """
    net = scenario.task(1).network
    beta = float(net.alpha)
    g = csgefc_gamma_grid(scenario) if grid is None else np.asarray(grid, dtype=np.float64)
    if g.ndim != 1 or g.size == 0:
        msg = 'grid must be a non-empty 1-d sequence of gamma values'
        raise DsnCoreError(msg)
    rho = np.array([csgefc_spectral_radius(scenario, beta, float(x)) for x in g])
    return beta, float(g[int(np.argmin(rho))])


def csgefc_run(scenario: Scenario, runs: int, *, seed: int = 1, steps: int = 400,
               noise: Task1Noise | None = None, gains: tuple[float, float] | None = None,
               record_all: bool = False) -> BaselineRun:
    """CSGE-type estimator (one exchange per step) with the feedback controller.

    Each member ``i`` of task 1's network, at step ``t``::

        u_hat_i(t)   = K (x_hat_i(t) - r(t)) + u_r(t)               (predicted control)
        x_hat_i(t+1) = A [ x_hat_i(t) + beta sum_{j in N_i} (x_hat_j(t) - x_hat_i(t))
                           + gamma C_i^T (y_i(t) - C_i x_hat_i(t)) ] + B u_hat_i(t)

    with ``x_hat_i(1) = x1 + e0[i]``; the robot applies ``u(t) = K (x_hat_s(t) - r(t)) + u_r(t)``
    with the reporting sensor's estimate. The neighbour sum is evaluated as ``-(Lap x_hat)_i``.
    ``gains = (beta, gamma)`` defaults to :func:`csgefc_gains`. The noise-free errors evolve by
    :func:`csgefc_error_matrix`; on the seed scenario that matrix is unstable for every gain
    pair, so the errors grow geometrically (still simulated, as the paper reports CSGEFC does
    not stabilise). Entries that overflow float64 report ``inf``.

    Returns
    -------
    BaselineRun
        ``xhat`` / ``est_error`` are the reporting sensor's; ``xhat_all`` (steps, N, R, n) if
        ``record_all``.
    """
    nz = _noise_for(scenario, runs, seed, steps, noise)
    sc = scenario
    net = sc.task(1).network
    N, n = net.size, sc.n
    beta, gamma = csgefc_gains(sc) if gains is None else gains
    A_T, B_T, K_T = sc.A.T, sc.B.T, sc.K.T
    Lap = net.laplacian
    s = net.index(net.reporting)
    r, ur = _reference_table(sc, steps)
    X = np.tile(sc.x1, (runs, 1))
    XH = np.stack([sc.x1 + nz.e0[i] for i in net.members])                # (N, R, n)
    xs = np.empty((steps, runs, n))
    xh_s = np.empty((steps, runs, n))
    xh_all = np.empty((steps, N, runs, n)) if record_all else None
    with np.errstate(over='ignore', invalid='ignore'):
        for k in range(steps):
            xs[k] = X
            xh_s[k] = XH[s]
            if xh_all is not None:
                xh_all[k] = XH
            U = (XH[s] - r[k]) @ K_T + ur[k]
            cons = -(Lap @ XH.reshape(N, -1)).reshape(N, runs, n)
            Z = XH + beta * cons
            for a, i in enumerate(net.members):
                C = sc.sensors[i].C
                Y = X @ C.T + nz.v[i][:, k]
                Z[a] += gamma * (Y - XH[a] @ C.T) @ C
            U_hat = (XH - r[k]) @ K_T + ur[k]                              # (N, R, p)
            XH = Z @ A_T + U_hat @ B_T
            X = X @ A_T + U @ B_T + nz.w[:, k]
    return BaselineRun(track_error=_row_norm(xs - r[:, None, :]), x=xs, xhat=xh_s,
                       est_error=_row_norm(xh_s - xs), xhat_all=xh_all)


# --------------------------------------------------------------------------------------
# Ours and the comparison.


def ours_track_error(scenario: Scenario, runs: int, *, seed: int = 1,
                     steps: int = 400) -> Array:
    """``||x(t) - r(t)||`` (steps, runs) of Algorithms 1-2 held in task 1 (no switching)."""
    _check(runs, steps)
    res = run_montecarlo(scenario, runs, seed=seed, horizon=steps, switching=False)
    return np.asarray(res.track_error, dtype=np.float64)


def compare_task1(scenario: Scenario, runs: int, *, seed: int = 1,
                  steps: int = 400) -> dict[str, NDArray[np.float64]]:
    """epsilon(t) for t = 1..steps of every method in BASELINES (each shape (steps,)).

    ``epsilon(t) = (1 / runs) sum_j ||x^j(t) - r(t)||`` over runs ``j`` with seeds
    ``seed .. seed + runs - 1``; every method uses the same draws per run. ``ours`` uses
    ``nanmean`` over the Monte Carlo engine's record (no entry is NaN without switching).
    """
    _check(runs, steps)
    nz = task1_noise(scenario, runs, seed=seed, steps=steps)
    with np.errstate(invalid='ignore'):
        ours = np.nanmean(ours_track_error(scenario, runs, seed=seed, steps=steps), axis=1)
    return {
        'ours': np.asarray(ours, dtype=np.float64),
        'CKFFC': ckffc_run(scenario, runs, seed=seed, steps=steps, noise=nz).epsilon,
        'CSGEFC': csgefc_run(scenario, runs, seed=seed, steps=steps, noise=nz).epsilon,
        'reference input': reference_input_run(scenario, runs, seed=seed, steps=steps,
                                               noise=nz).epsilon,
    }
