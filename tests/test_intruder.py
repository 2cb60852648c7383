"""Bad input and intruders: authentication in the contract, protocol checks in the nodes, and a
run that stays bit for bit the clean run while an intruder process attacks every topic."""

from __future__ import annotations

from collections import Counter
import json
import logging
import os
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest
from ros_system import params, system
from test_ros_system import assert_same_run

from dsn_core.scenario import load_scenario
from dsn_core.simulate import load_trajectory, simulate
from dsn_msgs_py import topics
from dsn_msgs_py.errors import AuthError, DecodeError, REASONS
from dsn_msgs_py.messages import (
    Auth,
    Consensus,
    Control,
    Estimate,
    GroundTruth,
    Measurement,
    MissionEnd,
    Ready,
    Start,
    TaskSwitch,
    TriggerStatus,
    TYPES,
)
from dsn_runtime.runtime import Rejections

from helpers import finish, launch, long_mission, PAPER, wait_for_run_start

X = np.array([1.0 / 3.0, -2.5e-17, 1e300, -0.0])
KEY = b'0123456789abcdef0123456789abcdef'

DT = 0.01

#: One plain frame of every kind (topic kind -> frame).
FRAMES = {
    'measurement': Measurement(t=7, epoch=2, sensor=3, y=X[:2]).encode(DT),
    'consensus': Consensus(t=9, rnd=4, sender=5, epoch=1, value=X).encode(),
    'estimate': Estimate(t=1, sender=12, epoch=3, xhat=X).encode(DT),
    'report': Estimate(t=1, sender=12, epoch=3, xhat=X).encode_report(DT),
    'task': TaskSwitch(t=407, eta=2, reporting=5, recipients=(1, 2, 5), xhat=X).encode(),
    'control': Control(t=3, eta_next=2, u=X[:2], mission_complete=False).encode(DT),
    'trigger_status': TriggerStatus(t=5, eta=1, eta_next=2, m=4, f=1.0, radius=5.0, h_e=2.0,
                                    h_c=0.25,
                                    g_e=1.0, g_c=3.0, hbar_e=1.0, hbar_c=1e10, dwell=2, hit=True,
                                    mission_complete=False, r=X).encode(DT),
    'ground_truth': GroundTruth(t=11, x=X).encode(DT),
    'mission_end': MissionEnd(t=1033, mission_complete=True, steps=1033).encode(),
    'ready': Ready(sender=-3).encode(),
    'start': Start(nodes=15).encode(),
}


def _fields(msg: object) -> dict[str, object]:
    from dsn_msgs_py import codec
    return dict(zip(type(msg).get_fields_and_field_types(), codec.values_of(msg), strict=True))


@pytest.mark.parametrize('kind', sorted(FRAMES))
def test_sealed_frames_keep_their_type_and_fields_and_open_to_themselves(kind):
    from rclpy.serialization import deserialize_message, serialize_message
    auth = Auth(KEY)
    cls = TYPES[kind]
    plain = FRAMES[kind]
    sealed = auth.seal('/run/x', cls, plain)
    msg, orig = deserialize_message(sealed, cls), deserialize_message(plain, cls)
    got, want = _fields(msg), _fields(orig)  # any tool sees the typed message, tag set
    assert got.pop('auth_tag') != want.pop('auth_tag') == bytes(32) and got == want
    assert auth.open('/run/x', cls, sealed) == sealed
    # serialized by rclpy (padding not zeroed): the slow path verifies it too
    assert auth.open('/run/x', cls, serialize_message(msg)) == sealed


def _code(auth: Auth, topic: str, wire: bytes) -> str:
    with pytest.raises(DecodeError) as info:
        auth.open(topic, TYPES['consensus'], wire)
    return info.value.code


def test_what_does_not_verify_is_refused_with_its_reason():
    auth = Auth(KEY)
    cls = TYPES['consensus']
    plain = FRAMES['consensus']
    sealed = auth.seal('/sensor_5/consensus', cls, plain)
    assert _code(auth, '/sensor_6/consensus', sealed) == 'bad_signature'  # other topic
    assert _code(auth, '/sensor_5/consensus', Auth(b'k' * 32).seal('/sensor_5/consensus', cls,
                                                                   plain)) == 'bad_signature'
    tampered = bytearray(sealed)
    tampered[-40] ^= 1  # one bit of the value (the 32 bytes after it are the tag)
    assert _code(auth, '/sensor_5/consensus', bytes(tampered)) == 'bad_signature'
    assert _code(auth, '/sensor_5/consensus', plain) == 'unauthenticated'
    assert _code(auth, '/sensor_5/consensus', b'\x00\x01\x00\x00garbage') == 'malformed'
    assert _code(auth, '/sensor_5/consensus', b'') == 'malformed'
    # a reader without the key still reads the fields of a sealed frame
    assert Consensus.decode(sealed, n=4, senders=(5,)).t == 9


def test_auth_off_passes_frames_through():
    plain = FRAMES['control']
    off = Auth(None)
    cls = TYPES['control']
    assert not off.enabled and off.seal('/c', cls, plain) == plain
    assert off.open('/c', cls, plain) == plain


def test_key_file_must_be_private_and_long_enough(tmp_path, monkeypatch):
    f = tmp_path / 'key'
    f.write_bytes(KEY)
    f.chmod(0o644)
    with pytest.raises(AuthError, match='mode 0644'):
        Auth.from_file(f)
    f.chmod(0o600)
    assert Auth.from_file(f).key == KEY
    short = tmp_path / 'short'
    short.write_bytes(b'abc')
    short.chmod(0o600)
    with pytest.raises(AuthError, match='at least 16'):
        Auth.from_file(short)
    with pytest.raises(AuthError, match='No such file'):
        Auth.from_file(tmp_path / 'missing')
    monkeypatch.setenv('DSN_AUTH_KEY_FILE', str(f))
    assert Auth.from_setting('').enabled
    monkeypatch.delenv('DSN_AUTH_KEY_FILE')
    assert not Auth.from_setting('').enabled


def test_rejections_are_counted_by_reason_and_logged_once_per_reason(caplog):
    log = logging.getLogger('rej')
    rej = Rejections(log)
    with caplog.at_level(logging.WARNING, logger='rej'):
        for _ in range(5):
            rej.count(DecodeError('consensus', 'payload length 3, expected 4', code='length'))
        rej.count(DecodeError('report', 'step 2 is done', code='stale'))
    assert rej.as_dict() == {'length': 5, 'stale': 1} and rej.total == 6
    assert len(caplog.records) == 2 and 'further rejections' in caplog.records[0].message
    assert set(REASONS) >= set(rej.counts)


@pytest.mark.timeout(60)
def test_nodes_drop_stale_duplicate_and_future_messages(ros_context):
    from dsn_plant_sim.plant_node import PlantNode
    from robot_controller_node.robot_node import RobotNode
    sc = load_scenario(PAPER)
    robot = RobotNode(context=ros_context, parameter_overrides=params(scenario=str(PAPER)))
    plant = PlantNode(context=ros_context, parameter_overrides=params(scenario=str(PAPER)))
    try:
        s = sc.task(1).network.reporting
        rep = [Estimate(t=t, sender=s, epoch=1, xhat=X).encode_report(DT) for t in (1, 2, 3)]
        robot._on_report(Estimate(t=1, sender=s, epoch=2, xhat=X).encode_report(DT))
        robot._on_report(rep[0])  # buffered (the run has not started)
        robot._on_report(rep[0])
        robot._on_report(rep[1])
        robot.t = 3
        robot._on_report(rep[1])
        assert robot.rejections.as_dict() == {'stale': 1, 'duplicate': 1, 'future': 1,
                                              'unexpected': 1}
        assert list(robot.reports) == [1]
        ctl = [Control(t=t, eta_next=1, u=X[:2], mission_complete=False).encode(DT)
               for t in (1, 2)]
        plant._on_control(ctl[0])  # kept for the start
        plant._on_control(ctl[0])
        plant._on_control(ctl[1])
        plant._on_control(Control(t=1, eta_next=9, u=X[:2], mission_complete=False)
                          .encode(DT))
        plant.t = 2
        plant._on_control(ctl[0])
        assert plant.rejections.as_dict() == {'content': 1, 'stale': 1, 'duplicate': 1,
                                              'future': 1}
    finally:
        plant.destroy_node()
        robot.destroy_node()


@pytest.mark.timeout(60)
def test_a_forged_start_cannot_start_a_node(ros_context, tmp_path):
    from dsn_sensor_node.sensor_node import SensorNode
    key = tmp_path / 'key'
    key.write_bytes(KEY)
    key.chmod(0o600)
    node = SensorNode(context=ros_context, parameter_overrides=params(
        scenario=str(PAPER), sensor_id=1, auth_key_file=str(key)))
    try:
        assert node.auth.enabled
        start = node._sub_start.callback  # the authenticating wrapper around _on_start_msg
        topic = node._sub_start.topic_name
        cls = TYPES['start']
        start(Start(nodes=15).encode())
        start(Auth(b'x' * 32).seal(topic, cls, Start(nodes=15).encode()))
        start(Auth(KEY).seal('/elsewhere', cls, Start(nodes=15).encode()))
        assert not node.ready
        assert node.rejections.as_dict() == {'unauthenticated': 1, 'bad_signature': 2}
        node._matched = True  # as if every endpoint had matched: a genuine start now starts
        start(Auth(KEY).seal(topic, cls, Start(nodes=15).encode()))
        assert node.ready
    finally:
        node.destroy_node()


def _intruder(*args: str, namespace: str = '') -> subprocess.Popen[str]:
    """The intruder process (holding no key of the run), in network ``namespace`` if given
    (an emulated host of ``launch.sh --hosts``)."""
    env = dict(os.environ)
    env.pop('DSN_AUTH_KEY_FILE', None)
    where = ['ip', 'netns', 'exec', namespace] if namespace else []
    return subprocess.Popen([*where, sys.executable, '-m', 'dsn_system.intruder', *args],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=env, start_new_session=True)


def _totals(counts_dir: Path) -> tuple[Counter[str], dict[str, dict[str, int]]]:
    per_node = {f.stem: json.loads(f.read_text())['rejected']
                for f in sorted(counts_dir.glob('*.json'))}
    total: Counter[str] = Counter()
    for c in per_node.values():
        total.update(c)
    return total, per_node


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(200)
def test_intruder_cannot_change_an_authenticated_multiprocess_run(tmp_path, ros_domain_id):
    """launch.sh (auth on) on the seed scenario while a separate process publishes garbage,
    forged and replayed frames on every topic: the run is bit for bit the clean one."""
    out = tmp_path / 'run'
    scenario = long_mission(tmp_path)
    run = launch('--scenario', str(scenario), '--out', str(out), '--timeout', '150',
                 '--domain-id', str(ros_domain_id))
    # Only once the run has started: the start-up gate counts matched readers, and the
    # intruder's readers must not stand in for a node's (its attack is on the running mission).
    wait_for_run_start(run, out)
    intr = _intruder('--scenario', str(scenario), '--out', str(tmp_path / 'intruder.json'),
                     '--wait', '120', '--duration', '60')
    rc_i, log_i = finish(intr, timeout=180)
    rc, log = finish(run, timeout=180)
    assert rc == 0, log
    assert rc_i == 0, log_i
    sent = json.loads((tmp_path / 'intruder.json').read_text())
    assert sent['bursts'] > 0 and set(sent['sent']) >= {'invalid', 'forged', 'forged_plain',
                                                        'stale', 'future', 'replayed'}
    sc = load_scenario(scenario)
    ref = simulate(sc, 1)
    assert_same_run(load_trajectory(out / 'trajectory.npz'), ref.arrays)
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['switch_times'] == ref.switch_times and summary['mission_complete']
    total, per_node = _totals(out / 'counts')
    (tmp_path / 'rejections.json').write_text(json.dumps({'total': total, 'nodes': per_node}))
    print('intruder sent', sent['sent'], 'in', sent['bursts'], 'bursts; rejected', dict(total))
    for reason in ('malformed', 'unauthenticated', 'bad_signature'):
        assert total[reason] > 0, (reason, total)
    assert total['stale'] + total['duplicate'] > 0, total  # genuine frames replayed
    # nothing got past authentication that the contract would have refused
    assert not {'length', 'non_finite', 'header', 'sender', 'content'} & set(total)
    assert '/recorder' in summary['rejections']
    assert 'authentication: HMAC-SHA256' in log
    # the per-run key stays with the run, private (for `replay verify --key`)
    assert (out / '.auth_key').stat().st_mode & 0o077 == 0


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_garbage_cannot_change_an_unauthenticated_inprocess_run(ros_context, tmp_path):
    """Without authentication: an intruder process sending only invalid, stale and far-future
    frames (never a forged valid one: that cannot be refused without a key) changes nothing,
    and the contract's and the protocol's checks name what they refused."""
    scenario = long_mission(tmp_path, dwell=3000)
    ref = simulate(load_scenario(scenario), 1)
    intr = _intruder('--scenario', str(scenario), '--no-forge', '--wait', '60', '--period',
                     '0.1')
    try:
        with system(ros_context, scenario, auth_key_file='') as sysm:
            assert not any(n.auth.enabled for n in sysm.nodes)
            sysm.run(timeout=90)
            res = sysm.recorder.result()
            total: Counter[str] = Counter()
            for n in sysm.nodes:
                total.update(n.rejections.counts)
    finally:
        rc_i, log_i = finish(intr, timeout=30)
    assert rc_i == 0, log_i
    assert res.mission_complete and res.switch_times == ref.switch_times
    assert_same_run(res.arrays, ref.arrays)
    print('rejected', dict(total))
    for reason in ('malformed', 'length', 'non_finite', 'header', 'sender', 'stale', 'future'):
        assert total[reason] > 0, (reason, total)
    assert topics.REJECTIONS == 'rejections'
