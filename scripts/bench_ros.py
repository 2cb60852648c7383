"""Benchmark of the distributed system (driven by scripts/bench_ros.sh).

Subcommands::

    inprocess  SCENARIO            whole mission in one process; prints JSON
    latency    [--inprocess]       one-way latency between two nodes (ping-pong); prints JSON
    pong                           the echo side of the two-process latency measurement

Latency: node A publishes a consensus-sized message (the contract's STEP_QOS, EventsExecutor),
node B echoes it back, N times after both endpoints matched; one-way = round trip / 2.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import time

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException
from rclpy.task import Future

from dsn_msgs_py import topics
from dsn_msgs_py.messages import Consensus
from dsn_runtime.runtime import make_executor, spin_until
from dsn_system.inprocess import system

PING, PONG = 'bench/ping', 'bench/pong'
#: The ping-pong message: a consensus value, the most frequent message of a run.
CONSENSUS = topics.TYPES['consensus']


def inprocess(scenario: str, executor: str) -> dict[str, float]:
    """Run the mission of ``scenario`` with every node in this process."""
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        t0 = time.monotonic()
        with system(ctx, scenario, executor=executor) as sysm:
            sysm.run(timeout=600)
            res = sysm.recorder.result()
        wall = time.monotonic() - t0
    finally:
        rclpy.try_shutdown(context=ctx)
    extra = res.extra
    return {'steps': res.steps, 'mission_complete': res.mission_complete,
            'mission_seconds': extra['mission_wall_seconds'],
            'steps_per_s': res.steps / extra['mission_wall_seconds'], 'wall_s': wall}


def _pong_node(ctx: Context):  # noqa: ANN202
    node = rclpy.create_node('bench_pong', context=ctx)
    pub = node.create_publisher(CONSENSUS, PONG, topics.STEP_QOS)
    node.create_subscription(CONSENSUS, PING, pub.publish, topics.STEP_QOS)
    return node, pub


def latency(n: int, *, in_process: bool) -> dict[str, float]:
    """One-way latency (us) by ping-pong, the echo node in this process or in another one."""
    ctx = Context()
    rclpy.init(context=ctx)
    child = None
    ex = make_executor('events', context=ctx)
    nodes = []
    try:
        node = rclpy.create_node('bench_ping', context=ctx)
        nodes.append(node)
        pub = node.create_publisher(CONSENSUS, PING, topics.STEP_QOS)
        msg = Consensus(t=1, rnd=0, sender=1, epoch=1, value=np.arange(4.0)).encode()
        done = Future()
        count = [0]
        stamps: list[float] = []

        def on_pong(_m: object) -> None:
            count[0] += 1
            stamps.append(time.perf_counter())
            if count[0] >= n:
                done.set_result(True)
            else:
                pub.publish(msg)

        sub = node.create_subscription(CONSENSUS, PONG, on_pong, topics.STEP_QOS)
        if in_process:
            pong, _ = _pong_node(ctx)
            nodes.append(pong)
            ex.add_node(pong)
        else:
            child = subprocess.Popen([sys.executable, __file__, 'pong'])
        ex.add_node(node)
        matched = Future()
        gate = node.create_timer(0.01, lambda: matched.set_result(True) if (
            pub.get_subscription_count() and sub.get_publisher_count() and
            not matched.done()) else None)
        spin_until(ex, matched, context=ctx, deadline=time.monotonic() + 60)
        node.destroy_timer(gate)
        time.sleep(0.2)
        t0 = time.perf_counter()
        pub.publish(msg)
        spin_until(ex, done, context=ctx, deadline=time.monotonic() + 120)
        rtts = np.diff(np.array([t0, *stamps]))
        return {'one_way_us': float(np.median(rtts)) / 2 * 1e6,
                'one_way_mean_us': float(np.mean(rtts)) / 2 * 1e6, 'round_trips': len(rtts)}
    finally:
        if child is not None:
            child.terminate()
            child.wait(timeout=10)
        for nd in nodes:
            nd.destroy_node()
        ex.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=ctx)


def pong() -> None:
    """Echo PING to PONG until terminated."""
    rclpy.init()
    node, _ = _pong_node(rclpy.get_default_context())
    ex = make_executor('events')
    ex.add_node(node)
    try:
        spin_until(ex, Future())
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def main() -> None:
    """Command line (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest='cmd', required=True)
    a = sub.add_parser('inprocess')
    a.add_argument('scenario', type=Path)
    a.add_argument('--executor', default=os.environ.get('DSN_EXECUTOR', 'events'))
    b = sub.add_parser('latency')
    b.add_argument('--inprocess', action='store_true')
    b.add_argument('-n', type=int, default=2000)
    sub.add_parser('pong')
    args = ap.parse_args()
    if args.cmd == 'inprocess':
        print(json.dumps(inprocess(str(args.scenario), args.executor)))
    elif args.cmd == 'latency':
        print(json.dumps(latency(args.n, in_process=args.inprocess)))
    else:
        pong()


if __name__ == '__main__':
    main()
