"""One run over several hosts (issue 14): placement, hosts emulated by network namespaces, and
``launch.sh --hosts`` end to end — bit for bit ``simulate`` with multicast and with static
peers, a host's link down mid-task, an intruder with a key of its own on another host, and real
time with packet loss on one link.

The namespace tests need root and ``ip netns``; where they are not available they are skipped
with a warning that says so (on this machine and in CI they are available)."""

from __future__ import annotations

import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import textwrap
import uuid
import warnings

import numpy as np
import pytest
from test_intruder import _intruder, _totals
from test_ros_faults import _same_as_simulate
from test_ros_realtime import _assert_reproduced, _pattern
from test_ros_system import assert_same_run
import yaml

from dsn_bag.reader import RunBag
from dsn_bag.replay import analyze
from dsn_core.scenario import load_scenario
from dsn_core.simulate import load_trajectory, simulate
from dsn_system.hosts import (
    EmulatedHosts,
    HostsError,
    load_placement,
    loss_filter,
    NETNS_DIR,
    run_namespaces,
    spread,
)

from helpers import (
    assert_no_node_left,
    finish,
    launch,
    launch_during,
    long_mission,
    node_pids,
    PAPER,
    slow_task_1,
)

SEED_NODES = ['recorder', *(f'sensor_{i}' for i in range(1, 13)), 'robot', 'plant']
SEED_NETWORKS = [[1, 2, 3, 4], [5, 6, 7, 8], [9, 10, 11, 12]]


def _netns_unavailable() -> str:
    """Why network namespaces cannot be used here ('' if they can)."""
    if os.geteuid() != 0:
        return 'not root'
    name = f'dsn-probe{os.getpid()}'
    done = subprocess.run(['ip', 'netns', 'add', name], capture_output=True, text=True,
                          check=False)
    if done.returncode:
        return f'ip netns add failed: {done.stderr.strip()}'
    subprocess.run(['ip', 'netns', 'del', name], capture_output=True, check=False)
    return ''


@pytest.fixture(scope='module')
def netns() -> None:
    """Skip, loudly, where network namespaces are unavailable."""
    why = _netns_unavailable()
    if why:
        msg = f'NETWORK NAMESPACES UNAVAILABLE ({why}): the emulated-host tests did not run'
        warnings.warn(msg, stacklevel=1)
        pytest.skip(msg)


def _namespaces(prefix: str) -> list[str]:
    """The namespaces whose names start with ``prefix`` (a run whose id is not known yet)."""
    return sorted(p.name for p in NETNS_DIR.iterdir() if p.name.startswith(prefix)) if \
        NETNS_DIR.is_dir() else []


# -- placement ----------------------------------------------------------------------------------

def test_five_hosts_put_each_network_the_robot_and_the_plant_on_a_host_of_their_own():
    placed = spread(SEED_NODES, SEED_NETWORKS, 5)
    assert placed.hosts == ('host1', 'host2', 'host3', 'host4', 'host5')
    assert placed.nodes_on('host1') == ['sensor_1', 'sensor_2', 'sensor_3', 'sensor_4']
    assert placed.nodes_on('host3') == ['sensor_9', 'sensor_10', 'sensor_11', 'sensor_12']
    assert placed.nodes_on('host4') == ['recorder', 'robot']
    assert placed.nodes_on('host5') == ['plant']
    assert placed.address('host4') == '10.77.0.4'
    assert list(placed.of) == SEED_NODES  # every node, in the run's order


def test_fewer_hosts_share_and_more_hosts_split_the_networks():
    one = spread(SEED_NODES, SEED_NETWORKS, 1)
    assert set(one.of.values()) == {'host1'}
    two = spread(SEED_NODES, SEED_NETWORKS, 2)
    assert two.nodes_on('host1') == [f'sensor_{i}' for i in (1, 2, 3, 4, 9, 10, 11, 12)] + [
        'plant']
    seven = spread(SEED_NODES, SEED_NETWORKS, 7)
    assert len(set(seven.of.values())) == 7
    assert seven.of['plant'] != seven.of['robot'] == seven.of['recorder']
    for net in SEED_NETWORKS:  # a network split over at most two hosts
        assert len({seven.of[f'sensor_{i}'] for i in net}) <= 2
    every = spread(SEED_NODES, SEED_NETWORKS, 15)
    assert len(set(every.of.values())) == 15
    with pytest.raises(HostsError, match='more hosts than it has nodes'):
        spread(SEED_NODES, SEED_NETWORKS, 16)
    with pytest.raises(HostsError, match='positive'):
        spread(SEED_NODES, SEED_NETWORKS, 0)


@pytest.mark.parametrize(('text', 'match'), [
    ('hosts: {a: [robot, recorder, plant]}', 'no host for sensor_1'),
    ('hosts: {a: [robot, robot]}', 'placed twice'),
    ('hosts: {a: [sensor_99]}', "'sensor_99' is not a node of this run"),
    ('hosts: {"a b": [robot]}', 'host name'),
    ('hosts: {a: []}', 'non-empty list'),
    ('[1, 2]', 'one key, hosts'),
    ('hosts: {a: [', 'not valid YAML'),
])
def test_a_bad_placement_file_is_one_clear_error(tmp_path, text, match):
    path = tmp_path / 'hosts.yaml'
    path.write_text(text)
    with pytest.raises(HostsError, match=match):
        load_placement(path, SEED_NODES)


def test_an_explicit_placement_keeps_its_hosts_in_order(tmp_path):
    path = tmp_path / 'hosts.yaml'
    hosts = {'lonely': ['sensor_2'],
             'rest': [n for n in SEED_NODES if n not in ('sensor_2', 'plant')],
             'plant_host': ['plant']}
    path.write_text(yaml.safe_dump({'hosts': hosts}, sort_keys=False))
    placed = load_placement(path, SEED_NODES)
    assert placed.hosts == ('lonely', 'rest', 'plant_host')
    assert placed.of['sensor_2'] == 'lonely' and placed.address('plant_host') == '10.77.0.3'


def test_the_loss_filter_matches_with_the_given_probability():
    def threshold(p: float) -> int:
        return int(loss_filter(p).split(',')[2].split()[3])
    assert threshold(0.0) == 2 ** 32 - 1      # A > 2^32 - 1 never holds: nothing dropped
    assert threshold(0.25) == 3 * 2 ** 30 - 1  # P(A > T) = 2^30 / 2^32
    with pytest.raises(HostsError, match='probability'):
        loss_filter(1.0)


# -- emulated hosts ----------------------------------------------------------------------------

_UDP = textwrap.dedent("""
    import socket, sys, time
    if sys.argv[1] == 'recv':
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 24)
        s.bind(('0.0.0.0', 9999)); s.settimeout(1.0); n = 0
        print('ready', flush=True)
        try:
            while True:
                s.recv(64); n += 1
        except socket.timeout:
            pass
        print(n)
    else:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for i in range(int(sys.argv[3])):
            s.sendto(b'x', (sys.argv[2], 9999))
            if i % 20 == 0:
                time.sleep(0.001)
""")


def _udp(hosts: EmulatedHosts, src: str, dst: str, count: int) -> tuple[int, int, int]:
    """Send ``count`` datagrams from host ``src`` to host ``dst``: how many the receiving
    socket got, how many the link delivered to ``dst`` and how many its loss filter dropped
    (the link's counters: a receiver starved by a loaded machine may drop datagrams of its
    own, which the link did deliver)."""
    before = hosts.stats()[dst]
    recv = subprocess.Popen(['ip', 'netns', 'exec', hosts.namespace(dst), sys.executable, '-c',
                             _UDP, 'recv'], stdout=subprocess.PIPE, text=True)
    try:
        assert recv.stdout is not None and recv.stdout.readline().strip() == 'ready'
        subprocess.run(['ip', 'netns', 'exec', hosts.namespace(src), sys.executable, '-c', _UDP,
                        'send', hosts.address(dst), str(count)], check=True, timeout=60)
        out, _ = recv.communicate(timeout=30)
    finally:
        if recv.poll() is None:
            recv.kill()
            recv.wait()
    after = hosts.stats()[dst]
    return (int(out.strip()), after['packets_received'] - before['packets_received'],
            after['packets_dropped'] - before['packets_dropped'])


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_hosts_reach_each_other_lose_the_share_asked_for_and_go_away(netns):
    hosts = EmulatedHosts(f't{os.getpid()}', ['a', 'b', 'c'])
    try:
        hosts.up()
        assert set(run_namespaces(hosts.run)) == {hosts.lan, *(hosts.namespace(h) for h in 'abc')}
        got, delivered, dropped = _udp(hosts, 'a', 'b', 2000)
        assert got > 0 and delivered >= 2000 and dropped == 0
        hosts.set_loss('b', 0.25)
        got, delivered, dropped = _udp(hosts, 'a', 'b', 20000)
        assert 0 < got <= delivered
        # The filter saw every datagram (and the odd ARP or IPv6 packet besides): the share it
        # dropped is the one configured, sd 0.3 %.
        assert abs(dropped / (delivered + dropped) - 0.25) < 0.02, (delivered, dropped)
        assert delivered + dropped >= 20000
        hosts.set_loss('b', 0.0)
        got, delivered, dropped = _udp(hosts, 'c', 'b', 1000)
        assert got > 0 and delivered >= 1000 and dropped == 0
        hosts.set_link('b', up=False)
        got, delivered, _ = _udp(hosts, 'c', 'b', 200)
        assert got == 0 and delivered == 0
        hosts.set_link('b', up=True)
    finally:
        gone = hosts.down()
    assert len(gone) == 4 and not run_namespaces(hosts.run)


_TALK = textwrap.dedent("""
    import sys, time, rclpy
    from std_msgs.msg import String
    rclpy.init()
    node = rclpy.create_node('talk_' + sys.argv[1])
    if sys.argv[1] == 'pub':
        ep = node.create_publisher(String, 'chat', 10); count = ep.get_subscription_count
    else:
        ep = node.create_subscription(String, 'chat', lambda m: None, 10)
        count = ep.get_publisher_count
    t0 = time.monotonic()
    while time.monotonic() - t0 < float(sys.argv[2]) and not count():
        rclpy.spin_once(node, timeout_sec=0.05)
    print('matched' if count() else 'alone', flush=True)
    sys.stdin.read()   # stay until both have answered: the other one may match later
""")


def _matched(hosts: EmulatedHosts, env: dict[str, str], wait: float) -> list[str]:
    procs = [subprocess.Popen(['ip', 'netns', 'exec', hosts.namespace(h), sys.executable, '-c',
                               _TALK, role, str(wait)], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True, env=env)
             for h, role in (('a', 'pub'), ('b', 'sub'))]
    try:
        # Each answers within its own `wait` (after its start-up), then stays until its stdin
        # closes: neither leaves while the other may still be matching it (a fixed pause here
        # assumed a quiet machine).
        outs = [p.stdout.readline().strip() if p.stdout else '' for p in procs]
    finally:
        for p in procs:
            if p.stdin:
                p.stdin.close()
        for p in procs:
            try:
                p.wait(timeout=wait + 60)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    return outs


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(240)
def test_without_multicast_only_static_peers_find_each_other(netns, ros_domain_id):
    """The no-multicast LAN really drops discovery's multicast: two nodes on two hosts stay
    alone without peers and match with ROS_STATIC_PEERS (and on the multicast LAN without)."""
    env = {**os.environ, 'ROS_DOMAIN_ID': str(ros_domain_id),
           'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4'}
    env.pop('ROS_STATIC_PEERS', None)
    quiet = EmulatedHosts(f'q{os.getpid()}', ['a', 'b'], multicast=False)
    lan = EmulatedHosts(f'm{os.getpid()}', ['a', 'b'])
    try:
        quiet.up()
        assert _matched(quiet, env, 6.0) == ['alone', 'alone']
        assert _matched(quiet, {**env, 'ROS_STATIC_PEERS': quiet.peers()}, 30.0) == [
            'matched', 'matched']
        lan.up()
        assert _matched(lan, env, 30.0) == ['matched', 'matched']
    finally:
        quiet.down()
        lan.down()


# -- launch.sh --hosts -------------------------------------------------------------------------

def _run_id(out: Path) -> str:
    """The run id of the launch.sh run in ``out`` (its emulated hosts' namespaces)."""
    return str(json.loads((out / 'hosts.json').read_text())['run'])


def _cut(out: Path, host: str) -> None:
    """Take ``host``'s link of the run in ``out`` down, as an operator would."""
    subprocess.run([sys.executable, '-m', 'dsn_system.hosts', 'link', _run_id(out), host,
                    'down'], check=True, timeout=30)


def _run(tmp_path: Path, domain: int, *flags: str, scenario: Path = PAPER,
         timeout: int = 200) -> tuple[int, str, Path]:
    out = tmp_path / 'run'
    proc = launch('--scenario', str(scenario), '--seed', '1', '--out', str(out), '--timeout',
                  str(timeout), '--domain-id', str(domain), *flags)
    rc, log = finish(proc, timeout=timeout + 40)
    assert_no_node_left(node_pids(out))
    assert not run_namespaces(_run_id(out))
    return rc, log, out


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(300)
@pytest.mark.parametrize('discovery', ['multicast', 'peers'])
def test_five_hosts_run_the_seed_mission_bit_for_bit(netns, tmp_path, ros_domain_id, discovery,
                                                    monkeypatch):
    # The caller's discovery settings stay outside: the emulated hosts could not reach them (a
    # discovery server nobody can reach would keep every node from finding the others).
    monkeypatch.setenv('ROS_DISCOVERY_SERVER', '10.99.0.1:11811')
    monkeypatch.setenv('ROS_STATIC_PEERS', '10.99.0.2')
    rc, log, out = _run(tmp_path, ros_domain_id, '--hosts', '5', '--discovery', discovery)
    assert rc == 0, log
    ref = simulate(load_scenario(PAPER), 1)
    assert_same_run(load_trajectory(out / 'trajectory.npz'), ref.arrays)
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['switch_times'] == ref.switch_times and summary['mission_complete']
    assert summary['bag_lost'] == {}
    nodes = json.loads((out / 'nodes.json').read_text())
    assert nodes['robot']['host'] == nodes['recorder']['host'] == 'host4'
    assert nodes['plant']['host'] == 'host5' and nodes['sensor_5']['host'] == 'host2'
    assert summary['discovery'] == discovery
    assert summary['hosts']['host1']['nodes'] == [f'sensor_{i}' for i in (1, 2, 3, 4)]
    for host, d in summary['hosts'].items():  # the data crossed every host's link
        assert d['link']['packets_sent'] > 1000 and d['link']['packets_received'] > 1000, host
        assert d['link']['packets_dropped'] == 0
    if discovery == 'peers':
        assert 'ROS_STATIC_PEERS=10.77.0.1;10.77.0.2;10.77.0.3;10.77.0.4;10.77.0.5' in log


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(300)
def test_a_sensor_host_whose_link_goes_down_is_left_out_and_the_mission_goes_on(
        netns, tmp_path, ros_domain_id):
    """Sensor 2 alone on a host whose link goes down 1 s into the run: found like a crash
    (its liveliness is lost), the network is reconfigured without it, and the run is
    ``simulate`` with that fault, bit for bit."""
    placement = tmp_path / 'hosts.yaml'
    placement.write_text(yaml.safe_dump({'hosts': {
        'lonely': ['sensor_2'], 'plant_host': ['plant'],
        'rest': [n for n in SEED_NODES if n not in ('sensor_2', 'plant')]}}))
    out = tmp_path / 'run'
    # The cut is in task 1 on any machine (slow_task_1).
    rc, log = launch_during(out, lambda _: _cut(out, 'lonely'), '--scenario', str(PAPER),
                            '--seed', '1', '--timeout', '200', '--domain-id', str(ros_domain_id),
                            '--hosts', str(placement), *slow_task_1(['sensor_2']), after=1.0)
    assert rc == 0, log
    assert_no_node_left(node_pids(out))
    assert not run_namespaces(_run_id(out))
    summary = json.loads((out / 'summary.json').read_text())
    assert [f['sensor'] for f in summary['faults']] == [2]
    assert summary['mission_complete'] and summary['bound_violations'] == 0
    _same_as_simulate(out, summary)
    assert summary['hosts']['lonely']['nodes'] == ['sensor_2']


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(300)
def test_the_plants_host_link_down_stops_the_run_with_the_reason_and_a_complete_bag(
        netns, tmp_path, ros_domain_id):
    scenario = long_mission(tmp_path)
    out = tmp_path / 'run'
    rc, log = launch_during(out, lambda _: _cut(out, 'host5'), '--scenario', str(scenario),
                            '--seed', '1', '--timeout', '200', '--domain-id', str(ros_domain_id),
                            '--hosts', '5', after=2.0)
    assert rc == 1, log
    assert_no_node_left(node_pids(out))
    summary = json.loads((out / 'summary.json').read_text())
    assert 'the plant process died or its host became unreachable' in summary['stop_reason']
    assert not summary['mission_complete'] and summary['steps'] > 10
    with RunBag(out / 'bag') as rb:
        assert rb.finished
    # Every row before the stop is in the bag: it replays to the recorded trajectory, which
    # is the start of simulate's.
    again = analyze(out / 'bag').arrays
    rec = load_trajectory(out / 'trajectory.npz')
    for key, arr in rec.items():
        assert np.array_equal(again[key], arr, equal_nan=True), key
    ref = simulate(load_scenario(scenario), 1).arrays
    steps = summary['steps']
    assert np.array_equal(rec['x'][:steps], ref['x'][:steps])


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(300)
def test_an_intruder_on_another_host_with_a_key_of_its_own_is_refused(netns, tmp_path,
                                                                       ros_domain_id):
    """The run's key comes from a key file (as every machine of a real deployment would
    share it); an intruder on a sixth host seals its frames with a key of its own: every one
    is refused, and the run is the clean one bit for bit."""
    key = tmp_path / 'shared.key'
    key.write_text(uuid.uuid4().hex + uuid.uuid4().hex + '\n')
    placement = tmp_path / 'hosts.yaml'
    placement.write_text(yaml.safe_dump({'hosts': {
        'sensors': [f'sensor_{i}' for i in range(1, 13)], 'robot': ['robot', 'recorder'],
        'plant': ['plant']}}))
    scenario = long_mission(tmp_path)
    out = tmp_path / 'run'
    attack: list[tuple[int, str]] = []

    def intrude(_: object) -> None:
        intr = _intruder('--scenario', str(scenario), '--out', str(tmp_path / 'intruder.json'),
                         '--wait', '120', '--duration', '30', '--bursts', '10',
                         '--period', '0.5', namespace=f'dsn-{_run_id(out)}-plant')
        attack.append(finish(intr, timeout=180))
    rc, log = launch_during(out, intrude, '--scenario', str(scenario), '--seed', '1',
                            '--timeout', '200', '--domain-id', str(ros_domain_id), '--hosts',
                            str(placement), '--key-file', str(key))
    assert rc == 0, log
    rc_i, log_i = attack[0]
    assert rc_i == 0, log_i
    assert (out / '.auth_key').read_text() == key.read_text().strip()
    sent = json.loads((tmp_path / 'intruder.json').read_text())
    assert sent['bursts'] > 0 and sent['sent']['forged'] > 0
    ref = simulate(load_scenario(scenario), 1)
    assert_same_run(load_trajectory(out / 'trajectory.npz'), ref.arrays)
    total, _ = _totals(out / 'counts')
    assert total['bad_signature'] > 0 and total['unauthenticated'] > 0, total
    assert not {'length', 'non_finite', 'header', 'sender', 'content'} & set(total)


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(400)
def test_real_time_over_hosts_with_loss_on_one_link_keeps_the_certificate(netns, tmp_path,
                                                                           ros_domain_id):
    """A quarter of real time over five hosts, 5 % of the packets on the first network's
    link dropped: reliable topics repair the losses (10 ms heartbeats), values that come too
    late are left out, the mission completes with 0 bound violations, and the recorded
    pattern reproduces the run bit for bit."""
    rc, log, out = _run(tmp_path, ros_domain_id, '--hosts', '5', '--realtime', '--rate',
                        '0.25', '--link-loss', 'host1:0.05', timeout=300)
    assert rc == 0, log
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['link_loss'] == {'host1': 0.05}
    assert summary['hosts']['host1']['link']['packets_dropped'] > 100
    assert summary['hosts']['host2']['link']['packets_dropped'] == 0
    _assert_reproduced(out, summary, _pattern(out))


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(200)
def test_sigterm_of_a_run_over_hosts_leaves_no_namespace_and_no_node(netns, tmp_path,
                                                                      ros_domain_id):
    out = tmp_path / 'run'
    up: list[int] = []

    def terminate(proc: subprocess.Popen[str]) -> None:
        up.append(len(run_namespaces(_run_id(out))))
        os.killpg(proc.pid, signal.SIGTERM)
    rc, log = launch_during(out, terminate, '--scenario', str(long_mission(tmp_path)),
                            '--timeout', '150', '--domain-id', str(ros_domain_id), '--hosts',
                            '3', timeout=120)
    assert up == [4], log   # the bridge's namespace and three hosts'
    assert rc == 143, log
    assert_no_node_left(node_pids(out))
    assert not run_namespaces(_run_id(out))
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['run_finished'] is False and summary['steps'] > 0
    with RunBag(out / 'bag') as rb:    # finalized: it opens, with the run's rows
        assert not rb.finished
    assert len(load_trajectory(out / 'trajectory.npz')['t']) == summary['steps']


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(400)
def test_a_run_started_machine_by_machine_with_only_peers_and_a_key_file(netns, tmp_path,
                                                                         ros_domain_id):
    """What a deployment over real machines does, on two emulated hosts of a LAN without
    multicast: each machine runs launch.sh --only its nodes, with the same scenario, seed,
    domain and key file and the other machine as a peer. The sensors' machine ends when the
    recorder has left; the recorder's machine has the run, bit for bit ``simulate``."""
    hosts = EmulatedHosts(f'o{os.getpid()}', ['control', 'field'], multicast=False)
    key = tmp_path / 'shared.key'
    key.write_text(uuid.uuid4().hex + uuid.uuid4().hex + '\n')
    launch_sh = Path(__file__).parents[1] / 'scripts' / 'launch.sh'
    common = ['--scenario', str(PAPER), '--seed', '1', '--domain-id', str(ros_domain_id),
              '--key-file', str(key), '--peers', hosts.peers(), '--timeout', '300']
    share = {'control': 'recorder,robot,plant',
             'field': ','.join(f'sensor_{i}' for i in range(1, 13))}
    procs = {}
    try:
        hosts.up()
        for h, nodes in share.items():
            procs[h] = subprocess.Popen(
                ['ip', 'netns', 'exec', hosts.namespace(h), 'bash', str(launch_sh), *common,
                 '--only', nodes, '--out', str(tmp_path / h)], stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT, text=True, start_new_session=True)
        results = {h: finish(p, timeout=360) for h, p in procs.items()}
    finally:
        for p in procs.values():
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
        hosts.down()
    for h, (rc, log) in results.items():
        assert rc == 0, (h, log)
        assert_no_node_left(node_pids(tmp_path / h))
        assert sorted(node_pids(tmp_path / h)) == sorted(share[h].split(','))
    assert 'the run is over' in results['field'][1]
    control = tmp_path / 'control'
    ref = simulate(load_scenario(PAPER), 1)
    assert_same_run(load_trajectory(control / 'trajectory.npz'), ref.arrays)
    summary = json.loads((control / 'summary.json').read_text())
    assert summary['mission_complete'] and summary['switch_times'] == ref.switch_times
    assert summary['bag_lost'] is None and 'only' in summary['bag_check']
    # With the field machine's counts copied over, sent and recorded compare: none lost.
    for f in (tmp_path / 'field' / 'counts').glob('*.json'):
        (control / 'counts' / f.name).write_bytes(f.read_bytes())
    subprocess.run([sys.executable, '-m', 'dsn_system.launch', 'merge-counts', str(control)],
                   check=True, timeout=60)
    summary = json.loads((control / 'summary.json').read_text())
    assert summary['bag_lost'] == {} and 'bag_check' not in summary


@pytest.mark.parametrize(('args', 'match'), [
    (['--hosts', '0'], '--hosts must be a number of hosts'),
    (['--hosts', 'missing.yaml'], '--hosts must be a number of hosts'),
    (['--discovery', 'peers'], '--discovery needs --hosts'),
    (['--hosts', '5', '--discovery', 'udp'], '--discovery must be'),
    (['--link-loss', 'host1:0.1'], '--link-loss needs --hosts'),
    (['--hosts', '5', '--link-loss', 'host1:1.5'], '--link-loss must be HOST:P'),
    (['--hosts', '5', '--link-loss', 'host9:0.1'], "'host9' is not a host of the run"),
    (['--hosts', '16'], 'more hosts than it has nodes'),
    (['--hosts', '2', '--discovery', 'peers'], 'each run more than 4 node processes'),
    (['--hosts', '5', '--foxglove'], '--foxglove cannot be combined with --hosts'),
    (['--key-file', '/nonexistent'], '--key-file: cannot read'),
    (['--only', 'sensor_1,sensor_99'], '--only: sensor_99 is not a node of this run'),
    (['--only', 'Sensor 1'], '--only must be comma-separated node names'),
    (['--hosts', '5', '--only', 'robot'], '--only cannot be combined with --hosts'),
    (['--peers', '10.0.0.1 10.0.0.2'], '--peers must be addresses'),
])
def test_bad_host_arguments_are_one_clear_error(netns, tmp_path, args, match):
    proc = subprocess.Popen(['bash', str(Path(__file__).parents[1] / 'scripts' / 'launch.sh'),
                             *args, '--out', str(tmp_path / 'run')], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 2, out + err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and match in lines[0], err
    assert 'Traceback' not in out + err
    assert not _namespaces(f'dsn-{proc.pid}_')  # launch.sh's run id starts with its pid
