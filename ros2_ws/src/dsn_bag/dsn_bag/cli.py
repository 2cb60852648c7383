"""``dsn-nav replay``: the ``dsn_nav.commands`` plugin of ``dsn_bag`` (see :mod:`dsn_core.cli`).

:func:`register` adds ``replay`` (``info``, ``analyze``, ``verify``, ``play`` on a recorded bag,
``repair`` on one whose recorder was killed) to the ``dsn-nav`` parser. This module imports
only the core at load time, so ``dsn-nav`` starts without ROS; the bag modules (rclpy,
rosbags) are imported when ``replay`` runs. A path that is not a finalized dsn_nav bag is bad
input (one line, exit 2); ``verify`` exits 1 naming the first recorded message the core does
not reproduce. ``repair`` leaves a finalized bag alone (exit 0).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys
from typing import Any, TYPE_CHECKING

from dsn_core.cli import EXIT_MISMATCH, KNOWN_PLUGINS, out_dir, positive_float, UsageError

if TYPE_CHECKING:
    from dsn_bag.replay import VerifyReport

#: Help of every ``replay`` subcommand's positional argument.
_BAG_HELP = 'the bag directory (metadata.yaml + .mcap; launch.sh writes OUT/bag)'


def register(sub: Any) -> None:
    """Add ``replay`` and its subcommands to ``sub`` (the ``dsn-nav`` subparsers action)."""
    r = sub.add_parser('replay', help=KNOWN_PLUGINS['replay'][1])
    r.set_defaults(handler=cmd_replay)
    rs = r.add_subparsers(dest='replay_command', required=True, parser_class=type(r))
    ri = rs.add_parser('info', help='topics, types, counts, sim-time span, scenario and seed')
    ri.add_argument('bag', type=Path, help=_BAG_HELP)
    ri.add_argument('--json', action='store_true', help='print JSON instead of text')
    ra = rs.add_parser('analyze', help='summary.json and trajectory.npz from the bag alone')
    ra.add_argument('bag', type=Path, help=_BAG_HELP)
    ra.add_argument('--out', type=Path, default=Path('out/analyze'),
                    help='output directory, created if missing (default: %(default)s)')
    ra.add_argument('--figures', action='store_true',
                    help='also draw the mission view as OUT/view.png: the panels of the '
                         'shipped Foxglove layout (config/foxglove/dsn_nav.json) rendered with '
                         "matplotlib from the bag's standard topics (default: off)")
    rv = rs.add_parser('verify', help='recompute every estimate, control and switch from the '
                       'recorded measurements; exit 1 at the first difference')
    rv.add_argument('bag', type=Path, help=_BAG_HELP)
    rv.add_argument('--key', type=Path, default=None, metavar='FILE',
                    help="the run's authentication key file (launch.sh keeps it as "
                         "OUT/.auth_key, mode 0600): check every recorded frame's HMAC-SHA256 "
                         'tag too (default: tags are not checked)')
    rr = rs.add_parser('repair', help='rebuild the summary section and metadata.yaml of a bag '
                       'whose recorder was killed, keeping every complete message',
                       description='Rebuild a bag whose recorder was killed (SIGKILL, the OOM '
                       'killer, a crash) before it finalized it: every complete message of its '
                       '.mcap file is kept, in order, with its log time and connection; '
                       'metadata.yaml gets '
                       'the run description the recorder wrote at the start, with '
                       'dsn_nav.run_finished false. A finalized bag is left alone.')
    rr.add_argument('bag', type=Path, help='the bag directory (.mcap + dsn_nav_run.yaml, no '
                    'metadata.yaml; launch.sh writes OUT/bag)')
    rr.add_argument('--out', type=Path, default=None, metavar='DIR',
                    help='write the repaired bag to the new directory DIR and leave BAG as it is '
                         '(default: repair in place; the damaged file is kept as '
                         'BAG/NAME.mcap.damaged)')
    rp = rs.add_parser('play', help='republish the bag on the ROS graph with /clock')
    rp.add_argument('bag', type=Path, help=_BAG_HELP)
    rp.add_argument('--rate', type=positive_float, default=1.0,
                    help='sim-time speed-up (default 1: real time)')
    rp.add_argument('--topics', nargs='+', default=None, metavar='TOPIC',
                    help='play only these topics (default: all)')
    rp.add_argument('--loop', action='store_true', help='start over at the end')
    rp.add_argument('--wait', type=float, default=5.0, metavar='S',
                    help='wait up to S seconds for a subscriber on every topic (default 5)')


def cmd_replay(args: argparse.Namespace) -> int:
    """Run ``dsn-nav replay <command>``; returns the exit status."""
    try:
        from dsn_bag import replay
        from dsn_bag.errors import BagError, VerifyError
    except ImportError as exc:  # pragma: no cover - ROS is part of the workspace
        raise UsageError(f'replay needs the dsn_bag package and ROS: {exc}') from None
    cmd = args.replay_command
    try:
        if cmd == 'info':
            rep = replay.info(args.bag)
            print(json.dumps(rep, indent=2) if args.json else replay.format_info(rep))
        elif cmd == 'analyze':
            _analyze(args)
        elif cmd == 'repair':
            _repair(args)
        elif cmd == 'verify':
            key = _key(args.key) if args.key is not None else None
            try:
                v = replay.verify(args.bag, key=key)
            except VerifyError as exc:
                print(f'dsn-nav: verify: FAILED: {exc}', file=sys.stderr)
                return EXIT_MISMATCH
            n = sum(v.checked.values())
            print(f'verify: OK: {n} recorded messages checked over {v.steps} steps '
                  f'({", ".join(f"{k} {c}" for k, c in v.checked.items())}): every report, '
                  'control, trigger status, task message, consensus value and estimate is '
                  'what the core computes from the recorded measurements, bit for bit; '
                  f'switches at {v.switch_times}'
                  + ('; the bag ends mid-run' if v.truncated else '')
                  + (f'; {v.probes} halt/go messages of round-timeout probes that found every '
                     'member alive (no fault)' if v.probes else '')
                  + (f'; the run stopped where the core stops it ({v.stop_reason}), '
                     f'{v.after_stop} messages the nodes sent from that step on until they '
                     'were stopped are not checked' if v.stop_reason is not None else '')
                  + _blas_note(v)
                  + (f'; {v.tags_checked} authentication tags verify' if key is not None
                     else '; authentication tags not checked (no --key)'))
        else:
            from dsn_bag.play import play
            sent = play(args.bag, rate=args.rate, topics=args.topics, loop=args.loop,
                        wait=args.wait, log=lambda m: print(f'play: {m}', file=sys.stderr))
            print(f'play: published {sum(sent.values())} messages on {len(sent)} topics '
                  f'(/clock: {sent.get("/clock", 0)})')
    except BagError as exc:
        raise UsageError(str(exc)) from None
    return 0


def _blas_note(v: VerifyReport) -> str:
    """Which BLAS thread count verify recomputed with, against the run's."""
    own = 'unknown' if v.blas_threads is None else str(v.blas_threads)
    if v.run_blas_threads is None:
        return f"; recomputed with {own} BLAS thread(s) (the bag does not record the run's)"
    if v.run_blas_threads == v.blas_threads:
        return f'; recomputed with {own} BLAS thread(s), as the run'
    return (f"; recomputed with {own} BLAS thread(s) against the run's {v.run_blas_threads} "
            '(this BLAS cannot be set: a large network may differ in the last bits)')


def _repair(args: argparse.Namespace) -> None:
    from dsn_bag.repair import repair
    rep = repair(args.bag, out=args.out)  # no progress line first: bad input is one line
    if rep is None:
        print(f'repair: {args.bag} is already finalized (it has metadata.yaml): nothing to do')
        return
    steps = 'no messages' if rep.steps is None else f'steps {rep.steps[0]}..{rep.steps[1]}'
    where = (f'the damaged file is kept as {rep.damaged}' if rep.damaged is not None
             else f'{rep.source} left as it was')
    print(f'repair: {rep.bag}: {rep.messages} complete messages recovered on '
          f'{sum(1 for n in rep.counts.values() if n)} of {len(rep.counts)} topics ({steps}; '
          f'{rep.kept} of {rep.size} bytes of {rep.source.name} in complete records'
          + (')' if rep.kept == rep.size else ', the rest a cut-off record)')
          + f'; wrote a finalized bag with metadata.yaml (run_finished false); {where}')


def _key(path: Path) -> bytes:
    """The key in file ``path`` (bad input: one line, exit 2)."""
    from dsn_msgs_py.errors import AuthError
    from dsn_msgs_py.messages import Auth
    try:
        key = Auth.from_file(path).key
    except AuthError as exc:
        raise UsageError(f'--key: {exc}') from None
    assert key is not None
    return key


def _analyze(args: argparse.Namespace) -> None:
    from dsn_bag import replay
    from dsn_core.figures import run_figures
    out = out_dir(args.out)
    res = replay.analyze(args.bag, out)
    s = res.summary()
    print(f"{s['scenario']} seed {s['seed']} bounds {s['bounds']} (from {args.bag}): "
          f"{s['steps']} steps, switches at {s['switch_times']}, mission complete: "
          f"{s['mission_complete']}, bound violations {s['bound_violations']}")
    made = run_figures(res.scenario, res.arrays, out,
                       title=f"{s['scenario']} seed {s['seed']} ({s['bounds']})")
    if args.figures:
        from dsn_bag.view import render
        made.append(render(args.bag, out / 'view.png', title=f"{s['scenario']} seed "
                           f"{s['seed']} ({s['bounds']}): the mission view"))
        if res.receipts is not None:
            from dsn_core.figures import loss_figures
            made += loss_figures(out, scenario=res.scenario)
    print(f'wrote {out / "summary.json"}, {out / "trajectory.npz"} and '
          + ', '.join(p.name for p in made))
