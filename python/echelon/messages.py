"""Echelon's bus payloads in Python: one ``ctypes.Structure`` per Rust payload of
``shared/messages/src/lib.rs``, with the same field names and the identical ``#[repr(C)]`` layout,
and the matching numpy structured dtypes (:data:`DTYPES`).

The layouts have no implicit padding (every Rust struct ends with an explicit ``reserved`` byte
array), so a plain ``ctypes.Structure`` lays them out exactly as Rust does; ``python/tests/
test_layout.py`` checks every class and every dtype against ``shared/messages/layout.json``, which
the Rust side generates from the structs themselves (``shared/messages/src/layout.rs``).

Each class carries ``TYPE_NAME`` (the versioned iceoryx2 type name, ``"echelon::Pose.v1"``),
``type_name()`` (what iceoryx2's Python ``get_type_name`` reads), ``KIND`` (the topic kind it
travels on), ``is_finite()`` and ``to_dict()``. Frames: {I} is the inertial NED frame (z down,
heights negative), {B} the body frame (x forward, y right, z down); attitudes are unit
quaternions ``[w, x, y, z]`` rotating body vectors into NED.

>>> from echelon.messages import Pose
>>> p = Pose(frame=7, time_s=0.14, position_ned_m=(1.0, 2.0, -1.5), tracked=1)
>>> p.position_ned_m[:], p.attitude_wxyz[:], p.is_finite()
([1.0, 2.0, -1.5], [1.0, 0.0, 0.0, 0.0], True)
"""

from __future__ import annotations

import ctypes
import enum
import math
import struct
from typing import Any, Dict, List, Tuple, Type

import numpy as np

__all__ = [
    "Message",
    "Truth",
    "Pose",
    "Command",
    "Reference",
    "Status",
    "Tick",
    "FaultEvent",
    "MESSAGES",
    "MESSAGE_OF_KIND",
    "DTYPES",
    "KINDS",
    "BrainState",
    "Role",
    "CommandMode",
    "TruthFlag",
    "ON_GROUND",
    "ARMED",
    "FAILSAFE",
    "LANDED",
    "COMMAND_STALE",
    "CLOCK_SOURCE",
    "FAULT_SOURCE",
]

#: Vehicle name of the swarm-wide clock topic ``<swarm>/mocap/frame``.
CLOCK_SOURCE = "mocap"
#: Vehicle name of the swarm-wide fault topic ``<swarm>/faults/fault``.
FAULT_SOURCE = "faults"

# element name (as in layout.json) -> (ctypes type, numpy format, struct format)
_ELEMENTS: Dict[str, Tuple[Any, str, str]] = {
    "u8": (ctypes.c_uint8, "u1", "B"),
    "u32": (ctypes.c_uint32, "<u4", "I"),
    "u64": (ctypes.c_uint64, "<u8", "Q"),
    "f64": (ctypes.c_double, "<f8", "d"),
}

# One field: (name, element, count, doc with its unit).
_Spec = Tuple[Tuple[str, str, int, str], ...]


class _Probe(ctypes.Structure):
    _fields_ = [("x", ctypes.c_uint8)]


# ctypes' field descriptor type (CField): what a Structure class holds for each field.
_FIELD_TYPE = type(_Probe.x)


def _ctypes_fields(spec: _Spec) -> List[Tuple[str, Any]]:
    fields = []
    for name, element, count, _doc in spec:
        ctype = _ELEMENTS[element][0]
        fields.append((name, ctype * count if count > 1 else ctype))
    return fields


def _common(kind_doc: str) -> Tuple[Tuple[str, str, int, str], ...]:
    return (
        ("frame", "u64", 1, kind_doc),
        ("time_s", "f64", 1, "simulation/experiment time of that frame, s"),
        ("stamp_wall_ns", "u64", 1, "CLOCK_MONOTONIC when published, ns"),
    )


class Message(ctypes.Structure):
    """What every payload class has (a base without fields; not a payload itself)."""

    #: The iceoryx2 type name, versioned (``"echelon::Pose.v1"``).
    TYPE_NAME = ""
    #: The topic kind it travels on (``"pose"``).
    KIND = ""
    #: (name, element, count, doc) per field, in layout order.
    _spec_: _Spec = ()
    #: Field values other than zero in a default-constructed message (as Rust's ``Default``).
    _defaults_: Dict[str, Any] = {}

    @classmethod
    def type_name(cls) -> str:
        """The iceoryx2 type name (read by ``iceoryx2.get_type_name``)."""
        return cls.TYPE_NAME

    def __init__(self, **fields: Any) -> None:
        super().__init__()
        for name, value in {**self._defaults_, **fields}.items():
            setattr(self, name, value)

    def __setattr__(self, name: str, value: Any) -> None:
        # ctypes refuses a tuple or list for an array field: copy it element by element.
        current = getattr(type(self), name, None)
        if isinstance(current, _FIELD_TYPE) and isinstance(value, (tuple, list, np.ndarray)):
            array = getattr(self, name)
            if len(value) != len(array):
                raise ValueError(
                    f"{type(self).__name__}.{name}: {len(value)} values for {len(array)} elements"
                )
            for i, v in enumerate(value):
                array[i] = v
            return
        if isinstance(current, _FIELD_TYPE) and isinstance(value, (bytes, str)):
            array = getattr(self, name)
            data = value.encode() if isinstance(value, str) else value
            if len(data) > len(array):
                raise ValueError(
                    f"{type(self).__name__}.{name}: {len(data)} bytes for {len(array)}"
                )
            for i in range(len(array)):
                array[i] = data[i] if i < len(data) else 0
            return
        if not isinstance(current, _FIELD_TYPE) and not name.startswith("_"):
            raise AttributeError(f"{type(self).__name__} has no field {name!r}")
        super().__setattr__(name, value)

    def is_finite(self) -> bool:
        """True when every floating-point field is finite (what Rust's ``is_finite`` checks)."""
        return all(map(math.isfinite, self._floats_.unpack_from(self)))

    def to_dict(self) -> Dict[str, Any]:
        """The fields as plain Python values (arrays as lists; ``reserved`` left out)."""
        out: Dict[str, Any] = {}
        for name, _element, count, _doc in self._spec_:
            if name == "reserved":
                continue
            value = getattr(self, name)
            out[name] = list(value) if count > 1 else value
        return out

    def to_bytes(self) -> bytes:
        """The message's bytes, as they travel."""
        return bytes(memoryview(self).cast("B"))

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return self.to_bytes() == other.to_bytes()  # type: ignore[attr-defined]

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        fields = ", ".join(f"{k}={v!r}" for k, v in self.to_dict().items())
        return f"{type(self).__name__}({fields})"

    @classmethod
    def field_docs(cls) -> Dict[str, str]:
        """Each field's meaning and unit (the Rust doc comment, shortened)."""
        return {name: doc for name, _element, _count, doc in cls._spec_}


def _finish(cls: Type[Message]) -> Type[Message]:
    """Checks a class against its spec and compiles its finiteness check."""
    fmt = "<"
    offset = 0
    for name, element, count, _doc in cls._spec_:
        field = getattr(cls, name)
        if field.offset != offset:
            raise TypeError(f"{cls.__name__}.{name}: implicit padding before offset {field.offset}")
        size = ctypes.sizeof(_ELEMENTS[element][0]) * count
        fmt += f"{count}d" if element == "f64" else f"{size}x"
        offset += size
    if offset != ctypes.sizeof(cls):
        raise TypeError(f"{cls.__name__}: implicit padding at the end")
    cls._floats_ = struct.Struct(fmt)  # type: ignore[attr-defined]
    return cls


# ---------------------------------------------------------------------------------------------
# Truth
# ---------------------------------------------------------------------------------------------


class Truth(Message):
    """The true state of one airframe: plant -> mocap emulator, brain, recorder."""

    TYPE_NAME = "echelon::Truth.v1"
    KIND = "truth"
    _spec_ = _common("motion-capture frame number this state belongs to") + (
        ("position_ned_m", "f64", 3, "position of the centre of mass in {I} (NED), m"),
        ("velocity_ned_mps", "f64", 3, "inertial velocity in {I} (NED), m/s"),
        ("attitude_wxyz", "f64", 4, "attitude, unit quaternion [w, x, y, z], {B} -> {I}"),
        ("angular_velocity_body_radps", "f64", 3, "angular velocity of {B} in {B}, rad/s"),
        ("acceleration_ned_mps2", "f64", 3, "inertial acceleration in {I} (NED), m/s^2"),
        ("thrust_n", "f64", 1, "thrust applied along -z_B, N"),
        ("command_frame", "u64", 1, "frame number of the last command applied"),
        ("flags", "u32", 1, "bits ON_GROUND, ARMED, FAILSAFE, LANDED, COMMAND_STALE"),
        ("reserved", "u8", 4, "padding, always zero"),
    )
    _fields_ = _ctypes_fields(_spec_)
    _defaults_ = {"attitude_wxyz": (1.0, 0.0, 0.0, 0.0)}

    #: Resting on the floor (ground contact active).
    ON_GROUND = 1 << 0
    #: Motors armed.
    ARMED = 1 << 1
    #: Onboard failsafe active.
    FAILSAFE = 1 << 2
    #: Landed after flight (on ground and motors cut).
    LANDED = 1 << 3
    #: No fresh command within the plant's command timeout.
    COMMAND_STALE = 1 << 4

    def has(self, flag: int) -> bool:
        """True when every bit of ``flag`` is set."""
        return self.flags & flag == flag


_finish(Truth)


class TruthFlag(enum.IntFlag):
    """The bits of ``Truth.flags``."""

    ON_GROUND = Truth.ON_GROUND
    ARMED = Truth.ARMED
    FAILSAFE = Truth.FAILSAFE
    LANDED = Truth.LANDED
    COMMAND_STALE = Truth.COMMAND_STALE


ON_GROUND = Truth.ON_GROUND
ARMED = Truth.ARMED
FAILSAFE = Truth.FAILSAFE
LANDED = Truth.LANDED
COMMAND_STALE = Truth.COMMAND_STALE

# ---------------------------------------------------------------------------------------------
# Pose
# ---------------------------------------------------------------------------------------------


class Pose(Message):
    """One rigid body as the motion capture sees it: mocap -> brains, recorder."""

    TYPE_NAME = "echelon::Pose.v1"
    KIND = "pose"
    _spec_ = _common("motion-capture frame number") + (
        ("position_ned_m", "f64", 3, "measured position in {I} (NED), m"),
        ("attitude_wxyz", "f64", 4, "measured attitude, unit quaternion [w, x, y, z]"),
        ("velocity_ned_mps", "f64", 3, "measured velocity in {I}, m/s (rates_valid only)"),
        ("acceleration_ned_mps2", "f64", 3, "measured acceleration in {I}, m/s^2 (rates_valid)"),
        ("angular_velocity_body_radps", "f64", 3, "measured angular velocity in {B}, rad/s"),
        ("tracked", "u8", 1, "1 when the body was tracked in this frame, 0 on a dropout"),
        ("rates_valid", "u8", 1, "1 when the three rate fields carry measurements"),
        ("reserved", "u8", 6, "padding, always zero"),
    )
    _fields_ = _ctypes_fields(_spec_)
    _defaults_ = {"attitude_wxyz": (1.0, 0.0, 0.0, 0.0)}

    def is_tracked(self) -> bool:
        """True when the body was tracked in this frame."""
        return self.tracked != 0


_finish(Pose)

# ---------------------------------------------------------------------------------------------
# Command
# ---------------------------------------------------------------------------------------------


class CommandMode(enum.IntEnum):
    """How a plant interprets a :class:`Command` (``Command.mode``)."""

    ThrustTorque = 0
    ThrustBodyRates = 1
    Disarm = 2


class Command(Message):
    """The actuation a brain asks of its plant: brain -> its plant."""

    TYPE_NAME = "echelon::Command.v1"
    KIND = "cmd"
    _spec_ = _common("frame number of the pose this command answers") + (
        ("thrust_n", "f64", 1, "collective thrust along -z_B, N"),
        ("torque_body_nm", "f64", 3, "body torque in {B}, N m (mode 0)"),
        ("body_rate_body_radps", "f64", 3, "angular-velocity setpoint in {B}, rad/s (mode 1)"),
        ("mode", "u8", 1, "CommandMode: 0 thrust + torque, 1 thrust + body rates, 2 disarm"),
        ("reserved", "u8", 7, "padding, always zero"),
    )
    _fields_ = _ctypes_fields(_spec_)
    _defaults_ = {"mode": int(CommandMode.Disarm)}


_finish(Command)

# ---------------------------------------------------------------------------------------------
# Reference
# ---------------------------------------------------------------------------------------------


class Reference(Message):
    """A follower's trajectory generator, eqs (3)-(6), (12), (17), (20), (34)."""

    TYPE_NAME = "echelon::Reference.v1"
    KIND = "reference"
    _spec_ = _common("frame number of the leader pose it was computed from") + (
        ("position_ned_m", "f64", 3, "virtual vehicle position in {I} (NED), m"),
        ("heading_rad", "f64", 1, "virtual vehicle heading psi_r, rad"),
        ("speed_mps", "f64", 1, "virtual vehicle forward speed u, m/s"),
        ("yaw_rate_radps", "f64", 1, "virtual vehicle yaw rate r, rad/s"),
        ("vertical_velocity_mps", "f64", 1, "virtual vehicle vertical velocity (down), m/s"),
        ("ref_position_ned_m", "f64", 3, "reference position for the tracking controller, m"),
        ("ref_velocity_ned_mps", "f64", 3, "reference velocity, {I}, m/s"),
        ("ref_acceleration_ned_mps2", "f64", 3, "reference acceleration, {I}, m/s^2"),
        ("e1_m", "f64", 2, "horizontal formation error e1, eq. (7), m"),
        ("e2", "f64", 2, "backstepping error e2, eq. (12), m"),
        ("xi", "f64", 2, "integral state xi, eq. (17), m s"),
        ("psi_r_rad", "f64", 1, "generator heading psi_r, rad"),
        ("e_z_m", "f64", 1, "vertical error e_z of eq. (34), m"),
        ("generator_on", "u8", 1, "1 when the generator runs (after the trigger (35))"),
        ("reserved", "u8", 7, "padding, always zero"),
    )
    _fields_ = _ctypes_fields(_spec_)


_finish(Reference)

# ---------------------------------------------------------------------------------------------
# Status
# ---------------------------------------------------------------------------------------------


class BrainState(enum.IntEnum):
    """A brain's state (``Status.state``)."""

    Waiting = 0
    Ready = 1
    Formation = 2
    Hold = 3
    Rejoin = 4
    Landing = 5
    Failed = 6
    Leading = 7


class Role(enum.IntEnum):
    """A brain's role (``Status.role``)."""

    Leader = 0
    Follower = 1


class Status(Message):
    """A brain's health and progress: every brain -> the others, recorder, tools."""

    TYPE_NAME = "echelon::Status.v1"
    KIND = "status"
    _spec_ = _common("frame number of the last pose the brain processed") + (
        ("start_error_m", "f64", 1, "distance to its initial reference (Section 2.6), m"),
        ("tracking_error_m", "f64", 1, "distance between its pose and its reference, m"),
        ("formation_error_m", "f64", 1, "norm of its formation error (e1, e_z), m"),
        ("frames_received", "u64", 1, "poses accepted"),
        ("frames_rejected", "u64", 1, "poses rejected by the receive checks"),
        ("frames_late", "u64", 1, "poses too late for their frame"),
        ("frames_missed", "u64", 1, "frames for which no pose arrived"),
        ("start_position_ned_m", "f64", 3, "where its reference starts, {I} (NED), m"),
        ("start_heading_rad", "f64", 1, "heading of that start reference, rad"),
        ("heading_rad", "f64", 1, "heading of its reference now, rad"),
        ("state", "u8", 1, "BrainState as a byte"),
        ("role", "u8", 1, "Role as a byte: 0 leader, 1 follower"),
        ("formation_started", "u8", 1, "1 once the trigger (35) has fired"),
        ("has_start", "u8", 1, "1 when start_position_ned_m and start_heading_rad are valid"),
        ("reserved", "u8", 4, "padding, always zero"),
    )
    _fields_ = _ctypes_fields(_spec_)

    def brain_state(self) -> BrainState:
        """The decoded state (ValueError for a byte that names none)."""
        return BrainState(self.state)


_finish(Status)

# ---------------------------------------------------------------------------------------------
# Tick
# ---------------------------------------------------------------------------------------------


class Tick(Message):
    """The clock: mocap emulator -> everyone, on ``<swarm>/mocap/frame``; also an observer's
    acknowledgement on ``<swarm>/<observer>/frame`` (lockstep flow control)."""

    TYPE_NAME = "echelon::Tick.v1"
    KIND = "frame"
    _spec_ = _common("the motion-capture frame number just published") + (
        ("dt_s", "f64", 1, "time to the next frame, s"),
        ("lockstep", "u8", 1, "1 in lockstep mode, 0 in real time"),
        ("reserved", "u8", 7, "padding, always zero"),
    )
    _fields_ = _ctypes_fields(_spec_)
    _defaults_ = {"dt_s": 0.02}


_finish(Tick)

# ---------------------------------------------------------------------------------------------
# FaultEvent
# ---------------------------------------------------------------------------------------------


class FaultEvent(Message):
    """A fault that was applied, ended or restarted, on ``<swarm>/faults/fault``."""

    TYPE_NAME = "echelon::FaultEvent.v1"
    KIND = "fault"
    #: ``index`` of a fault injected live (not from the scenario).
    LIVE = 0xFFFF_FFFF
    _spec_ = _common("the frame at which it happened") + (
        ("value", "f64", 1, "sigma (m), latency (frames) or commands per frame"),
        ("index", "u32", 1, "its index in the scenario's [[faults]]; LIVE for a live one"),
        ("span_frames", "u32", 1, "how many frames it lasts"),
        ("action", "u8", 1, "action code (echelon_core::faults::ActionKind::code)"),
        ("target", "u8", 1, "target code (echelon_core::faults::FaultTarget::code)"),
        ("phase", "u8", 1, "phase code (echelon_core::faults::Phase::code)"),
        ("reserved", "u8", 5, "padding, always zero"),
        ("vehicle", "u8", 32, "the target's vehicle name, UTF-8, zero-padded"),
    )
    _fields_ = _ctypes_fields(_spec_)
    # As Rust's Default: a live kill of the mocap, applied.
    _defaults_ = {"index": 0xFFFF_FFFF, "target": 2}

    def vehicle_name(self) -> str:
        """``vehicle`` as a string (up to its first zero byte)."""
        raw = bytes(self.vehicle)
        return raw.split(b"\0", 1)[0].decode("utf-8", errors="replace")

    def to_dict(self) -> Dict[str, Any]:
        out = super().to_dict()
        out["vehicle"] = self.vehicle_name()
        return out


_finish(FaultEvent)

# ---------------------------------------------------------------------------------------------
# Tables
# ---------------------------------------------------------------------------------------------

#: Every payload class, in the order of ``shared/messages/src/lib.rs``.
MESSAGES: Tuple[Type[Message], ...] = (Truth, Pose, Command, Reference, Status, Tick, FaultEvent)
#: Topic kind -> payload class.
MESSAGE_OF_KIND: Dict[str, Type[Message]] = {cls.KIND: cls for cls in MESSAGES}
#: Every topic kind.
KINDS: Tuple[str, ...] = tuple(MESSAGE_OF_KIND)


def _dtype(cls: Type[Message]) -> np.dtype:
    names, formats, offsets = [], [], []
    for name, element, count, _doc in cls._spec_:
        names.append(name)
        fmt = _ELEMENTS[element][1]
        formats.append((fmt, (count,)) if count > 1 else fmt)
        offsets.append(getattr(cls, name).offset)
    return np.dtype(
        {"names": names, "formats": formats, "offsets": offsets, "itemsize": ctypes.sizeof(cls)},
        align=True,
    )


#: Topic kind -> numpy structured dtype with the class's offsets (arrays as sub-array fields).
DTYPES: Dict[str, np.dtype] = {cls.KIND: _dtype(cls) for cls in MESSAGES}
