"""The collector: records a distributed run into the simulator's file format.

Subscribes to the ground truth, every sensor's estimate, the control, the trigger status and
the mission end (and, for message counts only, the task topic;
the report is the reporting sensor's estimate, so it is not subscribed twice), and builds
``trajectory.npz`` / ``summary.json`` with the core's own :class:`~dsn_core.simulate.Recorder`
and :func:`~dsn_core.simulate.write_run`, so the format is that of the ROS-free simulator.

The recorder is a pure sink: it is not part of the lock-step loop, its topics are KEEP_ALL, and
the run is complete once the mission end has arrived *and* every row ``t = 1..T_end`` has all
its parts (messages from different writers may arrive in any order). On shutdown (SIGINT /
SIGTERM) :meth:`close` writes what it has: the longest complete prefix of rows.

Crash faults (docs/RELIABILITY.md): the recorder keeps the robot's ``reconfig`` announcements
(``faults``, ``dead_sensors`` in the summary) and ends the run when the robot stops the mission
(``stop_reason``: the survivors cannot go on) or when the robot's or the plant's liveliness is
lost (``stop_reason``: that process died); rows are assembled by :mod:`dsn_bag.rows`.
"""

from __future__ import annotations

from pathlib import Path
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np

from dsn_bag import rows as collect
from dsn_bag.timing import RealTimeLog
from dsn_core.bounds import BOUND_MODES, DEFAULT_WINDOW, NO_RECONFIGURATION
from dsn_core.controller import UNCERTIFIED_RESTART
from dsn_core.errors import ReconfigurationError
from dsn_core.faults import survivor_network
from dsn_core.scenario import Scenario
from dsn_core.simulate import diverged_reason, non_finite, RunResult, write_run
from dsn_msgs_py import topics
from dsn_msgs_py.errors import DecodeError
from dsn_msgs_py.messages import (
    Control,
    Estimate,
    GroundTruth,
    MissionEnd,
    ReconfigMessage,
    RECORDER,
    StepTiming,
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

#: Parameter defaults (see config/recorder_node.yaml).
DEFAULTS: dict[str, Any] = {'scenario': '', 'seed': -1, 'bounds': 'tight', 'out_dir': '',
                            'wall_clock_origin': 0.0, 'bag_dir': '',
                            'stall_timeout': 10.0, 'receipts': False, 'realtime': False,
                            'rate': realtime.DEFAULT_RATE, 'window': DEFAULT_WINDOW}


#: After a stop, how long (s) the recorder waits for the rows up to the stop to complete.
STOP_GRACE = 2.0
#: How often the recorder looks at its rows to log its progress (the first complete row at
#: once, then a count every :data:`PROGRESS_LOG_EVERY` seconds).
PROGRESS_PERIOD = 0.25
PROGRESS_LOG_EVERY = 10.0
#: The DDS participant lease (s; Fast DDS's default, which config/fastdds_profile.xml keeps): a
#: recorder that does not run for longer is dropped by every writer, and what they send
#: meanwhile never reaches it.
PARTICIPANT_LEASE = 20.0
#: The line the recorder logs once row 1 is complete (tests and tools wait for it).
FIRST_ROW_LOG = 'first step recorded'


class RecorderNode(LockStepNode):
    """The collector node; see :data:`DEFAULTS` and config/recorder_node.yaml."""

    def __init__(self, *, node_name: str = 'recorder', **kwargs: object) -> None:
        super().__init__(node_name, **kwargs)
        self.t_created = time.time()
        path = str(self.param('scenario', DEFAULTS['scenario'],
                              'scenario YAML (path, or a name in scenarios/; empty = seed)',
                              validate=existing_scenario))
        seed = int(self.param('seed', DEFAULTS['seed'],
                              "seed of the run, for the summary (-1 = the scenario's seed)",
                              int_range=(-1, 2**31 - 1)))
        self.mode = str(self.param('bounds', DEFAULTS['bounds'],
                                   'bound mode of the robot, for the summary',
                                   validate=choice(BOUND_MODES)))
        self.out_dir = str(self.param('out_dir', DEFAULTS['out_dir'],
                                      'directory for summary.json / trajectory.npz '
                                      '(empty = do not write)'))
        origin = float(self.param('wall_clock_origin', DEFAULTS['wall_clock_origin'],
                                  'UNIX time (s) the run was started, for wall_seconds '
                                  '(0 = when this node was created)',
                                  float_range=(0.0, 1e12)))
        bag_dir = str(self.param('bag_dir', DEFAULTS['bag_dir'],
                                 'record every topic into a new rosbag2 MCAP bag in this '
                                 'directory (must not exist; empty = do not record)'))
        self.stall_timeout = float(self.param(
            'stall_timeout', DEFAULTS['stall_timeout'],
            'end the run when no step is decided (nor, recording, a step message taken by the '
            'bag) for this long after the start (a node that hangs without losing its '
            'liveliness); 0 = never', float_range=(0.0, 1e6)))
        self.with_receipts = bool(self.param(
            'receipts', DEFAULTS['receipts'],
            "the sensors' estimates carry receipt masks (real time, emulated loss): collect "
            'the realised pattern (receipts.npz) and its summary'))
        self.realtime, self.rate = self.clock_params(
            "real time: collect the plant's step timing (the summary's realtime entry)")
        self.window = int(self.param(
            'window', DEFAULTS['window'], "the robot's window K of the realised-pattern bound "
            '(receipts; for the summary and the bag: replay verify recomputes with it)',
            int_range=(1, 100_000)))
        self.rt_log = RealTimeLog()
        self.origin = origin if origin > 0 else self.t_created
        self._last_progress = time.monotonic()
        #: What the stall watchdog last saw: (steps decided, step messages the bag took).
        self._last_mark = (0, 0)
        #: The longest time the recorder itself did not run beyond the participant lease (s).
        self._paused = 0.0
        #: The complete rows ``1..k`` found so far, in step order (:meth:`_check_finite`).
        self._rows_through = 0
        #: The row count and the time of the last progress line (:meth:`_log_progress`).
        self._rows_logged = 0
        self._progress_logged = 0.0
        #: The step whose states were not finite, where the run was stopped (None: it was
        #: not).
        self.diverged_at: int | None = None
        sc = cached_scenario(str(scenario_path(path)))
        self.scenario = sc
        self.seed = sc.seed if seed < 0 else seed
        self.ids = sc.sensor_ids
        self.truth: dict[int, np.ndarray] = {}
        self.controls: dict[int, Control] = {}
        self.diags: dict[int, TriggerStatus] = {}
        self.estimates: collect.EstimateStore = {}
        self.end: MissionEnd | None = None
        self.collected = collect.Collected(truth=self.truth, controls=self.controls,
                                           diags=self.diags, estimates=self.estimates)
        #: Crash faults announced by the robot: ``{'t', 'sensor', 'recovery', 'redo',
        #: 'announced_wall'}`` (:meth:`dsn_bag.rows.Collected.note_reconfig`).
        self.faults: list[dict[str, Any]] = self.collected.faults
        #: Why the run ended early (mission stopped, robot or plant died), and the last row.
        self.stop_reason: str | None = None
        self.stop_t: int | None = None
        self.counts: dict[str, int] = {}
        #: The last rejection counts each node reported on ``rejections`` (by node name).
        self.node_rejections: dict[str, dict[str, int]] = {}
        self.first_step_time: float | None = None
        self.end_time: float | None = None
        self.written = False
        self.recorded = False

        def sub(topic: str, callback: Any, qos_kind: str) -> Any:
            self.counts[topic] = 0
            return self.subscribe(topics.TYPES[qos_kind], topic, callback,
                                  topics.QOS[qos_kind])

        self.subs = [
            sub(topics.GROUND_TRUTH, self._on_truth, topics.GROUND_TRUTH),
            sub(topics.CONTROL, self._on_control, topics.CONTROL),
            sub(topics.TRIGGER_STATUS, self._on_trigger, topics.TRIGGER_STATUS),
            sub(topics.MISSION_END, self._on_end, topics.MISSION_END),
            sub(topics.TASK, self._counter(topics.TASK), topics.TASK),
            sub(topics.RECONFIG, self._on_reconfig, topics.RECONFIG),
        ]
        self.sub_rejections = self.create_subscription(
            DiagnosticArray, topics.REJECTIONS, self._on_rejections,
            topics.QOS[topics.REJECTIONS])
        essential = list(self.subs[:4])
        if self.realtime:
            self.subs.append(sub(topics.TIMING, self._on_timing, topics.TIMING))
            essential.append(self.subs[-1])
        for i in self.ids:
            name = topics.estimate_topic(i)
            self.subs.append(sub(name, self._on_estimate_of(name), 'estimate'))
            essential.append(self.subs[-1])
        # A sink: it records whatever arrives, but takes part in the start-up barrier so that
        # the run starts only once its subscriptions have matched every writer.
        for topic_sub in essential:
            self.require(topic_sub.get_publisher_count, 1, f'{topic_sub.topic_name} publisher')
        for role in ('robot', 'plant'):
            self.watch_alive(role, self._on_lost)
        self.bag = None
        if bag_dir:
            # Imported here: dsn_bag (rosbags) is only needed when recording.
            from dsn_bag.recorder import BagRecorder
            self.bag = BagRecorder(self, bag_dir, sc, seed=self.seed, bounds=self.mode,
                                   realtime=self.realtime,
                                   rate=self.rate if self.realtime else None,
                                   window=self.window if self.with_receipts else None)
        self.start_gate(RECORDER)

    def on_ready(self) -> None:
        """Start the stall watchdog (a bound on every wait: no run hangs forever)."""
        self._last_progress = self._last_check = time.monotonic()
        self._progress_timer = self.create_timer(PROGRESS_PERIOD, self._log_progress)
        if self.stall_timeout > 0:
            self._stall_period = min(0.5, self.stall_timeout / 4)
            self._stall_timer = self.create_timer(self._stall_period, self._check_stall)

    def _log_progress(self) -> None:
        """Log the first complete row, then every :data:`PROGRESS_LOG_EVERY` s the count."""
        if self.recorded:
            self._progress_timer.cancel()
            return
        self._check_finite()
        rows, now = self._rows_through, time.monotonic()
        if rows and not self._rows_logged:
            self.get_logger().info(f'{FIRST_ROW_LOG} (t = 1; {rows} complete rows)')
        elif rows > self._rows_logged and now - self._progress_logged >= PROGRESS_LOG_EVERY:
            self.get_logger().info(f'progress: {rows} steps recorded')
        else:
            return
        self._rows_logged, self._progress_logged = rows, now

    def _check_finite(self) -> None:
        """Walk the complete rows in step order; while the run goes on, stop it at the first
        step whose states are not finite, with the simulator's rule and reason
        (:func:`dsn_core.simulate.non_finite`): rows up to the step before, and the nodes
        are stopped instead of computing on infinities."""
        got, sc = self.collected, self.scenario
        while True:
            t = self._rows_through + 1
            states = got.step_states(sc, t)   # None: row t is not complete either
            if states is None:
                return
            if self.stop_reason is None and self.end is None:
                x, xhat = states
                what = non_finite(x, xhat, sorted(xhat))
                if what is not None:
                    self.diverged_at = t
                    self._stop(t - 1, diverged_reason(t, what))
                    return
            if not got.row_complete(sc, t):
                return
            self._rows_through = t

    def _check_stall(self) -> None:
        if self.recorded or self.end is not None or self.stop_reason is not None:
            self._stall_timer.cancel()
            return
        # Progress: a step decided, or (recording) a message of the step protocol taken. A
        # recorder behind the run (28 processes on 2 cores, the bag taking every consensus
        # value) processes its queue in order and sees no decision for seconds while the run
        # goes on; a stalled run sends no step message at all.
        mark = (len(self.diags), 0 if self.bag is None else self.bag.step_messages)
        now = time.monotonic()
        # A check long after its period: the recorder itself did not run (stopped, or starved
        # on a loaded machine), so that time says nothing about the run and does not count.
        late = now - self._last_check - self._stall_period
        self._last_check = now
        if late > self._stall_period:
            self._last_progress += late
        if late > PARTICIPANT_LEASE:
            self._paused = max(self._paused, late)
            self.get_logger().warning(
                f'the recorder did not run for {late:.0f} s, longer than the '
                f'{PARTICIPANT_LEASE:g} s DDS participant lease: the writers dropped its '
                'readers, and what they sent meanwhile is lost to the bag and the rows')
        if mark != self._last_mark:
            self._last_mark, self._last_progress = mark, now
        elif now - self._last_progress >= self.stall_timeout:
            self._stall_timer.cancel()
            why = (f' (the recorder itself did not run for {self._paused:.0f} s before, longer '
                   f'than the {PARTICIPANT_LEASE:g} s participant lease: what was sent '
                   'meanwhile never reached it)' if self._paused else '')
            self._stop(None, f'stalled: no step decided for {self.stall_timeout:g} s after '
                             f'step {max(self.diags, default=0)}{why}')

    # -- callbacks --------------------------------------------------------------------
    def _counter(self, topic: str) -> Any:
        def cb(_msg: bytes) -> None:
            self.counts[topic] += 1
        return cb

    def _reject(self, exc: DecodeError) -> None:
        self.reject(exc)

    def _keep_first(self, kind: str, t: int, buffer: dict[int, Any]) -> bool:
        # A sink: the first message of a step is kept, a second copy is refused.
        if t in buffer:
            self._reject(DecodeError(kind, f'step {t} already received', code='duplicate'))
            return False
        return True

    def _on_rejections(self, msg: DiagnosticArray) -> None:
        for st in msg.status:
            try:
                self.node_rejections[st.name] = {kv.key: int(kv.value) for kv in st.values}
            except ValueError:
                continue

    def _on_truth(self, msg: bytes) -> None:
        self.counts[topics.GROUND_TRUTH] += 1
        try:
            g = GroundTruth.decode(msg, n=self.scenario.n)
        except DecodeError as exc:
            self._reject(exc)
            return
        self.heard('plant')
        if self._keep_first('ground_truth', g.t, self.truth):
            self.truth[g.t] = g.x
            self._check_finite()
            self._check_done()   # any part of a row can be its last (a queue taken in bursts)

    def _on_control(self, msg: bytes) -> None:
        self.counts[topics.CONTROL] += 1
        try:
            c = Control.decode(msg, p=self.scenario.p)
        except DecodeError as exc:
            self._reject(exc)
            return
        self.heard('robot')
        if not self._keep_first('control', c.t, self.controls):
            return
        self.controls[c.t] = c
        if self.first_step_time is None:
            self.first_step_time = time.time()
        self._check_done()

    def _on_trigger(self, msg: bytes) -> None:
        self.counts[topics.TRIGGER_STATUS] += 1
        try:
            d = TriggerStatus.decode(msg, n=self.scenario.n)
        except DecodeError as exc:
            self._reject(exc)
            return
        self.heard('robot')
        if not self._keep_first('trigger_status', d.t, self.diags):
            return
        self.diags[d.t] = d
        self._check_finite()
        self._check_done()

    def _on_timing(self, msg: bytes) -> None:
        self.counts[topics.TIMING] += 1
        try:
            s = StepTiming.decode(msg)
        except DecodeError as exc:
            self._reject(exc)
            return
        self.heard('plant')
        if self._keep_first('timing', s.t, self.rt_log.timing):
            self.rt_log.keep_timing(s)

    def _on_estimate_of(self, topic: str) -> Any:
        sender = int(topic.split('/')[0].split('_')[1])
        rounds = self.scenario.max_rounds if self.with_receipts else 0
        decode = Estimate.decoder(self.scenario.n, frozenset((sender,)), rounds)

        def cb(msg: bytes) -> None:
            self.counts[topic] += 1
            try:
                e = decode(msg)
            except DecodeError as exc:
                self._reject(exc)
                return
            try:
                collect.keep_estimate(self.estimates, e)
            except DecodeError as exc:
                self._reject(exc)
                return
            self.rt_log.keep_estimate(e)
            self._check_done()
        return cb

    def _on_reconfig(self, msg: bytes) -> None:
        self.counts[topics.RECONFIG] += 1
        sc = self.scenario
        try:
            rc = ReconfigMessage.decode(msg, sensors=frozenset(sc.sensors))
        except DecodeError as exc:
            self._reject(exc)
            return
        now = time.time()
        for f in self.collected.note_reconfig(rc):
            f['announced_wall'] = now
        if rc.stop and self.stop_reason is None:
            self._stop(rc.t - 1, f'step {rc.t}: '
                       f'{stop_reason(sc, rc, self.mode, self.with_receipts)}')

    def _on_lost(self, role: str) -> None:
        if self.end is not None or self.stop_reason is not None:
            return
        last = max(self.diags, default=0)
        self._stop(None, f'the {role} process died or its host became unreachable (its '
                   f'liveliness was lost after step {last})')

    def _stop(self, last_row: int | None, reason: str) -> None:
        """End the run early: rows up to ``last_row`` (None: whatever is complete now)."""
        self.stop_reason = reason
        self.stop_t = last_row if last_row is not None else self.complete_rows()
        self.end_time = time.time()
        self.get_logger().error(f'run stopped: {reason}')
        self._check_done()
        if not self.recorded:
            # Rows of a process that died may never complete: end with what is complete.
            self._stop_timer = self.create_timer(STOP_GRACE, self._force_stop)

    def _force_stop(self) -> None:
        self._stop_timer.cancel()
        if not self.recorded:
            self.stop_t = self.complete_rows()
            self.get_logger().warning(f'rows after {self.stop_t} did not complete within '
                                      f'{STOP_GRACE} s of the stop; ending with those')
            self._check_done()

    def _on_end(self, msg: bytes) -> None:
        self.counts[topics.MISSION_END] += 1
        try:
            end = MissionEnd.decode(msg)
            if self.end is not None:
                raise DecodeError('mission_end', 'already received', code='duplicate')
        except DecodeError as exc:
            self._reject(exc)
            return
        self.end = end
        self.end_time = time.time()
        self._check_done()

    # -- assembling -------------------------------------------------------------------
    def complete_rows(self) -> int:
        """Length of the longest prefix ``t = 1..k`` of complete rows."""
        return self.collected.complete_rows(self.scenario)

    def _check_done(self) -> None:
        if self.recorded:
            return
        last = self.end.t if self.end is not None else self.stop_t
        if last is None:
            return
        got = self.collected
        if all(got.row_complete(self.scenario, t) for t in range(1, last + 1)):
            self.recorded = True
            if self.bag is not None:
                # The bag's last messages may still be in flight (or, if the bag fell behind,
                # waiting for the writers' next heartbeat): after a mission end it waits for
                # what the nodes say they sent.
                ended = (self.end is not None and self.stop_reason is None
                         and self.diverged_at is None)
                self.bag.drain(self._done, before=self.diverged_at,
                               sent=self.accepted if ended else None)
            else:
                self._done()

    def accepted(self) -> dict[str, int]:
        """Distinct messages the collector took, per (relative) topic: the estimates of every
        sensor, the decisions, controls, ground truths and the mission end (what the bag's
        wait for the nodes' sent counts checks their reports against)."""
        taken = {topics.TRIGGER_STATUS: len(self.diags), topics.CONTROL: len(self.controls),
                 topics.GROUND_TRUTH: len(self.truth),
                 topics.MISSION_END: int(self.end is not None)}
        for by_step in self.estimates.values():
            for sender, by_gen in by_step.items():
                topic = topics.estimate_topic(sender)
                taken[topic] = taken.get(topic, 0) + len(by_gen)
        return taken

    def _done(self) -> None:
        if self.bag is not None:
            self.bag.close(finished=True, diverged_at=self.diverged_at)
        if self.out_dir:
            self.write(Path(self.out_dir))
        self.finish()

    def result(self) -> RunResult:
        """The run so far (complete rows only) as a :class:`~dsn_core.simulate.RunResult`."""
        sc = self.scenario
        got = self.collected
        rows = got.complete_rows(sc)
        if self.diverged_at is not None:    # the nodes computed on until they were stopped
            rows = min(rows, self.diverged_at - 1)
        rec, switches, lost = got.assemble(sc, rows)
        complete = bool(self.recorded and self.end is not None and self.end.mission_complete
                        and self.stop_reason is None)
        now = time.time()
        first = self.first_step_time or now
        last = self.end_time or now
        extra = {
            'transport': 'ros2',
            'run_finished': self.recorded,
            'wall_seconds': now - self.origin,
            'mission_wall_seconds': last - first,
            'steps_per_second': rows / (last - first) if rows and last > first else None,
            'message_counts': dict(sorted(self.counts.items())),
            'messages_total': int(sum(self.counts.values())),
            'rejected_messages': self.rejected,
            'rejections': {**self.node_rejections,
                           self.get_fully_qualified_name(): self.rejections.as_dict()},
        }
        if self.suspicions:  # robot / plant liveliness losses that cleared (not deaths)
            extra['liveliness_suspicions'] = list(self.suspicions)
        if self.faults or self.stop_reason is not None:
            extra['liveliness_lost'] = dict(self.lost)  # robot / plant: wall time
            extra['faults'] = list(self.faults)
            extra['estimates_lost'] = lost
            extra['dead_sensors'] = sorted(f['sensor'] for f in self.faults)
            extra['stop_reason'] = self.stop_reason
        if self.diverged_at is not None:
            extra['diverged'] = True
        receipts = None
        if self.with_receipts:
            receipts = self.rt_log.pattern(sc, got.diags, got.dead_in)
            extra['receipt_pattern'] = 'recorded (real time)' if self.realtime else \
                'emulated loss (sensors)'
            extra['uncertified_steps'] = int(np.sum(~np.isfinite(rec.arrays()['h_c'])))
            extra['window'] = self.window
        if self.realtime:
            extra['realtime'] = self.rt_log.summary(sc, got.diags, rate=self.rate,
                                                    dead=got.dead_in)
        if self.bag is not None:
            extra['bag'] = str(self.bag.path)
            extra['bag_message_counts'] = dict(sorted(self.bag.counts.items()))
            extra['bag_messages_total'] = int(sum(self.bag.counts.values()))
        return RunResult(scenario=sc, seed=self.seed, bounds=self.mode, arrays=rec.arrays(),
                         switch_times=switches, mission_complete=complete, extra=extra,
                         receipts=receipts)

    def write(self, out: Path) -> dict[str, Any]:
        """Write ``summary.json`` and ``trajectory.npz``; return the summary."""
        res = self.result()
        if res.steps:
            summary = res.summary()
        else:  # stopped before the first step: the same keys, nothing measured
            summary = RunResult(scenario=res.scenario, seed=res.seed, bounds=res.bounds,
                                arrays=_one_row(res.arrays), switch_times=[],
                                mission_complete=False, extra=res.extra).summary()
            summary.update(steps=0, max_estimation_error=None, max_tracking_error=None,
                           bound_violations=0,
                           bound_violations_by_kind={'estimation': 0, 'tracking': 0})
        write_run(out, summary, res.arrays)
        if res.receipts is not None:
            res.write_receipts(out)
        self.written = True
        return summary

    def close(self) -> None:
        """On shutdown: finalize the bag, write what we have, if not written yet."""
        if self.bag is not None:
            self.bag.close(finished=self.recorded, diverged_at=self.diverged_at)
        if self.out_dir and not self.written:
            self.write(Path(self.out_dir))


def stop_reason(sc: Scenario, rc: ReconfigMessage, mode: str, with_receipts: bool) -> str:
    """Why the robot stopped the mission (its ``stop`` announcement ``rc``), recomputed with
    the core's own function from the facts the message carries (task, dead sensors): the
    survivors' network cannot be built, or it can and the bounds could not follow it (the
    ``paper`` mode has no reconfiguration; under loss the restarted chain lacks masks; a
    lossless chain refused for the decisions a redo goes back over, which only the robot's log
    details)."""
    try:
        survivor_network(sc, sc.task(rc.eta).network, rc.dead)
    except ReconfigurationError as exc:
        return str(exc)
    if mode == 'paper':
        return NO_RECONFIGURATION
    if with_receipts:
        return UNCERTIFIED_RESTART
    return (f'the survivors of task {rc.eta} could go on, but the bounds of their redo cannot '
            'be certified (robot.log gives the step)')


def _one_row(arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """A placeholder row so that ``RunResult.summary()`` can run on an empty run."""
    return {k: (v if k == 'sensor_ids' else np.zeros((1, *v.shape[1:]), dtype=v.dtype))
            for k, v in arrays.items()}


def main(args: list[str] | None = None) -> None:
    """Entry point (``recorder_node``): ``--ros-args -p out_dir:=out/launch ...``.

    Exits 0 when the mission completed, 3 when the run ended incomplete (at the horizon), 4
    when it was stopped before the mission end (a signal), 5 when the mission was stopped
    (``stop_reason`` in the summary: survivors that cannot go on, the robot or plant died).
    """
    holder: dict[str, RecorderNode] = {}

    def make() -> RecorderNode:
        holder['node'] = RecorderNode()
        return holder['node']

    run(make, args)
    node = holder.get('node')
    if node is not None and node.stop_reason is not None:
        raise SystemExit(5)
    if node is None or not node.recorded:
        raise SystemExit(4)
    if node.end is None or not node.end.mission_complete:
        raise SystemExit(3)


if __name__ == '__main__':
    main()
