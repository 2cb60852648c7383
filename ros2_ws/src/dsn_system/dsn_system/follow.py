"""Follow a run from a machine that does not run its recorder (``launch.sh --only``).

    python -m dsn_system.follow [--timeout S]

The recorder ends every run; a machine that runs only other nodes has to learn the end from
the wire. This process is no protocol node: it publishes nothing and no start-up gate waits
for it. It exits 0 at the first of three signs that the run is over:

1. the plant's ``mission_end`` frame (authenticated with the run's key,
   ``$DSN_AUTH_KEY_FILE``, when the run is): the mission ended, complete or at its horizon;
2. the robot's and the plant's DDS liveliness both lost (their processes stopped: the
   recorder's machine stops them once the recorder ended a run that was stopped) and not back
   within :data:`GONE_FOR` seconds;
3. the node ``recorder`` gone from the ROS graph for :data:`GONE_FOR` seconds after it was in it.

Each alone was seen to be enough, and the second and third cover a run that was stopped (no
``mission_end``). The outcome (complete, stopped and why) is in the summary on the recorder's
machine. Exit status 1 when no recorder and no robot appeared within ``--timeout`` seconds.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
import os
import sys
import time

import rclpy
from rclpy.event_handler import QoSLivelinessChangedInfo, SubscriptionEventCallbacks
from rclpy.executors import ExternalShutdownException

from dsn_msgs_py import topics
from dsn_msgs_py.errors import DecodeError
from dsn_msgs_py.messages import Auth, MissionEnd

#: How long a sign of the end must hold before the run counts as over (s).
GONE_FOR = 2.0
#: The nodes whose liveliness this process watches.
ROLES = ('robot', 'plant')


def follow(timeout: float) -> int:
    """Wait for the end of the run; the exit status."""
    key = os.environ.get('DSN_AUTH_KEY_FILE', '')
    auth = Auth.from_file(key) if key else Auth(None)
    rclpy.init()
    node = rclpy.create_node('dsn_follow', start_parameter_services=False, enable_rosout=False)
    log = node.get_logger()
    ended: list[str] = []
    alive = dict.fromkeys(ROLES, 0)
    seen: set[str] = set()

    openers: list[Callable[[bytes], bytes]] = []

    def on_end(frame: bytes) -> None:
        try:
            end = MissionEnd.decode(openers[0](frame))
        except DecodeError as exc:
            log.warning(f'mission_end frame refused: {exc}')
            return
        ended.append(f'the mission ended at step {end.t} (complete: {end.mission_complete})')

    sub = node.create_subscription(topics.TYPES[topics.MISSION_END], topics.MISSION_END,
                                   on_end, topics.QOS[topics.MISSION_END], raw=True)
    openers.append(auth.opener(sub.topic_name, topics.TYPES[topics.MISSION_END]))

    def watcher(role: str):  # noqa: ANN202
        def changed(info: QoSLivelinessChangedInfo) -> None:
            alive[role] = info.alive_count
            if info.alive_count:
                seen.add(role)
        return changed

    for role in ROLES:
        node.create_subscription(
            topics.TYPES['alive'], topics.alive_topic(role), lambda _m: None,
            topics.QOS['alive'], raw=True,
            event_callbacks=SubscriptionEventCallbacks(liveliness=watcher(role)))
    try:
        start = time.monotonic()
        recorder_seen = False
        gone_since: dict[str, float] = {}

        def held(sign: str, now: float, holds: bool) -> bool:
            if not holds:
                gone_since.pop(sign, None)
                return False
            return now - gone_since.setdefault(sign, now) >= GONE_FOR

        while True:
            rclpy.spin_once(node, timeout_sec=0.1)
            now = time.monotonic()
            if ended:
                log.info(f'{ended[0]}: the run is over')
                return 0
            present = 'recorder' in node.get_node_names()
            if present and not recorder_seen:
                log.info('the recorder is in the graph')
                recorder_seen = True
            if held('liveliness', now, seen == set(ROLES) and not any(alive.values())):
                log.info('the robot and the plant are gone (liveliness lost): the run is over')
                return 0
            if held('graph', now, recorder_seen and not present):
                log.info('the recorder has left the graph: the run is over')
                return 0
            if not (recorder_seen or seen) and now - start > timeout:
                log.error(f'no recorder and no robot appeared within {timeout:g} s')
                return 1
    except (KeyboardInterrupt, ExternalShutdownException):
        return 130
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    ap = argparse.ArgumentParser(prog='python -m dsn_system.follow',
                                 description=__doc__.splitlines()[0])
    ap.add_argument('--timeout', type=float, default=600.0,
                    help='give up when nothing of the run appeared within S seconds '
                    '(default: %(default)s)')
    return follow(ap.parse_args(argv).timeout)


if __name__ == '__main__':
    sys.exit(main())
