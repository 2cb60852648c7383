"""Issue 4: every run recorded to a rosbag2 MCAP bag, and replayed from it.

One seed run of scripts/launch.sh (module fixture) is shared by the round-trip, analyze, verify
and play tests; one more run is stopped with SIGTERM mid-mission.
"""

from __future__ import annotations

from collections.abc import Callable
import json
import math
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
import yaml

from dsn_bag import layout
from dsn_bag.errors import BagError
from dsn_bag.replay import ANALYZE_KEYS, LIVE_ONLY_KEYS
from dsn_core.cli import main as cli
from dsn_core.scenario import load_scenario
from dsn_core.simulate import load_trajectory
from dsn_msgs_py import codec
from dsn_msgs_py.messages import step_of, TYPES

from helpers import (
    assert_no_node_left,
    finish,
    launch,
    launch_during,
    MIXED,
    node_pids,
    PAPER,
    REPO,
    slow_task_1,
)

pytestmark = [pytest.mark.ros, pytest.mark.slow]


@pytest.fixture(scope='module')
def run(tmp_path_factory: pytest.TempPathFactory, ros_domain_id: int) -> Path:
    """A full seed run (paper.yaml, seed 1, tight bounds), recorded into ``run/bag``."""
    out = tmp_path_factory.mktemp('bag') / 'run'
    rc, log = finish(launch('--out', str(out), '--timeout', '150', '--domain-id',
                              str(ros_domain_id)), timeout=200)
    assert rc == 0, log
    assert 'none lost' in log, log
    # The bag was finalized because it held everything the nodes said they sent.
    assert 'bag: finalized after' not in (out / 'logs' / 'recorder.log').read_text()
    return out


def _expected_topics(sc_path: Path) -> set[str]:
    return {layout.resolve(s.name, '') for s in layout.topic_specs(load_scenario(sc_path))}


@pytest.mark.timeout(240)
def test_every_sent_message_is_in_the_bag(run):
    summary = json.loads((run / 'summary.json').read_text())
    sent = summary['message_counts_sent']
    got = summary['bag_message_counts']
    assert set(got) == _expected_topics(PAPER)
    assert set(sent) <= set(got)  # every topic any node publishes is recorded ...
    # ... and every message (a topic may have no publisher, e.g. rejections in a clean run),
    # but for the nodes' wall-clock status, which goes on after the bag is closed.
    status = '/diagnostics'
    assert {k: n for k, n in sent.items() if n and k != status} == \
        {k: n for k, n in got.items() if n and k != status}
    assert summary['bag_lost'] == {}
    assert summary['bag_unrecorded_status'].get(status, 0) == sent[status] - got[status] >= 0
    assert got[status] >= 16  # every one of the 16 nodes reported at least once
    assert summary['bag_messages_total'] > 30000
    # The collector's own counts agree with the bag's on the topics it subscribes.
    for topic, n in summary['message_counts'].items():
        assert got['/' + topic] == n, topic


@pytest.mark.timeout(240)
def test_bag_opens_with_rosbags_anyreader(run):
    summary = json.loads((run / 'summary.json').read_text())
    with AnyReader([run / 'bag']) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert set(conns) == _expected_topics(PAPER)
        assert {c.topic: c.msgcount for c in reader.connections} == \
            summary['bag_message_counts']
        assert conns['/clock'].msgtype == 'rosgraph_msgs/msg/Clock'
        assert conns['/control'].msgtype == 'dsn_interfaces/msg/Control'
        assert conns['/diagnostics'].msgtype == 'diagnostic_msgs/msg/DiagnosticArray'
        assert not [c for c in conns.values() if 'Float64MultiArray' in c.msgtype]
        # The types come from the bag's own schemas (no type registration by this reader).
        assert 'float64[] x_hat' in conns['/report'].msgdef.data
        assert 'MSG: std_msgs/Header' in conns['/report'].msgdef.data
        qos = conns['/ready'].ext.offered_qos_profiles[0]
        assert qos.durability.name == 'TRANSIENT_LOCAL' and qos.history.name == 'KEEP_ALL'
        cons = conns['/sensor_1/consensus'].ext.offered_qos_profiles[0]
        assert cons.history.name == 'KEEP_ALL' and cons.reliability.name == 'RELIABLE'
        dt = load_scenario(PAPER).dt
        ts = []
        for conn, stamp, raw in reader.messages(connections=[conns['/ground_truth']]):
            msg = reader.deserialize(raw, conn.msgtype)
            assert stamp == round(msg.step * dt * 1e9)  # log time = step t * dt
            assert stamp == msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            assert len(msg.x) == 4 and len(msg.auth_tag) == 32
            ts.append(msg.step)
        assert ts == list(range(1, summary['steps'] + 1))
        assert reader.start_time == round(dt * 1e9)
    meta = yaml.safe_load((run / 'bag' / 'metadata.yaml').read_text())
    custom = meta['rosbag2_bagfile_information']['custom_data']
    assert custom[layout.META_SCENARIO_YAML] == PAPER.read_text()
    assert custom[layout.META_SEED] == '1' and custom[layout.META_FINISHED] == 'true'
    assert meta['rosbag2_bagfile_information']['storage_identifier'] == 'mcap'


@pytest.mark.timeout(240)
def test_bag_opens_with_the_mcap_reader_and_ros2_decoder(run):
    summary = json.loads((run / 'summary.json').read_text())
    mcaps = list((run / 'bag').glob('*.mcap'))
    assert len(mcaps) == 1
    counts: dict[str, int] = {}
    with open(mcaps[0], 'rb') as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        info = reader.get_summary()  # the summary section: written when the bag was closed
        assert info is not None and info.statistics.message_count == summary['bag_messages_total']
        assert {s.encoding for s in info.schemas.values()} == {'ros2msg'}
        assert {c.message_encoding for c in info.channels.values()} == {'cdr'}
        for _, channel, message, decoded in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == '/clock':
                assert decoded.clock.sec * 10**9 + decoded.clock.nanosec == message.log_time
            elif channel.topic == '/mission_end':
                assert decoded.mission_complete and decoded.steps == summary['steps']
            elif channel.topic == '/trigger_status':
                assert decoded.step * 10**7 == message.log_time and decoded.f >= 0
            elif channel.topic in ('/estimate/odometry', '/ground_truth/odometry', '/path'):
                stamp = decoded.header.stamp
                assert decoded.header.frame_id == 'map'
                assert stamp.sec * 10**9 + stamp.nanosec == message.log_time
            elif channel.topic == '/markers':
                assert {m.header.frame_id for m in decoded.markers} == {'map'}
    assert counts == {k: n for k, n in summary['bag_message_counts'].items() if n}


@pytest.mark.timeout(240)
def test_standard_outputs_are_in_the_bag_with_their_counts(run):
    """Issue 12: the estimate and the truth as nav_msgs/Odometry every step, the markers and
    the path throttled by simulated steps, every one recorded (sent == recorded)."""
    from dsn_msgs_py import views

    summary = json.loads((run / 'summary.json').read_text())
    sent, got = summary['message_counts_sent'], summary['bag_message_counts']
    sc = load_scenario(PAPER)
    steps = summary['steps']
    with AnyReader([run / 'bag']) as reader:
        conns = {c.topic: c for c in reader.connections}

        def read(topic):
            return [(stamp, reader.deserialize(raw, conns[topic].msgtype))
                    for _, stamp, raw in reader.messages(connections=[conns[topic]])]
        trig = {m.step: m for _, m in read('/trigger_status')}
        truth = {m.step: m for _, m in read('/ground_truth')}
        odom, true_odom = read('/estimate/odometry'), read('/ground_truth/odometry')
        markers, path = read('/markers'), read('/path')
    every = views.view_every(sc.dt)
    due = [t for t, d in sorted(trig.items()) if views.view_due(
        t, every, switch=d.eta_next != d.eta, last=d.mission_complete)]
    assert len(odom) == len(trig) == steps and len(true_odom) == len(truth)
    assert len(markers) == len(path) == len(due) and len(due) > steps // every
    for topic in ('/estimate/odometry', '/ground_truth/odometry', '/markers', '/path'):
        assert sent[topic] == got[topic] > 0, topic
    dt_ns = round(sc.dt * 1e9)
    for stamp, o in odom:
        t = stamp // dt_ns
        assert o.header.frame_id == 'map' and o.child_frame_id == 'base_link'
        assert stamp == o.header.stamp.sec * 10**9 + o.header.stamp.nanosec == t * dt_ns
        h_e = trig[t].h_e  # the exact value; the covariance carries its square
        assert o.pose.covariance[0] == o.pose.covariance[7] == h_e * h_e
    for stamp, o in true_odom:
        x = truth[stamp // dt_ns].x
        assert (o.pose.pose.position.x, o.pose.pose.position.y) == (x[0], x[2])
        assert not o.pose.covariance.any()
    assert [s // dt_ns for s, _ in markers] == [s // dt_ns for s, _ in path] == due
    n = len(sc.tasks)
    for (_, ma), t in zip(markers, due, strict=True):
        assert len(ma.markers) == n + 2
        lit = [m.id for m in ma.markers[:n] if m.color.g > 0.7]
        assert lit == [trig[t].eta_next]  # the task in force after step t
        assert ma.markers[n].scale.x == pytest.approx(2 * trig[t].h_e)
    last = path[-1][1]
    assert len(last.poses) == min(len(due), views.PATH_MAX_POSES)
    ts = [p.header.stamp.sec * 10**9 + p.header.stamp.nanosec for p in last.poses]
    assert ts == [t * dt_ns for t in due[-len(ts):]]


@pytest.mark.timeout(240)
def test_analyze_reproduces_the_live_summary_and_trajectory(run, tmp_path, capsys):
    out = tmp_path / 'analyze'
    assert cli(['replay', 'analyze', str(run / 'bag'), '--out', str(out)]) == 0
    live = json.loads((run / 'summary.json').read_text())
    got = json.loads((out / 'summary.json').read_text())
    assert set(got) - set(ANALYZE_KEYS) == set(live) - set(LIVE_ONLY_KEYS)
    for k in set(got) - set(ANALYZE_KEYS):
        assert got[k] == live[k], k
    a = load_trajectory(out / 'trajectory.npz')
    b = load_trajectory(run / 'trajectory.npz')
    assert set(a) == set(b)
    for k in b:  # byte for byte (NaN of inactive sensors included)
        assert a[k].dtype == b[k].dtype and a[k].tobytes() == b[k].tobytes(), k
    assert 'switches at [407, 626, 1033]' in capsys.readouterr().out
    for name in ('errors.png', 'trajectory.png', 'trigger.png'):   # the live run's figures too
        assert (run / name).read_bytes()[:8] == (out / name).read_bytes()[:8] == PNG, name


PNG = b'\x89PNG\r\n\x1a\n'


@pytest.mark.timeout(240)
def test_info_lists_topics_counts_span_scenario_and_seed(run, capsys):
    assert cli(['replay', 'info', str(run / 'bag'), '--json']) == 0
    rep = json.loads(capsys.readouterr().out)
    summary = json.loads((run / 'summary.json').read_text())
    assert rep['scenario'] == 'paper' and rep['seed'] == 1 and rep['bounds'] == 'tight'
    assert rep['messages'] == summary['bag_messages_total']
    assert {t['topic']: t['count'] for t in rep['topics']} == summary['bag_message_counts']
    types = {t['topic']: t['type'] for t in rep['topics']}
    assert types['/estimate/odometry'] == types['/ground_truth/odometry'] \
        == 'nav_msgs/msg/Odometry'
    assert types['/markers'] == 'visualization_msgs/msg/MarkerArray'
    assert types['/path'] == 'nav_msgs/msg/Path'
    assert rep['sim_time']['first_step'] == 1
    assert rep['sim_time']['last_step'] == summary['steps']
    assert cli(['replay', 'info', str(run / 'bag')]) == 0
    assert 'seed 1' in capsys.readouterr().out


def test_replay_bad_bag_path_is_one_line_exit_2(tmp_path, capsys):
    for bad in (tmp_path / 'missing', tmp_path):
        assert cli(['replay', 'verify', str(bad)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith('dsn-nav: error:'), err


@pytest.mark.timeout(240)
def test_verify_passes_on_the_clean_bag(run, capsys):
    assert cli(['replay', 'verify', str(run / 'bag')]) == 0
    out = capsys.readouterr().out
    assert out.startswith('verify: OK') and 'switches at [407, 626, 1033]' in out
    assert 'tags not checked' in out
    # launch.sh gives every node one BLAS thread; the bag says so, and verify used it.
    assert 'recomputed with 1 BLAS thread(s), as the run' in out, out
    key = run / '.auth_key'
    assert key.stat().st_mode & 0o077 == 0
    assert cli(['replay', 'verify', str(run / 'bag'), '--key', str(key)]) == 0
    out = capsys.readouterr().out
    n = json.loads((run / 'summary.json').read_text())['bag_messages_total']
    tags = int(out.split('; ')[-1].split()[0])
    assert out.rstrip().endswith('authentication tags verify') and 30000 < tags < n


def test_verify_key_errors_are_one_line_exit_2(run, tmp_path, capsys):
    open_key = tmp_path / 'key'
    open_key.write_bytes(b'k' * 32)
    open_key.chmod(0o644)
    for bad in (tmp_path / 'missing', open_key):
        assert cli(['replay', 'verify', str(run / 'bag'), '--key', str(bad)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith('dsn-nav: error: --key'), err
    other = tmp_path / 'other'
    other.write_bytes(b'k' * 32)
    other.chmod(0o600)
    assert cli(['replay', 'verify', str(run / 'bag'), '--key', str(other)]) == 1
    err = capsys.readouterr().err
    assert 'authentication tag (bad_signature)' in err and 't=1' in err


#: ``edit(topic, stamp, raw)`` -> the (topic, raw) frames to write at that stamp instead.
_Edit = Callable[[str, int, bytes], list[tuple[str, bytes]]]


def _copy_bag(src: Path, dst: Path, edit: _Edit) -> None:
    """Copy bag ``src`` to ``dst`` (metadata, connections and every frame as they are) with
    each message replaced by what ``edit`` returns for it."""
    meta = yaml.safe_load((src / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    with Reader(src) as rd, Writer(dst, version=Writer.VERSION_LATEST,
                                   storage_plugin=StoragePlugin.MCAP) as wr:
        for k, v in meta['custom_data'].items():
            wr.set_custom_data(k, v)
        conns = {c.topic: wr.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data,
                                            rihs01=c.digest,
                                            offered_qos_profiles=c.ext.offered_qos_profiles)
                 for c in rd.connections}
        for conn, stamp, raw in rd.messages():
            for topic, frame in edit(conn.topic, stamp, raw):
                wr.write(conns[topic], stamp, frame)


def _copy_with_one_estimate_altered(src: Path, dst: Path, topic: str, t: int) -> None:
    """Copy bag ``src`` to ``dst`` with the first state component of ``topic``'s estimate of
    step ``t`` moved by one ulp (everything else, metadata and the frame's tag included,
    unchanged)."""
    altered = []

    def edit(name: str, _stamp: int, raw: bytes) -> list[tuple[str, bytes]]:
        if name == topic and step_of('estimate', raw) == t:
            buf = bytearray(raw)
            n = load_scenario(PAPER).n
            off = codec.codec(TYPES['estimate'], (0, n, 0)).offsets['x_hat']
            x0 = np.frombuffer(bytes(buf[off:off + 8]), '<f8')[0]
            buf[off:off + 8] = np.nextafter(x0, np.inf).astype('<f8').tobytes()
            raw = bytes(buf)
            altered.append(name)
        return [(name, raw)]
    _copy_bag(src, dst, edit)
    assert len(altered) == 1


def _copy_with_reconfigurations(src: Path, dst: Path, frames: list[bytes], t: int) -> None:
    """Copy bag ``src`` to ``dst`` with ``frames`` added on the reconfiguration topic at step
    ``t``'s time (everything else unchanged)."""
    at = layout.step_time_ns(t, load_scenario(PAPER).dt)
    added = []

    def edit(name: str, stamp: int, raw: bytes) -> list[tuple[str, bytes]]:
        if added or stamp < at:
            return [(name, raw)]
        added.append(stamp)
        return [('/reconfiguration', f) for f in frames] + [(name, raw)]
    _copy_bag(src, dst, edit)
    assert added


@pytest.mark.timeout(240)
def test_verify_recomputes_with_the_blas_threads_the_bag_records(run, tmp_path, capsys):
    """From ~200-row products on the BLAS thread count sets the last bits, so verify runs
    with the run's count (here a bag that says 3 threads) and then restores its own."""
    from dsn_bag.replay import verify
    from dsn_core import blas
    own = blas.threads()
    assert own is not None                      # the numpy wheel's OpenBLAS
    meta = yaml.safe_load((run / 'bag' / 'metadata.yaml').read_text())
    assert meta['rosbag2_bagfile_information']['custom_data'][layout.META_BLAS_THREADS] == '1'

    def three(src: Path, dst: Path) -> None:
        _copy_bag(src, dst, lambda name, _stamp, raw: [(name, raw)])
        f = dst / 'metadata.yaml'
        doc = yaml.safe_load(f.read_text())
        doc['rosbag2_bagfile_information']['custom_data'][layout.META_BLAS_THREADS] = '3'
        f.write_text(yaml.safe_dump(doc))
    three(run / 'bag', tmp_path / 'three')
    rep = verify(tmp_path / 'three')
    assert (rep.blas_threads, rep.run_blas_threads) == (3, 3)
    assert blas.threads() == own


@pytest.mark.timeout(240)
def test_verify_takes_a_probe_that_found_every_member_alive_for_no_fault(run, tmp_path,
                                                                         capsys):
    """Under load the robot's round timeout halts the network and every member answers: the
    run goes on unchanged (seen on the 25-ring as 28 processes). Its halt and go are not a
    crash fault, and verify checks the run; a reconfiguration that names a dead sensor is."""
    from dsn_msgs_py.messages import ReconfigMessage
    members = (1, 2, 3, 4)

    def rc(phase: str, dead: tuple[int, ...] = (), gen: int = 0) -> bytes:
        go = phase == 'go'      # as the robot sends them: a go has every member's answer
        return ReconfigMessage(t=300, eta=1, gen=gen, phase=phase, seq=1,
                               reporting=members[0] if go else 0,
                               members=members if phase != 'stop' else (), dead=dead,
                               redo=299 if go else 0,
                               progress=tuple((i, 300) for i in members) if go else ()
                               ).encode()
    probe = tmp_path / 'probe'
    _copy_with_reconfigurations(run / 'bag', probe, [rc('halt'), rc('go')], 300)
    assert cli(['replay', 'verify', str(probe)]) == 0
    out = capsys.readouterr().out
    assert out.startswith('verify: OK') and 'switches at [407, 626, 1033]' in out
    assert '2 halt/go messages of round-timeout probes that found every member alive' in out
    for frames in ([rc('halt', dead=(2,))], [rc('halt'), rc('go', gen=1)], [rc('stop')]):
        fault = tmp_path / f'fault{len(list(tmp_path.iterdir()))}'
        _copy_with_reconfigurations(run / 'bag', fault, frames, 300)
        assert cli(['replay', 'verify', str(fault)]) == 1
        assert 'fault-free runs only' in capsys.readouterr().err


@pytest.mark.timeout(240)
def test_verify_fails_on_a_bag_with_one_estimate_altered(run, tmp_path, capsys):
    bad = tmp_path / 'altered'
    _copy_with_one_estimate_altered(run / 'bag', bad, '/sensor_6/estimate', 500)
    assert cli(['replay', 'verify', str(bad)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'first difference: sensor_6/estimate t=500' in err[0], err
    assert '(epoch, x_hat)' in err[0]
    # With the key, the tag names it first: the frame was changed after it was sealed.
    assert cli(['replay', 'verify', str(bad), '--key', str(run / '.auth_key')]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'first difference: sensor_6/estimate t=500: authentication ' \
        'tag (bad_signature)' in err[0], err


@pytest.mark.timeout(120)
def test_play_delivers_every_message_in_order(run, ros_context):
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock

    from dsn_bag.reader import RunBag
    from dsn_bag.recorder import reader_qos
    from dsn_msgs_py import topics as tp
    from dsn_runtime.runtime import make_executor

    bag = run / 'bag'
    played = ['/ground_truth', '/control', '/task', '/sensor_5/consensus', '/sensor_5/estimate',
              '/estimate/odometry', '/markers', '/path']
    want: dict[str, list[bytes]] = {t: [] for t in played}
    with RunBag(bag) as rb:
        for topic, _, _, raw in rb.messages_in_file_order():
            if topic in want:
                want[topic].append(bytes(raw))
    got: dict[str, list[bytes]] = {t: [] for t in played}
    clock: list[int] = []
    node = Node('play_listener', context=ros_context)
    ex = make_executor(context=ros_context)
    proc = None
    try:
        for t in played:
            kind = tp.kind_of_topic(t)
            node.create_subscription(tp.TYPES[kind], t,
                                     lambda raw, t=t: got[t].append(raw),
                                     reader_qos(tp.QOS[kind]), raw=True)
        node.create_subscription(Clock, '/clock', lambda c: clock.append(
            c.clock.sec * 10**9 + c.clock.nanosec), 10)
        ex.add_node(node)
        proc = subprocess.Popen([sys.executable, '-m', 'dsn_core.cli', 'replay', 'play',
                                 str(bag), '--rate', '20', '--wait', '30', '--topics', *played],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        deadline = time.monotonic() + 90
        while proc.poll() is None or any(len(got[t]) < len(want[t]) for t in played):
            assert time.monotonic() < deadline, {t: (len(got[t]), len(want[t])) for t in played}
            ex.spin_once(timeout_sec=0.1)
            if proc.poll() is not None and proc.returncode != 0:
                break
        out = proc.communicate(timeout=30)[0]
        assert proc.returncode == 0, out
        for _ in range(5):
            ex.spin_once(timeout_sec=0.05)
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait()
        ex.remove_node(node)
        node.destroy_node()
        ex.shutdown(timeout_sec=1.0)
    for t in played:
        assert got[t] == want[t], t  # every message, byte for byte, in the recorded order
    assert clock == sorted(clock) and len(clock) > 0  # sim time moves forward only


@pytest.mark.timeout(120)
def test_sigterm_mid_mission_leaves_a_finalized_bag(tmp_path, ros_domain_id, capsys):
    out = tmp_path / 'run'
    # paper bounds never fire: the run would go on to the horizon.
    rc, log = launch_during(out, lambda proc: proc.send_signal(signal.SIGTERM), '--bounds',
                            'paper', '--scenario', str(MIXED), '--domain-id', str(ros_domain_id),
                            after=1.5, timeout=60)
    assert rc == 143, log
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['run_finished'] is False and summary['steps'] > 0
    with AnyReader([out / 'bag']) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert set(counts) == _expected_topics(MIXED)
    assert counts == summary['bag_message_counts']
    assert counts['/control'] >= summary['steps'] > 0
    meta = yaml.safe_load((out / 'bag' / 'metadata.yaml').read_text())
    assert meta['rosbag2_bagfile_information']['custom_data'][layout.META_FINISHED] == 'false'
    # What was recorded up to the stop is still the core's run, message for message.
    assert cli(['replay', 'verify', str(out / 'bag')]) == 0
    assert 'the bag ends mid-run' in capsys.readouterr().out


@pytest.mark.timeout(420)
def test_a_recorder_stopped_mid_run_still_records_every_message(tmp_path, ros_domain_id,
                                                               capsys):
    """A recorder SIGSTOPped for 11 s of a 12-sensor ring (L = 17, ~97 000 messages) misses
    what overflows its socket; those samples come again only at the writers' heartbeats,
    seconds apart, often after the run is over. The bag waits for every message the nodes
    report to have sent (dsn_msgs_py.status) instead of for a 0.3 s pause: nothing is lost
    and the bag verifies. (It lost up to 16 000 consensus values in about half such runs.)"""
    ring = tmp_path / 'ring12.yaml'
    assert cli(['generate', '--out', str(ring), '--sensors', '12', '--L', '17',
                '--no-verify']) == 0
    out = tmp_path / 'run'

    def pause(_proc: object) -> None:
        pid = node_pids(out)['recorder']
        os.kill(pid, signal.SIGSTOP)
        try:
            time.sleep(11.0)
        finally:
            os.kill(pid, signal.SIGCONT)
    rc, log = launch_during(out, pause, '--scenario', str(ring), '--timeout', '300',
                            '--domain-id', str(ros_domain_id), timeout=330)
    assert rc == 0, log
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['mission_complete'] is True
    assert summary['bag_lost'] == {}, summary['bag_lost']
    assert 'none lost' in log, log
    assert 'bag: finalized after' not in (out / 'logs' / 'recorder.log').read_text()
    capsys.readouterr()
    assert cli(['replay', 'verify', str(out / 'bag')]) == 0, capsys.readouterr().out


#: Foxglove's TypeScript readers (tools/foxglove_check), installed by scripts/setup.sh.
FOXGLOVE_CHECK = REPO / 'tools' / 'foxglove_check' / 'read_bag.mjs'
FOXGLOVE_MODULES = REPO / '.venv' / 'foxglove_check' / 'node_modules'


@pytest.mark.timeout(240)
def test_bag_opens_with_foxglove_typescript_readers(run):
    """What Foxglove Studio uses: @mcap/core reads the file, @foxglove/rosmsg parses each
    channel's ros2msg schema, @foxglove/rosmsg2-serialization decodes every message's CDR."""
    summary = json.loads((run / 'summary.json').read_text())
    mcaps = list((run / 'bag').glob('*.mcap'))
    assert len(mcaps) == 1
    assert (FOXGLOVE_MODULES / '@mcap' / 'core').is_dir(), 'run scripts/setup.sh'
    proc = subprocess.run(['node', str(FOXGLOVE_CHECK), str(mcaps[0])], capture_output=True,
                          text=True, timeout=120, cwd=REPO,
                          env={**os.environ, 'NODE_PATH': str(FOXGLOVE_MODULES)})
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert len(lines) == 1, proc.stdout[:2000]
    rep = json.loads(lines[0])
    assert rep['messages'] == summary['bag_messages_total']
    assert rep['topics'] == {k: n for k, n in summary['bag_message_counts'].items() if n}
    assert set(rep['schemas'].values()) == {'ros2msg'}
    assert {'rosgraph_msgs/msg/Clock', 'diagnostic_msgs/msg/DiagnosticArray',
            'dsn_interfaces/msg/Report', 'dsn_interfaces/msg/TriggerStatus'} <= set(rep['schemas'])
    samples = rep['samples']
    assert set(samples) == set(rep['topics'])
    dt_ns = round(load_scenario(PAPER).dt * 1e9)
    sec, nanosec = divmod(dt_ns, 10**9)
    step1 = {'sec': sec, 'nanosec': nanosec}  # the stamp of step 1: 0 s + 10 ms
    trig = samples['/trigger_status']
    assert trig['step'] == 1 and math.isfinite(trig['f']) and trig['f'] >= 0
    assert trig['header']['stamp'] == step1 == {'sec': 0, 'nanosec': 10_000_000}
    report = samples['/report']
    assert report['header']['stamp'] == step1 and report['step'] == 1
    assert len(report['x_hat']) == 4 and all(math.isfinite(v) for v in report['x_hat'])
    views = ('/estimate/odometry', '/ground_truth/odometry', '/markers', '/path')
    for topic, msg in samples.items():
        if topic not in ('/clock', '/diagnostics', *views):  # every dsn_interfaces message
            tag = msg['auth_tag']  # is sealed; the standard types carry no tag
            assert len(tag) == 32 and all(0 <= b <= 255 for b in tag), topic
    odom = samples['/estimate/odometry']
    assert odom['header']['frame_id'] == 'map' and odom['child_frame_id'] == 'base_link'
    assert odom['header']['stamp'] == step1 and len(odom['pose']['covariance']) == 36
    # The certified bound h_e of step 1 as the x, y covariance (h_e^2).
    assert odom['pose']['covariance'][0] == odom['pose']['covariance'][7] == trig['h_e'] ** 2
    truth = samples['/ground_truth/odometry']
    assert truth['header']['frame_id'] == 'map' and not any(truth['pose']['covariance'])
    assert truth['pose']['pose']['position']['x'] == samples['/ground_truth']['x'][0]
    markers = samples['/markers']['markers']
    assert len(markers) == len(load_scenario(PAPER).tasks) + 2
    assert {m['header']['frame_id'] for m in markers} == {'map'}
    assert markers[-1]['text'].startswith('task 1: network dsn1')
    path = samples['/path']
    assert path['header']['frame_id'] == 'map' and len(path['poses']) == 1
    assert samples['/ground_truth']['step'] == 1 and len(samples['/ground_truth']['x']) == 4
    end = samples['/mission_end']
    assert end['mission_complete'] is True and end['steps'] == summary['steps']
    clock = samples['/clock']['clock']
    ns = clock['sec'] * 10**9 + clock['nanosec']
    assert 0 <= clock['nanosec'] < 10**9 and ns % dt_ns == 0
    assert 1 <= ns // dt_ns <= summary['steps']
    status = samples['/diagnostics']['status']
    assert status and {'level', 'name', 'message', 'hardware_id', 'values'} <= set(status[0])


# The mission view (issue 12): the shipped Foxglove layout and its matplotlib render.

RUN_SCRIPT = REPO / 'tools' / 'foxglove_check' / 'run_script.mjs'


def test_shipped_foxglove_layout_is_generated_from_the_view():
    from dsn_bag import view
    shipped = REPO / view.LAYOUT_FILE
    assert shipped.read_text(encoding='utf-8') == view.layout_text(REPO), \
        'config/foxglove/dsn_nav.json is stale: run python -m dsn_bag.view'
    lay = json.loads(shipped.read_text(encoding='utf-8'))
    assert set(lay) == {'configById', 'globalVariables', 'userNodes', 'playbackConfig', 'layout'}

    def leaves(node):  # the panel ids of the mosaic tree
        return [node] if isinstance(node, str) else leaves(node['first']) + leaves(
            node['second'])
    assert sorted(leaves(lay['layout'])) == sorted(lay['configById'])
    [script] = lay['userNodes'].values()
    assert script['sourceCode'] == (REPO / view.SCRIPT_SOURCE).read_text(encoding='utf-8')


def test_foxglove_layout_names_only_topics_and_fields_of_the_bag(run):
    """Every 3D topic, plot series and state series of the layout is a topic of the seed
    bag whose type has that field (or the user script's output and its fields)."""
    from dsn_bag import view
    from dsn_bag.reader import RunBag
    from dsn_msgs_py import topics as tp
    lay = json.loads((REPO / view.LAYOUT_FILE).read_text(encoding='utf-8'))
    with RunBag(run / 'bag') as rb:
        in_bag = {t.name: t.count for t in rb.topics()}
    cfg = lay['configById']
    three_dee = cfg['3D!dsnmap']['topics']
    assert set(three_dee) == {'/markers', '/estimate/odometry', '/ground_truth/odometry', '/path'}
    paths = [p['value'] for k, c in cfg.items() if k.split('!')[0] in ('Plot', 'StateTransitions')
             for p in c['paths']]
    assert len(paths) == len(view.ERROR_PLOT.series) + len(view.TRIGGER_PLOT.series) + len(
        view.STATES)
    for topic in [*three_dee, cfg['DiagnosticSummary!dsndiag']['topicToRender']]:
        assert in_bag.get(topic, 0) > 0, topic
    for path in paths:
        topic, field = path.rsplit('.', 1)
        if topic == view.ERROR_TOPIC:
            assert field in ('error', 'bound'), path
            continue
        assert in_bag.get(topic, 0) > 0, path
        fields = tp.TYPES[tp.kind_of_topic(topic)].get_fields_and_field_types()
        assert field in fields, path


def test_layout_user_script_on_the_bag_equals_the_python_view(run):
    """The layout's user script, transpiled and run with Node on the bag as the app runs it,
    gives the estimate's error and bound of every step; they equal dsn_bag.view's, which equal
    ||D (x_hat_s - x)|| from the protocol's own report and ground truth, and the bound is the
    trigger's h_e; the error never exceeds the bound."""
    from dsn_bag import view
    from dsn_bag.reader import RunBag
    from dsn_msgs_py import messages as m
    mcap = next((run / 'bag').glob('*.mcap'))
    proc = subprocess.run(['node', str(RUN_SCRIPT), str(REPO / view.LAYOUT_FILE), str(mcap)],
                          capture_output=True, text=True, timeout=120, cwd=REPO,
                          env={**os.environ, 'NODE_PATH': str(FOXGLOVE_MODULES)})
    assert proc.returncode == 0, proc.stderr
    outs = [json.loads(line) for line in proc.stdout.splitlines()]
    assert {o['output'] for o in outs} == {view.ERROR_TOPIC}
    data = view.read_view(run / 'bag')
    summary = json.loads((run / 'summary.json').read_text())
    assert len(outs) == len(data.errors) == summary['steps']
    sc = load_scenario(PAPER)
    dt_ns = round(sc.dt * 1e9)
    reports: dict[int, np.ndarray] = {}
    truths: dict[int, np.ndarray] = {}
    trig: dict[int, m.TriggerStatus] = {}
    with RunBag(run / 'bag') as rb:
        for rel, _, raw in rb.messages(('report', 'ground_truth', 'trigger_status')):
            if rel == 'report':
                if m.kind_of(raw) == 'estimate':
                    e = m.Estimate.report_decoder(sc.n, frozenset(sc.sensor_ids))(raw)
                    reports[e.t] = e.xhat
            elif rel == 'ground_truth':
                g = m.GroundTruth.decode(raw, n=sc.n)
                truths[g.t] = g.x
            else:
                d = m.TriggerStatus.decode(raw, n=sc.n)
                trig[d.t] = d
    for o, s in zip(outs, data.errors, strict=True):
        msg = o['message']
        assert msg['stamp']['sec'] * 10**9 + msg['stamp']['nsec'] == s.stamp_ns
        assert msg['bound'] == s.bound  # both sqrt of the same double
        assert msg['error'] == pytest.approx(s.error, rel=1e-12, abs=1e-15)
        t = s.stamp_ns // dt_ns
        d = trig[t]
        D = sc.task(d.eta).D
        assert s.error == pytest.approx(float(np.linalg.norm(D @ (reports[t] - truths[t]))),
                                        rel=1e-9, abs=1e-12)
        assert s.bound == pytest.approx(d.h_e, rel=1e-15)
        assert s.error <= s.bound, t  # the certificate, as the view shows it


def test_analyze_figures_renders_the_mission_view(run, tmp_path, capsys):
    out = tmp_path / 'analyze'
    assert cli(['replay', 'analyze', str(run / 'bag'), '--out', str(out), '--figures']) == 0
    assert 'view.png' in capsys.readouterr().out
    png = (out / 'view.png').read_bytes()
    assert png[:8] == b'\x89PNG\r\n\x1a\n' and len(png) > 50_000
    from dsn_bag import view
    data = view.read_view(run / 'bag')
    sc = load_scenario(PAPER)
    # The targets drawn are the scenario's, read back from the markers topic alone.
    assert data.targets == {k.index: (float(k.center[0]), float(k.center[1]), k.radius)
                            for k in sc.tasks}
    assert len(data.estimate) == len(data.truth) == len(data.errors)


# ------------------------------------------------------------------------------------------
# A recoverable bag (issue 13, part 6): a recorder killed before it closed its bag.

def _small_bag(path: Path, steps: int = 60, *, flush_every: int = 7):
    """A RunBagWriter on the seed scenario's topics at ``path``, with ``steps`` steps of a
    clock and a diagnostics message each (unique payloads), flushed every ``flush_every``
    steps and left open (as a killed recorder leaves it). Returns the writer and the written
    ``(topic, log time, raw)`` in order."""
    from dsn_bag.writer import run_metadata, RunBagWriter
    from dsn_msgs_py.messages import clock_frame
    sc = load_scenario(PAPER)
    w = RunBagWriter(path, layout.topic_specs(sc), dt=sc.dt,
                     metadata=run_metadata(sc, seed=1, bounds='tight'))
    written = []
    for t in range(1, steps + 1):
        raw = clock_frame(t, sc.dt)
        written.append(('/clock', w.write('/clock', raw), raw))
        raw = b'\x00\x01\x00\x00' + f'status of step {t:04d} '.encode() * (t % 5 + 1)
        written.append(('/diagnostics', w.write('/diagnostics', raw), raw))
        if t % flush_every == 0:
            w.flush()
    return w, written


def _record_end(data: bytes, conn_id: int, stamp: int, raw: bytes) -> int:
    """Where the MCAP message record of ``raw`` ends in ``data`` (found by its bytes as the
    MCAP spec lays them out: opcode 0x05, length, channel id, sequence 0, log and publish
    time, data), -1 when it is not there whole."""
    body = (conn_id.to_bytes(2, 'little') + bytes(4) + stamp.to_bytes(8, 'little') * 2 + raw)
    rec = b'\x05' + len(body).to_bytes(8, 'little') + body
    at = data.find(rec)
    return -1 if at < 0 else at + len(rec)


def _cut_bag(src_dir: Path, data: bytes, cut: int, dst: Path) -> Path:
    """A copy of the open bag ``src_dir`` (its run file) with its MCAP file cut at ``cut``."""
    dst.mkdir()
    (dst / layout.RUN_FILE).write_bytes((src_dir / layout.RUN_FILE).read_bytes())
    (dst / f'{dst.name}.mcap').write_bytes(data[:cut])
    return dst


@pytest.mark.timeout(60)
def test_repair_run_file_is_written_at_open_and_removed_at_close(tmp_path):
    w, _ = _small_bag(tmp_path / 'bag', steps=3)
    bag = tmp_path / 'bag'
    assert sorted(p.name for p in bag.iterdir()) == ['bag.mcap', layout.RUN_FILE]
    assert layout.load_run_file(bag) == w.metadata  # the whole description, before any close
    assert layout.load_run_file(bag)[layout.META_SCENARIO_YAML] == PAPER.read_text()
    w.close()
    assert sorted(p.name for p in bag.iterdir()) == ['bag.mcap', 'metadata.yaml']


@pytest.mark.timeout(120)
def test_repair_keeps_exactly_the_complete_messages_at_any_cut(tmp_path):
    from dsn_bag.repair import salvage
    w, written = _small_bag(tmp_path / 'open')
    w.flush()
    data = (tmp_path / 'open' / 'open.mcap').read_bytes()  # what a SIGKILL now leaves
    ids = {name: i + 1 for i, name in enumerate(w.topics)}
    ends = [_record_end(data, ids[topic], stamp, raw) for topic, stamp, raw in written]
    assert all(e > 0 for e in ends) and ends == sorted(ends)
    # Cuts everywhere around every message record (mid-header, mid-data, at its end), and a
    # stride through the whole file (chunk headers, channel records, message indexes).
    cuts = sorted({c for e in ends for c in (e - 40, e - 9, e - 1, e, e + 1)
                   if 0 < c <= len(data)} | set(range(1, len(data) + 1, 53)))
    seen = set()
    for cut in cuts:
        mcap = tmp_path / 'cut.mcap'
        mcap.write_bytes(data[:cut])
        if cut < 8:
            with pytest.raises(BagError, match='not an MCAP file'):
                salvage(mcap)
            continue
        got = salvage(mcap)
        want = [(ids[tp], st, raw) for (tp, st, raw), e in zip(written, ends, strict=True)
                if e <= cut]
        assert got.messages == want, cut
        assert got.kept <= cut
        seen.add(len(want))
    assert len(seen) > len(written) // 2  # the cuts did fall between many messages


@pytest.mark.timeout(120)
def test_repair_rebuilds_a_finalized_bag_in_place(tmp_path, capsys):
    w, written = _small_bag(tmp_path / 'open')
    w.flush()
    data = (tmp_path / 'open' / 'open.mcap').read_bytes()
    # The same messages in a bag closed normally: the connections to compare with.
    ref_w, _ = _small_bag(tmp_path / 'ref')
    ref_w.close()
    ref = yaml.safe_load((tmp_path / 'ref' / 'metadata.yaml').read_text())
    ref = ref['rosbag2_bagfile_information']
    ids = {name: i + 1 for i, name in enumerate(w.topics)}
    ends = [_record_end(data, ids[tp], st, raw) for tp, st, raw in written]
    for k, cut in enumerate((ends[40] + 5, ends[-1], len(data))):  # mid-record, at an end
        bag = _cut_bag(tmp_path / 'open', data, cut, tmp_path / f'bag{k}')
        assert cli(['replay', 'info', str(bag)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and 'dsn-nav replay repair' in err[0], err
        assert cli(['replay', 'repair', str(bag)]) == 0
        out = capsys.readouterr().out
        want = [m for m, e in zip(written, ends, strict=True) if e <= cut]
        assert f'{len(want)} complete messages recovered' in out, out
        assert sorted(p.name for p in bag.iterdir()) == \
            [f'{bag.name}.mcap', f'{bag.name}.mcap.damaged', 'metadata.yaml']
        assert (bag / f'{bag.name}.mcap.damaged').read_bytes() == data[:cut]  # kept as it was
        meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
        custom = meta['custom_data']
        assert custom[layout.META_FINISHED] == 'false'
        assert custom[layout.META_REPAIRED] == 'true'
        assert custom[layout.META_RECOVERED] == str(len(want))
        assert {k: v for k, v in custom.items()
                if k not in (layout.META_REPAIRED, layout.META_RECOVERED)} == w.metadata
        # The same connections as the normally closed bag: topic, type, format, QoS, hash.
        assert [t['topic_metadata'] for t in meta['topics_with_message_count']] == \
            [t['topic_metadata'] for t in ref['topics_with_message_count']]
        # Every recovered message, in order, with its log time (an independent reader, via
        # the new summary section), and the schemas are the original ones.
        with open(bag / f'{bag.name}.mcap', 'rb') as fh:
            reader = make_reader(fh)
            summary = reader.get_summary()
            assert summary is not None and summary.statistics.message_count == len(want)
            got = [(ch.topic, msg.log_time, msg.data)
                   for _, ch, msg in reader.iter_messages(log_time_order=False)]
        assert got == want
        with AnyReader([bag]) as reader, AnyReader([tmp_path / 'ref']) as ref_reader:
            assert [(c.topic, c.msgtype, c.msgdef.data, c.digest) for c in reader.connections] \
                == [(c.topic, c.msgtype, c.msgdef.data, c.digest)
                    for c in ref_reader.connections]
        assert cli(['replay', 'info', str(bag), '--json']) == 0
        rep = json.loads(capsys.readouterr().out)
        assert rep['repaired'] is True and rep['run_finished'] is False
        assert rep['messages'] == len(want)
        # A repaired bag is finalized: a second repair leaves it alone.
        before = (bag / f'{bag.name}.mcap').read_bytes()
        assert cli(['replay', 'repair', str(bag)]) == 0
        assert 'already finalized' in capsys.readouterr().out
        assert (bag / f'{bag.name}.mcap').read_bytes() == before


@pytest.mark.timeout(60)
def test_repair_out_leaves_the_damaged_bag_alone(tmp_path, capsys):
    w, written = _small_bag(tmp_path / 'open')
    w.flush()
    data = (tmp_path / 'open' / 'open.mcap').read_bytes()
    topic, stamp, raw = written[-1]
    end = _record_end(data, w.topics.index(topic) + 1, stamp, raw)
    bag = _cut_bag(tmp_path / 'open', data, end - 3, tmp_path / 'bag')  # the last one cut
    before = {p.name: p.read_bytes() for p in bag.iterdir()}
    out = tmp_path / 'fixed'
    assert cli(['replay', 'repair', str(bag), '--out', str(out)]) == 0
    assert f'{len(written) - 1} complete messages recovered' in capsys.readouterr().out
    assert {p.name: p.read_bytes() for p in bag.iterdir()} == before
    with AnyReader([out]) as reader:
        assert sum(c.msgcount for c in reader.connections) == len(written) - 1
    assert cli(['replay', 'repair', str(bag), '--out', str(out)]) == 2  # exists: not replaced
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith('dsn-nav: error:'), err


@pytest.mark.timeout(60)
def test_repair_bad_input_is_one_line_exit_2(tmp_path, capsys):
    w, _ = _small_bag(tmp_path / 'open', steps=3)
    w.flush()
    no_run_file = tmp_path / 'no_run_file'
    no_run_file.mkdir()
    (no_run_file / 'x.mcap').write_bytes((tmp_path / 'open' / 'open.mcap').read_bytes())
    not_mcap = _cut_bag(tmp_path / 'open', b'not an mcap file at all', 20, tmp_path / 'not_mcap')
    header_only = _cut_bag(tmp_path / 'open', (tmp_path / 'open' / 'open.mcap').read_bytes(),
                           30, tmp_path / 'header_only')
    other = tmp_path / 'other'  # a finalized rosbag2 bag, not a dsn_nav one
    with Writer(other, version=Writer.VERSION_LATEST, storage_plugin=StoragePlugin.MCAP):
        pass
    (tmp_path / 'empty').mkdir()
    for bad, why in ((tmp_path / 'missing', 'not a bag directory'),
                     (tmp_path / 'open' / 'open.mcap', 'not a bag directory'),
                     (tmp_path / 'empty', layout.RUN_FILE),
                     (no_run_file, layout.RUN_FILE),
                     (not_mcap, 'not an MCAP file'),
                     (header_only, 'nothing to recover'),
                     (other, 'not a dsn_nav run bag')):
        assert cli(['replay', 'repair', str(bad)]) == 2, bad
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith('dsn-nav: error:') and why in err[0], err


#: A recorder's writer in a process of its own: PAPER's topics, 40 clock messages, a flush, a
#: line saying how many it flushed, then messages never flushed until it is killed.
_KILLED_WRITER = """
import sys
import time
from dsn_bag import layout
from dsn_bag.writer import run_metadata, RunBagWriter
from dsn_core.scenario import load_scenario
from dsn_msgs_py.messages import clock_frame
sc = load_scenario(sys.argv[2])
w = RunBagWriter(sys.argv[1], layout.topic_specs(sc), dt=sc.dt,
                 metadata=run_metadata(sc, seed=1, bounds='tight'))
for t in range(1, 41):
    w.write('/clock', clock_frame(t, sc.dt))
w.flush()
print(40, flush=True)
for t in range(10**6):
    w.write('/diagnostics', b'\\x00\\x01\\x00\\x00' + f'late {t}'.encode())
    if t == 100:
        print('late', flush=True)
    time.sleep(0.001)
"""


@pytest.mark.timeout(120)
def test_repair_a_sigkilled_writer_loses_nothing_it_flushed(tmp_path, capsys):
    bag = tmp_path / 'bag'
    proc = subprocess.Popen([sys.executable, '-c', _KILLED_WRITER, str(bag), str(PAPER)],
                            stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        flushed = int(proc.stdout.readline())
        assert proc.stdout.readline().strip() == 'late'
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert not (bag / 'metadata.yaml').exists()
    assert cli(['replay', 'repair', str(bag)]) == 0
    capsys.readouterr()
    with AnyReader([bag]) as reader:
        total = sum(c.msgcount for c in reader.connections)
    # Everything flushed is there (far less than 1 MiB: without the flush it would all have
    # been in the writer's memory, and lost); the later messages were never flushed.
    assert flushed == 40 and total >= flushed


@pytest.mark.timeout(240)
def test_repair_a_bag_whose_recorder_was_sigkilled_mid_run(tmp_path, ros_domain_id, capsys):
    out = tmp_path / 'run'
    # 1 s into the run, in task 1 on any machine (slow_task_1).
    rc, log = launch_during(out, lambda _: os.kill(node_pids(out)['recorder'], signal.SIGKILL),
                            *slow_task_1(), '--timeout', '150', '--domain-id',
                            str(ros_domain_id), after=1.0, timeout=90)
    nodes = node_pids(out)
    assert rc == 1 and 'the recorder exited with status 137' in log, log
    assert_no_node_left(nodes)
    bag = out / 'bag'
    assert sorted(p.name for p in bag.iterdir()) == ['bag.mcap', layout.RUN_FILE]
    assert cli(['replay', 'repair', str(bag)]) == 0
    said = capsys.readouterr().out
    assert 'complete messages recovered' in said, said
    assert cli(['replay', 'info', str(bag), '--json']) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep['repaired'] is True and rep['run_finished'] is False
    assert rep['scenario'] == 'paper' and rep['seed'] == 1
    assert set(t['topic'] for t in rep['topics']) == _expected_topics(PAPER)
    last = rep['sim_time']['last_step']
    assert 10 < last < 1033  # killed mid-run: before the last switch of the seed run
    # What was recorded up to the kill is the core's run, message for message.
    assert cli(['replay', 'verify', str(bag), '--key', str(out / '.auth_key')]) == 0
    said = capsys.readouterr().out
    assert said.startswith('verify: OK') and 'the bag ends mid-run' in said, said
    steps = int(said.split(' over ')[1].split()[0])
    assert last - 5 <= steps <= last, (steps, last)  # every step the bag holds, all but the last


def test_the_bag_records_the_window_of_a_run_with_receipts(tmp_path):
    """launch.sh --window: the bound's window K is in the bag, so replay verify recomputes
    the bound with it; a bag that does not say (lossless, or older) has the default."""
    from dsn_bag.reader import RunBag
    from dsn_bag.writer import run_metadata, RunBagWriter
    from dsn_core.bounds import DEFAULT_WINDOW
    from dsn_msgs_py.messages import clock_frame
    sc = load_scenario(PAPER)
    for name, window, want in (('with', 30, 30), ('without', None, DEFAULT_WINDOW)):
        meta = run_metadata(sc, seed=1, bounds='tight', window=window)
        assert (layout.META_WINDOW in meta) == (window is not None)
        w = RunBagWriter(tmp_path / name, layout.topic_specs(sc), dt=sc.dt, metadata=meta)
        w.write('/clock', clock_frame(1, sc.dt))
        w.close()
        with RunBag(tmp_path / name) as rb:
            assert rb.window == want, name


@pytest.mark.parametrize(('x', 'diverged_at', 'want'), [
    (np.zeros(4), None, None),
    (np.zeros(4), 5, 'stopped at step 5 as diverged, but its states recomputed there are finite'),
    (None, 5, 'x(t) is not recorded'),
    (np.full(4, 1e200), None, 'is not finite, but the run went on'),
    (np.full(4, 1e200), 7, 'but the run was stopped at step 7'),
    (np.full(4, 1e200), 5,
     'step 5: the norm of the true state x is not finite (the run diverged)'),
], ids=['finite', 'finite-but-stopped', 'no-truth', 'went-on', 'other-step', 'stopped-here'])
def test_verify_holds_a_diverged_stop_to_the_cores_rule(x, diverged_at, want):
    """replay verify recomputes simulate's finiteness check at each step (recorded x(t), the
    recomputed estimates) and holds the recorder's stop (the bag's diverged_at) to it."""
    from types import SimpleNamespace

    from dsn_bag.errors import VerifyError
    from dsn_bag.replay import _diverged
    rec = SimpleNamespace(truth={} if x is None else {5: x}, diverged_at=diverged_at)
    sensors = {1: SimpleNamespace(xhat=np.zeros(4))}
    if want is None or want.startswith('step 5:'):
        assert _diverged(rec, 5, [1], sensors) == want
    else:
        with pytest.raises(VerifyError, match=re.escape(want)):
            _diverged(rec, 5, [1], sensors)
