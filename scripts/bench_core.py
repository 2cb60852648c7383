"""Benchmarks of the ROS-free core; each prints its numbers and ends with one JSON line.

``--mode montecarlo`` (default): the vectorised Monte Carlo vs the per-run reference loop.
Runs ``--runs`` realisations of the full seed scenario both ways, checks they agree, prints the
wall seconds and their ratio; JSON ``{"runs": ..., "vectorised_s": ..., "reference_s": ...,
"ratio": ...}``.

``--mode realised``: the robot's per-step cost once a consensus value was lost (SPEC 5.6): a
lossy run of task 1 (``--loss`` emulated loss, ``--steps`` steps) is recorded once, then its
estimates and receipt masks are replayed ``--repeats`` times through a fresh
``TaskSwitchController(lossy=True, window=--window)`` (``step`` then ``receive_masks``, as the
robot does), each step timed; JSON ``{"mode": "realised", "window": ..., "median_ms": ...,
"median_ms_early": ..., "median_ms_late": ..., ...}`` (early: ``m <= K``, late: ``m > K``;
only steps after the first loss, where the recursion runs).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys
import time

import numpy as np

from dsn_core.controller import TaskSwitchController
from dsn_core.errors import DsnCoreError
from dsn_core.loss import LossModel, lost_any
from dsn_core.montecarlo import run_montecarlo
from dsn_core.scenario import load_scenario, Scenario
from dsn_core.simulate import simulate

REPO = Path(__file__).resolve().parents[1]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument('--scenario', type=Path, default=REPO / 'scenarios' / 'paper.yaml')
    p.add_argument('--runs', type=int, default=100)
    p.add_argument('--repeats', type=int, default=3,
                   help='montecarlo: vectorised timing, best of N; realised: replays')
    p.add_argument('--mode', choices=('montecarlo', 'realised'), default='montecarlo')
    p.add_argument('--window', type=int, default=100, help='realised: window K (steps)')
    p.add_argument('--loss', type=float, default=0.2, help='realised: loss probability')
    p.add_argument('--steps', type=int, default=400, help='realised: steps of task 1')
    p.add_argument('--seed', type=int, default=3, help='realised: run and loss seed')
    args = p.parse_args()
    if args.runs < 1 or args.repeats < 1 or args.window < 1 or args.steps < 1:
        print('bench_core: error: --runs, --repeats, --window and --steps must be >= 1',
              file=sys.stderr)
        return 2
    try:
        sc = load_scenario(args.scenario)
    except DsnCoreError as exc:
        print(f'bench_core: error: {exc}', file=sys.stderr)
        return 2
    if args.mode == 'realised':
        return realised(sc, args)
    print(f'scenario {sc.name}: {args.runs} runs, horizon {sc.horizon}', flush=True)
    run_montecarlo(sc, 2, seed=sc.seed)           # warm-up (imports, caches)
    best = float('inf')
    mc = None
    for k in range(args.repeats):
        t0 = time.perf_counter()
        mc = run_montecarlo(sc, args.runs, seed=sc.seed)
        dt = time.perf_counter() - t0
        best = min(best, dt)
        print(f'  vectorised engine, repeat {k + 1}: {dt:.3f} s', flush=True)
    assert mc is not None
    t0 = time.perf_counter()
    worst = 0.0
    for j in range(args.runs):
        res = simulate(sc, sc.seed + j)
        S = res.steps
        scale = max(1.0, float(np.max(np.abs(res.arrays['x']))))
        worst = max(worst, float(np.max(np.abs(res.arrays['x'] - mc.x[:S, j]))) / scale)
        if (j + 1) % 10 == 0:
            print(f'  reference loop: {j + 1}/{args.runs} runs, '
                  f'{time.perf_counter() - t0:.1f} s', flush=True)
    ref = time.perf_counter() - t0
    steps = int(mc.steps.sum())
    print(f'vectorised: {best:.3f} s for {args.runs} runs ({steps} run-steps, '
          f'{steps / best:,.0f} run-steps/s)')
    print(f'reference loop: {ref:.2f} s; ratio {ref / best:.1f}x; max relative |dx| between '
          f'the two {worst:.2e}')
    print(json.dumps({'runs': args.runs, 'vectorised_s': round(best, 4),
                      'reference_s': round(ref, 3), 'ratio': round(ref / best, 2)}))
    return 0


def realised(sc: Scenario, args: argparse.Namespace) -> int:
    """``--mode realised``: per-step cost of the single-run lossy tracker (see the module)."""
    K, H = args.window, args.steps
    run = simulate(sc, args.seed, receipts=LossModel(args.loss, args.seed), horizon=H,
                   window=K)
    if run.switch_times and run.switch_times[0] <= H:
        H = run.switch_times[0] - 1                   # task 1 only: m = t - 1
    net = sc.task(1).network
    col = list(run.arrays['sensor_ids']).index(net.reporting)
    masks = dict(run.receipts) if run.receipts is not None else {}
    lost = [t for t in sorted(masks) if bool(lost_any(net, masks[t]))]
    if not lost or lost[0] >= H:
        print('bench_core: error: no loss within the steps timed', file=sys.stderr)
        return 2
    first = lost[0]                                   # W_L(m) lost at m = first - 1
    xhat = run.arrays['xhat']
    print(f'scenario {sc.name}: task 1, {H} steps, p = {args.loss}, window {K}, first loss '
          f'at step {first}; {args.repeats} replays', flush=True)
    per_step: list[list[float]] = []
    for k in range(args.repeats):
        robot = TaskSwitchController(sc, lossy=True, window=K)
        times = []
        for t in range(1, H + 1):
            t0 = time.perf_counter()
            robot.step(t, xhat[t - 1, col])
            robot.receive_masks(t, masks[t])
            times.append(time.perf_counter() - t0)
        per_step.append(times)
        ms = 1e3 * np.median(times[first:])
        print(f'  replay {k + 1}: median {ms:.3f} ms per step after the first loss', flush=True)
    T = 1e3 * np.array(per_step)                      # (repeats, H); column t-1 is step t
    m = np.arange(H)
    rec = m >= first                                  # the recursion runs at these m
    out = {'mode': 'realised', 'window': K, 'loss': args.loss, 'steps': H,
           'median_ms': float(np.median(T[:, rec])),
           'median_ms_early': float(np.median(T[:, rec & (m <= K)])),
           'median_ms_late': float(np.median(T[:, m > K])) if H > K + 1 else None,
           'p90_ms': float(np.percentile(T[:, rec], 90)),
           'max_ms': float(np.max(T[:, rec])),
           'lossless_prefix_ms': float(np.median(T[:, :first])) if first > 1 else None}
    print(f'median {out["median_ms"]:.3f} ms per step (m <= K: {out["median_ms_early"]:.3f},'
          f' m > K: {out["median_ms_late"]}); p90 {out["p90_ms"]:.3f}, max '
          f'{out["max_ms"]:.3f}')
    print(json.dumps({k: (round(v, 4) if isinstance(v, float) else v) for k, v in out.items()}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
