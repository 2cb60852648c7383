"""Bounds for the event trigger (SPEC section 5) and the running-time bound (Theorem 2).

Three modes, all computable by the robot alone:

``tight``  (default) exact transition-matrix bounds of the error system (SPEC 5.2), and under
           message loss the same for the realised receipt pattern (SPEC 5.6: batched over
           Monte Carlo runs, :class:`RealisedRecursion`; for the robot's single run,
           :class:`RealisedRun`, used by :class:`TightBounds` from a task's first loss on);
``paper``  Algorithm 3 with Theorem 1's parameters (SPEC 5.1), astronomically conservative;
``oracle`` the true distance to the target, *simulation only* (SPEC 5.3).

Index conventions: ``m = t - t_{eta-1}`` is the local step of task ``eta`` (0 on its first
step); tasks are 1-based; members of a network are in ascending id order.
"""

from __future__ import annotations

from collections.abc import Generator, Sequence
from dataclasses import dataclass, field
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dsn_core import design
from dsn_core.design import norm2
from dsn_core.errors import DsnCoreError, ReconfigurationError
from dsn_core.scenario import Network, Scenario

Array = NDArray[np.float64]
BOUND_MODES = ('tight', 'paper', 'oracle')

#: Truncate the exact power sequence once ``||Psi^m||_2`` is below this (a rigorous tail
#: bound covers the rest).
TAIL_THRESHOLD = 1e-16
#: ``||Psi^m||`` beyond which the tight coefficients stop (+inf from there: no certificate).
BLOWUP = 1e100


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
# tight: SPEC 5.2 (lossless, precomputed) and SPEC 5.6 (the realised receipt pattern)


@dataclass(frozen=True)
class ErrorSystem:
    """The error system ``z(m+1) = Psi(W_L) z(m) + J_v(W_L) V(m) + J_w w(m)`` of a task.

    ``z = [e_{i_1}; ...; e_{i_N}; c]`` with ``e_i = x_hat_i - x`` (members ascending) and
    ``c = x - r``; ``V = [v_{i_1}; ...; v_{i_N}]``. ``W_L`` is the step's consensus product: the
    lossless ``(I - alpha L)^L`` (SPEC 5.2) or a realised ``W(t, L) ... W(t, 1)`` (SPEC 5.6).
    Any row-stochastic ``W_L`` keeps the form: ``W_L 1 = 1``, so ``J_w = [-1_N (x) I_n; I_n]``.

    Attributes
    ----------
    n, N, s
        State size, members, position of the reporting sensor among the members.
    inner : (N n, N n) array
        ``blkdiag_i(A - G_i C_i + BK) - 1_N (x) [0 .. BK (column block s) .. 0]``.
    G_blk : (N n, sum M_i) array
        ``blkdiag_i(G_i)``.
    c_rows : (n, (N+1) n) array
        The c-part rows of ``Psi``: ``BK`` in column block ``s``, ``A + BK`` last.
    v_cols : (N+1,) int array
        Column offsets of each sensor's block of ``J_v``.
    W_L : (N, N) array
        The lossless consensus product.
    J_w, J_E_indep, J_E_same, J_c
        ``[-1_N (x) I_n; I_n]``, the E columns (independent initial errors), ``[1_N (x) I_n;
        0]`` (after a hand-over) and ``[0; I_n]``.
    """

    n: int
    N: int
    s: int
    inner: Array
    G_blk: Array
    c_rows: Array
    v_cols: NDArray[np.int64]
    W_L: Array
    J_w: Array
    J_E_indep: Array
    J_E_same: Array
    J_c: Array

    @property
    def dim(self) -> int:
        """``(N + 1) n``."""
        return (self.N + 1) * self.n

    def _kron_apply(self, W: Array, X: Array) -> Array:
        """``(W (x) I_n) X`` for ``W`` (..., N, N) and ``X`` (N n, c): (..., N n, c)."""
        N, n = self.N, self.n
        c = X.shape[-1]
        return (W @ X.reshape(N, n * c)).reshape(*W.shape[:-2], N * n, c)

    def _e_rows(self, W_L: Array | None, X: Array) -> Array:
        """``(W (x) I_n) X`` for ``W_L`` (..., N, N); ``None``: the lossless ``W_L``.

        Always as ``W @ X`` reshaped (``N^2 n c`` operations, not the ``(N n)^2 c`` of
        ``np.kron(W_L, I_n) @ X``, which the lossless case used to be). The two agree bit for
        bit on the seed and mixed scenarios (each entry is the same sum in the same order, the
        Kronecker zeros adding nothing), so SPEC 5.2's coefficients kept their bits there;
        from ``N n`` in the hundreds BLAS splits the longer sum, and the last bits may differ.
        """
        return self._kron_apply(self.W_L if W_L is None else W_L, X)

    def psi(self, W_L: Array | None = None) -> Array:
        """``Psi`` for the consensus product(s) ``W_L`` (..., N, N) (default: lossless)."""
        e = self._e_rows(W_L, self.inner)
        Nn = self.N * self.n
        out = np.zeros((*e.shape[:-2], self.dim, self.dim))
        out[..., :Nn, :Nn] = e
        out[..., Nn:, :] = self.c_rows
        return out

    def j_v(self, W_L: Array | None = None) -> Array:
        """``J_v = [(W_L (x) I_n) G_blk; 0]`` (..., (N+1) n, sum M_i)."""
        e = self._e_rows(W_L, self.G_blk)
        out = np.zeros((*e.shape[:-2], self.dim, self.G_blk.shape[1]))
        out[..., :self.N * self.n, :] = e
        return out

    @property
    def J_w_lossless(self) -> Array:
        """``J_w`` as SPEC 5.2's coefficients compute it: ``[-(W_L (x) I_n)(1_N (x) I_n); I_n]``
        (equal to :attr:`J_w` up to rounding)."""
        out = self.J_w.copy()
        ones = np.asarray(np.kron(np.ones((self.N, 1)), np.eye(self.n)), dtype=np.float64)
        out[:self.N * self.n] = -self._e_rows(None, ones)
        return out


def error_system(scenario: Scenario, eta: int, network: Network | None = None) -> ErrorSystem:
    """The :class:`ErrorSystem` of task ``eta`` (over ``network``: a survivor re-design)."""
    sc = scenario
    net = sc.task(eta).network if network is None else network
    n, N = sc.n, net.size
    A, B, K = sc.A, sc.B, sc.K
    BK = B @ K
    W = design.consensus_matrix(net.laplacian, net.alpha, net.L) if N > 1 else np.eye(1)
    s = net.index(net.reporting)
    inner = np.zeros((N * n, N * n))
    for k, i in enumerate(net.members):
        Ci = sc.sensors[i].C
        inner[k * n:(k + 1) * n, k * n:(k + 1) * n] = A - net.gains[i] @ Ci + BK
        inner[k * n:(k + 1) * n, s * n:(s + 1) * n] -= BK
    dim = (N + 1) * n
    c_rows = np.zeros((n, dim))
    c_rows[:, s * n:(s + 1) * n] = BK
    c_rows[:, N * n:] = A + BK
    Ms = [sc.sensors[i].C.shape[0] for i in net.members]
    cols = np.concatenate([[0], np.cumsum(Ms)]).astype(np.int64)
    G_blk = np.zeros((N * n, int(cols[-1])))
    for k, i in enumerate(net.members):
        G_blk[k * n:(k + 1) * n, cols[k]:cols[k + 1]] = net.gains[i]
    J_w = np.zeros((dim, n))
    J_w[:N * n] = -np.kron(np.ones((N, 1)), np.eye(n))
    J_w[N * n:] = np.eye(n)
    J_E_indep = np.zeros((dim, N * n))
    J_E_indep[:N * n] = np.eye(N * n)
    J_E_same = np.zeros((dim, n))
    J_E_same[:N * n] = np.kron(np.ones((N, 1)), np.eye(n))
    J_c = np.zeros((dim, n))
    J_c[N * n:] = np.eye(n)
    return ErrorSystem(n=n, N=N, s=s, inner=inner, G_blk=G_blk, c_rows=c_rows, v_cols=cols,
                       W_L=W, J_w=J_w, J_E_indep=J_E_indep, J_E_same=J_E_same, J_c=J_c)


@dataclass(frozen=True)
class Selector:
    """Rows of ``z`` whose norm a bound is for: ``D @ z[rows]`` (``D`` ``None``: identity)."""

    name: str
    rows: slice
    D: Array | None = None


def selectors(system: ErrorSystem, D: Array) -> list[Selector]:
    """``e0 .. e{N-1}`` (members ascending), ``De_s``, ``c``, ``Dc`` and ``z`` (all rows).

    ``e_s`` is the reporting member's ``e``; ``z`` is the whole state (``Z`` of SPEC 5.6).
    """
    n, N, s = system.n, system.N, system.s
    out = [Selector(f'e{k}', slice(k * n, (k + 1) * n)) for k in range(N)]
    out.append(Selector('De_s', slice(s * n, (s + 1) * n), D))
    out.append(Selector('c', slice(N * n, (N + 1) * n)))
    out.append(Selector('Dc', slice(N * n, (N + 1) * n), D))
    out.append(Selector('z', slice(0, (N + 1) * n)))
    return out


def _apply(sel: Selector, X: Array) -> Array:
    """``S X`` for ``X`` laid out (rows, ...): (selected rows, ...)."""
    Xs = X[sel.rows]
    return Xs if sel.D is None else np.tensordot(sel.D, Xs, axes=(1, 0))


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
    #: ``delta >= ||Psi^(K0 - 1)||_2`` of a converged sequence (``K0 = exact_steps``), NaN
    #: otherwise: for ``m = Q (K0 - 1) + r >= K0`` the tail entries times ``delta^(Q - 1)`` still
    #: bound ``||S Psi^m J||`` (:meth:`initial_part`).
    tail_decay: float = math.nan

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

    def initial_part(self, m: int, eps0: float, c0: float) -> list[float]:
        """The part of the initial bounds alone (no noise sums) at local step ``m``, as
        ``[hbar_e, hbar_c, h_e, h_c, e_s]``; past the exact powers of a converged sequence the
        tail decays as ``||Psi^m|| <= ||Psi^(K0-1)||^Q max_(r < K0-1) ||Psi^r||``, so a large
        initial bound (a reconfiguration's kick, :class:`_Kick`) dies out instead of staying at
        the tail entry's constant bound."""
        k = min(m, self.length - 1)
        scale = 1.0
        if m > self.exact_steps - 1 and self.converged:
            scale = self.tail_decay ** (m // (self.exact_steps - 1) - 1)
        a, b = self.a, self.b
        e = a['e'][:, k] * eps0 + b['e'][:, k] * c0
        return [float(np.max(e)) * scale] + [
            float(a[name][k] * eps0 + b[name][k] * c0) * scale
            for name in ('c', 'De_s', 'Dc', 'e_s')]


def _batched_norm(X: Array) -> Array:
    """Induced 2-norms of a stack of matrices (K, r, c)."""
    if X.shape[-1] == 1 or X.shape[-2] == 1:
        return np.sqrt(np.sum(X * X, axis=(-2, -1)))
    return np.linalg.norm(X, 2, axis=(-2, -1))


#: Powers of ``Psi`` that :func:`tight_coefficients` holds at once (its memory: this many
#: ``(dim, dim)`` arrays and their selector products, whatever the number of steps).
POWER_CHUNK = 32
#: Relative widening of the cheap bracket on ``||Psi^m||_2`` (:func:`_norm_bracket`): far
#: above the rounding of the bracket's own sums and of the SVD it stands in for.
_BRACKET_MARGIN = 1e-8


def _norm_bracket(P: Array) -> tuple[float, float]:
    """Cheap rigorous bounds ``lo <= ||P||_2 <= hi`` of a finite square matrix, ``O(dim^2)``.

    ``hi`` is the Frobenius norm; ``lo = ||P^T u||`` for the largest column ``u`` scaled to
    unit length (one step of the power iteration, at least the largest column norm). Both are
    widened by :data:`_BRACKET_MARGIN`, so that they also bracket the SVD's rounded
    ``||P||_2``. A sum of squares that overflows makes ``hi`` (or ``lo``) ``inf`` only where
    ``||P||_2 > 1e154``; an overflowing column gives ``lo = 0`` (no information).
    """
    sq = P * P
    col = np.sum(sq, axis=0)
    hi = math.sqrt(float(np.sum(col))) * (1.0 + _BRACKET_MARGIN)
    j = int(np.argmax(col))
    nu = math.sqrt(float(col[j]))
    # u = the unit largest column (so that P^T u overflows only where ||P|| does).
    lo = float(np.linalg.norm(P.T @ (P[:, j] / nu))) if 0.0 < nu < math.inf else 0.0
    return lo * (1.0 - _BRACKET_MARGIN), hi


def _power_verdict(P: Array) -> str:
    """What the power sequence does with ``P = Psi^m``: ``'diverged'`` (``||P||_2`` above
    :data:`BLOWUP` or not finite: not kept), ``'converged'`` (kept, at most
    :data:`TAIL_THRESHOLD`: the last power) or ``'keep'``.

    The same verdict as testing the SVD's ``||P||_2``, which is computed only when the cheap
    bracket of :func:`_norm_bracket` straddles a threshold (a few steps of a sequence).
    """
    if not np.isfinite(P).all():
        return 'diverged'
    lo, hi = _norm_bracket(P)
    if hi <= TAIL_THRESHOLD:
        return 'converged'
    if lo > BLOWUP:
        return 'diverged'
    if not (lo > TAIL_THRESHOLD and hi <= BLOWUP):
        nP = norm2(P)
        if not nP <= BLOWUP:
            return 'diverged'
        if nP <= TAIL_THRESHOLD:
            return 'converged'
    return 'keep'


def _power_chunks(Psi: Array, cap: int) -> Generator[Array, None, tuple[bool, bool]]:
    """``Psi^m`` for ``m = 0, 1, ...`` in stacks of up to :data:`POWER_CHUNK` (k, dim, dim):
    at most ``cap`` powers, up to and including the first below :data:`TAIL_THRESHOLD`, never
    one above :data:`BLOWUP` (:func:`_power_verdict`). Returns (``StopIteration.value``)
    ``(converged, diverged)``. Each power is ``Psi @`` the previous one, so the sequence and
    its SVD norms (:func:`_power_norms`) can be recomputed bit for bit."""
    dim = Psi.shape[0]
    buf = np.empty((POWER_CHUNK, dim, dim))
    buf[0] = np.eye(dim)
    used = 1                                    # powers in buf
    P = buf[0]
    count = 1
    converged = diverged = False
    while count < cap:
        if used == POWER_CHUNK:
            yield buf
            buf = np.empty((POWER_CHUNK, dim, dim))
            used = 0
        np.matmul(Psi, P, out=buf[used])
        P = buf[used]
        verdict = _power_verdict(P)
        if verdict == 'diverged':
            diverged = True
            break
        used += 1
        count += 1
        if verdict == 'converged':
            converged = True
            break
    if used:
        yield buf[:used]
    return converged, diverged


def _power_norms(Psi: Array, count: int) -> list[float]:
    """``||Psi^m||_2`` (SVD) for ``m = 0 .. count - 1``, the powers formed as in
    :func:`_power_chunks` (``||Psi^0|| = 1``); :data:`POWER_CHUNK` powers in memory.

    The norms of a stack of powers are one :func:`numpy.linalg.norm` call: the SVD gufunc
    runs LAPACK on each matrix of the stack as on that matrix alone (the same copy, the same
    workspace for the same shape), so each norm is :func:`~dsn_core.design.norm2`'s.
    """
    dim = Psi.shape[0]
    buf = np.empty((POWER_CHUNK, dim, dim))
    P = np.eye(dim)
    out = [1.0]
    while len(out) < count:
        k = min(POWER_CHUNK, count - len(out))
        for q in range(k):
            np.matmul(Psi, P, out=buf[q])
            P = buf[q]
        out.extend(np.linalg.norm(buf[:k], 2, axis=(-2, -1)).tolist())
        P = P.copy()                            # buf is refilled next
    return out


def _selector_terms(sysm: ErrorSystem, sel: dict[str, Selector], Pw: Array, *, J_w: Array,
                    J_v: Array, independent: bool, q_w: float,
                    q_v: float) -> dict[str, tuple[Array, ...]]:
    """``(||S Psi^m J_E||, ||S Psi^m J_c||, increment)`` over a stack of powers ``Pw``
    (k, dim, dim) for every selector ``S`` of ``sel`` (``J_w``, ``J_v`` as
    :func:`tight_coefficients` has them): the increment of SPEC 5.2's noise sum
    ``||S Psi^m J_w|| q_w + min(sqrt(N) ||S Psi^m J_v||, sum_i ||S Psi^m J_{v,i}||) q_v``.

    The selectors without ``D`` (``e_k``, ``c``) are the ``n``-row blocks of ``Psi^m``, taken
    together as a view (k, N + 1, n, dim); ``J_E`` (independent errors) and ``J_c`` select
    columns, so those products are slices (exactly the product with a one-1-per-column
    matrix). Their other products are one ``Psi^m @ J`` per power (BLAS computes each row
    block of it as the ``(n, dim) @ (dim, c)`` product alone would on the scenarios checked,
    see the commit that introduced it); the ``D`` selectors' products are one per power and
    selector, batched, and every norm is one LAPACK call per matrix.
    """
    n, N = sysm.n, sysm.N
    Nn = N * n
    k = Pw.shape[0]
    cols = sysm.v_cols
    sqN = math.sqrt(N)

    def rows(J: Array) -> Array:
        return (Pw @ J).reshape(k, N + 1, n, J.shape[1])

    blocks = [np.ascontiguousarray(J_v[:, cols[i]:cols[i + 1]]) for i in range(N)]

    def block_rows() -> Array:
        # Power by power (a power stays in cache for its N matrix-vector products).
        out = np.empty((k, sysm.dim, int(cols[-1])))
        for p in range(k):
            for i, v in enumerate(blocks):
                np.matmul(Pw[p], v, out=out[p, :, cols[i]:cols[i + 1]])
        return out.reshape(k, N + 1, n, -1)

    groups: list[tuple[list[str], Array, Any, Any]] = [
        ([f'e{i}' for i in range(N)] + ['c'], Pw.reshape(k, N + 1, n, sysm.dim), rows,
         block_rows)]
    for name, s in sel.items():
        if s.D is not None:
            S = _apply(s, np.eye(sysm.dim))
            X = np.einsum('rd,kde->kre', S, Pw)[:, None]
            groups.append(([name], X, X.__matmul__,
                           lambda X=X: np.concatenate([X @ v for v in blocks], axis=-1)))
    out: dict[str, tuple[Array, ...]] = {}
    for names, X, times, per_block in groups:   # X: (k, selectors, rows, dim)
        aa = _batched_norm(X[..., :Nn] if independent else times(sysm.J_E_same))
        bb = _batched_norm(X[..., Nn:])
        nw = _batched_norm(times(J_w)) * q_w
        nv_all = sqN * _batched_norm(times(J_v))
        Y = per_block()                         # (k, selectors, rows, sum M_i)
        nv_sum = np.zeros(nv_all.shape)
        for i in range(N):
            nv_sum += _batched_norm(Y[..., cols[i]:cols[i + 1]])
        inc = nw + np.minimum(nv_all, nv_sum) * q_v
        for j, name in enumerate(names):
            out[name] = (aa[:, j], bb[:, j], inc[:, j])
    return out


@np.errstate(over='ignore', invalid='ignore')  # overflow: +inf, no certificate (below)
def tight_coefficients(scenario: Scenario, eta: int, *, max_steps: int | None = None,
                       network: Network | None = None,
                       independent: bool | None = None,
                       stop_above: float | None = None) -> TightCoefficients:
    """Compute the coefficient sequences of task ``eta`` (offline, once per task).

    For task 1 the initial errors are independent (``J_E`` = E columns, ``eps0 = sqrt(N) q_x``);
    for a later task all members start from the handed-over estimate
    (``J_E = [1_N (x) I_n; 0]``, ``eps0`` = the previous task's bound on ``||e_s||``).
    ``network`` replaces the task's network (a re-designed survivor network, see
    :mod:`dsn_core.faults`); ``independent`` overrides the choice of ``J_E`` (a reconfiguration
    within a task starts from independent errors: every survivor keeps its own estimate).

    The powers ``Psi^m`` (``m = 0 .. K0 - 1``, until ``||Psi^m||_2 <= TAIL_THRESHOLD``, above
    ``BLOWUP`` or the horizon) are streamed :data:`POWER_CHUNK` at a time
    (:func:`_power_chunks`), never stored together; when they converge, the tail needs their
    SVD norms, recomputed in a second pass (:func:`_power_norms`). Cost: ``K0`` products of
    ``(dim, dim)`` matrices (twice if converged) and, per power, ``N + 3`` selectors' products
    with ``J_w``, ``J_v`` and its ``N`` blocks.

    ``stop_above`` (``certify``: the task's radius): for an unstable ``Psi`` only, stop the
    powers at the end of the first stack after which the noise sums ``g`` of both ``h_e`` and
    ``h_c`` exceed it; every later entry is no certificate (``inf``), as after ``BLOWUP``.
    Nothing that decides is lost: ``g`` is a sum of non-negative terms, so from there on
    ``h_e, h_c >= g > stop_above`` for every ``eps0, c0 >= 0``, and neither the trigger's
    ``f = min(h_e + g_e, h_c + g_c)`` nor Theorem 2's ``phi = h_c + ||D r - c||`` can come
    down to a radius ``<= stop_above``; the steady bounds of an unstable ``Psi`` are ``inf``
    anyway. The controller does not stop early: its bounds also seed a reconfiguration.
    """
    sc = scenario
    sysm = error_system(sc, eta, network)
    Psi = sysm.psi()
    indep = (eta == 1) if independent is None else independent
    J_E = sysm.J_E_indep if indep else sysm.J_E_same
    J_c, J_w, J_v = sysm.J_c, sysm.J_w_lossless, sysm.j_v()
    N = sysm.N
    sel = {s.name: s for s in selectors(sysm, sc.task(eta).D) if s.name != 'z'}
    cap = (sc.horizon if max_steps is None else max_steps) + 1
    parts: dict[str, list[tuple[Array, ...]]] = {name: [] for name in sel}
    rho = design.spectral_radius(Psi)
    limit = stop_above if stop_above is not None and not rho < 1.0 else None
    cut = False
    chunks = _power_chunks(Psi, cap)
    while True:
        try:
            Pw = next(chunks)
        except StopIteration as stop:
            converged, diverged = stop.value
            break
        terms = _selector_terms(sysm, sel, Pw, J_w=J_w, J_v=J_v, independent=indep,
                                q_w=sc.q_w, q_v=sc.q_v)
        for name, t in terms.items():
            parts[name].append(t)
        if limit is not None and all(
                _noise_sums(np.concatenate([t[2] for t in parts[name]]))[-1] > limit
                for name in ('De_s', 'Dc')):
            converged = diverged = False
            cut = True
            break
    K0 = sum(t[0].shape[0] for t in parts['c'])
    if converged:
        pnorms = _power_norms(Psi, K0)
        # Rigorous tail for every m >= K0: ||Psi^m|| <= Mx * delta (see module notes).
        delta = pnorms[-1]
        Mx = max(pnorms[:-1])
        sum_head = float(np.sum(pnorms[:-1]))
        tail_pow = Mx * delta
        tail_sum = delta / (1.0 - delta) * sum_head
    a: dict[str, Array] = {}
    b: dict[str, Array] = {}
    g: dict[str, Array] = {}
    sqN = math.sqrt(N)
    if converged:                               # the same for every selector
        n_E, n_c, n_w, n_v = (norm2(J) for J in (J_E, J_c, J_w, J_v))
    for name, s in sel.items():
        aa, bb, inc = (np.concatenate([t[i] for t in parts[name]]) for i in range(3))
        gg = _noise_sums(inc)
        if converged:
            nS = norm2(_apply(s, np.eye(sysm.dim)))
            aa = np.append(aa, nS * tail_pow * n_E)
            bb = np.append(bb, nS * tail_pow * n_c)
            tail_inc = nS * (n_w * sc.q_w + sqN * n_v * sc.q_v)
            gg = np.append(gg, gg[-1] + inc[-1] + tail_inc * tail_sum)
        if diverged or cut:
            # An error system this unstable has no certificate from here on (or none that
            # could decide, ``stop_above``): the entry after the last power is +inf (every
            # later m reads it; set below).
            aa, bb, gg = np.append(aa, 0.0), np.append(bb, 0.0), np.append(gg, 0.0)
        # No certificate where a coefficient overflowed (+inf or NaN) or the powers diverged:
        # the entry is 0 eps0 + 0 c0 + inf, so the bound is +inf for every eps0, c0 (an inf
        # coefficient times a zero initial bound would be NaN).
        bad = ~(np.isfinite(aa) & np.isfinite(bb) & np.isfinite(gg))
        if diverged or cut:
            bad[-1] = True
        if bad.any():
            aa, bb = np.where(bad, 0.0, aa), np.where(bad, 0.0, bb)
            gg = np.where(bad, math.inf, gg)
        a[name], b[name], g[name] = aa, bb, gg
    for dct in (a, b, g):
        dct['e_s'] = dct[f'e{sysm.s}'].copy()
        dct['e'] = np.vstack([dct.pop(f'e{k}') for k in range(N)])
    return TightCoefficients(a=a, b=b, g=g, exact_steps=K0, converged=converged,
                             spectral_radius=rho, tail_decay=delta if converged else math.nan)


def _noise_sums(inc: Array) -> Array:
    """SPEC 5.2's noise sums ``g(m) = sum_{j < m} inc_j`` for every ``m`` of the increments
    ``inc`` (:func:`_selector_terms`): the entries of :func:`tight_coefficients`, and what its
    ``stop_above`` is decided on."""
    return np.concatenate([[0.0], np.cumsum(inc)[:-1]])


# --- SPEC 5.6: the realised receipt pattern ------------------------------------------------

#: Default window ``K`` of the realised-pattern recursion (steps; SPEC 5.6).
DEFAULT_WINDOW = 100
#: Gram squarings of :func:`psd_lambda_max_bound` (over-estimate at most ``r^(1/2^(k+1))``).
GRAM_SQUARINGS = 4
#: Relative margin on every computed norm bound, for the rounding of its own arithmetic.
_ROUND_MARGIN = 1e-12
#: Terms of the noise sum bounded through their Gram matrix (the older ones: Frobenius).
SHARP_TERMS = 20
#: Below this trace a Gram matrix's ``lambda_max`` is bounded by its trace (no normalising).
_TINY_TRACE = 1e-290
#: Gram orders and batch sizes squared entry by entry (others go through ``np.matmul``).
_ELEMENTWISE_MAX = 6
_ELEMENTWISE_MIN_BATCH = 4096


def check_window(window: object) -> int:
    """``window`` as an int ``>= 1``, else :class:`~dsn_core.errors.DsnCoreError`."""
    if isinstance(window, bool) or not isinstance(window, int | np.integer) or window < 1:
        raise DsnCoreError(f'window must be an integer >= 1 (steps), got {window!r}')
    return int(window)


def _square(H: Array, *, batch: int | None = None) -> Array:
    """``H @ H`` for symmetric ``H`` laid out (c, c, ...) (entries first).

    ``batch`` (default: the batch of ``H``) chooses between the two ways, which round
    differently: a caller that joins several batches into one passes the size of each, so
    that every matrix gets the bits it would get on its own."""
    c = H.shape[0]
    b = H[0, 0].size if batch is None else batch
    if c > _ELEMENTWISE_MAX or b < _ELEMENTWISE_MIN_BATCH:
        Hm = np.moveaxis(H, (0, 1), (-2, -1))
        return np.moveaxis(Hm @ Hm, (-2, -1), (0, 1))
    # Entry (i, j) is sum_k H[i, k] H[k, j] in the order k = 0, 1, ..: all c^2 entries at once
    # (c products and c - 1 sums of whole arrays). H is exactly symmetric (a Gram matrix, or
    # a square of one computed so), so entry (j, i) is the same sum of the same products and
    # the result is exactly symmetric again.
    col = H[:, :, None]
    out = col[:, 0] * H[None, 0]
    for k in range(1, c):
        out += col[:, k] * H[None, k]
    return out


def psd_lambda_max_bound(G: Array, *, squarings: int = GRAM_SQUARINGS,
                         batch: int | None = None) -> Array:
    """A rigorous upper bound on ``lambda_max`` of symmetric PSD matrices ``G`` (c, c, ...).

    ``c = 1``: the entry; ``c = 2``: the closed form ``(a + d)/2 + hypot((a - d)/2, b)``;
    ``c >= 3``: with ``f_0 = ||G||_F``, ``H_0 = G / f_0`` and ``k`` times
    ``H_i = H_{i-1}^2 / f_i``, ``f_i = ||H_{i-1}^2||_F``,

        ``G^(2^k) = f_0^(2^k) prod_i f_i^(2^(k-i)) H_k``, ``||H_k||_2 <= ||H_k||_F = 1``

    so ``lambda_max(G) <= f_0 prod_{i=1..k} f_i^(2^-i)``, which over-estimates by at most
    ``rank^(1/2^(k+1))`` (1.044 for rank 4, ``k = 4``) and is exact for rank one. Every
    result is enlarged by a relative ``1e-12`` for its own rounding; a non-finite input gives
    ``inf`` (or NaN for ``c <= 2``), never a finite number. ``batch``: see :func:`_square`.
    """
    c = G.shape[0]
    if c == 1:
        return np.maximum(G[0, 0], 0.0) * (1.0 + _ROUND_MARGIN)
    if c == 2:
        a, b, d = G[0, 0], G[0, 1], G[1, 1]
        lam = 0.5 * (a + d) + np.hypot(0.5 * (a - d), b)
        return np.maximum(lam, 0.0) * (1.0 + _ROUND_MARGIN)
    f0 = np.sqrt(np.sum(G * G, axis=(0, 1)))
    with np.errstate(divide='ignore', invalid='ignore'):
        H = G * np.where(f0 > 0, 1.0 / f0, 0.0)
        bound = f0.copy()
        for i in range(1, squarings + 1):
            H = _square(H, batch=batch)
            fi = np.sqrt(np.sum(H * H, axis=(0, 1)))
            H = H * np.where(fi > 0, 1.0 / fi, 0.0)
            bound = bound * fi ** (0.5 ** i)
    out = np.where(f0 > 0, bound, 0.0) * (1.0 + _ROUND_MARGIN)
    return np.where(np.isfinite(f0) & np.isfinite(out), out, np.inf)   # overflow, NaN: none


#: Matrices per piece of :func:`_psd_in_pieces` (a piece's arrays stay in the caches).
_PSD_PIECE = 4096


def _psd_in_pieces(G: Array) -> Array:
    """:func:`psd_lambda_max_bound` of ``G`` (c, c, ...), bit for bit, :data:`_PSD_PIECE`
    matrices at a time.

    Every matrix's arithmetic is its own (the squaring way follows the whole batch, passed as
    ``batch``; every reduction runs over the entries with the batch innermost, as in one
    call), so only the memory traffic changes: a whole batch of the noise terms' Gram
    matrices is megabytes, each of the ~50 array operations of a call streamed it through
    memory. No piece has a single matrix (one matrix reduces along other axes).
    """
    c = G.shape[0]
    flat = G.reshape(c, c, -1)
    B = flat.shape[2]
    if B < 2 * _PSD_PIECE:
        return psd_lambda_max_bound(G)
    out = np.empty(B)
    starts = list(range(0, B - _PSD_PIECE - 1, _PSD_PIECE)) + [B]   # last piece: >= 2
    for a, b in zip(starts[:-1], starts[1:], strict=True):
        out[a:b] = psd_lambda_max_bound(flat[:, :, a:b], batch=B)
    return out.reshape(G.shape[2:])


def norm_bound(X: Array) -> Array:
    """Rigorous upper bounds on ``||X||_2`` for matrices laid out (r, c, ...) (entries first).

    The Gram matrix of the shorter side goes through :func:`psd_lambda_max_bound`; a single
    row or column is its Euclidean norm.
    """
    r, c = X.shape[:2]
    if r == 1 or c == 1:
        return np.sqrt(np.sum(X * X, axis=(0, 1)))
    if r <= c:
        G = np.sum(X[:, None] * X[None, :], axis=2)
    else:
        G = np.sum(X[:, :, None] * X[:, None, :], axis=0)
    return np.sqrt(psd_lambda_max_bound(G))


@dataclass(frozen=True)
class BoundsBatch:
    """:class:`Bounds` of ``R`` runs (arrays (R,)), plus ``e`` (R, N) per member, ``z`` (the
    bound on the whole ``||z||``) and the window gain ``||Phi(t, t - K)||`` (NaN while
    ``m <= K``). Non-finite values are ``inf``: no certificate."""

    hbar_e: Array
    hbar_c: Array
    h_e: Array
    h_c: Array
    e_s: Array
    e: Array
    z: Array
    window_gain: Array

    def row(self, r: int) -> Bounds:
        """Run ``r``'s :class:`Bounds`."""
        return Bounds(hbar_e=float(self.hbar_e[r]), hbar_c=float(self.hbar_c[r]),
                      h_e=float(self.h_e[r]), h_c=float(self.h_c[r]), e_s=float(self.e_s[r]))


def _uncertified(x: Array) -> Array:
    """``x`` with every non-finite entry (overflow, NaN) replaced by ``inf``."""
    return np.where(np.isfinite(x), x, np.inf)


class RealisedRecursion:
    """SPEC 5.6 for ``R`` runs of one task, each at its own local step ``m_r``.

    After ``m`` calls of :meth:`push` for a run (the consensus products ``W_L(0) ..
    W_L(m-1)`` of its local steps ``0 .. m-1``), its row of :attr:`bounds` bounds ``z(m)``:
    for ``m <= K``

        ``||S z(m)|| <= ||S Phi(m, 0) J_E|| eps0 + ||S Phi(m, 0) J_c|| c0 + N_S(m, m)``

    and for ``m > K`` ``||S z(m)|| <= ||S Phi(m, m-K)|| Z(m-K) + N_S(m, K)``, with ``Z`` the
    same bound for ``S = I`` and

        ``N_S(m, k) = sum_{j=1..k} ||S Phi(m, m-j+1) J_w|| q_w
                      + min(sqrt(N) ||S Phi(m, m-j+1) J_v(m-j)||,
                            sum_i ||S Phi(m, m-j+1) J_{v,i}(m-j)||) q_v``.

    State (per run): ``Phi(m, 0) [J_E, J_c]`` (while ``m <= K``); the stored products
    ``Phi(m, m-j+1) [J_w, J_v(m-j)]`` for ``j = 1..K`` (a ring, slot ``(m-j) mod K``, all
    left-multiplied by the new ``Psi`` at every push); ``Phi(m, m-K)`` as a two-stack sliding
    window (the back product and the suffix products of the front, rebuilt every ``K`` steps
    from the stored ``W_L``); and ``Z`` of the last ``K + 1`` steps. Cost per push:
    ``O(K)`` small products and ``O(K x selectors)`` norm bounds, batched over the runs
    (:meth:`_noise`). Rows may be added (:meth:`add`, a run entering the task) and dropped
    (:meth:`keep`).

    Parameters
    ----------
    system
        The task's :class:`ErrorSystem`.
    D
        The task's output matrix (``h_e``, ``h_c`` project with it).
    independent
        ``J_E`` = the E columns (task 1, a reconfiguration) or ``[1_N (x) I_n; 0]``.
    eps0, c0 : (R,) arrays
        The initial bounds of each run (``R = 0`` is allowed).
    q_w, q_v
        Noise bounds.
    window
        ``K`` (:func:`check_window`).
    """

    _STATE = ('eps0', 'c0', 'm', '_f_hi', '_head', '_ring', '_front', '_back', '_hist', '_z')

    def __init__(self, system: ErrorSystem, D: Array, *, independent: bool, eps0: Array,
                 c0: Array, q_w: float, q_v: float, window: int = DEFAULT_WINDOW) -> None:
        self.sys = system
        self.K = check_window(window)
        self.q_w, self.q_v = q_w, q_v
        J_E = system.J_E_indep if independent else system.J_E_same
        self._J0 = np.hstack([J_E, system.J_c])
        self._nE = J_E.shape[1]
        self._sel = selectors(system, D)
        self._C = system.n + system.G_blk.shape[1]
        st = self._fresh(0)
        self.eps0: Array = st['eps0']
        self.c0: Array = st['c0']
        self.m: NDArray[np.int64] = st['m'].astype(np.int64)
        self._f_hi: NDArray[np.int64] = st['_f_hi'].astype(np.int64)
        self._head: Array = st['_head']
        self._ring: Array = st['_ring']
        self._front: Array = st['_front']
        self._back: Array = st['_back']
        self._hist: Array = st['_hist']
        self._z: Array = st['_z']
        self.bounds = self._evaluate(np.zeros(0, dtype=bool), None)
        self.add(eps0, c0)

    def _fresh(self, R: int) -> dict[str, NDArray[Any]]:
        """The state of ``R`` runs at ``m = 0``."""
        sy, K = self.sys, self.K
        dim = sy.dim
        return {
            'eps0': np.zeros(R), 'c0': np.zeros(R), 'm': np.zeros(R, dtype=np.int64),
            '_f_hi': np.zeros(R, dtype=np.int64),
            '_head': np.broadcast_to(self._J0, (R, *self._J0.shape)).copy(),
            '_ring': np.zeros((R, dim, K, self._C)),
            '_front': np.zeros((R, K, dim, dim)),
            '_back': np.broadcast_to(np.eye(dim), (R, dim, dim)).copy(),
            '_hist': np.zeros((R, K, sy.N, sy.N)),
            '_z': np.zeros((R, K + 1))}

    @property
    def runs(self) -> int:
        """Number of runs ``R``."""
        return int(self.eps0.shape[0])

    def add(self, eps0: Array, c0: Array) -> None:
        """Append runs at ``m = 0`` with initial bounds ``eps0``, ``c0`` (arrays (R',))."""
        e = np.array(eps0, dtype=float).reshape(-1)
        c = np.array(c0, dtype=float).reshape(-1)
        new = self._fresh(e.shape[0])
        new['eps0'], new['c0'] = e, c
        fresh = np.zeros(self.runs + e.shape[0], dtype=bool)
        fresh[self.runs:] = True
        for name in self._STATE:
            setattr(self, name, np.concatenate([getattr(self, name), new[name]]))
        old = self.bounds
        self.bounds = self._evaluate(fresh, None)
        if old.hbar_e.size:
            self.bounds = _merge(self.bounds, old, ~fresh)

    def keep(self, rows: NDArray[np.bool_] | NDArray[np.int64]) -> None:
        """Keep only the runs ``rows`` (a mask or indices), in that order."""
        for name in self._STATE:
            setattr(self, name, getattr(self, name)[rows])
        b = self.bounds
        self.bounds = BoundsBatch(**{f: getattr(b, f)[rows] for f in b.__dataclass_fields__})

    def push(self, W_L: Array) -> BoundsBatch:
        """Advance every run by one step with its consensus product ``W_L`` (R, N, N);
        returns the bounds at the new local steps (overflow is no certificate: ``inf``)."""
        with np.errstate(over='ignore', invalid='ignore'):
            return self._push(W_L)

    def _push(self, W_L: Array) -> BoundsBatch:
        sy = self.sys
        K, n, R, dim = self.K, sy.n, self.runs, sy.dim
        W = np.asarray(W_L, dtype=float).reshape(R, sy.N, sy.N)
        Psi = sy.psi(W)
        early = self.m < K
        if early.any():
            self._head[early] = Psi[early] @ self._head[early]
        flat = self._ring.reshape(R, dim, K * self._C)
        self._ring = (Psi @ flat).reshape(R, dim, K, self._C)
        rows = np.arange(R)
        slot = self.m % K
        self._ring[rows, :, slot, :n] = sy.J_w
        self._ring[rows, :, slot, n:] = sy.j_v(W)
        self._hist[rows, slot] = W
        self._back = Psi @ self._back
        self.m = self.m + 1
        due = (self.m >= K) & (self.m - K >= self._f_hi)
        if due.any():
            self._transfer(np.nonzero(due)[0])
        late = self.m > K
        window = None
        if late.any():
            window = self._back[late] @ self._front[np.nonzero(late)[0], (self.m[late] - K) % K]
        self.bounds = self._evaluate(np.ones(R, dtype=bool), window)
        return self.bounds

    def _transfer(self, rows: NDArray[np.int64]) -> None:
        """For ``rows`` (each with exactly ``K`` elements in the back: ``m - K .. m - 1``),
        move the back to the front: suffix products ``F[e] = Psi(m-1) ... Psi(e)``; the back
        becomes ``I``."""
        sy, K = self.sys, self.K
        m = self.m[rows]
        acc: Array | None = None
        for i in range(K):
            slot = (m - 1 - i) % K
            P = sy.psi(self._hist[rows, slot])
            acc = P if acc is None else acc @ P
            self._front[rows, slot] = acc
        self._f_hi[rows] = m
        self._back[rows] = np.eye(sy.dim)

    def _noise(self, ring: Array, m: NDArray[np.int64]) -> Array:
        """``N_S(m, min(m, K))`` of every selector, (S, R), from the ring (R, dim, K, C).

        Each term's norms are bounded by the Frobenius norm, and for the :data:`SHARP_TERMS`
        most recent terms (the large ones while the system contracts) also by
        :func:`psd_lambda_max_bound` of the Gram matrices of its ``J_w`` and ``J_v`` columns
        (``z``'s are the sums of the blocks'), every bound of one order in one batch; the
        smaller bound is used. Unused ring slots are zero and add nothing.
        """
        sy, n = self.sys, self.sys.n
        N = sy.N
        cols = sy.v_cols
        blocks = list(zip(cols[:-1], cols[1:], strict=True))       # within the J_v columns
        sel = self._sel
        R, K, C = ring.shape[0], self.K, self._C
        # Column sums of squares (S, C, R, K): the row blocks e_k, c at once, then D e_s, D c,
        # each a sum over rows (an outer axis: in row order) in the ring's own layout, then
        # laid out (S, C, R, K) in one copy per selector.
        sq2 = ring * ring
        blk = sq2.reshape(R, N + 1, n, K, C).sum(axis=2)              # (R, N+1, K, C)
        Q = np.empty((len(sel), C, R, K))
        for k, s in enumerate(sel):
            if s.D is not None:
                X = np.tensordot(s.D, ring[:, s.rows], axes=(1, 1))    # (p, R, K, C)
                Q[k] = np.sum(X * X, axis=0).transpose(2, 0, 1)
            elif s.name == 'z':
                Q[k] = blk.sum(axis=1).transpose(2, 0, 1)
            else:
                Q[k] = blk[:, s.rows.start // n].transpose(2, 0, 1)        # e_k or c
        fw = np.sqrt(np.sum(Q[:, :n], axis=1))
        fv = np.sqrt(np.sum(Q[:, n:], axis=1))
        fvi = [np.sqrt(np.sum(Q[:, n + int(a):n + int(b)], axis=1)) for a, b in blocks]
        J = min(SHARP_TERMS, self.K)
        rr = np.arange(m.shape[0])[:, None]
        recent = (m[:, None] - 1 - np.arange(J)[None, :]) % self.K      # (R, J) slots
        sharp = np.ascontiguousarray(ring[rr, :, recent].transpose(2, 3, 0, 1))  # (dim, C, R, J)
        gw: dict[str, Array] = {}
        gv: dict[str, Array] = {}
        for s in sel:
            if s.name != 'z':
                X = _apply(s, sharp)
                gw[s.name] = np.einsum('acrj,adrj->cdrj', X[:, :n], X[:, :n])
                gv[s.name] = np.einsum('acrj,adrj->cdrj', X[:, n:], X[:, n:])
        for g in (gw, gv):
            g['z'] = sum((g[f'e{k}'] for k in range(N)), g['c'])
        Gw = np.stack([gw[s.name] for s in sel], axis=2)          # (n, n, S, R, J)
        Gv = np.stack([gv[s.name] for s in sel], axis=2)          # (Mv, Mv, S, R, J)
        S = len(sel)
        if Gw.shape[0] == Gv.shape[0]:
            lam = _psd_in_pieces(np.concatenate([Gw, Gv], axis=2))
            lam_w, lam_v = lam[:S], lam[S:]
        else:
            lam_w, lam_v = _psd_in_pieces(Gw), _psd_in_pieces(Gv)

        def sharpen(f: Array, lam: Array) -> None:
            f[:, rr, recent] = np.minimum(f[:, rr, recent], np.sqrt(lam))

        sharpen(fw, lam_w)
        sharpen(fv, lam_v)
        for k, (a, b) in enumerate(blocks):
            if b - a > 1:
                sharpen(fvi[k], psd_lambda_max_bound(Gv[int(a):int(b), int(a):int(b)]))
        nv = np.minimum(math.sqrt(N) * fv, sum(fvi))
        return np.sum(fw * self.q_w + nv * self.q_v, axis=-1)

    def _norms(self, X: Array, parts: tuple[slice, ...]) -> list[list[Array]]:
        """``norm_bound((S X)[:, cols])`` of every selector ``S`` (in ``selectors`` order) for
        each column slice ``cols`` of ``parts``, ``X`` (dim, c, B): bit for bit one
        :func:`norm_bound` per selector and part.

        The ``N + 1`` selectors of one block of ``n`` rows (``e_k``, ``c``) form their Gram
        matrices in one product and share one :func:`psd_lambda_max_bound` with ``batch=B``
        (each matrix rounds as in its own call, the sums run along the same axes). With
        ``B = 1`` numpy reduces along other axes and rounds differently: one call each.
        """
        sy = self.sys
        n, N, B = sy.n, sy.N, X.shape[2]
        blocks = X[:sy.dim].reshape(N + 1, n, X.shape[1], B)
        D_full = {s.name: _apply(s, X) for s in self._sel if s.D is not None}
        out: list[list[Array]] = []
        for cols in parts:
            Xb = blocks[:, :, cols]
            c = Xb.shape[2]
            root = None
            if B > 1 and n > 1 and c > 1:
                if n <= c:
                    G = np.sum(Xb[:, :, None] * Xb[:, None, :], axis=3)   # (N+1, n, n, B)
                else:
                    G = np.sum(Xb[:, :, :, None] * Xb[:, :, None, :], axis=1)
                G = np.ascontiguousarray(np.moveaxis(G, 0, 2))         # (o, o, N+1, B)
                root = np.sqrt(psd_lambda_max_bound(G, batch=B))        # (N+1, B)
            res: list[Array] = []
            for k, sel in enumerate(self._sel):
                if sel.D is not None:
                    res.append(norm_bound(D_full[sel.name][:, cols]))
                elif root is not None and k < N:
                    res.append(root[k])
                elif root is not None and sel.name == 'c':
                    res.append(root[N])
                else:
                    res.append(norm_bound(X[sel.rows, cols]))
            out.append(res)
        return out

    def _evaluate(self, rows: NDArray[np.bool_], window: Array | None) -> BoundsBatch:
        """The bounds of ``rows`` at their current ``m`` (``window``: ``Phi(m, m-K)`` of the
        rows with ``m > K``, in row order); other rows are NaN."""
        sy, K = self.sys, self.K
        R = self.runs
        idx = np.nonzero(rows)[0]
        out = {s.name: np.full(R, np.nan) for s in self._sel}
        gain = np.full(R, np.nan)
        if idx.size:
            m = self.m[idx]
            ring = self._ring if idx.size == R else self._ring[idx]
            noise = self._noise(ring, m)                     # (S, R')
            early = m <= K
            if early.any():
                e_idx = idx[early]
                head = np.ascontiguousarray(self._head[e_idx].transpose(1, 2, 0))
                nb_E, nb_c = self._norms(head, (slice(0, self._nE), slice(self._nE, None)))
                for k, sel in enumerate(self._sel):
                    out[sel.name][e_idx] = (nb_E[k] * self.eps0[e_idx]
                                            + nb_c[k] * self.c0[e_idx]
                                            + noise[k][early])
            if (~early).any():
                assert window is not None
                l_idx = idx[~early]
                win = np.ascontiguousarray(window.transpose(1, 2, 0))
                Z_old = self._z[l_idx, (self.m[l_idx] - K) % (K + 1)]
                (gains,) = self._norms(win, (slice(None),))
                for k, sel in enumerate(self._sel):
                    gk = gains[k]
                    if sel.name == 'z':
                        gain[l_idx] = _uncertified(gk)
                    out[sel.name][l_idx] = gk * Z_old + noise[k][~early]
            for name in out:
                out[name][idx] = _uncertified(out[name][idx])
            self._z[idx, self.m[idx] % (K + 1)] = out['z'][idx]
        e = np.stack([out[f'e{k}'] for k in range(sy.N)], axis=1)
        return BoundsBatch(hbar_e=np.max(e, axis=1), hbar_c=out['c'], h_e=out['De_s'],
                           h_c=out['Dc'], e_s=out[f'e{sy.s}'], e=e, z=out['z'],
                           window_gain=gain)


def _lambda_squarings(G: Array, squarings: int = GRAM_SQUARINGS) -> Array:
    """:func:`psd_lambda_max_bound` of PSD ``G`` (c, c, B) for ``c >= 3``, normalised once.

    With ``H = G / tr(G)`` (every entry and eigenvalue in [-1, 1], ``lambda_max(H) >= 1/c``, so
    neither overflow nor underflow in the ``k`` squarings), ``lambda_max(G) <= tr(G)
    ||H^(2^k)||_F^(2^-k) = ||G^(2^k)||_F^(2^-k)``: the same bound as
    :func:`psd_lambda_max_bound` (over-estimate at most ``rank^(1/2^(k+1))``, exact for rank
    one) without its normalisation at every squaring. A relative ``1e-12`` covers rounding.
    ``tr(G)`` itself (a bound) is used where it is below :data:`_TINY_TRACE` (``1 / tr(G)``
    would overflow); anything non-finite (an entry, an overflow) gives ``inf``. Orders up to
    :data:`_ELEMENTWISE_MAX` are squared by one ``einsum`` C loop with the batch innermost,
    larger ones by ``np.matmul``. Only C-level numpy calls: this runs every robot step.
    """
    c, B = G.shape[0], G.shape[2]
    if B == 1 and c > _ELEMENTWISE_MAX:
        return np.array([_lambda_squarings_one(G[:, :, 0], squarings)])
    tr = G.trace()
    with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
        inv = 1.0 / np.maximum(tr, _TINY_TRACE)
        if c <= _ELEMENTWISE_MAX:
            H = G * inv
            for _ in range(squarings):
                H = np.einsum('ikb,kjb->ijb', H, H)
            f2 = np.add.reduce((H * H).reshape(c * c, B))
        else:
            H = G.transpose(2, 0, 1) * inv[:, None, None]
            for _ in range(squarings):
                H = H @ H
            f2 = np.add.reduce((H * H).reshape(B, c * c), axis=1)
        out = np.where(tr >= _TINY_TRACE, tr * f2 ** (0.5 ** (squarings + 1)), tr)
        out *= 1.0 + _ROUND_MARGIN
    return np.where(np.isfinite(out), out, np.inf)


def _lambda_squarings_one(G: Array, squarings: int) -> float:
    """:func:`_lambda_squarings` of one matrix ``G`` (c, c), on 2-D arrays and floats (the
    head's and the window's whole-state Gram: a third of the batched path's cost)."""
    tr = float(G.trace())
    if not math.isfinite(tr):
        return math.inf
    if tr < _TINY_TRACE:
        out = tr
    else:
        H = G * (1.0 / tr)
        for _ in range(squarings):
            H = H @ H
        out = tr * float(np.vdot(H, H)) ** (0.5 ** (squarings + 1))
    out *= 1.0 + _ROUND_MARGIN
    return out if math.isfinite(out) else math.inf


def _lambda_bound(G: Array) -> Array:
    """Upper bounds on ``lambda_max`` of PSD ``G`` (c, c, B) of any order ``c``: the closed
    forms of :func:`psd_lambda_max_bound` for ``c <= 2``, else :func:`_lambda_squarings`."""
    return psd_lambda_max_bound(G) if G.shape[0] <= 2 else _lambda_squarings(G)


@dataclass(frozen=True)
class _Family:
    """How :class:`RealisedRun` bounds ``||X[rows_s]||_2`` of every selector ``s`` for
    matrices ``X`` (augmented rows, ``cols`` columns), with :func:`norm_bound`'s choice: the
    Euclidean norm for one row or column (``vec``), the Gram ``X_s^T X_s`` when ``X_s`` has
    more rows than columns (``col``), else ``X_s X_s^T``, a diagonal block of ``X X^T``
    (``row``: per order, the selectors and their entries' flat indices (r, r, k))."""

    vec: NDArray[np.int64]
    col: tuple[int, ...]
    row: tuple[tuple[int, NDArray[np.int64], NDArray[np.int64]], ...]


class RealisedRun:
    """SPEC 5.6 for one run: what the robot computes every step (:class:`TightBounds`).

    The same bounds as :class:`RealisedRecursion` with ``R = 1`` (the same terms and the same
    norm bounds, equal up to rounding; tested), with the state laid out for one run so that a
    step is a few dozen numpy calls on preallocated arrays instead of a few hundred:

    - the state rows are *augmented* with the projected rows ``D e_s`` and ``D c`` (``Psi``
      gets ``D`` times its ``e_s`` and ``c`` rows), so every selector is a set of rows;
    - the stored products ``Phi(m, m-j+1) [J_w, J_v(m-j)]`` are one (rows, K, C) array in age
      order (``j = 1 .. K``), advanced by one product into a second buffer, shifted by one age
      (the oldest drops out, the new term enters at age 1), so the :data:`SHARP_TERMS` recent
      terms are a slice;
    - the Frobenius bounds of all ``K`` terms and selectors come from two products (a row
      membership and a column-group matrix applied to the squared terms), the Gram matrices of
      the recent terms from one outer product and one membership product per column block;
    - every ``lambda_max`` bound of a step (noise, head or window) is one batched computation
      per matrix order, normalised once (:func:`_lambda_squarings`).

    ``Phi(m, m-K)`` is the two-stack window of :class:`RealisedRecursion`. After each
    :meth:`push` (and at ``m = 0``): :attr:`bounds`, :attr:`z` (the bound on ``||z||``),
    :attr:`e` (per member) and :attr:`window_gain` (``||Phi(m, m-K)||``, NaN while
    ``m <= K``). Non-finite is ``inf``: no certificate. Parameters as
    :class:`RealisedRecursion`, with ``eps0`` and ``c0`` floats.
    """

    def __init__(self, system: ErrorSystem, D: Array, *, independent: bool, eps0: float,
                 c0: float, q_w: float, q_v: float, window: int = DEFAULT_WINDOW) -> None:
        sy = self.sys = system
        self.K = K = check_window(window)
        self.q_w, self.q_v = float(q_w), float(q_v)
        self.eps0, self.c0 = float(eps0), float(c0)
        n, N, dim = sy.n, sy.N, sy.dim
        Nn = N * n
        Dm = np.asarray(D, dtype=float)
        p = Dm.shape[0]
        dimA = dim + 2 * p
        aug = np.zeros((dimA, dim))                  # rows: z, D e_s, D c
        aug[:dim] = np.eye(dim)
        aug[dim:dim + p, sy.s * n:(sy.s + 1) * n] = Dm
        aug[dim + p:, Nn:] = Dm
        self._aug, self._D, self._p, self._dimA = aug, Dm, p, dimA
        # Selector rows of the augmented state, in the order of selectors().
        self._rows = [slice(k * n, (k + 1) * n) for k in range(N)] + [
            slice(dim, dim + p), slice(Nn, dim), slice(dim + p, dimA), slice(0, dim)]
        assert [s.name for s in selectors(sy, Dm)] == [f'e{k}' for k in range(N)] + [
            'De_s', 'c', 'Dc', 'z']
        S = self._S = len(self._rows)
        self._memb = np.zeros((S, dimA))
        for k, r in enumerate(self._rows):
            self._memb[k, r] = 1.0
        Mv = sy.G_blk.shape[1]
        self._C = C = n + Mv
        cols = sy.v_cols
        self._vblocks = [(int(a), int(b)) for a, b in zip(cols[:-1], cols[1:], strict=True)]
        cm = np.zeros((C, 2 + N))                    # column groups: w, v, v_0 .. v_{N-1}
        cm[:n, 0] = 1.0
        cm[n:, 1] = 1.0
        for i, (a, b) in enumerate(self._vblocks):
            cm[n + a:n + b, 2 + i] = 1.0
        self._colgroups = cm
        J_E = sy.J_E_indep if independent else sy.J_E_same
        self._nE = J_E.shape[1]
        # Psi with its projected rows; the c rows (and their projection) are constant.
        self._psiA = np.zeros((dimA, dim))
        self._psiA[Nn:dim] = sy.c_rows
        self._psiA[dim + p:] = Dm @ sy.c_rows
        self._psi_top = self._psiA[:Nn].reshape(N, n * dim)
        inner = np.zeros((Nn, dim))
        inner[:, :Nn] = sy.inner
        self._inner = inner.reshape(N, n * dim)
        self._G = sy.G_blk.reshape(N, n * Mv)
        self._JwA = aug @ sy.J_w
        self._augE = aug[:, :Nn]
        self._head = aug @ np.hstack([J_E, sy.J_c])
        self._head2 = np.empty_like(self._head)
        self._ring = np.zeros((dimA, K, C))
        self._ring2 = np.zeros((dimA, K, C))
        self._sq = np.empty((dimA, K, C))
        self._back = np.eye(dim)
        self._back2 = np.empty((dim, dim))
        self._front = np.zeros((K, dim, dim))
        self._hist = np.zeros((K, N, N))
        self._z = np.zeros(K + 1)
        self._f_hi = 0
        self.m = 0
        self._families = {c: self._family(c) for c in {self._nE, n, dim}}
        self.window_gain = math.nan
        self.bounds = self._evaluate(None)

    def _family(self, cols: int) -> _Family:
        vec: list[int] = []
        col: list[int] = []
        row: dict[int, list[int]] = {}
        for k, r in enumerate(self._rows):
            nr = r.stop - r.start
            if nr == 1 or cols == 1:
                vec.append(k)
            elif nr <= cols:
                row.setdefault(nr, []).append(k)
            else:
                col.append(k)
        blocks = []
        for order, ks in row.items():
            a = np.arange(order)
            st = np.array([self._rows[k].start for k in ks])
            idx = ((st[None, None, :] + a[:, None, None]) * self._dimA
                   + st[None, None, :] + a[None, :, None])
            blocks.append((order, np.array(ks), idx))
        return _Family(vec=np.array(vec, dtype=np.int64), col=tuple(col), row=tuple(blocks))

    def push(self, W_L: Array) -> Bounds:
        """Advance by one step with the consensus product ``W_L`` (N, N); returns the bounds
        at the new local step (overflow is no certificate: ``inf``)."""
        with np.errstate(over='ignore', invalid='ignore', divide='ignore'):
            return self._push(np.asarray(W_L, dtype=float).reshape(self.sys.N, self.sys.N))

    def _push(self, W: Array) -> Bounds:
        sy, K, dim, n = self.sys, self.K, self.sys.dim, self.sys.n
        s, p, C, dimA = sy.s, self._p, self._C, self._dimA
        psiA = self._psiA
        np.matmul(W, self._inner, out=self._psi_top)                    # (W (x) I_n) inner
        np.matmul(self._D, psiA[s * n:(s + 1) * n], out=psiA[dim:dim + p])
        if self.m < K:
            np.matmul(psiA, self._head[:dim], out=self._head2)
            self._head, self._head2 = self._head2, self._head
        ring, new = self._ring, self._ring2
        # Ages 1 .. K-1 become 2 .. K (the oldest term drops out); the new term is age 1.
        np.matmul(psiA, ring[:dim, :K - 1].reshape(dim, (K - 1) * C),
                  out=new[:, 1:].reshape(dimA, (K - 1) * C))
        new[:, 0, :n] = self._JwA
        new[:, 0, n:] = self._augE @ (W @ self._G).reshape(sy.N * n, C - n)
        self._ring, self._ring2 = new, ring
        self._hist[self.m % K] = W
        np.matmul(psiA[:dim], self._back, out=self._back2)
        self._back, self._back2 = self._back2, self._back
        self.m += 1
        if self.m >= K and self.m - K >= self._f_hi:
            self._transfer()
        window = None
        if self.m > K:
            window = self._aug @ (self._back @ self._front[(self.m - K) % K])
        self.bounds = self._evaluate(window)
        return self.bounds

    def _transfer(self) -> None:
        """The back (exactly ``K`` factors) becomes the front's suffix products, as in
        :meth:`RealisedRecursion._transfer`."""
        K, m = self.K, self.m
        P = self.sys.psi(self._hist)
        acc = None
        for i in range(K):
            slot = (m - 1 - i) % K
            acc = P[slot] if acc is None else acc @ P[slot]
            self._front[slot] = acc
        self._f_hi = m
        self._back = np.eye(self.sys.dim)

    def _family_grams(self, X: Array, fam: _Family, norms: Array,
                      pieces: dict[int, list[tuple[Array, Any]]], tag: int) -> None:
        """Queue the Gram matrices of every selector of ``X`` (one (c, c, k) piece per order,
        tagged ``(tag, selectors)``); the ``vec`` selectors' norms go straight to ``norms``."""
        rows = self._rows
        for k in fam.vec:
            Xs = X[rows[k]]
            norms[k] = math.sqrt(float(np.sum(Xs * Xs)))
        if fam.row:
            GA = (X @ X.T).reshape(-1)
            for order, ks, idx in fam.row:
                pieces.setdefault(order, []).append((GA[idx], (tag, ks)))
        for k in fam.col:
            Xs = X[rows[k]]
            G = Xs.T @ Xs
            pieces.setdefault(G.shape[0], []).append((G[:, :, None], (tag, np.array([k]))))

    def _evaluate(self, window: Array | None) -> Bounds:
        sy, K, n, N = self.sys, self.K, self.sys.n, self.sys.N
        S, C, dimA = self._S, self._C, self._dimA
        ring = self._ring
        sq = np.multiply(ring, ring, out=self._sq)
        T = ((self._memb @ sq.reshape(dimA, K * C)).reshape(S * K, C)
             @ self._colgroups).reshape(S, K, 2 + N)
        np.sqrt(T, out=T)                 # Frobenius norms: w, v, v_i per (selector, age)
        J = min(SHARP_TERMS, K)
        Xt = np.ascontiguousarray(ring[:, :J].transpose(2, 0, 1))       # (C, dimA, J)
        pieces: dict[int, list[tuple[Array, Any]]] = {}
        for col, (a, b) in ((0, (0, n)), (1, (n, C))):
            X = Xt[a:b]
            outer = (X[:, None] * X[None, :]).reshape((b - a) ** 2, dimA, J)
            G = np.matmul(self._memb, outer).reshape(b - a, b - a, S * J)
            pieces.setdefault(b - a, []).append((G, -1 - col))
            if col == 1:
                for i, (va, vb) in enumerate(self._vblocks):
                    if vb - va > 1:
                        pieces.setdefault(vb - va, []).append((G[va:vb, va:vb], 2 + i))
        norms = [np.empty(S), np.empty(S)]
        if window is None:
            parts = [self._head[:, :self._nE], self._head[:, self._nE:]]
        else:
            parts = [window]
        for tag, P in enumerate(parts):
            self._family_grams(P, self._families[P.shape[1]], norms[tag], pieces, tag)
        for group in pieces.values():
            G = group[0][0] if len(group) == 1 else np.concatenate([g for g, _ in group],
                                                                    axis=2)
            root = np.sqrt(_lambda_bound(G))
            start = 0
            for g, what in group:
                r = root[start:start + g.shape[2]]
                start += g.shape[2]
                if isinstance(what, tuple):               # a head or window family
                    norms[what[0]][what[1]] = r
                else:                                     # recent noise terms: sharpen
                    col = -1 - what if what < 0 else what
                    view = T[:, :J, col]
                    np.minimum(view, r.reshape(S, J), out=view)
        add = np.add.reduce
        nv = np.minimum(math.sqrt(N) * T[..., 1], add(T[..., 2:], axis=-1))
        noise = add(T[..., 0], axis=-1) * self.q_w + add(nv, axis=-1) * self.q_v
        if window is None:
            out = norms[0] * self.eps0 + norms[1] * self.c0 + noise
        else:
            out = norms[0] * self._z[(self.m - K) % (K + 1)] + noise
            gain = float(norms[0][-1])
            self.window_gain = gain if math.isfinite(gain) else math.inf
        v = [x if math.isfinite(x) else math.inf for x in out.tolist()]
        self._z[self.m % (K + 1)] = v[-1]
        self.e = np.array(v[:N])
        self.z = v[-1]
        return Bounds(hbar_e=max(v[:N]), hbar_c=v[N + 1], h_e=v[N], h_c=v[N + 2], e_s=v[sy.s])


def _merge(new: BoundsBatch, old: BoundsBatch, rows: NDArray[np.bool_]) -> BoundsBatch:
    """``new`` with the rows ``rows`` taken from ``old`` (which has exactly those rows)."""
    out = {}
    for f in new.__dataclass_fields__:
        a = getattr(new, f).copy()
        a[rows] = getattr(old, f)
        out[f] = a
    return BoundsBatch(**out)


#: The bounds of a step without a certificate (a mask of an earlier step is unknown, or the
#: recursion overflowed): never inside a target.
UNCERTIFIED = Bounds(hbar_e=math.inf, hbar_c=math.inf, h_e=math.inf, h_c=math.inf,
                     e_s=math.inf)


@dataclass
class _Kick:
    """A decision the restarted chain of a reconfiguration does not model (its control came
    from an estimate the survivors' redo replaced, or another reporting sensor's): at chain
    step ``step`` the control applied was ``K (x_hat_old - r) + u_r``, the chain's
    ``K (x_hat_s - r) + u_r``, so ``z(step + 1)`` has the extra term ``J_w B K delta`` with
    ``delta = x_hat_old - x_hat_s``, ``||delta|| <= e_used + e_s(step)`` (``e_used``: the
    bound on the used estimate's error from the chain it was decided under). Its part of the
    bounds at a later chain step is that of a noise-free chain started at ``step + 1`` from
    ``||E|| <= sqrt(N) size``, ``||c|| <= size`` (``J_w = [-1_N (x) I_n; I_n]``), ``size``
    the bound on ``||B K delta||``.
    """

    step: int
    e_used: float
    size: float | None = None
    rec: RealisedRun | None = None
    realised: list[Bounds] = field(default_factory=list)


class TightBounds:
    """Bound tracker of the ``tight`` mode; :meth:`at` may be called in any order.

    Lossless (``lossy=False``, lock-step): SPEC 5.2's precomputed coefficients. With
    ``lossy=True`` the consensus of every local step must be reported (:meth:`record`, the
    realised ``W_L``; ``None`` while the step's masks are unknown): local step ``m`` is
    certified only if every step ``< m`` of the task is known, uses the coefficients while
    none of them lost a value, and from the first loss on the :class:`RealisedRun` (SPEC
    5.6), started then and replayed over the lossless prefix, so a lossless run keeps its
    speed and its bits.
    """

    def __init__(self, scenario: Scenario,
                 coefficients: list[TightCoefficients] | None = None, *,
                 lossy: bool = False, window: int = DEFAULT_WINDOW) -> None:
        self.scenario = scenario
        self.coef = coefficients if coefficients is not None else [
            tight_coefficients(scenario, k + 1) for k in range(len(scenario.tasks))]
        N1 = scenario.task(1).network.size
        self.lossy = lossy
        self.window = check_window(window)
        self.eta = 1
        self.network = scenario.task(1).network
        self.independent = True
        self.current = self.coef[0]
        self.m0 = 0
        self.eps0 = math.sqrt(N1) * scenario.q_x
        self.c0 = scenario.q_r
        self._bk = norm2(scenario.B @ scenario.K)
        self._restart()

    def _restart(self) -> None:
        """Forget the realised pattern: a new chain starts at local step ``m0``."""
        self._kicks: list[_Kick] = []
        self._W: dict[int, Array | None] = {}      # chain step -> W_L (None: lost mask)
        self._first_loss: int | None = None
        self._known = 0                             # chain steps 0 .. known-1 are all known
        self._rec: RealisedRun | None = None
        self._realised: list[Bounds] = []           # recursion bounds at chain steps

    def start_task(self, eta: int, info: SwitchInfo, network: Network | None = None) -> None:
        """Restart the chain for task ``eta`` from the bounds at the switch (``network``: the
        task's network re-designed for its survivors, if some members are dead)."""
        self.eta = eta
        self.network = self.scenario.task(eta).network if network is None else network
        if self.network is self.scenario.task(eta).network:
            self.current = self.coef[eta - 1]
        else:
            self.current = tight_coefficients(self.scenario, eta, network=network,
                                              independent=False)
        self.independent = False
        self.m0 = 0
        self.eps0 = info.bounds.e_s
        self.c0 = info.bounds.hbar_c + info.r_jump
        self._restart()

    def reconfigure(self, network: Network, m: int, now: Bounds,
                    decisions: Sequence[tuple[int, float]] = ()) -> None:
        """Switch to a survivor ``network`` within the task at local step ``m``: the chain
        restarts from the bounds in force (independent errors, ``eps0 = sqrt(N') hbar_e``).

        ``decisions``: ``(local step, e_used)`` of each decision from ``m`` on whose control
        came from an estimate the new chain does not hold, ``e_used`` the bound on that
        estimate's error (:class:`_Kick`; :meth:`TaskSwitchController.reconfigure` says which).
        """
        self.current = tight_coefficients(self.scenario, self.eta, network=network,
                                          independent=True)
        self.network = network
        self.independent = True
        self.m0 = m
        self.eps0 = math.sqrt(network.size) * now.hbar_e
        self.c0 = now.hbar_c
        self._restart()
        self._kicks = sorted((_Kick(step=j - m, e_used=e) for j, e in decisions),
                             key=lambda kick: kick.step)
        if any(kick.step < 0 for kick in self._kicks):
            raise DsnCoreError(f'a decision before the redo step {m} cannot be re-modelled')

    def record(self, m: int, W_L: Array | None, *, lost: bool) -> None:
        """The consensus of local step ``m`` used ``W_L`` (``lost``: some value did not arrive);
        ``W_L = None``: its masks are unknown (a later call may supply them)."""
        k = m - self.m0
        if k < 0:
            return
        self._W[k] = None if W_L is None else np.array(W_L, dtype=float)
        if W_L is not None and lost and (self._first_loss is None or k < self._first_loss):
            if self._rec is not None and k < self._rec.m:
                self._rec = None                      # a late mask changed the past: replay
                self._realised = []
            self._first_loss = k
        while self._W.get(self._known) is not None:
            self._known += 1

    def _advance(self, k: int) -> None:
        """Run the recursion up to chain step ``k`` (every step ``< k`` is known)."""
        if self._rec is None:
            sysm = error_system(self.scenario, self.eta, self.network)
            self._rec = RealisedRun(
                sysm, self.scenario.task(self.eta).D, independent=self.independent,
                eps0=self.eps0, c0=self.c0, q_w=self.scenario.q_w, q_v=self.scenario.q_v,
                window=self.window)
            self._realised = [self._rec.bounds]
        rec = self._rec
        while rec.m < k:
            W = self._W[rec.m]
            assert W is not None
            self._realised.append(rec.push(W))

    def certified(self, m: int) -> bool:
        """Whether local step ``m`` has a certificate (every earlier mask known, finite)."""
        return math.isfinite(self.at(m).h_c)

    def at(self, m: int) -> Bounds:
        """Bounds at local step ``m`` of the current task (:data:`UNCERTIFIED` if none)."""
        k = m - self.m0
        bd = self._chain(k)
        if not self._kicks or k <= self._kicks[0].step or not math.isfinite(bd.h_c):
            return bd
        return self._kicked(k, bd)

    def _chain(self, k: int) -> Bounds:
        """The chain's own bounds at chain step ``k`` (without the kicks)."""
        if not self.lossy:
            return self.current.bounds(k, self.eps0, self.c0)
        if k > self._known:
            return UNCERTIFIED
        if self._first_loss is None or k <= self._first_loss:
            return self.current.bounds(k, self.eps0, self.c0)
        self._advance(k)
        return self._realised[k]

    def _kicked(self, k: int, bd: Bounds) -> Bounds:
        """``bd`` (chain step ``k``, certified) plus the part of every earlier kick."""
        vals = [bd.hbar_e, bd.hbar_c, bd.h_e, bd.h_c, bd.e_s]
        for kick in self._kicks:
            if k <= kick.step:
                break
            if kick.size is None:
                # at(step) holds the kicks before this one only (each enters one step later).
                e_s = self.at(self.m0 + kick.step).e_s
                kick.size = self._bk * (kick.e_used + e_s)
            part = self._kick_part(kick, k - kick.step - 1)
            vals = [a + b for a, b in zip(vals, part, strict=True)]
        vals = [v if math.isfinite(v) else math.inf for v in vals]
        return Bounds(hbar_e=vals[0], hbar_c=vals[1], h_e=vals[2], h_c=vals[3], e_s=vals[4])

    def _kick_part(self, kick: _Kick, q: int) -> list[float]:
        """A kick's part of ``[hbar_e, hbar_c, h_e, h_c, e_s]`` ``q`` steps after it enters.

        Lossless: the coefficients without their noise sums (the tail decaying,
        :meth:`TightCoefficients.initial_part`); under loss a noise-free
        :class:`RealisedRun` over the realised steps since (every one known: the caller's
        step is certified)."""
        assert kick.size is not None
        eps0, c0 = math.sqrt(self.network.size) * kick.size, kick.size
        if not self.lossy:
            return self.current.initial_part(q, eps0, c0)
        if kick.rec is None:
            sysm = error_system(self.scenario, self.eta, self.network)
            kick.rec = RealisedRun(sysm, self.scenario.task(self.eta).D, independent=True,
                                   eps0=eps0, c0=c0, q_w=0.0, q_v=0.0, window=self.window)
            kick.realised = [kick.rec.bounds]
        while len(kick.realised) <= q:
            W = self._W[kick.step + len(kick.realised)]
            assert W is not None
            kick.realised.append(kick.rec.push(W))
        r = kick.realised[q]
        return [r.hbar_e, r.hbar_c, r.h_e, r.h_c, r.e_s]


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

    def reconfigure(self, network: Network, m: int, now: Bounds,
                    decisions: Sequence[tuple[int, float]] = ()) -> None:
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


def make_tracker(scenario: Scenario, mode: str, *, lossy: bool = False,
                 window: int = DEFAULT_WINDOW,
                 coefficients: list[TightCoefficients] | None = None
                 ) -> TightBounds | PaperBounds:
    """The bound tracker of ``mode`` (``oracle`` reports the ``tight`` bounds for checking).

    ``lossy``/``window``: the tight tracker follows the realised receipt pattern (SPEC 5.6);
    the ``paper`` mode has no such version (it assumes lossless consensus).
    ``coefficients``: the tasks' :func:`tight_coefficients` if the caller has them already
    (ignored by ``paper``).
    """
    if mode == 'paper':
        return PaperBounds(scenario)
    return TightBounds(scenario, coefficients, lossy=lossy, window=window)


# ------------------------------------------------------------------------------------------
# Theorem 2: running-time bounds, chained over tasks with worst-case initial bounds


@dataclass(frozen=True)
class RunningTimeBound:
    """``delta_t`` of Theorem 2 for one task (``None``: infeasible within the horizon)."""

    task: int
    delta_t: int | None
    earliest: int


def running_time_bounds(scenario: Scenario, mode: str, *,
                        coefficients: list[TightCoefficients] | None = None
                        ) -> list[RunningTimeBound]:
    """Theorem 2's running-time bound per task, chained with worst-case initial bounds.

    For task ``eta`` with local steps ``m = 0, 1, ...`` let
    ``phi(m) = h_c(m) + ||D r(m+1) - c||``; ``delta_t`` is the least ``Dt >= dwell`` with
    ``max_{m in [Dt - dwell, Dt)} phi(m) <= R``. The trigger then fires at a local step
    ``<= Dt - 1`` (so ``t_eta - t_{eta-1} <= Dt - 1``) because ``f <= h_c + g_c``. The next
    task starts from the worst bounds over every local step the switch may happen at
    (``dwell - 1 .. Dt - 1``); the bounds are monotone in their initial values, so the
    worst case is the maximum of each. ``oracle`` has no certified bound: it is reported as
    ``tight``. ``coefficients``: the tasks' :func:`tight_coefficients`, if the caller has
    them already (``tight`` and ``oracle``; computed here otherwise).
    """
    sc = scenario
    tracker = make_tracker(sc, mode, coefficients=coefficients)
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
