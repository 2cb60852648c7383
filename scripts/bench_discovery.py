"""Discovery benchmark (driven by scripts/bench_discovery.sh; issue 14): how far one domain goes.

For each discovery mode (``multicast``: Fast DDS's simple discovery over a LAN that forwards
multicast; ``server``: a Fast DDS discovery server, the LAN without multicast; as
``launch.sh --hosts N --discovery MODE`` runs them) and each number P of participants, starts P
idle participant processes spread over emulated hosts (:class:`dsn_system.hosts.EmulatedHosts`,
consecutive participants on one host, as a network's sensors are, or ``--spread
round-robin``) and measures

* **start-up**: until every process has imported rclpy and called ``rclpy.init`` (no DDS
  participant exists yet: it is created with the node);
* **discovery**: then every process is told to go at once (``go`` on its stdin); each
  creates its node (rclpy's defaults: its parameter services and ``/rosout`` too) with three
  publishers and three subscriptions on topics shared with its ring neighbours (participant i
  publishes ``b/i/0..2``; it reads ``b/(i-1)/0``, ``b/(i+1)/1`` and ``b/(i-1)/2``: every
  endpoint expects exactly one match) and reports when its node existed and when every
  ``get_subscription_count()`` / ``get_publisher_count()`` reached its expected value. The
  discovery time is the last report's time after the go (``discovery_s``); creating the
  participants is part of it (``node_creation_s``: the last node existed that long after the
  go; ``after_last_node_s``: the last match came that long after the last node);
* **traffic**: the datagrams and bytes the hosts' links carried from the go until the last
  match (:meth:`EmulatedHosts.stats`, differences; traffic inside a host stays on its
  loopback and is not counted), and the rate afterwards (``--steady`` seconds, nothing
  changing: the periodic announcements);
  plus the datagrams the hosts' sockets dropped for want of receive buffer
  (``udp_rcvbuf_errors``);
* **CPU and memory**: the participants' CPU seconds from the go until the last match
  (``cpu_s``, summed and the most of one) and each participant's RSS and private anonymous
  memory (``RssAnon``) once matched.

A configuration that does not finish within its timeouts is reported as such (``"ok": false``
and what was reached) instead of hanging. Needs root (network namespaces).

    python scripts/bench_discovery.py [--participants 15,50,100] [--modes multicast,server]
        [--hosts 5] [--spread blocks|round-robin] [--startup-timeout 600] [--timeout 300]
        [--steady 5]

Prints one line per configuration, then one JSON line: ``{"runs": [...], "hosts": ..., ...}``.
(``python scripts/bench_discovery.py participant ...`` is one participant, started by the
bench itself.)
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
import json
import os
from pathlib import Path
import queue
import signal
import subprocess
import sys
import threading
import time
from typing import Any, IO

REPO = Path(__file__).resolve().parents[1]
MODES = ('multicast', 'peers', 'server')
#: Topics of participant i: b/i/0, b/i/1, b/i/2; it reads (neighbour offset, k) of these.
READS = ((-1, 0), (1, 1), (-1, 2))
#: How often a participant looks at its matched counts (s).
POLL = 0.05


def topic(i: int, k: int, count: int) -> str:
    """The topic k of participant i (mod ``count``: a ring)."""
    return f'b/p{i % count}/t{k}'


def participant(index: int, count: int, deadline: float) -> int:
    """One idle participant: init, wait for ``go`` on stdin, create the node and endpoints,
    report (a JSON line on stdout) when every endpoint matched or ``deadline`` seconds passed,
    then wait for stdin to close."""
    t_start = time.monotonic()
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64

    rclpy.init()
    print(json.dumps({'ready': index, 't_start': t_start, 't_ready': time.monotonic()}),
          flush=True)
    if sys.stdin.readline().strip() != 'go':
        rclpy.try_shutdown()
        return 0
    t_go = time.monotonic()
    node = rclpy.create_node(f'bench_{index}')
    try:
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        pubs = [node.create_publisher(Float64, topic(index, k, count), qos) for k in range(3)]
        subs = [node.create_subscription(Float64, topic(index + d, k, count), lambda _: None,
                                         qos) for d, k in READS]
        t_node = time.monotonic()
        t_matched = None
        while time.monotonic() < t_go + deadline:
            if (all(p.get_subscription_count() >= 1 for p in pubs)
                    and all(s.get_publisher_count() >= 1 for s in subs)):
                t_matched = time.monotonic()
                break
            time.sleep(POLL)
        matched = (sum(p.get_subscription_count() >= 1 for p in pubs)
                   + sum(s.get_publisher_count() >= 1 for s in subs))
        print(json.dumps({'index': index, 't_go': t_go, 't_node': t_node,
                          't_matched': t_matched, 'endpoints_matched': matched}), flush=True)
        sys.stdin.readline()  # until the bench closes stdin
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _reader(stream: IO[str], index: int, out: queue.Queue[tuple[int, dict[str, Any]]]) -> None:
    for line in stream:
        try:
            out.put((index, json.loads(line)))
        except ValueError:
            continue


def _collect(reports: queue.Queue[tuple[int, dict[str, Any]]], key: str, count: int,
             deadline: float) -> dict[int, dict[str, Any]]:
    """The report holding ``key`` of each participant (its latest), until ``count`` of them
    have one or the monotonic ``deadline`` passed."""
    got: dict[int, dict[str, Any]] = {}
    while len(got) < count and time.monotonic() < deadline:
        try:
            i, msg = reports.get(timeout=1.0)
        except queue.Empty:
            continue
        if key in msg:
            got[i] = msg
    return got


def _memory_kib(pid: int) -> dict[str, int]:
    """VmRSS and RssAnon of ``pid`` in KiB (empty if gone)."""
    try:
        text = Path(f'/proc/{pid}/status').read_text(encoding='utf-8')
    except OSError:
        return {}
    fields = dict(line.split(':', 1) for line in text.splitlines() if ':' in line)
    return {k: int(fields[k].split()[0]) for k in ('VmRSS', 'RssAnon') if k in fields}


def _cpu_s(pid: int) -> float | None:
    try:
        stat = Path(f'/proc/{pid}/stat').read_text(encoding='utf-8').rsplit(')', 1)[1].split()
    except OSError:
        return None
    return (int(stat[11]) + int(stat[12])) / os.sysconf('SC_CLK_TCK')


def _traffic(before: dict[str, dict[str, int]], after: dict[str, dict[str, int]]
             ) -> dict[str, int]:
    """What every host's link carried between two :meth:`EmulatedHosts.stats`, summed."""
    keys = ('packets_sent', 'bytes_sent', 'packets_received', 'bytes_received')
    return {k: sum(after[h][k] - before[h][k] for h in after) for k in keys}


def _udp_drops(hosts: Any) -> int:
    """Datagrams the hosts' UDP sockets dropped so far for want of receive buffer
    (``RcvbufErrors`` of ``/proc/net/snmp`` in each host's namespace, summed): what a
    participant that cannot keep up loses, to be repaired by the reliable protocols."""
    total = 0
    for h in hosts.hosts:
        text = subprocess.run(['ip', 'netns', 'exec', hosts.namespace(h), 'cat',
                               '/proc/net/snmp'], capture_output=True, text=True,
                              check=False).stdout
        rows = [line.split()[1:] for line in text.splitlines() if line.startswith('Udp:')]
        if len(rows) >= 2 and 'RcvbufErrors' in rows[0]:
            total += int(rows[1][rows[0].index('RcvbufErrors')])
    return total


def _stop(procs: Sequence[subprocess.Popen[str]], grace: float) -> None:
    """Close every participant's stdin (they shut down), SIGKILL what is left after ``grace``."""
    for p in procs:
        try:
            if p.stdin:
                p.stdin.close()
        except OSError:
            pass
    deadline = time.monotonic() + grace
    for p in procs:
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def run_config(mode: str, count: int, args: argparse.Namespace, domain: int, tag: str
               ) -> dict[str, Any]:
    """One configuration: ``count`` participants over ``args.hosts`` emulated hosts in
    ``mode``; its measurements (see the module docs)."""
    from dsn_system.hosts import EmulatedHosts

    names = [f'h{k + 1}' for k in range(args.hosts)]
    hosts = EmulatedHosts(tag, names, multicast=mode == 'multicast')
    row: dict[str, Any] = {'mode': mode, 'participants': count, 'hosts': args.hosts,
                           'spread': args.spread, 'ok': False}
    env = {k: v for k, v in os.environ.items()
           if k not in ('ROS_STATIC_PEERS', 'ROS_DISCOVERY_SERVER', 'ROS_SUPER_CLIENT')}
    env.update(ROS_DOMAIN_ID=str(domain), FASTDDS_BUILTIN_TRANSPORTS='UDPv4',
               FASTRTPS_DEFAULT_PROFILES_FILE=str(REPO / 'config' / 'fastdds_profile.xml'))
    if mode == 'peers':
        env['ROS_STATIC_PEERS'] = hosts.peers()
    procs: list[subprocess.Popen[str]] = []
    server = None
    reports: queue.Queue[tuple[int, dict[str, Any]]] = queue.Queue()
    hosts.up()
    try:
        if mode == 'server':
            env['ROS_DISCOVERY_SERVER'] = hosts.discovery_server(names[0])
            address, port = env['ROS_DISCOVERY_SERVER'].split(':')
            server = subprocess.Popen(
                ['ip', 'netns', 'exec', hosts.namespace(names[0]),
                 str(REPO / '.venv' / 'bin' / 'fast-discovery-server'), '-i', '0', '-l',
                 address, '-p', port], env=env, stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL)
        t_spawn = time.monotonic()
        for i in range(count):
            host = names[i * args.hosts // count if args.spread == 'blocks' else i % args.hosts]
            p = subprocess.Popen(
                ['ip', 'netns', 'exec', hosts.namespace(host), sys.executable,
                 __file__, 'participant', str(i), str(count), f'{args.timeout:g}'],
                env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                stderr=subprocess.DEVNULL, text=True)
            procs.append(p)
            assert p.stdout is not None
            threading.Thread(target=_reader, args=(p.stdout, i, reports), daemon=True).start()
        ready = _collect(reports, 'ready', count, t_spawn + args.startup_timeout)
        row['startup_s'] = round(max((m['t_ready'] for m in ready.values()), default=t_spawn)
                                 - t_spawn, 2)
        if len(ready) < count:
            row['error'] = (f'start-up: only {len(ready)} of {count} processes ready after '
                            f'{args.startup_timeout:g} s')
            return row
        before = hosts.stats()
        drops, cpu = _udp_drops(hosts), [_cpu_s(p.pid) or 0.0 for p in procs]
        t_go = time.monotonic()
        for p in procs:
            assert p.stdin is not None
            p.stdin.write('go\n')
            p.stdin.flush()
        done = _collect(reports, 'index', count, t_go + args.timeout + 10.0)
        after = hosts.stats()
        t_after = time.monotonic()
        cpu = [(_cpu_s(p.pid) or c) - c for p, c in zip(procs, cpu, strict=True)]
        drops = _udp_drops(hosts) - drops
        matched = [m for m in done.values() if m['t_matched'] is not None]
        after_go = sorted(m['t_matched'] - t_go for m in matched)
        nodes = [m['t_node'] - t_go for m in done.values()]
        row.update(
            matched=len(matched),
            endpoints_matched=sum(m['endpoints_matched'] for m in done.values()),
            endpoints_expected=6 * count,
            node_creation_s=round(max(nodes), 2) if nodes else None,
            discovery_s=round(after_go[-1], 2) if len(matched) == count else None,
            discovery_median_s=round(after_go[len(after_go) // 2], 2) if after_go else None,
            after_last_node_s=(round(after_go[-1] - max(nodes), 2)
                               if len(matched) == count else None),
            traffic={**_traffic(before, after), 'seconds': round(t_after - t_go, 2),
                     'udp_rcvbuf_errors': drops},
            cpu_s={'total': round(sum(cpu), 1), 'max': round(max(cpu), 2)})
        memory = [_memory_kib(p.pid) for p in procs]
        rss = [m['VmRSS'] for m in memory if 'VmRSS' in m]
        anon = [m['RssAnon'] for m in memory if 'RssAnon' in m]
        if rss:
            row['rss_mib'] = {'mean': round(sum(rss) / len(rss) / 1024, 1),
                              'max': round(max(rss) / 1024, 1),
                              'anon_mean': round(sum(anon) / len(anon) / 1024, 1)}
        if args.steady > 0:
            time.sleep(args.steady)
            steady = _traffic(after, hosts.stats())
            row['steady_per_s'] = {k: round(v / args.steady, 1) for k, v in steady.items()}
        if server is not None:
            row['server'] = {'cpu_s': _cpu_s(server.pid),
                             'rss_mib': round(_memory_kib(server.pid).get('VmRSS', 0) / 1024, 1)}
        row['ok'] = len(matched) == count
        if not row['ok']:
            row['error'] = (f'discovery: {len(matched)} of {count} processes matched every '
                            f'endpoint within {args.timeout:g} s ({len(done)} reported)')
        return row
    finally:
        _stop(procs, grace=30.0)
        if server is not None:
            server.terminate()
            try:
                server.wait(timeout=10)
            except subprocess.TimeoutExpired:
                server.kill()
                server.wait()
        hosts.down()


def _counts(text: str) -> list[int]:
    try:
        counts = [int(c) for c in text.split(',') if c.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected comma-separated integers, got {text!r}'
                                         ) from None
    if not counts or min(counts) < 2 or max(counts) > 400:
        raise argparse.ArgumentTypeError(f'participant counts must lie in [2, 400], got {text!r}')
    return counts


def _modes(text: str) -> list[str]:
    modes = [m for m in text.split(',') if m]
    bad = [m for m in modes if m not in MODES]
    if not modes or bad:
        raise argparse.ArgumentTypeError(f"modes must be among {', '.join(MODES)}, got {text!r}")
    return modes


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='bench_discovery.sh', description=__doc__.splitlines()[0])
    ap.add_argument('--participants', type=_counts, default=[15, 50, 100],
                    help='comma-separated participant counts (default: 15,50,100)')
    ap.add_argument('--modes', type=_modes, default=['multicast', 'server'],
                    help='comma-separated discovery modes: multicast, server, peers (default: '
                    'multicast,server)')
    ap.add_argument('--hosts', type=int, default=5, help='emulated hosts (default: 5)')
    ap.add_argument('--spread', choices=('blocks', 'round-robin'), default='blocks',
                    help='consecutive participants (ring neighbours) on one host, or each on '
                    'the next host (default: blocks)')
    ap.add_argument('--startup-timeout', type=float, default=600.0,
                    help='seconds for every process to be ready (default: 600)')
    ap.add_argument('--timeout', type=float, default=300.0,
                    help='seconds after the go for every process to match (default: 300)')
    ap.add_argument('--steady', type=float, default=5.0,
                    help='seconds of traffic measured after the last match (default: 5)')
    return ap


def _check(args: argparse.Namespace) -> str:
    """Why ``args`` cannot run ('' if they can)."""
    if not 1 <= args.hosts <= 50:
        return f'--hosts must be in 1..50, got {args.hosts}'
    if args.startup_timeout <= 0 or args.timeout <= 0 or args.steady < 0:
        return '--startup-timeout and --timeout must be > 0, --steady >= 0'
    if os.geteuid() != 0:
        return 'needs root (emulated hosts are network namespaces)'
    return ''


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: the bench (exit 0; 2 for bad arguments) or one participant."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ['participant']:
        return participant(int(argv[1]), int(argv[2]), float(argv[3]))
    args = _parser().parse_args(argv)
    why = _check(args)
    if why:
        print(f'bench_discovery.sh: error: {why}', file=sys.stderr)
        return 2
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # run the cleanups (finally)
    import domain_coordinator

    from dsn_system.hosts import HostsError

    runs = []
    load_start = list(os.getloadavg())
    with domain_coordinator.domain_id() as domain:
        for count in args.participants:
            for mode in args.modes:
                tag = f'b{os.getpid()}_{mode[0]}{count}'
                print(f'[bench] {mode}, {count} participants over {args.hosts} hosts ...',
                      flush=True)
                try:
                    row = run_config(mode, count, args, domain, tag)
                except HostsError as exc:
                    row = {'mode': mode, 'participants': count, 'ok': False, 'error': str(exc)}
                runs.append(row)
                print(f"[bench]   ok {row['ok']}, start-up {row.get('startup_s')} s, "
                      f"discovery {row.get('discovery_s')} s "
                      f"(median {row.get('discovery_median_s')} s), traffic "
                      f"{row.get('traffic')}, rss {row.get('rss_mib')}"
                      + (f", error: {row['error']}" if 'error' in row else ''), flush=True)
    print(json.dumps({'runs': runs, 'hosts': args.hosts, 'cores': os.cpu_count(),
                      'load_start': load_start,
                      'load_end': list(os.getloadavg())}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
