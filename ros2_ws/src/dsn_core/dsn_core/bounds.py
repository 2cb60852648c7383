"""Bounds for the event trigger (SPEC section 5) and the running-time bound (Theorem 2).

Three modes, all computable by the robot alone:

``tight``  (default) exact transition-matrix bounds of the error system (SPEC 5.2);
``paper``  Algorithm 3 with Theorem 1's parameters (SPEC 5.1), astronomically conservative;
``oracle`` the true distance to the target, *simulation only* (SPEC 5.3).

Index conventions: ``m = t - t_{eta-1}`` is the local step of task ``eta`` (0 on its first
step); tasks are 1-based; members of a network are in ascending id order.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import NDArray

from dsn_core import design
from dsn_core.design import norm2
from dsn_core.errors import ReconfigurationError
from dsn_core.scenario import Network, Scenario

Array = NDArray[np.float64]
BOUND_MODES = ('tight', 'paper', 'oracle')

#: Truncate the exact power sequence once ``||Psi^m||_2`` is below this (a rigorous tail
#: bound covers the rest).
TAIL_THRESHOLD = 1e-16


@dataclass(frozen=True)
class Bounds:
    """Bounds in force at one step.

    ``hbar_e >= max_i ||x_hat_i - x||``, ``hbar_c >= ||x - r||``, ``h_e >= ||D (x - x_hat_s)||``,
    ``h_c >= ||D (x - r)||`` and ``e_s >= ||x_hat_s - x||`` (carried over at a switch).
    """

    hbar_e: float
    hbar_c: float
    h_e: float
    h_c: float
    e_s: float


@dataclass(frozen=True)
class SwitchInfo:
    """What the bound chain carries into a new task at the switch step ``t_{eta-1}``.

    ``r_jump = ||r_{eta-1,eta}(1) - r_old(t_{eta-1})||``.
    """

    bounds: Bounds
    r_jump: float


# ------------------------------------------------------------------------------------------
# tight: SPEC 5.2


def error_system(scenario: Scenario, eta: int,
                 network: Network | None = None) -> dict[str, Array]:
    """The error system ``z(m+1) = Psi z(m) + J_v V(m) + J_w w(m)`` of task ``eta``.

    ``z = [e_{i_1}; ...; e_{i_N}; c]`` with ``e_i = x_hat_i - x`` (members ascending) and
    ``c = x - r``; ``V = [v_{i_1}; ...; v_{i_N}]``.

    Returns
    -------
    dict with ``Psi`` ((N+1)n square), ``J_v`` ((N+1)n x sum M_i), ``J_w`` ((N+1)n x n),
    ``J_E_indep`` (E columns: independent initial errors), ``J_E_same`` (``[1_N (x) I_n; 0]``),
    ``J_c`` (``[0; I_n]``) and ``v_cols`` (column offsets of each sensor's block of ``J_v``).
    """
    sc = scenario
    net = sc.task(eta).network if network is None else network
    n, N = sc.n, net.size
    A, B, K = sc.A, sc.B, sc.K
    BK = B @ K
    W = design.consensus_matrix(net.laplacian, net.alpha, net.L) if N > 1 else np.eye(1)
    Wn = np.kron(W, np.eye(n))
    s = net.index(net.reporting)
    inner = np.zeros((N * n, N * n))
    for k, i in enumerate(net.members):
        Ci = sc.sensors[i].C
        inner[k * n:(k + 1) * n, k * n:(k + 1) * n] = A - net.gains[i] @ Ci + BK
        inner[k * n:(k + 1) * n, s * n:(s + 1) * n] -= BK
    dim = (N + 1) * n
    Psi = np.zeros((dim, dim))
    Psi[:N * n, :N * n] = Wn @ inner
    Psi[N * n:, s * n:(s + 1) * n] = BK
    Psi[N * n:, N * n:] = A + BK
    Ms = [sc.sensors[i].C.shape[0] for i in net.members]
    cols = np.concatenate([[0], np.cumsum(Ms)]).astype(int)
    Gblk = np.zeros((N * n, int(cols[-1])))
    for k, i in enumerate(net.members):
        Gblk[k * n:(k + 1) * n, cols[k]:cols[k + 1]] = net.gains[i]
    J_v = np.zeros((dim, int(cols[-1])))
    J_v[:N * n] = Wn @ Gblk
    J_w = np.zeros((dim, n))
    J_w[:N * n] = -Wn @ np.kron(np.ones((N, 1)), np.eye(n))
    J_w[N * n:] = np.eye(n)
    J_E_indep = np.zeros((dim, N * n))
    J_E_indep[:N * n] = np.eye(N * n)
    J_E_same = np.zeros((dim, n))
    J_E_same[:N * n] = np.kron(np.ones((N, 1)), np.eye(n))
    J_c = np.zeros((dim, n))
    J_c[N * n:] = np.eye(n)
    return {'Psi': Psi, 'J_v': J_v, 'J_w': J_w, 'J_E_indep': J_E_indep,
            'J_E_same': J_E_same, 'J_c': J_c, 'v_cols': cols.astype(float)}


@dataclass(frozen=True)
class TightCoefficients:
    """Coefficient sequences of SPEC 5.2 for one task: ``bound(m) = a eps0 + b c0 + g``.

    Each of ``a``, ``b``, ``g`` maps a selector name to an array over ``m``: ``e`` has shape
    (N, K) (one row per member, ascending), ``e_s``, ``De_s``, ``c``, ``Dc`` have shape (K,).
    Entry ``K - 1`` is a rigorous bound for every ``m >= K - 1`` (the tail).
    """

    a: dict[str, Array]
    b: dict[str, Array]
    g: dict[str, Array]
    exact_steps: int
    converged: bool
    spectral_radius: float

    @property
    def length(self) -> int:
        """Number of entries ``K`` of each sequence."""
        return int(self.g['c'].shape[-1])

    def bounds(self, m: int, eps0: float, c0: float) -> Bounds:
        """The bounds at local step ``m`` from initial bounds ``eps0`` (estimate) and ``c0``."""
        k = min(m, self.length - 1)
        a, b, g = self.a, self.b, self.g
        e = a['e'][:, k] * eps0 + b['e'][:, k] * c0 + g['e'][:, k]
        return Bounds(
            hbar_e=float(np.max(e)),
            hbar_c=float(a['c'][k] * eps0 + b['c'][k] * c0 + g['c'][k]),
            h_e=float(a['De_s'][k] * eps0 + b['De_s'][k] * c0 + g['De_s'][k]),
            h_c=float(a['Dc'][k] * eps0 + b['Dc'][k] * c0 + g['Dc'][k]),
            e_s=float(a['e_s'][k] * eps0 + b['e_s'][k] * c0 + g['e_s'][k]))


def _batched_norm(X: Array) -> Array:
    """Induced 2-norms of a stack of matrices (K, r, c)."""
    if X.shape[-1] == 1 or X.shape[-2] == 1:
        return np.sqrt(np.sum(X * X, axis=(-2, -1)))
    return np.linalg.norm(X, 2, axis=(-2, -1))


def tight_coefficients(scenario: Scenario, eta: int, *, max_steps: int | None = None,
                       network: Network | None = None,
                       independent: bool | None = None) -> TightCoefficients:
    """Compute the coefficient sequences of task ``eta`` (offline, once per task).

    For task 1 the initial errors are independent (``J_E`` = E columns, ``eps0 = sqrt(N) q_x``);
    for a later task all members start from the handed-over estimate
    (``J_E = [1_N (x) I_n; 0]``, ``eps0`` = the previous task's bound on ``||e_s||``).
    ``network`` replaces the task's network (a re-designed survivor network, see
    :mod:`dsn_core.faults`); ``independent`` overrides the choice of ``J_E`` (a reconfiguration
    within a task starts from independent errors: every survivor keeps its own estimate).
    """
    sc = scenario
    sysm = error_system(sc, eta, network)
    Psi = sysm['Psi']
    indep = (eta == 1) if independent is None else independent
    J_E = sysm['J_E_indep'] if indep else sysm['J_E_same']
    J_c, J_w, J_v = sysm['J_c'], sysm['J_w'], sysm['J_v']
    cols = sysm['v_cols'].astype(int)
    task = sc.task(eta)
    net = task.network if network is None else network
    n, N = sc.n, net.size
    D = task.D
    s = net.index(net.reporting)
    dim = Psi.shape[0]
    # Selector matrices (rows of z whose norm is wanted).
    sel: dict[str, Array] = {}
    for k in range(N):
        S = np.zeros((n, dim))
        S[:, k * n:(k + 1) * n] = np.eye(n)
        sel[f'e{k}'] = S
    S_s = np.zeros((n, dim))
    S_s[:, s * n:(s + 1) * n] = np.eye(n)
    S_c = np.zeros((n, dim))
    S_c[:, N * n:] = np.eye(n)
    sel['e_s'] = S_s
    sel['De_s'] = D @ S_s
    sel['c'] = S_c
    sel['Dc'] = D @ S_c
    cap = (sc.horizon if max_steps is None else max_steps) + 1
    powers = [np.eye(dim)]
    pnorms = [1.0]
    converged = False
    while len(powers) < cap:
        P = Psi @ powers[-1]
        powers.append(P)
        pnorms.append(norm2(P))
        if pnorms[-1] <= TAIL_THRESHOLD:
            converged = True
            break
    Pw = np.array(powers)                       # (K0, dim, dim)
    K0 = Pw.shape[0]
    a: dict[str, Array] = {}
    b: dict[str, Array] = {}
    g: dict[str, Array] = {}
    sqN = math.sqrt(N)
    for name, S in sel.items():
        SP = np.einsum('rd,kde->kre', S, Pw)      # S Psi^m, (K0, r, dim)
        aa = _batched_norm(SP @ J_E)
        bb = _batched_norm(SP @ J_c)
        nw = _batched_norm(SP @ J_w) * sc.q_w
        nv_all = sqN * _batched_norm(SP @ J_v)
        nv_sum = np.zeros(K0)
        for k in range(N):
            nv_sum += _batched_norm(SP @ J_v[:, cols[k]:cols[k + 1]])
        nv = np.minimum(nv_all, nv_sum) * sc.q_v
        inc = nw + nv
        gg = np.concatenate([[0.0], np.cumsum(inc)[:-1]])   # sum over j < m
        if converged:
            # Rigorous tail for every m >= K0: ||Psi^m|| <= Mx * delta (see module notes).
            delta = pnorms[-1]
            Mx = max(pnorms[:-1])
            sum_head = float(np.sum(pnorms[:-1]))
            tail_pow = Mx * delta
            tail_sum = delta / (1.0 - delta) * sum_head
            nS = norm2(S)
            aa = np.append(aa, nS * tail_pow * norm2(J_E))
            bb = np.append(bb, nS * tail_pow * norm2(J_c))
            tail_inc = nS * (norm2(J_w) * sc.q_w + sqN * norm2(J_v) * sc.q_v)
            gg = np.append(gg, gg[-1] + inc[-1] + tail_inc * tail_sum)
        a[name], b[name], g[name] = aa, bb, gg
    for dct in (a, b, g):
        dct['e'] = np.vstack([dct.pop(f'e{k}') for k in range(N)])
    return TightCoefficients(a=a, b=b, g=g, exact_steps=K0, converged=converged,
                             spectral_radius=design.spectral_radius(Psi))


class TightBounds:
    """Bound tracker of the ``tight`` mode; :meth:`at` may be called in any order."""

    def __init__(self, scenario: Scenario,
                 coefficients: list[TightCoefficients] | None = None) -> None:
        self.scenario = scenario
        self.coef = coefficients if coefficients is not None else [
            tight_coefficients(scenario, k + 1) for k in range(len(scenario.tasks))]
        N1 = scenario.task(1).network.size
        self.eta = 1
        self.current = self.coef[0]
        self.m0 = 0
        self.eps0 = math.sqrt(N1) * scenario.q_x
        self.c0 = scenario.q_r

    def start_task(self, eta: int, info: SwitchInfo, network: Network | None = None) -> None:
        """Restart the chain for task ``eta`` from the bounds at the switch (``network``: the
        task's network re-designed for its survivors, if some members are dead)."""
        self.eta = eta
        if network is None or network is self.scenario.task(eta).network:
            self.current = self.coef[eta - 1]
        else:
            self.current = tight_coefficients(self.scenario, eta, network=network,
                                              independent=False)
        self.m0 = 0
        self.eps0 = info.bounds.e_s
        self.c0 = info.bounds.hbar_c + info.r_jump

    def reconfigure(self, network: Network, m: int, now: Bounds) -> None:
        """Switch to a survivor ``network`` within the task at local step ``m``: the chain
        restarts from the bounds in force (independent errors, ``eps0 = sqrt(N') hbar_e``)."""
        self.current = tight_coefficients(self.scenario, self.eta, network=network,
                                          independent=True)
        self.m0 = m
        self.eps0 = math.sqrt(network.size) * now.hbar_e
        self.c0 = now.hbar_c

    def at(self, m: int) -> Bounds:
        """Bounds at local step ``m`` of the current task."""
        return self.current.bounds(m - self.m0, self.eps0, self.c0)


#: Why the ``paper`` mode cannot go on after a crash (the mission stops with this reason).
NO_RECONFIGURATION = ('crash reconfiguration is implemented for the tight and oracle bound '
                      'modes only')


# ------------------------------------------------------------------------------------------
# paper: SPEC 5.1 (Algorithm 3, Theorem 1 parameters)


@dataclass(frozen=True)
class PaperTaskParameters:
    """Theorem 1's quantities for one task (see eq. (he) and (L_bound) of the paper)."""

    lam_min_P: float
    lam_max_P: float
    varpi: float
    rho: float
    tau: float
    gamma: float
    q_bar: float
    q_eta: float
    q_hat: float
    f: float
    lambda_c: float
    d: float
    e: float
    required_L: int
    configured_L: int
    D_norm: float
    b_tilde: float
    condition_rhs: float
    condition_holds: bool

    @property
    def L_sufficient(self) -> bool:
        """Whether the configured ``L`` meets Theorem 1's ``L >= max(d, e)``."""
        return self.configured_L >= max(self.d, self.e)


@dataclass(frozen=True)
class PaperControllerParameters:
    """``P_*``, ``lambda`` and ``beta`` of eq. (control parameters)."""

    lam_min: float
    lam_max: float
    lam: float
    beta: float
    BK_norm: float


def paper_controller_parameters(scenario: Scenario) -> PaperControllerParameters:
    """``P_*`` solves ``(A+BK)^T P (A+BK) + I = P``; ``lambda = 1 - 1/(2 lambda_max(P_*))``;
    ``beta = ||P_*|| + 2 ||P_* (A+BK)||^2``."""
    F = scenario.A + scenario.B @ scenario.K
    P = design.lyapunov_identity(F)
    ev = np.linalg.eigvalsh(P)
    return PaperControllerParameters(
        lam_min=float(ev[0]), lam_max=float(ev[-1]), lam=1.0 - 1.0 / (2.0 * ev[-1]),
        beta=norm2(P) + 2.0 * norm2(P @ F) ** 2, BK_norm=norm2(scenario.B @ scenario.K))


def paper_task_parameters(scenario: Scenario, eta: int,
                          ctrl: PaperControllerParameters | None = None
                          ) -> PaperTaskParameters:
    """Theorem 1's parameters for task ``eta`` by the recipe after the theorem.

    ``rho = tau`` is taken at the boundary of the first condition of (eq_rho_gamma),
    ``(1 + rho)(1 + tau) = (lambda_max(P) - 2/3) / (lambda_max(P) - 1)``: the recipe asks for
    'sufficiently small' values, every smaller value is admissible too, and this one is the
    least conservative (``q_eta`` grows like ``1/rho`` and ``e_j`` like ``log(1/tau)``). Then
    ``gamma`` is the smallest admissible value of the second condition.
    """
    sc = scenario
    ctrl = ctrl or paper_controller_parameters(sc)
    task = sc.task(eta)
    net = task.network
    N = net.size
    C_stack = np.vstack([sc.sensors[i].C for i in net.members])
    G = design.stack_observer_gain([net.gains[i] for i in net.members])
    P = design.lyapunov_identity(sc.A - G @ C_stack)
    ev = np.linalg.eigvalsh(P)
    lmin, lmax = float(ev[0]), float(ev[-1])
    ratio = (lmax - 2.0 / 3.0) / (lmax - 1.0) if lmax > 1.0 else math.inf
    rho = tau = math.sqrt(ratio) - 1.0 if math.isfinite(ratio) else 1.0
    Gs = [net.gains[i] for i in net.members]
    GCs = [net.gains[i] @ sc.sensors[i].C for i in net.members]
    f = math.sqrt(N) * (ctrl.BK_norm + norm2(np.sum(GCs, axis=0) / N))
    gamma = max(math.sqrt(2.0), f * math.sqrt(3.0 * (1 + rho) * (1 + 1 / tau) * lmax))
    q_hat = max(norm2(m) for m in GCs)
    lam_c = net.lambda_c
    q_bar = ((sc.q_w + sc.q_v * sum(norm2(g) for g in Gs) / N) ** 2
             + sc.q_v ** 2 * gamma ** 2 * lam_c ** (2 * net.L) * max(norm2(g) for g in Gs) ** 2)
    q_eta = (1.0 + 1.0 / rho) * lmax * N * q_bar
    varpi = 1.0 - 1.0 / (3.0 * lmax)
    AK = norm2(sc.A + sc.B @ sc.K)
    if 0.0 < lam_c < 1.0:
        lg = math.log(1.0 / lam_c)
        d = math.log(gamma * q_hat * math.sqrt(3 * (1 + rho) * (1 + tau))) / lg
        e = math.log((AK + q_hat) * math.sqrt(3 * (1 + rho) * (1 + 1 / tau))) / lg
    else:
        d = e = 0.0 if lam_c == 0.0 else math.inf
    req = max(d, e)
    required_L = max(0, math.ceil(req)) if math.isfinite(req) else -1
    Dn = norm2(task.D)
    b_tilde = 3.0 * q_eta * lmax / lmin
    rhs = (math.sqrt(2 * ctrl.beta * ctrl.lam_max) * (ctrl.BK_norm * math.sqrt(b_tilde) + sc.q_w)
           / (math.sqrt(ctrl.lam_min) * Dn))
    return PaperTaskParameters(
        lam_min_P=lmin, lam_max_P=lmax, varpi=varpi, rho=rho, tau=tau, gamma=gamma,
        q_bar=q_bar, q_eta=q_eta, q_hat=q_hat, f=f, lambda_c=lam_c, d=d, e=e,
        required_L=required_L, configured_L=net.L, D_norm=Dn, b_tilde=b_tilde,
        condition_rhs=rhs, condition_holds=task.radius > rhs)


class PaperBounds:
    """Bound tracker of the ``paper`` mode (Algorithm 3, with the squared ``b_hat`` terms).

    The recursion of ``b_hat`` needs the ``hbar_e`` history of the task, so :meth:`at` fills
    the task's sequence up to ``m`` on demand (any order of calls works).
    """

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.ctrl = paper_controller_parameters(scenario)
        self.params = [paper_task_parameters(scenario, k + 1, self.ctrl)
                       for k in range(len(scenario.tasks))]
        self.eta = 1
        self._first = True
        self._he0 = scenario.q_x
        self._hc0 = scenario.q_r          # hbar_c(t_{eta-1}) + r_hat
        self._hc_switch = scenario.q_r
        self._he: list[float] = []
        self._hc: list[float] = []
        self._acc = 0.0

    def start_task(self, eta: int, info: SwitchInfo, network: Network | None = None) -> None:
        """Restart for task ``eta`` with ``hbar_e(t_{eta-1})``, ``hbar_c(t_{eta-1})``, r_hat."""
        if network is not None and network is not self.scenario.task(eta).network:
            raise ReconfigurationError(NO_RECONFIGURATION)
        self.eta = eta
        self._first = False
        self._he0 = info.bounds.hbar_e
        self._hc_switch = info.bounds.hbar_c
        self._hc0 = info.bounds.hbar_c + info.r_jump
        self._he = []
        self._hc = []
        self._acc = 0.0

    def reconfigure(self, network: Network, m: int, now: Bounds) -> None:
        """Not available in this mode (Theorem 1 has no survivor-network version here)."""
        raise ReconfigurationError(NO_RECONFIGURATION)

    def _extend(self, m: int) -> None:
        pp = self.params[self.eta - 1]
        ct = self.ctrl
        N = self.scenario.task(self.eta).network.size
        q_w = self.scenario.q_w
        a_coef = (1 + 4 * pp.gamma ** 2) * N * pp.lam_max_P / pp.lam_min_P
        while len(self._he) <= m:
            k = len(self._he)
            if k == 0:
                he, hc = self._he0, self._hc_switch
            else:
                # b_hat(m) = beta/lmin* sum_{l<m} lambda^l (||BK|| hbar_e(t-1-l) + q_w)^2
                self._acc = (ct.BK_norm * self._he[-1] + q_w) ** 2 + ct.lam * self._acc
                j = k - 1 if self._first else k      # task 1 uses a(t-1), b(t-1)
                a_val = a_coef * pp.varpi ** j
                b_val = pp.q_eta * (1 - pp.varpi ** j) / (1 - pp.varpi) / pp.lam_min_P
                he = math.sqrt(a_val * self._he0 ** 2 + b_val)
                a_hat = ct.lam_max / ct.lam_min * ct.lam ** k
                b_hat = ct.beta / ct.lam_min * self._acc
                hc = math.sqrt(a_hat * self._hc0 ** 2 + b_hat)
            self._he.append(he)
            self._hc.append(hc)

    def at(self, m: int) -> Bounds:
        """Bounds at local step ``m`` of the current task (Corollary 2 projections)."""
        self._extend(m)
        he, hc = self._he[m], self._hc[m]
        Dn = self.params[self.eta - 1].D_norm
        return Bounds(hbar_e=he, hbar_c=hc, h_e=Dn * he, h_c=Dn * hc, e_s=he)


def make_tracker(scenario: Scenario, mode: str) -> TightBounds | PaperBounds:
    """The bound tracker of ``mode`` (``oracle`` reports the ``tight`` bounds for checking)."""
    if mode == 'paper':
        return PaperBounds(scenario)
    return TightBounds(scenario)


# ------------------------------------------------------------------------------------------
# Theorem 2: running-time bounds, chained over tasks with worst-case initial bounds


@dataclass(frozen=True)
class RunningTimeBound:
    """``delta_t`` of Theorem 2 for one task (``None``: infeasible within the horizon)."""

    task: int
    delta_t: int | None
    earliest: int


def running_time_bounds(scenario: Scenario, mode: str) -> list[RunningTimeBound]:
    """Theorem 2's running-time bound per task, chained with worst-case initial bounds.

    For task ``eta`` with local steps ``m = 0, 1, ...`` let
    ``phi(m) = h_c(m) + ||D r(m+1) - c||``; ``delta_t`` is the least ``Dt >= dwell`` with
    ``max_{m in [Dt - dwell, Dt)} phi(m) <= R``. The trigger then fires at a local step
    ``<= Dt - 1`` (so ``t_eta - t_{eta-1} <= Dt - 1``) because ``f <= h_c + g_c``. The next
    task starts from the worst bounds over every local step the switch may happen at
    (``dwell - 1 .. Dt - 1``); the bounds are monotone in their initial values, so the
    worst case is the maximum of each. ``oracle`` has no certified bound: it is reported as
    ``tight``.
    """
    sc = scenario
    tracker = make_tracker(sc, mode)
    out: list[RunningTimeBound] = []
    H = sc.horizon
    feasible = True
    for eta in range(1, len(sc.tasks) + 1):
        task = sc.task(eta)
        if not feasible:
            out.append(RunningTimeBound(eta, None, task.dwell - 1))
            continue
        ref = task.reference
        phis = []
        found: int | None = None
        run = 0
        for m in range(H):
            bd = tracker.at(m)
            r, _ = ref.at(m)
            phi = bd.h_c + float(np.linalg.norm(task.D @ r - task.center))
            phis.append(phi)
            run = run + 1 if phi <= task.radius else 0
            if run >= task.dwell:
                found = m + 1
                break
        out.append(RunningTimeBound(eta, found, task.dwell - 1))
        if found is None:
            feasible = False
            continue
        if eta < len(sc.tasks):
            nxt = sc.task(eta + 1).reference.r[0]
            worst_e = worst_es = worst_c = worst_jump = 0.0
            for m in range(task.dwell - 1, found):
                bd = tracker.at(m)
                r, _ = ref.at(m)
                worst_e = max(worst_e, bd.hbar_e)
                worst_es = max(worst_es, bd.e_s)
                worst_c = max(worst_c, bd.hbar_c)
                worst_jump = max(worst_jump, float(np.linalg.norm(nxt - r)))
            worst = Bounds(hbar_e=worst_e, hbar_c=worst_c, h_e=0.0, h_c=0.0, e_s=worst_es)
            tracker.start_task(eta + 1, SwitchInfo(worst, worst_jump))
    return out
