"""The robot: Algorithm 1 (event-triggered task switching) over ROS 2 topics (SPEC section 3).

Per step ``t`` (lock-step; see docs/PROTOCOL.md) the node waits for the reporting sensor's
``x_hat_s(t)`` (and, in the simulation-only ``oracle`` bound mode, the plant's ``x(t)``), runs
:meth:`~dsn_core.controller.TaskSwitchController.step`, and publishes, in this order: the task
message ``M`` (only at a switch, to ``V_eta | V_eta+1``), the control ``u(t)`` with the task
epoch ``eta_next`` and the mission-complete flag, and the per-step diagnostics.

Crash faults (issue 6, docs/RELIABILITY.md): the robot watches every sensor's liveliness. When a
sensor is lost while the robot waits for ``x_hat_s(t)``, it runs a *recovery* on
``reconfiguration``: ``halt`` stops the live members of the network in force where they are and
each answers (on the report topic) with the first step it has not completed; with every answer
in, the robot calls :meth:`~dsn_core.controller.TaskSwitchController.reconfigure` with the redo
step ``k = max(min(earliest answer, t - 1), t_start)`` and announces the outcome (``go``): the
survivors of the network in force (a new configuration generation ``gen``; they redo the steps
from ``k`` on), news only (a sensor of a later network; a member stuck in the previous task
skips to its start), or the end of the mission (``stop``: the survivors cannot go on). A
second death before ``go`` starts the recovery again. Reports are taken only from the
reporting sensor of the configuration in force; no step is decided during a recovery.

Receipts (real time or emulated loss; parameter ``receipts``): consensus rounds may miss
values, so the tight bound must follow the realised pattern (SPEC 5.6). Every member's
estimate ``x_hat_i(t + 1)`` carries the masks of its rounds of step ``t``; the robot subscribes
to every estimate topic and hands a step's masks to the controller once every member's are in
(:meth:`~dsn_core.controller.TaskSwitchController.receive_masks`). Step ``t`` is decided once
the masks of step ``t - 1`` are in; in real time it waits for them at most ``mask_wait`` of the
wall step period after the report, and then decides without them: no certificate for that step
(it cannot count as inside the target). ``TriggerStatus.masks_through`` records how far the
masks were known at each decision, so a replay reproduces every bound.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from statistics import median
import time
from typing import Any

import numpy as np

from dsn_core.bounds import BOUND_MODES, DEFAULT_WINDOW
from dsn_core.controller import Decision, TaskSwitchController
from dsn_core.errors import DsnCoreError, ReconfigurationError
from dsn_msgs_py import topics, views
from dsn_msgs_py.errors import DecodeError
from dsn_msgs_py.messages import (
    Control,
    Estimate,
    GroundTruth,
    kind_of,
    PLANT,
    Progress,
    ReconfigMessage,
    RECORDER,
    ROBOT,
    TaskSwitch,
    TriggerStatus,
)
from dsn_runtime import realtime
from dsn_runtime.runtime import (
    cached_scenario,
    choice,
    existing_scenario,
    LockStepNode,
    run,
    scenario_path,
)

#: The round timeout grows with the steps: at least this many times the typical step (the
#: median of the last :data:`RECENT_STEPS` decided without a recovery in them), and
#: :data:`SEND_BUDGET` seconds per consensus value the network in force sends in a step
#: (:func:`round_timeouts`). A median, not the longest: one stall of a loaded machine must not
#: slow the detection of a hang for the rest of the run.
PROBE_STEPS = 4.0
RECENT_STEPS = 16
#: Seconds of a step per consensus value sent, before the first step is timed: ~0.6 ms a value
#: was measured as processes at 26 per core (the 50-ring, 9 s a step), so ~3x that margin.
SEND_BUDGET = 0.002


def round_timeouts(probe_after: float, answer_timeout: float, typical_step: float,
                   sends: int) -> tuple[float, float]:
    """The round timeout and the answer timeout in force: ``probe_after`` and
    ``answer_timeout`` (the parameters) for a network whose steps are short; for one whose
    steps take seconds (a large network as processes) the round timeout is at least
    :data:`PROBE_STEPS` times the typical step and :data:`SEND_BUDGET` per consensus value
    of a step (``sends``), and the answer timeout grows by the same factor (a member answers a
    halt after what it has queued, about a step's messages). ``probe_after = 0``: never."""
    if probe_after <= 0:
        return 0.0, answer_timeout
    probe = max(probe_after, PROBE_STEPS * typical_step, SEND_BUDGET * sends)
    return probe, answer_timeout * (probe / probe_after)


#: Parameter defaults (see config/robot_node.yaml).
DEFAULTS: dict[str, Any] = {'scenario': '', 'bounds': 'tight', 'probe_after': 2.0,
                            'answer_timeout': 1.0, 'receipts': False, 'realtime': False,
                            'rate': realtime.DEFAULT_RATE, 'mask_wait': realtime.DEFAULT_BUDGET,
                            'window': DEFAULT_WINDOW}


class RobotNode(LockStepNode):
    """The robot controller node; parameters ``scenario``, ``bounds``."""

    def __init__(self, *, node_name: str = 'robot', **kwargs: object) -> None:
        super().__init__(node_name, **kwargs)
        path = str(self.param('scenario', DEFAULTS['scenario'],
                              'scenario YAML (path, or a name in scenarios/; empty = seed)',
                              validate=existing_scenario))
        self.mode = str(self.param(
            'bounds', DEFAULTS['bounds'],
            'bound mode of the trigger: tight | paper | oracle (oracle: simulation only)',
            validate=choice(BOUND_MODES)))
        self.probe_after = float(self.param(
            'probe_after', DEFAULTS['probe_after'],
            'round timeout (s): no step decided for this long -> halt the network in force and '
            'ask its members (the back-up of liveliness for a death it misses); 0 = never',
            float_range=(0.0, 1e6)))
        self.answer_timeout = float(self.param(
            'answer_timeout', DEFAULTS['answer_timeout'],
            'a member that has not answered a halt within this long (s) is taken for dead',
            float_range=(0.05, 1e6)))
        self._declare_receipts()
        sc = cached_scenario(str(scenario_path(path)))
        self.scenario = sc
        self.controller = TaskSwitchController(sc, bounds=self.mode, lossy=self.receipts,
                                               window=self.window)
        self.period = realtime.wall_period(sc.dt, self.rate)
        #: Receipt masks by step and sender; the first step whose masks are not handed over.
        self.masks: dict[int, dict[int, tuple[int, ...]]] = {}
        self.mask_next = 1
        #: Real time: the step whose masks the robot has stopped waiting for.
        self.mask_expired = 0
        self.mask_alarm = (realtime.OneShot(self, self._on_mask_deadline)
                           if self.receipts and self.realtime else None)
        ids = list(sc.sensor_ids)
        # Any sensor can become the reporting one after a crash fault.
        self.reporters = ids
        self.decode_report = Estimate.report_decoder(sc.n, frozenset(ids))
        self.t = 1
        #: Configuration generation: reconfigurations that changed the network in force, and
        #: the redo step of the last one (its survivors report the steps from there again).
        self.gen = 0
        self.redo_from = 0
        #: Why the mission was stopped (survivors that cannot go on), None while it runs.
        self.stop_reason: str | None = None
        self.reports: dict[int, Estimate] = {}
        #: Crash recoveries so far, the one in progress (the members asked, their answers)
        #: and the sensors found dead that it has not applied yet.
        self.seq = 0
        self.asked: tuple[int, ...] | None = None
        self.answers: dict[int, int] = {}
        self.found_dead: set[int] = set()
        self.asked_at = 0.0
        #: The answer timeout has passed once (taken for dead on the next watchdog tick).
        self.answer_overdue = False
        self.last_decision = time.monotonic()
        #: The last steps decided without a recovery in them (seconds), and whether the
        #: step being waited for has had none so far (round_timeouts).
        self.recent_steps: deque[float] = deque(maxlen=RECENT_STEPS)
        self.step_clean = True
        self.logged_probe = self.probe_after
        self.truth: dict[int, GroundTruth] = {}

        self.pub_task = self.publisher(topics.TYPES[topics.TASK], topics.TASK,
                                       topics.QOS[topics.TASK])
        self.pub_control = self.publisher(topics.TYPES[topics.CONTROL], topics.CONTROL,
                                          topics.QOS[topics.CONTROL])
        self.pub_trigger = self.publisher(topics.TYPES[topics.TRIGGER_STATUS],
                                          topics.TRIGGER_STATUS,
                                          topics.QOS[topics.TRIGGER_STATUS])
        self.pub_reconfig = self.publisher(topics.TYPES[topics.RECONFIG], topics.RECONFIG,
                                           topics.QOS[topics.RECONFIG])
        self.sub_report = self.subscribe(topics.TYPES[topics.REPORT], topics.REPORT,
                                         self._on_report, topics.QOS[topics.REPORT])
        self.sub_est = []
        if self.receipts:
            rounds = sc.max_rounds
            self.decode_estimate = {i: Estimate.decoder(sc.n, frozenset((i,)), rounds)
                                    for i in ids}
            self.sub_est = [self.subscribe(topics.TYPES['estimate'], topics.estimate_topic(i),
                                           self._on_estimate_of(i), topics.QOS['estimate'])
                            for i in ids]
        # Standard views of the estimate (dsn_msgs_py.views; not protocol, nobody in the loop
        # reads them): odometry every step, markers and path throttled by simulated steps.
        self.proj = {k.index: views.Projection.of(k.D, sc.A, sc.dt) for k in sc.tasks}
        self.markers = views.MarkerView(views.targets_of(sc.tasks))
        self.path = views.PathView()
        self.view_every = views.view_every(sc.dt)
        self.pub_odom, self.pub_markers, self.pub_path = (
            self.publisher(topics.TYPES[name], name, topics.QOS[name])
            for name in (topics.ODOM_ESTIMATE, topics.MARKERS, topics.PATH))
        # Always subscribed (so the plant can count on it); used by the oracle mode only.
        self.sub_truth = self.subscribe(topics.TYPES[topics.GROUND_TRUTH], topics.GROUND_TRUTH,
                                        self._on_truth, topics.QOS[topics.GROUND_TRUTH])
        # Every sensor process subscribes to the task topic, and the recorder counts it.
        self.require_readers(self.pub_task, len(ids) + 1, 'task subscribers (sensors, recorder)')
        self.require_readers(self.pub_control, 2, 'control subscribers (plant, recorder)')
        self.require_readers(self.pub_trigger, 1, 'trigger status subscribers (recorder)')
        for pub in (self.pub_odom, self.pub_markers, self.pub_path):
            self.require_readers(pub, 0, f'{pub.topic_name} readers')  # the bag's, if recorded
        self.require(self.sub_report.get_publisher_count, len(self.reporters),
                     'report publishers (reporting sensors)')
        self.require(self.sub_truth.get_publisher_count, 1, 'ground-truth publisher (plant)')
        for i, sub in zip(ids, self.sub_est, strict=False):
            self.require(sub.get_publisher_count, 1, f'estimate publisher (sensor {i})')
        self.require_readers(self.pub_reconfig, len(ids) + 1,
                             'reconfiguration subscribers (sensors, recorder)')
        self.announce_alive('robot')
        #: Each sensor's role name (liveliness; a message from it is a sign of life).
        self.role = {i: f'sensor_{i}' for i in ids}
        for i in ids:
            self.watch_alive(self.role[i], self._on_sensor_lost)
        # The start-up barrier: every sensor process, the plant and the recorder.
        self.start_gate(ROBOT, coordinate=[*ids, PLANT, RECORDER])

    def _declare_receipts(self) -> None:
        """The receipt parameters (real time, emulated loss)."""
        self.receipts = bool(self.param(
            'receipts', DEFAULTS['receipts'],
            "the sensors' consensus may miss values (real time or emulated loss): their "
            'estimates carry receipt masks and the tight bound follows the realised pattern'))
        self.realtime, self.rate = self.clock_params(
            "real time: wait for a step's masks at most mask_wait (else decide it without a "
            'certificate); false = wait for them')
        self.mask_wait = float(self.param(
            'mask_wait', DEFAULTS['mask_wait'],
            'real time: how long after the report the robot waits for the masks of the '
            'previous step, as a share of the wall step period', float_range=(0.0, 10.0)))
        self.window = int(self.param(
            'window', DEFAULTS['window'], 'K of the realised-pattern bound (steps, SPEC 5.6)',
            int_range=(1, 100_000)))

    def _on_estimate_of(self, sensor: int) -> Any:
        decode = self.decode_estimate[sensor]

        def on_estimate(msg: bytes) -> None:
            try:
                e = decode(msg)
            except DecodeError as exc:
                self._reject(exc)
                return
            self.heard(self.role[sensor])
            if e.t < 2 or e.gen != self.gen or e.t - 1 < self.mask_next:
                return  # x_hat(1), another configuration, or a step already handed over
            if e.t - 1 > self.t:
                # The sensors' step t needs measurement(t), which needs the control of t: no
                # member can be ahead of the robot's next decision (buffers stay bounded).
                self._reject(DecodeError('estimate', f'receipts of step {e.t - 1} while the '
                                         f'robot decides step {self.t}', code='future'))
                return
            self.masks.setdefault(e.t - 1, {})[e.sender] = e.receipts
            if self._deliver_masks():
                self._advance()
        return on_estimate

    def _deliver_masks(self) -> bool:
        """Hand every step whose members' masks are all in to the controller, in order;
        return whether any was handed over."""
        ctl = self.controller
        moved = False
        while True:
            k = max(self.mask_next, ctl.t_start)
            got = self.masks.get(k, {})
            net = ctl.network
            if any(i not in got for i in net.members):
                self.mask_next = k
                for old in [j for j in self.masks if j < k]:
                    del self.masks[old]
                return moved
            try:
                arr = np.array([got[i] for i in net.members], dtype=np.uint64).T
                ctl.receive_masks(k, arr.reshape(net.L, net.size))
            except (ValueError, DsnCoreError) as exc:
                self._reject(DecodeError('estimate', f'receipts of step {k}: {exc}',
                                         code='content'))
                return moved
            del self.masks[k]
            self.mask_next = k + 1
            moved = True

    def _masks_due(self, t: int) -> bool:
        """Whether step ``t`` still waits for the masks of step ``t - 1``."""
        if not self.receipts or t - 1 < max(self.controller.t_start, 1):
            return False
        return self.mask_next <= t - 1 and self.mask_expired != t

    def _on_mask_deadline(self) -> None:
        self.mask_expired = self.t
        self._advance()

    def _on_report(self, msg: bytes) -> None:
        try:
            e = self.decode_report(msg)
        except DecodeError as exc:
            # The topic's other kind: a halted sensor's answer.
            if kind_of(msg) == 'progress':
                self._on_progress(msg)
            else:
                self._reject(exc)
            return
        self.heard(self.role[e.sender])
        try:
            if e.gen < self.gen:
                return  # computed before the last reconfiguration: superseded, not an error
            if self.gen and e.gen == self.gen and self.redo_from <= e.t < self.t:
                return  # the survivors' redo of a step decided before the fault: not needed
            want = self.controller.network.reporting
            # Lock-step: report(t + 1) cannot exist before control(t) is out, so the only
            # report this step can use is the one of step t, from the task's reporting sensor.
            self._check_step('report', e.t, self.reports, ahead=0)
            if e.gen != self.gen:
                raise DecodeError('report', f'configuration generation {e.gen}, but '
                                  f'{self.gen} is in force', code='future')
            if e.sender != want or e.epoch != self.controller.eta:
                raise DecodeError('report', f'(t={e.t}, sender={e.sender}, epoch={e.epoch}) '
                                  f'but step {self.t} expects sensor {want} in task '
                                  f'{self.controller.eta}', code='unexpected')
        except DecodeError as exc:
            self._reject(exc)
            return
        self.reports[e.t] = e
        self._advance()

    def _on_truth(self, msg: bytes) -> None:
        if self.mode != 'oracle':
            return
        try:
            g = GroundTruth.decode(msg, n=self.scenario.n)
            # x(t + 1) may arrive while step t waits for its report: one step ahead at most.
            self._check_step('ground_truth', g.t, self.truth, ahead=1)
        except DecodeError as exc:
            self._reject(exc)
            return
        self.truth[g.t] = g
        self._advance()

    def _check_step(self, kind: str, t: int, buffer: Mapping[int, object], *,
                    ahead: int) -> None:
        """Raise unless step ``t`` is between the current step and ``ahead`` steps later and
        not buffered yet."""
        if t < self.t or self.controller.done or self.stop_reason is not None:
            raise DecodeError(kind, f'step {t} is done (at step {self.t})', code='stale')
        if t in buffer:
            raise DecodeError(kind, f'step {t} already received', code='duplicate')
        if t > self.t + ahead:
            raise DecodeError(kind, f'step {t} while at step {self.t}', code='future')

    def _reject(self, exc: DecodeError) -> None:
        self.reject(exc)

    def on_ready(self) -> None:
        """Nothing to send first: step 1 starts with the reporting sensor's report."""
        self.last_decision = time.monotonic()
        if self.probe_after > 0:
            self._watchdog_timer = self.create_timer(
                min(0.25, self.probe_after / 4, self.answer_timeout / 2), self._watchdog)
        self._advance()

    def _watchdog(self) -> None:
        """Round timeouts: members that do not answer a halt are dead; a step that is not
        decided for ``probe_after`` seconds starts a halt without a known death (a sensor
        killed before its liveliness ever reached the robot, a hang that keeps it alive)."""
        if self.controller.done or self.stop_reason is not None:
            self._watchdog_timer.cancel()
            return
        now = time.monotonic()
        probe_after, answer_timeout = self.timeouts()
        if self.asked is not None:
            if now - self.asked_at >= answer_timeout:
                if not self.answer_overdue:
                    # A second look on the next tick, after the answers queued meanwhile
                    # (a robot starved by a loaded machine sees its own timer first).
                    self.answer_overdue = True
                    return
                silent = sorted(set(self.asked) - set(self.answers))
                self.get_logger().warning(f'no answer from {silent} within '
                                          f'{answer_timeout:g} s: taken for dead')
                self._lost(silent)
        elif now - self.last_decision >= probe_after:
            self.get_logger().warning(f'no step decided for {probe_after:g} s (waiting '
                                      f'for x_hat({self.t})): asking the network')
            self._lost([])

    def timeouts(self) -> tuple[float, float]:
        """:func:`round_timeouts` for the network in force and the steps seen so far; logs
        the round timeout each time it has doubled."""
        net = self.controller.network
        sends = sum(net.L for i in net.members if net.neighbours(i))
        typical = self.typical_step()
        probe, answer = round_timeouts(self.probe_after, self.answer_timeout, typical, sends)
        if probe >= 2 * self.logged_probe:
            self.logged_probe = probe
            self.get_logger().info(
                f'round timeout {probe:.3g} s, answer timeout {answer:.3g} s (typical step '
                f'{typical:.3g} s, {sends} consensus values a step)')
        return probe, answer

    def typical_step(self) -> float:
        """The median of the recent steps decided without a recovery (0 before the first)."""
        return float(median(self.recent_steps)) if self.recent_steps else 0.0

    def _on_sensor_lost(self, role: str) -> None:
        """Sensor ``role`` died while the robot waits for ``x_hat_s(self.t)``: halt and ask."""
        if self.controller.done or self.stop_reason is not None:
            return
        sensor = int(role.split('_')[1])
        if sensor in self.controller.dead or sensor in self.found_dead:
            return
        self._lost([sensor])

    def _lost(self, sensors: list[int]) -> None:
        """(Re)start a recovery with ``sensors`` found dead (none: a probe)."""
        self.found_dead.update(sensors)
        ctl = self.controller
        dead = ctl.dead | self.found_dead
        asked = tuple(i for i in ctl.network.members if i not in dead)
        if not asked:  # nobody left to ask: the core says why the mission stops
            self.asked, self.answers = None, {}
            self._decide()
            return
        self.seq += 1
        self.step_clean = False
        self.asked, self.answers = asked, {}
        self.asked_at = time.monotonic()
        self.answer_overdue = False
        why = f'sensors {sensors} lost' if sensors else 'round timeout'
        self.get_logger().warning(f'{why} while waiting for x_hat({self.t}): halting '
                                  f'{list(asked)} (recovery {self.seq})')
        self.pub_reconfig.publish(ReconfigMessage(
            t=self.t, eta=ctl.eta, gen=self.gen, phase='halt', seq=self.seq, reporting=0,
            members=asked, dead=tuple(sorted(dead))).encode())

    def _on_progress(self, msg: bytes) -> None:
        try:
            p = Progress.decode(msg, senders=self.reporters)
            self.heard(self.role[p.sender])
            if self.asked is None or p.seq != self.seq:
                return  # an answer to a recovery that was started again: superseded
            if p.sender not in self.asked or p.sender in self.answers:
                raise DecodeError('progress', f'sensor {p.sender} was not asked or has '
                                  f'answered (recovery {p.seq})', code='unexpected')
            if not 1 <= p.t <= self.t:
                raise DecodeError('progress', f'step {p.t} while the robot waits for '
                                  f'x_hat({self.t})', code='content')
        except DecodeError as exc:
            self._reject(exc)
            return
        self.answers[p.sender] = p.t
        if len(self.answers) == len(self.asked):
            self._decide()

    def _decide(self) -> None:
        """Every member asked has answered (or nobody was left): reconfigure, or stop."""
        ctl = self.controller
        t = self.t
        progress = tuple(sorted(self.answers.items()))
        first = min(self.answers.values(), default=max(t - 1, 1))
        redo = max(min(first, max(t - 1, 1)), ctl.t_start)
        dead = sorted(self.found_dead)
        self.asked, self.answers = None, {}
        self.found_dead.clear()
        self.last_decision = time.monotonic()  # a probe that finds nothing waits again
        try:
            rc = ctl.reconfigure(t, dead, redo=redo)
        except ReconfigurationError as exc:
            self._stop(t, ctl.eta, exc, progress)
            return
        if rc is not None:
            self.gen += 1
            self.reports.clear()  # a report still buffered was computed before the fault
            # The bound chain restarts at the redo step: the masks it needs are the redo's,
            # over the survivors (those buffered are of the old configuration).
            self.masks.clear()
            self.mask_next = self.redo_from = redo
            self.get_logger().warning(
                f'sensors {dead} dead while waiting for x_hat({t}): task {rc.eta} goes on '
                f'with {list(rc.members)} (reporting {rc.reporting}), who redo the steps from '
                f'{redo} on (configuration {self.gen}; progress {dict(progress)})')
        elif dead:
            self.get_logger().warning(f'sensors {dead} lost at step {t}: not in the network '
                                      f'in force; left out at its switch')
        else:
            self.get_logger().warning(f'every member answered at step {t} (progress '
                                      f'{dict(progress)}): going on unchanged')
        net = ctl.network
        self.pub_reconfig.publish(ReconfigMessage(
            t=t, eta=ctl.eta, gen=self.gen, phase='go', seq=self.seq, reporting=net.reporting,
            members=net.members, dead=tuple(sorted(ctl.dead)), redo=redo,
            progress=progress).encode())
        self._advance()

    def _stop(self, t: int, eta: int, exc: ReconfigurationError,
              progress: tuple[tuple[int, int], ...] = ()) -> None:
        """The survivors of task ``eta``'s network cannot go on at step ``t``: announce the
        end of the mission (the recorder ends the run with the reason)."""
        self.stop_reason = f'step {t}: {exc}'
        self.get_logger().error(f'mission stopped: {self.stop_reason}')
        self.reports.clear()
        if not progress:
            self.seq += 1  # a stop at a switch is a recovery of its own
        self.pub_reconfig.publish(ReconfigMessage(
            t=t, eta=eta, gen=self.gen, phase='stop', seq=self.seq, reporting=0, members=(),
            dead=tuple(sorted(self.controller.dead | self.found_dead)),
            progress=progress).encode())

    def _advance(self) -> None:
        if (not self.ready or self.controller.done or self.stop_reason is not None
                or self.asked is not None):
            return
        t = self.t
        rep = self.reports.get(t)
        if rep is None:
            return
        x_true = None
        if self.mode == 'oracle':
            g = self.truth.get(t)
            if g is None:
                return
            x_true = g.x
            del self.truth[t]
        if self._masks_due(t):
            if self.mask_alarm is not None and self.mask_alarm.due is None:
                self.mask_alarm.at(time.monotonic() + self.mask_wait * self.period)
            return
        if self.mask_alarm is not None:
            self.mask_alarm.cancel()
        masks_through = self.mask_next - 1 if self.receipts else 0
        del self.reports[t]
        try:
            # Real time: the control goes out before the bounds are computed when they cannot
            # change the decision (TaskSwitchController.step defer); same numbers.
            dec = self.controller.step(t, rep.xhat, x_true=x_true, defer=self.realtime)
        except ReconfigurationError as exc:  # the next task's survivors cannot start it
            self._stop(t, self.controller.eta + 1, exc)
            return
        if dec.handover is not None:
            h = dec.handover
            self.pub_task.publish(TaskSwitch(t=h.t, eta=h.eta, reporting=h.reporting,
                                             recipients=h.recipients, xhat=h.xhat,
                                             members=h.members or ()).encode())
        dt = self.scenario.dt
        self.pub_control.publish(Control(t=t, eta_next=dec.eta_next, u=dec.u,
                                         mission_complete=dec.mission_complete).encode(dt))
        dec = self.controller.complete(dec)
        b = dec.bounds
        self.pub_trigger.publish(TriggerStatus(
            t=t, eta=dec.eta, eta_next=dec.eta_next, m=dec.m, f=dec.f,
            radius=self.scenario.task(dec.eta).radius, h_e=b.h_e, h_c=b.h_c,
            g_e=dec.g_e, g_c=dec.g_c, hbar_e=b.hbar_e, hbar_c=b.hbar_c, dwell=dec.dwell_count,
            hit=dec.hit, mission_complete=dec.mission_complete, r=dec.r_eval, gen=self.gen,
            members=_changed(dec.members, self.scenario.task(dec.eta).network.members),
            masks_through=masks_through).encode(dt))
        self._publish_views(dec, rep.xhat)
        self.t += 1
        now = time.monotonic()
        if self.step_clean:
            self.recent_steps.append(now - self.last_decision)
        self.step_clean = True
        self.last_decision = now
        if dec.mission_complete:
            self.get_logger().info(f'mission complete at step {t}')

    def _publish_views(self, dec: Decision, xhat: Any) -> None:
        """The standard views of step ``dec.t`` (:mod:`dsn_msgs_py.views`): the estimate's
        odometry with its certified bound ``h_e``; when due, the markers (the task and network
        in force after the step) and the path."""
        t, dt = dec.t, self.scenario.dt
        proj = self.proj[dec.eta]
        h_e = dec.bounds.h_e
        self.pub_odom.publish(views.odometry_frame(t, dt, xhat, proj, h_e=h_e))
        if not views.view_due(t, self.view_every, switch=dec.eta_next != dec.eta,
                              last=dec.mission_complete):
            return
        pos = proj.position(xhat)
        net = self.controller.network
        label = views.network_label(dec.eta_next, net.members, net.reporting, net.name)
        self.pub_markers.publish(self.markers.update(t, dt, eta=dec.eta_next, position=pos,
                                                     h_e=h_e, label=label))
        self.path.append(t, dt, pos)
        self.pub_path.publish(self.path.frame(t, dt))


def _changed(members: tuple[int, ...], task_members: tuple[int, ...]) -> tuple[int, ...]:
    """``members`` if they differ from the task's own network, else ``()`` (the wire's
    "unchanged")."""
    return () if not members or tuple(members) == tuple(task_members) else tuple(members)


def main(args: list[str] | None = None) -> None:
    """Entry point (``robot_node``): ``--ros-args -p scenario:=... -p bounds:=tight``."""
    run(RobotNode, args)


if __name__ == '__main__':
    main()
