"""Recordings as arrays: an Echelon MCAP recording read into one numpy structured array per topic.

A recording (``recording.mcap``, written by ``echelon-recorder``; ``echelon run`` makes one per
run) holds one MCAP channel per topic ``<swarm>/<vehicle>/<kind>`` (the clock
``<swarm>/mocap/frame``, the fault topic ``<swarm>/faults/fault``), JSON messages, and a JSON
Schema per payload kind named after the payload's iceoryx2 type (``echelon::Truth.v1``). ::

    import echelon
    rec = echelon.load("runs/x/recording.mcap")          # a Recording: a dict, topic -> array
    truth = rec["lab/f1/truth"]                          # or rec.topic("f1", "truth")
    truth["position_ned_m"][:, 2]                        # heights (NED z, negative up), m
    echelon.recording.units(truth)["velocity_ned_mps"]  # 'm/s'
    df = echelon.load("recording.mcap", pandas=True)["lab/f1/truth"]   # pandas.DataFrame
    poses = echelon.load("recording.mcap", topics="*/pose")  # only the topics matching

**Arrays.** One row per message. The fields are ``log_time_ns`` (the MCAP log time: the message's
sim time ``time_s`` in ns; uint64) followed by the payload's fields in the schema's order
(its ``required`` list, which is the Rust struct's field order), with the types of
:data:`echelon.messages.DTYPES` (``frame`` uint64, ``flags`` uint32, ``tracked`` uint8, ...;
fixed arrays as sub-array fields: ``position_ned_m`` is ``('<f8', (3,))``). The ``reserved``
padding of the wire layout is left out, so the arrays are packed, not the bus layout; the fault
topic's ``vehicle`` is a string (``'<U32'``; 32 bytes on the bus). Each topic's rows are in frame
order (stable: in the order recorded within a frame), as ``echelon export`` writes them. A number
the file holds as JSON ``null`` (JSON has no NaN) reads as NaN; a live recorder never writes one
(its subscribers refuse non-finite samples).

**Units and descriptions** come from the schema's ``description`` of each field ("position of
the centre of mass, NED [m]"): :func:`units` gives ``{field: unit}`` (``''`` for none) and
:func:`fields` gives ``{field: Field(unit, description, shape)}`` of an array or DataFrame this
module made (they travel in the dtype's ``metadata``, and in a DataFrame's ``attrs``);
``Recording.fields[topic]`` holds the same.

**pandas** (``load(path, pandas=True)``; ``pip install pandas`` or ``pip install './python[pandas]'``,
else ``ImportError`` saying so): one DataFrame per topic with the same rows; sub-array fields are
split into columns as ``echelon export`` splits them (``position_ned_m_x``, ``_y``, ``_z``;
quaternions ``attitude_wxyz_w`` ... ``_z``; 2-vectors ``_x``, ``_y``), without the CSV header's
`` [unit]`` suffixes: the units are in ``df.attrs["units"]`` (column -> unit), the schema and
topic in ``df.attrs["schema"]``, ``df.attrs["topic"]``.

**What is checked, and what happens to bad input.**

- A missing file raises ``FileNotFoundError`` (any ``OSError`` of reading it is raised as is).
- A file that is not MCAP raises :class:`NotMcap` naming the file and its first bytes.
- A known schema (``echelon::Pose.v1`` ...) whose fields differ from :mod:`echelon.messages`
  (a field missing, an extra one, another type or length) raises :class:`SchemaMismatch` naming
  the topic, the schema and the field: the recorder and this package disagree about one version.
  A message lacking a field, or holding a value of the wrong type, raises
  :class:`RecordingError` naming the topic, the message's index and the field.
- An **unknown schema** (a later version such as ``echelon::Pose.v2``, or a payload this package
  does not know, or another encoding than JSON / JSON Schema) is **skipped with a warning**
  (:class:`UnknownSchemaWarning`, naming the topic and the schema): the other topics load, and
  ``Recording.skipped`` maps each skipped topic to why. With ``strict=True`` it raises
  :class:`UnknownSchema` instead.
- Channels of **Foxglove's well-known schemas** (``foxglove.FrameTransforms``,
  ``foxglove.SceneUpdate``, ``foxglove.PosesInFrame``, ``foxglove.Log``: the recorder writes them
  for Foxglove's 3D and Log panels) are not Echelon payloads: they are listed in
  ``Recording.foxglove`` (topic -> :class:`ChannelInfo`), not decoded, without a warning.
- A **truncated file** (a killed recorder: no summary, no footer, a half-written last chunk whose
  length is still the writer's placeholder; see ``recorder/src/writer.rs``) loads every complete
  chunk, warns once (:class:`TruncatedRecordingWarning`, saying where and why reading stopped),
  and ``Recording.complete`` is False, ``Recording.stopped_at`` the reason. A recording the
  recorder ended early itself (a full disk: an ``echelon-stopped`` metadata record and no
  summary) loads the same way and says the recorder's reason. With ``strict=True`` either raises
  :class:`TruncatedRecording`. A file cut before its MCAP header record ends raises
  :class:`TruncatedRecording` (nothing to load). A restarted recorder writes a new file
  (``recording-1.mcap`` beside ``recording.mcap``): each file loads on its own.
- A complete-length chunk that does not decompress or fails its CRC is corruption, not
  truncation: :class:`RecordingError` naming the byte offset.

The file is read linearly from the start (no index needed, so a file without a footer reads);
MCAP records are parsed by PyPI's ``mcap`` (``mcap.records``, ``mcap.stream_reader``).
"""

from __future__ import annotations

import fnmatch
import io
import itertools
import json
import os
import re
import struct
import warnings
from dataclasses import dataclass
from typing import Any, Dict, Iterable, List, Mapping, Optional, Tuple, Union

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    Footer,
    Header,
    Message,
    Metadata,
    Schema,
)
from mcap.stream_reader import breakup_chunk

from .errors import EchelonError
from . import messages as _messages

__all__ = [
    "load",
    "units",
    "fields",
    "Field",
    "Recording",
    "RecordingError",
    "NotMcap",
    "TruncatedRecording",
    "UnknownSchema",
    "SchemaMismatch",
    "TruncatedRecordingWarning",
    "UnknownSchemaWarning",
    "LOG_TIME_FIELD",
    "SCENARIO_ATTACHMENT",
    "METADATA_NAME",
    "STOPPED_METADATA_NAME",
    "FOXGLOVE_SCHEMA_PREFIX",
]

#: The field every array starts with: the MCAP log time (sim time ``time_s`` in ns).
LOG_TIME_FIELD = "log_time_ns"
#: Name of the scenario attachment (``recorder/src/writer.rs``).
SCENARIO_ATTACHMENT = "scenario.toml"
#: Name of the recording's metadata record (swarm, scenario, recorder_version, ...).
METADATA_NAME = "echelon"
#: Name of the metadata record that ends a recording its recorder stopped early (full disk).
STOPPED_METADATA_NAME = "echelon-stopped"

_MAGIC = b"\x89MCAP0\r\n"
_SCHEMA_ENCODING = "jsonschema"
#: Schema names of Foxglove's well-known schemas start with it: such channels are listed in
#: ``Recording.foxglove``, not decoded, without a warning.
FOXGLOVE_SCHEMA_PREFIX = "foxglove."
_MESSAGE_ENCODING = "json"
_PLACEHOLDER_LENGTH = (1 << 64) - 1
_UNIT = re.compile(r"^(.*) \[([^\[\]]+)\]$", re.S)
_SUFFIXES = {2: ("x", "y"), 3: ("x", "y", "z"), 4: ("w", "x", "y", "z")}


class RecordingError(EchelonError):
    """A recording that cannot be read as it should (the message names the file and what)."""


class NotMcap(RecordingError):
    """The file is not an MCAP file at all."""


class TruncatedRecording(RecordingError):
    """The file ends early (``strict=True``, or cut before its header ends)."""


class UnknownSchema(RecordingError):
    """A topic's schema is not one this package knows (``strict=True`` only)."""


class SchemaMismatch(RecordingError):
    """A known schema's fields differ from :mod:`echelon.messages`."""


class TruncatedRecordingWarning(UserWarning):
    """The file ended early; what its complete chunks hold was loaded."""


class UnknownSchemaWarning(UserWarning):
    """A topic with an unknown schema was skipped."""


@dataclass(frozen=True)
class Field:
    """One field of a recorded payload, from its JSON Schema."""

    #: The unit (``'m'``, ``'m/s'``, ``'rad/s'``, ``'ns'``; ``''`` when none).
    unit: str
    #: The schema's description without the unit suffix.
    description: str
    #: ``()`` for a scalar, ``(3,)`` for a 3-vector.
    shape: Tuple[int, ...]


@dataclass(frozen=True)
class ChannelInfo:
    """One MCAP channel of the file."""

    #: The topic, ``<swarm>/<vehicle>/<kind>``.
    topic: str
    #: The vehicle (``mocap`` for the clock, ``faults`` for the fault topic).
    vehicle: str
    #: The topic kind (``truth``, ``pose``, ``cmd``, ``reference``, ``status``, ``frame``, ``fault``).
    kind: str
    #: The schema's name (``echelon::Truth.v1``).
    schema: str
    #: Messages read on it.
    messages: int


class Recording(dict):
    """What :func:`load` returns: a ``dict`` topic -> array (or DataFrame), plus what the file says.

    Attributes: ``path``; ``swarm`` (from the metadata, else the topics); ``complete`` (the file
    has its summary section and footer: the recorder finished it); ``stopped_at`` (why reading
    stopped early, or None); ``stopped_early`` (the ``echelon-stopped`` metadata of a recording
    its recorder ended after a failed write, or None); ``metadata`` (name -> dict);
    ``scenario_toml`` (the scenario attachment's text, or None); ``channels`` (topic ->
    :class:`ChannelInfo`, every channel with a message, skipped ones included); ``fields``
    (topic -> {field: :class:`Field`}); ``skipped`` (topic -> why, unknown schemas);
    ``foxglove`` (topic -> :class:`ChannelInfo`: the channels of Foxglove's well-known schemas,
    ``foxglove.*``, which the recorder writes for Foxglove's 3D and Log panels: ``/tf``,
    ``/scene``, ``/log``, ``/<vehicle>/reference_path``; listed, not decoded, not in
    ``channels``).
    """

    def __init__(self, path: str):
        super().__init__()
        self.path: str = path
        self.swarm: Optional[str] = None
        self.complete: bool = False
        self.stopped_at: Optional[str] = None
        self.stopped_early: Optional[Dict[str, str]] = None
        self.metadata: Dict[str, Dict[str, str]] = {}
        self.scenario_toml: Optional[str] = None
        self.channels: Dict[str, ChannelInfo] = {}
        self.fields: Dict[str, Dict[str, Field]] = {}
        self.skipped: Dict[str, str] = {}
        self.foxglove: Dict[str, ChannelInfo] = {}

    def topic(self, vehicle: str, kind: str):
        """The array of ``<swarm>/<vehicle>/<kind>`` (``KeyError`` naming what there is)."""
        name = f"{self.swarm}/{vehicle}/{kind}"
        if name not in self:
            raise KeyError(
                f"{self.path}: no topic {name!r}; it has {sorted(self)}"
                + (f" (skipped: {self.skipped})" if self.skipped else "")
            )
        return self[name]

    def vehicles(self) -> List[str]:
        """The vehicles with a loaded topic (not ``mocap`` or ``faults``), sorted."""
        return sorted(
            {
                c.vehicle
                for t, c in self.channels.items()
                if t in self and c.kind not in ("frame", "fault")
            }
        )

    def __repr__(self) -> str:
        state = "complete" if self.complete else f"incomplete: {self.stopped_at}"
        return f"<Recording {self.path!r} ({state}), {len(self)} topics: {sorted(self)}>"


# --- schemas ----------------------------------------------------------------------------------


def _known() -> Dict[str, Tuple[str, np.dtype]]:
    """Schema name -> (kind, the bus dtype of echelon.messages)."""
    out = {}
    for kind, cls in _messages.MESSAGE_OF_KIND.items():
        out[cls.TYPE_NAME] = (kind, np.dtype(_messages.DTYPES[kind]))
    return out


def _split_unit(description: str) -> Tuple[str, str]:
    m = _UNIT.match(description)
    if m:
        return m.group(2), m.group(1)
    return "", description


@dataclass
class _Layout:
    dtype: np.dtype
    names: List[str]  # payload field names, in order
    kinds: Dict[str, str]  # name -> 'float' | 'int' | 'str'
    shapes: Dict[str, Tuple[int, ...]]
    fields: Dict[str, Field]


def _layout(topic: str, schema_name: str, schema_data: bytes, bus: np.dtype) -> _Layout:
    """The recording dtype of a known schema, checked field by field against ``bus``."""

    def mismatch(what: str) -> SchemaMismatch:
        return SchemaMismatch(
            f"topic {topic!r}, schema {schema_name!r}: {what} (the recorder and "
            f"echelon.messages disagree about this version)"
        )

    try:
        schema = json.loads(schema_data)
    except ValueError as e:
        raise mismatch(f"the schema is not JSON: {e}") from None
    props = schema.get("properties") if isinstance(schema, dict) else None
    if not isinstance(props, dict):
        raise mismatch("the schema has no 'properties' object")
    order = schema.get("required")
    if not isinstance(order, list) or sorted(order) != sorted(props):
        raise mismatch(
            f"its 'required' list {order!r} is not its properties {sorted(props)!r}"
        )
    wire = [n for n in bus.names if not n.startswith("reserved")]
    if sorted(order) != sorted(wire):
        missing = sorted(set(wire) - set(order))
        extra = sorted(set(order) - set(wire))
        raise mismatch(f"fields missing from the schema: {missing}, not in echelon.messages: {extra}")
    if order != wire:
        raise mismatch(f"field order {order} differs from echelon.messages' {wire}")
    dt: List[Any] = [(LOG_TIME_FIELD, "<u8")]
    kinds: Dict[str, str] = {}
    shapes: Dict[str, Tuple[int, ...]] = {}
    info: Dict[str, Field] = {LOG_TIME_FIELD: Field("ns", "MCAP log time: the message's sim time time_s in ns", ())}
    for name in order:
        p = props[name]
        field_dt = bus.fields[name][0]
        base, shape = (field_dt.subdtype if field_dt.subdtype else (field_dt, ()))
        jtype = p.get("type")
        if jtype == "number":
            ok = base.kind == "f" and shape == ()
            entry, kind = (name, base.str), "float"
        elif jtype == "integer":
            ok = base.kind in "ui" and shape == ()
            entry, kind = (name, base.str), "int"
        elif jtype == "array":
            n = p.get("minItems")
            ok = (
                base.kind == "f"
                and p.get("items", {}).get("type") == "number"
                and n == p.get("maxItems")
                and shape == (n,)
            )
            entry, kind = (name, base.str, shape), "float"
        elif jtype == "string":
            size = field_dt.itemsize
            ok = (base == np.uint8 and len(shape) == 1) or field_dt.kind == "S"
            entry, kind, shape = (name, f"<U{size}"), "str", ()
        else:
            ok = False
        if not ok:
            raise mismatch(
                f"field {name!r}: the schema says {json.dumps(p, sort_keys=True)}, "
                f"echelon.messages says {field_dt}"
            )
        dt.append(entry)
        kinds[name] = kind
        shapes[name] = shape
        unit, description = _split_unit(str(p.get("description", "")))
        info[name] = Field(unit, description, shape)
    meta = {
        "schema": schema_name,
        "topic": topic,
        "units": {k: f.unit for k, f in info.items()},
        "fields": info,
    }
    return _Layout(np.dtype(dt, metadata=meta), list(order), kinds, shapes, info)


# --- reading the file -------------------------------------------------------------------------


@dataclass
class _Raw:
    """What the walk over the file found."""

    schemas: Dict[int, Schema]
    channels: Dict[int, Channel]
    messages: Dict[int, List[Tuple[int, bytes]]]
    metadata: Dict[str, Dict[str, str]]
    scenario_toml: Optional[str]
    complete: bool
    stopped_at: Optional[str]


def _opname(op: int) -> str:
    try:
        return Opcode(op).name
    except ValueError:
        return f"opcode 0x{op:02x}"


def _walk(path: str, buf: bytes) -> _Raw:
    """Every complete top-level record of the data section, linearly (module doc)."""
    if len(buf) < len(_MAGIC) or buf[: len(_MAGIC)] != _MAGIC:
        first = buf[:16]
        raise NotMcap(
            f"{path}: not an MCAP file (no MCAP magic at the start; "
            f"{len(buf)} bytes, starting {first!r})"
        )
    raw = _Raw({}, {}, {}, {}, None, False, None)
    end = len(buf)
    pos = len(_MAGIC)
    header_seen = False

    def add(record: Any, where: int) -> None:
        if isinstance(record, Schema):
            raw.schemas[record.id] = record
        elif isinstance(record, Channel):
            raw.channels[record.id] = record
        elif isinstance(record, Message):
            if record.channel_id not in raw.channels:
                raise RecordingError(
                    f"{path}: a message at byte {where} is on channel {record.channel_id}, "
                    f"which no channel record before it defines"
                )
            raw.messages.setdefault(record.channel_id, []).append(
                (record.log_time, record.data)
            )

    while True:
        if pos == end:
            raw.stopped_at = f"the file ends at byte {end} without a footer (recorder killed?)"
            break
        if end - pos < 9:
            raw.stopped_at = (
                f"the file ends inside a record header at byte {pos} (of {end}): "
                f"the recorder did not finish it"
            )
            break
        op, length = struct.unpack_from("<BQ", buf, pos)
        body_start = pos + 9
        if length > end - body_start:
            if op == Opcode.CHUNK and length == _PLACEHOLDER_LENGTH:
                why = "a chunk the recorder never finished (its length is still the placeholder)"
            else:
                why = f"a {_opname(op)} record of {length} bytes"
            raw.stopped_at = (
                f"{why} starts at byte {pos} but the file ends {end - body_start} bytes "
                f"after its header (at byte {end}): read up to byte {pos}"
            )
            break
        body = buf[body_start : body_start + length]
        stream = ReadDataStream(io.BytesIO(body))
        try:
            if op == Opcode.HEADER:
                Header.read(stream)
                header_seen = True
            elif op in (Opcode.SCHEMA, Opcode.CHANNEL):
                add((Schema if op == Opcode.SCHEMA else Channel).read(stream), pos)
            elif op == Opcode.MESSAGE:
                add(Message.read(stream, length), pos)
            elif op == Opcode.CHUNK:
                chunk = Chunk.read(stream)
                for inner in breakup_chunk(chunk, validate_crc=True):
                    add(inner, pos)
            elif op == Opcode.METADATA:
                m = Metadata.read(stream)
                raw.metadata[m.name] = dict(m.metadata)
            elif op == Opcode.ATTACHMENT:
                a = Attachment.read(stream)
                if a.name == SCENARIO_ATTACHMENT:
                    raw.scenario_toml = bytes(a.data).decode("utf-8", "replace")
            elif op == Opcode.DATA_END:
                # The summary section (if any) follows: the footer says whether there is one.
                raw.complete, why = _footer(buf, body_start + length)
                if not raw.complete:
                    raw.stopped_at = why
                break
            elif op == Opcode.FOOTER:
                raw.stopped_at = "a footer without a Data End record before it"
                break
        except RecordingError:
            raise
        except Exception as e:  # mcap's parsers, zstandard, CRC: a corrupt complete record
            raise RecordingError(
                f"{path}: the {_opname(op)} record at byte {pos} ({length} bytes) is corrupt: "
                f"{type(e).__name__}: {e}"
            ) from e
        if not header_seen:
            raise NotMcap(f"{path}: the first record (at byte {pos}) is {_opname(op)}, not a Header")
        pos = body_start + length
    if not header_seen:
        raise TruncatedRecording(
            f"{path}: truncated before its MCAP header record ended ({end} bytes): nothing to load"
        )
    return raw


def _footer(buf: bytes, pos: int) -> Tuple[bool, Optional[str]]:
    """After the Data End record at ``pos``: (has a summary and a footer, why not)."""
    tail = len(buf) - len(_MAGIC)
    if tail < pos or buf[tail:] != _MAGIC:
        return False, (
            f"the file ends at byte {len(buf)} without its closing MCAP magic "
            f"(its summary section, after byte {pos}, was not finished)"
        )
    foot = tail - 9 - 20
    if foot < pos or buf[foot] != Opcode.FOOTER:
        return False, f"no footer record before the closing magic at byte {tail}"
    f = Footer.read(ReadDataStream(io.BytesIO(buf[foot + 9 : tail])))
    if f.summary_start == 0:
        return False, "the file has no summary section (the recorder ended it early)"
    return True, None


# --- decoding ---------------------------------------------------------------------------------


def _number(v: Any) -> bool:
    return v is None or (isinstance(v, (int, float)) and not isinstance(v, bool))


def _valid(v: Any, kind: str, shape: Tuple[int, ...]) -> bool:
    """Whether one JSON value fits a field: a number (or null: NaN), a list of ``shape[0]``
    numbers, a non-negative integer, a string."""
    if kind == "float":
        if shape:
            return isinstance(v, list) and len(v) == shape[0] and all(_number(x) for x in v)
        return _number(v)
    if kind == "int":
        return isinstance(v, int) and not isinstance(v, bool)
    return isinstance(v, str)


_FLOAT_TYPES = frozenset((float, int, type(None)))


def _all_valid(col: List[Any], kind: str, shape: Tuple[int, ...]) -> bool:
    """:func:`_valid` of every value, fast (the types of a column at once)."""
    types = set(map(type, col))
    if kind == "float":
        if not shape:
            return types <= _FLOAT_TYPES
        return (
            types == {list}
            and set(map(len, col)) == {shape[0]}
            and set(map(type, itertools.chain.from_iterable(col))) <= _FLOAT_TYPES
        )
    return types <= ({int} if kind == "int" else {str})


def _decode(topic: str, layout: _Layout, msgs: List[Tuple[int, bytes]], path: str) -> np.ndarray:
    """One topic's messages as an array of ``layout.dtype``, sorted by frame (stable)."""
    n = len(msgs)
    out = np.zeros(n, dtype=layout.dtype)
    rows = []
    for i, (_, data) in enumerate(msgs):
        try:
            obj = json.loads(data)
        except ValueError as e:
            raise RecordingError(f"{path}: topic {topic!r}, message {i}: not JSON: {e}") from None
        if not isinstance(obj, dict):
            raise RecordingError(f"{path}: topic {topic!r}, message {i}: not a JSON object")
        rows.append(obj)
    out[LOG_TIME_FIELD] = np.fromiter((t for t, _ in msgs), dtype="<u8", count=n)
    for name in layout.names:
        kind, shape = layout.kinds[name], layout.shapes[name]
        col = [r.get(name, _MISSING) for r in rows]
        if col and not _all_valid(col, kind, shape):
            bad = next(i for i, v in enumerate(col) if not _valid(v, kind, shape))
            v = col[bad]
            want = f"a list of {shape[0]} numbers" if shape else _WHAT[kind]
            what = "missing" if v is _MISSING else f"{json.dumps(v)[:80]} is not {want}"
            raise RecordingError(f"{path}: topic {topic!r}, message {bad}: field {name!r}: {what}")
        try:
            # JSON null (a non-finite number) reads as NaN.
            out[name] = np.asarray(col, dtype=out.dtype.fields[name][0].base) if kind != "str" else col
        except (ValueError, TypeError, OverflowError) as e:
            i = next(
                (j for j, v in enumerate(col) if not _fits(v, out.dtype.fields[name][0].base)), 0
            )
            raise RecordingError(
                f"{path}: topic {topic!r}, message {i}: field {name!r} = {col[i]!r}: {e}"
            ) from None
    if "frame" in layout.names and n > 1:
        out = out[np.argsort(out["frame"], kind="stable")]
    return out


_MISSING = object()
_WHAT = {"float": "a number", "int": "an integer", "str": "a string"}


def _fits(v: Any, dt: np.dtype) -> bool:
    try:
        np.asarray(v, dtype=dt)
        return True
    except (ValueError, TypeError, OverflowError):
        return False


def _frame(arr: np.ndarray, pd: Any) -> Any:
    """A DataFrame of a recording array (module doc: columns and attrs)."""
    meta = arr.dtype.metadata or {}
    info: Mapping[str, Field] = meta.get("fields", {})
    columns: Dict[str, Any] = {}
    units_of: Dict[str, str] = {}
    for name in arr.dtype.names:
        values = arr[name]
        unit = info[name].unit if name in info else ""
        if values.ndim == 1:
            columns[name] = values
            units_of[name] = unit
        else:
            n = values.shape[1]
            sfx = _SUFFIXES.get(n, tuple(str(i) for i in range(n)))
            for i, s in enumerate(sfx):
                columns[f"{name}_{s}"] = values[:, i]
                units_of[f"{name}_{s}"] = unit
    df = pd.DataFrame(columns)
    df.attrs["units"] = units_of
    df.attrs["schema"] = meta.get("schema")
    df.attrs["topic"] = meta.get("topic")
    df.attrs["fields"] = dict(info)
    return df


def _pandas() -> Any:
    try:
        import pandas  # noqa: PLC0415 (optional dependency)
    except ImportError as e:
        raise ImportError(
            "echelon.recording.load(..., pandas=True) needs pandas, which is not installed: "
            "pip install pandas (or pip install './python[pandas]')"
        ) from e
    return pandas


def load(
    path: Union[str, "os.PathLike[str]"],
    pandas: bool = False,
    strict: bool = False,
    topics: Optional[Iterable[str]] = None,
) -> Recording:
    """Reads the recording at ``path``: a :class:`Recording` (a dict topic -> numpy structured
    array, or pandas DataFrame with ``pandas=True``). See the module doc for the fields, units,
    and what happens to a truncated file, an unknown schema (skipped with a warning; raised with
    ``strict=True``) and bad input. ``topics``: only the topics matching one of these names or
    ``fnmatch`` patterns (``"*/pose"``, ``"lab/f1/*"``) are decoded (the file is still read
    whole); ``Recording.channels`` lists every topic of the file all the same."""
    pd = _pandas() if pandas else None
    if isinstance(topics, str):
        topics = [topics]
    patterns = None if topics is None else list(topics)
    path = os.fspath(path)
    with open(path, "rb") as f:
        buf = f.read()
    raw = _walk(path, buf)
    rec = Recording(path)
    rec.metadata = raw.metadata
    rec.scenario_toml = raw.scenario_toml
    rec.complete = raw.complete
    stopped = raw.metadata.get(STOPPED_METADATA_NAME)
    if stopped is not None and "reason" in stopped:
        rec.stopped_early = dict(stopped)
        when = (
            f"at t = {float(stopped['time_s']):.2f} s (frame {stopped['frame']})"
            if "time_s" in stopped and "frame" in stopped
            else "before the first frame"
        )
        raw.stopped_at = f"the recorder stopped the recording {when}: {stopped['reason']}"
    rec.stopped_at = raw.stopped_at
    known = _known()
    layouts: Dict[int, _Layout] = {}
    for cid, ch in raw.channels.items():
        msgs = raw.messages.get(cid)
        if not msgs:
            continue
        schema = raw.schemas.get(ch.schema_id)
        schema_name = schema.name if schema is not None else f"(schema id {ch.schema_id}, not in the file)"
        if schema is not None and schema.name.startswith(FOXGLOVE_SCHEMA_PREFIX):
            # Foxglove's well-known schemas (the recorder's 3-D scene, transforms and log):
            # listed apart, not decoded, no warning.
            info = rec.foxglove.get(ch.topic)
            n = len(msgs) + (info.messages if info is not None else 0)
            rec.foxglove[ch.topic] = ChannelInfo(ch.topic, "", "", schema_name, n)
            continue
        parts = ch.topic.rsplit("/", 2)
        vehicle = ch.metadata.get("vehicle", parts[-2] if len(parts) >= 2 else "")
        kind = ch.metadata.get("kind", parts[-1])
        rec.channels[ch.topic] = ChannelInfo(ch.topic, vehicle, kind, schema_name, len(msgs))
        if patterns is not None and not any(fnmatch.fnmatchcase(ch.topic, p) for p in patterns):
            continue
        why = None
        if schema is None:
            why = f"its schema (id {ch.schema_id}) is not in the file"
        elif schema.name not in known:
            why = f"schema {schema.name!r} is not one of echelon.messages' {sorted(known)}"
        elif schema.encoding != _SCHEMA_ENCODING or ch.message_encoding != _MESSAGE_ENCODING:
            why = (
                f"schema {schema.name!r} is encoded {schema.encoding!r} with {ch.message_encoding!r} "
                f"messages, not {_SCHEMA_ENCODING!r} with {_MESSAGE_ENCODING!r}"
            )
        if why is not None:
            msg = f"{path}: topic {ch.topic!r} skipped ({len(msgs)} messages): {why}"
            if strict:
                raise UnknownSchema(msg)
            warnings.warn(msg, UnknownSchemaWarning, stacklevel=2)
            rec.skipped[ch.topic] = why
            continue
        layouts[cid] = _layout(ch.topic, schema.name, schema.data, known[schema.name][1])
        arr = _decode(ch.topic, layouts[cid], msgs, path)
        rec.fields[ch.topic] = layouts[cid].fields
        rec[ch.topic] = _frame(arr, pd) if pd is not None else arr
    rec.swarm = raw.metadata.get(METADATA_NAME, {}).get("swarm") or next(
        (t.rsplit("/", 2)[0] for t in rec.channels), None
    )
    if not rec.complete:
        msg = f"{path}: incomplete recording, loaded what its complete chunks hold: {rec.stopped_at}"
        if strict:
            raise TruncatedRecording(msg)
        warnings.warn(msg, TruncatedRecordingWarning, stacklevel=2)
    return rec


def fields(x: Any) -> Dict[str, Field]:
    """``{field: Field(unit, description, shape)}`` of an array or DataFrame :func:`load` made
    (``ValueError`` for anything else, e.g. an array whose dtype was rebuilt)."""
    meta = getattr(getattr(x, "dtype", None), "metadata", None)
    if meta and "fields" in meta:
        return dict(meta["fields"])
    attrs = getattr(x, "attrs", None)
    if isinstance(attrs, dict) and "fields" in attrs:
        return dict(attrs["fields"])
    raise ValueError(
        "no field descriptions: not an array or DataFrame made by echelon.recording.load "
        "(or its dtype was rebuilt; Recording.fields[topic] still has them)"
    )


def units(x: Any) -> Dict[str, str]:
    """``{field: unit}`` (``''`` when none) of an array :func:`load` made, or ``{column: unit}``
    of a DataFrame it made (``ValueError`` for anything else)."""
    attrs = getattr(x, "attrs", None)
    if isinstance(attrs, dict) and "units" in attrs:
        return dict(attrs["units"])
    return {k: f.unit for k, f in fields(x).items()}
