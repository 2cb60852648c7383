"""The overload run (issue 13): seed missions of ``scripts/launch.sh`` on a machine kept busy.

``scripts/stress.sh [--runs N] [--burners K] [--scenario FILE] [--out DIR]`` starts ``K`` CPU
burners (busy Python loops, normal priority), then runs ``N`` missions of ``launch.sh`` one
after the other, and for each prints what it saw: the exit status, whether the mission
completed, the nodes taken for dead (every one a false death: nothing was killed), the
liveliness losses that cleared (suspicions: the robot's of the sensors, the recorder's of the
robot and plant, from the node logs), and whether the trajectory is bit for bit
``dsn-nav simulate``'s. The last line is JSON::

    {"runs": N, "burners": K, "cores": C, "load_avg_1min": ..., "completed": ...,
     "bit_for_bit": ..., "false_deaths": ..., "suspicions_cleared": ..., "wall_s": [...]}

``--kill-tests R`` runs the kill tests instead (``tests/test_ros_faults.py``, every case, the
suite's own assertions) ``R`` times beside the burners, and prints each round's failures and
the detection times the tests printed; the last line is JSON::

    {"kill_rounds": R, "burners": K, "cores": C, "load_avg_1min": ..., "cases": ...,
     "passed": ..., "failed": [...], "detection_s": [min, max], "wall_s": [...]}

Exit status 0 when every run completed bit for bit with no false death (every kill test
passed), 1 otherwise, 2 for bad arguments. The burners are stopped on every way out (Ctrl-C
included).
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator, Sequence
import contextlib
from dataclasses import dataclass
import json
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time
from typing import NoReturn
import xml.etree.ElementTree as ET

from dsn_core.scenario import load_scenario
from dsn_core.simulate import Array, load_trajectory, simulate, trajectory_difference

#: What a watcher logs when a liveliness loss cleared (dsn_runtime.runtime.LockStepNode).
_CLEARED = re.compile(r'\]: (\S+): alive again after')

#: The kill tests, and what they print of each detection (tests/test_ros_faults.py).
KILL_TESTS = Path('tests') / 'test_ros_faults.py'
_DETECTED = re.compile(r'^\[fault\] .*detected after ([0-9.]+) s', re.MULTILINE)


@dataclass
class RunSeen:
    """One mission under load."""

    rc: int
    completed: bool
    taken_for_dead: list[str]
    cleared: int
    difference: str | None
    wall_s: float

    @property
    def ok(self) -> bool:
        """Completed, bit for bit, nobody taken for dead."""
        return self.rc == 0 and self.completed and not self.taken_for_dead \
            and self.difference is None


@contextlib.contextmanager
def burners(k: int) -> Iterator[list[subprocess.Popen[bytes]]]:
    """``k`` busy loops, stopped (and reaped) on the way out."""
    procs = [subprocess.Popen([sys.executable, '-c', 'while True: pass'],
                              stdin=subprocess.DEVNULL) for _ in range(k)]
    try:
        yield procs
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait()


def one_run(launch: Path, scenario: Path, seed: int, out: Path, want: dict[str, Array],
            *, timeout: float) -> RunSeen:
    """Run ``launch.sh`` once into ``out`` and compare it with ``want`` (simulate's arrays)."""
    t0 = time.monotonic()
    with open(out.parent / f'{out.name}.log', 'w', encoding='utf-8') as log:
        proc = subprocess.Popen(['bash', str(launch), '--scenario', str(scenario), '--seed',
                                 str(seed), '--out', str(out), '--timeout', str(timeout)],
                                stdout=log, stderr=subprocess.STDOUT)
        try:
            rc = proc.wait(timeout=timeout + 120)
        except BaseException:
            proc.terminate()  # launch.sh's trap stops its nodes and finalizes the bag
            proc.wait(timeout=120)
            raise
    wall = time.monotonic() - t0
    try:
        summary = json.loads((out / 'summary.json').read_text(encoding='utf-8'))
    except (OSError, ValueError):
        summary = {}
    dead = [f'sensor_{f["sensor"]}' for f in summary.get('faults', [])]
    dead += sorted(summary.get('liveliness_lost', {}))
    cleared = 0
    for f in sorted((out / 'logs').glob('*.log')):
        cleared += len(_CLEARED.findall(f.read_text(encoding='utf-8', errors='replace')))
    try:
        diff = trajectory_difference(load_trajectory(out / 'trajectory.npz'), want)
    except OSError as exc:
        diff = f'no trajectory: {exc}'
    return RunSeen(rc, bool(summary.get('mission_complete')), dead, cleared, diff, wall)


@dataclass
class KillRound:
    """One run of every kill test."""

    rc: int
    cases: int
    passed: int
    failed: list[str]
    detections: list[float]
    wall_s: float


def kill_round(tests: Path, junit: Path, log_path: Path, *, timeout: float) -> KillRound:
    """Run ``tests`` (a pytest file) once with pytest, its output to ``log_path``; the outcome
    of each case from pytest's JUnit XML report ``junit``."""
    t0 = time.monotonic()
    with open(log_path, 'w', encoding='utf-8') as log:
        proc = subprocess.Popen([sys.executable, '-m', 'pytest', str(tests), '-q', '-s',
                                 '-p', 'no:cacheprovider', f'--junitxml={junit}'],
                                stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            rc = proc.wait(timeout=timeout)
        except BaseException:
            os.killpg(proc.pid, signal.SIGINT)  # pytest's own teardown stops its launch.sh
            try:
                proc.wait(timeout=120)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
            raise
    wall = time.monotonic() - t0
    cases, failed = 0, []
    try:
        root = ET.parse(junit).getroot()
    except (OSError, ET.ParseError) as exc:
        return KillRound(rc, 0, 0, [f'no pytest report ({exc}); see {log_path}'], [], wall)
    for case in root.iter('testcase'):
        cases += 1
        if any(child.tag in ('failure', 'error', 'skipped') for child in case):
            failed.append(case.get('name', '?'))
    passed = cases - len(failed)
    if rc != 0 and not failed:
        failed.append(f'pytest exit {rc}; see {log_path}')
    detections = [float(m) for m in _DETECTED.findall(log_path.read_text(encoding='utf-8',
                                                                         errors='replace'))]
    return KillRound(rc, cases, passed, failed, detections, wall)


def kill_rounds(tests: Path, rounds: int, burner_count: int, out: Path, *,
                timeout: float) -> int:
    """``--kill-tests``: every test of ``tests`` ``rounds`` times beside the burners; returns
    the exit status."""
    seen: list[KillRound] = []
    loads: list[float] = []
    print(f'[stress] {rounds} rounds of {KILL_TESTS} with {burner_count} burners on '
          f'{os.cpu_count()} cores; output {out}', flush=True)
    with burners(burner_count):
        for i in range(1, rounds + 1):
            r = kill_round(tests, out / f'kill_{i}.xml', out / f'kill_{i}.log', timeout=timeout)
            loads.append(os.getloadavg()[0])
            seen.append(r)
            det = (f', detections {min(r.detections):.2f}-{max(r.detections):.2f} s'
                   if r.detections else '')
            print(f'[stress] kill round {i}/{rounds}: {r.passed} of {r.cases} '
                  f'passed, failed {r.failed or "none"}{det}, {r.wall_s:.0f} s, load '
                  f'{loads[-1]:.1f}', flush=True)
    detections = [d for r in seen for d in r.detections]
    result = {
        'kill_rounds': len(seen), 'burners': burner_count, 'cores': os.cpu_count(),
        'load_avg_1min': round(sum(loads) / len(loads), 2),
        'cases': sum(r.cases for r in seen),
        'passed': sum(r.passed for r in seen),
        'failed': [f'round {i}: {name}' for i, r in enumerate(seen, 1) for name in r.failed],
        'detection_s': [round(min(detections), 3), round(max(detections), 3)]
        if detections else None,
        'wall_s': [round(r.wall_s) for r in seen],
    }
    print(json.dumps(result), flush=True)
    return 0 if all(r.cases and not r.failed for r in seen) else 1


def _terminate(signum: int, _frame: object) -> NoReturn:
    raise SystemExit(128 + signum)


class _Parser(argparse.ArgumentParser):
    """Errors are one line, exit status 2."""

    def error(self, message: str) -> NoReturn:
        print(f'stress.sh: error: {message}', file=sys.stderr)
        raise SystemExit(2)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    ap = _Parser(prog='scripts/stress.sh', description=(__doc__ or '').split('\n\n')[1],
                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--runs', type=int, default=20, help='missions to run (default: %(default)s)')
    ap.add_argument('--burners', type=int, default=6,
                    help='busy processes beside each run (default: %(default)s: 3x the '
                         "machine's 2 cores)")
    ap.add_argument('--scenario', type=Path, default=Path('scenarios/paper.yaml'),
                    help='the scenario YAML (default: %(default)s)')
    ap.add_argument('--seed', type=int, default=1, help='the seed of every run (default: 1)')
    ap.add_argument('--out', type=Path, default=Path('out/stress'),
                    help='output directory: run_<i>/ per mission (default: %(default)s)')
    ap.add_argument('--timeout', type=float, default=300.0,
                    help="each run's launch.sh --timeout, seconds (default: %(default)s)")
    ap.add_argument('--kill-tests', type=int, default=0, metavar='R',
                    help=f'instead of the missions, run every kill test ({KILL_TESTS}) R times '
                         'beside the burners')
    args = ap.parse_args(argv)
    if args.runs < 1 or args.burners < 0 or args.timeout <= 0 or args.kill_tests < 0:
        ap.error('--runs must be >= 1, --kill-tests >= 0, --burners >= 0 and --timeout > 0')
    if not args.scenario.is_file():
        ap.error(f'scenario file {args.scenario} does not exist')
    launch = Path(os.environ.get('REPO_ROOT', '.')) / 'scripts' / 'launch.sh'
    if not launch.is_file():
        ap.error(f'{launch} not found: run scripts/stress.sh from a checkout')
    # Ctrl-C and SIGTERM end the loop through the burners' cleanup (a shell that started this
    # in the background would otherwise leave SIGINT ignored and SIGTERM fatal, burners behind).
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, _terminate)
    if args.kill_tests:
        tests = Path(os.environ.get('REPO_ROOT', '.')) / KILL_TESTS
        if not tests.is_file():
            ap.error(f'{tests} not found: run scripts/stress.sh --kill-tests from a checkout')
        args.out.mkdir(parents=True, exist_ok=True)
        # a round is 14 missions; each case has its own pytest timeout of 240 s
        return kill_rounds(tests, args.kill_tests, args.burners, args.out,
                           timeout=20 * 240.0)
    want = simulate(load_scenario(args.scenario), args.seed).arrays
    args.out.mkdir(parents=True, exist_ok=True)
    seen: list[RunSeen] = []
    loads: list[float] = []
    print(f'[stress] {args.runs} runs of {args.scenario} seed {args.seed} with {args.burners} '
          f'burners on {os.cpu_count()} cores; output {args.out}', flush=True)
    with burners(args.burners):
        for i in range(1, args.runs + 1):
            r = one_run(launch, args.scenario, args.seed, args.out / f'run_{i}', want,
                        timeout=args.timeout)
            loads.append(os.getloadavg()[0])
            seen.append(r)
            print(f'[stress] run {i}/{args.runs}: exit {r.rc}, completed {r.completed}, '
                  f'bit for bit {r.difference is None}'
                  + (f' ({r.difference})' if r.difference else '')
                  + f', taken for dead {r.taken_for_dead or "none"}, suspicions cleared '
                  f'{r.cleared}, {r.wall_s:.1f} s, load {loads[-1]:.1f}', flush=True)
    result = {
        'runs': len(seen), 'burners': args.burners, 'cores': os.cpu_count(),
        'load_avg_1min': round(sum(loads) / len(loads), 2),
        'completed': sum(r.completed for r in seen),
        'bit_for_bit': sum(r.difference is None for r in seen),
        'false_deaths': sum(len(r.taken_for_dead) for r in seen),
        'suspicions_cleared': sum(r.cleared for r in seen),
        'wall_s': [round(r.wall_s, 1) for r in seen],
    }
    print(json.dumps(result), flush=True)
    return 0 if all(r.ok for r in seen) else 1


if __name__ == '__main__':
    raise SystemExit(main())
