"""Discovery across emulated hosts: ``launch.sh --hosts N --discovery server`` (issue 14)."""

from __future__ import annotations

import json
import os
import signal
import subprocess

import pytest
from test_hosts import netns  # noqa: F401 - the fixture: skip loudly without namespaces
from test_ros_system import assert_same_run

from dsn_core.scenario import load_scenario
from dsn_core.simulate import load_trajectory, simulate
from dsn_system.hosts import run_namespaces

from helpers import (
    assert_no_node_left,
    finish,
    LAUNCH,
    launch,
    launch_during,
    long_mission,
    node_pids,
    PAPER,
)

pytestmark = [pytest.mark.ros, pytest.mark.slow]

@pytest.mark.timeout(300)
@pytest.mark.usefixtures('netns')
def test_discovery_server_over_five_hosts_equals_simulate(tmp_path, ros_domain_id):
    out = tmp_path / 'run'
    proc = launch('--hosts', '5', '--discovery', 'server', '--out', str(out), '--timeout', '240',
                  '--domain-id', str(ros_domain_id))
    rc, log = finish(proc, timeout=280)
    assert rc == 0, log
    sc = load_scenario(PAPER)
    nodes = node_pids(out)
    assert set(nodes) == ({'discovery_server', 'recorder', 'robot', 'plant'}
                          | {f'sensor_{i}' for i in sc.sensor_ids})
    assert_no_node_left(nodes)  # the server too
    hosts = json.loads((out / 'hosts.json').read_text())
    assert not run_namespaces(hosts['run'])
    # No multicast on the LAN: the hosts found each other only through the server, which ran
    # in the recorder's host and listened on that host's address.
    assert hosts['multicast'] is False
    placed = json.loads((out / 'nodes.json').read_text())
    server = hosts['discovery_server']
    assert placed['discovery_server']['host'] == placed['recorder']['host'] == server['host']
    assert server['locator'] == f"{hosts['hosts'][server['host']]['address']}:11811"
    assert 'Server is running' in (out / 'logs' / 'discovery_server.log').read_text()

    ref = simulate(sc, 1, bounds='tight')
    summary = json.loads((out / 'summary.json').read_text())
    want = json.loads(json.dumps(ref.summary()))
    for k, v in want.items():
        if k != 'scenario_file':
            assert summary[k] == v, k
    assert_same_run(load_trajectory(out / 'trajectory.npz'), ref.arrays)
    assert summary['discovery'] == 'server' and summary['discovery_server'] == server
    # The recorder, a client like every node (not a super client), still saw every topic.
    assert summary['bag_messages_total'] > 0 and not summary['bag_lost'], summary['bag_lost']
    assert 'mission complete' in log


@pytest.mark.timeout(240)
@pytest.mark.usefixtures('netns')
def test_sigterm_stops_the_discovery_server_with_the_nodes(tmp_path, ros_domain_id):
    out = tmp_path / 'run'
    rc, log = launch_during(out, lambda proc: proc.send_signal(signal.SIGTERM), '--scenario',
                            str(long_mission(tmp_path)), '--hosts', '5', '--discovery',
                            'server', '--timeout', '200', '--domain-id', str(ros_domain_id),
                            after=0.5, timeout=60, start_timeout=150)
    nodes = node_pids(out)
    assert 'discovery_server' in nodes
    assert rc == 143, log
    assert_no_node_left(nodes)
    assert not run_namespaces(json.loads((out / 'hosts.json').read_text())['run'])


@pytest.mark.parametrize(('args', 'message'), [
    (['--discovery', 'server'], '--discovery needs --hosts'),
    (['--hosts', '5', '--discovery', 'servers'],
     "--discovery must be multicast, peers or server, got 'servers'")])
def test_discovery_bad_input_is_one_clear_error(tmp_path, args, message):
    if '--hosts' in args and os.geteuid() != 0:
        pytest.skip('--hosts checks for root first')
    done = subprocess.run(['bash', str(LAUNCH), *args, '--out', str(tmp_path / 'run')],
                          capture_output=True, text=True, timeout=60, check=False)
    assert done.returncode == 2, done.stderr
    assert done.stderr.count('error:') == 1 and message in done.stderr, done.stderr
    assert not (tmp_path / 'run').exists()


@pytest.mark.timeout(300)
@pytest.mark.usefixtures('netns')
def test_a_run_goes_on_when_its_discovery_server_dies(tmp_path, ros_domain_id):
    """The server SIGKILLed right after the first step, in a mission that runs on well past
    the participants' 20 s lease: every node had matched every endpoint through it, so the
    run goes on and completes bit for bit (launch.sh says the server died, and no node is
    taken for dead)."""
    out = tmp_path / 'run'
    scenario = long_mission(tmp_path, dwell=4000)
    rc, log = launch_during(
        out, lambda _: os.kill(node_pids(out)['discovery_server'], signal.SIGKILL),
        '--scenario', str(scenario), '--hosts', '5', '--discovery', 'server', '--timeout',
        '250', '--domain-id', str(ros_domain_id), timeout=280, start_timeout=150)
    assert rc == 0, log
    assert 'the discovery server died (exit status 137' in log
    assert_no_node_left(node_pids(out))
    ref = simulate(load_scenario(scenario), 1)
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['mission_complete'] and summary['switch_times'] == ref.switch_times
    assert not summary.get('faults'), summary
    print('mission wall after the server died:', summary['mission_wall_seconds'], 's')
    assert_same_run(load_trajectory(out / 'trajectory.npz'), ref.arrays)
