"""Benchmark at scale (issue 13; driven by scripts/bench_scale.sh): the ROS-free core's
``simulate`` steps/s against the network size ``N`` and the rounds per step ``L``, on scenarios
made by :mod:`dsn_core.generate` (one ring network, one task: the seed's task 1).

Per ``N`` (``--sizes``): generate the ring with ``L`` as generated (the smallest at which the
error system is stable and the trigger can fire, searched in ``1..--L-max``), then time
``simulate`` over the mission (or ``--steps``): the loop rate is the run's steps over its
wall time less the offline setup (``setup_s``: the tight coefficients of every task, timed on
their own by constructing the robot's controller).
``s_per_delivery`` = loop seconds per step / (N x degree x L), the cost of one neighbour value
applied in one round (a message-equivalent).

Above ``--search-max`` the firing test (tight coefficients per candidate ``L``, quadratic in
``N``) costs minutes per ``L``: such a size gets the smallest *stable* ``L`` (eigenvalues only)
and is timed over ``--steps-large`` steps with ``paper`` bounds (cheap to set up; the sensors'
work per step, which dominates, does not depend on the bound mode; the mission does not
complete), and its tight coefficients are timed once (``tight_setup_s``, up to
``--tight-setup-max``). ``peak_rss_MB``: the process's peak resident memory so far (a
high-water mark over the rows measured up to then, ``getrusage``). A size whose
``rho(Psi(L_max))`` is still >= 1 is not searched; its cost is measured at ``L = L_max`` the
same way and labelled ``stable: false`` (the estimates diverge; only the per-step cost is
meaningful), with ``rho`` at a few larger ``L``.

A size given an ``L`` (``--L-for N=L``, default ``50=301,100=1125``) is not searched: its ring
is built with that ``L``, its spectral radius reported, and its mission timed with ``tight``
bounds like a generated size, so a mission that completes shows that the trigger fires. (The
search costs minutes to hours there: at N = 100 the smallest stable ``L`` is 1057, found with
one eigenvalue problem per ``L``, and each firing test is a tight setup of 25-45 s;
docs/PERFORMANCE.md.)

By ``L`` (``--by-L-size``): the same ``N`` at ``L`` = the generated one times 1, 1.5, 2, 4.

Monte Carlo (``--mc-runs``, default 20): the vectorised engine on every size timed over its
mission (:func:`dsn_core.montecarlo.run_montecarlo`, tight bounds), run-steps per second less
the setup, missions complete, bound violations and peak memory.

In-process ROS (``--ros-sizes``): the mission of the generated scenario with every node in one
process (:func:`dsn_system.inprocess.system`, as ``scripts/bench_ros.py inprocess``); a size
is skipped once one run took longer than ``--ros-budget`` seconds.

As processes (``--process-sizes``, default 4, 12, 25): the generated mission with
``scripts/launch.sh`` (every node its own OS process, recorded, as a user runs it; ``--group
network`` or ``N``: the sensors share processes, as ``launch.sh --group``): steps/s during the
mission, start-up, processes per core, each process's peak memory, CPU seconds, and
whether the recorded trajectory is ``simulate``'s bit for bit; a size is skipped once one
launch took longer than ``--process-budget`` seconds.

Prints progress and numbers; the last line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import resource
import sys
import tempfile
import time
from typing import Any
import warnings

from dsn_core import stability
from dsn_core.bounds import tight_coefficients
from dsn_core.controller import TaskSwitchController
from dsn_core.errors import DsnCoreError, UnstableErrorSystemWarning
from dsn_core.generate import degree, generate, Generated, GenerateOptions, scenario_dict
from dsn_core.montecarlo import run_montecarlo
from dsn_core.scenario import Scenario, scenario_from_dict
from dsn_core.simulate import simulate
from dsn_system.run import GROUP_NODE, group_option


def _ints(text: str) -> list[int]:
    return [int(t) for t in text.split(',') if t.strip()]


def _sizes_L(text: str) -> dict[int, int]:
    """``N=L,N=L``: the L given to a size."""
    out = {}
    for item in (t.strip() for t in text.split(',')):
        if item:
            n, _, L = item.partition('=')
            out[int(n)] = int(L)
    return out


def peak_rss_mb() -> float:
    """The process's peak resident set so far (MB; Linux reports ``ru_maxrss`` in KiB)."""
    return round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)


def timed_simulate(sc: Scenario, horizon: int | None, bounds: str = 'tight',
                   ) -> tuple[int, float, bool]:
    """Steps, wall seconds and mission completion of one ``simulate`` (scenario seed)."""
    t0 = time.perf_counter()
    res = simulate(sc, sc.seed, horizon=horizon, bounds=bounds)
    return res.steps, time.perf_counter() - t0, res.mission_complete


def setup_seconds(sc: Scenario, bounds: str) -> float:
    """Wall seconds of the offline setup: the robot's controller, which computes every task's
    coefficients on construction."""
    t0 = time.perf_counter()
    TaskSwitchController(sc, bounds=bounds)
    return time.perf_counter() - t0


def scenario_file(g: Generated, workdir: Path) -> Path:
    """The generated scenario ``g`` written as ``workdir/ringN.yaml``."""
    path = workdir / f'ring{g.scenario.task(1).network.size}.yaml'
    path.write_text(g.text, encoding='utf-8')
    return path


def core_rate(sc: Scenario, *, steps: int | None, bounds: str = 'tight') -> dict[str, Any]:
    """Loop steps/s of ``simulate`` on ``sc`` (see the module notes): the offline setup is
    timed on its own (the robot's controller, which computes every task's coefficients on
    construction) and taken off the run's wall time."""
    setup = setup_seconds(sc, bounds)
    s, w, done = timed_simulate(sc, steps, bounds)
    net = sc.task(1).network
    loop = max(w - setup, 1e-9) / s
    deg = degree(sc, net.name)
    return {'N': net.size, 'L': net.L, 'degree': deg, 'steps': s, 'wall_s': round(w, 3),
            'mission_complete': done, 'steps_per_s': round(1.0 / loop, 2),
            'end_to_end_steps_per_s': round(s / w, 2), 'setup_s': round(setup, 3),
            'peak_rss_MB': peak_rss_mb(),
            'bounds': bounds, 's_per_delivery': loop / (net.size * deg * net.L)}


def mc_rate(sc: Scenario, runs: int) -> dict[str, Any]:
    """``runs`` missions of ``sc`` in the vectorised Monte Carlo engine (tight bounds): wall
    time, of it the setup (the task's tight coefficients, as in :func:`core_rate`), run-steps
    per second of the rest and the peak memory so far."""
    setup = setup_seconds(sc, 'tight')
    t0 = time.perf_counter()
    mc = run_montecarlo(sc, runs, seed=sc.seed, bounds='tight')
    w = time.perf_counter() - t0
    net = sc.task(1).network
    steps = int(sum(mc.steps))
    loop = w - setup
    return {'N': net.size, 'L': net.L, 'runs': runs, 'run_steps': steps,
            'wall_s': round(w, 3), 'setup_s': round(setup, 3),
            # None: the loop is within the timing noise of the setup (the whole run, nearly).
            'run_steps_per_s': round(steps / loop, 1) if loop > 0.1 * w else None,
            'missions_complete': int(mc.complete.sum()), 'violations': mc.violations(),
            'peak_rss_MB': peak_rss_mb()}


def ring_scenario(N: int, L: int) -> Scenario:
    """The generated ring of ``N`` with ``L`` rounds, not searched (``Psi`` may be unstable)."""
    data, _ = scenario_dict(GenerateOptions(sensors=N), [L])
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', UnstableErrorSystemWarning)
        return scenario_from_dict(data, source=f'<ring {N}, L {L}>')


def _with_L(sc: Scenario, L: int) -> Scenario:
    """``sc`` (one network) with ``L`` rounds everywhere, as a designed scenario."""
    import dataclasses
    net = stability.with_rounds(sc.task(1).network, L)
    return dataclasses.replace(sc, networks={net.name: net},
                               tasks=tuple(dataclasses.replace(t, network=net)
                                           for t in sc.tasks))


def one_size(N: int, args: argparse.Namespace
             ) -> tuple[dict[str, Any], Generated | None, Scenario | None]:
    """The core's numbers for the ring of ``N``, the generated scenario (if any) and the
    scenario timed over its mission (``None``: only a cost per step was timed)."""
    if N in args.L_for:
        sc = ring_scenario(N, args.L_for[N])
        rho = stability.psi_spectral_radius(sc, 1)
        row = core_rate(sc, steps=args.steps)
        row.update(stable=stability.is_stable(rho), rho=round(rho, 4),
                   L_kind='given (--L-for), not searched')
        _print_row(row, f"L = {row['L']} (given; rho(Psi) = {rho:.4f})")
        return row, None, sc
    probe = ring_scenario(N, args.L_max)
    t0 = time.perf_counter()
    rho_end = stability.psi_spectral_radius(probe, 1)
    if not stability.is_stable(rho_end):
        rhos = {L: round(stability.psi_spectral_radius(probe, 1, L), 4)
                for L in args.probe_L if L > args.L_max}
        print(f'  N = {N}: rho(Psi(L_max = {args.L_max})) = {rho_end:.4g} >= 1: not searched; '
              f'rho at larger L: {rhos}; timing at L = {args.L_max}', flush=True)
        row = core_rate(probe, steps=args.steps_large, bounds='paper')
        row.update(stable=False, rho_at_L_max=round(rho_end, 4), rho_at=rhos,
                   note=f'no stable L up to {args.L_max}: the cost at L = {args.L_max}, '
                        'estimates diverge')
        _print_row(row, f'L = {args.L_max} (not stable)')
        return row, None, None
    if N > args.search_max:
        found = stability.smallest_stable_L(probe, 1, L_max=args.L_max)
        assert found is not None
        sc = _with_L(probe, found[0])
        search_s = time.perf_counter() - t0
        row = core_rate(sc, steps=args.steps_large, bounds='paper')
        row.update(stable=True, L_kind='smallest stable (firing search skipped: its tight '
                   'coefficients per L cost minutes at this N)', rho=round(found[1], 4),
                   search_s=round(search_s, 2))
        if N <= args.tight_setup_max:
            t1 = time.perf_counter()
            tc = tight_coefficients(sc, 1)
            row['tight_setup_s'] = round(time.perf_counter() - t1, 2)
            row['tight_converged'] = tc.converged
            row['peak_rss_MB'] = peak_rss_mb()
        _print_row(row, f"L = {row['L']} (smallest stable, found in {row['search_s']} s)")
        return row, None, None
    g = generate(GenerateOptions(sensors=N, L_max=args.L_max), verify=False)
    gen_s = time.perf_counter() - t0
    row = core_rate(g.scenario, steps=args.steps)
    row.update(stable=True, L_kind='as generated (smallest stable and firing)',
               generate_s=round(gen_s, 2))
    _print_row(row, f"L = {row['L']} (generated in {gen_s:.1f} s)")
    return row, g, g.scenario


def _print_row(row: dict[str, Any], what: str) -> None:
    print(f"  N = {row['N']}: {what}, {row['steps']} steps, {row['steps_per_s']:.1f} steps/s "
          f"(end to end {row['end_to_end_steps_per_s']:.1f}, setup {row['setup_s']} s), "
          f"{row['s_per_delivery'] * 1e6:.2f} us per delivery, mission "
          f"{'complete' if row['mission_complete'] else 'NOT complete'}", flush=True)


def by_L(sc: Scenario, args: argparse.Namespace) -> list[dict[str, Any]]:
    """The loop rate of ``sc``'s network at multiples of its ``L``."""
    rows = []
    for f in (1.0, 1.5, 2.0, 4.0):
        row = core_rate(_with_L(sc, int(round(sc.task(1).network.L * f))), steps=args.steps)
        rows.append(row)
        print(f"  N = {row['N']}, L = {row['L']}: {row['steps_per_s']:.1f} steps/s, "
              f"{row['s_per_delivery'] * 1e6:.2f} us per delivery, mission "
              f"{'complete' if row['mission_complete'] else 'NOT complete'}", flush=True)
    return rows


def ros_rate(g: Generated, workdir: Path, budget: float) -> dict[str, Any]:
    """The in-process ROS mission of the generated scenario ``g`` (one network)."""
    import rclpy
    from rclpy.context import Context

    from dsn_system.inprocess import system
    N = g.scenario.task(1).network.size
    path = scenario_file(g, workdir)
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        t0 = time.monotonic()
        with system(ctx, path, executor='events') as sysm:
            sysm.run(timeout=max(budget * 4, 120.0))
            res = sysm.recorder.result()
        wall = time.monotonic() - t0
    finally:
        rclpy.try_shutdown(context=ctx)
    mission = res.extra['mission_wall_seconds']
    L = g.scenario.task(1).network.L
    return {'N': N, 'L': L, 'steps': res.steps, 'mission_complete': res.mission_complete,
            'mission_s': round(mission, 2), 'wall_s': round(wall, 2),
            'steps_per_s': round(res.steps / mission, 2),
            's_per_delivery': mission / res.steps / (N * 2 * L)}


def _peak_rss_kb(pid: int) -> int | None:
    """``VmHWM`` of a live process (KiB), ``None`` once it is gone."""
    try:
        with open(f'/proc/{pid}/status', encoding='ascii') as f:
            for line in f:
                if line.startswith('VmHWM:'):
                    return int(line.split()[1])
    except (OSError, ValueError):
        return None
    return None


def process_rate(g: Generated, workdir: Path, timeout: float,
                 group: str = GROUP_NODE) -> dict[str, Any]:
    """The mission of ``g`` as processes (``scripts/launch.sh --group GROUP``: one per node,
    or the sensors grouped; recorded): steps/s during the mission, start-up (wall less
    mission), each process's peak memory (sampled from ``/proc`` while the run lasts), CPU
    seconds, and whether the recorded run is ``simulate``'s bit for bit."""
    import subprocess

    from dsn_core.simulate import load_trajectory, trajectory_difference
    N = g.scenario.task(1).network.size
    path = scenario_file(g, workdir)
    out = workdir / f'launch{N}'
    root = Path(__file__).resolve().parent.parent
    peak: dict[str, int] = {}
    nodes: dict[str, Any] = {}
    with open(workdir / f'launch{N}.log', 'w', encoding='utf-8') as log:
        proc = subprocess.Popen(['bash', str(root / 'scripts' / 'launch.sh'), '--scenario',
                                 str(path), '--out', str(out), '--timeout', str(timeout),
                                 '--group', group],
                                stdout=log, stderr=subprocess.STDOUT, cwd=root)
        while proc.poll() is None:
            try:
                nodes = json.loads((out / 'nodes.json').read_text(encoding='utf-8'))
            except (OSError, ValueError):
                pass
            for d in nodes.values():    # node -> its process (several share one, --group)
                kb = _peak_rss_kb(int(d['pid']))
                if kb is not None:
                    peak[d['process']] = max(peak.get(d['process'], 0), kb)
            time.sleep(0.5)
    try:
        s = json.loads((out / 'summary.json').read_text(encoding='utf-8'))
        cpu = json.loads((out / 'cpu.json').read_text(encoding='utf-8'))
    except (OSError, ValueError) as exc:
        tail = (workdir / f'launch{N}.log').read_text(encoding='utf-8').splitlines()[-3:]
        return {'N': N, 'error': f'no summary ({exc}): {" / ".join(tail)}'}
    diff = trajectory_difference(load_trajectory(out / 'trajectory.npz'),
                                 simulate(g.scenario, g.scenario.seed).arrays)
    mb = sorted(v / 1024 for v in peak.values())
    mission = s['mission_wall_seconds']
    L = g.scenario.task(1).network.L
    procs = len({d['pid'] for d in nodes.values()})
    return {'N': N, 'L': L, 'group': group, 'processes': procs, 'processes_per_core':
            round(procs / (os.cpu_count() or 1), 1), 'exit_status': proc.returncode,
            'steps': s['steps'], 'mission_complete': s['mission_complete'],
            'bit_for_bit': diff is None, **({} if diff is None else {'difference': diff}),
            'stop_reason': s.get('stop_reason'),
            # Messages sent that the bag lacks (None: not compared, e.g. a stopped run).
            'bag_lost': None if s.get('bag_lost') is None else sum(s['bag_lost'].values()),
            'mission_s': round(mission, 2), 'wall_s': round(s['wall_seconds'], 2),
            'startup_s': round(s['wall_seconds'] - mission, 2),
            'steps_per_s': round(s['steps'] / mission, 2) if mission > 0 else None,
            's_per_delivery': mission / s['steps'] / (N * 2 * L) if s['steps'] else None,
            'process_peak_rss_MB': {'median': round(mb[len(mb) // 2], 1),
                                    'max': round(mb[-1], 1), 'total': round(sum(mb), 1)}
            if mb else None,
            # The nodes still running at the end (the plant may have exited).
            'cpu_s_total': round(sum(cpu.values()), 1)}


def _skipped(out: dict[str, Any], kind: str, key: str, budget: float, N: int,
             made: dict[int, Generated]) -> bool:
    """Whether size ``N`` of part ``kind`` is skipped (said, and noted in
    ``out[kind_skipped]``): the last run's ``key`` seconds were over ``budget``, or there is no
    generated scenario for it."""
    rows = out[f'{kind}_by_N']
    last = rows[-1] if rows else None
    why = None
    if last is not None and last.get(key, 0) > budget:
        why = f"N = {last['N']} took {last[key]} s > {budget:g} s"
    elif N not in made:
        why = f'no generated scenario for N = {N} (see core_by_N)'
    if why is not None:
        out[f'{kind}_skipped'].append({'N': N, 'reason': why})
        print(f'  N = {N}: skipped ({why})', flush=True)
    return why is not None


def fit(rows: list[dict[str, Any]], per_round: bool = False) -> dict[str, Any]:
    """``seconds per step = a + b N degree L`` (with ``per_round``: ``a + r L + b N degree
    L``, the fixed cost of a round's few numpy calls apart) over the core rows, by least
    squares with nonnegative coefficients on the relative residuals (each row weighted by
    ``1 / its seconds per step``: unweighted, the slowest row alone decides the line)."""
    import numpy as np
    from scipy.optimize import nnls
    x = np.array([r['N'] * r['degree'] * r['L'] for r in rows], dtype=float)
    y = np.array([1.0 / r['steps_per_s'] for r in rows])
    cols = [np.ones_like(x)] + ([np.array([r['L'] for r in rows], dtype=float)]
                                if per_round else []) + [x]
    M = np.stack(cols, axis=1)
    coef, _ = nnls(M / y[:, None], np.ones_like(y))     # no cost is negative
    rel = np.abs(M @ coef - y) / y
    out = {'rows': len(rows), 'fixed_s_per_step': float(coef[0]),
           's_per_delivery': float(coef[-1]), 'max_rel_residual': float(rel.max())}
    if per_round:
        out['s_per_round'] = float(coef[1])
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--sizes', type=_ints, default=[4, 12, 25, 50, 100])
    p.add_argument('--by-L-size', type=int, default=12, dest='by_L_size')
    p.add_argument('--ros-sizes', type=_ints, default=[4, 12, 25], dest='ros_sizes')
    p.add_argument('--ros-budget', type=float, default=120.0, dest='ros_budget',
                   help='skip the larger ROS sizes once a run took longer (s)')
    p.add_argument('--L-max', type=int, default=400, dest='L_max')
    p.add_argument('--probe-L', type=_ints, default=[1000, 2000, 3000], dest='probe_L',
                   help='L at which rho is reported for a size not stable at L_max')
    p.add_argument('--steps', type=int, default=None,
                   help='steps of the long run (default: the mission)')
    p.add_argument('--search-max', type=int, default=25, dest='search_max',
                   help='largest N whose L is generated (smallest stable and firing); above '
                   'it, the smallest stable L (the firing test costs minutes per L there)')
    p.add_argument('--tight-setup-max', type=int, default=50, dest='tight_setup_max',
                   help='above --search-max, time the tight coefficients once up to this N')
    p.add_argument('--steps-large', type=int, default=80, dest='steps_large',
                   help='steps of the long run above --search-max or without a stable L')
    p.add_argument('--L-for', type=_sizes_L, default={50: 301, 100: 1125}, dest='L_for',
                   help="sizes given their L instead of searched, as 'N=L,N=L' (default "
                   "'50=301,100=1125'; '' searches every size)")
    p.add_argument('--mc-runs', type=int, default=20, dest='mc_runs',
                   help='runs of each mission in the vectorised Monte Carlo (0: none)')
    p.add_argument('--process-sizes', type=_ints, default=[4, 12, 25], dest='process_sizes',
                   help="sizes run as processes with scripts/launch.sh ('': none)")
    p.add_argument('--process-budget', type=float, default=300.0, dest='process_budget',
                   help='skip the larger process sizes once a launch took longer (s)')
    p.add_argument('--group', type=group_option, default=GROUP_NODE,
                   help="the process runs' launch.sh --group (default: %(default)s)")
    p.add_argument('--no-ros', action='store_true', dest='no_ros',
                   help='no in-process ROS and no process runs')
    args = p.parse_args()
    if (any(n < 2 for n in args.sizes) or args.L_max < 1 or args.steps_large < 1
            or any(L < 1 for L in args.L_for.values()) or args.mc_runs < 0):
        print('bench_scale: error: sizes must be >= 2, --L-max, --steps-large and every '
              '--L-for L >= 1, --mc-runs >= 0', file=sys.stderr)
        return 2
    out: dict[str, Any] = {'core_by_N': [], 'core_by_L': [], 'mc_by_N': [], 'ros_by_N': [],
                           'ros_skipped': [], 'process_by_N': [], 'process_skipped': []}
    try:
        print(f'core: simulate, one ring network, L as generated (L_max {args.L_max})',
              flush=True)
        made: dict[int, Generated] = {}
        missions: dict[int, Scenario] = {}
        for N in args.sizes:
            row, g, sc = one_size(N, args)
            out['core_by_N'].append(row)
            if g is not None:
                made[N] = g
            if sc is not None:
                missions[N] = sc
        if args.mc_runs:
            print(f'core: vectorised Monte Carlo, {args.mc_runs} runs of each mission',
                  flush=True)
            def rate(r: float | None) -> str:
                return 'the setup is nearly all of it' if r is None else f'{r:.0f} run-steps/s'

            for N, sc in missions.items():
                row = mc_rate(sc, args.mc_runs)
                out['mc_by_N'].append(row)
                print(f"  N = {N}, L = {row['L']}: {row['runs']} runs, {row['run_steps']} "
                      f"run-steps in {row['wall_s']} s (setup {row['setup_s']} s), "
                      f"{rate(row['run_steps_per_s'])}, "
                      f"{row['missions_complete']} missions complete, violations "
                      f"{row['violations']}, peak {row['peak_rss_MB']} MB", flush=True)
        gL = made.get(args.by_L_size) or generate(
            GenerateOptions(sensors=args.by_L_size, L_max=args.L_max), verify=False)
        print(f'core: by L, N = {args.by_L_size}', flush=True)
        out['core_by_L'] = by_L(gL.scenario, args)
        if not args.no_ros:
            print('ROS in process: the generated mission, every node in one process',
                  flush=True)
            with tempfile.TemporaryDirectory(prefix='bench_scale_') as tmp:
                for N in args.ros_sizes:
                    if _skipped(out, 'ros', 'mission_s', args.ros_budget, N, made):
                        continue
                    row = ros_rate(made[N], Path(tmp), args.ros_budget)
                    out['ros_by_N'].append(row)
                    print(f"  N = {N}: L = {row['L']}, {row['steps']} steps in "
                          f"{row['mission_s']} s, {row['steps_per_s']:.1f} steps/s, "
                          f"{row['s_per_delivery'] * 1e6:.1f} us per delivery, mission "
                          f"{'complete' if row['mission_complete'] else 'NOT complete'}",
                          flush=True)
        if args.process_sizes and not args.no_ros:
            print(f'as processes: scripts/launch.sh --group {args.group}, recorded', flush=True)
            with tempfile.TemporaryDirectory(prefix='bench_scale_') as tmp:
                for N in args.process_sizes:
                    if _skipped(out, 'process', 'wall_s', args.process_budget, N, made):
                        continue
                    row = process_rate(made[N], Path(tmp), 4 * args.process_budget,
                                       args.group)
                    out['process_by_N'].append(row)
                    if 'error' in row:
                        print(f"  N = {N}: {row['error']}", flush=True)
                        continue
                    mem = row['process_peak_rss_MB'] or {}
                    print(f"  N = {N}: L = {row['L']}, {row['processes']} processes "
                          f"({row['processes_per_core']} per core), {row['steps']} steps in "
                          f"{row['mission_s']} s ({row['steps_per_s']} steps/s), start-up "
                          f"{row['startup_s']} s, peak memory per process {mem.get('median')} MB "
                          f"(max {mem.get('max')}, all {mem.get('total')}), bit for bit: "
                          f"{row['bit_for_bit']}, bag lost {row['bag_lost']}, mission "
                          f"{'complete' if row['mission_complete'] else 'NOT complete'}",
                          flush=True)
    except DsnCoreError as exc:
        print(f'bench_scale: error: {exc}', file=sys.stderr)
        return 2
    out['core_fit'] = fit(out['core_by_N'] + out['core_by_L'])
    f = out['core_fit']
    print(f"core fit over {f['rows']} rows: seconds per step = {f['fixed_s_per_step']:.3g} + "
          f"{f['s_per_delivery']:.3g} x N x degree x L (largest relative residual "
          f"{f['max_rel_residual']:.2f})", flush=True)
    out['core_fit_per_round'] = f = fit(out['core_by_N'] + out['core_by_L'], per_round=True)
    print(f"  with a cost per round: {f['fixed_s_per_step']:.3g} + {f['s_per_round']:.3g} x L "
          f"+ {f['s_per_delivery']:.3g} x N x degree x L (largest relative residual "
          f"{f['max_rel_residual']:.2f})", flush=True)
    print(json.dumps(out))
    return 0


if __name__ == '__main__':
    sys.exit(main())
