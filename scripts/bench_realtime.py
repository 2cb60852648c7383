"""Real-time benchmark (driven by scripts/bench_realtime.sh; issue 15).

Runs the mission with ``scripts/launch.sh --realtime --rate R`` (one process per node, or the
sensors grouped with ``--group``; the bag recorded, authentication on: launch.sh's defaults)
for rising rates R, multiples of the scenario's own rate, and reports per rate the share of
steps that met every deadline (the summary's ``realtime.on_time_fraction``: all consensus
values in time, the robot had the masks, the control reached the plant before its tick), the
step latency and the achieved rate. The
result is the highest rate at which at least ``--target`` of the steps were on time; between
the last rate that met it and the first that did not, ``--refine`` more runs bisect.

Prints one line per run, then one JSON line:
``{"max_rate": ..., "target": ..., "group": ..., "runs": [...], "load": [...]}``.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
from typing import Any

from dsn_system.run import GROUP_NODE, group_option

REPO = Path(__file__).resolve().parents[1]


def _rates(text: str) -> list[float]:
    try:
        rates = sorted({float(r) for r in text.split(',') if r.strip()})
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected comma-separated numbers, got {text!r}'
                                         ) from None
    if not rates or rates[0] < 0.01 or rates[-1] > 1000:
        raise argparse.ArgumentTypeError(f'rates must lie in [0.01, 1000], got {text!r}')
    return rates


def run_at(rate: float, scenario: str, out: Path, timeout: float,
           group: str = GROUP_NODE) -> dict[str, Any]:
    """One recorded real-time mission at ``rate``: its realtime summary (or why it failed)."""
    cmd = ['bash', str(REPO / 'scripts' / 'launch.sh'), '--scenario', scenario, '--realtime',
           '--rate', f'{rate:g}', '--out', str(out), '--timeout', f'{timeout:g}',
           '--group', group]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, check=False)
    row: dict[str, Any] = {'rate': rate, 'exit': proc.returncode}
    try:
        s = json.loads((out / 'summary.json').read_text(encoding='utf-8'))
    except (OSError, ValueError):
        row['error'] = (proc.stdout + proc.stderr).strip().splitlines()[-1:] or ['no output']
        return row
    rt = s.get('realtime') or {}
    lat = rt.get('step_latency_s') or {}
    row.update(mission_complete=s.get('mission_complete'), steps=s.get('steps'),
               bound_violations=s.get('bound_violations'),
               on_time_fraction=rt.get('on_time_fraction'),
               deadline_misses=rt.get('deadline_misses'), late_values=rt.get('late_values'),
               latency_ms={k: None if v is None else round(1e3 * v, 2)
                           for k, v in lat.items()},
               achieved_rate=rt.get('achieved_rate'),
               bag_lost=s.get('bag_lost'))
    return row


def met(row: dict[str, Any], target: float) -> bool:
    """Whether a run met the target: complete, certified, and on time often enough."""
    frac = row.get('on_time_fraction')
    return (row.get('exit') == 0 and bool(row.get('mission_complete'))
            and row.get('bound_violations') == 0 and frac is not None and frac >= target)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='scripts/bench_realtime.sh', description=__doc__)
    ap.add_argument('--scenario', default='scenarios/paper.yaml', help='scenario YAML')
    ap.add_argument('--rates', type=_rates, default=_rates('0.5,1,1.5,2,3'),
                    help='rates to climb, multiples of the scenario rate (default: '
                    '0.5,1,1.5,2,3)')
    ap.add_argument('--target', type=float, default=0.99,
                    help='share of steps on time a rate must reach (default: 0.99)')
    ap.add_argument('--refine', type=int, default=2,
                    help='bisection runs between the last rate met and the first missed '
                    '(default: 2)')
    ap.add_argument('--out', type=Path, default=Path('out/bench_realtime'),
                    help='output directory (default: out/bench_realtime)')
    ap.add_argument('--group', type=group_option, default=GROUP_NODE,
                    help="launch.sh --group: the sensors' processes (default: %(default)s)")
    ap.add_argument('--timeout', type=float, default=240.0,
                    help='launch.sh --timeout per run (s, default: 240)')
    args = ap.parse_args(argv)
    if not 0 < args.target <= 1:
        ap.error(f'--target must lie in (0, 1], got {args.target}')
    runs: list[dict[str, Any]] = []

    def one(rate: float) -> bool:
        row = run_at(rate, args.scenario, args.out / f'rate_{rate:g}', args.timeout,
                     args.group)
        runs.append(row)
        ok = met(row, args.target)
        print(f'[bench] rate {rate:g}: on time {row.get("on_time_fraction")}, latency ms '
              f'{row.get("latency_ms")}, misses {row.get("deadline_misses")}, complete '
              f'{row.get("mission_complete")}, violations {row.get("bound_violations")} -> '
              f'{"met" if ok else "missed"}', flush=True)
        return ok

    best: float | None = None
    missed: float | None = None
    for rate in args.rates:
        if one(rate):
            best = rate
        else:
            missed = rate
            break
    lo = best if best is not None else 0.0
    for _ in range(args.refine if missed is not None else 0):
        mid = round((lo + missed) / 2, 3) if missed is not None else lo
        if mid in (lo, missed) or mid < 0.01:
            break
        if one(mid):
            lo = best = mid
        else:
            missed = mid
    print(json.dumps({'max_rate': best, 'target': args.target, 'first_missed_rate': missed,
                      'group': args.group, 'runs': runs, 'load': list(os.getloadavg()),
                      'cores': os.cpu_count()}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
