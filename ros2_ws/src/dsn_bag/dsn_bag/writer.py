"""Write a run's bag: rosbags' rosbag2 ``Writer`` with the MCAP storage plugin.

Messages arrive as CDR bytes (raw subscriptions) and go into the bag unchanged (sealed, as they
were on the wire); the log time is the simulated time of the step the message's ``step`` field
names (:func:`~dsn_bag.layout.step_time_ns`), for the standard views their header stamp. The
bag's schemas are the ``.msg`` text of every type (``dsn_interfaces`` included,
:func:`dsn_msgs_py.schemas.register`).

Surviving a SIGKILL (docs/RELIABILITY.md): the run description is written when the bag is
opened, as :data:`~dsn_bag.layout.RUN_FILE`; rosbags' MCAP writer keeps the open chunk (up to
1 MiB of messages, and the schema and channel records, which go into the first chunk) in memory,
so :meth:`RunBagWriter.flush` closes it into the file. Whatever :meth:`~RunBagWriter.flush` has
returned from is in the file (the OS's page cache) when the process is killed, and
``dsn-nav replay repair`` rebuilds the bag from it.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
import time

from rosbags.interfaces import Connection
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosbags.rosbag2.storage_mcap import McapWriter
from rosbags.typesys import get_typestore, Stores

from dsn_bag import layout
from dsn_bag.errors import BagError
from dsn_core import blas
from dsn_core.scenario import Scenario
from dsn_msgs_py import messages, schemas, topics

#: Type definitions written into the bag (the Jazzy message definitions and dsn_interfaces', as
#: ros2msg text).
TYPESTORE = schemas.register(get_typestore(Stores.ROS2_JAZZY))


def run_metadata(sc: Scenario, *, seed: int, bounds: str, namespace: str = '',
                 finished: bool = False, rate: float | None = None,
                 window: int | None = None) -> dict[str, str]:
    """``custom_data`` describing the run (every value a string, as rosbag2 requires;
    ``rate``: a real-time run's; ``window``: a run with receipts, its bound's window K; and
    this process's BLAS thread count, :func:`dsn_core.blas.threads`, where it is known)."""
    threads = blas.threads()
    src = Path(sc.source) if sc.source else None
    text = src.read_text(encoding='utf-8') if src is not None and src.is_file() else ''
    return {layout.META_FORMAT: layout.FORMAT, layout.META_SCENARIO_NAME: sc.name,
            layout.META_SCENARIO_FILE: str(sc.source or ''), layout.META_SCENARIO_YAML: text,
            layout.META_SEED: str(seed), layout.META_BOUNDS: bounds, layout.META_DT: repr(sc.dt),
            layout.META_NAMESPACE: namespace, layout.META_FINISHED: str(finished).lower(),
            **({} if rate is None else {layout.META_RATE: repr(float(rate))}),
            **({} if window is None else {layout.META_WINDOW: str(int(window))}),
            **({} if threads is None else {layout.META_BLAS_THREADS: str(threads)})}


class RunBagWriter:
    """An open bag with one connection per topic of ``specs``.

    Parameters
    ----------
    path
        The bag directory to create (must not exist).
    specs
        The topics (relative names are resolved in ``namespace``).
    dt
        The step length (s): a message of step ``t`` is logged at ``t * dt``.
    metadata
        ``custom_data`` for ``metadata.yaml`` (see :func:`run_metadata`).
    """

    def __init__(self, path: Path | str, specs: Iterable[layout.TopicSpec], *, dt: float,
                 metadata: dict[str, str], namespace: str = '') -> None:
        self.path = Path(path)
        self.dt = dt
        self.metadata = dict(metadata)
        self.counts: dict[str, int] = {}
        self.closed = False
        self._writer = Writer(self.path, version=Writer.VERSION_LATEST,
                              storage_plugin=StoragePlugin.MCAP)
        try:
            self._writer.open()
        except WriterError as exc:
            raise BagError(f'{self.path}: {exc}') from None
        # rosbags has no public flush: closing the pending chunk is McapWriter's own step
        # (close_chunk, also run at 1 MiB and at close), pinned by requirements.txt and tested
        # (tests/test_bag.py: a SIGKILLed writer loses nothing it flushed).
        storage = self._writer.storage
        if not isinstance(storage, McapWriter):  # pragma: no cover - rosbags changed
            raise BagError(f'{self.path}: rosbags storage is {type(storage).__name__}, '
                           'not its McapWriter: cannot flush')
        self._mcap = storage
        #: The most messages and the most bytes a :meth:`flush` found only in memory (what a
        #: SIGKILL just before it would have lost).
        self.max_unflushed_messages = 0
        self.max_unflushed_bytes = 0
        self.flushes = 0
        #: Wall time (s) spent in :meth:`flush`, in all.
        self.flush_seconds = 0.0
        layout.save_run_file(self.path, self.metadata)
        #: Latest log time written (ns): the log time of messages without a step header.
        self.last_stamp = 0
        self._conns: dict[str, tuple[Connection, str]] = {}  # topic -> (connection, kind)
        for spec in specs:
            name = layout.resolve(spec.name, namespace)
            conn = self._writer.add_connection(
                name, spec.msgtype, typestore=TYPESTORE,
                offered_qos_profiles=[layout.to_bag_qos(spec.qos)])
            self._conns[name] = (conn, spec.kind)
            self.counts[name] = 0

    @property
    def topics(self) -> list[str]:
        """The absolute topic names, in connection order."""
        return list(self._conns)

    def write(self, topic: str, raw: bytes | memoryview) -> int:
        """Write CDR message ``raw`` of ``topic`` at its step's log time; return the time."""
        if self.closed:
            raise BagError(f'{self.path}: the bag is closed')
        conn, kind = self._conns[topic]
        if kind == topics.CLOCK:
            stamp = layout.cdr_clock_ns(raw)
        elif kind in (topics.READY, topics.START):
            stamp = layout.step_time_ns(1, self.dt)
        elif kind in messages.TYPES:
            t = messages.step_of(kind, bytes(raw))
            if t is None:
                raise BagError(f'{topic}: not a {conn.msgtype} frame ({len(raw)} bytes)')
            stamp = layout.step_time_ns(t, self.dt)
        elif kind in layout.STAMP_OFFSET:
            got = layout.cdr_stamp_ns(kind, raw)
            stamp = self.last_stamp if got is None else got
        else:
            stamp = self.last_stamp
        self.last_stamp = max(self.last_stamp, stamp)
        self._writer.write(conn, stamp, bytes(raw))
        self.counts[topic] += 1
        return stamp

    def set_metadata(self, key: str, value: str) -> None:
        """Set (or replace) one ``custom_data`` entry before :meth:`close` (for
        ``metadata.yaml``; :data:`~dsn_bag.layout.RUN_FILE` keeps the description at open)."""
        self.metadata[key] = value

    def flush(self) -> int:
        """Put every message written so far into the file: close the pending MCAP chunk
        (when it holds a message) and flush the file object to the OS. Returns the messages
        that were only in memory until now."""
        if self.closed:
            return 0
        t0 = time.perf_counter()
        chunk = self._mcap.chunk
        pending = sum(len(v) for v in chunk.msgs.values())
        if pending:
            size = chunk.bio.tell()
            self.max_unflushed_messages = max(self.max_unflushed_messages, pending)
            self.max_unflushed_bytes = max(self.max_unflushed_bytes, size)
            self._mcap.close_chunk()
            self.flushes += 1
        self._mcap.bio.flush()
        self.flush_seconds += time.perf_counter() - t0
        return pending

    def close(self) -> None:
        """Finalize: MCAP summary section and index, then ``metadata.yaml`` (and remove
        :data:`~dsn_bag.layout.RUN_FILE`). Idempotent."""
        if self.closed:
            return
        self.closed = True
        for k, v in self.metadata.items():
            self._writer.set_custom_data(k, v)
        self._writer.close()
        # metadata.yaml now holds the description: a finalized bag has no RUN_FILE.
        (self.path / layout.RUN_FILE).unlink(missing_ok=True)
