"""The daemon's binary log: a stream of msgpack records, written so that a `kill -9` loses at most a partial one.

File layout: concatenated msgpack maps, nothing else (no framing, no index), so the file can be read while it is
written and cut anywhere. Each record is ``{"kind": str, "mono_s": float, "utc_s": float, "data": {...}}``:
`mono_s` is the monotonic clock (intervals, ordering; unaffected by clock steps), `utc_s` the system clock in
seconds since the epoch (when, for people and for matching other logs). The first record is always of kind
``version`` and carries the format name, its version and the table of kinds below, so a log describes itself.

Durability: each record is packed whole and handed to the kernel with one ``write`` on an ``O_APPEND`` file
descriptor, with no user-space buffer. Once `write` returns the record survives the death of the process (kill -9,
a crash); what it cannot survive is losing power before the page cache reaches the disk, which a background
thread bounds by an ``fsync`` every `fsync_interval_s` (1 s by default) when anything was written. Only a record
being written at the instant of death can be cut short; `LogReader` reads everything before it and says where
and how many bytes the incomplete tail has.

Replay: `LogReader.records(kinds=...)` yields the records of the given kinds in file order (which is time
order), e.g. ``owtt`` and ``environment`` to drive ranging again, ``range`` and ``nav`` to compare with.
"""

from __future__ import annotations

import math
import os
import threading
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from enum import Enum
from pathlib import Path
from typing import Iterable, Iterator

import msgpack
import numpy as np

from .errors import DaemonError

__all__ = ["LOG_FORMAT", "LOG_VERSION", "RecordKind", "KINDS", "RecorderError", "LogFormatError", "Recorder",
           "Record", "TailStatus", "LogReader", "utc_iso"]

LOG_FORMAT = "virtual-ocean-log"
LOG_VERSION = 1


@dataclass(frozen=True)
class RecordKind:
    """A kind of record: its name, what it means, and the data fields every record of it carries."""

    name: str
    description: str
    fields: tuple[str, ...]


# The one table of record kinds. Records may carry more fields than listed; the listed ones are required.
KINDS: dict[str, RecordKind] = {k.name: k for k in (
    RecordKind("version", "head of every log: format, version, software, start time, this table",
               ("format", "log_version", "software", "started_utc", "kinds")),
    RecordKind("line_rx", "a line received from the modem, without CR LF (str, or bytes if not ASCII)", ("line",)),
    RecordKind("line_tx", "a line written to the modem, without CR LF", ("line",)),
    RecordKind("message_rx", "an acoustic message decoded from a received frame (values as the codec gives them)",
               ("name", "values")),
    RecordKind("message_tx", "an acoustic message handed to the modem for transmission", ("name", "values")),
    RecordKind("owtt", "a one-way travel time measured from a beacon: the input of ranging",
               ("beacon", "t_s", "owtt_s")),
    RecordKind("range", "the range made from one OWTT (fallback: no ray arrival or out of time budget)",
               ("beacon", "t_s", "owtt_s", "range_m", "fallback")),
    RecordKind("nav", "a navigation update: the estimate after one range (outcome: accepted, gated, fix, ...)",
               ("t_s", "x_m", "y_m", "vx_mps", "vy_mps", "sigma_h_m", "outcome")),
    RecordKind("velocity", "a dead-reckoning velocity from the navigation socket (m/s east, north; 1-sigma per axis)",
               ("t_s", "vx_mps", "vy_mps", "sigma_mps")),
    RecordKind("fix", "a position fix from the navigation socket (camp frame, m; 1-sigma per axis) and what the filter"
               " did with it (fused, reset, initialised)", ("t_s", "x_m", "y_m", "sigma_m", "outcome")),
    RecordKind("environment", "an environment command's decision and the state after it", ("result", "state")),
    RecordKind("event", "anything else worth keeping: start, stop, reconnect, an error", ("what",)),
)}


class RecorderError(DaemonError):
    """A record cannot be written (unknown kind, missing field, a value msgpack cannot hold, a disk error)."""


class LogFormatError(RecorderError):
    """A file is not a Virtual Ocean log, or of a version this software does not read."""


def utc_iso(utc_s: float) -> str:
    """UTC seconds since the epoch as ``YYYY-mm-ddTHH:MM:SS.mmmZ``."""
    return datetime.fromtimestamp(utc_s, timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%f")[:-3] + "Z"


def _software() -> str:
    try:
        from importlib.metadata import version

        return f"virtual-ocean {version('virtual-ocean')}"
    except Exception:  # not installed as a distribution (a bare checkout): the name is enough
        return "virtual-ocean (not installed)"


def _plain(value):
    """msgpack's hook for what it does not know: numpy values and arrays, enums, tuples of them, sets."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Enum):
        return value.name
    if isinstance(value, (set, frozenset)):
        return sorted(value)
    if hasattr(value, "items"):  # MappingProxyType and other read-only mappings
        return dict(value.items())
    raise TypeError(f"cannot record a {type(value).__name__}: {value!r}")


class Recorder:
    """Appends records to a new log file; see the module docstring for what survives what.

    Thread-safe (the serial loop and the ranging worker both write). `mono` and `utc` are the clocks used when a
    record's times are not given. The file must not exist: a log is never appended to after its head.
    """

    def __init__(self, path: Path | str, *, fsync_interval_s: float | None = 1.0, mono=time.monotonic, utc=time.time,
                 header: dict | None = None):
        self.path = Path(path)
        self._mono, self._utc = mono, utc
        self._lock = threading.Lock()
        self._packer = msgpack.Packer(default=_plain, use_bin_type=True)
        self.records_written = 0
        self.bytes_written = 0
        self._unsynced = False
        try:
            self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_APPEND, 0o644)
        except OSError as exc:
            raise RecorderError(f"{self.path}: cannot create the log ({exc.strerror})") from None
        head = {"format": LOG_FORMAT, "log_version": LOG_VERSION, "software": _software(),
                "started_utc": utc_iso(self._utc()), "kinds": {k.name: list(k.fields) for k in KINDS.values()}}
        self.write("version", {**(header or {}), **head})
        self._stop = threading.Event()
        self._syncer = None
        if fsync_interval_s is not None:
            if not (math.isfinite(fsync_interval_s) and fsync_interval_s > 0):
                raise RecorderError(f"fsync_interval_s must be > 0 or None, got {fsync_interval_s!r}")
            self._syncer = threading.Thread(target=self._sync_loop, args=(fsync_interval_s,), name="recorder-fsync",
                                            daemon=True)
            self._syncer.start()

    @classmethod
    def create(cls, directory: Path | str, prefix: str = "vo", **kwargs) -> "Recorder":
        """A new log in `directory` named by the UTC start time, e.g. ``vo-20200310T163800Z.volog``."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
        path = directory / f"{prefix}-{stamp}.volog"
        n = 1
        while path.exists():
            path = directory / f"{prefix}-{stamp}-{n}.volog"
            n += 1
        return cls(path, **kwargs)

    def write(self, kind: str, data: dict | None = None, *, mono_s: float | None = None, utc_s: float | None = None,
              **fields) -> None:
        """Append one record of `kind` with `data` (and/or keyword fields). Raises `RecorderError`."""
        spec = KINDS.get(kind)
        if spec is None:
            raise RecorderError(f"unknown record kind {kind!r}; known: {', '.join(KINDS)}")
        payload = {**(data or {}), **fields}
        missing = [f for f in spec.fields if f not in payload]
        if missing:
            raise RecorderError(f"{kind} record lacks field(s) {missing} (has {sorted(payload)})")
        record = {"kind": kind, "mono_s": float(self._mono() if mono_s is None else mono_s),
                  "utc_s": float(self._utc() if utc_s is None else utc_s), "data": payload}
        with self._lock:
            try:
                packed = self._packer.pack(record)
            except (TypeError, ValueError, OverflowError) as exc:
                self._packer.reset()
                raise RecorderError(f"{kind} record cannot be packed: {exc}") from None
            if self._fd < 0:
                raise RecorderError(f"{self.path}: the log is closed")
            view = memoryview(packed)
            try:
                while view:  # a regular file takes it all at once; a short write (disk nearly full) goes on
                    view = view[os.write(self._fd, view):]
            except OSError as exc:
                raise RecorderError(f"{self.path}: write failed ({exc.strerror}); {len(view)} bytes of a {kind}"
                                    f" record lost") from None
            self.records_written += 1
            self.bytes_written += len(packed)
            self._unsynced = True

    def sync(self) -> None:
        """fsync now (the background thread does it every `fsync_interval_s`)."""
        with self._lock:
            if self._fd < 0 or not self._unsynced:
                return
            self._unsynced = False
            fd = os.dup(self._fd)  # fsync outside the lock (it can take tens of ms) on a descriptor close() leaves alone
        try:
            os.fsync(fd)
        finally:
            os.close(fd)

    def _sync_loop(self, interval_s: float) -> None:
        while not self._stop.wait(interval_s):
            try:
                self.sync()
            except OSError:
                pass  # the next write reports the disk's trouble to the caller; this thread only bounds power loss

    def close(self) -> None:
        if self._syncer is not None:
            self._stop.set()
            self._syncer.join()
        with self._lock:
            if self._fd >= 0:
                os.fsync(self._fd)
                os.close(self._fd)
                self._fd = -1

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ---------------------------------------------------------------------------------------------------- reading

@dataclass(frozen=True)
class Record:
    """One record read back from a daemon log: its kind, monotonic and UTC time (s), values, and where it is."""

    kind: str
    mono_s: float
    utc_s: float
    data: dict
    offset: int  # byte offset of the record in the file


@dataclass(frozen=True)
class TailStatus:
    """How the file ended: ``complete``, ``truncated`` (an incomplete last record, as a kill -9 can leave) or
    ``corrupt`` (bytes that are not a record). `offset` and `bytes` locate what was not read."""

    state: str
    offset: int
    bytes: int
    message: str


class LogReader:
    """Reads a log written by `Recorder`: `header` (the version record's data), `records(kinds)`, then `tail`."""

    def __init__(self, path: Path | str):
        self.path = Path(path)
        self.tail: TailStatus | None = None
        scan = self._scan()
        first = next(scan, None)
        scan.close()  # only the head was wanted: close the file now
        if first is None or first.kind != "version" or first.data.get("format") != LOG_FORMAT:
            raise LogFormatError(f"{self.path}: not a Virtual Ocean log (no {LOG_FORMAT} version record at its head)")
        if first.data.get("log_version") != LOG_VERSION:
            raise LogFormatError(f"{self.path}: log version {first.data.get('log_version')!r}; this software reads"
                                 f" {LOG_VERSION}")
        self.header = first.data
        self.tail = None

    def records(self, kinds: Iterable[str] | None = None) -> Iterator[Record]:
        """Records in file (= time) order, only those of `kinds` if given; `tail` is set when the end is reached."""
        wanted = None if kinds is None else set(kinds)
        if wanted is not None:
            unknown = wanted - set(KINDS)
            if unknown:
                raise RecorderError(f"unknown record kind(s) {sorted(unknown)}; known: {', '.join(KINDS)}")
        for record in self._scan():
            if wanted is None or record.kind in wanted:
                yield record

    def _scan(self) -> Iterator[Record]:
        self.tail = None
        size = self.path.stat().st_size
        with open(self.path, "rb") as handle:
            unpacker = msgpack.Unpacker(handle, raw=False, strict_map_key=False)
            offset = 0
            while True:
                try:
                    obj = unpacker.unpack()
                except msgpack.OutOfData:
                    break
                except (ValueError, msgpack.UnpackException) as exc:  # FormatError, StackError, ExtraData ...
                    self.tail = TailStatus("corrupt", offset, size - offset, f"not a record at byte {offset}: {exc}")
                    return
                if not (isinstance(obj, dict) and isinstance(obj.get("kind"), str) and isinstance(obj.get("data"), dict)
                        and isinstance(obj.get("mono_s"), float) and isinstance(obj.get("utc_s"), float)):
                    self.tail = TailStatus("corrupt", offset, size - offset, f"not a record at byte {offset}")
                    return
                yield Record(obj["kind"], obj["mono_s"], obj["utc_s"], obj["data"], offset)
                offset = unpacker.tell()
        if offset < size:
            self.tail = TailStatus("truncated", offset, size - offset,
                                   f"the last {size - offset} bytes (from byte {offset}) are an incomplete record:"
                                   " the log was cut while it was written (e.g. kill -9); everything before is intact")
        else:
            self.tail = TailStatus("complete", size, 0, "complete")
