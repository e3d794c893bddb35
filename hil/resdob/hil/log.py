"""MCAP run logs: recording (zstd chunks, JSON-schema topics) and tolerant reading.

Every run writes raw CAN frames (``/can/rx``, ``/can/tx``) and decoded topics
(state, actions, DOB estimate, barriers, timing, events) as JSON messages with
JSON Schemas, and with a :class:`~resdob.hil.foxglove.FoxgloveTopics` also
Foxglove's well-known scene, pose, transform and log messages, so a log opens
in Foxglove's 3D and Log panels as is. Each schema is registered once, by name.
Payloads keep the harness clock's integer nanoseconds in ``t_ns``; the MCAP log
time is that plus ``time_offset_ns`` (a session puts the run's wall-clock start
there, so lock-step runs are not stamped from 1970); older logs have no offset.

Crash safety: a recording never destroys an existing file. It is written to
a new ``FILE.<random>.partial`` beside the target and renamed onto ``FILE``
only when it is closed after a run; a run that never started removes it. The
writer closes its chunk at least every ``flush_interval_ns`` of log time and
flushes the file, so a crash or ``kill -9`` leaves the ``.partial`` file
readable up to at most that much before the end.
:func:`read_log` reads such a file up to its last complete chunk and says
exactly how far it got.
"""

from __future__ import annotations

import json
import os
import tempfile
import threading
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Final

from mcap.records import Channel, Chunk, Footer, Message, Metadata
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from resdob.core import ResdobError, TimeNs, json_dumps, json_float
from resdob.firmware_bridge import CanFrame
from resdob.hil import foxglove

PROFILE: Final = "resdob-hil"
METADATA_NAME: Final = "resdob"

MAX_CHUNK_BYTES: Final = 64 * 2**20
"""Largest decompressed chunk a log may declare (the recorder writes 512 KiB chunks)."""
MIN_DECOMPRESSED_CAP: Final = 256 * 2**20
DECOMPRESSION_RATIO_CAP: Final = 50
"""A log may decompress to at most max(256 MiB, 50 × its file size) (resdob logs compress about 4.5×)."""


class LogFormatError(ResdobError):
    """A log whose content is not what a resdob log holds (wrong types, bad JSON, no steps)."""


_NUM = {"type": ["number", "string"], "description": "non-finite values are the strings inf, -inf, nan"}
_VEC = {"type": "array", "items": _NUM}


def _obj(props: Mapping[str, Any], title: str) -> dict[str, Any]:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "type": "object",
        "properties": {"t_ns": {"type": "integer"}, "step": {"type": "integer"}, **props},
    }


SCHEMAS: Final[dict[str, tuple[str, dict[str, Any]]]] = {
    "/can/rx": (
        "resdob.CanFrame",
        _obj(
            {
                "id": {"type": "integer"},
                "extended": {"type": "boolean"},
                "dlc": {"type": "integer"},
                "data": {"type": "string", "description": "payload as hex"},
            },
            "CAN frame",
        ),
    ),
    "/hil/state": ("resdob.State", _obj({"x": _VEC, "names": {"type": "array", "items": {"type": "string"}}}, "State")),
    "/hil/policy_action": ("resdob.Action", _obj({"u": _VEC}, "Policy action u_RL")),
    "/hil/filtered_action": (
        "resdob.FilteredAction",
        _obj(
            {
                "u": _VEC,
                "applied": _VEC,
                "feasible": {"type": "boolean"},
                "slack": _NUM,
                "solver": {"type": "string"},
                "fallback": {"type": ["string", "null"]},
                "intervention": _NUM,
                "intervened": {"type": "boolean"},
            },
            "Filtered action",
        ),
    ),
    "/hil/dob": (
        "resdob.Disturbance",
        _obj({"d_hat": _VEC, "bound": _NUM, "fault": {"type": ["string", "null"]}}, "DOB estimate"),
    ),
    "/hil/barriers": ("resdob.Barriers", _obj({"h": _VEC, "min": _NUM}, "Barrier values h_i(x)")),
    "/hil/timing": (
        "resdob.Timing",
        _obj(
            {
                "period_ns": {"type": "integer"},
                "compute_ns": {"type": "integer"},
                "latency_ns": {"type": ["integer", "null"]},
                "telemetry_age_ns": {"type": ["integer", "null"]},
                "deadline_missed": {"type": "boolean"},
            },
            "Loop timing",
        ),
    ),
    "/hil/events": (
        "resdob.Event",
        _obj({"kind": {"type": "string"}, "detail": {"type": "string"}}, "Watchdog and protocol events"),
    ),
    "/hil/task": (
        "resdob.Task",
        _obj(
            {
                "goal": _VEC,
                "trip": {"type": "integer"},
                "reward": _NUM,
                "cost": _NUM,
                "goal_reached": {"type": "boolean"},
            },
            "Commute task",
        ),
    ),
    "/hil/learning": (
        "resdob.Learning",
        _obj(
            {
                "kind": {
                    "type": "string",
                    "description": "policy_update, residual_submit, residual_swap, *_update_failed",
                },
                "n": {"type": "integer", "description": "residual update number"},
                "updates": {"type": "integer", "description": "policy updates swapped in so far"},
                "submitted": {"type": "integer"},
                "multiplier": _NUM,
                "policy_loss": _NUM,
                "value_loss_r": _NUM,
                "value_loss_c": _NUM,
                "approx_kl": _NUM,
                "loss": _NUM,
                "t_meas_ns": {"type": "integer"},
                "detail": {"type": "string"},
            },
            "On-car learning: PPO-Lagrangian updates and background residual updates",
        ),
    ),
}
SCHEMAS["/can/tx"] = SCHEMAS["/can/rx"]


def as_float(value: Any) -> float:
    """Inverse of the non-finite encoding (:func:`resdob.core.json_float`): ``"inf"`` → ``inf`` etc."""
    return json_float(value)


class McapRecorder:
    """Writes a run log; use as a context manager or call :meth:`close`.

    Args:
        path: Output ``.mcap`` file (replaced only once :meth:`close` keeps the recording).
        metadata: Run configuration (method, rates, arena, component configs),
            stored as the ``resdob`` metadata record, each value JSON-encoded.
        chunk_size: Uncompressed chunk size that closes a chunk (bytes).
        flush_interval_ns: Log time after which a chunk is closed and the file
            flushed even if the chunk is small: the most a crash can lose.
        time_offset_ns: Added to every record's ``t_ns`` to give its MCAP log
            time (payloads keep ``t_ns``): the wall-clock epoch of clock zero.
        foxglove_topics: Derives the Foxglove channels from the records written.
    """

    def __init__(
        self,
        path: str | Path,
        metadata: Mapping[str, Any] | None = None,
        *,
        chunk_size: int = 512 * 1024,
        flush_interval_ns: TimeNs = 1_000_000_000,
        time_offset_ns: TimeNs = 0,
        foxglove_topics: foxglove.FoxgloveTopics | None = None,
    ) -> None:
        self.path = Path(path)
        if self.path.is_dir():
            raise ResdobError(f"cannot record to {self.path}: it is a directory (give a file name)")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=self.path.parent, prefix=f"{self.path.name}.", suffix=".partial")
            # mkstemp makes the file owner-only; a finished log is an ordinary readable file
            os.fchmod(fd, 0o644)
        except OSError as err:
            raise ResdobError(f"cannot record to {self.path}: {err.strerror or err}") from err
        self.partial_path = Path(tmp)
        self._file: IO[bytes] = os.fdopen(fd, "wb")
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library="resdob")
        self._channels: dict[str, int] = {}
        self._fox = foxglove_topics
        schema_ids: dict[str, int] = {}
        topics = {**SCHEMAS, **(foxglove.SCHEMAS if foxglove_topics is not None else {})}
        for topic, (name, schema) in topics.items():
            if name not in schema_ids:
                data = json.dumps(schema).encode()
                schema_ids[name] = self._writer.register_schema(name=name, encoding="jsonschema", data=data)
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding="json", schema_id=schema_ids[name]
            )
        self.time_offset_ns = int(time_offset_ns)
        meta = {k: json_dumps(v) for k, v in (metadata or {}).items()}
        self._writer.add_metadata(METADATA_NAME, meta)
        self._writer.flush()
        self._flush_interval = int(flush_interval_ns)
        self._last_flush: TimeNs | None = None
        self._lock = threading.Lock()
        self._closed = False
        self.count = 0

    def write(self, topic: str, t_ns: TimeNs, obj: Mapping[str, Any]) -> None:
        """Log ``obj`` (a JSON-able mapping) on ``topic`` at log time ``t_ns``."""
        if topic not in self._channels:
            raise ResdobError(f"McapRecorder: unknown topic {topic!r}")
        payload = json_dumps({"t_ns": int(t_ns), **obj}, separators=(",", ":")).encode()
        with self._lock:
            if self._closed:
                return
            t = max(0, int(t_ns) + self.time_offset_ns)
            self._add(topic, t, payload)
            if self._fox is not None:
                for fox_topic, msg in self._fox.derive(topic, t, obj):
                    self._add(fox_topic, t, foxglove.encode(msg))
            if self._last_flush is None:
                self._last_flush = t
            elif t - self._last_flush >= self._flush_interval:
                self._writer.flush()
                self._last_flush = t

    def _add(self, topic: str, t: TimeNs, payload: bytes) -> None:
        self._writer.add_message(self._channels[topic], log_time=t, data=payload, publish_time=t, sequence=self.count)
        self.count += 1

    def frame(self, direction: str, frame: CanFrame) -> None:
        """Transport tap: log a raw frame on ``/can/rx`` or ``/can/tx``."""
        self.write(f"/can/{direction}", frame.t_ns, frame.to_json())

    def close(self, keep: bool = True) -> None:
        """Finish the file (summary, footer) and rename it onto :attr:`path`; idempotent.

        Args:
            keep: ``False`` deletes the recording instead (a run that never started must
                not replace a log of the same name).

        Raises:
            ResdobError: The finished file could not be renamed (it stays at :attr:`partial_path`).
        """
        if not self._finish():
            return
        if not keep:
            self.partial_path.unlink(missing_ok=True)
            return
        try:
            os.replace(self.partial_path, self.path)
        except OSError as err:
            raise ResdobError(
                f"cannot move the finished log onto {self.path}: {err.strerror or err}; it is at {self.partial_path}"
            ) from err

    def _finish(self) -> bool:
        """Write the summary and footer and close the file; ``False`` if that was done before."""
        with self._lock:
            if self._closed:
                return False
            self._closed = True
            try:
                self._writer.finish()
            finally:
                self._file.close()
        return True

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if exc_type is None:
            self.close()
        else:  # an error inside: the finished recording stays at partial_path, the target untouched
            self._finish()


class LogMessage:
    """One log message; its JSON payload is decoded on first access (replay skips what it does not need)."""

    __slots__ = ("_data", "_raw", "log_time_ns", "topic")

    def __init__(self, topic: str, log_time_ns: TimeNs, raw: bytes) -> None:
        self.topic = topic
        self.log_time_ns = log_time_ns
        self._raw = raw
        self._data: dict[str, Any] | None = None

    @property
    def data(self) -> dict[str, Any]:
        """The decoded payload.

        Raises:
            ResdobError: The payload is not valid JSON (a corrupt log the CRCs did not catch).
        """
        if self._data is None:
            where = f"message on {self.topic} at log time {self.log_time_ns} ns"
            try:
                data = json.loads(self._raw)
            except (ValueError, RecursionError) as err:
                raise LogFormatError(f"corrupt {where}: {type(err).__name__}: {str(err)[:200]}") from err
            if not isinstance(data, dict):
                raise LogFormatError(f"corrupt {where}: a JSON {type(data).__name__}, not an object")
            self._data = data
        return self._data

    def __repr__(self) -> str:
        return f"LogMessage({self.topic!r}, {self.log_time_ns})"


class LogReadError(ResdobError):
    """A log could not be read to its end.

    Attributes:
        path: The file.
        offset: End of the last complete record (chunk) read, in bytes.
        size: File size in bytes.
        messages_read: Messages decoded before the failure.
        last_log_time_ns: Log time of the last good message (``None`` if none).
    """

    def __init__(
        self, path: Path, offset: int, size: int, messages_read: int, last_log_time_ns: TimeNs | None, cause: str
    ) -> None:
        last = "no messages" if last_log_time_ns is None else f"last log time {last_log_time_ns / 1e9:.3f} s"
        super().__init__(
            f"{path}: log truncated or corrupt: readable up to byte {offset} of {size}, "
            f"{messages_read} messages ({last}); then: {cause}"
        )
        self.path = path
        self.offset = offset
        self.size = size
        self.messages_read = messages_read
        self.last_log_time_ns = last_log_time_ns
        self.cause = cause


@dataclass
class LogData:
    """Everything read from one log.

    Attributes:
        path: The file.
        metadata: Metadata records by name (string → string maps).
        topics: Messages per topic, in log order.
        complete: True when the footer was reached.
        error: The :class:`LogReadError` that stopped reading, if any (only
            with ``strict=False``).
    """

    path: Path
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    topics: dict[str, list[LogMessage]] = field(default_factory=dict)
    complete: bool = False
    error: LogReadError | None = None

    def messages(self, topic: str) -> list[LogMessage]:
        """Messages on ``topic`` (empty when the topic never appeared)."""
        return self.topics.get(topic, [])

    def meta(self, key: str, default: Any = None) -> Any:
        """A ``resdob`` metadata value, JSON-decoded.

        Raises:
            LogFormatError: The stored value is not JSON.
        """
        raw = self.metadata.get(METADATA_NAME, {}).get(key)
        if raw is None:
            return default
        try:
            return json.loads(raw)
        except (ValueError, TypeError, RecursionError) as err:
            raise LogFormatError(f"{self.path}: metadata {key!r} is not valid JSON ({type(err).__name__})") from err

    @property
    def message_count(self) -> int:
        """Messages read in total."""
        return sum(len(v) for v in self.topics.values())

    def iter_all(self) -> Iterator[LogMessage]:
        """Every message in log-time order."""
        allm = [m for msgs in self.topics.values() for m in msgs]
        return iter(sorted(allm, key=lambda m: m.log_time_ns))


def read_log(path: str | Path, *, strict: bool = True, max_decompressed_bytes: int | None = None) -> LogData:
    """Read a run log, validating chunk CRCs and bounding what it may decompress to.

    Args:
        path: The ``.mcap`` file.
        strict: Raise :class:`LogReadError` on a truncated/corrupt file; with
            ``False``, return what was read with ``error`` set.
        max_decompressed_bytes: Refuse a log whose chunks declare more than this in
            total (default: max(256 MiB, 50 × the file size)); no chunk may declare
            more than 64 MiB. A compression bomb is refused before it is inflated.

    Raises:
        LogReadError: The file ends early, fails a CRC, or declares too much data.
    """
    p = Path(path)
    if not p.is_file():
        raise ResdobError(f"{p}: no such log file")
    size = p.stat().st_size
    cap = (
        max(MIN_DECOMPRESSED_CAP, DECOMPRESSION_RATIO_CAP * size)
        if max_decompressed_bytes is None
        else max_decompressed_bytes
    )
    inflated = 0
    out = LogData(path=p)
    channels: dict[int, str] = {}
    last_t: TimeNs | None = None
    count = 0
    good = 0
    with open(p, "rb") as fh:
        try:
            for outer in StreamReader(fh, validate_crcs=True, record_size_limit=256 * 2**20, emit_chunks=True).records:
                good = fh.tell()
                if isinstance(outer, Chunk):
                    if outer.compression not in ("zstd", ""):
                        # lz4 inflates without a bound on its output: resdob logs never use it
                        raise ResdobError(f"chunk compression {outer.compression!r} is not accepted (zstd or none)")
                    inflated += outer.uncompressed_size
                    if outer.uncompressed_size > MAX_CHUNK_BYTES or inflated > cap:
                        raise ResdobError(
                            f"chunks declare {inflated} bytes decompressed (at most {cap} for this file, "
                            f"{MAX_CHUNK_BYTES} per chunk): refused before inflating"
                        )
                    inner: list[Any] = breakup_chunk(outer, validate_crc=True)
                else:
                    inner = [outer]
                for rec in inner:
                    _take(rec, channels, out)
                    if isinstance(rec, Message):
                        last_t = int(rec.log_time)
                        count += 1
        except Exception as err:  # mcap raises EndOfFile, CRC, magic, struct and zstd errors
            cause = type(err).__name__ + (f": {err}" if str(err) else "")
            if isinstance(err, EOFError) or type(err).__name__ == "EndOfFile":
                cause = "file ends before the MCAP footer (writer did not finish: crash or kill?)"
            error = LogReadError(p, good, size, count, last_t, cause)
            if strict:
                raise error from err
            out.error = error
    return out


def _take(rec: Any, channels: dict[int, str], out: LogData) -> None:
    """File one record of a log into ``out``."""
    if isinstance(rec, Channel):
        channels[rec.id] = rec.topic
    elif isinstance(rec, Message):
        topic = channels.get(rec.channel_id)
        if topic is None:
            raise ResdobError(f"message on undeclared channel {rec.channel_id}")
        out.topics.setdefault(topic, []).append(LogMessage(topic, int(rec.log_time), rec.data))
    elif isinstance(rec, Metadata):
        if not all(isinstance(k, str) and isinstance(v, str) for k, v in rec.metadata.items()):
            raise ResdobError(f"metadata record {rec.name!r} holds non-text entries")
        out.metadata[rec.name] = dict(rec.metadata)
    elif isinstance(rec, Footer):
        out.complete = True
