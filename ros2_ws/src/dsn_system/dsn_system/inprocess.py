"""Build and run the whole distributed system in one process (one Context, one executor).

Every node is the same class the node processes run, with the names and parameters of the run's
one definition (:func:`dsn_system.run.run_nodes`); only the executor is shared. Used by the
ROS integration tests and by ``scripts/bench_ros.sh`` (in-process part)::

    with system(context, 'scenarios/paper.yaml') as sysm:
        sysm.run(timeout=60)
        result = sysm.recorder.result()
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
import contextlib
from dataclasses import dataclass
from pathlib import Path
import time
from typing import Any, TypeVar

from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter

from dsn_bag.recorder_node import RecorderNode
from dsn_plant_sim.plant_node import PlantNode
from dsn_runtime.runtime import cached_scenario, LockStepNode, make_executor, spin_until
from dsn_sensor_node.sensor_node import SensorNode
from dsn_system.run import NodeSpec, run_nodes
from robot_controller_node.robot_node import RobotNode

#: The node class each executable of a run runs (each takes ``node_name=`` and Node's options).
NODE_CLASSES: dict[str, Callable[..., LockStepNode]] = {
    'recorder_node': RecorderNode, 'plant_node': PlantNode, 'robot_node': RobotNode,
    'sensor_node': SensorNode}


def params(**kw: Any) -> list[Parameter]:
    """``parameter_overrides`` from keyword arguments."""
    return [Parameter(k, value=v) for k, v in kw.items()]


@dataclass
class System:
    """Every node of one run, plus the executor spinning them."""

    recorder: RecorderNode
    plant: PlantNode
    robot: RobotNode
    sensors: dict[int, SensorNode]
    extra: list[Node]
    executor: Any

    @property
    def nodes(self) -> list[Node]:
        """All nodes, recorder first."""
        return [self.recorder, self.plant, self.robot, *self.sensors.values(), *self.extra]

    def add(self, node: Node) -> None:
        """Add an extra (test) node to the executor."""
        self.extra.append(node)
        self.executor.add_node(node)

    def run(self, timeout: float) -> float:
        """Spin until the recorder has the whole run; return the wall time (s)."""
        t0 = time.monotonic()
        done = spin_until(self.executor, self.recorder.finished_future,
                          context=self.recorder.context, deadline=t0 + timeout)
        if not done:
            stuck = {n.get_name(): n.unmatched() for n in self.nodes
                     if hasattr(n, 'unmatched') and n.unmatched()}
            msg = (f'run not finished after {timeout} s: {self.recorder.complete_rows()} rows; '
                   f'unmatched endpoints: {stuck}')
            raise TimeoutError(msg)
        return time.monotonic() - t0


@contextlib.contextmanager
def system(context: Context, scenario: Path | str, *, seed: int = -1, bounds: str = 'tight',
           executor: str = 'events', horizon: int = 0,
           namespace: str = '', auth_key_file: str = '') -> Iterator[System]:
    """Create every node of ``scenario`` in ``context``; destroy them (reverse order) after.

    ``auth_key_file``: every node seals and checks its frames with the key in this file
    (empty: ``$DSN_AUTH_KEY_FILE`` if set, else no authentication).
    """
    path = str(scenario)
    specs = run_nodes(path, cached_scenario(path), seed=seed, bounds=bounds, horizon=horizon,
                      auth_key_file=auth_key_file)
    created: list[Node] = []
    ex = make_executor(executor, context=context)
    try:
        # Created recorder, plant, robot, then the sensors (the order this harness always had).
        by_name = {spec.name: spec for spec in specs}
        order = ['recorder', 'plant', 'robot'] + [s.name for s in specs
                                                  if s.name.startswith('sensor_')]
        nodes: dict[str, LockStepNode] = {}
        for name in order:
            nodes[name] = _create(by_name[name], context, namespace)
            created.append(nodes[name])
        for n in created:
            ex.add_node(n)
        sensors = {int(name.split('_')[1]): n for name, n in nodes.items()
                   if name.startswith('sensor_')}
        sysm = System(recorder=_as(nodes['recorder'], RecorderNode),
                      plant=_as(nodes['plant'], PlantNode), robot=_as(nodes['robot'], RobotNode),
                      sensors={i: _as(n, SensorNode) for i, n in sensors.items()}, extra=[],
                      executor=ex)
        yield sysm
        created.extend(sysm.extra)
    finally:
        for n in reversed(created):
            ex.remove_node(n)
            n.destroy_node()
        ex.shutdown(timeout_sec=1.0)


def _create(spec: NodeSpec, context: Context, namespace: str) -> LockStepNode:
    """The node of ``spec`` in ``context`` (its parameters as overrides, its remaps as args)."""
    cls = NODE_CLASSES[spec.executable]
    return cls(node_name=spec.name, context=context, namespace=namespace,
               parameter_overrides=params(**spec.params), cli_args=spec.cli_args() or None)


_N = TypeVar('_N', bound=LockStepNode)


def _as(node: LockStepNode, cls: type[_N]) -> _N:
    if not isinstance(node, cls):  # pragma: no cover - NODE_CLASSES maps names to classes
        msg = f'{node.get_name()} is a {type(node).__name__}, not a {cls.__name__}'
        raise TypeError(msg)
    return node
