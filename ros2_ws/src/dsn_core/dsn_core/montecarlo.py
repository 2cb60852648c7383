"""Vectorised Monte Carlo engine: many runs at once, arrays laid out (sensors, runs, n).

It computes what :func:`dsn_core.simulate.simulate` computes, run by run (same seeds, same noise
streams, same trigger and bounds), with whole-array operations: per step one gather of the
reporting estimates, one update of all members per task, and one ``W^L`` product per step for
the lossless consensus. It agrees with the reference loop to rounding (tested to 1e-9), not bit
for bit: the products sum in another order. Run ``j`` uses seed ``seed + j``, and its numbers
do not depend on the other runs computed with it (without loss every product is a
:func:`numpy.einsum`, never BLAS, see :func:`_dot`), so :func:`run_montecarlo_chunked`
computes an experiment in chunks of runs, in bounded memory, with the same outputs bit for bit.

With a :class:`~dsn_core.loss.LossModel` ``loss``, run ``j`` uses the loss model
``loss.for_run(j)`` (loss seed ``loss.seed + j``), so ``simulate(sc, seed + j,
receipts=loss.for_run(j))`` reproduces it; each consensus round is then one batched product
with the runs' partial-round matrices ``W(t, l)``, (R, N, N) @ (R, N, n), and the tight bounds
follow each run's realised pattern (SPEC 5.6): :class:`~dsn_core.bounds.RealisedRecursion`
batched over the runs in a task (each at its own local step), used from each run's
first loss in the task on (before it, the precomputed coefficients, as in ``simulate``).
The round products are one fixed-shape product per run, independent of the batch; the
recursion's products span the runs of a task (BLAS), so under loss the bounds of a run agree
across batch compositions to rounding only (1e-12 in the tests; a switch decided exactly at
``f = R`` could move).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
import math
from pathlib import Path
import tempfile
from typing import Any
import warnings

import numpy as np
from numpy.typing import NDArray

from dsn_core import rng
from dsn_core.bounds import (
    BOUND_MODES,
    BoundsBatch,
    check_window,
    DEFAULT_WINDOW,
    error_system,
    paper_controller_parameters,
    paper_task_parameters,
    RealisedRecursion,
    tight_coefficients,
    TightCoefficients,
)
from dsn_core.errors import DsnCoreError
from dsn_core.loss import emulated_masks, LossModel, lost_any, round_matrices, step_product
from dsn_core.scenario import Scenario

try:
    # numpy.einsum without optimize is this C function behind a Python wrapper and the
    # __array_function__ dispatch (about 1 us a call; the step loop makes a dozen a step).
    from numpy._core.multiarray import c_einsum as _einsum
except ImportError:                                        # pragma: no cover (numpy < 2)
    _einsum = np.einsum

Array = NDArray[np.float64]

#: The per-step, per-run series of :class:`MonteCarloResult`, in the engine's record order.
_RECORDED = ('est_error', 'track_error', 'f', 'h_e', 'h_c', 'hbar_e', 'hbar_c')


@dataclass
class MonteCarloResult:
    """Per-step, per-run arrays of a Monte Carlo experiment (index ``[k, run]``, ``k = t-1``).

    Entries after a run's mission completed are NaN (``eta`` is 0 there).
    ``switch_times[run, eta-1]`` is the 1-based step task ``eta`` was accomplished, -1 if never.
    ``loss`` is the loss model of run 0 (run ``j``: ``loss.for_run(j)``), ``None`` if lossless.
    """

    scenario: Scenario
    seeds: list[int]
    bounds: str
    est_error: Array
    track_error: Array
    f: Array
    h_e: Array
    h_c: Array
    hbar_e: Array
    hbar_c: Array
    eta: NDArray[np.int64]
    x: Array
    u: Array
    switch_times: NDArray[np.int64]
    complete: NDArray[np.bool_]
    steps: NDArray[np.int64]
    xhat: Array | None = None
    loss: LossModel | None = None
    #: ``||Phi(t, t - K)||`` of the realised-pattern recursion per step and run (NaN where
    #: none ran, or ``m <= K``); ``None`` without loss.
    window_gain: Array | None = None
    window: int = DEFAULT_WINDOW

    @property
    def runs(self) -> int:
        """Number of runs."""
        return len(self.seeds)

    def violations(self) -> dict[str, int]:
        """Steps (over all runs) where an error exceeded its bound."""
        with np.errstate(invalid='ignore'):
            return {'estimation': int(np.sum(self.est_error > self.hbar_e)),
                    'tracking': int(np.sum(self.track_error > self.hbar_c))}

    def metrics(self) -> dict[str, Array]:
        """The paper's metric series over ``t``: ``mu``, ``tau``, ``epsilon`` and ``f`` stats."""
        with np.errstate(invalid='ignore'), warnings.catch_warnings():
            warnings.simplefilter('ignore', RuntimeWarning)     # all-NaN steps after the end
            return {
                't': np.arange(1, self.est_error.shape[0] + 1),
                'mu': np.nanmax(self.est_error, axis=1),
                'tau': np.nanmax(self.track_error, axis=1),
                'epsilon': np.nanmean(self.track_error, axis=1),
                'f_mean': np.nanmean(self.f, axis=1),
                'f_max': np.nanmax(self.f, axis=1),
                'runs_active': np.sum(~np.isnan(self.f), axis=1),
            }


def _pad_last(arrs: list[Array], length: int) -> Array:
    """Stack 1-d/2-d arrays along a new axis 0, padding the last axis with its last value."""
    out = []
    for a in arrs:
        pad = length - a.shape[-1]
        if pad > 0:
            a = np.concatenate([a, np.repeat(a[..., -1:], pad, axis=-1)], axis=-1)
        out.append(a)
    return np.stack(out)


#: Steps of noise drawn at a time by :class:`_Noise` (the runs of the shipped scenarios end
#: at a third of their horizon or earlier).
NOISE_BLOCK = 512


class _Noise:
    """Every draw of ``R`` runs, laid out for the step loop and drawn a block of
    :data:`NOISE_BLOCK` steps at a time as the loop reaches it
    (:class:`dsn_core.rng.RunStreams`: the same numbers as drawn for the whole horizon).

    ``xhat1`` (N_all, R, n) the initial estimates; :meth:`at` gives step ``k``'s ``w``
    (R, n) and ``v`` (N_all, R, M_max), sensor ``ids[q]``'s ``v`` in ``[q]``, zero-padded to
    the largest ``M_i``. A block is drawn for the runs alive at its first step only: the rows
    of a run that has ended are stale, and no step reads them.
    """

    def __init__(self, sc: Scenario, seeds: list[int], H: int) -> None:
        self.ids = sorted(sc.sensors)
        self.widths = [sc.sensors[i].C.shape[0] for i in self.ids]
        self.streams = rng.RunStreams(sc, seeds)
        self.horizon = H
        R, n = len(seeds), sc.n
        self.xhat1 = np.empty((len(self.ids), R, n))
        for j in range(R):
            for q, i in enumerate(self.ids):
                self.xhat1[q, j] = sc.x1 + self.streams.initial(j, i)
        B = min(NOISE_BLOCK, H)
        self.w = np.empty((B, R, n))
        self.v = np.zeros((B, len(self.ids), R, max(self.widths)))
        self.k0 = self.k1 = 0

    def at(self, k: int, alive: NDArray[np.bool_]) -> tuple[Array, Array]:
        """``w`` and ``v`` of step index ``k`` (0-based; called for ``k = 0, 1, ...`` in
        order, ``alive`` the runs that still need noise)."""
        if k >= self.k1:
            self.k0 = k
            self.k1 = min(k + self.w.shape[0], self.horizon)
            rows = self.k1 - k
            st = self.streams
            runs = np.nonzero(alive)[0].tolist()
            for j in runs:
                self.w[:rows, j] = st.process(j, rows)
            for q, (i, M_i) in enumerate(zip(self.ids, self.widths, strict=True)):
                v_q = self.v[:rows, q]                 # runs side by side: fewer cache lines
                for j in runs:
                    v_q[:, j, :M_i] = st.measurement(j, i, rows)
        return self.w[k - self.k0], self.v[k - self.k0]


@dataclass
class _TaskArrays:
    """One task's network in the batched form of the sensor step.

    ``idx`` its members' positions in the sorted sensor ids; ``CT`` (Nm, 1, n, M_max) and
    ``GT`` (Nm, M_max, n) the members' ``C_i^T`` and ``G_i^T``, zero-padded, and ``ACT``
    (Nm, n, n + M_max) ``[A^T, C_i^T]``; ``WL`` the lossless consensus of a step, ``W^L``
    with ``W = I - alpha L`` (``None``: one member).
    """

    idx: NDArray[np.int64]
    #: ``idx`` as a slice where the members' positions are consecutive (a view, not a copy)
    at: NDArray[np.int64] | slice
    #: The reporting sensor's index among the members
    rep: int
    CT: Array
    GT: Array
    ACT: Array
    WL: Array | None


def _task_arrays(sc: Scenario, pos: dict[int, int]) -> list[_TaskArrays]:
    Mmax = max(s.C.shape[0] for s in sc.sensors.values())
    out = []
    for task in sc.tasks:
        net = task.network
        Nm = net.size
        CT = np.zeros((Nm, 1, sc.n, Mmax))
        GT = np.zeros((Nm, Mmax, sc.n))
        for a, i in enumerate(net.members):
            M_i = sc.sensors[i].C.shape[0]
            CT[a, 0, :, :M_i] = sc.sensors[i].C.T
            GT[a, :M_i, :] = net.gains[i].T
        WL = None
        if Nm > 1:
            WL = np.linalg.matrix_power(np.eye(Nm) - net.alpha * net.laplacian, net.L)
        ACT = np.concatenate([np.broadcast_to(sc.A.T, (Nm, sc.n, sc.n)), CT[:, 0]], axis=2)
        idx = np.array([pos[i] for i in net.members])
        out.append(_TaskArrays(idx=idx, at=_as_slice(idx), rep=net.members.index(net.reporting),
                               CT=CT, GT=GT, ACT=ACT, WL=WL))
    return out


def _as_slice(idx: NDArray[np.int64]) -> NDArray[np.int64] | slice:
    """``idx`` as a slice if it is a run of consecutive positions, else ``idx``."""
    if idx.size and np.array_equal(idx, np.arange(idx[0], idx[0] + idx.size)):
        return slice(int(idx[0]), int(idx[0]) + idx.size)
    return idx


def _dot(x: Array, m: Array) -> Array:
    """``x @ m`` for ``x`` (..., k) and ``m`` (..., k, j), broadcast: (..., j).

    :func:`numpy.einsum`'s own loops, which sum every element over ``k`` in the same order
    whatever the other axes hold, so a run's numbers do not depend on the other runs in its
    batch. A BLAS product (``@``) does: it picks its kernel by shape (``gemv`` for one row,
    edge kernels for the last rows of a block), which would make a run depend on the chunk it
    was computed in (``tests/test_montecarlo_chunks.py`` checks that none does).
    """
    return _einsum('...k,...kj->...j', x, m)


def _member_dot(xt: Array, m: Array) -> Array:
    """``x[a] @ m[a]`` of every member ``a``, laid out with the runs last: ``xt`` (Nm, k, R),
    C-contiguous (:func:`_runs_last`), and ``m`` (Nm, k, j), or (k, j) for every member
    -> (Nm, j, R), C-contiguous.

    The sums of :func:`_dot`, element by element (over ``k`` in order, a product and an add
    at a time), with the runs as :func:`numpy.einsum`'s innermost loop: for a short ``j``
    (the ``n + M`` columns of ``[A^T, C_i^T]``) several times faster than ``_dot``, whose
    inner loop runs over ``j``. The runs must be ``xt``'s contiguous last axis: laid out
    otherwise, einsum may pick a loop over ``k`` that sums in another order.
    ``tests/test_montecarlo_chunks.py`` holds it to the same numbers in every batch.
    """
    return _einsum('akr,akj->ajr' if m.ndim == 3 else 'akr,kj->ajr', xt, m)


def _runs_last(x: Array) -> Array:
    """``x`` (Nm, R, k) laid out (Nm, k, R), C-contiguous."""
    return x.transpose(0, 2, 1).copy()           # the methods: no Python-level wrapper


def _run_dot(x: Array, m_r: Array) -> Array:
    """``x[..., r, :] @ m[r]`` of every run ``r``: ``x`` (..., R, k) and ``m`` given as
    ``m_r`` (k, j, R) -> (..., R, j), C-contiguous.

    As :func:`_member_dot`: the sums of :func:`_dot` with the runs as the innermost loop.
    """
    xt = np.ascontiguousarray(x.swapaxes(-1, -2))
    return np.ascontiguousarray(_einsum('...kr,kjr->...jr', xt, m_r).swapaxes(-1, -2))


def _norm(x: Array, out: Array | None = None) -> Array:
    """``||x||`` over the last axis, as ``sqrt(x . x)`` by :func:`numpy.einsum` (the same in
    every batch, as :func:`_dot`), into ``out`` if given."""
    return np.sqrt(_einsum('...k,...k->...', x, x), out=out)


class _TaskRows:
    """The per-run rows of the task tables for the runs' current tasks (runs ``r``).

    ``e_idx`` 0-based task of each run; ``rep`` its reporting sensor's position; ``DT``
    ``D^T`` (n, dmax, R: for :func:`_run_dot`) and ``c`` (R, dmax) its target area,
    ``radius``, ``dwell``; ``sensors`` the positions of the sensors in some run's network,
    ``in_net`` (sensors, R) whether ``sensors[q]`` is in run ``r``'s, ``None`` if all are in
    every run's (the runs share one task); ``tstart_max`` the latest start of a current
    task; ``ref_row``, ``ref_last`` (R,) where each run's rows of the per-step reference
    table start (less the task's start step) and end. Valid until a run switches.
    """

    def __init__(self, eta: NDArray[np.int64], tstart: NDArray[np.int64],
                 rep_idx: NDArray[np.int64], DT_pad: Array, c_pad: Array, radius: Array,
                 dwell: NDArray[np.int64], member: NDArray[np.bool_], Tmax: int) -> None:
        self.e_idx = eta - 1
        # Row of the reference table at step t: min(ref_row + t, ref_last).
        self.ref_last = self.e_idx * (Tmax + 1) + Tmax
        self.ref_row = self.ref_last - Tmax - tstart
        self.rep = rep_idx[self.e_idx]
        self.DT = np.ascontiguousarray(DT_pad[self.e_idx].transpose(1, 2, 0))
        self.c = c_pad[self.e_idx]
        self.radius = radius[self.e_idx]
        self.dwell = dwell[self.e_idx]
        in_net = member[self.e_idx].T                              # (Nt, R)
        self.sensors = np.nonzero(in_net.any(axis=1))[0]
        self.sensors_at = _as_slice(self.sensors)
        #: The one task of every run (0-based), ``None`` if the runs are in several
        self.single = int(self.e_idx[0]) if bool(np.all(self.e_idx == self.e_idx[0])) else None
        #: ``D^T`` (n, dmax) of the one task, C-contiguous (the sums of _run_dot by _dot)
        self.DT_one = None if self.single is None else np.ascontiguousarray(DT_pad[self.single])
        in_net = in_net[self.sensors]
        self.in_net = None if in_net.all() else in_net
        self.tstart_max = int(tstart.max())


def run_montecarlo(scenario: Scenario, runs: int, *, seed: int = 1, bounds: str = 'tight',
                   horizon: int | None = None, record_xhat: bool = False,
                   switching: bool = True,
                   progress: Callable[[int, int], None] | None = None,
                   loss: LossModel | None = None,
                   window: int = DEFAULT_WINDOW,
                   coefficients: Sequence[TightCoefficients] | None = None) -> MonteCarloResult:
    """Run ``runs`` realisations (seeds ``seed .. seed + runs - 1``) of the scenario.

    Every array of run ``j`` is the same, bit for bit, as run 0 of ``run_montecarlo(scenario,
    1, seed=seed + j, loss=loss.for_run(j))`` (lossless; see the module docstring for loss):
    the arithmetic is element-wise per run, so :func:`run_montecarlo_chunked` can split an
    experiment into chunks of runs without changing a bit.

    Parameters
    ----------
    record_xhat
        Also keep every sensor's estimate, (steps, N_all, runs, n) (memory-hungry).
    switching
        ``False`` keeps every run in task 1 (the trigger is evaluated but never acted on), for
        the paper's comparison over a fixed window of task 1.
    progress
        Called as ``progress(step, horizon)`` every 50 steps.
    loss
        Emulated message loss (:mod:`dsn_core.loss`); run ``j`` uses ``loss.for_run(j)``.
        ``None``: lossless rounds with ``alpha`` (unchanged).
    window
        ``K`` of the realised-pattern recursion (steps, SPEC 5.6).
    coefficients
        The tasks' :func:`~dsn_core.bounds.tight_coefficients` ``(scenario, eta,
        max_steps=horizon)``, in task order, if the caller has them (a chunked experiment
        computes them once, :func:`run_montecarlo_chunked`); ``None``: computed here. Unused
        with ``bounds='paper'``.
    """
    if bounds not in BOUND_MODES:
        raise DsnCoreError(f'bounds must be one of {list(BOUND_MODES)}, got {bounds!r}')
    if runs < 1:
        raise DsnCoreError(f'runs must be >= 1, got {runs}')
    window = check_window(window)
    sc = scenario
    H = sc.horizon if horizon is None else horizon
    n, p, d = sc.n, sc.p, len(sc.tasks)
    ids = sorted(sc.sensors)
    pos = {i: k for k, i in enumerate(ids)}
    Nt = len(ids)
    R = runs
    seeds = [seed + j for j in range(R)]
    ar = np.arange(R)
    # p = 0 loses nothing (u >= 0 always): the lossless engine is the same run, and faster.
    lossy = loss is not None and loss.probability > 0
    loss_seeds = (None if loss is None or not lossy else
                  np.array([loss.for_run(j).seed for j in range(R)], dtype=np.uint64))

    # Noise, drawn per run from the named streams (identical to the reference loop).
    noise = _Noise(sc, seeds, H)
    XH = noise.xhat1
    X = np.tile(sc.x1, (R, 1))
    nets = _task_arrays(sc, pos)

    # Per-task constant tables.
    Tmax = max(t.reference.length for t in sc.tasks)
    r_pad = np.zeros((d, Tmax + 1, n))
    u_pad = np.zeros((d, Tmax + 1, p))
    dmax = max(t.D.shape[0] for t in sc.tasks)
    DT_pad = np.zeros((d, n, dmax))
    c_pad = np.zeros((d, dmax))
    for k, task in enumerate(sc.tasks):
        T = task.reference.length
        r_pad[k, :T] = task.reference.r
        r_pad[k, T:] = task.reference.r[-1]
        u_pad[k, :T] = task.reference.u
        DT_pad[k, :, :task.D.shape[0]] = task.D.T
        c_pad[k, :task.D.shape[0]] = task.center
    radius = np.array([t.radius for t in sc.tasks])
    dwell = np.array([t.dwell for t in sc.tasks])
    rep_idx = np.array([pos[t.network.reporting] for t in sc.tasks])
    # One row per task and local step m (task k's rows from k (Tmax + 1)): r(m), u(m) and
    # g_c = ||D r(m) - c||, the trigger's distance of the reference (the same sums as the
    # runs' own: _run_dot and _norm, element by element).
    ref_3d = np.empty((d, Tmax + 1, n + p + 1))
    ref_3d[:, :, :n], ref_3d[:, :, n:n + p] = r_pad, u_pad
    for k in range(d):
        DT_k = np.ascontiguousarray(np.broadcast_to(DT_pad[k][:, :, None], (n, dmax, Tmax + 1)))
        ref_3d[k, :, n + p] = _norm(_run_dot(r_pad[k], DT_k) - c_pad[k])
    ref_tab = ref_3d.reshape(d * (Tmax + 1), n + p + 1)
    member = np.zeros((d, Nt), dtype=bool)
    for k, task in enumerate(sc.tasks):
        for i in task.network.members:
            member[k, pos[i]] = True
    K_T = sc.K.T
    A_T, B_T = sc.A.T, sc.B.T
    consecutive = sc.dwell_mode == 'consecutive'

    # Bound tables.
    if bounds == 'paper':
        ctrl = paper_controller_parameters(sc)
        pp = [paper_task_parameters(sc, k + 1, ctrl) for k in range(d)]
        a_coef = np.array([(1 + 4 * q.gamma ** 2) * t.network.size * q.lam_max_P / q.lam_min_P
                           for q, t in zip(pp, sc.tasks, strict=True)])
        varpi = np.array([q.varpi for q in pp])
        b_scale = np.array([q.q_eta / (1 - q.varpi) / q.lam_min_P for q in pp])
        Dn = np.array([q.D_norm for q in pp])
        he0 = np.full(R, sc.q_x)
        hc_sw = np.full(R, sc.q_r)
        hc0 = np.full(R, sc.q_r)
        acc = np.zeros(R)
        he_prev = np.zeros(R)
    else:
        coefs = (_coefficients(sc, H) if coefficients is None else list(coefficients))
        if len(coefs) != d:
            raise DsnCoreError(f'coefficients: one per task ({d}), got {len(coefs)}')
        Kmax = max(c.length for c in coefs)
        Nmax = max(t.network.size for t in sc.tasks)

        def tab(kind: str) -> Array:
            """(d, Kmax, Nmax + 4) of coefficient ``kind``: ``e`` of every member (zero rows
            beyond a network's size), then ``c``, ``De_s``, ``Dc``, ``e_s``."""
            cols = []
            for c in coefs:
                e = getattr(c, kind)['e']
                e = np.vstack([e, np.zeros((Nmax - e.shape[0], e.shape[1]))])
                cols.append(np.vstack([e] + [getattr(c, kind)[name][None] for name in
                                             ('c', 'De_s', 'Dc', 'e_s')]))
            return _pad_last(cols, Kmax).transpose(0, 2, 1).copy()

        # (d, Kmax, 3, Nmax + 4): the a, b, g coefficients of a task and local step.
        T_abg = np.stack([tab('a'), tab('b'), tab('g')], axis=2)
        eps0 = np.full(R, math.sqrt(sc.task(1).network.size) * sc.q_x)
        c0 = np.full(R, sc.q_r)
    realised = _Realised(sc, R, window) if lossy and bounds != 'paper' else None
    if realised is not None:
        realised.enter(0, ar, eps0, c0)
    rec_gain = np.full((H, R), np.nan) if realised is not None else None

    eta = np.ones(R, dtype=np.int64)
    tstart = np.ones(R, dtype=np.int64)
    count = np.zeros(R, dtype=np.int64)
    alive = np.ones(R, dtype=bool)
    switch_times = np.full((R, d), -1, dtype=np.int64)

    # The recorded rows: a step's row is written whole while every run is alive, NaN where a
    # run has ended from the first step that is not (so no page is touched for the steps past
    # the longest run, up to two thirds of the horizon on the shipped scenarios).
    rec = np.empty((len(_RECORDED), H, R))
    rec_eta = np.zeros((H, R), dtype=np.int64)
    rec_x = np.empty((H, R, n))
    rec_u = np.empty((H, R, p))
    rec_xhat = np.empty((H, Nt, R, n)) if record_xhat else None

    # What depends only on the runs' tasks (eta, tstart): gathered again after a switch.
    tasks: _TaskRows | None = None
    # The tight bounds once every run is past its task's last coefficient step: then they
    # are the same each step until a switch (lossless only: under loss they are overridden);
    # hbar_e, hbar_c, h_e, h_c, e_s and, stacked, rows 3-6 of the recorded row.
    saturated: tuple[Array, Array, Array, Array, Array, Array] | None = None
    last_k = 0
    n_alive = R
    for k in range(H):
        if n_alive == 0:
            break
        last_k = k
        t = k + 1
        if progress is not None and k % 50 == 0:
            progress(k, H)
        every = n_alive == R
        if tasks is None:
            tasks = _TaskRows(eta, tstart, rep_idx, DT_pad, c_pad, radius, dwell, member,
                              Tmax)
        e_idx = tasks.e_idx
        ref = ref_tab.take(np.minimum(tasks.ref_row + t, tasks.ref_last), axis=0)
        rr, ur = ref[:, :n], ref[:, n:n + p]
        xs = XH[tasks.rep, ar] if tasks.single is None else XH[rep_idx[tasks.single]].copy()
        sat_rows: Array | None = None
        if bounds == 'paper':
            m = t - tstart
            first = eta == 1
            j = np.where(first, m - 1, m)
            start = m == 0
            acc = np.where(start, 0.0, (ctrl.BK_norm * he_prev + sc.q_w) ** 2 + ctrl.lam * acc)
            he = np.where(start, he0, np.sqrt(a_coef[e_idx] * varpi[e_idx] ** np.maximum(j, 0)
                                              * he0 ** 2 + b_scale[e_idx]
                                              * (1 - varpi[e_idx] ** np.maximum(j, 0))))
            hc = np.where(start, hc_sw, np.sqrt(ctrl.lam_max / ctrl.lam_min * ctrl.lam ** m
                                                * hc0 ** 2 + ctrl.beta / ctrl.lam_min * acc))
            he_prev = he
            hbar_e, hbar_c = he, hc
            h_e, h_c, e_s = Dn[e_idx] * he, Dn[e_idx] * hc, he
        elif saturated is not None:
            hbar_e, hbar_c, h_e, h_c, e_s, sat_rows = saturated
        else:
            kk = np.minimum(t - tstart, Kmax - 1)
            abg = T_abg[e_idx, kk]                                 # (R, 3, Nmax + 4)
            vals = abg[:, 0] * eps0[:, None] + abg[:, 1] * c0[:, None] + abg[:, 2]
            hbar_e = np.max(vals[:, :Nmax], axis=1)
            hbar_c, h_e, h_c, e_s = (vals[:, Nmax + q] for q in range(4))
            if realised is None and t - tasks.tstart_max >= Kmax - 1:
                saturated = (hbar_e, hbar_c, h_e, h_c, e_s,
                             np.stack([h_e, h_c, hbar_e, hbar_c]))
            if realised is not None:                               # overridden in place
                hbar_c, h_e, h_c, e_s = (a.copy() for a in (hbar_c, h_e, h_c, e_s))
            if realised is not None and rec_gain is not None:
                realised.override(hbar_e, hbar_c, h_e, h_c, e_s, rec_gain[k])
        # This step's recorded row (into rec directly while every run is alive).
        row = rec[:, k] if every else np.empty((len(_RECORDED), R))
        f = row[2]
        x_f = X if bounds == 'oracle' else xs
        D_x = (_run_dot(x_f, tasks.DT) if tasks.DT_one is None else _dot(x_f, tasks.DT_one))
        if bounds == 'oracle':
            _norm(D_x - tasks.c, out=f)
        else:                                                      # g_e, g_c
            np.minimum(h_e + _norm(D_x - tasks.c), h_c + ref[:, n + p], out=f)
        hit = f <= tasks.radius
        count = np.where(hit, count + 1, 0 if consecutive else count)
        # Record (pre-switch view, as the reference loop does).
        err = _norm(XH[tasks.sensors_at] - X[None])                # (sensors, R)
        if tasks.in_net is not None:
            err = np.where(tasks.in_net, err, -np.inf)
        err.max(axis=0, out=row[0])
        _norm(X - rr, out=row[1])
        if sat_rows is None:
            row[3], row[4], row[5], row[6] = h_e, h_c, hbar_e, hbar_c
        else:
            row[3:] = sat_rows
        if every:
            rec_eta[k] = eta
            rec_x[k] = X
        else:
            rec[:, k] = np.nan
            rec[:, k, alive] = row[:, alive]
            rec_eta[k, alive] = eta[alive]
            rec_x[k] = np.nan
            rec_x[k, alive] = X[alive]
        if rec_xhat is not None:
            rec_xhat[k] = np.nan
            for q in range(Nt):
                s_q = alive & member[e_idx, q]
                rec_xhat[k, q, s_q] = XH[q, s_q]
        live = alive
        # Accomplishment and switching.
        acc_mask = count >= tasks.dwell
        if not every:
            acc_mask &= live
        if switching and acc_mask.any():
            switch_times[acc_mask, e_idx[acc_mask]] = t
            fin = acc_mask & (eta == d)
            sw = acc_mask & (eta < d)
            if sw.any():
                new_idx = eta[sw]                       # 0-based index of the next task
                r_new = r_pad[new_idx, 0]
                jump = _norm(r_new - rr[sw])
                if bounds == 'paper':
                    he0[sw] = hbar_e[sw]
                    hc_sw[sw] = hbar_c[sw]
                    hc0[sw] = hbar_c[sw] + jump
                else:
                    eps0[sw] = e_s[sw]
                    c0[sw] = hbar_c[sw] + jump
                runs_sw = np.nonzero(sw)[0]
                if realised is not None:
                    realised.leave(runs_sw)
                    for q in np.unique(new_idx):
                        to_q = runs_sw[new_idx == q]
                        realised.enter(int(q), to_q, eps0[to_q], c0[to_q])
                for q in range(Nt):
                    to = runs_sw[member[new_idx, q]]
                    XH[q, to] = xs[to]
                eta[sw] += 1
                tstart[sw] = t
                count[sw] = 0
                tasks = saturated = None
                rr = rr.copy()
                ur = ur.copy()
                rr[sw] = r_new
                ur[sw] = u_pad[new_idx, 0]
            alive = alive & ~fin
            n_alive = int(np.count_nonzero(alive))
            if realised is not None:
                realised.leave(np.nonzero(fin)[0])
        # The robot's control: u_hat of the reporting member when every run is in one task
        # and none switched (the same sums), else from xs.
        u_full: Array | None = None
        # Sensor updates and consensus, per task.
        w_k, v_k = noise.at(k, alive)
        if tasks is not None and tasks.single is not None and n_alive == R:
            groups = [(tasks.single, True)]
        else:
            in_task = np.bincount(eta[alive], minlength=d + 1)
            groups = [(q, bool(in_task[q + 1] == R)) for q in range(d) if in_task[q + 1]]
            u_full = _dot(xs - rr, K_T) + ur
        for q_task, everyone in groups:
            runs_q = ar if everyone else np.nonzero(alive & (eta == q_task + 1))[0]
            net = sc.tasks[q_task].network
            ta = nets[q_task]
            if everyone:
                Xm = XH[ta.at]                                     # (Nm, R, n)
                V = v_k[ta.at]                                     # (Nm, R, M_max)
                Xr, rq, uq = X, rr, ur
            else:
                Xm = XH[ta.idx[:, None], runs_q[None, :]]          # (Nm, Rq, n)
                V = v_k[ta.idx[:, None], runs_q[None, :]]
                Xr, rq, uq = X[runs_q], rr[runs_q], ur[runs_q]
            # Algorithm 2 for every member at once: A x_hat + B u_hat + G_i (y_i - C_i x_hat).
            y = _dot(Xr, ta.CT) + V
            u_hat = _dot(Xm - rq, K_T) + uq
            if u_full is None:
                u_full = u_hat[ta.rep]
            # Laid out (Nm, columns, runs) from here (_member_dot).
            XAC = _member_dot(_runs_last(Xm), ta.ACT)              # [A x_hat; C_i x_hat]
            innov = np.subtract(y.swapaxes(1, 2), XAC[:, n:],
                                out=np.empty((y.shape[0], y.shape[2], y.shape[1])))
            # B u_hat: _dot sums the p terms with einsum's reduction loop over them (pairwise
            # for p > 2); up to 2 terms every order gives the same sum.
            BU = (_member_dot(_runs_last(u_hat), B_T) if p <= 2
                  else _runs_last(_dot(u_hat, B_T)))
            Xt = XAC[:, :n] + BU + _member_dot(innov, ta.GT)
            Xm = Xt.swapaxes(1, 2)                                 # (Nm, Rq, n), a view
            if ta.WL is not None and loss_seeds is None:
                # sum_b W^L_ab x_b, b in order (element-wise in any layout)
                Xm = _einsum('ab,b...->a...', ta.WL, Xt).swapaxes(1, 2)
            elif net.size > 1 and loss is not None and loss_seeds is not None:
                masks = emulated_masks(net, loss_seeds[runs_q], t, loss.probability)
                Wr = round_matrices(net, masks)                     # (Rq, L, Nm, Nm)
                Xb = np.ascontiguousarray(Xm).transpose(1, 0, 2)   # (Rq, Nm, n)
                for rnd in range(net.L):
                    Xb = Wr[:, rnd] @ Xb
                Xm = Xb.transpose(1, 0, 2)
                if realised is not None:
                    realised.push(q_task, runs_q, step_product(Wr), lost_any(net, masks))
            elif realised is not None:                             # one member: nothing lost
                realised.push(q_task, runs_q, np.ones((runs_q.size, 1, 1)),
                              np.zeros(runs_q.size, dtype=bool))
            if everyone:
                XH[ta.at] = Xm
            else:
                XH[ta.idx[:, None], runs_q[None, :]] = Xm
        assert u_full is not None
        if every:
            rec_u[k] = u_full
        else:
            rec_u[k] = np.nan
            rec_u[k, live] = u_full[live]
        # Plant.
        if n_alive == R:
            X = _dot(X, A_T) + _dot(u_full, B_T) + w_k
        else:
            a_runs = np.nonzero(alive)[0]
            X[a_runs] = _dot(X[a_runs], A_T) + _dot(u_full[a_runs], B_T) + w_k[a_runs]
    used = last_k + 1
    if progress is not None:
        progress(used, used)
    complete = np.all(switch_times >= 0, axis=1)
    steps = np.count_nonzero(rec_eta[:used], axis=0).astype(np.int64)  # alive: eta >= 1
    return MonteCarloResult(
        scenario=sc, seeds=seeds, bounds=bounds,
        **{name: rec[q, :used] for q, name in enumerate(_RECORDED)},
        eta=rec_eta[:used], x=rec_x[:used], u=rec_u[:used], switch_times=switch_times,
        complete=complete, steps=steps,
        xhat=None if rec_xhat is None else rec_xhat[:used], loss=loss,
        window_gain=None if rec_gain is None else rec_gain[:used], window=window)


def _coefficients(scenario: Scenario, horizon: int) -> list[TightCoefficients]:
    """Every task's tight coefficients for a run of ``horizon`` steps, in task order."""
    return [tight_coefficients(scenario, k + 1, max_steps=horizon)
            for k in range(len(scenario.tasks))]


def error_over_bound(err: Array, bound: Array) -> float | None:
    """``max err / bound`` over the entries where both are numbers and ``bound > 0``
    (``None`` if there is none): how close the errors came to their certified bounds."""
    with np.errstate(invalid='ignore', divide='ignore'):
        ok = ~np.isnan(err) & ~np.isnan(bound) & (bound > 0)
        return float(np.max(err[ok] / bound[ok])) if ok.any() else None


def max_or_none(a: float | None, b: float | None) -> float | None:
    """The larger of two :func:`error_over_bound` values, ``None`` standing for "none"."""
    return b if a is None else a if b is None else max(a, b)


#: Memory one chunk of runs may take, estimated (bytes): :func:`default_chunk` keeps to it.
CHUNK_BUDGET = 256 * 2 ** 20
#: The largest default chunk: beyond a few hundred runs the engine gets no faster per run.
MAX_DEFAULT_CHUNK = 1000


def default_chunk(scenario: Scenario, horizon: int | None = None) -> int:
    """Runs per chunk of :func:`run_montecarlo_chunked` that keep one chunk's arrays within
    :data:`CHUNK_BUDGET`: per run and step the noise (``w``, every ``v_i``, padded) and the
    recorded series (7 bounds and errors, ``eta``, ``x``, ``u``), 8 bytes each."""
    H = scenario.horizon if horizon is None else horizon
    Mmax = max(s.C.shape[0] for s in scenario.sensors.values())
    per_step = (scenario.n + len(scenario.sensors) * Mmax
                + len(_RECORDED) + 1 + scenario.n + scenario.p)
    return max(1, min(MAX_DEFAULT_CHUNK, CHUNK_BUDGET // (8 * H * per_step)))


@dataclass
class MonteCarloStats:
    """What a Monte Carlo experiment's outputs need, reduced chunk of runs by chunk of runs.

    The per-run results (``switch_times`` (runs, tasks), ``complete``, ``steps``), the metric
    series of :meth:`MonteCarloResult.metrics` (``series``, over ``t = 1 ..`` the longest run),
    the bound-violation counts, and ``sample``: every per-step array of the first runs (as a
    :class:`MonteCarloResult` of those runs, NaN-padded to the length of ``series``), which
    the one-run figures draw. Every number is the one :func:`run_montecarlo` gives for the
    whole experiment at once.
    """

    scenario: Scenario
    seed: int
    bounds: str
    switch_times: NDArray[np.int64]
    complete: NDArray[np.bool_]
    steps: NDArray[np.int64]
    series: dict[str, NDArray[Any]]
    violation_counts: dict[str, int]
    #: :func:`error_over_bound` of ``estimation`` (``est_error / hbar_e``) and ``tracking``
    #: (``track_error / hbar_c``) over every step, and over the steps ``t >= 2``: at ``t = 1``
    #: the tracking bound is ``q_r = ||x(1) - r(1)||`` itself, a ratio of 1 by construction.
    max_error_over_bound: dict[str, float | None]
    max_error_over_bound_after_t1: dict[str, float | None]
    #: Steps (over all runs) whose tracking bound ``h_c`` was not finite (no certificate).
    uncertified_steps: int
    sample: MonteCarloResult
    chunk: int
    loss: LossModel | None = None
    window: int = DEFAULT_WINDOW

    @property
    def runs(self) -> int:
        """Number of runs."""
        return int(self.complete.size)

    @property
    def seeds(self) -> list[int]:
        """The runs' seeds, ``seed + j``."""
        return list(range(self.seed, self.seed + self.runs))

    def violations(self) -> dict[str, int]:
        """Steps (over all runs) where an error exceeded its bound."""
        return dict(self.violation_counts)

    def metrics(self) -> dict[str, NDArray[Any]]:
        """The metric series (:meth:`MonteCarloResult.metrics`)."""
        return dict(self.series)


def _take_runs(mc: MonteCarloResult, count: int) -> MonteCarloResult:
    """The first ``count`` runs of ``mc`` (copies)."""
    def cut(a: Any, axis: int = 1) -> Any:
        return None if a is None else np.take(a, np.arange(count), axis=axis)

    return MonteCarloResult(
        scenario=mc.scenario, seeds=mc.seeds[:count], bounds=mc.bounds,
        **{name: cut(getattr(mc, name)) for name in _RECORDED},
        eta=cut(mc.eta), x=cut(mc.x), u=cut(mc.u), switch_times=mc.switch_times[:count].copy(),
        complete=mc.complete[:count].copy(), steps=mc.steps[:count].copy(),
        xhat=cut(mc.xhat, 2), loss=mc.loss, window_gain=cut(mc.window_gain),
        window=mc.window)


def _join_runs(parts: list[MonteCarloResult], length: int,
               loss: LossModel | None) -> MonteCarloResult:
    """``parts`` side by side (runs in order), every step axis NaN-padded (``eta`` 0) to
    ``length``."""
    def join(name: str, run_axis: int = 1) -> Any:
        arrs = [getattr(p, name) for p in parts]
        if arrs[0] is None:
            return None
        fill = 0 if name == 'eta' else np.nan
        out = []
        for a in arrs:
            pad = np.full((length - a.shape[0],) + a.shape[1:], fill, dtype=a.dtype)
            out.append(np.concatenate([a, pad]))
        return np.concatenate(out, axis=run_axis)

    first = parts[0]
    return MonteCarloResult(
        scenario=first.scenario, seeds=[s for p in parts for s in p.seeds], bounds=first.bounds,
        **{name: join(name) for name in _RECORDED},
        eta=join('eta'), x=join('x'), u=join('u'),
        switch_times=np.concatenate([p.switch_times for p in parts]),
        complete=np.concatenate([p.complete for p in parts]),
        steps=np.concatenate([p.steps for p in parts]),
        xhat=join('xhat', 2), loss=loss, window_gain=join('window_gain'),
        window=first.window)


class _Spool:
    """Per-step, per-run series written to disk chunk by chunk, read back a block of steps at
    a time across every chunk, for the statistics that need all runs of a step at once (the
    means over runs: the sum's rounding depends on every term, so it cannot be streamed)."""

    def __init__(self, directory: Path, name: str) -> None:
        self.directory = directory
        self.name = name
        self.parts: list[tuple[Path, int, int]] = []        # (file, steps, runs)

    def write(self, a: Array) -> None:
        path = self.directory / f'{self.name}.{len(self.parts)}.f8'
        np.ascontiguousarray(a, dtype=np.float64).tofile(path)
        self.parts.append((path, a.shape[0], a.shape[1]))

    def rows(self, k0: int, k1: int) -> Array:
        """Steps ``k0 .. k1 - 1`` of every run, (k1 - k0, runs), NaN past a chunk's end."""
        runs = sum(r for _, _, r in self.parts)
        out = np.full((k1 - k0, runs), np.nan)
        col = 0
        for path, steps, r in self.parts:
            hi = min(k1, steps)
            if hi > k0:
                out[:hi - k0, col:col + r] = np.fromfile(
                    path, dtype=np.float64, count=(hi - k0) * r,
                    offset=k0 * r * 8).reshape(hi - k0, r)
            col += r
        return out


def montecarlo_chunks(scenario: Scenario, runs: int, *, chunk: int, seed: int = 1,
                      bounds: str = 'tight', horizon: int | None = None,
                      switching: bool = True,
                      progress: Callable[[int, int, int, int], None] | None = None,
                      loss: LossModel | None = None,
                      window: int = DEFAULT_WINDOW) -> Iterator[MonteCarloResult]:
    """The ``runs`` runs of an experiment as :func:`run_montecarlo` results of ``chunk`` runs
    each, in order, computed one at a time as they are asked for (so a caller that keeps
    only what it needs of each holds one chunk's arrays at a time).

    Chunk ``c`` runs ``j = c chunk .. min((c + 1) chunk, runs) - 1`` with seeds ``seed + j``
    and loss models ``loss.for_run(j)``, as one call for the whole experiment would (see
    :func:`run_montecarlo_chunked` for what is then bit for bit the same); the tight
    coefficients are computed once for every chunk. ``progress`` is called as
    ``progress(chunk_index, chunks, step, horizon)`` (0-based chunk) every 50 steps of a
    chunk and at its end. Bad ``chunk`` or ``runs``: :class:`DsnCoreError`, at the call.
    """
    if chunk < 1:
        raise DsnCoreError(f'chunk must be >= 1, got {chunk}')
    if runs < 1:
        raise DsnCoreError(f'runs must be >= 1, got {runs}')
    starts = list(range(0, runs, chunk))
    # The tight coefficients depend on the scenario and horizon only: once, for every chunk.
    coefs = (None if bounds not in BOUND_MODES or bounds == 'paper' else
             _coefficients(scenario, scenario.horizon if horizon is None else horizon))

    def each() -> Iterator[MonteCarloResult]:
        for c, j0 in enumerate(starts):
            report = None if progress is None else _chunk_progress(progress, c, len(starts))
            yield run_montecarlo(scenario, min(chunk, runs - j0), seed=seed + j0,
                                 bounds=bounds, horizon=horizon, switching=switching,
                                 progress=report,
                                 loss=None if loss is None else loss.for_run(j0),
                                 window=window, coefficients=coefs)
    return each()


def run_montecarlo_chunked(scenario: Scenario, runs: int, *, chunk: int, seed: int = 1,
                           bounds: str = 'tight', horizon: int | None = None,
                           switching: bool = True,
                           progress: Callable[[int, int, int, int], None] | None = None,
                           loss: LossModel | None = None, window: int = DEFAULT_WINDOW,
                           samples: int = 1, spool: Path | None = None) -> MonteCarloStats:
    """:func:`run_montecarlo` in chunks of ``chunk`` runs, keeping only what the outputs need.

    Chunk ``c`` runs ``j = c chunk .. min((c + 1) chunk, runs) - 1`` with seeds ``seed + j``
    and loss models ``loss.for_run(j)``, as the whole experiment would; the engine's numbers
    of a run do not depend on the other runs of its batch, so every output is the same, bit
    for bit, as from one :func:`run_montecarlo` call (with ``loss``, the realised-pattern
    bounds of SPEC 5.6 are batched through BLAS products and agree to rounding). Memory: one
    chunk's arrays (:func:`default_chunk`) and the per-run results; the two series the means
    over runs need (``track_error``, ``f``) go to files in ``spool`` (default: a temporary
    directory, removed at the end), 8 bytes per run and step each.

    Parameters
    ----------
    chunk
        Runs per chunk, >= 1.
    progress
        Called as ``progress(chunk_index, chunks, step, horizon)`` (0-based chunk) every 50
        steps of a chunk and at its end.
    samples
        Runs whose per-step arrays are kept whole (:attr:`MonteCarloStats.sample`), >= 1.
    """
    if samples < 1:
        raise DsnCoreError(f'samples must be >= 1, got {samples}')
    chunks = montecarlo_chunks(scenario, runs, chunk=chunk, seed=seed, bounds=bounds,
                               horizon=horizon, switching=switching, progress=progress,
                               loss=loss, window=window)
    with tempfile.TemporaryDirectory(prefix='dsn_mc_', dir=spool) as tmp:
        spools = {name: _Spool(Path(tmp), name) for name in ('track_error', 'f')}
        mu: Array = np.zeros(0)
        tau: Array = np.zeros(0)
        f_max: Array = np.zeros(0)
        active: NDArray[np.int64] = np.zeros(0, dtype=np.int64)
        viol = {'estimation': 0, 'tracking': 0}
        ratio: dict[str, float | None] = {'estimation': None, 'tracking': None}
        ratio_t2: dict[str, float | None] = {'estimation': None, 'tracking': None}
        uncertified = 0
        parts: list[MonteCarloResult] = []
        st, done, steps = [], [], []
        for mc in chunks:
            met = mc.metrics()
            mu, tau, f_max = (_fmax_grow(a, met[k]) for a, k in
                              ((mu, 'mu'), (tau, 'tau'), (f_max, 'f_max')))
            active = _add_grow(active, met['runs_active'])
            for kind, count in mc.violations().items():
                viol[kind] += count
            ratio = _ratios(mc, ratio, 0)
            ratio_t2 = _ratios(mc, ratio_t2, 1)
            uncertified += int(np.sum(np.isinf(mc.h_c)))
            for name, sp in spools.items():
                sp.write(getattr(mc, name))
            have = sum(p.runs for p in parts)
            if have < samples:
                parts.append(_take_runs(mc, min(samples - have, mc.runs)))
            st.append(mc.switch_times)
            done.append(mc.complete)
            steps.append(mc.steps)
            del mc, met
        used = mu.size
        means = {name: _row_means(sp, used) for name, sp in spools.items()}
    series = {'t': np.arange(1, used + 1), 'mu': mu, 'tau': tau,
              'epsilon': means['track_error'], 'f_mean': means['f'], 'f_max': f_max,
              'runs_active': active}
    return MonteCarloStats(
        scenario=scenario, seed=seed, bounds=bounds, switch_times=np.concatenate(st),
        complete=np.concatenate(done), steps=np.concatenate(steps), series=series,
        violation_counts=viol, max_error_over_bound=ratio,
        max_error_over_bound_after_t1=ratio_t2, uncertified_steps=uncertified,
        sample=_join_runs(parts, used, loss), chunk=chunk, loss=loss,
        window=check_window(window))


def _ratios(mc: MonteCarloResult, acc: dict[str, float | None],
            k0: int) -> dict[str, float | None]:
    """``acc`` updated with :func:`error_over_bound` of ``mc`` from step index ``k0`` on."""
    return {'estimation': max_or_none(acc['estimation'],
                                      error_over_bound(mc.est_error[k0:], mc.hbar_e[k0:])),
            'tracking': max_or_none(acc['tracking'],
                                    error_over_bound(mc.track_error[k0:], mc.hbar_c[k0:]))}


def _chunk_progress(progress: Callable[[int, int, int, int], None], c: int,
                    chunks: int) -> Callable[[int, int], None]:
    def report(step: int, total: int) -> None:
        progress(c, chunks, step, total)
    return report


def _fmax_grow(acc: Array, new: Array) -> Array:
    """Element-wise ``fmax`` (NaN-ignoring max) of two series, the shorter one NaN-padded."""
    out = np.full(max(acc.size, new.size), np.nan)
    out[:acc.size] = acc
    out[:new.size] = np.fmax(out[:new.size], new)
    return out


def _add_grow(acc: NDArray[np.int64], new: NDArray[Any]) -> NDArray[np.int64]:
    """``acc + new``, the shorter one zero-padded."""
    out = np.zeros(max(acc.size, new.size), dtype=np.int64)
    out[:acc.size] = acc
    out[:new.size] += new
    return out


#: Values per block of steps read back from a :class:`_Spool` (32 MiB of float64).
_BLOCK_VALUES = 2 ** 22


def _row_means(sp: _Spool, used: int) -> Array:
    """``nanmean`` over all runs of every step of a spooled series (as
    :meth:`MonteCarloResult.metrics`: each step's row is summed by the same
    ``numpy.nanmean`` over the same ``runs`` values, a block of steps at a time)."""
    runs = sum(r for _, _, r in sp.parts)
    block = max(1, _BLOCK_VALUES // runs)
    out = np.empty(used)
    with np.errstate(invalid='ignore'), warnings.catch_warnings():
        warnings.simplefilter('ignore', RuntimeWarning)     # all-NaN steps after the end
        for k0 in range(0, used, block):
            k1 = min(used, k0 + block)
            out[k0:k1] = np.nanmean(sp.rows(k0, k1), axis=1)
    return out


class _Realised:
    """The realised-pattern recursions of a Monte Carlo run under loss (SPEC 5.6).

    One :class:`~dsn_core.bounds.RealisedRecursion` per task over the runs in it (each at its
    own local step). ``lost[r]``: run ``r`` lost a value at an earlier step of its task, so
    its bounds are the recursion's (before that, the precomputed coefficients hold and are
    used, as :class:`~dsn_core.bounds.TightBounds` does).
    """

    def __init__(self, scenario: Scenario, runs: int, window: int) -> None:
        self.lost = np.zeros(runs, dtype=bool)
        self.ids = [np.zeros(0, dtype=np.int64) for _ in scenario.tasks]
        self.recs = [RealisedRecursion(error_system(scenario, k + 1), task.D,
                                       independent=(k == 0), eps0=np.zeros(0),
                                       c0=np.zeros(0), q_w=scenario.q_w, q_v=scenario.q_v,
                                       window=window)
                     for k, task in enumerate(scenario.tasks)]

    def enter(self, q: int, runs: NDArray[np.int64], eps0: Array, c0: Array) -> None:
        """Runs ``runs`` start task index ``q`` (0-based) now, from ``eps0``, ``c0``."""
        if runs.size:
            self.lost[runs] = False
            self.recs[q].add(eps0, c0)
            self.ids[q] = np.concatenate([self.ids[q], runs])

    def leave(self, runs: NDArray[np.int64]) -> None:
        """Runs ``runs`` leave their task (switched, or the mission is complete)."""
        if runs.size == 0:
            return
        for q, ids in enumerate(self.ids):
            stay = ~np.isin(ids, runs)
            if not stay.all():
                self.recs[q].keep(stay)
                self.ids[q] = ids[stay]

    def push(self, q: int, runs: NDArray[np.int64], W_L: Array, lost: NDArray[np.bool_]) -> None:
        """The consensus of this step in task ``q`` for ``runs`` used ``W_L`` (Rq, N, N)."""
        where = np.full(self.lost.size, -1, dtype=np.int64)
        where[runs] = np.arange(runs.size)
        if self.ids[q].size:
            self.recs[q].push(W_L[where[self.ids[q]]])
        self.lost[runs] |= lost

    def override(self, hbar_e: Array, hbar_c: Array, h_e: Array, h_c: Array, e_s: Array,
                 gain: Array) -> None:
        """Replace the coefficient bounds of every run that lost a value in its task."""
        for ids, rec in zip(self.ids, self.recs, strict=True):
            b: BoundsBatch = rec.bounds
            sel = self.lost[ids]
            if not sel.any():
                continue
            r = ids[sel]
            hbar_e[r], hbar_c[r], h_e[r] = b.hbar_e[sel], b.hbar_c[sel], b.h_e[sel]
            h_c[r], e_s[r] = b.h_c[sel], b.e_s[sel]
            gain[r] = b.window_gain[sel]
