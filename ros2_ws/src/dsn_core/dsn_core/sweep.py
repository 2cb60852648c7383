"""The message-loss sweep (issues 6, 15): success, switching delay and bound violations vs p.

For every drop probability ``p`` the vectorised engine runs the same ``runs`` seeds
(``seed .. seed + runs - 1``) with ``LossModel(p, seed)`` (run ``j``: loss seed ``seed + j``,
the same number as its noise seed), so every row sees identical noise and initial errors and
differs only in the lost values. ``p = 0`` (nothing lost: the lossless run) is the baseline the
delays are measured against; it is always run, added if missing.

The tight bound follows each run's realised receipt pattern (SPEC 5.6), so it is a
certificate at every ``p``: the sweep still counts every violation and every false target
claim (SPEC 5.4) rather than assuming there are none.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
import math
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dsn_core.bounds import DEFAULT_WINDOW
from dsn_core.errors import LossModelError
from dsn_core.loss import CERTIFIED_NOTE, LossModel
from dsn_core.montecarlo import (
    default_chunk,
    error_over_bound,
    max_or_none,
    montecarlo_chunks,
    MonteCarloResult,
)
from dsn_core.scenario import Scenario

#: The probabilities of issue 6.
DEFAULT_PROBABILITIES = (0.0, 0.05, 0.1, 0.2, 0.3, 0.5)


def _violating(mc: MonteCarloResult) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Per (step, run): estimation and tracking bound exceeded (NaN after the end: False)."""
    with np.errstate(invalid='ignore'):
        return mc.est_error > mc.hbar_e, mc.track_error > mc.hbar_c


def _false_claims(mc: MonteCarloResult) -> NDArray[np.bool_]:
    """Per (step, run): the trigger claimed ``x in O_eta`` (``f <= R_eta``) but it was not.

    This is what an uncertified bound can cost: a task accomplished on a false certificate.
    """
    sc = mc.scenario
    out = np.zeros(mc.f.shape, dtype=bool)
    for task in sc.tasks:
        sel = mc.eta == task.index
        if not sel.any():
            continue
        dist = np.linalg.norm(mc.x[sel] @ task.D.T - task.center, axis=1)
        out[sel] = (mc.f[sel] <= task.radius) & (dist > task.radius)
    return out


def _outside_when_done(mc: MonteCarloResult) -> NDArray[np.float64]:
    """Per (run, task): ``||D x(t_eta) - c|| - R`` at the accomplishment step (NaN: not done).

    Positive: the task was declared accomplished while the true position was outside ``O_eta``.
    """
    sc = mc.scenario
    out = np.full(mc.switch_times.shape, np.nan)
    for k, task in enumerate(sc.tasks):
        runs = np.nonzero(mc.switch_times[:, k] >= 0)[0]
        if runs.size == 0:
            continue
        x = mc.x[mc.switch_times[runs, k] - 1, runs]
        out[runs, k] = np.linalg.norm(x @ task.D.T - task.center, axis=1) - task.radius
    return out


def _delays(st: NDArray[np.int64], st0: NDArray[np.int64]) -> dict[str, Any]:
    """Switching-time delay ``t_eta(p) - t_eta(0)`` of one task over the paired seeds."""
    both = (st >= 0) & (st0 >= 0)
    if not both.any():
        return {'paired_runs': 0, 'mean': None, 'max': None, 'min': None}
    d = (st[both] - st0[both]).astype(float)
    return {'paired_runs': int(both.sum()), 'mean': float(d.mean()), 'max': float(d.max()),
            'min': float(d.min())}


@dataclass
class SweepCounts:
    """What a row of the sweep needs of its runs (:meth:`of` one :class:`MonteCarloResult`),
    joined chunk of runs by chunk of runs (:meth:`join`), so no row keeps a run's per-step
    arrays: per run the outcome (``complete``, ``switch_times`` (runs, tasks), ``steps``,
    ``violating``: some step over a bound, ``false_claim``: some false target claim,
    ``outside`` (runs, tasks), see :func:`_outside_when_done`) and over every step and run the
    counts and maxima."""

    seeds: list[int]
    complete: NDArray[np.bool_]
    switch_times: NDArray[np.int64]
    steps: NDArray[np.int64]
    violating: NDArray[np.bool_]
    false_claim: NDArray[np.bool_]
    outside: NDArray[np.float64]
    #: (step, run) entries over the estimation bound, over the tracking bound, over either.
    violating_estimation: int
    violating_tracking: int
    violating_steps: int
    false_claim_steps: int
    #: Steps whose tracking bound ``h_c`` was not finite (no certificate).
    uncertified_steps: int
    max_error_over_bound: dict[str, float | None]
    max_estimation_error: float
    #: The largest ``||Phi(t, t-K)||`` of the realised recursion (``None``: none reached).
    max_window_gain: float | None

    @classmethod
    def of(cls, mc: MonteCarloResult) -> SweepCounts:
        """The counts of the runs of ``mc``."""
        gain = mc.window_gain
        ve, vc = _violating(mc)
        any_step = ve | vc
        false = _false_claims(mc)
        return cls(
            seeds=list(mc.seeds), complete=mc.complete.copy(),
            switch_times=mc.switch_times.copy(), steps=mc.steps.copy(),
            violating=np.any(any_step, axis=0), false_claim=np.any(false, axis=0),
            outside=_outside_when_done(mc), violating_estimation=int(np.sum(ve)),
            violating_tracking=int(np.sum(vc)), violating_steps=int(np.sum(any_step)),
            false_claim_steps=int(np.sum(false)), uncertified_steps=int(np.sum(np.isinf(mc.h_c))),
            max_error_over_bound={'estimation': error_over_bound(mc.est_error, mc.hbar_e),
                                  'tracking': error_over_bound(mc.track_error, mc.hbar_c)},
            max_estimation_error=float(np.nanmax(mc.est_error)),
            max_window_gain=(None if gain is None or not np.any(~np.isnan(gain))
                             else float(np.nanmax(gain))))

    def join(self, other: SweepCounts) -> SweepCounts:
        """These runs followed by ``other``'s."""
        def cat(a: NDArray[Any], b: NDArray[Any]) -> NDArray[Any]:
            return np.concatenate([a, b])

        return SweepCounts(
            seeds=self.seeds + other.seeds, complete=cat(self.complete, other.complete),
            switch_times=cat(self.switch_times, other.switch_times),
            steps=cat(self.steps, other.steps), violating=cat(self.violating, other.violating),
            false_claim=cat(self.false_claim, other.false_claim),
            outside=cat(self.outside, other.outside),
            violating_estimation=self.violating_estimation + other.violating_estimation,
            violating_tracking=self.violating_tracking + other.violating_tracking,
            violating_steps=self.violating_steps + other.violating_steps,
            false_claim_steps=self.false_claim_steps + other.false_claim_steps,
            uncertified_steps=self.uncertified_steps + other.uncertified_steps,
            max_error_over_bound={k: max_or_none(v, other.max_error_over_bound[k])
                                  for k, v in self.max_error_over_bound.items()},
            max_estimation_error=float(np.fmax(self.max_estimation_error,
                                               other.max_estimation_error)),
            max_window_gain=max_or_none(self.max_window_gain, other.max_window_gain))

    @property
    def runs(self) -> int:
        """Number of runs."""
        return int(self.complete.size)


def sweep_row(c: SweepCounts, st0: NDArray[np.int64], p: float, wall: float,
              *, certified: bool) -> dict[str, Any]:
    """One row of the sweep: the counts ``c`` of the runs at ``p`` against the switch times
    ``st0`` (runs, tasks) of the same seeds at ``p = 0``.

    Besides the outcome: ``uncertified_steps`` (steps whose bound was not finite: no
    certificate, never a target claim), ``max_window_gain`` (the largest ``||Phi(t, t-K)||``
    of the realised recursion, ``None`` if no run reached ``m > K`` after a loss) and
    ``run_steps_per_second`` (run-steps simulated per wall second, bounds included).
    """
    d = c.switch_times.shape[1]
    st = c.switch_times
    with np.errstate(invalid='ignore'):
        false_acc = c.outside > 0
    return {
        'p': p,
        'runs': c.runs,
        'success_rate': float(np.mean(c.complete)),
        'missions_complete': int(np.sum(c.complete)),
        'failed_seeds': [s for s, ok in zip(c.seeds, c.complete, strict=True) if not ok],
        'switch_time_mean': {f'task_{k + 1}': (float(np.mean(st[:, k][st[:, k] >= 0]))
                                               if np.any(st[:, k] >= 0) else None)
                             for k in range(d)},
        'delay': {f'task_{k + 1}': _delays(st[:, k], st0[:, k]) for k in range(d)},
        'bound_certified': certified,
        'violation_run_fraction': float(np.mean(c.violating)),
        'violating_runs': int(np.sum(c.violating)),
        'violating_steps': c.violating_steps,
        'violating_steps_by_kind': {'estimation': c.violating_estimation,
                                    'tracking': c.violating_tracking},
        'max_error_over_bound': dict(c.max_error_over_bound),
        'max_estimation_error': c.max_estimation_error,
        'false_target_claims': {'steps': c.false_claim_steps,
                                'runs': int(np.sum(c.false_claim))},
        'false_accomplishments': {'tasks': int(np.sum(false_acc)),
                                  'runs': int(np.sum(np.any(false_acc, axis=1))),
                                  'max_distance_outside': (float(np.max(c.outside[false_acc]))
                                                           if false_acc.any() else None)},
        'verified_success_rate': float(np.mean(c.complete & ~np.any(false_acc, axis=1))),
        'uncertified_steps': c.uncertified_steps,
        'max_window_gain': c.max_window_gain,
        'run_steps': int(np.sum(c.steps)),
        'run_steps_per_second': float(np.sum(c.steps)) / wall if wall > 0 else None,
        'wall_seconds': wall,
    }


def loss_sweep(scenario: Scenario, probabilities: Sequence[float], runs: int, *, seed: int,
               bounds: str = 'tight', horizon: int | None = None,
               window: int = DEFAULT_WINDOW, chunk: int | None = None,
               progress: Callable[[float], None] | None = None) -> dict[str, Any]:
    """Run the vectorised engine at every drop probability and compare with ``p = 0``.

    Parameters
    ----------
    scenario
        A validated scenario.
    probabilities
        Drop probabilities, each in ``[0, 1)``; ``0`` is added if missing, duplicates dropped,
        rows sorted by ``p``.
    runs
        Runs per probability (seeds ``seed .. seed + runs - 1``, loss seeds the same).
    seed
        Seed of run 0.
    bounds
        Bound mode of the trigger (``tight`` by default; violations are counted for it).
    horizon
        Maximum steps per run (default: the scenario's).
    window
        ``K`` of the realised-pattern recursion (steps, SPEC 5.6).
    chunk
        Runs computed at once (default :func:`~dsn_core.montecarlo.default_chunk`): each
        chunk is reduced to its :class:`SweepCounts` before the next is computed, so memory
        is one chunk's arrays and the per-run outcomes, whatever ``runs``. Without loss the
        rows do not depend on it; under loss the bounds agree across chunkings to rounding
        (:mod:`dsn_core.montecarlo`).
    progress
        Called with each ``p`` before it runs.

    Returns
    -------
    dict
        ``rows`` (one per ``p``, see :func:`sweep_row`: ``success_rate``, per-task ``delay``
        ``{paired_runs, mean, max, min}`` of ``t_eta(p) - t_eta(0)`` over the seeds that
        accomplished the task at both, ``violation_run_fraction``, ``violating_steps``,
        ``false_target_claims`` -- steps where ``f <= R_eta`` although the true position was
        outside the target set --, ``false_accomplishments`` -- tasks declared done at a step
        where the true position was outside -- and ``verified_success_rate``, missions complete
        without one) and the experiment's description, with ``bounds_note``.
    """
    if runs < 1:
        raise LossModelError('runs', f'must be >= 1, got {runs}')
    ps = sorted({float(LossModel(p, seed).probability) for p in [0.0, *probabilities]})
    size = default_chunk(scenario, horizon) if chunk is None else chunk
    results: dict[float, tuple[SweepCounts, float]] = {}
    for p in ps:
        if progress is not None:
            progress(p)
        t0 = time.perf_counter()
        counts: SweepCounts | None = None
        for mc in montecarlo_chunks(scenario, runs, chunk=size, seed=seed, bounds=bounds,
                                    horizon=horizon, loss=LossModel(p, seed), window=window):
            part = SweepCounts.of(mc)
            del mc
            counts = part if counts is None else counts.join(part)
        assert counts is not None                       # runs >= 1
        results[p] = (counts, time.perf_counter() - t0)
    st0 = results[0.0][0].switch_times
    certified = bounds != 'paper'
    rows = [sweep_row(c, st0, p, wall, certified=certified or p == 0.0)
            for p, (c, wall) in results.items()]
    return {
        'scenario': scenario.name,
        'scenario_file': scenario.source,
        'bounds': bounds,
        'runs': runs,
        'seeds': [seed, seed + runs - 1],
        'loss_seeds': 'run j: loss seed = seed + j (the same number as its noise seed)',
        'loss_model': ('each directed receipt (receiver, sender, round, step) fails '
                       'independently with probability p'),
        'consensus_weights': ('alpha over the received values: w_ij = alpha for a received j, '
                              'w_ii = 1 - alpha |R_i| (SPEC 5.6)'),
        'window': window,
        'chunk': size,
        'delay_definition': ('t_eta(p) - t_eta(0) per seed, over the seeds that accomplished '
                             'task eta at both p and 0'),
        'bounds_note': (CERTIFIED_NOTE if certified else
                        'the paper bound mode assumes lossless consensus: not certified for '
                        'p > 0'),
        'probabilities': ps,
        'rows': rows,
        'wall_seconds': math.fsum(w for _, w in results.values()),
    }


CSV_COLUMNS = ('p', 'runs', 'success_rate', 'verified_success_rate', 'missions_complete',
               'bound_certified', 'uncertified_steps', 'max_window_gain', 'run_steps_per_second',
               'violation_run_fraction', 'violating_runs', 'violating_steps',
               'violating_steps_estimation', 'violating_steps_tracking',
               'max_est_error_over_bound', 'max_track_error_over_bound',
               'max_estimation_error', 'false_target_claim_steps', 'false_target_claim_runs',
               'false_accomplishment_tasks', 'false_accomplishment_runs')


def sweep_table(result: dict[str, Any]) -> tuple[list[str], list[list[Any]]]:
    """The sweep as a flat table (header, rows): one row per ``p``, per-task delay columns."""
    ntask = len(result['rows'][0]['delay'])
    header = list(CSV_COLUMNS)
    for k in range(1, ntask + 1):
        header += [f'task_{k}_switch_mean', f'task_{k}_delay_mean', f'task_{k}_delay_max',
                   f'task_{k}_paired_runs']
    out = []
    for r in result['rows']:
        row: list[Any] = [r['p'], r['runs'], r['success_rate'], r['verified_success_rate'],
                          r['missions_complete'], r['bound_certified'], r['uncertified_steps'],
                          r['max_window_gain'], r['run_steps_per_second'],
                          r['violation_run_fraction'], r['violating_runs'], r['violating_steps'],
                          r['violating_steps_by_kind']['estimation'],
                          r['violating_steps_by_kind']['tracking'],
                          r['max_error_over_bound']['estimation'],
                          r['max_error_over_bound']['tracking'], r['max_estimation_error'],
                          r['false_target_claims']['steps'], r['false_target_claims']['runs'],
                          r['false_accomplishments']['tasks'], r['false_accomplishments']['runs']]
        for k in range(1, ntask + 1):
            dl = r['delay'][f'task_{k}']
            row += [r['switch_time_mean'][f'task_{k}'], dl['mean'], dl['max'], dl['paired_runs']]
        out.append(row)
    return header, out
