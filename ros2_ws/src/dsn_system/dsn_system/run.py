"""The one definition of a dsn_nav run: which nodes, their names, parameters and remaps.

:func:`run_nodes` lists the nodes of a run as :class:`NodeSpec` s. The in-process harness
(:mod:`dsn_system.inprocess`) creates them in one process, ``scripts/launch.sh`` starts each as
its own process from :meth:`NodeSpec.argv` (printed by ``python -m dsn_system.launch nodes``),
and the intruder tool (:mod:`dsn_system.intruder`) attacks the topics of the same sensors
(``Scenario.sensor_ids``). A parameter left at its node's default is not listed, so a spec says
only what this run sets.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dsn_core.bounds import DEFAULT_WINDOW
from dsn_core.scenario import Scenario

#: Name, package and executable of the nodes every run has, in start order (recorder first:
#: it is the barrier's sink; the sensors come between it and the robot).
RECORDER = ('recorder', 'dsn_bag', 'recorder_node')
ROBOT = ('robot', 'robot_controller_node', 'robot_node')
PLANT = ('plant', 'dsn_plant_sim', 'plant_node')
#: The live view (``launch.sh --foxglove``), last: it reads the run once it has started.
FOXGLOVE = ('foxglove', 'dsn_system', 'foxglove_bridge')
#: The address the live view binds to unless told otherwise: this machine only.
DEFAULT_HOST = '127.0.0.1'
SENSOR = ('dsn_sensor_node', 'sensor_node')


@dataclass(frozen=True)
class NodeSpec:
    """One node of a run.

    ``name`` is the node name (``__node:=``); ``package`` and ``executable`` the console script
    and its ``share/<package>/config/<executable>.yaml``; ``params`` the parameters this run sets
    (on top of that YAML); ``remaps`` topic remappings ``from -> to``; ``extra_params_files``
    parameter files read after the shipped one and before ``params`` (``launch.sh --params``,
    :mod:`dsn_system.params`).
    """

    name: str
    package: str
    executable: str
    params: dict[str, Any]
    remaps: dict[str, str] = field(default_factory=dict)
    extra_params_files: tuple[str, ...] = ()

    def ros_args(self) -> list[str]:
        """``-r __node:=NAME``, then ``-p KEY:=VALUE`` per parameter, ``-r FROM:=TO`` per remap."""
        out = ['-r', f'__node:={self.name}']
        for key, value in self.params.items():
            out += ['-p', f'{key}:={_ros_value(value)}']
        for src, dst in self.remaps.items():
            out += ['-r', f'{src}:={dst}']
        return out

    def params_file(self, prefix: Path) -> Path:
        """The node's shipped parameter file under the install ``prefix``."""
        return prefix / 'share' / self.package / 'config' / f'{self.executable}.yaml'

    def argv(self, prefix: Path) -> list[str]:
        """The command line starting this node from the install ``prefix`` (the venv)."""
        files = [str(self.params_file(prefix)), *self.extra_params_files]
        return [str(prefix / 'bin' / self.executable), '--ros-args',
                *(a for f in files for a in ('--params-file', f)), *self.ros_args()]

    def cli_args(self) -> list[str]:
        """The remaps as rclpy ``Node(cli_args=...)`` (parameters go as overrides)."""
        out = ['--ros-args']
        for src, dst in self.remaps.items():
            out += ['-r', f'{src}:={dst}']
        return out if self.remaps else []


def _ros_value(value: Any) -> str:
    """A parameter value as ``-p`` text (``true``/``false`` for booleans)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    return str(value)


def run_nodes(scenario: Path | str, sc: Scenario, *, seed: int = -1, bounds: str = 'tight',
              record: bool | None = None, out_dir: str = '', bag_dir: str = '',
              wall_clock_origin: float | None = None, horizon: int = 0,
              crash_at: Mapping[int, str] | None = None,
              auth_key_file: str = '', foxglove_port: int | None = None,
              foxglove_host: str = '', realtime: bool = False, rate: float = 1.0,
              loss: float = 0.0, slow: Mapping[int, tuple[float, int]] | None = None,
              window: int = DEFAULT_WINDOW) -> list[NodeSpec]:
    """Every node of a run of scenario file ``scenario`` (designed: ``sc``), in start order.

    Parameters
    ----------
    seed, bounds
        The run's seed (-1: the scenario file's) and bound mode.
    record
        Whether the collector records a bag: every node gets ``recorded`` (its start-up gate
        waits for the bag's reader too). ``None``: the parameter is not set (in-process runs).
    out_dir, bag_dir, wall_clock_origin
        The collector's output directory, bag directory (only when ``record``) and the wall
        time (s since the epoch) the run was started at; empty / None: not set.
    horizon
        The plant's step limit (0: the scenario's horizon).
    crash_at
        Fault injection: sensor id -> ``T:L`` or ``T:L:hang`` (the sensor's ``crash_at``).
    auth_key_file
        Every node's HMAC key file (empty: not set; the nodes then read ``$DSN_AUTH_KEY_FILE``).
    foxglove_port, foxglove_host
        With a port (0: any free one), the run has a live view: the Foxglove WebSocket bridge
        (:mod:`dsn_system.foxglove_bridge`) serving every topic on ``foxglove_host`` (empty:
        its default, 127.0.0.1). It is no protocol node: nothing of the run depends on it.
    realtime, rate
        Real time (docs/PROTOCOL.md): the plant releases a step every ``dt / rate`` seconds of
        wall clock and the sensors' rounds run against deadlines.
    loss
        Emulated message loss (lock-step): each neighbour value is dropped with this
        probability (the hash of :mod:`dsn_core.loss`, the run's seed).
    slow
        Fault injection: sensor id -> (seconds, first round): its consensus values of the
        rounds from that one on (0: all) go out that much late.
    window
        A run with receipts: the window K of the robot's realised-pattern bound (SPEC 5.6),
        given to the robot and to the collector (which records it in the bag, so that
        ``replay verify`` recomputes the bound with it).

    A run with receipts (real time or loss) has the sensors put their receipt masks on their
    estimates and the robot and the collector read them (``receipts``). The collector keeps
    its normal priority in real time too: run at niceness 10 it fell so far behind that Fast DDS
    lost 94 of one sensor's consensus samples to the bag (first and last steps of that sensor's
    task), so a lower priority is not a free way to give the loop the CPU.
    """
    common: dict[str, Any] = {'scenario': str(scenario)}
    if record is not None:
        common['recorded'] = record
    key: dict[str, Any] = {'auth_key_file': auth_key_file} if auth_key_file else {}
    clock: dict[str, Any] = {'realtime': True, 'rate': float(rate)} if realtime else {}
    receipts: dict[str, Any] = ({'receipts': True, 'window': int(window)}
                                if realtime or loss > 0 else {})
    rec: dict[str, Any] = {**common, 'seed': seed, 'bounds': bounds, **receipts, **clock}
    if out_dir:
        rec['out_dir'] = out_dir
    if wall_clock_origin is not None:
        rec['wall_clock_origin'] = wall_clock_origin
    if record and bag_dir:
        rec['bag_dir'] = bag_dir
    nodes = [NodeSpec(*RECORDER, {**rec, **key})]
    crashes = dict(crash_at or {})
    for i in sc.sensor_ids:
        p: dict[str, Any] = {**common, 'sensor_id': i, 'seed': seed, **clock}
        if i in crashes:
            p['crash_at'] = crashes[i]
        if loss > 0:
            p['loss_probability'] = float(loss)
        if slow and i in slow:
            p['publish_delay'] = float(slow[i][0])
            if slow[i][1]:
                p['publish_delay_from'] = int(slow[i][1])
        nodes.append(NodeSpec(f'sensor_{i}', *SENSOR, {**p, **key}))
    nodes.append(NodeSpec(*ROBOT, {**common, 'bounds': bounds, **receipts, **clock, **key}))
    plant: dict[str, Any] = {**common, 'seed': seed, **clock}
    if horizon:
        plant['horizon'] = horizon
    nodes.append(NodeSpec(*PLANT, {**plant, **key}))
    if foxglove_port is not None:
        live: dict[str, Any] = {'scenario': str(scenario), 'port': foxglove_port}
        if foxglove_host:
            live['host'] = foxglove_host
        nodes.append(NodeSpec(*FOXGLOVE, live))
    return nodes


#: ``launch.sh --group``: one process per node (each sensor alone, the default), or the
#: sensors of each network in one process.
GROUP_NODE = 'node'
GROUP_NETWORK = 'network'


@dataclass(frozen=True)
class Process:
    """One OS process of a run: ``name`` (its log is ``logs/<name>.log``), the host it runs
    on (``-``: this one) and its nodes. One node: that node's own executable; several: a
    :mod:`dsn_system.container` of them."""

    name: str
    host: str
    nodes: tuple[NodeSpec, ...]

    def argv(self, prefix: Path) -> list[str]:
        """The command line of the process, from the install ``prefix`` (the venv)."""
        if len(self.nodes) == 1:
            return self.nodes[0].argv(prefix)
        out = [str(prefix / 'bin' / 'python'), '-m', 'dsn_system.container']
        for k, spec in enumerate(self.nodes):
            out += (['--node'] if k else []) + spec.argv(prefix)
        return out


def group_size(text: str) -> int | None:
    """``--group`` as sensors per process (``None``: a whole network), or ValueError."""
    if text == GROUP_NODE:
        return 1
    if text == GROUP_NETWORK:
        return None
    if text.isdigit() and int(text) >= 1:
        return int(text)
    msg = (f'--group must be {GROUP_NODE}, {GROUP_NETWORK} or a number of sensors per '
           f'process >= 1, got {text!r}')
    raise ValueError(msg)


def group_option(text: str) -> str:
    """``--group`` as an argparse ``type``: the text, once :func:`group_size` accepts it."""
    try:
        group_size(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def processes(specs: list[NodeSpec], sc: Scenario, size: int | None,
              host_of: Mapping[str, str] | None = None) -> list[Process]:
    """The run's processes: every node alone, except the sensors, which share processes of
    ``size`` (``None``: all of a network) per network, in the order of the scenario's
    networks and their members (a sensor of several networks goes with its first), and per
    host (``host_of``: node name -> host; none: all on this one). A sensor with fault
    injection (``crash_at``, ``publish_delay``) runs alone: its fault is its process's.
    A group takes the place of its first sensor in the start order."""
    host_of = host_of or {}
    by_name = {s.name: s for s in specs}
    alone = {s.name for s in specs
             if not s.name.startswith('sensor_') or size == 1
             or 'crash_at' in s.params or 'publish_delay' in s.params}
    groups: list[list[NodeSpec]] = []
    placed: set[str] = set()
    nets = {t.network.name: t.network for t in sc.tasks}
    for net in nets.values():
        chunks: dict[str, list[list[NodeSpec]]] = {}
        for i in net.members:
            name = f'sensor_{i}'
            if name not in by_name or name in alone or name in placed:
                continue
            placed.add(name)
            per_host = chunks.setdefault(host_of.get(name, '-'), [[]])
            if size is not None and len(per_host[-1]) == size:
                per_host.append([])
            per_host[-1].append(by_name[name])
        groups += [c for per_host in chunks.values() for c in per_host if c]
    first = {g[0].name: g for g in groups if len(g) > 1}
    later = {s.name for g in first.values() for s in g[1:]}
    out: list[Process] = []
    k = 0
    for spec in specs:
        if spec.name in first:
            k += 1
            out.append(Process(f'sensors_{k}', host_of.get(spec.name, '-'),
                               tuple(first[spec.name])))
        elif spec.name not in later:
            out.append(Process(spec.name, host_of.get(spec.name, '-'), (spec,)))
    return out
