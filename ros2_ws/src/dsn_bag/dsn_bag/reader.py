"""Read a run's bag back: its metadata, its scenario, and its messages as protocol objects.

Iteration uses ``rosbags.highlevel.AnyReader`` (messages in log-time order) or, where the
recorded order within one log time matters (``play``), the bag's MCAP file in file order, which
is the order the recorder received the messages in.
"""

from __future__ import annotations

from collections.abc import Collection, Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from mcap.reader import make_reader
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag2 import ReaderError
import yaml

from dsn_bag import layout
from dsn_bag.errors import BagError
from dsn_core.bounds import DEFAULT_WINDOW
from dsn_core.errors import DsnCoreError
from dsn_core.scenario import Scenario, scenario_from_yaml


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag: absolute ``name``, relative name, type, message count."""

    name: str
    relative: str
    msgtype: str
    count: int
    qos: list[Any]


class RunBag:
    """A dsn_nav bag directory opened for reading (use as a context manager).

    Raises :class:`BagError` (one line) when ``path`` is not a readable rosbag2 directory or
    lacks the dsn_nav run description.
    """

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        meta_file = self.path / 'metadata.yaml'
        if not self.path.is_dir():
            raise BagError(f'{self.path}: not a bag directory (does not exist or is a file)')
        if not meta_file.is_file():
            hint = (': its recorder did not close it; `dsn-nav replay repair` rebuilds it'
                    if (self.path / layout.RUN_FILE).is_file() else '')
            raise BagError(f'{self.path}: no metadata.yaml (not a finalized rosbag2 bag){hint}')
        try:
            info = yaml.safe_load(meta_file.read_text(encoding='utf-8'))
            self.info = info['rosbag2_bagfile_information']
        except (yaml.YAMLError, KeyError, TypeError) as exc:
            raise BagError(f'{meta_file}: unreadable metadata: {exc}') from None
        self.custom: dict[str, str] = dict(self.info.get('custom_data') or {})
        if layout.META_SCENARIO_YAML not in self.custom:
            raise BagError(f'{self.path}: not a dsn_nav run bag (no {layout.META_SCENARIO_YAML}'
                           ' in custom_data)')
        self.namespace = self.custom.get(layout.META_NAMESPACE, '')
        self.seed = int(self.custom[layout.META_SEED])
        self.bounds = self.custom[layout.META_BOUNDS]
        self.finished = self.custom.get(layout.META_FINISHED) == 'true'
        rate = self.custom.get(layout.META_RATE)
        #: A real-time run's rate (a multiple of the scenario's own); None: lock-step.
        self.rate = float(rate) if rate is not None else None
        #: The window K of the robot's realised-pattern bound (runs with receipts; bags that
        #: do not say were recorded with the default).
        self.window = int(self.custom.get(layout.META_WINDOW, DEFAULT_WINDOW))
        #: The BLAS thread count the run was recorded with (None: not recorded).
        threads = self.custom.get(layout.META_BLAS_THREADS)
        self.blas_threads = int(threads) if threads is not None else None
        #: The step whose states stopped being finite, where the recorder stopped the run
        #: (None: it did not diverge).
        diverged = self.custom.get(layout.META_DIVERGED_AT)
        self.diverged_at = int(diverged) if diverged is not None else None
        #: Rebuilt by ``dsn-nav replay repair`` after its recorder was killed.
        self.repaired = self.custom.get(layout.META_REPAIRED) == 'true'
        self.scenario = self._scenario()
        self._reader: AnyReader | None = None

    def _scenario(self) -> Scenario:
        text = self.custom[layout.META_SCENARIO_YAML]
        source = self.custom.get(layout.META_SCENARIO_FILE, '')
        try:
            sc = scenario_from_yaml(text, source=source or '<bag>')
        except DsnCoreError as exc:
            raise BagError(f'{self.path}: recorded scenario: {exc}') from None
        return replace(sc, source=source) if source else sc

    def __enter__(self) -> RunBag:
        try:
            self._reader = AnyReader([self.path])
            self._reader.open()
        except (AnyReaderError, ReaderError) as exc:
            raise BagError(f'{self.path}: {exc}') from None
        return self

    def __exit__(self, *exc: object) -> None:
        if self._reader is not None:
            self._reader.close()
            self._reader = None

    @property
    def reader(self) -> AnyReader:
        """The open ``AnyReader``."""
        if self._reader is None:
            raise BagError(f'{self.path}: not open (use RunBag as a context manager)')
        return self._reader

    def topics(self) -> list[TopicInfo]:
        """Every connection of the bag, in connection order."""
        return [TopicInfo(name=c.topic, relative=layout.relative(c.topic, self.namespace),
                          msgtype=c.msgtype, count=c.msgcount,
                          qos=list(getattr(c.ext, 'offered_qos_profiles', [])))
                for c in self.reader.connections]

    def messages(self, relative: Collection[str] | None = None,
                 ) -> Iterator[tuple[str, int, bytes]]:
        """``(relative topic, log time ns, CDR bytes)`` in log-time order, optionally only for
        the topics named in ``relative``."""
        conns = [c for c in self.reader.connections
                 if relative is None or layout.relative(c.topic, self.namespace) in relative]
        if not conns:
            return
        names = {c.id: layout.relative(c.topic, self.namespace) for c in conns}
        for conn, stamp, raw in self.reader.messages(connections=conns):
            yield names[conn.id], stamp, raw

    def messages_in_file_order(self) -> Iterator[tuple[str, str, int, bytes]]:
        """``(absolute topic, msgtype, log time ns, CDR bytes)`` in the order written."""
        for f in self.info.get('relative_file_paths', []):
            with open(self.path / f, 'rb') as fh:
                for schema, channel, msg in make_reader(fh).iter_messages(log_time_order=False):
                    yield (channel.topic, schema.name if schema is not None else '',
                           msg.log_time, msg.data)


def open_bag(path: Path | str) -> RunBag:
    """:class:`RunBag` ``path`` (not yet opened for messages)."""
    return RunBag(path)
