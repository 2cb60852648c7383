"""``dsn-nav``: the command line of the ROS-free core.

Commands: ``certify``, ``simulate``, ``montecarlo``, ``compare``, ``losssweep``, ``generate``
(a scenario at scale, :mod:`dsn_core.generate`), and those of
the installed plugins: every entry point of group :data:`PLUGIN_GROUP` (``dsn_nav.commands``) is
a callable ``register(sub)`` that adds its subparser to ``sub`` (the subparsers action; its
``parser_class`` makes errors one line) and sets ``handler=`` (``args -> exit status``) with
``set_defaults``. The core imports no plugin package: ``replay`` (``info``, ``analyze``,
``verify``, ``play`` on a recorded bag, the only command that needs ROS) is registered by
``dsn_bag`` (``dsn_bag.cli``); without it, ``dsn-nav replay`` says that it needs ``dsn_bag``.
Bad input (a scenario that fails validation, a bad
flag, an unwritable output directory, a path that is not a run's bag) prints one line
``dsn-nav: error: ...`` and exits with status 2, never a traceback; ``replay verify`` exits 1
naming the first recorded message the core does not reproduce. A warning of the core
(:class:`~dsn_core.errors.DsnCoreWarning`, e.g. a task network whose error system is unstable
at its configured ``L``) prints once as one line ``dsn-nav: warning: ...`` on stderr and the
command goes on. ``simulate`` exits 0 when the run ends (mission complete, horizon reached, or
stopped by faults; see ``mission_complete`` and ``stop_reason`` in its summary) and
:data:`EXIT_DIVERGED` (3) when it stopped because the true state or an estimate stopped being
finite (its files are written, with the rows up to there).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
import csv
from importlib.metadata import entry_points
import json
import os
from pathlib import Path
import shlex
import sys
import time
from typing import Any, NoReturn

import numpy as np

from dsn_core import blas
from dsn_core.bounds import BOUND_MODES, DEFAULT_WINDOW
from dsn_core.errors import DsnCoreError, one_line_warnings
from dsn_core.faults import Fault
from dsn_core.loss import bounds_note, CERTIFIED_NOTE, LossModel, RecordedReceipts
from dsn_core.scenario import DISTRIBUTIONS, load_scenario, Scenario, with_noise
from dsn_core.stability import DEFAULT_L_MAX
from dsn_core.sweep import DEFAULT_PROBABILITIES

EXIT_USAGE = 2
EXIT_MISMATCH = 1
#: ``simulate``: the run stopped because the true state or an estimate stopped being finite.
EXIT_DIVERGED = 3
#: Entry-point group of the plugin commands (see the module docstring).
PLUGIN_GROUP = 'dsn_nav.commands'
#: Plugin commands the documentation promises: name -> (providing package, help).
KNOWN_PLUGINS = {'replay': ('dsn_bag', 'a recorded run (rosbag2 MCAP bag, scripts/launch.sh '
                            'DIR/bag): info, analyze, verify, repair, play')}


class UsageError(Exception):
    """Bad command-line input: reported as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line and exit status 2."""

    def error(self, message: str) -> NoReturn:
        raise UsageError(f'{self.prog}: {message}')


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected a positive integer, got {text!r}') from None
    if value < 1:
        raise argparse.ArgumentTypeError(f'expected a positive integer, got {text!r}')
    return value


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        msg = f'expected a non-negative integer, got {text!r}'
        raise argparse.ArgumentTypeError(msg) from None
    if value < 0 or value >= 2 ** 63:
        raise argparse.ArgumentTypeError(f'seed must be in [0, 2^63), got {text!r}')
    return value


def _probability(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected a probability, got {text!r}') from None
    if not 0.0 <= value < 1.0:      # also rejects nan
        raise argparse.ArgumentTypeError(f'probability must lie in [0, 1), got {text!r}')
    return value


def _probabilities(text: str) -> list[float]:
    parts = [t.strip() for t in text.split(',')]
    if not parts or any(not t for t in parts):
        raise argparse.ArgumentTypeError(f'expected comma-separated probabilities, got {text!r}')
    return [_probability(t) for t in parts]


def _fault(text: str) -> Fault:
    parts = text.split(':')
    try:
        if len(parts) not in (2, 3):
            raise ValueError
        nums = [int(p) for p in parts]
        f = Fault(t=nums[0], sensor=nums[1], redo=nums[2] if len(nums) == 3 else None)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected T:SENSOR or T:SENSOR:REDO (integers), got '
                                         f'{text!r}') from None
    if f.t < 1:
        raise argparse.ArgumentTypeError(f'step must be >= 1, got {text!r}')
    return f


def out_dir(path: Path) -> Path:
    if path.exists() and not path.is_dir():
        raise UsageError(f'--out {path}: exists and is not a directory')
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f'--out {path}: cannot create: {exc.strerror}') from None
    return path


#: Help texts shared by several subcommands.
_SCENARIO_HELP = 'scenario YAML file (e.g. scenarios/paper.yaml)'
_BOUNDS_HELP = ('trigger bounds: tight (certified, ours), paper (Algorithm 3 as published) or '
                'oracle (true distance, simulation only) (default: %(default)s)')


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``dsn-nav``."""
    p = _Parser(prog='dsn-nav', description='Navigate a robot with switching distributed '
                'sensor networks: certify, simulate and Monte-Carlo a scenario (ROS-free).')
    sub = p.add_subparsers(dest='command', required=True, parser_class=_Parser)

    c = sub.add_parser('certify', help='gains, Theorem 1 and 2 figures and bounds per task')
    c.add_argument('scenario', type=Path, help=_SCENARIO_HELP)
    c.add_argument('--json', action='store_true', help='print JSON instead of text')
    c.add_argument('--search-L', action='store_true', dest='search_L',
                   help='search L = 1..L_MAX for the smallest L at which the error system '
                   'of each task is stable and its trigger can fire, for every task (default: '
                   'only for tasks whose error system is unstable at the configured L)')
    c.add_argument('--L-max', type=_positive_int, default=DEFAULT_L_MAX, dest='L_max',
                   metavar='L_MAX', help='end of the search over L (default: %(default)s)')

    s = sub.add_parser('simulate', help='one run: summary.json and trajectory.npz')
    s.add_argument('scenario', type=Path, help=_SCENARIO_HELP)
    s.add_argument('--seed', type=_seed, default=None,
                   help='noise seed, an integer in [0, 2^63) (default: the scenario seed)')
    s.add_argument('--bounds', choices=BOUND_MODES, default='tight', help=_BOUNDS_HELP)
    s.add_argument('--horizon', type=_positive_int, default=None,
                   help='maximum steps (default: the scenario horizon)')
    s.add_argument('--out', type=Path, default=Path('out/simulate'),
                   help='output directory, created if missing (default: %(default)s)')
    s.add_argument('--fault', type=_fault, action='append', default=[],
                   metavar='T:SENSOR[:REDO]',
                   help='sensor SENSOR is found dead while the robot waits for x_hat(T) '
                   '(repeatable; what a ROS run records in its summary): the survivors redo '
                   'the steps from REDO (default T-1) on with the network re-designed for '
                   'them, or the mission stops')
    s.add_argument('--loss', type=_probability, default=None, metavar='P',
                   help='each consensus value (receiver, sender, round) is lost with '
                   'probability P in [0, 1) (loss seed = --seed; default: lock-step, nothing '
                   'lost); the tight bound follows the realised pattern')
    s.add_argument('--receipts', type=Path, default=None, metavar='NPZ',
                   help='replay the receipt masks of a run (its receipts.npz, written by '
                   'simulate with --loss or --receipts); excludes --loss')
    s.add_argument('--figures', action='store_true',
                   help='also draw the message-loss figures into --out: links_lost.png (which '
                   'links lost values when) and error_vs_bound.png (the errors against the '
                   'bounds certified for the realised pattern); needs --loss or --receipts')
    _window_option(s)

    m = sub.add_parser('montecarlo', help='many runs (vectorised): metrics CSV and figures')
    m.add_argument('scenario', type=Path, help=_SCENARIO_HELP)
    m.add_argument('--runs', type=_positive_int, default=100,
                   help='number of runs (default: %(default)s)')
    m.add_argument('--seed', type=_seed, default=None,
                   help='seed of run 0; run j uses seed + j (default: the scenario seed)')
    m.add_argument('--bounds', choices=BOUND_MODES, default='tight', help=_BOUNDS_HELP)
    m.add_argument('--horizon', type=_positive_int, default=None,
                   help='maximum steps per run (default: the scenario horizon)')
    m.add_argument('--out', type=Path, default=Path('out/montecarlo'),
                   help='output directory, created if missing (default: %(default)s)')
    m.add_argument('--no-figures', action='store_true',
                   help='write the CSV and JSON files only, not the PNG figures')
    m.add_argument('--loss', type=_probability, default=None, metavar='P',
                   help='each consensus value (receiver, sender, round) is lost with '
                   'probability P in [0, 1) (run j: loss seed = seed + j); the tight bound '
                   'follows the realised pattern')
    m.add_argument('--noise', choices=DISTRIBUTIONS, default=None,
                   help="draw all three noise sources (process, measurement, initial error) "
                   "from this distribution, half-widths as in the scenario: corner puts "
                   "every element at its bound (default: the scenario's)")
    _chunk_option(m)
    _window_option(m)

    k = sub.add_parser('compare', help="the paper's Fig. 6: ours vs CKFFC vs CSGEFC vs "
                       'reference input over task 1')
    k.add_argument('scenario', type=Path, help=_SCENARIO_HELP)
    k.add_argument('--runs', type=_positive_int, default=100,
                   help='runs per method (default: %(default)s)')
    k.add_argument('--seed', type=_seed, default=None,
                   help='seed of run 0; run j uses seed + j (default: the scenario seed)')
    k.add_argument('--steps', type=_positive_int, default=400,
                   help='steps t = 1..STEPS of task 1 to compare (default: %(default)s)')
    k.add_argument('--out', type=Path, default=Path('out/compare'),
                   help='output directory, created if missing (default: %(default)s)')

    w = sub.add_parser('losssweep', help='emulated message loss: success rate, switching delay, '
                       'bound violations and false target claims vs loss probability p')
    w.add_argument('scenario', type=Path, help=_SCENARIO_HELP)
    w.add_argument('--runs', type=_positive_int, default=100,
                   help='runs per p (default 100; scripts/results.sh asks for 1000)')
    w.add_argument('--p', type=_probabilities, default=list(DEFAULT_PROBABILITIES),
                   metavar='P,P,...', help='loss probabilities per value, in [0, 1) (default '
                   f"{','.join(f'{q:g}' for q in DEFAULT_PROBABILITIES)}; 0 is always run)")
    w.add_argument('--seed', type=_seed, default=None,
                   help='seed of run 0; run j uses noise and loss seed seed + j '
                   '(default: the scenario seed)')
    w.add_argument('--bounds', choices=BOUND_MODES, default='tight', help=_BOUNDS_HELP)
    w.add_argument('--horizon', type=_positive_int, default=None,
                   help='maximum steps per run (default: the scenario horizon)')
    w.add_argument('--out', type=Path, default=Path('out/losssweep'),
                   help='output directory, created if missing (default: %(default)s)')
    _chunk_option(w)
    _window_option(w)

    _generate_parser(sub)
    _add_plugins(sub)
    return p


def _generate_parser(sub: Any) -> None:
    from dsn_core.generate import GRAPHS
    g = sub.add_parser('generate', help='write a scenario YAML at scale: K networks of N '
                       'sensors (ring, grid or random geometric), one reachable task each')
    g.add_argument('--out', type=Path, required=True, metavar='FILE',
                   help='the scenario YAML to write (its directory must exist)')
    g.add_argument('--sensors', type=int, required=True, metavar='N',
                   help='sensors per network (N >= 2)')
    g.add_argument('--networks', type=int, default=1, metavar='K',
                   help='networks, one task each (K >= 1; default: %(default)s)')
    g.add_argument('--graph', choices=GRAPHS, default='ring',
                   help='graph of every network (default: %(default)s)')
    g.add_argument('--seed', type=_seed, default=1,
                   help='seed of the random geometric graphs and the scenario seed '
                   '(default: %(default)s)')
    g.add_argument('--L', type=_positive_int, default=None, metavar='L',
                   help='consensus rounds per step of every network (default: per network, '
                   'the smallest L at which the error system is stable and the trigger can '
                   'fire, searched in 1..L_MAX)')
    g.add_argument('--L-max', type=_positive_int, default=DEFAULT_L_MAX, dest='L_max',
                   metavar='L_MAX', help='end of the search over L (default: %(default)s)')
    g.add_argument('--no-verify', action='store_true',
                   help='do not simulate the generated mission once to check that it '
                   'completes (default: check, and say so in the file)')
    g.set_defaults(handler=cmd_generate)


def _chunk_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--chunk', type=_positive_int, default=None, metavar='RUNS',
                        help='runs computed at once; memory grows with it, the results do not '
                        'change (under loss the bounds agree to rounding) (default: as many as '
                        'fit in about 256 MiB, at most 1000)')


def _window_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--window', type=_positive_int, default=DEFAULT_WINDOW, metavar='K',
                        help='window K of the realised-pattern bound under loss, in steps '
                        f'(integer >= 1, default {DEFAULT_WINDOW}; SPEC 5.6)')


def _add_plugins(sub: Any) -> None:
    """Let every installed ``dsn_nav.commands`` entry point add its subcommand to ``sub``.

    A plugin that cannot be loaded (its package or ROS missing) is left out; a command of
    :data:`KNOWN_PLUGINS` that no plugin added gets a stand-in that says what to install.
    """
    missing: dict[str, str] = {}
    for ep in sorted(entry_points(group=PLUGIN_GROUP), key=lambda e: e.name):
        try:
            register: Callable[[Any], None] = ep.load()
        except ImportError as exc:
            missing[ep.name] = str(exc)
            continue
        register(sub)
    for name, (package, help_text) in KNOWN_PLUGINS.items():
        if name not in sub.choices:
            _add_stand_in(sub, name, package, help_text, missing.get(name))


def _add_stand_in(sub: Any, name: str, package: str, help_text: str,
                  why: str | None) -> None:
    """``dsn-nav NAME ...`` when the plugin package providing ``NAME`` is not installed."""
    msg = (f'{name} needs the {package} package, which cannot be loaded: {why}' if why else
           f'{name} needs the {package} package, which is not installed (no '
           f'{PLUGIN_GROUP} entry point {name!r}; scripts/setup.sh installs it)')

    def handler(args: argparse.Namespace) -> int:
        raise UsageError(msg)

    stand_in = sub.add_parser(name, help=help_text, add_help=False)
    stand_in.add_argument('rest', nargs=argparse.REMAINDER,
                          help=f'the arguments of {name} (it needs {package})')
    stand_in.set_defaults(handler=handler)


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected a positive number, got {text!r}') from None
    if not value > 0 or value == float('inf'):
        raise argparse.ArgumentTypeError(f'expected a positive number, got {text!r}')
    return value


def _end_progress() -> None:
    if sys.stderr.isatty():
        sys.stderr.write('\n')


def cmd_certify(args: argparse.Namespace) -> int:
    from dsn_core.certify import certify, format_certify
    sc = load_scenario(args.scenario)
    rep = certify(sc, search_L=True if args.search_L else None, L_max=args.L_max)
    print(json.dumps(rep, indent=2) if args.json else format_certify(rep))
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    from dsn_core.simulate import simulate
    if args.figures and args.loss is None and args.receipts is None:
        raise UsageError('--figures: the message-loss figures need a receipt pattern; give '
                         '--loss P or --receipts NPZ')
    sc = load_scenario(args.scenario)
    out = out_dir(args.out)
    seed = sc.seed if args.seed is None else args.seed
    t0 = time.perf_counter()
    receipts: LossModel | RecordedReceipts | None = None
    if args.loss is not None and args.receipts is not None:
        raise UsageError('--loss and --receipts exclude each other')
    if args.loss is not None:
        receipts = LossModel(args.loss, seed)
    elif args.receipts is not None:
        receipts = _load_receipts(args.receipts)
    unknown = sorted({f.sensor for f in args.fault} - set(sc.sensors))
    if unknown:
        raise UsageError(f'--fault: unknown sensor id(s) {unknown} (the scenario has '
                         f'{sorted(sc.sensors)})')
    res = simulate(sc, seed, bounds=args.bounds, horizon=args.horizon, receipts=receipts,
                   window=args.window, faults=args.fault)
    res.extra['wall_seconds'] = time.perf_counter() - t0
    res.extra.setdefault('loss_probability', 0.0)
    res.extra.setdefault('consensus_weights', 'alpha')
    res.write(out)
    s = res.summary()
    status = 'complete' if s['mission_complete'] else 'NOT complete'
    print(f"{sc.name} seed {seed} bounds {args.bounds}: mission {status} after {s['steps']} "
          f"steps, switches at {s['switch_times']}, bound violations {s['bound_violations']}")
    if receipts is not None:
        print(f"receipt pattern {s['receipt_pattern']}: {s['uncertified_steps']} step(s) "
              f'without a certificate; {CERTIFIED_NOTE}')
    if s.get('stop_reason'):
        print(f"mission stopped: {s['stop_reason']}")
    from dsn_core.figures import loss_figures, run_figures
    made = run_figures(sc, res.arrays, out, title=f'{sc.name} seed {seed} ({args.bounds})')
    if args.figures:
        made += loss_figures(out, out, scenario=sc)
    print(f'wrote {out / "summary.json"}, {out / "trajectory.npz"} and '
          + ', '.join(p.name for p in made))
    return EXIT_DIVERGED if s.get('diverged') else 0


def _load_receipts(path: Path) -> RecordedReceipts:
    """A run's ``receipts.npz``, or one :class:`UsageError` line saying why not."""
    try:
        with np.load(path) as data:
            return RecordedReceipts.from_arrays({k: np.array(data[k]) for k in data.files})
    except (OSError, ValueError, KeyError) as exc:
        raise UsageError(f'--receipts {path}: not a receipts.npz of a run ({exc})') from None


def _stats(values: np.ndarray[Any, Any]) -> dict[str, float | None]:
    v = values[values >= 0].astype(float)
    if v.size == 0:
        return {'mean': None, 'std': None, 'min': None, 'max': None, 'count': 0}
    return {'mean': float(v.mean()), 'std': float(v.std()), 'min': float(v.min()),
            'max': float(v.max()), 'count': int(v.size)}


def _write_csv(path: Path, columns: dict[str, np.ndarray[Any, Any]]) -> None:
    names = list(columns)
    rows = zip(*(columns[n] for n in names), strict=True)
    with open(path, 'w', newline='', encoding='utf-8') as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for row in rows:
            w.writerow(['' if (isinstance(v, float) and np.isnan(v)) else
                        (f'{v:.10g}' if isinstance(v, float) else v) for v in
                        (x.item() if hasattr(x, 'item') else x for x in row)])


def montecarlo_summary(sc: Scenario, mc: Any, wall: float) -> dict[str, Any]:
    """``summary.json`` of a Monte Carlo experiment (a :class:`~dsn_core.montecarlo.\
MonteCarloStats`)."""
    v = mc.violations()
    return {
        'scenario': sc.name, 'scenario_file': sc.source, 'bounds': mc.bounds,
        'bounds_note': ('oracle uses the true state: simulation only') if mc.bounds == 'oracle'
        else None,
        'noise': {'process': sc.process_noise.distribution,
                  'measurement': sc.measurement_noise.distribution,
                  'initial_error': sc.initial_error.distribution},
        'runs': mc.runs, 'seeds': [mc.seed, mc.seed + mc.runs - 1],
        'success_rate': float(np.mean(mc.complete)),
        'failed_seeds': [mc.seed + int(j) for j in np.nonzero(~mc.complete)[0]],
        'switch_time_stats': {f'task_{k + 1}': _stats(mc.switch_times[:, k])
                              for k in range(len(sc.tasks))},
        'mission_steps': _stats(np.where(mc.complete, mc.steps, -1)),
        'bound_violations': v['estimation'] + v['tracking'],
        'bound_violations_by_kind': v,
        'max_error_over_bound': mc.max_error_over_bound,
        'max_error_over_bound_after_t1': mc.max_error_over_bound_after_t1,
        'chunk': mc.chunk,
        'wall_seconds': wall,
        'loss_probability': 0.0 if mc.loss is None else mc.loss.probability,
        'loss_seeds': (None if mc.loss is None
                       else [mc.loss.seed, mc.loss.for_run(mc.runs - 1).seed]),
        'consensus_weights': 'alpha' if mc.loss is None else 'alpha over the received values',
        **({} if mc.loss is None else {'bounds_note': bounds_note(mc.bounds, mc.loss),
                                       'window': mc.window,
                                       'uncertified_steps': mc.uncertified_steps}),
    }


def _montecarlo_progress(runs: int) -> Callable[[int, int, int, int], None]:
    """Progress of a chunked Monte Carlo on stderr: a bar on a terminal, else a line every
    10 % (chunk, step, seconds so far)."""
    tty = sys.stderr.isatty()
    state = {'last': -1}
    t0 = time.perf_counter()

    def report(chunk: int, chunks: int, step: int, horizon: int) -> None:
        pct = int(100 * (chunk + min(step / max(horizon, 1), 1.0)) / chunks)
        where = f'chunk {chunk + 1}/{chunks}, step {step}/{horizon}'
        if tty:
            bar = '#' * (pct // 5)
            sys.stderr.write(f'\rmontecarlo {runs} runs [{bar:<20}] {pct:3d}% ({where})')
            sys.stderr.flush()
        elif pct // 10 != state['last']:
            state['last'] = pct // 10
            sys.stderr.write(f'montecarlo {runs} runs: {pct}% ({where}, '
                             f'{time.perf_counter() - t0:.0f} s)\n')
    return report


def cmd_montecarlo(args: argparse.Namespace) -> int:
    from dsn_core import figures
    from dsn_core.montecarlo import default_chunk, run_montecarlo_chunked
    sc = load_scenario(args.scenario)
    if args.noise is not None:
        sc = with_noise(sc, args.noise)
    out = out_dir(args.out)
    seed = sc.seed if args.seed is None else args.seed
    chunk = default_chunk(sc, args.horizon) if args.chunk is None else args.chunk
    t0 = time.perf_counter()
    loss = None if args.loss is None else LossModel(args.loss, seed)
    mc = run_montecarlo_chunked(sc, args.runs, chunk=chunk, seed=seed, bounds=args.bounds,
                                horizon=args.horizon, progress=_montecarlo_progress(args.runs),
                                loss=loss, window=args.window)
    _end_progress()
    wall = time.perf_counter() - t0
    summ = montecarlo_summary(sc, mc, wall)
    (out / 'summary.json').write_text(json.dumps(summ, indent=2) + '\n', encoding='utf-8')
    _write_csv(out / 'metrics.csv', mc.metrics())
    np.savetxt(out / 'switch_times.csv', mc.switch_times, fmt='%d', delimiter=',',
               header=','.join(f'task_{k + 1}' for k in range(len(sc.tasks))), comments='')
    made = []
    if not args.no_figures:
        made = [figures.fig_errors(mc, out / 'fig3_errors.png'),
                figures.fig_trajectory(mc.sample, out / 'fig4_trajectory.png'),
                figures.fig_trigger(mc.sample, out / 'fig5_trigger.png')]
    ratio = summ['max_error_over_bound']
    ratio_t2 = summ['max_error_over_bound_after_t1']
    print(f"{sc.name}: {args.runs} runs, bounds {args.bounds}: success rate "
          f"{summ['success_rate']:.3f}, bound violations {summ['bound_violations']}, "
          f'{wall:.2f} s')
    print(f"  largest error / bound: estimation {_fmt(ratio['estimation'], '.4f')}, tracking "
          f"{_fmt(ratio['tracking'], '.4f')} (t >= 2: {_fmt(ratio_t2['tracking'], '.4f')}; "
          'at t = 1 the tracking bound is the initial error itself)')
    for k in range(len(sc.tasks)):
        st = summ['switch_time_stats'][f'task_{k + 1}']
        if st['count']:
            print(f"  task {k + 1} accomplished at t = {st['mean']:.1f} +- {st['std']:.1f} "
                  f"(min {st['min']:.0f}, max {st['max']:.0f})")
    if loss is not None:
        print(f'message loss p = {loss.probability:g}: {CERTIFIED_NOTE}')
    print(f'wrote {out}/summary.json, metrics.csv, switch_times.csv'
          + (', ' + ', '.join(p.name for p in made) if made else ''))
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from dsn_core import figures
    from dsn_core.baselines import compare_task1
    sc = load_scenario(args.scenario)
    out = out_dir(args.out)
    seed = sc.seed if args.seed is None else args.seed
    curves = compare_task1(sc, args.runs, seed=seed, steps=args.steps)
    cols: dict[str, np.ndarray[Any, Any]] = {'t': np.arange(1, args.steps + 1)}
    cols.update(curves)
    _write_csv(out / 'compare.csv', cols)
    figures.fig_compare(curves, out / 'fig6_compare.png', scenario=sc, runs=args.runs)
    for name, eps in curves.items():
        print(f'  {name:16s} epsilon(t={args.steps}) = {eps[-1]:.4g}, mean over window '
              f'{np.mean(eps):.4g}')
    print(f'wrote {out}/compare.csv and fig6_compare.png')
    return 0


def _fmt(v: Any, spec: str) -> str:
    return '-' if v is None else format(v, spec)


def cmd_losssweep(args: argparse.Namespace) -> int:
    from dsn_core import figures
    from dsn_core.sweep import loss_sweep, sweep_table
    sc = load_scenario(args.scenario)
    out = out_dir(args.out)
    seed = sc.seed if args.seed is None else args.seed

    def report(q: float) -> None:
        sys.stderr.write(f'losssweep: p = {q:g}, {args.runs} runs\n')

    res = loss_sweep(sc, args.p, args.runs, seed=seed, bounds=args.bounds, horizon=args.horizon,
                     window=args.window, chunk=args.chunk, progress=report)
    (out / 'loss_sweep.json').write_text(json.dumps(res, indent=2) + '\n', encoding='utf-8')
    header, rows = sweep_table(res)
    with open(out / 'loss_sweep.csv', 'w', newline='', encoding='utf-8') as fh:
        wr = csv.writer(fh)
        wr.writerow(header)
        for row in rows:
            wr.writerow(['' if v is None else (f'{v:.10g}' if isinstance(v, float) else v)
                         for v in row])
    figures.fig_loss_sweep(res, out / 'loss_sweep.png')
    ntask = len(sc.tasks)
    print(f"{sc.name}: {args.runs} runs per p (seeds {res['seeds'][0]}..{res['seeds'][1]}), "
          f"bounds {args.bounds}, alpha over the received values, window {args.window}, "
          f"{res['wall_seconds']:.1f} s")
    head = ('     p  success' + ''.join(f'  task{k} delay mean/max' for k in range(1, ntask + 1))
            + '  runs>bound  violating steps  false claims  false done  run-steps/s')
    print(head)
    for r in res['rows']:
        cells = ''.join(f"  {_fmt(r['delay'][f'task_{k}']['mean'], '8.2f')} /"
                        f"{_fmt(r['delay'][f'task_{k}']['max'], '5.0f')}     "
                        for k in range(1, ntask + 1))
        print(f"{r['p']:6.2f}  {100 * r['success_rate']:6.1f}%{cells}"
              f"  {100 * r['violation_run_fraction']:8.1f}%  {r['violating_steps']:15d}"
              f"  {r['false_target_claims']['steps']:12d}"
              f"  {r['false_accomplishments']['tasks']:10d}"
              f"  {_fmt(r['run_steps_per_second'], '11.0f')}")
    print('false claims: steps with f <= R although the true position was outside the target; '
          'false done: tasks declared accomplished at such a step')
    print(f"note: {res['bounds_note']}")
    print(f'wrote {out}/loss_sweep.json, loss_sweep.csv, loss_sweep.png')
    return 0


def _writable_file(path: Path) -> None:
    """One :class:`UsageError` line unless ``path`` can be written as a file."""
    parent = path.parent if str(path.parent) else Path('.')
    if path.is_dir():
        raise UsageError(f'--out {path}: is a directory')
    if not parent.is_dir():
        raise UsageError(f'--out {path}: directory {parent} does not exist')
    if not os.access(parent, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise UsageError(f'--out {path}: not writable')


def cmd_generate(args: argparse.Namespace) -> int:
    from dsn_core.generate import generate, GenerateOptions
    opts = GenerateOptions(sensors=args.sensors, networks=args.networks, graph=args.graph,
                           seed=args.seed, L=args.L, L_max=args.L_max)
    opts.check()
    _writable_file(args.out)
    command = 'dsn-nav ' + shlex.join(getattr(args, 'argv', None) or sys.argv[1:])
    gen = generate(opts, command=command, verify=not args.no_verify)
    try:
        args.out.write_text(gen.text, encoding='utf-8')
    except OSError as exc:
        raise UsageError(f'--out {args.out}: cannot write: {exc.strerror}') from None
    Ls = [net['L'] for net in gen.data['networks']]
    print(f"wrote {args.out}: {gen.data['name']}, {opts.networks} network(s) of "
          f'{opts.sensors} sensors ({opts.graph}), L per network {Ls}')
    print(gen.verified or 'mission not simulated (--no-verify)')
    return 0


COMMANDS = {'certify': cmd_certify, 'simulate': cmd_simulate, 'montecarlo': cmd_montecarlo,
            'compare': cmd_compare, 'losssweep': cmd_losssweep}


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    _one_blas_thread()
    with one_line_warnings('dsn-nav: '):
        return _main(argv)


def _one_blas_thread() -> None:
    """One BLAS thread unless ``OPENBLAS_NUM_THREADS`` says otherwise, as ``launch.sh`` gives
    every node: from ~200-row products on the count sets the last bits (:mod:`dsn_core.blas`),
    so ``simulate`` then reproduces a launched run of any size; and at the 100-ring's 404 rows
    a second thread made ``certify`` slower on two cores (5.3 s wall, 9.4 s CPU against
    3.2 s)."""
    if 'OPENBLAS_NUM_THREADS' not in os.environ:
        try:
            blas.set_threads(1)
        except DsnCoreError:
            pass                                # another BLAS: its own count


def _main(argv: Sequence[str] | None) -> int:
    try:
        args = build_parser().parse_args(argv)
        args.argv = list(sys.argv[1:] if argv is None else argv)     # generate's header
        handler: Callable[[argparse.Namespace], int] = \
            getattr(args, 'handler', None) or COMMANDS[args.command]
        return handler(args)
    except UsageError as exc:
        print(f'dsn-nav: error: {exc}', file=sys.stderr)
        return EXIT_USAGE
    except DsnCoreError as exc:
        print(f'dsn-nav: error: {exc}', file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:
        # The reader went away (`dsn-nav replay info BAG | head`): stop quietly, as a Unix
        # tool does; point stdout at devnull so the interpreter's final flush cannot fail.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except KeyboardInterrupt:
        print('dsn-nav: interrupted', file=sys.stderr)
        return 130


if __name__ == '__main__':
    # Run the imported module, not this __main__ copy: plugins raise dsn_core.cli.UsageError.
    from dsn_core.cli import main as imported_main
    sys.exit(imported_main())
