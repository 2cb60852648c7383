"""Hand-over over ROS, node parameters (overrides, --params-file, shipped YAML), remapping."""

from __future__ import annotations

from pathlib import Path

from ament_index_python.packages import get_package_share_directory
import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.exceptions import InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_system import params, system

from dsn_bag.recorder_node import DEFAULTS as RECORDER_DEFAULTS
from dsn_bag.recorder_node import RecorderNode
from dsn_core import rng
from dsn_core.estimator import HandOver, SensorEstimator
from dsn_core.scenario import load_scenario
from dsn_msgs_py import topics
from dsn_msgs_py.messages import Consensus, Estimate, Measurement, TaskSwitch
from dsn_plant_sim.plant_node import DEFAULTS as PLANT_DEFAULTS
from dsn_plant_sim.plant_node import PlantNode
from dsn_sensor_node.sensor_node import DEFAULTS as SENSOR_DEFAULTS
from dsn_sensor_node.sensor_node import SensorNode
from robot_controller_node.robot_node import DEFAULTS as ROBOT_DEFAULTS
from robot_controller_node.robot_node import RobotNode

from helpers import MIXED, PAPER

pytestmark = [pytest.mark.ros]


class Probe(Node):
    """Listens to every sensor's consensus, estimate and measurement topic and the task topic."""

    def __init__(self, context: Context, ids: list[int], n: int, rows: dict[int, int],
                 namespace: str) -> None:
        super().__init__('probe', context=context, namespace=namespace)
        self.cons: list[Consensus] = []
        self.est: list[Estimate] = []
        self.meas: dict[tuple[int, int], Measurement] = {}
        self.tasks: list[TaskSwitch] = []
        self.subs = []
        for i in ids:
            self.subs.append(self.create_subscription(
                topics.TYPES['consensus'], topics.consensus_topic(i),
                lambda m, i=i: self.cons.append(Consensus.decode(m, n=n, senders=(i,))),
                topics.QOS['consensus']))
            self.subs.append(self.create_subscription(
                topics.TYPES['estimate'], topics.estimate_topic(i),
                lambda m, i=i: self.est.append(Estimate.decode(m, n=n, senders=(i,))),
                topics.QOS['estimate']))
            self.subs.append(self.create_subscription(
                topics.TYPES['measurement'], topics.measurement_topic(i),
                lambda m, i=i: self._on_meas(Measurement.decode(m, sensor=i, rows=rows[i])),
                topics.QOS['measurement']))
        self.subs.append(self.create_subscription(
            topics.TYPES[topics.TASK], topics.TASK,
            lambda m: self.tasks.append(TaskSwitch.decode(m, n=n, sensors=ids)),
            topics.QOS[topics.TASK]))

    def _on_meas(self, m: Measurement) -> None:
        self.meas[(m.t, m.sensor)] = m


@pytest.mark.timeout(120)
@pytest.mark.parametrize('path', [MIXED, PAPER], ids=['mixed', 'paper'])
def test_handover_overwrites_estimates_and_old_sensors_go_quiet(ros_context, path):
    """Run in a namespace: every relative topic moves with it (the probe listens there)."""
    sc = load_scenario(path)
    ids = list(sc.sensor_ids)
    ns = '/handover_test'
    with system(ros_context, path, namespace=ns) as sysm:
        probe = Probe(ros_context, ids, sc.n, {i: sc.sensors[i].C.shape[0] for i in ids}, ns)
        sysm.add(probe)
        assert sysm.robot.pub_control.topic_name == f'{ns}/control'
        sysm.run(timeout=90)
        res = sysm.recorder.result()
        reports = dict(sysm.recorder.estimates)
    assert res.mission_complete
    switches = res.switch_times[:-1]  # the last accomplishment ends the mission, no hand-over
    assert [m.t for m in probe.tasks] == switches and len(switches) == len(sc.tasks) - 1
    for k, (t_s, msg) in enumerate(zip(switches, probe.tasks, strict=True), start=1):
        old, new = sc.task(k).network, sc.task(k + 1).network
        assert msg.eta == k + 1 and msg.reporting == new.reporting
        assert msg.recipients == tuple(sorted(set(old.members) | set(new.members)))
        # M carries exactly the estimate the old reporting sensor reported for t_s ...
        assert msg.xhat.tobytes() == reports[t_s][old.reporting][0].tobytes()  # gen 0
        assert msg.members == ()  # no sensor is dead: the task's own network
        # ... and every member of the new network overwrote its estimate with it: its
        # round-0 value at t_s is the local update from M's estimate, bit for bit.
        for i in new.members:
            est = SensorEstimator(sc, i, np.zeros(sc.n))
            est.receive_handover(HandOver(eta=msg.eta, t=msg.t, xhat=msg.xhat,
                                          reporting=msg.reporting, recipients=msg.recipients))
            want = est.local_update(t_s, probe.meas[(t_s, i)].y)
            got = [c for c in probe.cons if (c.sender, c.t, c.rnd) == (i, t_s, 0)]
            assert len(got) == 1 and got[0].epoch == k + 1
            assert got[0].value.tobytes() == want.tobytes(), f'sensor {i} at {t_s}'
        # Sensors that leave are quiet from the switch on: no consensus for t >= t_s, no
        # estimate beyond x_hat(t_s), no measurement addressed to them.
        end = res.switch_times[k] if k < len(switches) else res.steps
        for i in sorted(set(old.members) - set(new.members)):
            later_cons = [c for c in probe.cons if c.sender == i and t_s <= c.t <= end]
            later_est = [e for e in probe.est if e.sender == i and t_s < e.t <= end]
            later_meas = [key for key in probe.meas if key[1] == i and t_s <= key[0] <= end]
            assert later_cons == [] and later_est == [] and later_meas == [], f'sensor {i}'
        # Members of the new network do publish after the switch.
        for i in new.members:
            assert any(c.sender == i and c.t == t_s + 1 for c in probe.cons)
    # A sensor outside the network in force never publishes (e.g. 9-12 before task 3).
    for i in ids:
        first = min(t for t in range(1, len(sc.tasks) + 1) if i in sc.task(t).network.members)
        t_first = 1 if first == 1 else switches[first - 2]
        assert all(c.t >= t_first for c in probe.cons if c.sender == i)
    assert sum(n.rejected for n in sysm.nodes if hasattr(n, 'rejected')) == 0


def test_parameter_overrides_and_descriptors(ros_context):
    sc = load_scenario(MIXED)
    node = SensorNode(context=ros_context, parameter_overrides=params(
        sensor_id=3, scenario=str(MIXED), seed=11))
    try:
        assert node.sensor_id == 3 and node.seed == 11
        assert node.get_parameter('seed').value == 11
        assert node.est.xhat.tobytes() == rng.initial_estimate(sc, 11, 3).tobytes()
        d = node.describe_parameter('sensor_id')
        assert d.read_only and d.integer_range[0].from_value == 0
        assert 'id of this sensor' in d.description
        res = node.set_parameters([Parameter('seed', value=12)])
        assert not res[0].successful  # read-only after start-up
    finally:
        node.destroy_node()


def test_the_round_timeout_grows_with_the_steps_of_the_network_in_force(ros_context):
    """A network whose steps take seconds as processes (the 50-ring: 15 050 consensus values
    and ~9 s a step) would be halted at every step by the 2 s round timeout, and a member
    that answers after 1 s taken for dead: both grow with the network's work and its typical
    step, and stay the parameters for the seed's short steps."""
    from robot_controller_node.robot_node import round_timeouts
    assert round_timeouts(2.0, 1.0, 0.03, 12) == (2.0, 1.0)
    assert round_timeouts(2.0, 1.0, 0.0, 15050) == pytest.approx((30.1, 15.05))
    assert round_timeouts(2.0, 1.0, 9.0, 15050) == pytest.approx((36.0, 18.0))
    assert round_timeouts(0.0, 1.0, 9.0, 15050) == (0.0, 1.0)       # never probes
    node = RobotNode(context=ros_context, parameter_overrides=params(scenario=str(PAPER)))
    try:
        assert node.timeouts() == (2.0, 1.0)
        # One stall of a loaded machine among short steps does not slow hang detection...
        node.recent_steps.extend([0.02] * 10 + [5.0])
        assert node.timeouts() == (2.0, 1.0)
        # ... steps that are long (the median of the last 16) do.
        node.recent_steps.extend([1.5] * 16)
        assert node.timeouts() == (6.0, 3.0)
    finally:
        node.destroy_node()


def test_a_suspect_that_is_still_heard_from_is_not_taken_for_dead(ros_context, monkeypatch):
    """A lost liveliness with messages still arriving (a lossy link that lost several
    liveliness announcements in a row, not the repaired traffic) is no death; once the
    suspect is quiet for LIVELINESS_CONFIRM, two checks apart, it is."""
    from dsn_runtime import runtime
    now = [1000.0]
    monkeypatch.setattr(runtime.time, 'monotonic', lambda: now[0])
    node = RobotNode(context=ros_context, parameter_overrides=params(scenario=str(PAPER)))
    try:
        lost: list[str] = []
        node._suspect('sensor_2', lost.append)
        for _ in range(30):                      # 3 s without liveliness, a message each tick
            now[0] += runtime.CONFIRM_TICK
            node.heard('sensor_2')
            node._confirm()
        assert lost == [] and not node.lost
        quiet = round(runtime.LIVELINESS_CONFIRM / runtime.CONFIRM_TICK)
        for _ in range(quiet):                   # then quiet: still a suspect ...
            now[0] += runtime.CONFIRM_TICK
            node._confirm()
        assert lost == []
        for _ in range(2):                       # ... until two checks past the confirmation
            now[0] += runtime.CONFIRM_TICK
            node._confirm()
        assert lost == ['sensor_2'] and 'sensor_2' in node.lost
    finally:
        node.destroy_node()


@pytest.mark.parametrize(('cls', 'overrides'), [
    (SensorNode, {'sensor_id': -3}),
    (SensorNode, {'seed': -2}),
    (SensorNode, {'scenario': '/nonexistent/scenario.yaml'}),
    (RobotNode, {'bounds': 'loose'}),
    (PlantNode, {'horizon': -1}),
    (RecorderNode, {'bounds': 'optimistic'}),
])
def test_invalid_parameters_are_rejected(ros_context, cls, overrides):
    with pytest.raises(InvalidParameterValueException):
        cls(context=ros_context, parameter_overrides=params(**overrides))


def test_sensor_id_not_in_the_scenario_is_rejected(ros_context):
    with pytest.raises(ValueError, match='not a sensor of scenario'):
        SensorNode(context=ros_context, parameter_overrides=params(sensor_id=99))


@pytest.fixture
def watched(ros_context, tmp_path, monkeypatch):
    """A recording collector with a 1 s stall timeout, its watchdog started, on a clock the
    test moves: ``(node, clock)``."""
    import dsn_bag.recorder_node as rn
    node = RecorderNode(context=ros_context, parameter_overrides=params(
        stall_timeout=1.0, bag_dir=str(tmp_path / 'bag')))
    clock = [100.0]
    monkeypatch.setattr(rn.time, 'monotonic', lambda: clock[0])
    node.on_ready()
    try:
        yield node, clock
    finally:
        node.destroy_node()


def test_the_stall_watchdog_takes_a_recorder_behind_the_run_for_progress(watched):
    """No step decided for ``stall_timeout`` ends the run, unless the bag took messages of the
    step protocol meanwhile (a recorder behind the run, its decisions queued behind thousands
    of consensus values) or the recorder itself did not run (a check far past its period)."""
    node, clock = watched
    assert node.bag is not None
    for _ in range(12):          # 3 s without a decision, step messages still coming
        clock[0] += 0.25
        node.bag.step_messages += 40
        node._check_stall()
        assert node.stop_reason is None
    clock[0] += 15.0             # the recorder did not run for 15 s (SIGSTOP): no verdict
    node._check_stall()
    assert node.stop_reason is None
    for _ in range(2):           # nothing at all for 0.75 s of running: not yet
        clock[0] += 0.25
        node._check_stall()
    assert node.stop_reason is None
    clock[0] += 0.25             # 1.0 s
    node._check_stall()
    assert node.stop_reason == 'stalled: no step decided for 1 s after step 0'


def test_a_recorder_stopped_beyond_the_participant_lease_says_why_the_run_stalled(watched):
    """Stopped for longer than the DDS participant lease, the recorder was dropped by every
    writer: what they sent meanwhile never comes, and the stall it then sees says so."""
    import dsn_bag.recorder_node as rn
    node, clock = watched
    clock[0] += rn.PARTICIPANT_LEASE + 5.0
    node._check_stall()
    assert node.stop_reason is None
    for _ in range(4):
        clock[0] += 0.25
        node._check_stall()
    assert node.stop_reason == (
        'stalled: no step decided for 1 s after step 0 (the recorder itself did not run '
        'for 25 s before, longer than the 20 s participant lease: what was sent meanwhile '
        'never reached it)')


def test_the_bag_knows_what_it_lacks_from_the_nodes_own_counts(ros_context, tmp_path,
                                                              monkeypatch):
    """After a mission end the bag waits for every message the nodes report to have sent
    (their ``/diagnostics`` status: ``sent.<topic>`` and ``idle_s``), not for a pause in what
    arrives: samples a stopped recorder missed come again only at the writers' heartbeats."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rclpy.serialization import serialize_message

    import dsn_bag.recorder as rec
    from dsn_msgs_py import status

    def frame(name: str, idle: float, sent: dict[str, int]) -> bytes:
        values = [KeyValue(key=k, value=v) for k, v in
                  status.publishing_values({**sent, topics.DIAGNOSTICS: 9}, idle).items()]
        return serialize_message(DiagnosticArray(status=[DiagnosticStatus(name=name,
                                                                          values=values)]))

    node = RecorderNode(context=ros_context, parameter_overrides=params(
        bag_dir=str(tmp_path / 'bag')))
    try:
        bag = node.bag
        assert bag is not None
        clock = [100.0]
        monkeypatch.setattr(rec.time, 'monotonic', lambda: clock[0])
        c1, c3 = '/sensor_1/consensus', '/sensor_3/consensus'
        assert {c1, c3, '/ready'} <= bag._recorded_topics
        own = node.sent.get('/ready', 0)
        bag.writer.counts.update({c1: 10, c3: 4, '/ready': own + 1})
        bag._note_status(frame('/sensor_1', 0.5, {c1: 12, '/ready': 1, '/not_recorded': 3}))
        bag._note_status(frame('/sensor_3', 0.05, {c3: 4}))
        # Two consensus values of sensor 1 not in yet; sensor 3 may still be sending.
        assert bag.unrecorded() == ({c1: 2}, ['/sensor_3 still sending'])
        bag.writer.counts[c1] = 12
        bag._note_status(frame('/sensor_3', 0.3, {c3: 5}))
        assert bag.unrecorded() == ({c3: 1}, [])
        bag.writer.counts['/ready'] = own          # a topic several nodes (this one too) send
        bag.writer.counts[c3] = 5
        assert bag.unrecorded() == ({'/ready': 1}, [])
        bag.writer.counts['/ready'] = own + 1
        assert bag.unrecorded() == ({}, [])
        # A report from before the sender's last estimate (which the collector took) is not
        # final, whatever the bag holds.
        e3 = 'sensor_3/estimate'
        bag.writer.counts['/sensor_3/estimate'] = 6
        bag._note_status(frame('/sensor_3', 0.3, {c3: 5, '/sensor_3/estimate': 6}))
        assert bag.unrecorded(accepted={e3: 7}) == ({}, ['reports behind on /sensor_3/estimate'])
        assert bag.unrecorded(accepted={e3: 6}) == ({}, [])
        # A node not heard from for STATUS_STALE s (dead, hung) is not waited for.
        bag._note_status(frame('/sensor_3', 0.0, {c3: 7}))
        assert bag.unrecorded() == ({c3: 2}, ['/sensor_3 still sending'])
        clock[0] += rec.STATUS_STALE + 0.1
        assert bag.unrecorded() == ({}, [])
        # A status that says nothing of its publishing (another tool's) is left alone.
        bare = serialize_message(DiagnosticArray(status=[DiagnosticStatus(
            name='/other', values=[KeyValue(key='idle_s', value='soon')])]))
        bag._note_status(bare)
        bag._note_status(b'not a status')
        assert '/other' not in bag.published
    finally:
        node.destroy_node()


@pytest.mark.parametrize('last', ['ground_truth', 'control'])
def test_the_recording_ends_whichever_part_of_the_last_row_comes_last(ros_context, monkeypatch,
                                                                      last):
    """After the mission end, the message that completes the last row ends the recording,
    whatever its topic: a recorder taking its queue in a burst (resumed after a stop) got the
    end and every estimate and decision first, then the ground truth (or control), and waited
    for ever."""
    from dsn_msgs_py.messages import Control, GroundTruth, MissionEnd
    node = RecorderNode(context=ros_context, parameter_overrides=params())
    try:
        sc = node.scenario
        monkeypatch.setattr(node.collected, 'row_complete',
                            lambda _sc, t: t in node.truth and t in node.controls)
        control = Control(t=1, eta_next=1, u=np.zeros(sc.p), mission_complete=True)
        other = {'ground_truth': lambda: node._on_truth(GroundTruth(1, sc.x1).encode(sc.dt)),
                 'control': lambda: node._on_control(control.encode(sc.dt))}
        node._on_end(MissionEnd(t=1, mission_complete=True, steps=1).encode())
        other[{'ground_truth': 'control', 'control': 'ground_truth'}[last]]()
        assert not node.recorded
        other[last]()
        assert node.recorded
    finally:
        node.destroy_node()


def test_a_publish_cut_by_sigterm_is_an_interruption_not_a_crash(ros_domain_id, monkeypatch):
    """A node stopped in the middle of a step (rclpy's SIGTERM handler shuts the context
    down; the callback's next publish then fails) ends quietly; the same error with the
    context alive is a crash and propagates."""
    from rclpy._rclpy_pybind11 import RCLError

    from dsn_runtime import runtime
    monkeypatch.setenv('ROS_DOMAIN_ID', str(ros_domain_id))

    def cut(_executor, _node):
        rclpy.shutdown()             # what the SIGTERM handler does
        raise RCLError("Failed to publish: publisher's context is invalid")

    def broken(_executor, _node):
        raise RCLError('Failed to publish: something else')

    runtime.run(lambda: rclpy.create_node('cut'), args=[], serve=cut)
    with pytest.raises(RCLError, match='something else'):
        runtime.run(lambda: rclpy.create_node('broken'), args=[], serve=broken)


def _with_args(ros_domain_id: int, args: list[str], make, check=None):
    """Create a node in a context initialised with ``--ros-args args``; return its parameter
    values (and run ``check(node)`` before it is destroyed)."""
    ctx = Context()
    rclpy.init(args=['node', '--ros-args', *args], context=ctx, domain_id=ros_domain_id)
    node = None
    try:
        node = make(ctx)
        if check is not None:
            check(node)
        return {p.name: p.value for p in node._parameters.values()}, node
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_params_file_sets_parameters(ros_domain_id, tmp_path: Path):
    f = tmp_path / 'p.yaml'
    f.write_text(f'/sensor_4:\n  ros__parameters:\n    sensor_id: 4\n    scenario: "{MIXED}"\n'
                 f'    seed: 9\n', encoding='utf-8')
    want = rng.initial_estimate(load_scenario(MIXED), 9, 4).tobytes()

    def check(node: SensorNode) -> None:
        assert node.est.xhat.tobytes() == want

    values, _ = _with_args(ros_domain_id, ['--params-file', str(f)],
                           lambda ctx: SensorNode(node_name='sensor_4', context=ctx), check)
    assert (values['sensor_id'], values['scenario'], values['seed']) == (4, str(MIXED), 9)


@pytest.mark.parametrize(('pkg', 'exe', 'cls', 'defaults'), [
    ('dsn_sensor_node', 'sensor_node', SensorNode, SENSOR_DEFAULTS),
    ('robot_controller_node', 'robot_node', RobotNode, ROBOT_DEFAULTS),
    ('dsn_plant_sim', 'plant_node', PlantNode, PLANT_DEFAULTS),
    ('dsn_bag', 'recorder_node', RecorderNode, RECORDER_DEFAULTS),
])
def test_shipped_params_yaml_is_installed_and_matches_the_defaults(ros_domain_id, pkg, exe,
                                                                   cls, defaults):
    f = Path(get_package_share_directory(pkg)) / 'config' / f'{exe}.yaml'
    text = f.read_text(encoding='utf-8')
    values, _ = _with_args(ros_domain_id, ['--params-file', str(f)],
                           lambda ctx: cls(context=ctx))
    for name, default in defaults.items():
        assert values[name] == default, name
        assert f'# {name}:' in text, f'{name} is not documented in {f}'


def test_remapping_and_namespace_from_ros_args(ros_domain_id):
    def check(node: SensorNode) -> None:
        assert node.sub_task.topic_name == '/fleet7/handover'
        assert node.pub_est.topic_name == '/fleet7/sensor_2/estimate'
        assert node.get_namespace() == '/fleet7'

    values, _ = _with_args(ros_domain_id, ['-r', '__ns:=/fleet7', '-r', 'task:=handover', '-p',
                                           'sensor_id:=2'],
                           lambda ctx: SensorNode(context=ctx), check)
    assert values['sensor_id'] == 2


def test_plant_holds_a_control_that_arrives_before_its_gate_opens(ros_context):
    """The robot may be ready before the plant: the plant must not step (nor publish
    measurements nobody matched yet) until every one of its endpoints has matched."""
    from dsn_msgs_py.messages import Control

    plant = PlantNode(context=ros_context, parameter_overrides=params(scenario=str(MIXED)))
    try:
        assert not plant.ready  # alone: no sensor, robot or recorder to match
        x1 = plant.x.copy()
        plant._on_control(Control(t=1, eta_next=1, u=np.zeros(2),
                                  mission_complete=False).encode(plant.scenario.dt))
        assert plant.t == 1 and plant.early is not None and plant.x.tobytes() == x1.tobytes()
    finally:
        plant.destroy_node()


def test_the_recorders_stop_reason_says_why_the_survivors_stopped(paper):
    """The recorder's summary gives the robot's reason for a ``stop`` from the facts the
    announcement carries: survivors that cannot make a network, or a bound that could not
    follow survivors that could (each mode's own reason; a lossless refusal is not "cannot go
    on", which it used to say)."""
    from dsn_bag.recorder_node import stop_reason
    from dsn_core.bounds import NO_RECONFIGURATION
    from dsn_core.controller import UNCERTIFIED_RESTART
    from dsn_msgs_py.messages import ReconfigMessage

    def stop(*dead: int) -> ReconfigMessage:
        return ReconfigMessage(t=150, eta=1, gen=1, phase='stop', seq=2, reporting=0,
                               members=(), dead=dead)
    assert 'cannot go on without sensor(s) [1, 3]' in stop_reason(paper, stop(1, 3), 'tight',
                                                                  False)
    assert stop_reason(paper, stop(2), 'paper', False) == NO_RECONFIGURATION
    assert stop_reason(paper, stop(2), 'tight', True) == UNCERTIFIED_RESTART
    why = stop_reason(paper, stop(2), 'tight', False)
    assert 'could go on' in why and 'cannot be certified' in why and 'cannot go on' not in why
