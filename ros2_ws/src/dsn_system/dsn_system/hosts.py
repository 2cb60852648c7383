"""A run over several hosts: which node runs where, and hosts emulated by network namespaces.

``scripts/launch.sh --hosts N|FILE`` spreads a run over hosts (docs/DEPLOYMENT.md).

**Placement** (:class:`Placement`). ``--hosts N`` spreads the nodes by :func:`spread`: each
network's sensors together, the robot with the recorder (and the live view), the plant on its
own; ``--hosts FILE`` is an explicit map (:func:`load_placement`)::

    hosts:                      # host name -> the nodes it runs
      net_a: [sensor_1, sensor_2, sensor_3, sensor_4]
      robot: [robot, recorder]
      plant: [plant]

**Emulated hosts** (:class:`EmulatedHosts`). A host is a Linux network namespace with its own
loopback and one interface, ``eth0``, at ``10.77.0.K/24`` (K = 1, 2, ... in host order). Each
``eth0`` is one end of a veth pair; the other end, ``pK``, is a port of the bridge ``br0``,
which lives in a namespace of its own: nothing in the root namespace's network is touched, and
runs overlap without clashing, each on its own bridge (the namespaces are named
``dsn-RUN`` for the bridge and ``dsn-RUN-HOST`` per host, RUN unique per launch). Fast DDS
treats each namespace as a host of its own: data between hosts crosses the veths as UDP.

* ``multicast=False`` (``launch.sh --discovery peers``): the bridge forwards no multicast
  (``mcast_snooping 0``, ``mcast_flood off`` on every port, as a LAN whose switches drop
  multicast), so participants on different hosts find each other only through unicast peers
  (``ROS_STATIC_PEERS``, :meth:`EmulatedHosts.peers`), or through a Fast DDS discovery server
  (``launch.sh --discovery server``: ``ROS_DISCOVERY_SERVER``,
  :meth:`EmulatedHosts.discovery_server`). Multicast inside one host still works.
* :meth:`EmulatedHosts.set_link` takes a host's link down (``ip link set pK down`` on the
  bridge side: the host's ``eth0`` loses its carrier) or up again.
* :meth:`EmulatedHosts.set_loss` drops a share of the packets on a host's link, both ways:
  an HTB qdisc on each end whose classic-BPF filter sends a packet to a class with a
  zero-length queue when the kernel's random number is above a threshold (this kernel has no
  ``netem`` and no ``gact`` action). Delay cannot be emulated this way (docs/DEPLOYMENT.md).

Needs root (``ip netns``). Command line, for ``launch.sh`` and for tests::

    python -m dsn_system.hosts up RUN HOST... [--no-multicast] [--loss HOST:P]...
    python -m dsn_system.hosts up --from OUT/hosts.json  # as launch.sh wrote them
    python -m dsn_system.hosts down RUN
    python -m dsn_system.hosts link RUN HOST up|down
    python -m dsn_system.hosts loss RUN HOST P
    python -m dsn_system.hosts stats RUN         # bytes and packets per host link (JSON)
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
import json
import os
from pathlib import Path
import re
import subprocess
import sys
from typing import Any

import yaml

#: The emulated LAN: host K (1-based, in placement order) is 10.77.0.K/24.
SUBNET = '10.77.0'
#: At most this many hosts on one emulated LAN (the /24 without .0, .255).
MAX_HOSTS = 254
#: A host name: it becomes part of a namespace name (``dsn-RUN-HOST``).
_NAME = re.compile(r'^[A-Za-z0-9][A-Za-z0-9_]{0,31}$')
#: A run id: part of every namespace name of the run.
_RUN = re.compile(r'^[A-Za-z0-9_]{1,24}$')
#: The UDP port a run's discovery server listens on (Fast DDS's default, 11811).
DISCOVERY_SERVER_PORT = 11811
#: The directory ``ip netns`` keeps its named namespaces in.
NETNS_DIR = Path('/run/netns')


class HostsError(ValueError):
    """A placement or host setup that cannot be used; the message says what is wrong."""


@dataclass(frozen=True)
class Placement:
    """Which node runs on which host: ``hosts`` in order (host K has address K), ``of`` maps
    every node name to its host."""

    hosts: tuple[str, ...]
    of: Mapping[str, str]

    def address(self, host: str) -> str:
        """The host's IPv4 address on the emulated LAN."""
        return f'{SUBNET}.{self.hosts.index(host) + 1}'

    def nodes_on(self, host: str) -> list[str]:
        """The nodes of ``host``, in the run's order."""
        return [n for n, h in self.of.items() if h == host]

    def as_json(self) -> dict[str, Any]:
        """Per host its address and nodes (``summary.json``'s ``hosts``)."""
        return {h: {'address': self.address(h), 'nodes': self.nodes_on(h)} for h in self.hosts}


def spread(nodes: Sequence[str], networks: Sequence[Sequence[int]], count: int) -> Placement:
    """``count`` hosts for the run's ``nodes`` (names as :func:`dsn_system.run.run_nodes`
    gives them), ``networks`` the sensor ids of each network of the scenario.

    The units are each network's sensors (a sensor of several networks goes with its first),
    then the robot with the recorder and the live view, then the plant; with at least as many
    hosts as units, unit k runs on host k and the hosts left over take the sensors of the
    largest units one by one; with fewer, unit k runs on host ``k mod count``. Host names are
    ``host1``, ``host2``, ...
    """
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise HostsError(f'--hosts must be a positive number of hosts, got {count!r}')
    if count > len(nodes):
        raise HostsError(f'--hosts {count}: a run of {len(nodes)} nodes cannot use more hosts '
                         'than it has nodes')
    if count > MAX_HOSTS:
        raise HostsError(f'--hosts {count}: at most {MAX_HOSTS} hosts on one emulated LAN')
    present = set(nodes)
    units: list[list[str]] = []
    seen: set[str] = set()
    for members in networks:
        unit = [f'sensor_{i}' for i in members if f'sensor_{i}' in present
                and f'sensor_{i}' not in seen]
        seen.update(unit)
        if unit:
            units.append(unit)
    others = [n for n in nodes if n not in seen]
    units.append([n for n in others if n != 'plant'])
    if 'plant' in present:
        units.append(['plant'])
    units = [u for u in units if u]
    while len(units) < count:  # split the largest sensor unit until every host has a unit
        largest = max((u for u in units if len(u) > 1 and u[0].startswith('sensor_')),
                      key=len, default=None)
        if largest is None:
            largest = max(units, key=len)
        units.insert(units.index(largest) + 1, [largest.pop()])
    hosts = tuple(f'host{k + 1}' for k in range(count))
    of = {n: hosts[k % count] for k, unit in enumerate(units) for n in unit}
    return Placement(hosts, {n: of[n] for n in nodes})


def load_placement(path: str | Path, nodes: Sequence[str]) -> Placement:
    """The explicit placement of YAML file ``path`` (``hosts: {HOST: [NODE, ...]}``): every
    node of the run on exactly one host, no node the run does not have."""
    where = f'hosts file {path}'
    try:
        data = yaml.safe_load(Path(path).read_text(encoding='utf-8'))
    except OSError as exc:
        raise HostsError(f'{where}: cannot read it ({exc.strerror or exc})') from None
    except yaml.YAMLError as exc:
        raise HostsError(f'{where}: not valid YAML ({exc})') from None
    if not isinstance(data, dict) or set(data) != {'hosts'} or not isinstance(
            data['hosts'], dict) or not data['hosts']:
        raise HostsError(f'{where}: must be a mapping with one key, hosts: a non-empty '
                         'mapping of host name -> list of node names')
    known = set(nodes)
    of: dict[str, str] = {}
    for host, listed in data['hosts'].items():
        if not isinstance(host, str) or not _NAME.match(host):
            raise HostsError(f'{where}: host name {host!r} must be 1-32 letters, digits or _ '
                             '(starting with a letter or digit)')
        if not isinstance(listed, list) or not listed:
            raise HostsError(f'{where}: hosts.{host} must be a non-empty list of node names')
        for name in listed:
            if name not in known:
                raise HostsError(f'{where}: hosts.{host}: {name!r} is not a node of this run '
                                 f"(its nodes: {', '.join(nodes)})")
            if name in of:
                raise HostsError(f'{where}: node {name} is placed twice (on {of[name]} and '
                                 f'{host})')
            of[name] = host
    missing = [n for n in nodes if n not in of]
    if missing:
        raise HostsError(f"{where}: no host for {', '.join(missing)} (every node of the run "
                         'must be placed)')
    if len(data['hosts']) > MAX_HOSTS:
        raise HostsError(f'{where}: at most {MAX_HOSTS} hosts on one emulated LAN')
    return Placement(tuple(data['hosts']), {n: of[n] for n in nodes})


def placement(spec: str, nodes: Sequence[str], networks: Sequence[Sequence[int]]) -> Placement:
    """``launch.sh --hosts SPEC``: a number of hosts (:func:`spread`) or a YAML file
    (:func:`load_placement`)."""
    if spec.isdigit():
        return spread(nodes, networks, int(spec))
    if not Path(spec).is_file():
        raise HostsError(f'--hosts must be a number of hosts or a placement YAML file, got '
                         f'{spec!r} (no such file)')
    return load_placement(spec, nodes)


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    """Run ``ip ARGS``; a failure raises :class:`HostsError` with ip's own message."""
    try:
        done = subprocess.run(['ip', *args], capture_output=True, text=True, check=False)
    except FileNotFoundError:
        raise HostsError('emulated hosts need the ip command (iproute2)') from None
    if check and done.returncode:
        raise HostsError(f"ip {' '.join(args)}: {done.stderr.strip() or 'failed'}")
    return done


def _in(ns: str, *cmd: str) -> subprocess.CompletedProcess[str]:
    """Run ``cmd`` inside namespace ``ns``; a failure raises :class:`HostsError`."""
    return _ip('netns', 'exec', ns, *cmd)


def loss_filter(probability: float) -> str:
    """The classic-BPF program (tc's ``bytecode`` text) that matches a packet with the given
    probability: ``A = random u32; A > T ? match : no match`` with
    ``T = round((1 - p) * 2^32) - 1``, so ``P(match) = p`` to within 2^-32."""
    if not 0.0 <= probability < 1.0:
        raise HostsError(f'packet loss must be a probability in [0, 1), got {probability!r}')
    threshold = max(0, min(2 ** 32 - 1, round((1.0 - probability) * 2 ** 32) - 1))
    rand = 2 ** 32 - 0x1000 + 56  # SKF_AD_OFF + SKF_AD_RANDOM as an unsigned k
    # ld [rand]; jgt #T, 0, 1; ret #-1 (match: the filter's class); ret #0 (no match)
    return f'4,32 0 0 {rand},37 0 1 {threshold},6 0 0 {2 ** 32 - 1},6 0 0 0'


class EmulatedHosts:
    """The network namespaces of one run (see the module docs): :meth:`up` builds them,
    :meth:`down` removes every one of them (also after a partial :meth:`up`)."""

    def __init__(self, run: str, hosts: Sequence[str], *, multicast: bool = True) -> None:
        if not _RUN.match(run):
            raise HostsError(f'run id must be 1-24 letters, digits or _, got {run!r}')
        for h in hosts:
            if not _NAME.match(h):
                raise HostsError(f'host name {h!r} must be 1-32 letters, digits or _')
        if len(set(hosts)) != len(hosts) or not hosts:
            raise HostsError('the hosts must be distinct and at least one')
        self.run = run
        self.hosts = tuple(hosts)
        self.multicast = multicast

    @property
    def lan(self) -> str:
        """The namespace of the bridge."""
        return f'dsn-{self.run}'

    def namespace(self, host: str) -> str:
        """The namespace of ``host``."""
        return f'dsn-{self.run}-{host}'

    def address(self, host: str) -> str:
        """The address of ``host``'s ``eth0``."""
        return f'{SUBNET}.{self.hosts.index(host) + 1}'

    def port(self, host: str) -> str:
        """The bridge's port for ``host`` (in the bridge's namespace)."""
        return f'p{self.hosts.index(host) + 1}'

    def peers(self) -> str:
        """``ROS_STATIC_PEERS`` for the run: every host's address, ``;``-separated."""
        return ';'.join(self.address(h) for h in self.hosts)

    def discovery_server(self, host: str) -> str:
        """``ROS_DISCOVERY_SERVER`` for a discovery server on ``host``: ``ADDRESS:PORT``, the
        variable's first entry, i.e. server id 0 (``fast-discovery-server -i 0``)."""
        return f'{self.address(host)}:{DISCOVERY_SERVER_PORT}'

    def up(self) -> None:
        """Create the bridge's namespace and every host's, joined by veth pairs."""
        if os.geteuid() != 0:
            raise HostsError('emulated hosts need root (ip netns); run launch.sh --hosts as '
                             'root')
        lan = self.lan
        try:
            _ip('netns', 'add', lan)
            _ip('-n', lan, 'link', 'set', 'lo', 'up')
            bridge = ['-n', lan, 'link', 'add', 'br0', 'type', 'bridge']
            if not self.multicast:
                bridge += ['mcast_snooping', '0']
            _ip(*bridge)
            _ip('-n', lan, 'link', 'set', 'br0', 'up')
            for h in self.hosts:
                ns, port = self.namespace(h), self.port(h)
                _ip('netns', 'add', ns)
                _ip('-n', ns, 'link', 'set', 'lo', 'up')
                _ip('-n', lan, 'link', 'add', port, 'type', 'veth', 'peer', 'name', 'eth0',
                    'netns', ns)
                _ip('-n', lan, 'link', 'set', port, 'master', 'br0')
                if not self.multicast:
                    _in(lan, 'bridge', 'link', 'set', 'dev', port, 'mcast_flood', 'off')
                _ip('-n', lan, 'link', 'set', port, 'up')
                _ip('-n', ns, 'addr', 'add', f'{self.address(h)}/24', 'dev', 'eth0')
                _ip('-n', ns, 'link', 'set', 'eth0', 'up')
        except BaseException:
            self.down()
            raise

    def down(self) -> list[str]:
        """Remove every namespace of the run (its veths go with them); returns their names.
        Processes still inside a namespace keep it alive until they exit."""
        return [name for name in run_namespaces(self.run)
                if _ip('netns', 'del', name, check=False).returncode == 0]

    def set_link(self, host: str, up: bool) -> None:
        """Take ``host``'s link down (its bridge port; ``eth0`` loses the carrier) or up."""
        _ip('-n', self.lan, 'link', 'set', self.port(host), 'up' if up else 'down')

    def set_loss(self, host: str, probability: float) -> None:
        """Drop each packet on ``host``'s link with ``probability``, both directions (0: none)."""
        program = loss_filter(probability)
        for ns, dev in ((self.lan, self.port(host)), (self.namespace(host), 'eth0')):
            _ip('-n', ns, 'link', 'show', dev)  # a clear error for an unknown host
            subprocess.run(['ip', 'netns', 'exec', ns, 'tc', 'qdisc', 'del', 'dev', dev,
                            'root'], capture_output=True, check=False)
            if probability == 0.0:
                continue
            for cmd in (['qdisc', 'add', 'dev', dev, 'root', 'handle', '1:', 'htb',
                         'default', '1', 'r2q', '100000'],
                        ['class', 'add', 'dev', dev, 'parent', '1:', 'classid', '1:1', 'htb',
                         'rate', '10gbit'],
                        ['class', 'add', 'dev', dev, 'parent', '1:', 'classid', '1:2', 'htb',
                         'rate', '10gbit'],
                        ['qdisc', 'add', 'dev', dev, 'parent', '1:2', 'handle', '2:',
                         'pfifo', 'limit', '0'],
                        ['filter', 'add', 'dev', dev, 'parent', '1:', 'protocol', 'all',
                         'bpf', 'bytecode', program, 'classid', '1:2']):
                _in(ns, 'tc', *cmd)

    def stats(self) -> dict[str, dict[str, int]]:
        """Per host, what its link carried so far: bytes and packets each way, and the packets
        the loss filter dropped (both ends)."""
        out: dict[str, dict[str, int]] = {}
        for h in self.hosts:
            port = self.port(h)
            text = _ip('-n', self.lan, '-s', '-j', 'link', 'show', port).stdout
            st = json.loads(text)[0]['stats64']
            dropped = 0
            for ns, dev in ((self.lan, port), (self.namespace(h), 'eth0')):
                q = _in(ns, 'tc', '-s', '-j', 'qdisc', 'show', 'dev', dev).stdout
                dropped += sum(int(d.get('drops', 0)) for d in json.loads(q or '[]')
                               if d.get('kind') == 'pfifo')
            # The bridge port's rx is what the host sent, its tx what the host received.
            out[h] = {'bytes_sent': st['rx']['bytes'], 'packets_sent': st['rx']['packets'],
                      'bytes_received': st['tx']['bytes'],
                      'packets_received': st['tx']['packets'], 'packets_dropped': dropped}
        return out

    def describe(self, placed: Placement | None = None) -> dict[str, Any]:
        """The run's hosts for ``hosts.json``: namespaces, addresses, ports, nodes."""
        return {'run': self.run, 'lan': self.lan, 'multicast': self.multicast,
                'hosts': {h: {'namespace': self.namespace(h), 'address': self.address(h),
                              'port': self.port(h),
                              'nodes': placed.nodes_on(h) if placed else []}
                          for h in self.hosts}}


def _loss(text: str) -> tuple[str, float]:
    host, sep, p = text.rpartition(':')
    try:
        if not sep or not host:
            raise ValueError
        return host, float(p)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected HOST:P, got {text!r}') from None


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='python -m dsn_system.hosts',
                                 description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest='command', required=True)
    u = sub.add_parser('up', help="create the run's namespaces")
    u.add_argument('run', nargs='?', default='', help='the run id (unique per run)')
    u.add_argument('hosts', nargs='*', help='the host names, in address order')
    u.add_argument('--from', dest='source', type=Path, default=None, metavar='HOSTS_JSON',
                   help="the run id, hosts, multicast and link losses of launch.sh's "
                   'OUT/hosts.json instead')
    u.add_argument('--no-multicast', dest='multicast', action='store_false',
                   help='the bridge forwards no multicast (unicast peers only)')
    u.add_argument('--loss', type=_loss, action='append', default=[], metavar='HOST:P',
                   help="drop that share of the packets on the host's link (repeatable)")
    d = sub.add_parser('down', help="remove the run's namespaces")
    d.add_argument('run', help='the run id')
    lk = sub.add_parser('link', help="take a host's link down or up")
    lk.add_argument('run', help='the run id')
    lk.add_argument('host', help='the host')
    lk.add_argument('state', choices=('up', 'down'), help='the new state')
    ls = sub.add_parser('loss', help="set the packet loss on a host's link")
    ls.add_argument('run', help='the run id')
    ls.add_argument('host', help='the host')
    ls.add_argument('p', type=float, help='the share of packets dropped, 0 <= P < 1')
    s = sub.add_parser('stats', help="what each host's link carried (JSON)")
    s.add_argument('run', help='the run id')
    return ap


def discovery_environment(hosts: EmulatedHosts, described: dict[str, Any]) -> dict[str, str]:
    """What the nodes of a run described by ``hosts.json`` need in their environment to find
    each other: ``ROS_STATIC_PEERS`` (``peers``), or ``ROS_DISCOVERY_SERVER`` and the server's
    host ``DS_HOST`` (``server``); nothing for multicast. ``hosts up --from`` prints it as
    ``NAME=VALUE`` lines for ``launch.sh``."""
    mode = described.get('discovery', 'multicast')
    if mode == 'peers':
        return {'ROS_STATIC_PEERS': hosts.peers()}
    if mode == 'server':
        ds = described['discovery_server']
        return {'DS_HOST': ds['host'], 'ROS_DISCOVERY_SERVER': ds['locator']}
    return {}


def run_namespaces(run: str) -> list[str]:
    """The namespaces of run ``run`` that exist: its bridge's ``dsn-RUN`` and its hosts'
    ``dsn-RUN-HOST`` (sorted)."""
    lan = f'dsn-{run}'
    names = sorted(p.name for p in NETNS_DIR.iterdir()) if NETNS_DIR.is_dir() else []
    return [n for n in names if n == lan or n.startswith(lan + '-')]


def _existing(run: str) -> EmulatedHosts:
    """The hosts of a run that is up, from its namespaces' names (their order: by port)."""
    lan = f'dsn-{run}'
    if not (NETNS_DIR / lan).exists():
        raise HostsError(f'no emulated hosts for run {run!r} (no namespace {lan})')
    text = _ip('-n', lan, '-j', 'link', 'show', 'master', 'br0').stdout
    ports = sorted(int(d['ifname'][1:]) for d in json.loads(text or '[]'))
    names = {n[len(lan) + 1:] for n in run_namespaces(run) if n != lan}
    # Port K is host K; the host names come from the namespaces (in address order).
    by_address = {}
    for h in names:
        addr = _ip('-n', f'{lan}-{h}', '-j', 'addr', 'show', 'dev', 'eth0').stdout
        info = json.loads(addr)[0]['addr_info']
        by_address[int(info[0]['local'].rsplit('.', 1)[1])] = h
    return EmulatedHosts(run, [by_address[k] for k in ports if k in by_address])


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status (2: bad input, one line on stderr)."""
    args = _parser().parse_args(argv)
    try:
        if args.command == 'up':
            if args.source is not None:
                d = json.loads(args.source.read_text(encoding='utf-8'))
                args.run, args.hosts, args.multicast = d['run'], list(d['hosts']), d['multicast']
                args.loss = list(d['link_loss'].items())
            hosts = EmulatedHosts(args.run, args.hosts, multicast=args.multicast)
            hosts.up()
            try:
                for host, p in args.loss:
                    if host not in hosts.hosts:
                        raise HostsError(f'--loss: {host!r} is not a host of the run')
                    hosts.set_loss(host, p)
            except BaseException:
                hosts.down()
                raise
            if args.source is not None:
                for name, value in discovery_environment(hosts, d).items():
                    print(f'{name}={value}')
        elif args.command == 'down':
            EmulatedHosts(args.run, ['x']).down()
        else:
            hosts = _existing(args.run)
            if args.command == 'stats':
                print(json.dumps(hosts.stats()))
            elif args.host not in hosts.hosts:
                raise HostsError(f'{args.host!r} is not a host of run {args.run} '
                                 f"({', '.join(hosts.hosts)})")
            elif args.command == 'link':
                hosts.set_link(args.host, args.state == 'up')
            else:
                hosts.set_loss(args.host, args.p)
    except HostsError as exc:
        print(f'dsn_system.hosts: error: {exc}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
