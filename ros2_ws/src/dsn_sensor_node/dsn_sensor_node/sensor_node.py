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
:class:`~dsn_runtime.runtime.Rejections`).

Crash faults (docs/RELIABILITY.md): on the robot's ``halt`` a member of the network in force
stops where it is and answers with the first step it has not completed (``Progress``, on the
report topic). On the ``go`` of a new configuration generation it goes back to the start of
the redo step ``k`` (it keeps the start, ``x_hat`` after any hand-over, and the measurement of
its recent steps for this), re-designs the network for the survivors
(:meth:`~dsn_core.estimator.SensorEstimator.apply_reconfiguration`) and redoes the steps from
``k`` on; a member still in an earlier step (stuck on a value the dead sensor never sent) skips
to ``k`` and applies the reconfiguration after the hand-over of step ``k``; at ``t = 1`` it
re-sends ``x_hat(1)``. Consensus values and estimates carry the generation, so a value computed
before the reconfiguration is never mixed with one computed after it.

Fault injection for tests: the parameter ``crash_at`` (``"T:L"``) makes the process SIGKILL
itself right after it publishes consensus round ``L`` of step ``T`` (``L`` = the network's
number of rounds: right after ``x_hat(T + 1)``), a deterministic point for a crash;
``"T:L:hang"`` makes it hang there instead (a busy loop: its DDS liveliness stays asserted, so
only the robot's round timeout finds it).
"""

from __future__ import annotations

from collections.abc import Mapping
import os
import signal
import time
from typing import Any

from dsn_core import rng
from dsn_core.estimator import Array, as_value, HandOver, Reconfiguration, SensorEstimator, Value
from dsn_core.loss import emulated_masks, LossModel
from dsn_msgs_py import topics
from dsn_msgs_py.errors import DecodeError
from dsn_msgs_py.messages import (
    Consensus,
    Estimate,
    Measurement,
    Progress,
    ReconfigMessage,
    TaskSwitch,
)
from dsn_runtime import realtime
from dsn_runtime.runtime import (
    cached_scenario,
    existing_scenario,
    LockStepNode,
    run,
    scenario_path,
)

#: Parameter defaults (see config/sensor_node.yaml).
DEFAULTS: dict[str, Any] = {'sensor_id': 1, 'scenario': '', 'seed': -1, 'crash_at': '',
                            'realtime': False, 'rate': realtime.DEFAULT_RATE,
                            'consensus_budget': realtime.DEFAULT_BUDGET, 'publish_delay': 0.0,
                            'publish_delay_from': 0,
                            'loss_probability': 0.0, 'loss_seed': -1}


def parse_crash_at(value: object) -> tuple[int, int, bool] | None:
    """``"T:L"`` -> ``(T, L, False)``, ``"T:L:hang"`` -> ``(T, L, True)``, ``""`` -> None (the
    ``crash_at`` parameter).

    Raises
    ------
    ValueError
        Naming what is wrong.
    """
    text = str(value).strip()
    if not text:
        return None
    parts = text.split(':')
    hang = len(parts) == 3 and parts[2] == 'hang'
    try:
        if len(parts) != 2 and not hang:
            raise ValueError
        t, rnd = int(parts[0]), int(parts[1])
    except ValueError:
        raise ValueError(f'expected "T:L" or "T:L:hang" (T, L integers) or "", got '
                         f'{text!r}') from None
    if t < 1 or rnd < 0:
        raise ValueError(f'expected T >= 1 and L >= 0, got {text!r}')
    return t, rnd, hang


def _crash_problem(value: object) -> str | None:
    try:
        parse_crash_at(value)
    except ValueError as exc:
        return str(exc)
    return None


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
        self.crash_at = parse_crash_at(self.param(
            'crash_at', DEFAULTS['crash_at'],
            'fault injection for tests: "T:L" = SIGKILL this process right after publishing '
            'consensus round L of step T (L = the number of rounds: after x_hat(T+1)); '
            '"T:L:hang" = hang there (a busy loop, liveliness kept); empty = never',
            validate=_crash_problem))
        self._declare_timing()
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
        self.known_sensors = frozenset(sc.sensors)
        self.decode_consensus = Consensus.decoder(sc.n, frozenset(self.all_neighbours))
        self.read_consensus = Consensus.reader(sc.n, frozenset(self.all_neighbours))
        self.frame_consensus = Consensus.framer(sc.n)
        self.frame_estimate = Estimate.framer(sc.n, sc.dt)
        #: Emulated loss (lock-step): the hash of dsn_core.loss decides which values are used.
        self.loss = (LossModel(self.loss_p, self.seed if self.loss_seed < 0 else self.loss_seed)
                     if self.loss_p > 0 else None)
        #: Estimates carry the receipt masks of their step (the robot certifies with them).
        self.with_receipts = self.realtime or self.loss is not None
        self.period = realtime.wall_period(sc.dt, self.rate)
        # Receipt masks of the rounds of the step in progress; values that came too late.
        self.step_masks: list[int] = []
        self.late = 0
        self.loss_row: Any = None
        self.step_deadline = 0.0
        #: The round whose deadline passed ((gen, t, round)): it closes with what is in.
        self.expired: tuple[int, int, int] | None = None
        self.alarm = realtime.OneShot(self, self._on_deadline) if self.realtime else None
        self.frame_report = Estimate.report_framer(sc.n, sc.dt)
        # L of each task's network (a crash re-design keeps L), by epoch.
        self.rounds_in = {k: t.network.L for k, t in enumerate(sc.tasks, start=1)}
        # Per task epoch: my neighbours in that task's network (None: not a member).
        self.neighbours_in: dict[int, frozenset[int] | None] = {
            k: (frozenset(t.network.neighbours(i)) if i in t.network.members else None)
            for k, t in enumerate(sc.tasks, start=1)}

        # Protocol state: the next step to run, the consensus round in progress (None: waiting
        # for the measurement), the current value, and the buffers of early messages.
        self.t = 1
        self.round: int | None = None
        self.value: Value | None = None
        self.neigh: tuple[int, ...] = ()
        self.meas: dict[int, Measurement] = {}
        self.handovers: dict[int, TaskSwitch] = {}
        # Consensus values (x_bar) by (configuration generation, step, round), sender.
        self.cons: dict[tuple[int, int, int], dict[int, Array | Value]] = {}
        #: Configuration generation in force (crash reconfigurations applied).
        self.gen = 0
        # The start of each recent step begun: t -> (x_hat(t) after any hand-over, its
        # measurement), for a redo after a crash fault.
        self.saved: dict[int, tuple[Array, Measurement]] = {}
        # A reconfiguration whose redo step this sensor has not begun yet (applied at its
        # start, after the step's hand-over).
        self.pending: ReconfigMessage | None = None
        # Halted by the robot during a crash recovery (nothing advances until its `go`).
        self.halted = False
        self.stopped = False
        # How far ahead of this sensor a legitimate message can be, in steps: a neighbour is
        # at most one step ahead (it needs my values of every round), the plant and the robot
        # one more; a sensor further away is bounded by its graph distance (< number of
        # sensors). Anything beyond is refused as `future`, so buffers stay bounded.
        self.window = len(sc.sensors) + 2

        self.pub_cons = None
        self.send_cons: Any = None
        self.send_late: Any = None
        if self.all_neighbours:
            self.pub_cons = self.publisher(topics.TYPES['consensus'], topics.consensus_topic(i),
                                           topics.QOS['consensus'])
            self.send_cons = self.pub_cons.publish
            if self.publish_delay > 0:
                self.send_late = realtime.DelayedOutlet(self.pub_cons.publish,
                                                        self.publish_delay).bind(self).publish
        self.pub_est = self.publisher(topics.TYPES['estimate'], topics.estimate_topic(i),
                                      topics.QOS['estimate'])
        # Every sensor can become the reporting one after a crash fault.
        self.pub_report = self.publisher(topics.TYPES[topics.REPORT], topics.REPORT,
                                         topics.QOS[topics.REPORT])
        self.sub_meas = self.subscribe(topics.TYPES['measurement'], topics.measurement_topic(i),
                                       self._on_measurement, topics.QOS['measurement'])
        self.sub_task = self.subscribe(topics.TYPES[topics.TASK], topics.TASK, self._on_task,
                                       topics.QOS[topics.TASK])
        self.sub_reconfig = self.subscribe(topics.TYPES[topics.RECONFIG], topics.RECONFIG,
                                           self._on_reconfig, topics.QOS[topics.RECONFIG])
        self.sub_cons = [
            self.subscribe(topics.TYPES['consensus'], topics.consensus_topic(j),
                           self._on_consensus, topics.QOS['consensus'])
            for j in self.all_neighbours]

        # Start-up gate: every peer of every endpoint (the recorder included) has matched.
        if self.pub_cons is not None:
            self.require_readers(self.pub_cons, len(self.all_neighbours), 'consensus subscribers')
        self.require_readers(self.pub_est, 1, 'estimate subscribers (recorder)')
        self.require_readers(self.pub_report, 1, 'report subscribers (robot)')
        self.require(self.sub_meas.get_publisher_count, 1, 'measurement publisher (plant)')
        self.require(self.sub_task.get_publisher_count, 1, 'task publisher (robot)')
        self.require(self.sub_reconfig.get_publisher_count, 1,
                     'reconfiguration publisher (robot)')
        self.announce_alive(f'sensor_{i}')
        for j, sub in zip(self.all_neighbours, self.sub_cons, strict=True):
            self.require(sub.get_publisher_count, 1, f'consensus publisher of sensor {j}')
        self.start_gate(i)

    def _declare_timing(self) -> None:
        """The real-time and emulated-loss parameters (docs/PROTOCOL.md, "Real time")."""
        self.realtime, self.rate = self.clock_params(
            'run the consensus rounds against wall-clock deadlines (a value that misses its '
            'round is not used, and counted); false = lock-step (wait for every value)')
        self.budget = float(self.param(
            'consensus_budget', DEFAULTS['consensus_budget'],
            'real time: share of the wall step period the L rounds may take, from the start '
            'of the step (round deadlines share it out adaptively)', float_range=(0.01, 1.0)))
        self.publish_delay = float(self.param(
            'publish_delay', DEFAULTS['publish_delay'],
            'fault injection for tests (s): every consensus value goes out this much later '
            '(a slow sensor; its neighbours miss its values in real time); 0 = none',
            float_range=(0.0, 10.0)))
        self.publish_delay_from = int(self.param(
            'publish_delay_from', DEFAULTS['publish_delay_from'],
            'fault injection: publish_delay applies to the values of rounds >= this one only '
            '(0 = every value)', int_range=(0, 1000)))
        self.loss_p = float(self.param(
            'loss_probability', DEFAULTS['loss_probability'],
            'emulated message loss (lock-step): each neighbour value is dropped with this '
            'probability by the counter-based hash of dsn_core.loss; 0 = none',
            float_range=(0.0, 0.99)))
        self.loss_seed = int(self.param(
            'loss_seed', DEFAULTS['loss_seed'], 'seed of the emulated loss (-1 = the run seed)',
            int_range=(-1, 2**62)))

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
            m = TaskSwitch.decode(msg, n=self.scenario.n, sensors=self.known_sensors)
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
        # The hot path (L values per neighbour per step): the fields of a well-formed frame
        # without a message object; per-task constants from dictionaries made at start-up.
        f = self.read_consensus(msg)
        if f is None:
            try:
                c = self.decode_consensus(msg)  # raises, naming what is wrong
            except DecodeError as exc:
                self._reject(exc)
                return
            f = (c.t, c.rnd, c.sender, c.epoch, as_value(c.value), c.gen)
        t, rnd, sender, epoch, value, gen = f
        rounds = self.rounds_in.get(epoch)
        if rounds is None:
            self._reject(DecodeError('consensus', f'epoch {epoch} is not a task',
                                     code='unexpected'))
            return
        # Keep it only if the sender is my neighbour in the network of its epoch (a sensor
        # that left the network, or that is not yet in it, drops it: protocol traffic, not a
        # rejection).
        nb = self.neighbours_in.get(epoch)
        if nb is None or sender not in nb:
            return
        me = self.gen
        if gen < me:
            return  # computed before a reconfiguration: superseded (protocol traffic)
        now, cur = self.t, self.round
        if self.realtime and gen == me and (t < now or (t == now and cur is not None
                                                        and rnd < cur - 1)):
            self.late += 1  # its round has closed without it: too late, never used
            return
        try:
            if rnd >= rounds:
                raise DecodeError('consensus', f'round {rnd} >= L of task {epoch}',
                                  code='unexpected')
            if gen > me + len(self.known_sensors):
                raise DecodeError('consensus', f'configuration generation {gen} while at '
                                  f'{me}', code='future')
            if gen == me and (t < now or (t == now and cur is not None and rnd < cur - 1)):
                raise DecodeError('consensus', f'(t={t}, l={rnd}) from sensor {sender} '
                                  f'is done (at t={now}, round {cur})', code='stale')
            if t > now + self.window and self.est.active:
                raise DecodeError('consensus', f't={t} is more than {self.window} steps '
                                  f'ahead of step {now}', code='future')
            key = (gen, t, rnd)
            got = self.cons.get(key)
            if got is None:
                got = self.cons[key] = {}
            elif sender in got:
                raise DecodeError('consensus', f'(t={t}, l={rnd}) from sensor {sender} '
                                  'already received', code='duplicate')
        except DecodeError as exc:
            self._reject(exc)
            return
        got[sender] = value
        # Only the last value of the round in progress lets the step go on.
        if (cur is not None and rnd == cur - 1 and t == now and gen == me
                and len(got) >= len(self.neigh)):
            self._advance()

    def _on_reconfig(self, msg: bytes) -> None:
        try:
            rc = ReconfigMessage.decode(msg, sensors=self.known_sensors)
            if rc.eta > len(self.scenario.tasks):
                raise DecodeError('reconfig', f'eta {rc.eta} > number of tasks', code='content')
        except DecodeError as exc:
            self._reject(exc)
            return
        if self.stopped:
            return
        if rc.phase == 'stop':
            # The survivors cannot go on: the mission is over; go quiet.
            self.stopped = True
            self.est.active = False
            self.meas.clear()
            self.cons.clear()
            self.get_logger().warning(f'mission stopped by the robot at step {rc.t} (dead '
                                      f'sensors {list(rc.dead)})')
            return
        me = self.sensor_id in rc.members
        if rc.phase == 'halt':
            if me:
                self.halted = True
                self.pub_report.publish(Progress(t=self.t, sender=self.sensor_id,
                                                 epoch=self.est.eta, seq=rc.seq)
                                        .encode(self.scenario.dt))
            return
        self.halted = False
        newgen = rc.gen > self.gen
        if newgen:
            self.gen = rc.gen
            for key in [k for k in self.cons if k[0] < rc.gen]:
                del self.cons[key]
        if not me:
            self.pending = None
            if newgen and self.est.eta == rc.eta and self.est.active:
                # Declared dead while alive (or cut off): leave the network, go quiet.
                self.est.active = False
                self.round = None
                self.meas.clear()
            return
        k = rc.redo
        if self.t < k:
            self._skip_to(k)          # stuck in the previous task: start this one at k
            self.pending = rc if newgen else None
        elif newgen:
            if self.t > k or self.round is not None:
                self._roll_back(k)    # step k was begun: back to its start
            if k == rc.t or (k == self.t and self.round is None and k in self.saved):
                self._apply(rc)
                if k == rc.t and self.ready:  # t = 1: nothing to redo (else on_ready sends it)
                    self._publish_estimate(k)
            else:
                self.pending = rc     # step k not begun yet: applied after its hand-over
        self._advance()

    def _roll_back(self, k: int) -> None:
        """Back to the start of step ``k`` (begun before): its ``x_hat`` and measurements."""
        last = self.t if self.round is not None else self.t - 1
        self.est.xhat = self.saved[k][0]
        for j in range(k, last + 1):
            self.meas[j] = self.saved[j][1]
        self.t, self.round, self.value = k, None, None

    def _skip_to(self, k: int) -> None:
        """Abandon the step in progress (of a task that has ended) and wait for step ``k``."""
        self.t, self.round, self.value = k, None, None
        for buf in (self.meas, self.handovers):
            for j in [j for j in buf if j < k]:
                del buf[j]
        for key in [key for key in self.cons if key[1] < k]:
            del self.cons[key]

    def _apply(self, rc: ReconfigMessage) -> None:
        self.pending = None
        self.est.apply_reconfiguration(Reconfiguration(eta=rc.eta, t=rc.t, members=rc.members,
                                                       reporting=rc.reporting, redo=rc.redo))
        self.get_logger().info(f'configuration {rc.gen}: task {rc.eta} goes on with '
                               f'{list(rc.members)} (reporting {rc.reporting}); redoing the '
                               f'steps from {rc.redo} on')

    def _check_step(self, kind: str, t: int, buffer: Mapping[int, object]) -> None:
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
        if not self.ready or self.stopped or self.halted:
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
                if self.pending is not None and self.pending.redo == self.t:
                    self._apply(self.pending)
                del self.meas[self.t]
                self.saved[self.t] = (est.xhat, m)
                self.saved.pop(self.t - self.window, None)
                self.value = as_value(est.local_update(self.t, m.y))
                self.neigh = est.neighbours
                self.round = 1
                self.step_masks = []
                if self.loss is not None:  # this step's emulated receipts, in one call
                    net = est.net
                    self.loss_row = emulated_masks(net, self.loss.seed, self.t,
                                                   self.loss.probability
                                                   )[:, net.members.index(self.sensor_id)]
                self.step_deadline = time.monotonic() + self.budget * self.period
                self._publish_consensus(0)
                self._arm_round()
            else:
                key = (self.gen, self.t, self.round - 1)
                got = self.cons.get(key) or {}
                if (len(got) < len(self.neigh)
                        and self.expired != (self.gen, self.t, self.round)):
                    return
                self.cons.pop(key, None)
                heard = self._received(got)
                assert self.value is not None  # set by the local update of round 0
                self.value = est.consensus(self.value, [(j, got[j]) for j in heard])
                if self.round < est.rounds:
                    self._publish_consensus(self.round)
                    self.round += 1
                    self._arm_round()
                else:
                    est.finish_step(self.value)
                    self.t += 1
                    self.round = None
                    self.value = None
                    self._publish_estimate(self.t)

    def _received(self, got: Mapping[int, object]) -> list[int]:
        """The neighbours round ``self.round`` uses (ascending): those whose value is in (and,
        with emulated loss, that the loss hash lets through); records the round's mask."""
        heard = [j for j in self.neigh if j in got]
        if self.loss is not None:
            let = int(self.loss_row[(self.round or 1) - 1])
            heard = [j for k, j in enumerate(self.neigh) if j in got and (let >> k) & 1]
        if self.with_receipts:
            self.step_masks.append(sum(1 << k for k, j in enumerate(self.neigh) if j in heard))
        if self.alarm is not None:
            self.alarm.cancel()
            self.expired = None
        return heard

    def _arm_round(self) -> None:
        """Real time: the deadline of the round now waiting for its values."""
        if self.alarm is None or self.round is None:
            return
        left = self.est.rounds - self.round + 1
        self.alarm.at(realtime.round_deadline(time.monotonic(), self.step_deadline, left))

    def _on_deadline(self) -> None:
        """The round in progress is due: it closes with the values that are in."""
        if self.round is None:
            return
        self.expired = (self.gen, self.t, self.round)
        self._advance()

    def _publish_consensus(self, rnd: int) -> None:
        if self.send_cons is not None and self.neigh:
            late = self.send_late is not None and rnd >= self.publish_delay_from
            send = self.send_late if late else self.send_cons
            send(self.frame_consensus(self.t, rnd, self.sensor_id, self.est.eta,
                                                self.value, self.gen))
        if self.crash_at is not None and self.crash_at[:2] == (self.t, rnd):
            self._crash()

    def _publish_estimate(self, t: int) -> None:
        xhat = self.est.xhat
        if self.with_receipts and t > 1:
            masks, self.step_masks = tuple(self.step_masks), []
            late, self.late = self.late, 0
            frame = Estimate.framer(self.scenario.n, self.scenario.dt, len(masks))
            self.pub_est.publish(frame(t, self.sensor_id, self.est.eta, xhat, self.gen, masks,
                                       late))
        else:
            self.pub_est.publish(self.frame_estimate(t, self.sensor_id, self.est.eta, xhat,
                                                     self.gen))
        if self.est.is_reporting:
            self.pub_report.publish(self.frame_report(t, self.sensor_id, self.est.eta, xhat,
                                                      self.gen))
        if self.crash_at is not None and self.crash_at[:2] == (t - 1, self.est.rounds):
            self._crash()

    def _crash(self) -> None:
        """Fault injection (``crash_at``): die like a SIGKILLed process, right here; or hang
        in a busy loop that keeps the DDS threads, and so the liveliness, alive."""
        assert self.crash_at is not None
        if self.crash_at[2]:
            self.get_logger().warning(f'crash_at {self.crash_at}: hanging (busy loop)')
            while True:
                pass
        self.get_logger().warning(f'crash_at {self.crash_at}: SIGKILL')
        os.kill(os.getpid(), signal.SIGKILL)


def _handover(m: TaskSwitch) -> HandOver:
    return HandOver(eta=m.eta, t=m.t, xhat=m.xhat, reporting=m.reporting,
                    recipients=m.recipients, members=m.members or None)


def main(args: list[str] | None = None) -> None:
    """Entry point (``sensor_node``): ``--ros-args -p sensor_id:=3 -p scenario:=...``."""
    run(SensorNode, args)


if __name__ == '__main__':
    main()
