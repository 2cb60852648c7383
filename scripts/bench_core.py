"""Benchmark of the ROS-free core: vectorised Monte Carlo vs the per-run reference loop.

Runs ``--runs`` realisations of the full seed scenario both ways, checks they agree, prints the
wall seconds and their ratio, and ends with one JSON line
``{"runs": ..., "vectorised_s": ..., "reference_s": ..., "ratio": ...}``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys
import time

import numpy as np

from dsn_core.errors import DsnCoreError
from dsn_core.montecarlo import run_montecarlo
from dsn_core.scenario import load_scenario
from dsn_core.simulate import simulate

REPO = Path(__file__).resolve().parents[1]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument('--scenario', type=Path, default=REPO / 'scenarios' / 'paper.yaml')
    p.add_argument('--runs', type=int, default=100)
    p.add_argument('--repeats', type=int, default=3, help='vectorised timing: best of N')
    args = p.parse_args()
    if args.runs < 1 or args.repeats < 1:
        print('bench_core: error: --runs and --repeats must be >= 1', file=sys.stderr)
        return 2
    try:
        sc = load_scenario(args.scenario)
    except DsnCoreError as exc:
        print(f'bench_core: error: {exc}', file=sys.stderr)
        return 2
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


if __name__ == '__main__':
    sys.exit(main())
