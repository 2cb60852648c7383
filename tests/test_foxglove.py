"""The live view: ``launch.sh --foxglove PORT`` serves every topic of the run over the Foxglove
WebSocket protocol, as CDR with ``ros2msg`` schemas, and the run stays bit for bit the
simulator's.

The client is a plain WebSocket client (``websockets``) speaking the protocol as Foxglove does
(subprotocol ``foxglove.sdk.v1``; JSON ``serverInfo``/``advertise``/``subscribe``; binary
message data: opcode 0x01, u32 subscription id, u64 log time, the payload), and each payload is
decoded with ``mcap_ros2``'s decoder from the advertised schema text alone.
"""

from __future__ import annotations

import asyncio
import json
import re
import socket
import struct
import time
from typing import Any

from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import pytest
from rosbags.rosbag2 import Reader
from test_ros_system import assert_same_run

from dsn_bag import layout
from dsn_core.scenario import load_scenario
from dsn_core.simulate import load_trajectory, simulate
from dsn_msgs_py import topics

from helpers import assert_no_node_left, finish, launch, long_mission, node_pids

#: The protocol version the foxglove-sdk server speaks (it refuses the legacy
#: ``foxglove.websocket.v1`` alone with HTTP 400).
SUBPROTOCOL = 'foxglove.sdk.v1'
#: Binary opcode of a server's message data frame.
MESSAGE_DATA = 0x01
_HEADER = struct.Struct('<BIQ')  # opcode, subscription id, log time (ns)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return int(s.getsockname()[1])


#: The channels the client subscribes to: the robot's estimate as a standard nav_msgs/Odometry
#: and the trigger status (a dsn_interfaces type).
TARGETS = ['/' + topics.ODOM_ESTIMATE, '/' + topics.TRIGGER_STATUS]


async def _watch(port: int, want: list[str], *, timeout: float) -> dict[str, Any]:
    """Connect (retrying until the server is up), read the server info and the advertised
    channels, subscribe to the ``want`` topics and return the first data frame of each."""
    import websockets
    deadline = time.monotonic() + timeout
    while True:
        try:
            ws = await websockets.connect(f'ws://127.0.0.1:{port}', subprotocols=[SUBPROTOCOL],
                                          max_size=None, open_timeout=10)
            break
        except OSError:
            assert time.monotonic() < deadline, f'no Foxglove server on port {port}'
            await asyncio.sleep(0.2)
    got: dict[str, Any] = {'subprotocol': ws.subprotocol, 'channels': {}, 'frames': {}}
    subs: dict[int, str] = {}
    try:
        while len(got['frames']) < len(want):
            left = deadline - time.monotonic()
            assert left > 0, f'timed out; so far {got["frames"].keys()}'
            m = await asyncio.wait_for(ws.recv(), timeout=left)
            if isinstance(m, str):
                d = json.loads(m)
                if d['op'] == 'serverInfo':
                    got['server_info'] = d
                elif d['op'] == 'advertise':
                    new = []
                    for c in d['channels']:
                        got['channels'][c['topic']] = c
                        if c['topic'] in want:
                            sub_id = len(subs) + 1
                            subs[sub_id] = c['topic']
                            new.append({'id': sub_id, 'channelId': c['id']})
                    if new:
                        await ws.send(json.dumps({'op': 'subscribe', 'subscriptions': new}))
                continue
            if m[0] != MESSAGE_DATA:
                continue
            op, sub_id, log_time = _HEADER.unpack_from(m)
            topic = subs[sub_id]
            got['frames'].setdefault(topic, (log_time, bytes(m[_HEADER.size:])))
    finally:
        await ws.close()
    return got


def _decode(channel: dict[str, Any], payload: bytes) -> Any:
    """Decode ``payload`` with the channel's advertised ``ros2msg`` schema (nothing else)."""
    schema = Schema(id=1, name=channel['schemaName'], encoding=channel['schemaEncoding'],
                    data=channel['schema'].encode())
    decoder = DecoderFactory().decoder_for(channel['encoding'], schema)
    assert decoder is not None
    return decoder(payload)


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(300)
def test_live_view_serves_every_topic_as_cdr(tmp_path, ros_domain_id):
    out = tmp_path / 'run'
    scenario = long_mission(tmp_path)
    port = _free_port()
    want = TARGETS
    t0 = time.monotonic()
    run = launch('--scenario', str(scenario), '--out', str(out), '--timeout', '240',
                 '--domain-id', str(ros_domain_id), '--foxglove', str(port))
    try:
        got = asyncio.run(_watch(port, want, timeout=150))
    finally:
        rc, log = finish(run, timeout=260)
    watched = time.monotonic() - t0
    assert rc == 0, log
    assert f'ws://127.0.0.1:{port}' in log
    assert got['subprotocol'] == SUBPROTOCOL and got['server_info']['name'].startswith('dsn_nav')

    # Every topic of the run is a channel: its CDR, its type's ros2msg schema (ROS 2 syntax:
    # no ROS 1 `time`/`duration` builtins, which ROS 2 decoders reject).
    sc = load_scenario(scenario)
    assert set(got['channels']) == {layout.resolve(s.name, '') for s in layout.topic_specs(sc)}
    for spec in layout.topic_specs(sc):
        c = got['channels'][layout.resolve(spec.name, '')]
        assert (c['encoding'], c['schemaEncoding'], c['schemaName']) == \
            ('cdr', 'ros2msg', spec.msgtype)
        assert not re.search(r'^\s*(time|duration)\s', c['schema'], re.M), spec.name

    # One frame of each watched channel decodes with the advertised schema alone, and its
    # bytes are exactly what the run published (the bag has the same frame).
    recorded: dict[str, set[bytes]] = {t: set() for t in want}
    with Reader(out / 'bag') as bag:
        conns = [c for c in bag.connections if c.topic in recorded]
        for conn, _, data in bag.messages(connections=conns):
            recorded[conn.topic].add(bytes(data))
    for topic in want:
        log_time, payload = got['frames'][topic]
        assert abs(log_time / 1e9 - time.time()) < watched + 60  # the receive time
        assert payload in recorded[topic], f'{topic}: not a frame the run published'
        msg = _decode(got['channels'][topic], payload)
        if topic == '/' + topics.TRIGGER_STATUS:
            assert msg.step >= 1 and 1 <= msg.eta <= len(sc.tasks) and len(msg.r) == 4
        else:
            p = msg.pose.pose.position
            assert np.isfinite([p.x, p.y, p.z]).all()
        print(f'{topic}: decoded {type(msg).__name__} from {len(payload)} bytes')

    # Nothing else changed: the run is the simulator's, bit for bit, and every node stopped
    # cleanly (the bridge on SIGTERM, with its forwarding count).
    ref = simulate(sc, 1)
    assert_same_run(load_trajectory(out / 'trajectory.npz'), ref.arrays)
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['switch_times'] == ref.switch_times and summary['mission_complete']
    assert not summary['bag_lost']
    bridge_log = (out / 'logs' / 'foxglove.log').read_text()
    assert 'Traceback' not in bridge_log and 'server stopped' in bridge_log, bridge_log
    cost = re.search(r'forwarded (\d+) messages \(([\d.]+) us each\)', bridge_log)
    assert cost and int(cost.group(1)) > 0, bridge_log
    print(f'live view: forwarded {cost.group(1)} messages, {cost.group(2)} us each')
    nodes = node_pids(out)
    assert 'foxglove' in nodes
    assert_no_node_left(nodes)


def test_a_busy_live_view_port_is_one_line_exit_2_before_any_node_starts(tmp_path):
    from dsn_system.launch import port_in_use
    with socket.socket() as held:
        held.bind(('127.0.0.1', 0))
        held.listen(1)
        port = held.getsockname()[1]
        assert 'cannot listen on 127.0.0.1:' in port_in_use('127.0.0.1', port)
        rc, out = finish(launch('--foxglove', str(port), '--out', str(tmp_path / 'run')),
                         timeout=60)
    assert rc == 2, out
    errors = [line for line in out.splitlines() if line.startswith('launch.sh: error:')]
    assert len(errors) == 1 and f'--foxglove: cannot listen on 127.0.0.1:{port}' in errors[0], out
    assert 'starting' not in out and not (tmp_path / 'run' / 'nodes.json').exists(), out
    assert port_in_use('127.0.0.1', port) == '' and port_in_use('127.0.0.1', 0) == ''
    assert 'cannot resolve' in port_in_use('no-such-host.invalid', port)
