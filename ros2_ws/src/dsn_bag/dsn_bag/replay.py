"""Replay commands on a recorded bag, without the live system: ``info``, ``analyze``, ``verify``.

* :func:`info`: topics, types, message counts, the sim-time span, scenario and seed.
* :func:`analyze`: ``summary.json`` and ``trajectory.npz`` from the bag alone, assembled with
  :class:`dsn_core.simulate.Recorder` exactly as the live collector does, so the arrays are the
  live run's, bit for bit.
* :func:`verify`: feeds the recorded measurements through the core
  (:class:`~dsn_core.estimator.SensorEstimator`,
  :class:`~dsn_core.controller.TaskSwitchController`,
  the consensus rounds in the order of the lock-step protocol) and checks that every recorded
  report, control, trigger status, task message, consensus value, estimate and switching time is
  reproduced bit for bit; raises :class:`~dsn_bag.errors.VerifyError` naming the first
  differing message (in step order).
"""

from __future__ import annotations

from collections.abc import Sequence
from contextlib import ExitStack
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from dsn_bag import layout
from dsn_bag import rows as collect
from dsn_bag.errors import VerifyError
from dsn_bag.reader import RunBag
from dsn_bag.timing import RealTimeLog
from dsn_core import blas, rng
from dsn_core.controller import TaskSwitchController
from dsn_core.errors import DsnCoreError
from dsn_core.estimator import network_round, SensorEstimator
from dsn_core.loss import round_slots
from dsn_core.scenario import Scenario
from dsn_core.simulate import diverged_reason, non_finite, RunResult, write_run
from dsn_msgs_py import messages as m
from dsn_msgs_py import topics
from dsn_msgs_py.errors import DecodeError

#: Keys of the live summary that depend on the wall clock or the live processes, not on the
#: recorded messages: ``analyze`` does not reproduce them.
LIVE_ONLY_KEYS = ('wall_seconds', 'mission_wall_seconds', 'steps_per_second', 'bag',
                  'bag_message_counts', 'bag_messages_total', 'message_counts_sent',
                  'messages_sent_total', 'bag_lost', 'bag_unrecorded_status',
                  # robot / plant liveliness losses that cleared (timing, not the run)
                  'liveliness_suspicions',
                  # what every node rejected, reported by the live nodes (issue 5)
                  'rejections')
#: Keys only ``analyze`` writes.
ANALYZE_KEYS = ('source_bag',)


def _sensor_of(topic: str) -> int:
    return int(topic.split('/')[0].split('_')[1])


def info(path: Path | str) -> dict[str, Any]:
    """What the bag holds (a JSON-able dict)."""
    with RunBag(path) as rb:
        tops = rb.topics()
        start = int(rb.info['starting_time']['nanoseconds_since_epoch'])
        dur = int(rb.info['duration']['nanoseconds'])
        total = sum(t.count for t in tops)
        dt = rb.scenario.dt
        return {
            'bag': str(rb.path),
            'storage': rb.info.get('storage_identifier'),
            'rosbag2_version': rb.info.get('version'),
            'scenario': rb.scenario.name,
            'scenario_file': rb.scenario.source,
            'seed': rb.seed,
            'bounds': rb.bounds,
            'run_finished': rb.finished,
            'repaired': rb.repaired,
            'dt': dt,
            'sim_time': {'start_s': start * 1e-9 if total else None,
                         'end_s': (start + dur) * 1e-9 if total else None,
                         'first_step': round(start * 1e-9 / dt) if total else None,
                         'last_step': round((start + dur) * 1e-9 / dt) if total else None},
            'messages': total,
            'topics': [{'topic': t.name, 'type': t.msgtype, 'count': t.count} for t in tops],
        }


def format_info(rep: dict[str, Any]) -> str:
    """``info`` as text."""
    st = rep['sim_time']
    span = ('empty' if st['start_s'] is None else
            f"{st['start_s']:.3f} s .. {st['end_s']:.3f} s (steps {st['first_step']}.."
            f"{st['last_step']}, dt {rep['dt']} s)")
    lines = [f"bag:       {rep['bag']} ({rep['storage']}, rosbag2 v{rep['rosbag2_version']})",
             f"scenario:  {rep['scenario']} ({rep['scenario_file']}), seed {rep['seed']}, "
             f"bounds {rep['bounds']}, run finished: {rep['run_finished']}"
             + (' (repaired after its recorder was killed)' if rep['repaired'] else ''),
             f'sim time:  {span}',
             f"messages:  {rep['messages']} on {len(rep['topics'])} topics"]
    width = max((len(t['topic']) for t in rep['topics']), default=5)
    for t in rep['topics']:
        lines.append(f"  {t['topic']:<{width}}  {t['count']:7d}  {t['type']}")
    return '\n'.join(lines)


# ------------------------------------------------------------------------------------------
# analyze


@dataclass
class _Parts(collect.Collected):
    """The collector's view of a run (what ``summary.json`` / ``trajectory.npz`` are built
    of, as the live collector assembles it), plus what the bag says besides."""

    end: m.MissionEnd | None = None
    counts: dict[str, int] = field(default_factory=dict)
    rejected: int = 0
    rt: RealTimeLog = field(default_factory=RealTimeLog)


def _collect(rb: RunBag) -> _Parts:
    sc = rb.scenario
    ids = sc.sensor_ids
    est_topics = {topics.estimate_topic(i): i for i in ids}
    wanted = {topics.GROUND_TRUTH, topics.CONTROL, topics.TRIGGER_STATUS, topics.MISSION_END,
              topics.TASK, topics.RECONFIG, *est_topics}
    if rb.rate is not None:  # a real-time run: the plant's timing (as the collector reads it)
        wanted.add(topics.TIMING)
    rounds = sc.max_rounds
    parts = _Parts(counts={k: 0 for k in sorted(wanted)})
    for topic, _, raw in rb.messages(wanted):
        parts.counts[topic] += 1
        msg = raw
        try:
            if topic == topics.GROUND_TRUTH:
                g = m.GroundTruth.decode(msg, n=sc.n)
                parts.truth[g.t] = g.x
            elif topic == topics.CONTROL:
                c = m.Control.decode(msg, p=sc.p)
                parts.controls[c.t] = c
            elif topic == topics.TRIGGER_STATUS:
                d = m.TriggerStatus.decode(msg, n=sc.n)
                parts.diags[d.t] = d
            elif topic == topics.MISSION_END:
                parts.end = m.MissionEnd.decode(msg)
            elif topic == topics.RECONFIG:
                parts.note_reconfig(m.ReconfigMessage.decode(msg, sensors=frozenset(sc.sensors)))
            elif topic == topics.TIMING:
                parts.rt.keep_timing(m.StepTiming.decode(msg))
            elif topic in est_topics:
                e = m.Estimate.decode(msg, n=sc.n, senders=(est_topics[topic],), rounds=rounds)
                collect.keep_estimate(parts.estimates, e)
                parts.rt.keep_estimate(e)
        except DecodeError:
            parts.rejected += 1
    return parts


def analyze(path: Path | str, out: Path | str | None = None) -> RunResult:
    """The run of the bag as the collector builds it; written to ``out`` when given."""
    with RunBag(path) as rb:
        sc = rb.scenario
        p = _collect(rb)
        n_rows = p.complete_rows(sc)
        rec, switches, _ = p.assemble(sc, n_rows)
        finished = p.end is not None and n_rows == p.end.t
        extra = {
            'transport': 'ros2',
            'run_finished': finished,
            'message_counts': dict(sorted(p.counts.items())),
            'messages_total': int(sum(p.counts.values())),
            'rejected_messages': p.rejected,
            'source_bag': str(rb.path),
        }
        pattern = None
        if p.rt.receipts:
            pattern = p.rt.pattern(sc, p.diags, p.dead_in)
            extra['receipt_pattern'] = ('recorded (real time)' if rb.rate is not None
                                        else 'emulated loss (sensors)')  # as the collector
            extra['window'] = rb.window
            extra['uncertified_steps'] = int(np.sum(~np.isfinite(rec.arrays()['h_c'])))
        if p.rt.timing:
            extra['realtime'] = p.rt.summary(sc, p.diags, rate=rb.rate, dead=p.dead_in)
        res = RunResult(scenario=sc, seed=rb.seed, bounds=rb.bounds, arrays=rec.arrays(),
                        switch_times=switches,
                        mission_complete=bool(finished and p.end is not None
                                              and p.end.mission_complete),
                        extra=extra, receipts=pattern)
    if out is not None:
        if res.steps == 0:
            raise VerifyError(f'{path}: no complete step recorded: nothing to analyze')
        write_run(Path(out), res.summary(), res.arrays)
        res.write_receipts(Path(out))
    return res


# ------------------------------------------------------------------------------------------
# verify


@dataclass
class VerifyReport:
    """What :func:`verify` checked (``truncated``: the bag ends mid-run; checked up to there)."""

    steps: int
    switch_times: list[int]
    checked: dict[str, int]
    mission_complete: bool
    truncated: bool
    #: Frames whose authentication tag was checked (``verify(key=...)``; 0 without a key).
    tags_checked: int = 0
    #: Halts and goes of round-timeout probes that found every member alive (no fault).
    probes: int = 0
    #: A run the recorder stopped because a state stopped being finite: the reason, as the
    #: core states it at the step it recomputed, and how many messages of that step on (sent
    #: while the nodes were being stopped) were left unchecked.
    stop_reason: str | None = None
    after_stop: int = 0
    #: The BLAS thread count the recomputation ran with (the run's, where the bag records it
    #: and it can be set: :mod:`dsn_core.blas`), and the run's (None: not recorded).
    blas_threads: int | None = None
    run_blas_threads: int | None = None


def _probe(raw: bytes, sensors: frozenset[int]) -> bool:
    """Whether a frame on the reconfiguration topic is a halt or go of a probe in a run that
    never lost a sensor: no sensor dead, the first configuration still in force. Every member
    answered and went on where it was (none is behind the step the go names), so the run's
    messages are those of a run without it; anything else is a crash fault."""
    try:
        rc = m.ReconfigMessage.decode(raw, sensors=sensors)
    except DecodeError:
        return False
    return rc.phase in ('halt', 'go') and not rc.dead and rc.gen == 0


def _same(a: Any, b: Any) -> bool:
    x = np.asarray(a, dtype=np.float64)
    y = np.asarray(b, dtype=np.float64)
    return x.shape == y.shape and x.tobytes() == y.tobytes()


class _Truncated(Exception):
    """A message of an unfinished bag is missing: the recording stopped there."""


class _Recorded:
    """Every recorded protocol message, keyed by what identifies it in the protocol."""

    def __init__(self, rb: RunBag, auth: m.Auth | None = None) -> None:
        sc = rb.scenario
        ids = sc.sensor_ids
        known = frozenset(sc.sensors)
        reporters = ids  # any sensor can report after a crash reconfiguration
        self.finished = rb.finished
        self.diverged_at = rb.diverged_at
        #: Messages of the steps from ``diverged_at`` on that do not decode (a value that is
        #: not finite: the nodes computed on until they were stopped).
        self.after_stop = 0
        #: Crash-fault announcements (the run is refused), and the halts and goes of the
        #: robot's round-timeout probes that found every member alive (they change nothing).
        self.reconfigs = 0
        self.probes = 0
        self.meas: dict[tuple[int, int], m.Measurement] = {}
        self.cons: dict[tuple[int, int, int], m.Consensus] = {}
        self.est: dict[tuple[int, int], m.Estimate] = {}
        self.report: dict[int, m.Estimate] = {}
        self.task: dict[int, m.TaskSwitch] = {}
        self.control: dict[int, m.Control] = {}
        self.diag: dict[int, m.TriggerStatus] = {}
        #: Frames whose authentication tag was checked (with ``auth``).
        self.tags = 0
        self.truth: dict[int, np.ndarray] = {}
        #: Receipt masks and late values of a run with receipts (real time, emulated loss).
        self.rt = RealTimeLog()
        self.end: m.MissionEnd | None = None
        self.duplicates: list[str] = []
        rows = {i: sc.sensors[i].C.shape[0] for i in ids}
        rounds = sc.max_rounds
        decode_report = m.Estimate.report_decoder(sc.n, frozenset(reporters))
        openers: dict[str, Any] = {}
        for topic, stamp, raw in rb.messages():
            kind = topics.kind_of_topic(topic)
            if auth is not None and kind in m.TYPES:
                if topic not in openers:
                    openers[topic] = auth.opener(layout.resolve(topic, rb.namespace),
                                                 m.TYPES[kind])
                try:
                    openers[topic](raw)
                except DecodeError as exc:
                    t = round(stamp * 1e-9 / sc.dt)
                    raise VerifyError(f'first difference: {topic} t={t}: authentication tag '
                                      f'({exc.code}): {exc}') from None
                self.tags += 1
            if kind in (topics.CLOCK, topics.DIAGNOSTICS, topics.REJECTIONS, topics.READY,
                        topics.START):
                continue
            if kind == topics.RECONFIG:
                if _probe(raw, known):
                    self.probes += 1
                else:
                    self.reconfigs += 1
                continue
            msg = raw
            if kind == topics.REPORT and m.kind_of(msg) == 'progress':
                continue  # a sensor's answer in a crash recovery (the reconfigs refuse the run)
            try:
                if kind == 'measurement':
                    i = _sensor_of(topic)
                    x = m.Measurement.decode(msg, sensor=i, rows=rows[i])
                    self._put(self.meas, (i, x.t), x, topic)
                elif kind == 'consensus':
                    c = m.Consensus.decode(msg, n=sc.n, senders=(_sensor_of(topic),))
                    self._put(self.cons, (c.sender, c.t, c.rnd), c, topic)
                elif kind == 'estimate':
                    e = m.Estimate.decode(msg, n=sc.n, senders=(_sensor_of(topic),),
                                          rounds=rounds)
                    self._put(self.est, (e.sender, e.t), e, topic)
                    self.rt.keep_estimate(e)
                elif kind == topics.TIMING:
                    self.rt.keep_timing(m.StepTiming.decode(msg))
                elif kind == topics.REPORT:
                    e = decode_report(msg)
                    self._put(self.report, e.t, e, topic)
                elif kind == topics.TASK:
                    k = m.TaskSwitch.decode(msg, n=sc.n, sensors=known)
                    self._put(self.task, k.t, k, topic)
                elif kind == topics.CONTROL:
                    c2 = m.Control.decode(msg, p=sc.p)
                    self._put(self.control, c2.t, c2, topic)
                elif kind == topics.TRIGGER_STATUS:
                    d = m.TriggerStatus.decode(msg, n=sc.n)
                    self._put(self.diag, d.t, d, topic)
                elif kind == topics.GROUND_TRUTH:
                    g = m.GroundTruth.decode(msg, n=sc.n)
                    self._put(self.truth, g.t, g.x, topic)
                elif kind == topics.MISSION_END:
                    self.end = m.MissionEnd.decode(msg)
            except DecodeError as exc:
                step = m.step_of(kind, bytes(msg)) if kind in m.TYPES else None
                if self.diverged_at is not None and step is not None \
                        and step >= self.diverged_at:
                    self.after_stop += 1
                    continue
                raise VerifyError(f'{topic}: recorded message does not decode: {exc}') from None

    def drop_from(self, t0: int) -> int:
        """Forget the protocol messages of steps ``t0`` on (a diverged run's last messages);
        return how many there were."""
        stores: list[dict[Any, Any]] = [self.meas, self.cons, self.est, self.report, self.task,
                                        self.control, self.diag]
        n = 0
        for store in stores:
            for key in [k for k in store if (k[1] if isinstance(k, tuple) else k) >= t0]:
                del store[key]
                n += 1
        return n

    def _put(self, store: dict[Any, Any], key: Any, value: Any, topic: str) -> None:
        if key in store:
            self.duplicates.append(f'{topic} {key}')
        store[key] = value

    def get(self, store: dict[Any, Any], key: Any, topic: str, t: int) -> Any:
        """Pop a recorded message; a missing one ends an unfinished bag, else it is an error."""
        value = store.pop(key, None)
        if value is None:
            if not self.finished:
                raise _Truncated
            raise VerifyError(f'first difference: {topic} t={t}: not recorded')
        return value


def _fail(topic: str, t: int, what: str, recorded: Any, computed: Any) -> VerifyError:
    return VerifyError(f'first difference: {topic} t={t}: {what}: recorded {recorded!r}, '
                       f'computed {computed!r}')


def verify(path: Path | str, *, key: bytes | None = None) -> VerifyReport:
    """Recompute the run from the bag's measurements; raise :class:`VerifyError` at the first
    recorded message the core does not reproduce bit for bit.

    With the run's authentication ``key``, every recorded dsn_interfaces frame's ``auth_tag``
    is checked first (the bag holds the sealed frames as they were on the wire): a frame
    changed after it was sealed, or not sealed with that key, is named (in log-time order).

    Inputs taken from the bag: the seed (initial estimates, checked against the recorded
    ``x_hat_i(1)``), every measurement ``y_i(t)`` and, in ``oracle`` mode, the ground truth.
    Everything else is computed and compared: report, control, trigger status, task message (and
    that there is none where the core does not switch), each consensus value of each round,
    each estimate, and the switching times.

    A run with receipts (real time, emulated loss) also gives its *receipt pattern*: the masks
    each member's estimate carries (which neighbour values each round used) and, from the
    trigger status, how far the robot knew them at each decision. Round ``l`` is then
    recomputed from the values its mask says arrived, and the robot's bound from the masks it
    had, so every estimate, bound, control and switch is checked bit for bit; only the timing
    is not reproducible.

    The recomputation runs with the run's BLAS thread count (the bag's
    ``dsn_nav.blas_threads``): the products of a large network's error system round by it. A
    bag that does not record it, or a process whose BLAS cannot be set, recomputes with the
    count it has (the report says which).
    """
    with RunBag(path) as rb:
        recorded = rb.blas_threads
        run = (rb.scenario, rb.seed, rb.bounds, rb.window,
               _Recorded(rb, m.Auth(key) if key is not None else None))
    with ExitStack() as stack:
        if recorded is not None and recorded != blas.threads():
            try:
                stack.enter_context(blas.using(recorded))
            except DsnCoreError:
                pass                            # no settable OpenBLAS: our own count
        used = blas.threads()
        report = _verify(path, *run)
    return replace(report, blas_threads=used, run_blas_threads=recorded)


def _verify(path: Path | str, sc: Scenario, seed: int, bounds: str, window: int,
            rec: _Recorded) -> VerifyReport:
    """:func:`verify`'s recomputation of the run ``path`` (its scenario, seed, bound mode and
    window, and its recorded messages ``rec``, tags already checked)."""
    if rec.reconfigs:
        raise VerifyError(f'{path}: the run has {rec.reconfigs} crash-fault announcement(s) on '
                          f'{topics.RECONFIG!r}; verify recomputes fault-free runs only (use '
                          '`replay analyze`, or `dsn-nav simulate --fault T:SENSOR` with the '
                          "faults of the run's summary.json)")
    if rec.duplicates:
        raise VerifyError(f'duplicate recorded message: {rec.duplicates[0]}')
    checked = dict.fromkeys(('report', 'control', 'trigger_status', 'task', 'measurement',
                             'consensus', 'estimate'), 0)
    pattern = rec.rt.pattern(sc, rec.diag) if rec.rt.receipts else None
    robot = TaskSwitchController(sc, bounds=bounds, lossy=pattern is not None,
                                 window=window)
    # Masks of the steps the robot has not been given yet (a receipts run), in order.
    pending: list[tuple[int, Any]] = []
    sensors = {i: SensorEstimator(sc, i, rng.initial_estimate(sc, seed, i))
               for i in sorted(sc.sensors)}
    for i in sc.task(1).network.members:
        topic = topics.estimate_topic(i)
        e = rec.est.pop((i, 1), None)
        if e is None:
            raise VerifyError(f'first difference: {topic} t=1: not recorded')
        if not _same(e.xhat, sensors[i].xhat):
            raise _fail(topic, 1, 'x_hat(1) (from the seed)', e.xhat, sensors[i].xhat)
        checked['estimate'] += 1
    end_t = rec.end.t if rec.end is not None else None
    xhat_s = sensors[sc.task(1).network.reporting].xhat
    steps = 0
    recorded_switches: list[int] = []
    truncated = False
    stop_reason = None
    t = 0
    try:
        while True:
            t += 1
            if rec.finished and end_t is not None and t > end_t:
                break
            stop_reason = _diverged(rec, t, robot.network.members, sensors)
            if stop_reason is not None:
                break
            rep = rec.get(rec.report, t, topics.REPORT, t)
            if not _same(rep.xhat, xhat_s):
                raise _fail(topics.REPORT, t, 'x_hat_s', rep.xhat, xhat_s)
            checked['report'] += 1
            x_true = rec.truth.get(t) if bounds == 'oracle' else None
            if bounds == 'oracle' and x_true is None:
                rec.get({}, t, topics.GROUND_TRUTH, t)
            c = rec.get(rec.control, t, topics.CONTROL, t)
            d = rec.get(rec.diag, t, topics.TRIGGER_STATUS, t)
            while pattern is not None and pending and pending[0][0] <= pattern.masks_known(t):
                robot.receive_masks(*pending.pop(0))
            dec = robot.step(t, xhat_s, x_true=x_true)
            steps = t
            if c.eta_next != dec.eta_next or c.mission_complete != dec.mission_complete \
                    or not _same(c.u, dec.u):
                raise _fail(topics.CONTROL, t, '(eta_next, mission_complete, u)',
                            (c.eta_next, c.mission_complete, c.u.tolist()),
                            (dec.eta_next, dec.mission_complete, dec.u.tolist()))
            checked['control'] += 1
            b = dec.bounds
            want = (dec.eta, dec.eta_next, dec.m, dec.f, sc.task(dec.eta).radius, b.h_e, b.h_c,
                    dec.g_e, dec.g_c, b.hbar_e, b.hbar_c, dec.dwell_count, dec.hit,
                    dec.mission_complete)
            got = (d.eta, d.eta_next, d.m, d.f, d.radius, d.h_e, d.h_c, d.g_e, d.g_c, d.hbar_e,
                   d.hbar_c, d.dwell, d.hit, d.mission_complete)
            if not _same(np.array(got, dtype=float), np.array(want, dtype=float)) \
                    or not _same(d.r, dec.r_eval):
                raise _fail(topics.TRIGGER_STATUS, t, '(eta, eta_next, m, f, radius, h_e, h_c, '
                            'g_e, g_c, hbar_e, hbar_c, dwell, hit, mission_complete)', got, want)
            checked['trigger_status'] += 1
            if d.eta_next != d.eta or d.mission_complete:
                recorded_switches.append(t)
            k = rec.task.pop(t, None)
            h = dec.handover
            if (k is None) != (h is None) or (h is not None and k is not None and (
                    (k.eta, k.reporting, k.recipients) != (h.eta, h.reporting, h.recipients)
                    or not _same(k.xhat, h.xhat))):
                raise _fail(topics.TASK, t, 'hand-over (eta, reporting, recipients, x_hat)',
                            None if k is None else
                            (k.eta, k.reporting, k.recipients, k.xhat.tolist()),
                            None if h is None else
                            (h.eta, h.reporting, h.recipients, h.xhat.tolist()))
            if h is not None:
                checked['task'] += 1
            if dec.mission_complete or (end_t is not None and t == end_t):
                break  # the plant ends the run here: no measurements for step t
            net = sc.task(dec.eta_next).network
            ys = {}
            for i in net.members:
                topic = topics.measurement_topic(i)
                y = rec.get(rec.meas, (i, t), topic, t)
                if y.epoch != dec.eta_next:
                    raise _fail(topic, t, 'epoch', y.epoch, dec.eta_next)
                ys[i] = y.y
                checked['measurement'] += 1
            if h is not None:
                for i in h.recipients:
                    sensors[i].receive_handover(h)
            vals = np.array([sensors[i].local_update(t, ys[i]) for i in net.members])
            masks = None
            if pattern is not None:
                masks = pattern.masks(net, t)
                if masks is None:
                    rec.get({}, t, "receipts (the members' estimates)", t + 1)
                pending.append((t, masks))
            index, heard = round_slots(net, masks)
            for rnd in range(net.L + 1):
                if rnd > 0:
                    vals = network_round(vals, index, heard[rnd - 1], net.alpha)
                if rnd == net.L:
                    break
                for a, i in enumerate(net.members):
                    if not net.neighbours(i):
                        continue
                    topic = topics.consensus_topic(i)
                    cm = rec.get(rec.cons, (i, t, rnd), topic, t)
                    if cm.epoch != dec.eta_next or not _same(cm.value, vals[a]):
                        raise _fail(topic, t, f'round l={rnd} (epoch, value)',
                                    (cm.epoch, cm.value.tolist()),
                                    (dec.eta_next, vals[a].tolist()))
                    checked['consensus'] += 1
            for a, i in enumerate(net.members):
                sensors[i].finish_step(vals[a])
            for a, i in enumerate(net.members):
                topic = topics.estimate_topic(i)
                e = rec.get(rec.est, (i, t + 1), topic, t + 1)
                if e.epoch != dec.eta_next or not _same(e.xhat, vals[a]):
                    raise _fail(topic, t + 1, '(epoch, x_hat)', (e.epoch, e.xhat.tolist()),
                                (dec.eta_next, vals[a].tolist()))
                checked['estimate'] += 1
            xhat_s = sensors[net.reporting].xhat
    except _Truncated:
        truncated = True
    after_stop = rec.after_stop
    if stop_reason is not None:
        after_stop += rec.drop_from(t)
    if recorded_switches != [s for s in robot.switch_times if s <= steps]:
        raise VerifyError(f'first difference: switching times: recorded {recorded_switches}, '
                          f'computed {list(robot.switch_times)}')
    if rec.finished:
        stores: list[tuple[str, dict[Any, Any]]] = [
            (topics.CONTROL, rec.control), (topics.TRIGGER_STATUS, rec.diag),
            (topics.TASK, rec.task), (topics.REPORT, rec.report), ('estimate', rec.est),
            ('consensus', rec.cons), ('measurement', rec.meas)]
        extra = [(name, sorted(store)[0]) for name, store in stores if store]
        if extra:
            raise VerifyError(f'recorded message(s) the core does not produce: {extra[0]}')
    return VerifyReport(steps=steps, switch_times=recorded_switches, checked=checked,
                        mission_complete=robot.done, truncated=truncated, tags_checked=rec.tags,
                        stop_reason=stop_reason, after_stop=after_stop, probes=rec.probes)


def _diverged(rec: _Recorded, t: int, members: Sequence[int],
              sensors: dict[int, SensorEstimator]) -> str | None:
    """The simulator's stop reason if the states at the start of step ``t`` (the recorded
    ``x(t)``, the recomputed estimates) are not finite, None if they are; a VerifyError if
    the recorder's stop (``diverged_at``) is not where the core finds it."""
    x = rec.truth.get(t)
    what = None if x is None else non_finite(x, {i: sensors[i].xhat for i in members}, members)
    if what is None:
        if rec.diverged_at == t:
            raise VerifyError(f'first difference: the run was stopped at step {t} as diverged, '
                              'but ' + ('x(t) is not recorded' if x is None else
                                        'its states recomputed there are finite'))
        return None
    if rec.diverged_at != t:
        raise VerifyError(f'first difference: step {t}: {what} is not finite, but the run '
                          + ('went on' if rec.diverged_at is None else
                             f'was stopped at step {rec.diverged_at}'))
    return diverged_reason(t, what)
