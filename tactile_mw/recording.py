"""Recording and replay of ports in MCAP, like yarpdatadumper/yarpdataplayer and ros2 bag.

Each port becomes an MCAP channel (topic = port name) with ``json`` message encoding and a JSON Schema in
the part of JSON Schema Foxglove's parser reads (:mod:`tactile_mw.schemas`), so the official MCAP tools,
Foxglove and Lichtblick open the file and any MCAP reader decodes the messages (:func:`decoder_factory`).
Every message is the sample as JSON in the shape its schema states (``seq``, ``stamp``, the fields, arrays
as rows of ``values``) plus ``_tmw``: its schema, version and the dtype and shape of each array, which is
all :func:`frame_from_json` needs to rebuild the exact original frame for replay. A type's views
(:mod:`tactile_mw.views`, e.g. a tap's heat map) add channels of their own, which replay leaves out; the
metadata records the recorder is given (:mod:`tactile_mw.provenance`) open the file.

The recorder writes chunks and flushes them every ``flush_s`` seconds, so a recorder killed with
``kill -9`` leaves a file readable up to its last chunk (:func:`read_messages` reads such a file); a clean
stop writes the summary and index. :func:`recover` rewrites a cut file as a complete, indexed one, for
readers that need the summary (``mcap.reader.make_reader``, the ``mcap`` tools, Foxglove).
"""

from __future__ import annotations

import json
import logging
import struct
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import zenoh
from mcap.decoder import DecoderFactory
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel as McapChannel
from mcap.records import Header as McapHeader
from mcap.records import Message as McapMessage
from mcap.records import Metadata as McapMetadata
from mcap.records import Schema as McapSchema
from mcap.stream_reader import StreamReader
from mcap.writer import Writer

from tactile_mw import schemas
from tactile_mw.errors import DataError, DecodeError
from tactile_mw.files import atomic_file
from tactile_mw.messages import Frame, decode_frame, encode_frame
from tactile_mw.names import key_port
from tactile_mw.node import Node
from tactile_mw.schemas import frame_from_message, message_bytes, plan_for_frame
from tactile_mw.views import ChannelSpec, port_channels

log = logging.getLogger("tactile_mw.recording")

PROFILE = "tactile-mw"
MESSAGE_ENCODING = "json"
MCAP_MAGIC = b"\x89MCAP0\r\n"
#: What the mcap readers raise on a cut or damaged file.
READ_ERRORS = (McapError, EOFError, ValueError, KeyError, AssertionError, OSError, struct.error)
#: Channel metadata key of derived channels (heat maps): they are for viewers, replay leaves them out.
_VIEW = "tmw_view_of"


def frame_to_json(frame: Frame) -> bytes:
    """The sample as the JSON message its channel's schema describes (see :mod:`tactile_mw.schemas`)."""
    return message_bytes(frame, plan_for_frame(frame))


def frame_from_json(data: bytes) -> Frame:
    """Rebuild the frame recorded by :func:`frame_to_json`; raises :class:`DataError` if it cannot."""
    try:
        body = json.loads(data)
    except ValueError as exc:
        raise DataError(f"a recorded message is not a tactile-mw sample: {exc}") from None
    if not isinstance(body, dict):
        raise DataError("a recorded message is not a tactile-mw sample: not a JSON object")
    return frame_from_message(body)


def decoder_factory() -> DecoderFactory:
    """For ``mcap.reader.make_reader(f, decoder_factories=[decoder_factory()])``: ``iter_decoded_messages``
    then decodes every channel of a recording (ports as dicts, heat maps as ``foxglove.RawImage``)."""
    return schemas.decoder_factory()


@dataclass
class RecorderStats:
    messages: int = 0
    bytes_written: int = 0
    rejected: int = 0
    #: Samples a view (a derived channel such as a heat map) could not render; the port's own went in.
    view_errors: int = 0
    per_port: Counter[str] = field(default_factory=Counter)


class Recorder:
    """Records the ports it is given (all of the namespace when none) into an MCAP file.

    Zenoh's callback only queues the bytes; a writer thread of the recorder's own converts and writes.
    """

    def __init__(
        self,
        node: Node,
        path: str | Path,
        ports: list[str] | None = None,
        flush_s: float = 1.0,
        limit: int = 0,
        metadata: dict[str, dict[str, str]] | None = None,
    ) -> None:
        self.node = node
        self.path = Path(path)
        self.flush_s = flush_s
        self.limit = limit
        #: Set once ``limit`` messages are written (never without a limit).
        self.full = threading.Event()
        self.stats = RecorderStats()
        self._queue: deque[tuple[str, bytes, int]] = deque()
        self._cond = threading.Condition()
        self._stopping = False
        self._channels: dict[str, list[tuple[int, ChannelSpec]]] = {}
        self._schemas: dict[tuple[str, str, bytes], int] = {}
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file: IO[bytes] = self.path.open("wb")
        self._writer = Writer(self._file)
        self._writer.start(profile=PROFILE, library="tactile-mw")
        for record_name, values in (metadata or {}).items():
            self._writer.add_metadata(record_name, values)
        keys = [node.key(p) for p in ports] if ports else [f"{node.namespace}/**"]
        self._subscribers = [node.session.declare_subscriber(k, self._on_sample) for k in keys]
        self._thread = threading.Thread(target=self._write_loop, name="tmw-recorder", daemon=True)
        self._thread.start()

    def _on_sample(self, sample: zenoh.Sample) -> None:
        item = (str(sample.key_expr), sample.payload.to_bytes(), time.time_ns())
        with self._cond:
            if self._stopping:
                return  # the file is being finished: nothing may be queued behind its summary
            self._queue.append(item)
            self._cond.notify()

    def _write_loop(self) -> None:
        next_flush = time.monotonic() + self.flush_s
        while True:
            with self._cond:
                while not self._queue and not self._stopping:
                    if not self._cond.wait(timeout=max(0.0, next_flush - time.monotonic())):
                        break
                batch = list(self._queue)
                self._queue.clear()
                stopping = self._stopping
            for key, payload, received_ns in batch:
                try:
                    self._write(key, payload, received_ns)
                except Exception:
                    self.stats.rejected += 1
                    log.exception("recorder: a sample on %s could not be written; recording goes on", key)
            if time.monotonic() >= next_flush:
                self._writer.flush()
                next_flush = time.monotonic() + self.flush_s
            if stopping and not batch:
                return

    def _write(self, key: str, payload: bytes, received_ns: int) -> None:
        if self.full.is_set():
            return  # the limit is reached: what still arrives is not recorded
        try:
            frame = decode_frame(payload)
        except DecodeError:
            self.stats.rejected += 1
            return
        port = key_port(self.node.namespace, key)
        channels = self._channels.get(port)
        if channels is None:
            channels = self._channels[port] = self._register_port(port, key, frame)
        publish_ns = int(frame.stamp * 1e9) if frame.stamp > 0 else received_ns
        for channel, spec in channels:
            data = spec.message(frame, "recorder")
            if data is None:
                self.stats.view_errors += 1
                continue
            self._writer.add_message(
                channel, log_time=received_ns, data=data, publish_time=publish_ns, sequence=frame.seq
            )
            self.stats.bytes_written += len(data)
        self.stats.messages += 1
        self.stats.per_port[port] += 1
        if self.limit and self.stats.messages >= self.limit:
            self.full.set()

    def _register_port(self, port: str, key: str, frame: Frame) -> list[tuple[int, ChannelSpec]]:
        """The port's channel and those of its views (see :mod:`tactile_mw.views`), schemas shared."""
        channels = []
        for spec in port_channels(port, frame, key):
            schema_key = (spec.schema_name, spec.schema_encoding, spec.schema_data)
            schema_id = self._schemas.get(schema_key)
            if schema_id is None:
                schema_id = self._writer.register_schema(
                    name=spec.schema_name, encoding=spec.schema_encoding, data=spec.schema_data
                )
                self._schemas[schema_key] = schema_id
            channel = self._writer.register_channel(
                topic=spec.topic,
                message_encoding=spec.message_encoding,
                schema_id=schema_id,
                metadata=spec.metadata,
            )
            channels.append((channel, spec))
        return channels

    def close(self) -> None:
        """Stop, write what is queued, then the summary and index.

        The file is finished before the subscribers are undeclared: undeclaring talks to the network,
        which may be slow or gone (the launcher and its router killed), and a process stopped because its
        parent died has only a few seconds before it is ended outright.
        """
        with self._cond:
            self._stopping = True
            self._cond.notify()
        self._thread.join()  # it ends once the queue, closed to new samples, is written
        self._writer.finish()
        self._file.close()
        for sub in self._subscribers:
            sub.undeclare()


@dataclass(frozen=True)
class Recorded:
    port: str
    log_time_ns: int
    frame: Frame


def _require_recording(path: Path) -> None:
    """Refuse a path that holds no file, or a file that is no MCAP recording at all. A file cut within
    the magic (a recorder that has just begun, or was killed then) is a recording that holds nothing yet."""
    if not path.is_file():
        raise DataError(f"no recording at {path}")
    with path.open("rb") as stream:
        if not MCAP_MAGIC.startswith(stream.read(len(MCAP_MAGIC))):
            raise DataError(f"{path} is not an MCAP recording (it does not start with the MCAP magic)")


def read_messages(path: str | Path) -> Iterator[Recorded]:
    """Every message of a recording in log-time order; a truncated file is read up to its last whole chunk."""
    path = Path(path)
    _require_recording(path)
    with path.open("rb") as stream:
        try:
            reader = make_reader(stream)
            items = [
                (c.topic, m.log_time, m.data)
                for _, c, m in reader.iter_messages(log_time_order=True)
                if _VIEW not in c.metadata
            ]
        except READ_ERRORS:
            items = None
    if items is None:
        items = list(_stream_messages(path))
        items.sort(key=lambda item: item[1])
    for topic, log_time, data in items:
        yield Recorded(topic, log_time, frame_from_json(data))


def _stream_messages(path: Path) -> Iterator[tuple[str, int, bytes]]:
    """Read record by record, as far as the file goes (a recorder killed mid-write has no summary)."""
    channels: dict[int, str] = {}
    with path.open("rb") as stream:
        reader = StreamReader(stream, skip_magic=False)
        try:
            for record in reader.records:
                if isinstance(record, McapChannel) and _VIEW not in record.metadata:
                    channels[record.id] = record.topic
                elif isinstance(record, McapMessage) and record.channel_id in channels:
                    yield channels[record.channel_id], record.log_time, record.data
                elif isinstance(record, McapSchema):
                    continue
        except READ_ERRORS as exc:
            log.info("recording %s ends early (%s); read what it holds", path, type(exc).__name__)


def is_complete(path: str | Path) -> bool:
    """Whether a recording has its summary and index, as a clean stop writes them."""
    with Path(path).open("rb") as stream:
        try:
            return make_reader(stream).get_summary() is not None
        except READ_ERRORS:
            return False


@dataclass(frozen=True)
class Recovery:
    """What :func:`recover` found in a cut recording and wrote out."""

    out: Path
    messages: int
    channels: int
    #: Messages whose channel was lost with the cut part of the file.
    orphans: int


def recover(path: str | Path, out: str | Path) -> Recovery:
    """Rewrite a recording cut short (``kill -9``: no summary) as a complete, indexed MCAP file.

    Reads record by record as far as the file goes and writes every schema, channel, metadata record and
    message found into ``out`` (through a temporary file and a rename, so ``out`` is never half-written).
    """
    path, out = Path(path), Path(out)
    _require_recording(path)
    with atomic_file(out, sync=False) as sink:
        return _copy_records(path, sink, out)


def _copy_records(path: Path, sink: IO[bytes], out: Path) -> Recovery:
    writer = Writer(sink)
    started = False
    schemas: dict[int, int] = {0: 0}  # the source's ids to the copy's; 0 is "no schema" in both
    channels: dict[int, int] = {}
    messages = orphans = 0

    def start(profile: str = PROFILE, library: str = "tactile-mw") -> None:
        nonlocal started
        if not started:
            writer.start(profile=profile, library=library)
            started = True

    with path.open("rb") as stream:
        reader = StreamReader(stream, skip_magic=False)
        try:
            for record in reader.records:
                if isinstance(record, McapHeader):
                    start(record.profile, record.library)
                    continue
                start()
                if isinstance(record, McapSchema) and record.id not in schemas:
                    schemas[record.id] = writer.register_schema(record.name, record.encoding, record.data)
                elif isinstance(record, McapChannel) and record.id not in channels:
                    channels[record.id] = writer.register_channel(
                        topic=record.topic,
                        message_encoding=record.message_encoding,
                        schema_id=schemas.get(record.schema_id, 0),
                        metadata=dict(record.metadata),
                    )
                elif isinstance(record, McapMetadata):
                    writer.add_metadata(record.name, dict(record.metadata))
                elif isinstance(record, McapMessage):
                    channel = channels.get(record.channel_id)
                    if channel is None:
                        orphans += 1
                        continue
                    writer.add_message(
                        channel,
                        log_time=record.log_time,
                        data=record.data,
                        publish_time=record.publish_time,
                        sequence=record.sequence,
                    )
                    messages += 1
        except READ_ERRORS as exc:
            log.info("recording %s ends early (%s); recovered what it holds", path, type(exc).__name__)
    start()
    writer.finish()
    return Recovery(out, messages, len(channels), orphans)


def play(
    node: Node,
    path: str | Path,
    *,
    rate: float | None = 1.0,
    loop: bool = False,
    remap: dict[str, str] | None = None,
    stop: threading.Event | None = None,
    on_message: Callable[[Recorded], None] | None = None,
) -> int:
    """Republish a recording; ``rate=None`` is as fast as possible. Returns how many samples were sent."""
    messages = list(read_messages(path))
    if not messages:
        raise DataError(f"{path} holds no messages")
    remap = remap or {}
    publishers: dict[str, zenoh.Publisher] = {}
    stop = stop or threading.Event()
    sent = 0
    while not stop.is_set():
        start_wall = time.monotonic()
        first = messages[0].log_time_ns
        for item in messages:
            if rate is not None:
                due = start_wall + (item.log_time_ns - first) / 1e9 / rate
                if stop.wait(max(0.0, due - time.monotonic())):
                    return sent
            port = remap.get(item.port, item.port)
            publisher = publishers.get(port)
            if publisher is None:
                publisher = publishers[port] = node.session.declare_publisher(
                    node.key(port), congestion_control=zenoh.CongestionControl.BLOCK
                )
            publisher.put(encode_frame(item.frame))
            sent += 1
            if on_message is not None:
                on_message(item)
        if not loop:
            break
    for publisher in publishers.values():
        publisher.undeclare()
    return sent


@dataclass(frozen=True)
class ChannelSummary:
    """One channel of a recording, as ``tmw recording info`` shows it."""

    topic: str
    schema: str
    messages: int
    first_ns: int | None
    last_ns: int | None
    view_of: str | None
    """The port a derived channel (a heat map) is a view of; None for a port's own channel."""


@dataclass(frozen=True)
class RecordingSummary:
    """What a recording holds: its channels with message counts and times, and its metadata."""

    path: Path
    size_bytes: int
    complete: bool
    """Whether it has its summary and index; a cut file is counted by reading it record by record."""
    channels: tuple[ChannelSummary, ...]
    metadata: dict[str, dict[str, str]]

    @property
    def messages(self) -> int:
        return sum(c.messages for c in self.channels)

    @property
    def start_ns(self) -> int | None:
        firsts = [c.first_ns for c in self.channels if c.first_ns is not None]
        return min(firsts) if firsts else None

    @property
    def end_ns(self) -> int | None:
        lasts = [c.last_ns for c in self.channels if c.last_ns is not None]
        return max(lasts) if lasts else None

    @property
    def duration_s(self) -> float:
        start, end = self.start_ns, self.end_ns
        return (end - start) / 1e9 if start is not None and end is not None else 0.0


def summarize(path: str | Path) -> RecordingSummary:
    """Channels, counts, times and metadata of a recording, complete or cut short (like ``ros2 bag info``)."""
    path = Path(path)
    _require_recording(path)
    schemas: dict[int, str] = {}
    channels: dict[int, McapChannel] = {}
    counts: dict[int, list[int]] = {}  # channel id -> [messages, first log time, last log time]
    metadata: dict[str, dict[str, str]] = {}
    complete = is_complete(path)
    with path.open("rb") as stream:
        reader = StreamReader(stream, skip_magic=False)
        try:
            for record in reader.records:
                if isinstance(record, McapSchema):
                    schemas[record.id] = record.name
                elif isinstance(record, McapChannel):
                    channels.setdefault(record.id, record)
                elif isinstance(record, McapMetadata):
                    metadata[record.name] = dict(record.metadata)
                elif isinstance(record, McapMessage):
                    seen = counts.setdefault(record.channel_id, [0, record.log_time, record.log_time])
                    seen[0] += 1
                    seen[1] = min(seen[1], record.log_time)
                    seen[2] = max(seen[2], record.log_time)
        except READ_ERRORS as exc:
            log.info("recording %s ends early (%s); summarised what it holds", path, type(exc).__name__)
    summaries = []
    for cid, channel in sorted(channels.items(), key=lambda item: item[1].topic):
        found = counts.get(cid)
        summaries.append(
            ChannelSummary(
                topic=channel.topic,
                schema=schemas.get(channel.schema_id, ""),
                messages=found[0] if found else 0,
                first_ns=found[1] if found else None,
                last_ns=found[2] if found else None,
                view_of=channel.metadata.get(_VIEW),
            )
        )
    return RecordingSummary(path, path.stat().st_size, complete, tuple(summaries), metadata)
