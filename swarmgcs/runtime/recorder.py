"""The per-run record: one MAVLink telemetry log per vehicle and one event log for the run.

Layout of a run folder::

    vehicle<ID>.tlog   every MAVLink frame received from and sent to vehicle ID, in order
    events.jsonl       one JSON object per line: {"t_s": ..., "kind": ..., <fields>}

The tlogs are in pymavlink's timestamped format, the one MAVProxy and Mission Planner write:
each frame is preceded by its 8-byte big-endian unsigned UNIX time in microseconds. They open with
``mavutil.mavlink_connection(path)``, ``mavlogdump.py`` and MAVExplorer. Both directions share one
file, as in MAVProxy; the frame's system id tells them apart.

Every write goes straight to the OS (unbuffered files, one ``write`` per record), so a record
survives the process being killed right after the call. It is not ``fsync``-ed: a power cut can
still lose the last seconds, and an fsync per message would stall the event loop.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import math
import os
import struct
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, BinaryIO

import numpy as np

from swarmgcs.errors import RecorderError

__all__ = ["EVENTS_FILE", "RunRecorder", "jsonable", "tlog_name"]

EVENTS_FILE = "events.jsonl"
_TIMESTAMP = struct.Struct(">Q")
_MAVLINK1_STX, _MAVLINK2_STX = 0xFE, 0xFD
_MAVLINK2_SIGNED = 0x01  # incompat_flags bit: a 13-byte signature follows the checksum


def tlog_name(vehicle_id: int) -> str:
    """File name of vehicle ``vehicle_id``'s tlog in a run folder, e.g. ``vehicle3.tlog``."""
    return f"vehicle{vehicle_id}.tlog"


def _frame_length(raw: bytes) -> int | None:
    """Length in bytes the MAVLink 1 or 2 frame starting ``raw`` declares; None if not a frame."""
    if len(raw) >= 10 and raw[0] == _MAVLINK2_STX:
        return 12 + raw[1] + (13 if raw[2] & _MAVLINK2_SIGNED else 0)
    if len(raw) >= 6 and raw[0] == _MAVLINK1_STX:
        return 8 + raw[1]
    return None


def jsonable(value: Any) -> Any:
    """``value`` as plain JSON types: numpy scalars become numbers, arrays nested lists, tuples
    lists, dataclasses dicts, enums their value, paths strings, bytes hex; NaN and ±inf become
    ``null`` (strict JSON has no NaN). Anything else becomes its ``repr`` rather than stopping a
    flight over a log line."""
    if value is None or isinstance(value, bool | int | str):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        return jsonable(value.item())
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple | set | frozenset):
        return [jsonable(v) for v in value]
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, enum.Enum):
        return jsonable(value.value)
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    if isinstance(value, bytes | bytearray):
        return bytes(value).hex()
    return repr(value)


class RunRecorder:
    """Writes one run's record into ``folder`` (created, with parents, if missing).

    One tlog per vehicle id is created at once, plus ``events.jsonl``. Files that already exist
    are never overwritten or appended to: a previous run's record stays intact.

    Raises:
        RecorderError: the folder or a file cannot be created, a log file already exists, or the
            vehicle ids are not distinct non-negative integers.
    """

    def __init__(self, folder: Path, vehicle_ids: Sequence[int]) -> None:
        ids = list(vehicle_ids)
        if any(isinstance(i, bool) or not isinstance(i, int | np.integer) or i < 0 for i in ids):
            raise RecorderError(f"vehicle ids must be non-negative integers, got {ids}")
        if len(set(ids)) != len(ids):
            raise RecorderError(f"vehicle ids must be distinct, got {ids}")
        self.folder = Path(folder)
        self._tlogs: dict[int, BinaryIO] = {}
        self._events: BinaryIO | None = None
        self._closed = False
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise RecorderError(f"cannot create run folder {self.folder}: {exc.strerror or exc}") from exc
        try:
            for i in ids:
                self._tlogs[int(i)] = self._create(self.folder / tlog_name(int(i)))
            self._events = self._create(self.folder / EVENTS_FILE)
        except BaseException:
            self.close()
            raise

    @staticmethod
    def _create(path: Path) -> BinaryIO:
        try:
            return open(path, "xb", buffering=0)  # noqa: SIM115 - closed in close()
        except FileExistsError:
            raise RecorderError(f"{path} already exists: record each run in a new folder") from None
        except OSError as exc:
            raise RecorderError(f"cannot create {path}: {exc.strerror or exc}") from exc

    @property
    def vehicle_ids(self) -> tuple[int, ...]:
        """Vehicle ids with a tlog, in the order given."""
        return tuple(self._tlogs)

    def tlog_path(self, vehicle_id: int) -> Path:
        """Path of ``vehicle_id``'s tlog."""
        return self.folder / tlog_name(vehicle_id)

    @property
    def events_path(self) -> Path:
        """Path of ``events.jsonl``."""
        return self.folder / EVENTS_FILE

    def record_mavlink(self, vehicle_id: int, raw: bytes, t_unix_s: float) -> None:
        """Append one MAVLink frame to ``vehicle_id``'s tlog, stamped ``t_unix_s`` (UNIX s).

        ``raw`` is exactly one whole MAVLink 1 or 2 frame as sent or received (for a parsed
        message, ``msg.get_msgbuf()``), not a stream chunk: the tlog format needs one timestamp
        per frame. The timestamp is stored rounded to the microsecond.

        Raises:
            RecorderError: recorder closed; unknown vehicle id; ``raw`` is not one whole frame;
                ``t_unix_s`` negative or not finite; the write fails (disk full, ...).
        """
        f = self._tlogs.get(vehicle_id)
        if f is None:
            self._check_open()
            raise RecorderError(f"no tlog for vehicle {vehicle_id} (have {list(self._tlogs)})")
        if not math.isfinite(t_unix_s) or t_unix_s < 0:
            raise RecorderError(f"timestamp must be a non-negative UNIX time in s, got {t_unix_s}")
        n = _frame_length(raw)
        if n is None or n != len(raw):
            raise RecorderError(
                f"record_mavlink needs exactly one whole MAVLink frame, got {len(raw)} bytes"
                + ("" if n is None else f" where the header declares {n}")
            )
        self._write(f, _TIMESTAMP.pack(round(t_unix_s * 1e6)) + bytes(raw))

    def event(self, kind: str, t_s: float, **fields: Any) -> None:
        """Append ``{"t_s": t_s, "kind": kind, **fields}`` as one line of ``events.jsonl``.

        ``t_s`` is the mission time in s. Field values go through :func:`jsonable` (numpy
        scalars and arrays, dataclasses, NaN as null, ...).

        Raises:
            RecorderError: recorder closed, or the write fails.
        """
        self._check_open()
        assert self._events is not None
        record = {"t_s": jsonable(t_s), "kind": str(kind), **jsonable(fields)}
        line = json.dumps(record, ensure_ascii=False, allow_nan=False, separators=(",", ":"))
        self._write(self._events, (line + "\n").encode())

    def _check_open(self) -> None:
        if self._closed:
            raise RecorderError(f"the run recorder of {self.folder} is closed")

    def _write(self, f: BinaryIO, data: bytes) -> None:
        self._check_open()
        view = memoryview(data)
        try:
            while view:  # an unbuffered write may be short; finish the record
                written = f.write(view)
                if not written:
                    raise OSError(f"write returned {written!r}")
                view = view[written:]
        except OSError as exc:
            raise RecorderError(f"cannot write {f.name}: {exc.strerror or exc}") from exc

    def close(self) -> None:
        """Close every file. Idempotent; later writes raise :class:`RecorderError`."""
        self._closed = True
        for f in (*self._tlogs.values(), self._events):
            if f is not None:
                f.close()

    def __enter__(self) -> RunRecorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
