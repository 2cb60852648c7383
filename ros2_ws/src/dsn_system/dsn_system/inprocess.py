"""Build and run the whole distributed system in one process (one Context, one executor).

Every node is the same class the node processes run; only the executor is shared. Used by the
ROS integration tests and by ``scripts/bench_ros.sh`` (in-process part)::

    with system(context, 'scenarios/paper.yaml') as sysm:
        sysm.run(timeout=60)
        result = sysm.recorder.result()
"""

from __future__ import annotations

from collections.abc import Iterator
import contextlib
from dataclasses import dataclass
from pathlib import Path
import time
from typing import Any

from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter

from dsn_bag.recorder_node import RecorderNode
from dsn_plant_sim.plant_node import PlantNode
from dsn_runtime.runtime import cached_scenario, make_executor, spin_until
from dsn_sensor_node.sensor_node import SensorNode
from robot_controller_node.robot_node import RobotNode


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
    sc = cached_scenario(path)
    ids = sorted({i for t in sc.tasks for i in t.network.members})
    created: list[Node] = []
    ex = make_executor(executor, context=context)
    try:
        kw: dict[str, Any] = {'context': context, 'namespace': namespace}
        key = {'auth_key_file': auth_key_file}
        rec = RecorderNode(parameter_overrides=params(scenario=path, seed=seed, bounds=bounds,
                                                      **key),
                           **kw)
        created.append(rec)
        plant = PlantNode(parameter_overrides=params(scenario=path, seed=seed,
                                                      horizon=horizon, **key), **kw)
        created.append(plant)
        robot = RobotNode(parameter_overrides=params(scenario=path, bounds=bounds, **key), **kw)
        created.append(robot)
        sensors = {}
        for i in ids:
            sensors[i] = SensorNode(node_name=f'sensor_{i}', parameter_overrides=params(
                scenario=path, sensor_id=i, seed=seed, **key), **kw)
            created.append(sensors[i])
        for n in created:
            ex.add_node(n)
        sysm = System(recorder=rec, plant=plant, robot=robot, sensors=sensors, extra=[],
                      executor=ex)
        yield sysm
        created.extend(sysm.extra)
    finally:
        for n in reversed(created):
            ex.remove_node(n)
            n.destroy_node()
        ex.shutdown(timeout_sec=1.0)
