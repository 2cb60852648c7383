"""Sent vs received: merge the publishers' counts into a run's ``summary.json``.

Every node process writes the messages it published per topic to ``DIR/counts/<node>.json``
at shutdown (:func:`dsn_runtime.runtime.write_sent_counts`); the collector's summary already
has what the bag received per topic (``bag_message_counts``). :func:`merge` adds
``message_counts_sent`` (summed over the nodes) and ``bag_lost`` (per topic, sent minus
recorded, only where they differ: empty when nothing was lost).

``/diagnostics`` is left out of ``bag_lost``: it is every node's wall-clock status (1 Hz), not
part of the lock-step record, and a node keeps sending it after the collector has closed the
bag at the end of the run; the difference is reported as ``bag_unrecorded_status``.

A run the recorder stopped early (``stop_reason``: a dead robot or plant, a network that
cannot go on, a diverged state) has no ``bag_lost`` either: its nodes went on sending until
they were stopped, after the bag was closed, and ``bag_check`` says so.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

#: Wall-clock status topics (absolute names), sent until the nodes stop: not in ``bag_lost``.
#: (``dsn_msgs_py.topics.DIAGNOSTICS``, spelled out: that module loads rclpy and every message
#: type, and this one is read by ``launch.sh`` after the run, where nothing else needs them.)
STATUS_TOPICS = ('/diagnostics',)


def sent_counts(counts_dir: Path) -> dict[str, int]:
    """Messages published per topic, summed over every ``<node>.json`` in ``counts_dir``."""
    total: dict[str, int] = {}
    for f in sorted(counts_dir.glob('*.json')):
        for topic, n in json.loads(f.read_text(encoding='utf-8'))['sent'].items():
            total[topic] = total.get(topic, 0) + int(n)
    return dict(sorted(total.items()))


def merge(out: Path, *, partial: bool = False) -> dict[str, Any]:
    """Add the sent counts of ``out/counts/`` to ``out/summary.json``; return the summary.

    ``partial``: the counts are those of this machine's nodes only (``launch.sh --only``), so
    sent and recorded cannot be compared: ``bag_lost`` is None and ``bag_check`` says why.
    """
    path = out / 'summary.json'
    summary = json.loads(path.read_text(encoding='utf-8'))
    sent = sent_counts(out / 'counts')
    summary['message_counts_sent'] = sent
    summary['messages_sent_total'] = int(sum(sent.values()))
    got = summary.get('bag_message_counts')
    summary.pop('bag_check', None)
    if got is not None and partial:
        summary['bag_lost'] = None
        summary['bag_check'] = ("not made: the sent counts are this machine's nodes only "
                                "(launch.sh --only); copy every machine's DIR/counts/*.json "
                                'here and run python -m dsn_system.launch merge-counts DIR')
    elif got is not None and summary.get('stop_reason') is not None:
        summary['bag_lost'] = None
        summary['bag_check'] = (f"not made: the run was stopped ({summary['stop_reason']}) "
                                'and its nodes sent on until they were stopped, after the '
                                'bag was closed: sent minus recorded counts those, not losses '
                                '(replay verify finds a missing message of the recorded steps)')
    elif got is not None:
        topics = sorted(set(sent) | set(got))
        diff = {t: sent.get(t, 0) - got.get(t, 0) for t in topics
                if sent.get(t, 0) != got.get(t, 0)}
        status = {t: d for t, d in diff.items() if t.endswith(STATUS_TOPICS)}
        summary['bag_lost'] = {t: d for t, d in diff.items() if t not in status}
        summary['bag_unrecorded_status'] = status
    tmp = path.with_suffix('.json.tmp')
    tmp.write_text(json.dumps(summary, indent=2) + '\n', encoding='utf-8')
    tmp.replace(path)
    return summary
