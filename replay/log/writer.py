"""LogWriter: one session → one MCAP file (profile ros2, cdr messages, ros2msg schemas)."""

from __future__ import annotations

import json
import os
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from types import TracebackType
from typing import Any, BinaryIO, Callable, Mapping

from mcap.writer import CompressionType, Writer as McapWriter

from replay.log import types as T
from replay.log.errors import LogError
from replay.log.fastcdr import fast_cdr
from replay.log.messages import msgtype_of, to_ros

# A fixed library string: the bytes of a log do not depend on the mcap
# package's version string, only on this format's version.
LIBRARY = "vslam-explore-log/1"


class _Background:
    """Runs the MCAP writer's calls, in order, on one background thread.

    Chunk compression (zstd) and file writes release the GIL, so they overlap with the
    recorder's next tick instead of adding to it.  One thread and a FIFO keep the
    bytes exactly those of writing inline.  At most ``max_pending`` calls wait; the
    first error (a full disk) stops the calls behind it and is raised to the caller
    at its next call, as the OSError it was.

    With ``inline`` the calls run at once on the caller's thread (same bytes, same
    errors): where the caller itself holds the GIL most of the time, as a SLAM re-run
    does, the thread only takes turns with it.
    """

    def __init__(self, max_pending: int = 64, inline: bool = False) -> None:
        self._pool = None if inline else ThreadPoolExecutor(max_workers=1, thread_name_prefix="vslam-log-writer")
        self._pending: deque[Future] = deque()
        self._max = max_pending
        self._error: BaseException | None = None

    def _run(self, fn: Callable[..., Any], args: tuple, kwargs: dict) -> Any:
        if self._error is not None:
            return None
        try:
            return fn(*args, **kwargs)
        except BaseException as err:
            self._error = err
            raise

    def submit(self, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Future:
        if self._error is not None and not self._pending:
            raise self._error
        while self._pending and (self._pending[0].done() or len(self._pending) >= self._max):
            self._pending.popleft().result()
        if self._pool is None:
            fut: Future = Future()
            try:
                fut.set_result(self._run(fn, args, kwargs))
            except BaseException as err:  # noqa: BLE001  (raised at the caller's next call)
                fut.set_exception(err)
            return fut
        fut = self._pool.submit(self._run, fn, args, kwargs)
        self._pending.append(fut)
        return fut

    def call(self, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        """Run ``fn`` after everything submitted before it and return its result."""
        self.drain()
        if self._error is not None:
            raise self._error
        return fn(*args, **kwargs)

    def drain(self) -> None:
        while self._pending:
            self._pending.popleft().result()

    def shutdown(self, *, raise_errors: bool = True) -> None:
        try:
            if raise_errors:
                self.drain()
        finally:
            self._pending.clear()
            if self._pool is not None:
                self._pool.shutdown(wait=True)


class LogWriter:
    """Writes messages, metadata and attachments to one MCAP file.

    Chunks are zstd-compressed and closed (and flushed to the OS) whenever
    ``chunk_seconds`` of log time have passed since the chunk's first message
    or it holds ``chunk_bytes`` of messages (at the next new log time), so a killed writer loses at most
    about ``chunk_seconds`` of log. No wall-clock value enters the file: the same
    calls give the same bytes.

    Usage::

        with LogWriter("session.mcap") as log:
            log.add_metadata("seeds", {"scene": "7"})
            log.write("/camera/color/image_raw", rgb, t_ns)    # numpy (H,W,3) uint8
            log.write("/slam/status", SlamStatus(...), t_ns)
    """

    def __init__(self, path: str | os.PathLike[str] | BinaryIO, *, chunk_seconds: float = 1.0,
                 chunk_bytes: int = 1 << 20, compression: str = "zstd", background: bool = True) -> None:
        """Open ``path`` (truncating it) or write to a binary stream.

        Args:
            path: output file, or an open binary stream (not closed by the writer).
            chunk_seconds: the longest stretch of log time one chunk may hold.
            chunk_bytes: close a chunk once its messages reach this many bytes.
            compression: "zstd", "lz4" or "none".
            background: run the MCAP calls (chunk compression, file writes) on a writer
                thread; False writes on the caller's thread.  The bytes are the same.

        Raises:
            LogError: the file cannot be created, or an unknown compression.
        """
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE}.get(compression)
        if comp is None:
            raise LogError(f"unknown compression {compression!r}: valid are zstd, lz4, none")
        if isinstance(path, (str, os.PathLike)):
            self.path: Path | None = Path(path)
            try:
                self._stream: BinaryIO = open(self.path, "wb")
            except OSError as err:
                raise LogError(f"cannot create {self.path}: {err.strerror}") from err
            self._owns_stream = True
        else:
            self.path, self._stream, self._owns_stream = None, path, False
        self._chunk_ns = int(round(chunk_seconds * 1e9))
        self._chunk_bytes = chunk_bytes
        # Chunks are closed here, never by size inside mcap, so that the time rule holds.
        self._mcap = McapWriter(self._stream, chunk_size=1 << 62, compression=comp)
        self._mcap.start(profile=T.PROFILE, library=LIBRARY)
        self._bg = _Background(inline=not background)
        self._inflight: Future | None = None   # the last chunk's flush, until it is done
        # the messages of the current log instant, handed to the writer thread in one call
        # when time advances (one hand-over per tick instead of one per message)
        self._batch: list[tuple[int, int, bytes, int]] = []
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, tuple[int, str]] = {}  # topic → (channel id, msgtype)
        self._counts: dict[str, int] = {}
        self._chunk_start: int | None = None
        self._chunk_fill = 0
        self._first_ns: int | None = None
        self._last_ns = 0
        self._closed = False

    # --- channels --------------------------------------------------------------------

    def register(self, topic: str, msgtype: str | None = None, *, latched: bool | None = None,
                 schema: tuple[str, bytes] | None = None,
                 channel_metadata: Mapping[str, str] | None = None) -> int:
        """Declare a topic (done implicitly by the first :meth:`write`); returns its channel id.

        Args:
            topic: the topic name.
            msgtype: its ROS 2 type; default from the topic table.
            latched: transient-local QoS; default from the topic table.
            schema: (encoding, data) to store instead of the typestore's ros2msg text
                (used when copying channels of another log).
            channel_metadata: channel metadata instead of rosbag2's QoS record.

        Raises:
            LogError: an unknown topic without a type, or a type the typestore lacks.
        """
        if topic in self._channels:
            return self._channels[topic][0]
        spec = T.TOPICS.get(topic)
        msgtype = msgtype or (spec.msgtype if spec else None)
        if msgtype is None:
            raise LogError(f"topic {topic!r} is not in the topic table: give its message type")
        if schema is None and msgtype not in T.typestore().types:
            raise LogError(f"unknown message type {msgtype!r}")
        self._submit_batch()   # records stay in call order
        if msgtype not in self._schemas:
            enc, data = schema or (T.SCHEMA_ENCODING, T.schema_text(msgtype).encode())
            self._schemas[msgtype] = self._bg.call(self._mcap.register_schema, msgtype, enc, data)
        if channel_metadata is None:
            lat = latched if latched is not None else bool(spec and spec.latched)
            channel_metadata = {"offered_qos_profiles": T.qos_profiles(lat)}
        cid = self._bg.call(self._mcap.register_channel, topic, T.MESSAGE_ENCODING, self._schemas[msgtype],
                            dict(channel_metadata))
        self._channels[topic] = (cid, msgtype)
        self._counts[topic] = 0
        return cid

    # --- messages --------------------------------------------------------------------

    def write(self, topic: str, value: Any, log_time_ns: int, *, frame_id: str | None = None) -> None:
        """Encode a value (or a ROS message object) and append it to ``topic``.

        Args:
            topic: the topic; registered on first use (type from the topic table,
                else from the value).
            value: a plain value a codec knows (numpy image, PinholeCamera,
                OccupancyGrid, Twist, Pose, ...) or a rosbags message object.
            log_time_ns: session time in nanoseconds; also the header stamp.
            frame_id: header frame; default from the topic table.

        Raises:
            LogError: time runs backwards, or the value does not fit the topic.
        """
        if topic not in self._channels:
            spec = T.TOPICS.get(topic)
            self.register(topic, spec.msgtype if spec else msgtype_of(value))
        msgtype = self._channels[topic][1]
        if frame_id is None:
            spec = T.TOPICS.get(topic)
            frame_id = spec.frame_id if spec else ""
        # the hot per-tick types have direct encoders (the typestore's bytes, tested)
        data = fast_cdr(value, msgtype, log_time_ns, frame_id)
        if data is None:
            data = bytes(T.typestore().serialize_cdr(to_ros(value, msgtype, log_time_ns, frame_id), msgtype))
        self.write_raw(topic, data, log_time_ns)

    def write_raw(self, topic: str, data: bytes, log_time_ns: int) -> None:
        """Append already CDR-encoded bytes to a registered topic.

        Raises:
            LogError: an unregistered topic, a closed writer, or time running backwards.
        """
        if self._closed:
            raise LogError("the log writer is closed")
        entry = self._channels.get(topic)
        if entry is None:
            raise LogError(f"topic {topic!r} is not registered")
        t = int(log_time_ns)
        if t < self._last_ns:
            raise LogError(f"log time runs backwards on {topic}: {t} ns after {self._last_ns} ns")
        if t != self._last_ns:
            self._submit_batch()
        # A chunk closes only where log time advances: the messages of one instant (a
        # tick's images and the SLAM outputs computed from them) never straddle two
        # chunks, so a killed recording loses whole ticks, never half of one.
        if t != self._last_ns and self._inflight is not None:
            # the chunk closed at the last instant is compressed and on disk before a new
            # instant begins: a killed writer still loses only the open chunk
            self._bg.drain()
            self._inflight = None
        if self._chunk_start is not None and t != self._last_ns and (
                t - self._chunk_start >= self._chunk_ns or self._chunk_fill >= self._chunk_bytes):
            self.flush()
        if self._chunk_start is None:
            self._chunk_start = t
        if self._first_ns is None:
            self._first_ns = t
        self._last_ns = t
        self._batch.append((entry[0], t, data, self._counts[topic]))
        self._counts[topic] += 1
        self._chunk_fill += len(data)

    def _submit_batch(self) -> None:
        if self._batch:
            batch, self._batch = self._batch, []
            self._bg.submit(self._add_messages, batch)

    def _add_messages(self, batch: list[tuple[int, int, bytes, int]]) -> None:
        add = self._mcap.add_message
        for cid, t, data, seq in batch:
            add(cid, log_time=t, data=data, publish_time=t, sequence=seq)

    def flush(self) -> None:
        """Close the open chunk and flush it to the operating system."""
        self._submit_batch()
        if self._chunk_start is not None:
            self._inflight = self._bg.submit(self._mcap.flush)
            self._chunk_start, self._chunk_fill = None, 0

    # --- metadata and attachments ----------------------------------------------------

    def add_metadata(self, name: str, data: Mapping[str, Any]) -> None:
        """Write a Metadata record; values that are not strings are stored as JSON.

        Args:
            name: record name, e.g. "scene", "seeds", "config", "versions".
            data: string keys; string values as they are, others as JSON text.
        """
        self.flush()
        self._bg.submit(self._mcap.add_metadata, name, {str(k): v if isinstance(v, str) else
                                                        json.dumps(v, sort_keys=True) for k, v in data.items()})

    def add_attachment(self, name: str, media_type: str, data: bytes, log_time_ns: int | None = None) -> None:
        """Attach a file (scene JSON, config TOML, ground-truth map PNG).

        Args:
            name: file name, e.g. "scene.json".
            media_type: e.g. "application/json", "application/toml", "image/png".
            data: the file's bytes.
            log_time_ns: when it was recorded; default the last message time.
        """
        self.flush()
        t = self._last_ns if log_time_ns is None else int(log_time_ns)
        self._bg.submit(self._mcap.add_attachment, create_time=t, log_time=t, name=name,
                        media_type=media_type, data=bytes(data))

    # --- closing ---------------------------------------------------------------------

    def close(self) -> None:
        """Write the rosbag2 metadata record and the summary, then close the file."""
        if self._closed:
            return
        from replay.log.metadata import rosbag2_metadata
        self.flush()
        topics = [(topic, msgtype, self._counts[topic]) for topic, (_, msgtype) in self._channels.items()]
        self._bg.submit(self._mcap.add_metadata, "rosbag2", {"serialized_metadata": rosbag2_metadata(
            topics, self._first_ns or 0, self._last_ns)})
        self._bg.submit(self._mcap.finish)
        self._bg.shutdown()
        self._closed = True
        if self._owns_stream:
            self._stream.close()

    def abort(self) -> None:
        """Close the file without a summary (as a killed writer would leave it)."""
        if not self._closed:
            self._closed = True
            # best effort: after a write error (a full disk) what is on disk stays readable
            try:
                self.flush()
                self._bg.drain()
            except Exception:  # noqa: BLE001  (the error was reported where it happened)
                pass
            self._bg.shutdown(raise_errors=False)
            if self._owns_stream:
                try:
                    self._stream.close()
                except OSError:
                    pass

    @property
    def message_counts(self) -> dict[str, int]:
        """Messages written so far, per topic."""
        return dict(self._counts)

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        # A session that dies of an exception still gets a complete, indexed file
        # of what it wrote; only a failing close leaves it unfinished.
        try:
            self.close()
        except Exception:
            self.abort()
            if exc_type is None:
                raise
