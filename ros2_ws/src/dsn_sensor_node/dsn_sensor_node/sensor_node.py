"""One sensor of a distributed sensor network: Algorithm 2 over ROS 2 topics (SPEC section 4).

Per step ``t`` (lock-step; see docs/PROTOCOL.md) the node

1. waits for its measurement ``y_i(t)``; when its epoch (the task the robot decided for ``t``)
   is newer than the sensor's, it also waits for the task message ``M`` of that epoch and
   applies it (:meth:`~dsn_core.estimator.SensorEstimator.receive_handover`);
2. runs the predicted control and the local update and publishes ``x_bar_{i,0}`` on its own
   consensus topic;
3. for ``l = 1..L``: once every neighbour's ``x_bar_{j,l-1}`` is in, computes ``x_bar_{i,l}``
   (neighbours in ascending id) and publishes it (``l < L``);
4. ``x_hat_i(t+1) = x_bar_{i,L}``: publishes it on its estimate topic and, if it is the
   reporting sensor, on the report topic to the robot.

A task message that removes the sensor from the network makes it idle (no traffic) once it has
finished the previous step; a later task message naming it as a member wakes it up. Messages
that arrive early (a neighbour one round ahead, ``M`` before the measurement) are buffered by
``(t, l, sender)``. Every message is checked against the protocol before it is buffered:
a step (or round) already done is ``stale``, a second copy ``duplicate``, a step further ahead
than the protocol lets a writer run ``future``; each is dropped and counted (see
:class:`~dsn_msgs_py.runtime.Rejections`).
"""

from __future__ import annotations

from std_msgs.msg import Float64MultiArray

from dsn_core import rng
from dsn_core.estimator import HandOver, SensorEstimator
from dsn_msgs_py import topics
from dsn_msgs_py.errors import DecodeError
from dsn_msgs_py.messages import Consensus, Estimate, Measurement, TaskMessage
from dsn_msgs_py.runtime import (
    cached_scenario,
    existing_scenario,
    LockStepNode,
    run,
    scenario_path,
)

#: Parameter defaults (see config/sensor_node.yaml).
DEFAULTS = {'sensor_id': 1, 'scenario': '', 'seed': -1}


class SensorNode(LockStepNode):
    """A sensor node; parameters ``sensor_id``, ``scenario``, ``seed``."""

    def __init__(self, *, node_name: str = 'sensor', **kwargs: object) -> None:
        super().__init__(node_name, **kwargs)
        self.sensor_id = int(self.param(
            'sensor_id', DEFAULTS['sensor_id'], 'id of this sensor in the scenario file',
            int_range=(0, 1_000_000)))
        path = str(self.param('scenario', DEFAULTS['scenario'],
                              'scenario YAML (path, or a name in scenarios/; empty = seed)',
                              validate=existing_scenario))
        seed = int(self.param('seed', DEFAULTS['seed'],
                              "random seed of the run (-1 = the scenario file's seed)",
                              int_range=(-1, 2**31 - 1)))
        sc = cached_scenario(str(scenario_path(path)))
        i = self.sensor_id
        if i not in sc.sensors:
            msg = f'sensor_id {i} is not a sensor of scenario {sc.name!r} ({sorted(sc.sensors)})'
            raise ValueError(msg)
        self.scenario = sc
        self.seed = sc.seed if seed < 0 else seed
        self.est = SensorEstimator(sc, i, rng.initial_estimate(sc, self.seed, i))
        self.rows = sc.sensors[i].C.shape[0]
        nets = {t.network.name: t.network for t in sc.tasks}
        my_nets = [net for net in nets.values() if i in net.members]
        self.all_neighbours = sorted({j for net in my_nets for j in net.neighbours(i)})
        self.reporter = any(net.reporting == i for net in my_nets)
        self.known_sensors = frozenset(sc.sensors)
        # Per task epoch: my neighbours in that task's network (None: not a member).
        self.neighbours_in: dict[int, frozenset[int] | None] = {
            k: (frozenset(t.network.neighbours(i)) if i in t.network.members else None)
            for k, t in enumerate(sc.tasks, start=1)}

        # Protocol state: the next step to run, the consensus round in progress (None: waiting
        # for the measurement), the current value, and the buffers of early messages.
        self.t = 1
        self.round: int | None = None
        self.value = None
        self.neigh: tuple[int, ...] = ()
        self.meas: dict[int, Measurement] = {}
        self.handovers: dict[int, TaskMessage] = {}
        self.cons: dict[tuple[int, int], dict[int, Consensus]] = {}
        # How far ahead of this sensor a legitimate message can be, in steps: a neighbour is
        # at most one step ahead (it needs my values of every round), the plant and the robot
        # one more; a sensor further away is bounded by its graph distance (< number of
        # sensors). Anything beyond is refused as `future`, so buffers stay bounded.
        self.window = len(sc.sensors) + 2

        self.pub_cons = None
        if self.all_neighbours:
            self.pub_cons = self.create_publisher(Float64MultiArray, topics.consensus_topic(i),
                                                  topics.QOS['consensus'])
        self.pub_est = self.create_publisher(Float64MultiArray, topics.estimate_topic(i),
                                             topics.QOS['estimate'])
        self.pub_report = None
        if self.reporter:
            self.pub_report = self.create_publisher(Float64MultiArray, topics.REPORT,
                                                    topics.QOS[topics.REPORT])
        self.sub_meas = self.create_subscription(
            Float64MultiArray, topics.measurement_topic(i), self._on_measurement,
            topics.QOS['measurement'], raw=True)
        self.sub_task = self.create_subscription(Float64MultiArray, topics.TASK, self._on_task,
                                                 topics.QOS[topics.TASK], raw=True)
        self.sub_cons = [
            self.create_subscription(Float64MultiArray, topics.consensus_topic(j),
                                     self._on_consensus, topics.QOS['consensus'], raw=True)
            for j in self.all_neighbours]

        # Start-up gate: every peer of every endpoint (the recorder included) has matched.
        if self.pub_cons is not None:
            self.require(self.pub_cons.get_subscription_count, len(self.all_neighbours),
                         'consensus subscribers')
        self.require(self.pub_est.get_subscription_count, 1, 'estimate subscribers (recorder)')
        if self.pub_report is not None:
            self.require(self.pub_report.get_subscription_count, 1, 'report subscribers')
        self.require(self.sub_meas.get_publisher_count, 1, 'measurement publisher (plant)')
        self.require(self.sub_task.get_publisher_count, 1, 'task publisher (robot)')
        for j, sub in zip(self.all_neighbours, self.sub_cons, strict=True):
            self.require(sub.get_publisher_count, 1, f'consensus publisher of sensor {j}')
        self.start_gate(i)

    # -- callbacks (short: decode, check against the protocol, buffer, advance) -----------
    def _on_measurement(self, msg: bytes) -> None:
        try:
            m = Measurement.decode(msg, sensor=self.sensor_id, rows=self.rows)
            self._check_step('measurement', m.t, self.meas)
            if self.neighbours_in.get(m.epoch) is None:
                raise DecodeError('measurement', f'epoch {m.epoch}: sensor {self.sensor_id} is '
                                                 'not a member of that task', code='unexpected')
        except DecodeError as exc:
            self._reject(exc)
            return
        self.meas[m.t] = m
        self._advance()

    def _on_task(self, msg: bytes) -> None:
        try:
            m = TaskMessage.decode(msg, n=self.scenario.n, sensors=self.known_sensors)
            if m.eta > len(self.scenario.tasks):
                raise DecodeError('task', f'eta {m.eta} > number of tasks', code='content')
            if self.sensor_id in m.recipients:
                self._check_step('task', m.t, self.handovers)
        except DecodeError as exc:
            self._reject(exc)
            return
        if self.sensor_id in m.recipients:
            self.handovers[m.t] = m
            self._advance()

    def _on_consensus(self, msg: bytes) -> None:
        try:
            c = Consensus.decode(msg, n=self.scenario.n, senders=self.all_neighbours)
            if not 1 <= c.epoch <= len(self.scenario.tasks):
                raise DecodeError('consensus', f'epoch {c.epoch} is not a task',
                                  code='unexpected')
        except DecodeError as exc:
            self._reject(exc)
            return
        # Keep it only if the sender is my neighbour in the network of its epoch (a sensor
        # that left the network, or that is not yet in it, drops it: protocol traffic, not a
        # rejection).
        nb = self.neighbours_in.get(c.epoch)
        if nb is None or c.sender not in nb:
            return
        try:
            if c.rnd >= self.scenario.task(c.epoch).network.L:
                raise DecodeError('consensus', f'round {c.rnd} >= L of task {c.epoch}',
                                  code='unexpected')
            if c.t < self.t or (c.t == self.t and self.round is not None
                                and c.rnd < self.round - 1):
                raise DecodeError('consensus', f'(t={c.t}, l={c.rnd}) from sensor {c.sender} '
                                  f'is done (at t={self.t}, round {self.round})', code='stale')
            if self.est.active and c.t > self.t + self.window:
                raise DecodeError('consensus', f't={c.t} is more than {self.window} steps '
                                  f'ahead of step {self.t}', code='future')
            got = self.cons.setdefault((c.t, c.rnd), {})
            if c.sender in got:
                raise DecodeError('consensus', f'(t={c.t}, l={c.rnd}) from sensor {c.sender} '
                                  'already received', code='duplicate')
        except DecodeError as exc:
            self._reject(exc)
            return
        got[c.sender] = c
        if self.round is not None:
            self._advance()

    def _check_step(self, kind: str, t: int, buffer: dict[int, object]) -> None:
        """Raise unless step ``t`` is one this sensor can still use and has not buffered."""
        if t in buffer:
            raise DecodeError(kind, f'step {t} already received', code='duplicate')
        if self.est.active:
            if t < self.t or (t == self.t and self.round is not None):
                raise DecodeError(kind, f'step {t} is done (at step {self.t})', code='stale')
            if t > self.t + self.window:
                raise DecodeError(kind, f'step {t} is more than {self.window} steps ahead of '
                                  f'step {self.t}', code='future')
        elif t < self.t:  # idle: any later step may wake it (the robot may be far ahead)
            raise DecodeError(kind, f'step {t} is before step {self.t}', code='stale')

    def _reject(self, exc: DecodeError) -> None:
        self.reject(exc)

    def on_ready(self) -> None:
        """Publish ``x_hat_i(1)`` (and report it, if reporting) once everything has matched."""
        if self.est.active:
            self._publish_estimate(1)
        self._advance()

    # -- the protocol ------------------------------------------------------------------
    def _advance(self) -> None:
        """Run every part of the step that the buffered messages allow."""
        if not self.ready:
            return
        est = self.est
        while True:
            if self.round is None:
                if not est.active:
                    woken = [t for t, h in self.handovers.items()
                             if self.neighbours_in.get(h.eta) is not None]
                    if not woken:
                        return
                    self.t = min(woken)
                ho = self.handovers.get(self.t)
                if ho is not None and self.neighbours_in.get(ho.eta) is None:
                    # M removes this sensor: it has finished step t - 1; go quiet.
                    est.receive_handover(_handover(ho))
                    del self.handovers[self.t]
                    self.meas.clear()
                    self.cons.clear()
                    return
                m = self.meas.get(self.t)
                if m is None:
                    return
                if m.epoch != est.eta:
                    if ho is None or ho.eta != m.epoch:
                        return  # the task message of this epoch is still on its way
                    est.receive_handover(_handover(ho))
                    del self.handovers[self.t]
                del self.meas[self.t]
                self.value = est.local_update(self.t, m.y)
                self.neigh = est.neighbours
                self.round = 1
                self._publish_consensus(0)
            else:
                key = (self.t, self.round - 1)
                got = self.cons.get(key, {})
                if len(got) < len(self.neigh):
                    return
                self.cons.pop(key, None)
                self.value = est.consensus(self.value, [(j, got[j].value) for j in self.neigh])
                if self.round < est.rounds:
                    self._publish_consensus(self.round)
                    self.round += 1
                else:
                    est.finish_step(self.value)
                    self.t += 1
                    self.round = None
                    self.value = None
                    self._publish_estimate(self.t)

    def _publish_consensus(self, rnd: int) -> None:
        if self.pub_cons is not None and self.neigh:
            self.pub_cons.publish(Consensus(t=self.t, rnd=rnd, sender=self.sensor_id,
                                            epoch=self.est.eta, value=self.value).encode())

    def _publish_estimate(self, t: int) -> None:
        msg = Estimate(t=t, sender=self.sensor_id, epoch=self.est.eta,
                       xhat=self.est.xhat).encode()
        self.pub_est.publish(msg)
        if self.pub_report is not None and self.est.is_reporting:
            self.pub_report.publish(msg)


def _handover(m: TaskMessage) -> HandOver:
    return HandOver(eta=m.eta, t=m.t, xhat=m.xhat, reporting=m.reporting,
                    recipients=m.recipients)


def main(args: list[str] | None = None) -> None:
    """Entry point (``sensor_node``): ``--ros-args -p sensor_id:=3 -p scenario:=...``."""
    run(SensorNode, args)


if __name__ == '__main__':
    main()
