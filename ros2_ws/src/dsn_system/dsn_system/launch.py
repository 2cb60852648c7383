"""The Python steps of ``scripts/launch.sh``; the script keeps only the process management.

    python -m dsn_system.launch prepare SCENARIO CACHE [--nodes-out FILE NODE OPTIONS]
                                                            # validate, design into CACHE,
                                                            # print the sensor ids (exit 2: bad)
                                                            # [and write `nodes` into FILE]
    python -m dsn_system.launch nodes --scenario FILE --seed N --bounds B --out DIR
        --wall-clock-origin T0 [--no-record] [--crash-at SENSOR:T:L[:hang]] --prefix VENV
        [--foxglove PORT [--foxglove-host HOST]] [--params FILE] [--group node|network|N]
                                                            # each process of the run: its
                                                            # name, host, nodes, then its argv,
                                                            # NUL-terminated fields, an empty
                                                            # field after each
    python -m dsn_system.launch merge-counts DIR            # sent counts into DIR/summary.json
    python -m dsn_system.launch stop-reason DIR             # the summary's stop_reason
    python -m dsn_system.launch summary DIR                 # merge, print the run, draw figures
    python -m dsn_system.launch stopped DIR --reason TEXT --scenario FILE --seed N --bounds B
                                                            # DIR/summary.json of a run stopped
                                                            # before the recorder wrote one

The nodes of a run are :func:`dsn_system.run.run_nodes`, the same definition the in-process
harness uses.
"""

from __future__ import annotations

import argparse
from collections import Counter
from collections.abc import Sequence
import json
from pathlib import Path
import socket
import sys
from typing import Any, BinaryIO
import warnings

from dsn_core.bounds import BOUND_MODES, DEFAULT_WINDOW
from dsn_core.errors import DsnCoreError, DsnCoreWarning, one_line_warnings
from dsn_core.scenario import Scenario
from dsn_runtime import realtime
from dsn_runtime.runtime import cached_scenario, write_scenario_cache
from dsn_system.hosts import EmulatedHosts, HostsError, Placement, placement
from dsn_system.params import load_overrides, ParamsError, with_overrides, write_overrides
from dsn_system.run import (
    DEFAULT_HOST,
    GROUP_NODE,
    group_option,
    group_size,
    NodeSpec,
    processes,
    run_nodes,
)

#: The checked copy of ``--params FILE`` in the run's output directory (what the nodes read).
PARAMS_COPY = 'params.yaml'


def prepare(args: argparse.Namespace) -> int:
    """Validate the scenario, design it once into the cache and print its sensor ids; with
    ``--nodes-out``, write the run's nodes there too (:func:`nodes`; one interpreter start-up
    for both, which counts against ``launch.sh --timeout``).

    The nodes load the cache instead of designing the scenario again (saves ~0.9 s of imports
    per process). A scenario that fails validation prints the error, exit status 2.
    """
    try:
        write_scenario_cache(args.cache, args.scenario)
        sc = cached_scenario(args.scenario)
    except DsnCoreError as exc:
        print(f'invalid scenario: {exc}')
        return 2
    busy = port_in_use(args.foxglove_host or DEFAULT_HOST, args.foxglove)
    if busy:
        print(f'--foxglove: {busy}')
        return 2
    try:
        specs = _specs(args)
    except ParamsError as exc:
        print(str(exc))
        return 2
    placed = None
    if args.hosts:
        try:
            placed = place(args, specs, sc)
        except HostsError as exc:
            print(str(exc))
            return 2
    if args.nodes_out:
        with open(args.nodes_out, 'wb') as f:
            write_nodes(f, args, specs, placed)
    print(' '.join(str(i) for i in sc.sensor_ids))
    if placed is not None:
        print(' '.join(placed.hosts))
    return 0


#: How many participants of one address ``ROS_STATIC_PEERS`` reaches: Fast DDS sends a peer
#: without a port to participant ids 0-3 only (its ``s_maximumInitialPeersRange``; rmw_fastrtps
#: gives the peers no port). Discovery is mutual, so a pair of nodes on two hosts finds each
#: other when one of them has an id below 4.
STATIC_PEER_IDS = 4


def place(args: argparse.Namespace, specs: list[NodeSpec], sc: Scenario) -> Placement:
    """The run's placement on hosts (``--hosts``), written with the emulated hosts' names,
    addresses and link losses to ``OUT/hosts.json`` (``python -m dsn_system.hosts up --from``
    builds them from it)."""
    names = [s.name for s in specs]
    if args.foxglove is not None:
        raise HostsError('--foxglove cannot be combined with --hosts (the live view would '
                         'serve inside an emulated host, unreachable from this one)')
    placed = placement(args.hosts, names, [n.members for n in sc.networks.values()])
    for host, _ in args.link_loss:
        if host not in placed.hosts:
            raise HostsError(f"--link-loss: {host!r} is not a host of the run "
                             f"({', '.join(placed.hosts)})")
    # One DDS participant per process (several nodes share one with --group).
    per_host = Counter(p.host for p in processes(specs, sc, group_size(args.group),
                                                 placed.of))
    crowded = [h for h in placed.hosts if per_host[h] > STATIC_PEER_IDS]
    if args.discovery == 'peers' and len(crowded) > 1:
        raise HostsError(
            f"--discovery peers: hosts {', '.join(crowded)} each run more than "
            f'{STATIC_PEER_IDS} node processes; ROS_STATIC_PEERS reaches participant ids 0-'
            f"{STATIC_PEER_IDS - 1} of an address only (Fast DDS), so two such hosts' later "
            'nodes would never find each other: at most one host may run more (or use '
            '--discovery multicast or server, or fewer processes: --group network)')
    hosts = EmulatedHosts(args.run_id, placed.hosts, multicast=args.discovery == 'multicast')
    described = {**hosts.describe(placed), 'discovery': args.discovery,
                 'link_loss': dict(args.link_loss)}
    if args.discovery == 'server':
        # On the recorder's host: the run cannot go on without that host anyway.
        host = placed.of.get('recorder', placed.of['robot'])  # (--no-record: the robot's)
        described['discovery_server'] = {'host': host,
                                         'locator': hosts.discovery_server(host)}
    path = Path(args.out) / 'hosts.json'
    path.write_text(json.dumps(described, indent=2) + '\n', encoding='utf-8')
    return placed


def port_in_use(host: str, port: int | None) -> str:
    """Why the live view could not listen on ``host:port`` (``''`` if it can, or if ``port``
    is None or 0): checked before any node starts, so a busy port is one clear error instead of
    a live view that dies during start-up. Binds as the server does (``SO_REUSEADDR``, so a
    port in TIME_WAIT counts as free); a port taken between this check and the server's start
    still ends in the live view's own error in ``logs/foxglove.log``."""
    if not port:
        return ''
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except OSError as exc:
        return f'cannot resolve the host {host!r}: {exc.strerror or exc}'
    family, kind, proto, _, addr = infos[0]
    with socket.socket(family, kind, proto) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(addr)
            s.listen(1)
        except OSError as exc:
            return (f'cannot listen on {host}:{port} ({exc.strerror or exc}); choose another '
                    'PORT, or 0 for any free one')
    return ''


def _slow(text: str) -> tuple[int, tuple[float, int]]:
    parts = text.split(':')
    try:
        if len(parts) not in (2, 3):
            raise ValueError
        return int(parts[0]), (float(parts[1]), int(parts[2]) if len(parts) == 3 else 0)
    except ValueError:
        msg = f'expected SENSOR:SECONDS[:FROM_ROUND], got {text!r}'
        raise argparse.ArgumentTypeError(msg) from None


def _link_loss(text: str) -> tuple[str, float]:
    host, sep, p = text.rpartition(':')
    try:
        value = float(p)
        if not sep or not host or not 0.0 <= value < 1.0:
            raise ValueError
    except ValueError:
        msg = f'expected HOST:P with 0 <= P < 1, got {text!r}'
        raise argparse.ArgumentTypeError(msg) from None
    return host, value


def _crash(text: str) -> tuple[int, str]:
    sensor, _, rest = text.partition(':')
    if not sensor.isdigit() or not rest:
        msg = f'expected SENSOR:T:L[:hang], got {text!r}'
        raise argparse.ArgumentTypeError(msg)
    return int(sensor), rest


def _specs(args: argparse.Namespace) -> list[NodeSpec]:
    """The run's nodes from the command line; with ``--params FILE``, every node also reads
    its checked copy ``OUT/params.yaml`` (:mod:`dsn_system.params`; ParamsError if it does
    not fit the run)."""
    specs = run_nodes(args.scenario, cached_scenario(args.scenario), seed=args.seed,
                      bounds=args.bounds, record=args.record, out_dir=args.out,
                      bag_dir=str(Path(args.out) / 'bag'),
                      wall_clock_origin=args.wall_clock_origin, crash_at=dict(args.crash_at),
                      foxglove_port=args.foxglove, foxglove_host=args.foxglove_host,
                      realtime=args.realtime, rate=args.rate, loss=args.loss,
                      slow=dict(args.slow), window=args.window)
    if not args.params:
        return specs
    overrides = load_overrides(args.params, specs, args.prefix)
    return with_overrides(specs, write_overrides(overrides, Path(args.out) / PARAMS_COPY))


def write_nodes(out: BinaryIO, args: argparse.Namespace, specs: list[NodeSpec] | None = None,
                placed: Placement | None = None) -> None:
    """Write every process of the run (:func:`dsn_system.run.processes`, ``--group``): its
    name, host (``-``: this one), its nodes' names (comma-separated), argv..., each field
    NUL-terminated, then an empty one."""
    specs = specs if specs is not None else _specs(args)
    sc = cached_scenario(args.scenario)
    procs = processes(specs, sc, group_size(args.group),
                      placed.of if placed is not None else None)
    for proc in procs:
        members = ','.join(n.name for n in proc.nodes)
        for f in [proc.name, proc.host, members, *proc.argv(Path(args.prefix))]:
            out.write(f.encode() + b'\0')
        out.write(b'\0')
    out.flush()


def stop_reason(out: Path) -> str:
    """The summary's ``stop_reason`` (or what is missing)."""
    try:
        s = json.loads((out / 'summary.json').read_text(encoding='utf-8'))
    except (OSError, ValueError):
        return 'no summary.json'
    return str(s.get('stop_reason') or 'no reason recorded')


def summary(out: Path) -> int:
    """Merge the sent counts into ``out/summary.json``, print the run, draw its figures."""
    from dsn_bag.counts import merge
    merge(out, partial=partial_counts(out))
    s = merge_hosts(out)
    for line in summary_lines(s):
        print(f'[launch] {line}')
    try:
        from dsn_core.figures import run_figures
        from dsn_core.scenario import load_scenario
        from dsn_core.simulate import load_trajectory
        made = run_figures(load_scenario(s['scenario_file']),
                           load_trajectory(out / 'trajectory.npz'), out,
                           title=f"{s['scenario']} seed {s['seed']} ({s['bounds']}, ROS)")
        print(f"[launch] figures: {', '.join(p.name for p in made)}")
    except Exception as exc:  # noqa: BLE001 - figures are a convenience; the run files are written
        print(f'[launch] could not draw the figures: {exc}')
    return 0


def partial_counts(out: Path) -> bool:
    """Whether ``out`` holds the sent counts of only some of the run's nodes: ``launch.sh
    --only`` writes ``out/only.json`` (its nodes) and no counts came from the other machines
    (copied into ``out/counts/``: then there is one per node of the run)."""
    if not (out / 'only.json').exists():
        return False
    summary = json.loads((out / 'summary.json').read_text(encoding='utf-8'))
    path = summary['scenario_file']
    every = {spec.name for spec in run_nodes(path, cached_scenario(path))}
    have = {f.stem for f in (out / 'counts').glob('*.json')}
    return not have >= every


def merge_hosts(out: Path) -> dict[str, Any]:
    """Add which node ran where to ``out/summary.json`` (``hosts``: per host its address,
    nodes and, from ``links.json``, what its link carried; ``discovery``, with ``--discovery
    server`` ``discovery_server``: its host and locator; ``link_loss``) when
    the run was spread over hosts (``out/hosts.json``); return the summary."""
    path = out / 'summary.json'
    summary: dict[str, Any] = json.loads(path.read_text(encoding='utf-8'))
    try:
        described = json.loads((out / 'hosts.json').read_text(encoding='utf-8'))
    except OSError:
        return summary
    try:
        links = json.loads((out / 'links.json').read_text(encoding='utf-8'))
    except (OSError, ValueError):
        links = {}
    summary['hosts'] = {h: {'address': d['address'], 'nodes': d['nodes'],
                            **({'link': links[h]} if h in links else {})}
                        for h, d in described['hosts'].items()}
    summary['discovery'] = described['discovery']
    if 'discovery_server' in described:
        summary['discovery_server'] = described['discovery_server']
    summary['link_loss'] = described['link_loss']
    tmp = path.with_suffix('.json.tmp')
    tmp.write_text(json.dumps(summary, indent=2) + '\n', encoding='utf-8')
    tmp.replace(path)
    return summary


def stopped(args: argparse.Namespace) -> int:
    """Write ``summary.json`` for a run that was stopped (timeout, a signal, a node that died
    at start-up) before the recorder could write one: the run's identity, no steps, the
    reason. Every launch then leaves a summary; the recorder's own one is never replaced."""
    path = Path(args.out) / 'summary.json'
    if path.exists():
        return 0
    summary = {'scenario': Path(args.scenario).stem, 'scenario_file': args.scenario,
               'seed': args.seed, 'bounds': args.bounds, 'transport': 'ros2',
               'mission_complete': False, 'run_finished': False, 'steps': 0,
               'switch_times': [], 'stop_reason': args.reason,
               'recorder': 'stopped before it wrote the run (see logs/recorder.log)'}
    tmp = path.with_suffix('.json.tmp')
    tmp.write_text(json.dumps(summary, indent=2) + '\n', encoding='utf-8')
    tmp.replace(path)
    merge_hosts(Path(args.out))
    print(f'[launch] the recorder wrote no summary; wrote {path} for the stopped run')
    return 0


def summary_lines(s: dict[str, Any]) -> list[str]:
    """What ``launch.sh`` prints about a finished run (without the ``[launch]`` prefix)."""
    sps = s.get('steps_per_second')
    lines = [f"{s['scenario']} seed {s['seed']} bounds {s['bounds']}: {s['steps']} steps, "
             f"switch times {s['switch_times']}, mission complete: {s['mission_complete']}"]
    if s.get('max_estimation_error') is not None:
        lines.append(f"max estimation error {s['max_estimation_error']:.4g}, max tracking "
                     f"error {s['max_tracking_error']:.4g}, bound violations "
                     f"{s['bound_violations']}")
    for f in s.get('faults', []):
        lines.append(f"crash fault: sensor {f['sensor']} found dead while the robot waited "
                     f"for x_hat({f['t']})")
    if s.get('stop_reason'):
        lines.append(f"stopped: {s['stop_reason']}")
    for host, d in s.get('hosts', {}).items():
        link = d.get('link')
        carried = (f", link sent {link['packets_sent']} / received {link['packets_received']}"
                   f" packets, {link['packets_dropped']} dropped" if link else '')
        lines.append(f"host {host} ({d['address']}): {', '.join(d['nodes'])}{carried}")
    lines.append(f"wall {s['wall_seconds']:.2f} s (incl. start-up), mission "
                 f"{s['mission_wall_seconds']:.2f} s, "
                 f"{sps if sps is None else round(sps, 1)} steps/s, "
                 f"{s['messages_total']} messages recorded")
    if 'bag' in s and s.get('bag_lost') is None:
        lines.append(f"bag {s['bag']}: {s['bag_messages_total']} messages (sent vs recorded "
                     f"{s.get('bag_check', 'not compared')})")
    elif 'bag' in s:
        lost = s['bag_lost']
        lines.append(f"bag {s['bag']}: {s['bag_messages_total']} messages of "
                     f"{s['messages_sent_total']} sent"
                     + (', none lost' if not lost else f', MISSING per topic: {lost}'))
    return lines


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='python -m dsn_system.launch',
                                 description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest='command', required=True)
    p = sub.add_parser('prepare', help='validate and cache the scenario; print its sensors')
    p.add_argument('scenario', help='the scenario YAML file')
    p.add_argument('cache', help='the scenario cache directory ($DSN_SCENARIO_CACHE)')
    p.add_argument('--nodes-out', default='', help='also write the nodes (as `nodes`) here')
    n = sub.add_parser('nodes', help="the run's nodes as NUL-separated command lines")
    n.add_argument('--scenario', required=True, help='the scenario YAML file')
    for q in (p, n):
        q.add_argument('--seed', type=int, default=-1,
                       help="the run's seed (default: %(default)s, the scenario file's)")
        q.add_argument('--bounds', choices=BOUND_MODES, default='tight',
                       help='the bound mode (default: %(default)s)')
        q.add_argument('--out', required=q is n, default='', help="the run's output directory")
        q.add_argument('--wall-clock-origin', type=float, default=None, metavar='T0',
                       help='UNIX time (s) the run was started at')
        q.add_argument('--no-record', dest='record', action='store_false',
                       help='no bag (the start-up gates do not wait for its readers)')
        q.add_argument('--crash-at', type=_crash, action='append', default=[],
                       metavar='SENSOR:T:L[:hang]', help='fault injection (repeatable; '
                       'default: none)')
        q.add_argument('--realtime', action='store_true',
                       help='real time: wall-clock steps, consensus rounds with deadlines')
        q.add_argument('--rate', type=float, default=realtime.DEFAULT_RATE,
                       help="real time: speed as a multiple of the scenario's rate "
                       '(default: %(default)s)')
        q.add_argument('--loss', type=float, default=0.0, metavar='P',
                       help='emulated message loss probability (default: %(default)s)')
        q.add_argument('--window', type=int, default=DEFAULT_WINDOW, metavar='K',
                       help="with receipts: the window of the robot's realised-pattern bound "
                       '(default: %(default)s)')
        q.add_argument('--slow', type=_slow, action='append', default=[],
                       metavar='SENSOR:SECONDS[:FROM_ROUND]', help="delay that sensor's "
                       'consensus values (of the rounds from FROM_ROUND on; fault injection; '
                       'repeatable)')
        q.add_argument('--foxglove', type=int, default=None, metavar='PORT',
                       help='add the live view on this TCP port (0: any free one)')
        q.add_argument('--foxglove-host', default='', metavar='HOST',
                       help='the address the live view binds to (default: 127.0.0.1)')
        q.add_argument('--prefix', default=sys.prefix,
                       help='install prefix (default: this venv)')
        q.add_argument('--group', type=group_option, default=GROUP_NODE, metavar='node|network|N',
                       help='processes of the sensors: one each (node), one per network, or '
                       'N per process within a network (default: %(default)s)')
        q.add_argument('--params', default='', metavar='FILE',
                       help='ROS 2 parameter overrides for the nodes (checked against the '
                       f'run, copied to OUT/{PARAMS_COPY})')
    p.add_argument('--hosts', default='', metavar='N|FILE',
                   help='spread the run over emulated hosts (writes OUT/hosts.json)')
    p.add_argument('--run-id', default='run', help='the run id of the emulated hosts')
    p.add_argument('--discovery', choices=('multicast', 'peers', 'server'),
                   default='multicast', help='with --hosts: multicast on the LAN, or none '
                   "(static peers, or a discovery server on the recorder's host)")
    p.add_argument('--link-loss', type=_link_loss, action='append', default=[],
                   metavar='HOST:P', help="with --hosts: drop that share of the packets on "
                   "the host's link (repeatable)")
    st = sub.add_parser('stopped', help='DIR/summary.json of a run stopped before the '
                        'recorder wrote one')
    st.add_argument('out', type=Path, help="the run's output directory")
    st.add_argument('--reason', required=True, help='why the run was stopped')
    st.add_argument('--scenario', required=True, help='the scenario file of the run')
    st.add_argument('--seed', type=int, required=True, help='the seed of the run')
    st.add_argument('--bounds', choices=BOUND_MODES, required=True, help='its bound mode')
    for name, what in (('merge-counts', 'merge the sent counts into DIR/summary.json'),
                       ('stop-reason', "print DIR/summary.json's stop_reason"),
                       ('summary', 'merge, print the run and draw its figures')):
        sub.add_parser(name, help=what).add_argument('out', type=Path,
                                                     help="the run's output directory")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status. The scenario's warnings print once, as one line
    each, from ``prepare`` (launch.sh shows them as ``[launch] warning: ...``); the later
    commands load the same scenario and stay quiet about them."""
    args = _parser().parse_args(argv)
    if args.command == 'prepare':
        with one_line_warnings(''):
            return prepare(args)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', DsnCoreWarning)
        return _command(args)


def _command(args: argparse.Namespace) -> int:
    if args.command == 'nodes':
        try:
            write_nodes(sys.stdout.buffer, args)
        except ParamsError as exc:
            print(str(exc), file=sys.stderr)
            return 2
        return 0
    if args.command == 'merge-counts':
        from dsn_bag.counts import merge
        merge(args.out, partial=partial_counts(args.out))
        merge_hosts(args.out)
        return 0
    if args.command == 'stopped':
        return stopped(args)
    if args.command == 'stop-reason':
        print(stop_reason(args.out))
        return 0
    return summary(args.out)


if __name__ == '__main__':
    sys.exit(main())
