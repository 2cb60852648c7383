"""The reference single-run simulator (SPEC sections 3, 4 and 8) and run files.

:func:`simulate` calls the per-node functions (:class:`~dsn_core.estimator.SensorEstimator`,
:class:`~dsn_core.controller.TaskSwitchController`, :func:`~dsn_core.estimator.measure`) in the
order of the lock-step protocol the ROS nodes follow, so its numbers are bit-for-bit those of
the distributed system. Per step ``t``:

1. the robot takes ``x_hat_s(t)``, evaluates the trigger, maybe switches (sends ``M``) and
   computes ``u(t)``;
2. the plant measures ``y_i(t) = C_i x(t) + v_i(t)`` for the sensors active after the decision;
3. every recipient of ``M`` applies it, every active sensor does its local update;
4. ``L`` consensus rounds over the task's graph; the reporting sensor's ``x_hat(t+1)`` goes back;
5. the plant advances ``x(t+1) = A x(t) + B u(t) + w(t)``.

Arrays in a :class:`RunResult` are indexed by ``k = t - 1``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dsn_core import rng
from dsn_core.bounds import DEFAULT_WINDOW
from dsn_core.controller import Decision, TaskSwitchController
from dsn_core.errors import DsnCoreError, LossModelError, ReconfigurationError
from dsn_core.estimator import measure, network_round, SensorEstimator
from dsn_core.faults import Fault
from dsn_core.loss import (
    bounds_note,
    LossModel,
    MaskArray,
    ReceiptPattern,
    RecordedReceipts,
    round_slots,
)
from dsn_core.scenario import Network, Scenario

Array = NDArray[np.float64]

TRAJECTORY_FIELDS = ('t', 'x', 'xhat', 'u', 'eta', 'f', 'h_e', 'h_c', 'g_e', 'g_c', 'hbar_e',
                     'hbar_c', 'r', 'dwell', 'est_error', 'track_error', 'sensor_ids')


@dataclass
class RunResult:
    """One run: per-step arrays (``k = t - 1``) plus the switching times.

    ``xhat`` is (steps, N_all, n) over ``sensor_ids`` (ascending); entries of sensors that are
    inactive at the start of step ``t`` are NaN. ``eta`` is the task whose trigger was evaluated
    at ``t``; ``r`` its reference; ``est_error = max_{i in V_eta} ||x_hat_i - x||`` and
    ``track_error = ||x - r||`` are what the bounds ``hbar_e``, ``hbar_c`` must dominate.
    """

    scenario: Scenario
    seed: int
    bounds: str
    arrays: dict[str, Array]
    switch_times: list[int]
    mission_complete: bool
    extra: dict[str, Any] = field(default_factory=dict)
    #: The receipt masks the run used, by step (``None``: a lossless run without a pattern).
    receipts: RecordedReceipts | None = None

    @property
    def steps(self) -> int:
        """Number of steps run."""
        return int(self.arrays['t'].shape[0])

    def violations(self) -> dict[str, int]:
        """Steps where an error exceeded its bound (SPEC 5.4): a bug or an input outside
        the assumptions, never clipped."""
        a = self.arrays
        # An error that is not finite is a diverged run (stop_reason), not a violated bound.
        est, trk = a['est_error'], a['track_error']
        return {'estimation': int(np.sum(np.isfinite(est) & (est > a['hbar_e']))),
                'tracking': int(np.sum(np.isfinite(trk) & (trk > a['hbar_c'])))}

    def summary(self) -> dict[str, Any]:
        """The ``summary.json`` content."""
        a = self.arrays
        v = self.violations()
        return {
            'scenario': self.scenario.name,
            'scenario_file': self.scenario.source,
            'seed': self.seed,
            'bounds': self.bounds,
            'bounds_note': ('oracle uses the true state: simulation only, never available on a '
                            'real robot') if self.bounds == 'oracle' else None,
            'mission_complete': self.mission_complete,
            'tasks_accomplished': len(self.switch_times),
            'switch_times': list(self.switch_times),
            'steps': self.steps,
            'max_estimation_error': float(np.max(a['est_error'])),
            'max_tracking_error': float(np.max(a['track_error'])),
            'bound_violations': v['estimation'] + v['tracking'],
            'bound_violations_by_kind': v,
            **self.extra,
        }

    def write(self, out: Path) -> None:
        """Write ``summary.json`` and ``trajectory.npz`` into directory ``out`` (and
        ``receipts.npz``, :meth:`RecordedReceipts.to_arrays`, when the run has a pattern)."""
        write_run(out, self.summary(), self.arrays)
        self.write_receipts(out)

    def write_receipts(self, out: Path) -> None:
        """Write ``receipts.npz`` (:meth:`RecordedReceipts.to_arrays`) into ``out``, when the
        run has a pattern."""
        if self.receipts is not None:
            tmp = out / '.receipts.npz.tmp'
            with open(tmp, 'wb') as fh:
                np.savez_compressed(fh, **self.receipts.to_arrays())  # type: ignore[arg-type]
            tmp.replace(out / 'receipts.npz')


def write_run(out: Path, summary: dict[str, Any], arrays: dict[str, Array]) -> None:
    """Write a run's ``summary.json`` and ``trajectory.npz`` (atomically, via temp files)."""
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / '.trajectory.npz.tmp'
    with open(tmp, 'wb') as fh:
        np.savez_compressed(fh, **arrays)  # type: ignore[arg-type]
    tmp.replace(out / 'trajectory.npz')
    tmpj = out / '.summary.json.tmp'
    tmpj.write_text(json.dumps(summary, indent=2) + '\n', encoding='utf-8')
    tmpj.replace(out / 'summary.json')


def load_trajectory(path: Path) -> dict[str, Array]:
    """Read a ``trajectory.npz`` back into a dict of arrays."""
    with np.load(path) as data:
        return {k: np.array(data[k]) for k in data.files}


def trajectory_difference(got: dict[str, Array], want: dict[str, Array]) -> str | None:
    """Where two runs' trajectory arrays differ (``None``: every field of
    :data:`TRAJECTORY_FIELDS` identical in dtype, shape and every bit; NaN equals NaN, as an
    inactive sensor's ``x_hat`` is NaN in both)."""
    if set(got) != set(want) or set(got) != set(TRAJECTORY_FIELDS):
        return f'fields {sorted(set(got) ^ set(TRAJECTORY_FIELDS))} differ'
    for k in TRAJECTORY_FIELDS:
        a, b = got[k], want[k]
        if a.dtype != b.dtype or a.shape != b.shape:
            return f'{k}: {a.dtype}{a.shape} against {b.dtype}{b.shape}'
        same = np.array_equal(a, b, equal_nan=True) if a.dtype.kind == 'f' else \
            np.array_equal(a, b)
        if not same:
            where = np.argwhere(~((a == b) | (np.isnan(a) & np.isnan(b)))) \
                if a.dtype.kind == 'f' else np.argwhere(a != b)
            return f'{k} differs at {where[:5].tolist()}'
    return None


class Recorder:
    """Accumulates the per-step records of a run (used by the simulator and the ROS nodes)."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.ids = sorted(scenario.sensors)
        self.rows: dict[str, list[Any]] = {k: [] for k in TRAJECTORY_FIELDS if k != 'sensor_ids'}

    def add(self, dec: Decision, x: Array, xhat: dict[int, Array]) -> None:
        """Record step ``dec.t`` with true state ``x`` and the active sensors' ``x_hat(t)``."""
        b = dec.bounds
        self.add_row(dec.t, x, xhat, dec.u, dec.eta, dec.f, b.h_e, b.h_c, dec.g_e, dec.g_c,
                     b.hbar_e, b.hbar_c, dec.r_eval, dec.dwell_count,
                     members=dec.members or None)

    def add_row(self, t: int, x: Array, xhat: dict[int, Array], u: Array, eta: int, f: float,
                h_e: float, h_c: float, g_e: float, g_c: float, hbar_e: float, hbar_c: float,
                r: Array, dwell: int, *, members: Sequence[int] | None = None) -> None:
        """Record step ``t`` from its parts (what the ROS recorder receives as messages).

        ``xhat`` maps sensor id to ``x_hat_i(t)`` and holds every member of the network in
        force (``members``; default: task ``eta``'s network) — other entries are ignored, the
        trajectory has NaN for them. A member missing from ``xhat`` (an estimate a crashed
        sensor never sent, :mod:`dsn_bag.rows`) is NaN and left out of ``est_error``.
        """
        sc = self.scenario
        n = sc.n
        if members is None:
            members = sc.task(eta).network.members
        X = np.full((len(self.ids), n), np.nan)
        for k, i in enumerate(self.ids):
            if i in members and i in xhat:
                X[k] = xhat[i]
        rw = self.rows
        rw['t'].append(t)
        rw['x'].append(np.array(x))
        rw['xhat'].append(X)
        rw['u'].append(np.array(u))
        rw['eta'].append(eta)
        rw['f'].append(f)
        rw['h_e'].append(h_e)
        rw['h_c'].append(h_c)
        rw['g_e'].append(g_e)
        rw['g_c'].append(g_c)
        rw['hbar_e'].append(hbar_e)
        rw['hbar_c'].append(hbar_c)
        rw['r'].append(np.array(r))
        rw['dwell'].append(dwell)
        rw['est_error'].append(max(float(np.linalg.norm(xhat[i] - x)) for i in members
                                   if i in xhat))
        rw['track_error'].append(float(np.linalg.norm(x - r)))

    def arrays(self) -> dict[str, Array]:
        """The records as arrays (``trajectory.npz`` layout)."""
        out: dict[str, Array] = {}
        n = self.scenario.n
        p = self.scenario.p
        empty = {'x': (0, n), 'xhat': (0, len(self.ids), n), 'u': (0, p), 'r': (0, n)}
        for k, v in self.rows.items():
            if not v and k in empty:
                out[k] = np.zeros(empty[k])
            else:
                dtype = np.int64 if k in ('t', 'eta', 'dwell') else np.float64
                out[k] = np.array(v, dtype=dtype)
        out['sensor_ids'] = np.array(self.ids, dtype=np.int64)
        return out


def simulate(scenario: Scenario, seed: int, *, bounds: str = 'tight',
             horizon: int | None = None, noise: rng.NoiseTrace | None = None,
             receipts: ReceiptPattern | None = None, window: int = DEFAULT_WINDOW,
             faults: Sequence[Fault] = ()) -> RunResult:
    """Run the method once, node function by node function (the reference loop).

    Parameters
    ----------
    scenario
        A validated scenario.
    seed
        Seeds the named streams of :mod:`dsn_core.rng`.
    bounds
        ``tight``, ``paper`` or ``oracle``.
    horizon
        Maximum number of steps (default: the scenario's).
    noise
        Pre-drawn noise (default: drawn from ``seed``).
    receipts
        Which consensus values arrive (:mod:`dsn_core.loss`): a
        :class:`~dsn_core.loss.LossModel` (emulated), a
        :class:`~dsn_core.loss.RecordedReceipts` (a recorded run; a step it lacks cannot be
        reproduced: :class:`~dsn_core.errors.LossModelError`) or
        :data:`~dsn_core.loss.ALL_RECEIVED`. Round ``l`` of step ``t`` then uses the received
        values only (the alpha-rule over the received links) and the robot gets each step's
        masks (``receive_masks``): the tight bound follows the realised pattern (SPEC 5.6).
        ``None`` (default): lock-step lossless rounds, the robot needs no masks. The masks used
        are in :attr:`RunResult.receipts`; feeding them back reproduces the run bit for bit.
    window
        ``K`` of the realised-pattern recursion (steps, SPEC 5.6; default 100).
    faults
        Crash faults (:mod:`dsn_core.faults`): sensor ``f.sensor`` is found dead while the
        robot waits for ``x_hat_s(f.t)`` (what the distributed system observes), so the
        sensors' step ``f.t - 1`` was interrupted. The robot re-designs the network in force
        for the survivors (:meth:`~dsn_core.controller.TaskSwitchController.reconfigure`), the
        survivors redo step ``f.t - 1`` from their ``x_hat(f.t - 1)`` (at ``f.t = 1`` they keep
        ``x_hat(1)``), and the new reporting sensor's ``x_hat(f.t)`` is used; a dead member of a
        later network is left out at its switch. When the survivors cannot carry on, the run
        stops and ``stop_reason`` says why.

    The run also stops, with ``stop_reason`` and ``diverged: true`` in the summary, as soon as
    the true state or an estimate of the network in force is no longer finite (an unstable
    error system, :mod:`dsn_core.stability`, overflows): the rows up to the last finite step
    are kept and nothing is computed on infinities.
    """
    sc = scenario
    H = sc.horizon if horizon is None else horizon
    nz = noise if noise is not None else rng.draw_noise(sc, seed, horizon=H)
    robot = TaskSwitchController(sc, bounds=bounds, lossy=receipts is not None, window=window)
    used = None if receipts is None else RecordedReceipts()
    # A recorded real-time run says when the robot had each step's masks (late masks: the
    # decision went without them); they are handed over then, and at once otherwise.
    known = receipts.masks_known if isinstance(receipts, RecordedReceipts) else None
    late: list[tuple[int, MaskArray]] = []

    def consensus_step(net: Network, t: int, x: Array, decision: int | None = None) -> None:
        """Step ``t``'s consensus; its masks reach the robot by ``decision`` (default
        ``t + 1``; a step redone after a fault: the first decision after the redo)."""
        masks = sensor_step(sc, net, sensors, t, x, nz.v, receipts)
        if used is not None and masks is not None:
            used.record(t, masks, net.name)
            if known is not None and known(t + 1 if decision is None else decision) < t:
                late.append((t, masks))
            else:
                robot.receive_masks(t, masks)

    def hand_over_late(t: int) -> None:
        while late and known is not None and late[0][0] <= known(t):
            robot.receive_masks(*late.pop(0))

    def before_redo(k: int) -> None:
        """A reconfiguration restarts the bound chain at step ``k``: the masks before ``k`` are
        the robot's by then (it reconfigures a second or more after its last decision), and
        those from ``k`` on are superseded by the survivors' redo."""
        while late and late[0][0] < k:
            robot.receive_masks(*late.pop(0))
        late.clear()

    sensors = {i: SensorEstimator(sc, i, sc.x1 + nz.e0[i]) for i in sorted(sc.sensors)}
    rec = Recorder(sc)
    x = np.array(sc.x1, dtype=float)
    xhat_s = sensors[sc.task(1).network.reporting].xhat
    complete = False
    stop_reason: str | None = None
    # The start of each recent step (after its hand-over): x(t) and every x_hat_i(t), for a
    # redo from an earlier step (Fault.redo).
    starts: dict[int, tuple[Array, dict[int, Array]]] = {}
    keep = len(sc.sensors) + 3
    diverged = False
    for k in range(H):
        t = k + 1
        what = non_finite(x, {i: s.xhat for i, s in sensors.items()}, robot.network.members)
        if what is not None:
            # An unstable error system overflows to inf, then NaN: stop with the rows so far
            # instead of deciding, switching and counting violations on infinities.
            stop_reason = diverged_reason(t, what)
            diverged = True
            break
        try:
            if t == 1:
                xhat_s = _apply_faults(robot, sensors, faults, 1, xhat_s, starts, consensus_step,
                                       before_redo)
            hand_over_late(t)
            dec = robot.step(t, xhat_s, x_true=x)
        except ReconfigurationError as exc:
            stop_reason = f'step {t}: {exc}'
            break
        rec.add(dec, x, {i: s.xhat for i, s in sensors.items()})
        if dec.mission_complete:
            complete = True
            break
        if dec.handover is not None:
            for i in dec.handover.recipients:
                sensors[i].receive_handover(dec.handover)
        starts[t] = (x, {i: s.xhat for i, s in sensors.items()})
        starts.pop(t - keep, None)
        try:
            # Found dead while the robot waits for x_hat(t + 1): the survivors (re)do step t
            # (and the steps from an earlier redo step on).
            _apply_faults(robot, sensors, faults, t + 1, xhat_s, starts, consensus_step,
                          before_redo)
        except ReconfigurationError as exc:
            stop_reason = f'step {t + 1}: {exc}'
            break
        consensus_step(robot.network, t, x)
        xhat_s = sensors[robot.network.reporting].xhat
        x = plant_step(sc, x, dec.u, nz.w[k])
    if used is not None and isinstance(receipts, RecordedReceipts):
        for t, k in receipts.known.items():
            used.note_known(t, k)
    extra: dict[str, Any] = {} if receipts is None else receipt_summary(receipts, bounds,
                                                                        rec.arrays(), window)
    if faults:
        extra['faults'] = [{'t': f.t, 'sensor': f.sensor, 'redo': f.redo_step} for f in faults]
        extra['dead_sensors'] = sorted(robot.dead)
    if faults or stop_reason is not None:
        extra['stop_reason'] = stop_reason
    if diverged:
        extra['diverged'] = True
    return RunResult(scenario=sc, seed=seed, bounds=bounds, arrays=rec.arrays(),
                     switch_times=list(robot.switch_times), mission_complete=complete,
                     extra=extra, receipts=used)


@np.errstate(over='ignore', invalid='ignore')     # an overflow is what this looks for
def non_finite(x: Array, xhat: Mapping[int, Array], members: Sequence[int]) -> str | None:
    """What is not finite at the start of a step (``None``: everything is): the true state
    ``x``, the estimate ``xhat[i]`` of a member of the network in force, or an error
    ``||x_hat_i - x||`` or ``||x||`` whose norm overflows (entries above ~1e154: every norm
    the step would take, in the trigger, the bounds' check and the record, is then +inf).
    The simulator asks it of its own states, the ROS recorder of each recorded row."""
    if not np.isfinite(x).all():
        return 'the true state x'
    bad = [i for i in members if not np.isfinite(xhat[i]).all()]
    if bad:
        return f"the estimate of sensor{'s' if len(bad) > 1 else ''} {bad}"
    if not math.isfinite(float(np.linalg.norm(x))):
        return 'the norm of the true state x'
    bad = [i for i in members if not math.isfinite(float(np.linalg.norm(xhat[i] - x)))]
    if bad:
        return f"the estimation error of sensor{'s' if len(bad) > 1 else ''} {bad}"
    return None


def diverged_reason(t: int, what: str) -> str:
    """The stop reason of a run whose step ``t`` found ``what`` (:func:`non_finite`)."""
    return f'step {t}: {what} is not finite (the run diverged)'


def receipt_summary(receipts: ReceiptPattern, bounds: str, arrays: dict[str, Array],
                    window: int) -> dict[str, Any]:
    """The summary entries of a run with a receipt pattern: where it came from, the window,
    the steps without a certificate (``h_c`` not finite) and the bound note."""
    out: dict[str, Any] = {}
    if isinstance(receipts, LossModel):
        out.update(loss_probability=receipts.probability, loss_seed=receipts.seed)
    out['receipt_pattern'] = type(receipts).__name__
    out['consensus_weights'] = 'alpha over the received values'
    out['window'] = window
    out['uncertified_steps'] = int(np.sum(~np.isfinite(arrays['h_c'])))
    out['bounds_note'] = bounds_note(bounds, receipts)
    return out


def sensor_step(sc: Scenario, net: Network, sensors: dict[int, SensorEstimator], t: int,
                x: Array, v: dict[int, Array],
                receipts: ReceiptPattern | None = None) -> MaskArray | None:
    """The sensors' step ``t`` over network ``net``: measure ``x(t)``, local updates, ``L``
    consensus rounds, ``x_hat(t + 1)``; returns the masks used (``None``: lock-step).

    With ``receipts`` round ``l`` gives each sensor the neighbours its mask says arrived, in
    ascending id: with full masks the very same numbers as lock-step. The rounds run for all
    members at once (:func:`~dsn_core.estimator.network_round`), with the bits each sensor's
    own :func:`~dsn_core.estimator.consensus_round` computes.
    """
    xs = [sensors[i].local_update(t, measure(sc.sensors[i].C, x, v[i][t - 1]))
          for i in net.members]
    masks = None if receipts is None else receipts.masks(net, t)
    if receipts is not None and masks is None:
        raise LossModelError('receipts', f'step {t}: no masks, the run cannot be reproduced')
    index, heard = round_slots(net, masks)
    vals = np.array(xs)
    for rnd in range(net.L):
        vals = network_round(vals, index, heard[rnd], net.alpha)
    for a, i in enumerate(net.members):
        sensors[i].finish_step(vals[a])
    return masks


def _apply_faults(robot: TaskSwitchController, sensors: dict[int, SensorEstimator],
                  faults: Sequence[Fault], t: int, xhat_s: Array,
                  starts: dict[int, tuple[Array, dict[int, Array]]],
                  consensus_step: Callable[..., None],
                  before_redo: Callable[[int], None]) -> Array:
    """Apply the faults found while the robot waits for ``x_hat(t)``; return the estimate the
    robot will use (the new reporting sensor's, when the network in force changed).

    With a redo step before ``t - 1`` the survivors go back to the start of that step and redo
    the steps up to ``t - 2`` over the survivor network here (step ``t - 1`` is the caller's);
    their masks reach the robot by its decision of step ``t``.
    """
    now = [f for f in faults if f.t == t]
    # Consecutive faults with the same redo step (and recovery) were one announcement; another
    # is a second reconfiguration (a survivor died during the redo), applied after the first.
    groups: list[tuple[tuple[int, int], list[int]]] = []
    for f in now:
        key = (f.redo_step, f.recovery)
        if groups and groups[-1][0] == key:
            groups[-1][1].append(f.sensor)
        else:
            groups.append((key, [f.sensor]))
    for (k, _), dead in groups:
        if set(dead) & set(robot.network.members) - robot.dead:
            before_redo(k)
        rc = robot.reconfigure(t, dead, redo=k)
        if rc is None:
            continue
        if k < t - 1 and k not in starts:
            raise DsnCoreError(f'fault at step {t}: redo step {k} is further back than the '
                               f'simulator keeps sensor steps (from step {min(starts)})')
        for i in rc.members:
            sensors[i].apply_reconfiguration(rc)
        if k < t - 1:
            _, xhat = starts[k]
            for i in rc.members:
                sensors[i].xhat = xhat[i]
            for j in range(k, t - 1):
                consensus_step(robot.network, j, starts[j][0], t)
                x_next, before = starts[j + 1]
                starts[j + 1] = (x_next, {**before, **{i: sensors[i].xhat for i in rc.members}})
        xhat_s = sensors[rc.reporting].xhat
    return xhat_s


def plant_step(scenario: Scenario, x: Array, u: Array, w: Array) -> Array:
    """``x(t+1) = A x(t) + B u(t) + w(t)``."""
    return scenario.A @ x + scenario.B @ u + w
