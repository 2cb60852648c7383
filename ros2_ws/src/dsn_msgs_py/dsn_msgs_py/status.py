"""What a node's ``/diagnostics`` status says about its own publishing.

Besides its health, every node's status (:meth:`dsn_runtime.runtime.LockStepNode.report_status`)
carries the messages it has published per topic, one ``sent.<absolute topic>`` value each
(``/diagnostics`` itself left out), and ``idle_s``: for how long it has published nothing else
(seconds, never more than it really was). A node also sends its status as soon as it has been
idle for :data:`IDLE_REPORT` seconds after publishing, so that the end of a run is reported at
once, not up to a status period later.

The recorder reads these to know when its bag holds everything the nodes sent: reliable
samples its readers missed (a recorder stopped or starved) arrive again only at the writers'
next heartbeat, seconds later, so a pause in what arrives says nothing
(docs/RELIABILITY.md, "A recorder stopped or starved").
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
import math
from typing import Protocol

from dsn_msgs_py import topics

#: Prefix of a status value holding the messages published on one topic.
SENT_PREFIX = 'sent.'
#: Status value: seconds since the node last published anything but its status.
IDLE_KEY = 'idle_s'
#: A node publishes its status once it has published nothing else for this long (s).
IDLE_REPORT = 0.2


class _KeyValue(Protocol):
    key: str
    value: str


def publishing_values(sent: Mapping[str, int], idle: float) -> dict[str, str]:
    """The status values for ``sent`` (messages per absolute topic) and ``idle`` seconds."""
    values = {f'{SENT_PREFIX}{topic}': str(n) for topic, n in sorted(sent.items())
              if topic != topics.DIAGNOSTICS}
    values[IDLE_KEY] = f'{idle:.3f}'
    return values


def read_publishing(values: Iterable[_KeyValue]) -> tuple[float, dict[str, int]] | None:
    """``(idle seconds, messages per topic)`` of a status's values; ``None`` if they do not
    say (a status of some other node, or a malformed value)."""
    idle: float | None = None
    sent: dict[str, int] = {}
    try:
        for kv in values:
            if kv.key == IDLE_KEY:
                idle = float(kv.value)
            elif kv.key.startswith(SENT_PREFIX):
                sent[kv.key[len(SENT_PREFIX):]] = int(kv.value)
    except ValueError:
        return None
    if idle is None or math.isnan(idle) or idle < 0 or any(n < 0 for n in sent.values()):
        return None
    return idle, sent
