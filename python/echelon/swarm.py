"""A swarm's bus from Python, as ``shared/bus`` (``echelon_bus``) makes it for the Rust processes.

:class:`Swarm` opens a swarm's iceoryx2 namespace exactly as ``Bus::open`` does (prefix, root
folder, event socket suffix, the sizing of every service, safe overflow, event ids 0..=0) and
creates one iceoryx2 node; :meth:`Swarm.subscribe` and :meth:`Swarm.publisher` open topics
``<swarm>/<vehicle>/<kind>`` with the event service paired with each; :meth:`Swarm.claim` takes a
name of the swarm with the claim-file protocol of ``claim.rs``.

A :class:`Subscriber` checks what it receives as Rust's does, in the same order (``subscriber.rs``,
``filter.rs``, ``owner.rs``): with an owner, from the claim holder's node, else ``foreign``; every
float finite, else ``rejected_nonfinite``; not from a publisher a newer one replaced; frame numbers
that do not go backwards (a much lower frame, or a lower one from a new publisher, is a restart).

Signals: nodes and wait sets are built with ``SignalHandlingMode.Disabled`` (iceoryx2 installs no
handler); a blocked wait returns on a signal. Creating a ``Swarm`` in the main thread installs a
SIGTERM handler raising :class:`~echelon.errors.Terminated` when SIGTERM still has its default
action (Python's SIGINT raises ``KeyboardInterrupt``), so a wait ends, ``with`` blocks close their
swarms, and an ``atexit`` hook closes any swarm left open: no dead node stays behind.

>>> import echelon
>>> with echelon.Swarm("lab") as swarm:                       # doctest: +SKIP
...     poses = swarm.subscribe("leader", "pose", owner="mocap")
...     if poses.wait(1.0):
...         print(poses.latest())
"""

from __future__ import annotations

import atexit
import collections
import ctypes
import math
import os
import re
import signal
import struct
import threading
import time
import weakref
from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, Type

import iceoryx2 as iox
import numpy as np

from . import claim as _claim
from .claim import Claim, Holder, check_role, held_claims
from .errors import (
    BusError,
    ClaimBusy,
    EchelonError,
    InvalidName,
    LayoutMismatch,
    NameHeld,
    RootTooLong,
    Terminated,
)
from .messages import DTYPES, MESSAGE_OF_KIND, Message
from .namespace import (
    EVENT_ID_MAX,
    EVENT_SUFFIX,
    QOS_CLOCK,
    QOS_TOPIC,
    SHM_DIR,
    Qos,
    check_kind,
    namespace_prefix,
    namespace_root_in,
    qos_of,
    remove_half_made_segments,
    root_base_from_env,
    root_dir_of,
    service_name,
    validate_name,
)

__all__ = [
    "Swarm",
    "Subscriber",
    "Publisher",
    "RxCounters",
    "ForeignPublisher",
    "Claim",
    "Holder",
    "Qos",
    "QOS_TOPIC",
    "QOS_CLOCK",
    "qos_of",
    "namespace_prefix",
    "namespace_root_in",
    "root_base_from_env",
    "validate_name",
    "held_claims",
    "remove_namespace",
    "EchelonError",
    "InvalidName",
    "RootTooLong",
    "BusError",
    "LayoutMismatch",
    "NameHeld",
    "ClaimBusy",
    "Terminated",
    "MAX_FOREIGN",
]

#: How many ignored publishers a subscriber names (the others are only counted).
MAX_FOREIGN = 16
_ACCEPTED_MEMORY = 4
_SUPERSEDED_MEMORY = 4
#: How long opening a service keeps retrying a race with other processes, s (``retry.rs``).
_OPEN_RETRY_FOR_S = 10.0

_LOG_LEVEL_SET = False


# ---------------------------------------------------------------------------------------------
# Signals and exit
# ---------------------------------------------------------------------------------------------

_OPEN_SWARMS: "weakref.WeakSet[Swarm]" = weakref.WeakSet()


def _on_sigterm(signum: int, _frame: Any) -> None:
    raise Terminated(signum)


def _install_sigterm_handler() -> None:
    """SIGTERM -> :class:`Terminated`, when it still has its default action (main thread only:
    Python delivers signals there)."""
    if threading.current_thread() is not threading.main_thread():
        return
    try:
        if signal.getsignal(signal.SIGTERM) == signal.SIG_DFL:
            signal.signal(signal.SIGTERM, _on_sigterm)
    except (ValueError, OSError):
        pass


@atexit.register
def _close_all() -> None:
    for swarm in list(_OPEN_SWARMS):
        try:
            swarm.close()
        except Exception:
            pass


class _SignalsHeld:
    """Holds SIGINT and SIGTERM back while a swarm closes (a second signal must not leave half a
    node behind); they are delivered when it is done."""

    def __enter__(self) -> None:
        self.old = None
        if threading.current_thread() is threading.main_thread():
            try:
                self.old = signal.pthread_sigmask(
                    signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM}
                )
            except (AttributeError, OSError, ValueError):
                self.old = None

    def __exit__(self, *exc: Any) -> None:
        if self.old is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, self.old)


# ---------------------------------------------------------------------------------------------
# iceoryx2 errors
# ---------------------------------------------------------------------------------------------

_VARIANT = re.compile(r"^(?:(\w+)\()?(\w+)\)?$")


def _variant(e: BaseException) -> Tuple[str, str]:
    """('PublishSubscribeOpenError', 'DoesNotExist') of an iceoryx2 exception's text."""
    text = str(e.args[0]) if e.args else str(e)
    m = _VARIANT.match(text.strip())
    if not m:
        return "", text
    return m.group(1) or "", m.group(2)


def _words(e: BaseException) -> str:
    """An iceoryx2 error in words: ``IncompatibleTypes`` -> ``incompatible types``."""
    _outer, inner = _variant(e)
    return re.sub(r"(?<!^)(?=[A-Z])", " ", inner).lower()


_TRANSIENT_PUBSUB = {
    ("", "SystemInFlux"),
    ("PublishSubscribeOpenError", "DoesNotExist"),
    ("PublishSubscribeOpenError", "HangsInCreation"),
    ("PublishSubscribeOpenError", "Interrupt"),
    ("PublishSubscribeCreateError", "AlreadyExists"),
    ("PublishSubscribeCreateError", "IsBeingCreatedByAnotherInstance"),
    ("PublishSubscribeCreateError", "HangsInCreation"),
    ("PublishSubscribeCreateError", "Interrupt"),
}
_TRANSIENT_EVENT = {
    ("", "SystemInFlux"),
    ("EventOpenError", "DoesNotExist"),
    ("EventOpenError", "HangsInCreation"),
    ("EventOpenError", "Interrupt"),
    ("EventCreateError", "AlreadyExists"),
    ("EventCreateError", "IsBeingCreatedByAnotherInstance"),
    ("EventCreateError", "Interrupt"),
}


def _retry_transient(open_: Callable[[], Any], transient: set) -> Any:
    """Calls ``open_`` until it succeeds, fails for good, or 10 s pass (``retry.rs``)."""
    deadline = time.monotonic() + _OPEN_RETRY_FOR_S
    pause = 0.001
    while True:
        try:
            return open_()
        except Exception as e:
            if _variant(e) in transient and time.monotonic() < deadline:
                time.sleep(pause)
                pause = min(pause * 2, 0.05)
                continue
            raise


_PAYLOAD = re.compile(
    r'payload: TypeDetail \{\s*variant: (\w+),\s*type_name: StaticString<\d+> \{ len: \d+, '
    r'data: "((?:[^"\\]|\\.)*)" \},\s*size: (\d+),\s*alignment: (\d+)',
    re.S,
)


def _payload_of_text(text: str) -> Optional[Tuple[str, int, int]]:
    m = _PAYLOAD.search(text)
    if not m:
        return None
    return m.group(2), int(m.group(3)), int(m.group(4))


# ---------------------------------------------------------------------------------------------
# Receive-side checks
# ---------------------------------------------------------------------------------------------


@dataclass
class RxCounters:
    """What a :class:`Subscriber` received and rejected so far (Rust's ``RxCounters``)."""

    #: Samples taken from the port, accepted or not.
    received: int = 0
    #: Rejected: a non-finite number in a floating-point field.
    rejected_nonfinite: int = 0
    #: Rejected: the frame number went backwards (and was not a restart).
    rejected_backwards: int = 0
    #: Rejected: from a publisher that a restarted publisher has replaced.
    rejected_superseded: int = 0
    #: Ignored: from a process that does not hold the topic's owner claim.
    rejected_foreign: int = 0
    #: Accepted restarts: the frame number dropped to a much lower value.
    restarts: int = 0
    #: iceoryx2 receive failures (the drain stopped there).
    receive_errors: int = 0

    @property
    def rejected(self) -> int:
        """Samples rejected, for any reason (foreign ones included)."""
        return (
            self.rejected_nonfinite
            + self.rejected_backwards
            + self.rejected_superseded
            + self.rejected_foreign
        )

    @property
    def accepted(self) -> int:
        """Samples accepted."""
        return self.received - self.rejected


@dataclass
class ForeignPublisher:
    """A publisher whose samples a subscriber with an owner ignores."""

    #: Its iceoryx2 publisher id.
    publisher: int
    #: The pid of the process that created it.
    pid: Optional[int]
    #: Its samples ignored so far.
    ignored: int
    #: The owner's pid, from its claim, when it was first ignored (``None``: no owner then).
    owner_pid: Optional[int]


_ACCEPT, _RESTART, _BACKWARDS, _SUPERSEDED = range(4)


class _FrameFilter:
    """``filter.rs``: frames that go backwards are rejected; restarts are recognised."""

    __slots__ = ("last_origin", "last_frame", "superseded")

    def __init__(self) -> None:
        self.last_origin: Optional[int] = None
        self.last_frame = 0
        self.superseded: collections.deque = collections.deque(maxlen=_SUPERSEDED_MEMORY)

    def check(self, origin: int, frame: int) -> int:
        if origin in self.superseded:
            return _SUPERSEDED
        if self.last_origin is None:
            verdict = _ACCEPT
        elif self.last_origin == origin:
            if frame >= self.last_frame:
                verdict = _ACCEPT
            elif frame <= self.last_frame // 2:
                verdict = _RESTART
            else:
                verdict = _BACKWARDS
        else:
            # A new publisher replaces the previous one (one publisher per topic).
            if self.last_origin not in self.superseded:
                self.superseded.appendleft(self.last_origin)
            verdict = _ACCEPT if frame >= self.last_frame else _RESTART
        if verdict != _BACKWARDS:
            self.last_origin, self.last_frame = origin, frame
        return verdict


class _OwnerGate:
    """``owner.rs``: accepts samples only from the node the owner's claim names."""

    def __init__(self, role: str, path: str) -> None:
        self.role = role
        self.path = path
        self.owner_node: Optional[int] = None
        self.owner_pid: Optional[int] = None
        self.accepted: collections.deque = collections.deque(maxlen=_ACCEPTED_MEMORY)
        self.foreign: Dict[int, ForeignPublisher] = {}

    def admits(self, origin: int, header: Any) -> bool:
        if origin in self.accepted:
            return True
        f = self.foreign.get(origin)
        if f is not None:
            f.ignored += 1
            return False
        node_id = header.node_id
        node = node_id.value
        if node != self.owner_node:
            read = _claim.read_claim(self.path)
            if read == _claim.ABSENT:
                self.owner_node = self.owner_pid = None
            elif read == _claim.UNKNOWN:
                return False  # being written: judged again on its next sample
            else:
                self.owner_node, self.owner_pid = read.node, read.pid
        if self.owner_node is not None and node == self.owner_node:
            self.accepted.appendleft(origin)
            return True
        if len(self.foreign) < MAX_FOREIGN:
            try:
                pid = int(node_id.pid(iox.ServiceType.Ipc))
            except Exception:
                pid = None
            self.foreign[origin] = ForeignPublisher(origin, pid, 1, self.owner_pid)
        return False


# ---------------------------------------------------------------------------------------------
# Ports
# ---------------------------------------------------------------------------------------------

_END = object()
_REJECTED = object()


def _delete_ports(owner: Any, names: Sequence[str]) -> None:
    """Deletes the iceoryx2 objects ``owner`` holds under ``names``, in that order (each at most
    once: a failing delete is ignored, the attribute cleared either way), then drops its
    service factories."""
    for name in names:
        obj = getattr(owner, name, None)
        if obj is not None:
            try:
                obj.delete()
            except Exception:
                pass
        setattr(owner, name, None)
    owner._pubsub = owner._event = None


class Subscriber:
    """Receives one topic's messages, checks them and counts what it rejects (see the module
    doc). Opened with :meth:`Swarm.subscribe`. Every message returned is a copy."""

    def __init__(
        self,
        swarm: "Swarm",
        vehicle: str,
        kind: str,
        owner: Optional[str],
    ) -> None:
        self.swarm = swarm
        self.vehicle = vehicle
        self.kind = kind
        self.cls: Type[Message] = MESSAGE_OF_KIND[kind]
        self.dtype = DTYPES[kind]
        self.service = service_name(swarm.name, vehicle, kind)
        self.counters = RxCounters()
        self._filter = _FrameFilter()
        self._gate = (
            _OwnerGate(owner, _claim.claim_path(swarm.root, owner)) if owner is not None else None
        )
        self._size = ctypes.sizeof(self.cls)
        self._floats = self.cls._floats_  # type: ignore[attr-defined]
        qos = qos_of(kind)
        self._pubsub, self._event = swarm._open_services(self.service, self.cls, qos)
        try:
            builder = self._pubsub.subscriber_builder().buffer_size(qos.subscriber_buffer)
            self._port = builder.create()
            self._listener = self._event.listener_builder().create()
            self._waitset = swarm._waitset()
            self._guard = self._waitset.attach_notification(self._listener)
        except Exception as e:
            self._release()
            raise BusError(f"cannot create a subscriber on {self.service!r}: {_words(e)}") from e

    # -- receiving ------------------------------------------------------------------------

    def _take(self) -> Any:
        """One sample off the port: its bytes when accepted, ``_REJECTED``, or ``_END``."""
        try:
            sample = self._port.receive()
        except Exception:
            self.counters.receive_errors += 1
            return _END
        if sample is None:
            return _END
        try:
            raw = ctypes.string_at(sample.payload_ptr, self._size)
            header = sample.header
            origin = header.publisher_id.value
            c = self.counters
            c.received += 1
            if self._gate is not None and not self._gate.admits(origin, header):
                c.rejected_foreign += 1
                return _REJECTED
        finally:
            sample.delete()
        if not all(map(_isfinite, self._floats.unpack_from(raw))):
            c.rejected_nonfinite += 1
            return _REJECTED
        verdict = self._filter.check(origin, _FRAME.unpack_from(raw)[0])
        if verdict == _ACCEPT:
            return raw
        if verdict == _RESTART:
            c.restarts += 1
            return raw
        if verdict == _BACKWARDS:
            c.rejected_backwards += 1
        else:
            c.rejected_superseded += 1
        return _REJECTED

    def receive(self) -> Optional[Message]:
        """The next accepted message, or ``None`` when the queue holds no more (rejected ones
        on the way are counted and skipped)."""
        self._check_open()
        while True:
            raw = self._take()
            if raw is _END:
                return None
            if raw is not _REJECTED:
                return self.cls.from_buffer_copy(raw)

    def _drain_raw(self) -> List[bytes]:
        self._check_open()
        out = []
        while True:
            raw = self._take()
            if raw is _END:
                return out
            if raw is not _REJECTED:
                out.append(raw)

    def drain(self) -> List[Message]:
        """Every accepted message waiting, oldest first."""
        cls = self.cls
        return [cls.from_buffer_copy(raw) for raw in self._drain_raw()]

    def drain_array(self) -> np.ndarray:
        """Every accepted message waiting, oldest first, as one numpy structured array of
        :data:`~echelon.messages.DTYPES` ``[kind]`` (writable; empty when none)."""
        raws = self._drain_raw()
        return np.frombuffer(bytearray(b"".join(raws)), dtype=self.dtype)

    def latest(self) -> Optional[Message]:
        """Drains the queue; the newest accepted message, if any arrived."""
        raws = self._drain_raw()
        return self.cls.from_buffer_copy(raws[-1]) if raws else None

    def wait(self, timeout_s: float) -> bool:
        """Blocks until the topic's publisher notifies (True), ``timeout_s`` passes or a signal
        arrives (False; SIGINT and the SIGTERM of :class:`Terminated` raise). The notification
        is consumed; the messages stay queued for :meth:`receive`."""
        self._check_open()
        fired, _result = self._waitset.wait_and_process_with_timeout(_duration(timeout_s))
        # On a timeout too: a wake iceoryx2 lost (see _drain_listener) is found here.
        return _drain_listener(self._listener) > 0 or bool(fired)

    # -- state ------------------------------------------------------------------------------

    @property
    def rejected(self) -> int:
        """Samples rejected so far, for any reason (``counters.rejected``)."""
        return self.counters.rejected

    @property
    def foreign(self) -> int:
        """Samples ignored so far because their process does not hold the owner claim."""
        return self.counters.rejected_foreign

    @property
    def foreign_publishers(self) -> List[ForeignPublisher]:
        """The publishers it ignored (the first :data:`MAX_FOREIGN`), with their counts."""
        return list(self._gate.foreign.values()) if self._gate is not None else []

    @property
    def owner(self) -> Optional[str]:
        """The claim role whose holder's publishers alone it accepts."""
        return self._gate.role if self._gate is not None else None

    def publishers(self) -> int:
        """How many publishers the topic has now (dead processes' until cleaned up)."""
        self._check_open()
        return self._pubsub.dynamic_config.number_of_publishers

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` ran (or its swarm closed)."""
        return self._port is None

    def _check_open(self) -> None:
        if getattr(self, "_port", None) is None:
            raise EchelonError(f"subscriber of {self.service!r} is closed")

    def _release(self) -> None:
        _delete_ports(self, ("_guard", "_waitset", "_listener", "_port"))

    def close(self) -> None:
        """Drops its ports (its swarm's ``close()`` does it too)."""
        self.swarm._forget(self)
        self._release()

    def __repr__(self) -> str:
        return f"Subscriber({self.service!r}, {self.counters})"


class Publisher:
    """Publishes one topic's messages and wakes its listeners (Rust's ``Publisher``). Opened
    with :meth:`Swarm.publisher`."""

    def __init__(self, swarm: "Swarm", vehicle: str, kind: str) -> None:
        self.swarm = swarm
        self.vehicle = vehicle
        self.kind = kind
        self.cls: Type[Message] = MESSAGE_OF_KIND[kind]
        self.service = service_name(swarm.name, vehicle, kind)
        self.published = 0
        self._size = ctypes.sizeof(self.cls)
        self._stamp_offset = self.cls.stamp_wall_ns.offset
        qos = qos_of(kind)
        self._pubsub, self._event = swarm._open_services(self.service, self.cls, qos)
        try:
            self._port = self._pubsub.publisher_builder().create()
            self._notifier = self._event.notifier_builder().create()
        except Exception as e:
            self._release()
            raise BusError(f"cannot create a publisher on {self.service!r}: {_words(e)}") from e

    def publish(self, msg: Message) -> None:
        """Sends a copy of ``msg`` with ``stamp_wall_ns`` set to ``time.monotonic_ns()`` now
        (``msg`` itself is not changed), then notifies the topic's listeners."""
        self._send(msg, stamp=True)

    def publish_unstamped(self, msg: Message) -> None:
        """Like :meth:`publish`, keeping ``msg.stamp_wall_ns`` (for relays and replays)."""
        self._send(msg, stamp=False)

    def _send(self, msg: Message, stamp: bool) -> None:
        if type(msg) is not self.cls:
            raise TypeError(
                f"{self.service!r} carries {self.cls.__name__} ({self.cls.TYPE_NAME}), not "
                f"{type(msg).__name__}"
            )
        if self._port is None:
            raise EchelonError(f"publisher of {self.service!r} is closed")
        try:
            sample = self._port.loan_uninit()
        except Exception as e:
            raise BusError(f"cannot loan a sample on {self.service!r}: {_words(e)}") from e
        ptr = sample.payload_ptr
        ctypes.memmove(ptr, ctypes.addressof(msg), self._size)
        if stamp:
            ctypes.c_uint64.from_address(ptr + self._stamp_offset).value = time.monotonic_ns()
        try:
            sample.assume_init().send()
        except Exception as e:
            raise BusError(f"cannot send a sample on {self.service!r}: {_words(e)}") from e
        self.published += 1
        try:
            self._notifier.notify()
        except Exception as e:
            raise BusError(
                f"sent on {self.service!r} but cannot wake its listeners: {_words(e)}"
            ) from e

    def update_connections(self) -> None:
        """Connects subscribers that appeared since the last publish (hands them the history)."""
        try:
            self._port.update_connections()
        except Exception as e:
            raise BusError(
                f"cannot connect to the subscribers of {self.service!r}: {_words(e)}"
            ) from e

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` ran (or its swarm closed)."""
        return self._port is None

    def _release(self) -> None:
        _delete_ports(self, ("_notifier", "_port"))

    def close(self) -> None:
        """Drops its ports (its swarm's ``close()`` does it too)."""
        self.swarm._forget(self)
        self._release()

    def __repr__(self) -> str:
        return f"Publisher({self.service!r}, published={self.published})"


_isfinite = math.isfinite
_FRAME = struct.Struct("<Q")


def _drain_listener(listener) -> int:
    """Drains ``listener`` until a drain finds nothing (at most 8 times); how many
    notifications it took.

    More than once because iceoryx2 0.10 loses a wake-up when a notifier sends while a listener
    drains: the drain resets the listener's state before it empties the socket, a send in
    between leaves the state "notified" with its datagram already read, and no notifier sends
    again. A second drain resets the state; one that took nothing had no send in its window.
    The Rust ``Waiter`` does the same (``shared/bus/src/waiter.rs``, ``drain``)."""
    taken = 0
    for _ in range(8):
        n = len(listener.try_wait())
        taken += n
        if n == 0:
            break
    return taken


def _duration(timeout_s: float) -> Any:
    if not (timeout_s >= 0):
        raise ValueError(f"timeout {timeout_s!r} s: expected a number >= 0")
    return iox.Duration.from_secs_f64(float(timeout_s))


# ---------------------------------------------------------------------------------------------
# Swarm
# ---------------------------------------------------------------------------------------------


class Swarm:
    """One process's node in a swarm's namespace (Rust's ``Bus``). A context manager;
    :meth:`close` drops every port, then the node, then the claims taken through it.

    ``root_base``: the folder holding the swarm's root folder (default ``$ECHELON_IOX_ROOT`` or
    ``/tmp/echelon``); ``node_name``: the iceoryx2 node name (default ``python-<pid>``)."""

    def __init__(
        self,
        name: str,
        root_base: Optional[str] = None,
        node_name: Optional[str] = None,
    ) -> None:
        global _LOG_LEVEL_SET
        self._node = None
        self._ports: List[Any] = []
        self._claims: List[Claim] = []
        self._waitsets: "collections.OrderedDict[tuple, Any]" = collections.OrderedDict()
        self.name = validate_name(name, "swarm name")
        self.prefix = namespace_prefix(name)
        root_dir = root_dir_of(os.fspath(root_base) if root_base is not None else None, name)
        self.root = root_dir.rstrip("/")
        self.node_name = node_name if node_name is not None else f"python-{os.getpid()}"
        if not _LOG_LEVEL_SET:
            # iceoryx2 warns that no config file was loaded: errors only, unless IOX2_LOG_LEVEL.
            iox.set_log_level_from_env_or(iox.LogLevel.Error)
            _LOG_LEVEL_SET = True
        config = iox.config.default()
        try:
            config.global_cfg.prefix = iox.FileName.new(self.prefix)
            config.global_cfg.root_path = iox.Path.new(root_dir)
            config.global_cfg.service.event_connection_suffix = iox.FileName.new(EVENT_SUFFIX)
        except Exception as e:
            raise InvalidName(f"swarm {name!r}: iceoryx2 refuses its namespace: {e}") from e
        self.config = config
        try:
            node_name_iox = iox.NodeName.new(self.node_name)
        except Exception as e:
            raise InvalidName(f"invalid node name {self.node_name!r}") from e
        _install_sigterm_handler()
        # Node creation cleans up dead nodes; a segment a killed process left half made would
        # make it wait forever (as in Rust's Bus::open).
        remove_half_made_segments(self.prefix)
        try:
            self._node = (
                iox.NodeBuilder.new()
                .name(node_name_iox)
                .config(config)
                .signal_handling_mode(iox.SignalHandlingMode.Disabled)
                .create(iox.ServiceType.Ipc)
            )
        except Exception as e:
            raise BusError(
                f"cannot create node {self.node_name!r} in swarm {name!r}: {_words(e)}"
            ) from e
        self.node_id: int = self._node.id.value
        _make_management_file_private(self.prefix)
        _OPEN_SWARMS.add(self)

    # -- topics -----------------------------------------------------------------------------

    def subscribe(self, vehicle: str, kind: str, owner: Optional[str] = None) -> Subscriber:
        """A :class:`Subscriber` of ``<swarm>/<vehicle>/<kind>`` (the payload type follows from
        the kind). ``owner``: a claim role (``"mocap"``, ``"brain.f1"``): only samples from that
        claim holder's node are accepted (others are counted in ``foreign``)."""
        self._check_open()
        validate_name(vehicle, "vehicle name")
        check_kind(kind)
        if owner is not None:
            check_role(owner)
        sub = Subscriber(self, vehicle, kind, owner)
        self._ports.append(sub)
        return sub

    def publisher(self, vehicle: str, kind: str) -> Publisher:
        """A :class:`Publisher` on ``<swarm>/<vehicle>/<kind>``."""
        self._check_open()
        validate_name(vehicle, "vehicle name")
        check_kind(kind)
        pub = Publisher(self, vehicle, kind)
        self._ports.append(pub)
        return pub

    def wait_any(self, subscribers: Sequence[Subscriber], timeout_s: float) -> List[Subscriber]:
        """Blocks until any of ``subscribers`` is notified, ``timeout_s`` passes or a signal
        arrives; the ones notified (their notifications consumed), in the order given."""
        self._check_open()
        subs = list(subscribers)
        if not subs:
            raise ValueError("wait_any: no subscribers")
        for s in subs:
            if s.swarm is not self:
                raise ValueError(f"wait_any: {s.service!r} is another Swarm's subscriber")
            s._check_open()
        key = tuple(id(s) for s in subs)
        entry = self._waitsets.get(key)
        if entry is None:
            ws = self._waitset()
            guards = []
            try:
                for s in subs:
                    guards.append(ws.attach_notification(s._listener))
            except Exception as e:
                for g in guards:
                    g.delete()
                ws.delete()
                raise BusError(
                    f"cannot attach {len(subs)} listeners to a wait set: {_words(e)}"
                ) from e
            entry = (ws, guards, subs)
            self._waitsets[key] = entry
            while len(self._waitsets) > 8:
                _k, (old_ws, old_guards, _s) = self._waitsets.popitem(last=False)
                for g in old_guards:
                    g.delete()
                old_ws.delete()
        else:
            self._waitsets.move_to_end(key)
        ws, guards, _subs = entry
        fired_ids, _result = ws.wait_and_process_with_timeout(_duration(timeout_s))
        fired = []
        for s, g in zip(subs, guards):
            woke = any(a.has_event_from(g) for a in fired_ids) if fired_ids else False
            # Every listener on a timeout: a wake iceoryx2 lost (see _drain_listener).
            if woke or not fired_ids:
                if _drain_listener(s._listener) > 0 or woke:
                    fired.append(s)
        return fired

    def discover_vehicles(self, kind: str = "pose") -> List[str]:
        """The vehicles that have a ``kind`` topic in this swarm, sorted (from iceoryx2's list
        of services, as ``Bus::discover_vehicles``: a dead process's topics are listed until
        its node is cleaned up)."""
        self._check_open()
        check_kind(kind)
        try:
            services = iox.Service.list(self.config, iox.ServiceType.Ipc)
        except Exception as e:
            raise BusError(f"cannot list the services of swarm {self.name!r}: {_words(e)}") from e
        found = set()
        head = self.name + "/"
        for details in services:
            try:
                name = details.name().to_string()
            except Exception:
                continue
            if not name.startswith(head):
                continue
            vehicle, sep, k = name[len(head) :].rpartition("/")
            if sep and k == kind:
                try:
                    found.add(validate_name(vehicle))
                except InvalidName:
                    pass
        return sorted(found)

    # -- claims -----------------------------------------------------------------------------

    def claim(self, role: str) -> Claim:
        """Takes the claim ``role`` (``"brain.f1"``, ``"recorder.tap"``, ...) in this swarm:
        :class:`NameHeld` (with the holder's pid) while another live process holds it. Call
        ``claim.record_node(swarm)`` before creating publishers; released on :meth:`close`."""
        self._check_open()
        c = Claim.take(self.root, self.name, role)
        self._claims.append(c)
        return c

    def held_claims(self) -> List[Tuple[str, Holder]]:
        """The claims held in this swarm now, with what their files say, sorted by role."""
        return held_claims(self.root)

    # -- internals ----------------------------------------------------------------------------

    def _check_open(self) -> None:
        if self._node is None:
            raise EchelonError(f"swarm {self.name!r} is closed")

    def _waitset(self) -> Any:
        try:
            return (
                iox.WaitSetBuilder.new()
                .signal_handling_mode(iox.SignalHandlingMode.Disabled)
                .create(iox.ServiceType.Ipc)
            )
        except Exception as e:
            raise BusError(f"cannot create a wait set: {_words(e)}") from e

    def _existing_payload(self, name: Any) -> Optional[Tuple[str, int, int]]:
        try:
            details = iox.Service.details(
                name, self.config, iox.MessagingPattern.PublishSubscribe, iox.ServiceType.Ipc
            )
        except Exception:
            return None
        if details is None:
            return None
        return _payload_of_text(str(details))

    def _open_services(self, service: str, cls: Type[Message], qos: Qos) -> Tuple[Any, Any]:
        """Opens or creates a topic's publish-subscribe service and its paired event service,
        sized by ``qos``; :class:`LayoutMismatch` when the topic carries another payload."""
        try:
            name = iox.ServiceName.new(service)
        except Exception as e:
            raise InvalidName(f"invalid iceoryx2 service name {service!r}") from e
        ours = (cls.TYPE_NAME, ctypes.sizeof(cls), ctypes.alignment(cls))
        theirs = self._existing_payload(name)
        if theirs is not None and theirs != ours:
            raise LayoutMismatch(service, theirs, ours)
        node = self._node

        def open_pubsub() -> Any:
            return (
                node.service_builder(name)
                .publish_subscribe(cls)
                .history_size(qos.history)
                .subscriber_max_buffer_size(qos.subscriber_buffer)
                .max_publishers(qos.max_publishers)
                .max_subscribers(qos.max_subscribers)
                .max_nodes(qos.max_nodes)
                .enable_safe_overflow(True)
                .open_or_create()
            )

        def open_event() -> Any:
            return (
                node.service_builder(name)
                .event()
                .max_notifiers(qos.max_notifiers)
                .max_listeners(qos.max_listeners)
                .max_nodes(qos.max_nodes)
                .event_id_max_value(EVENT_ID_MAX)
                .open_or_create()
            )

        try:
            pubsub = _retry_transient(open_pubsub, _TRANSIENT_PUBSUB)
        except Exception as e:
            if _variant(e)[1] == "IncompatibleTypes":
                theirs = self._existing_payload(name)
                if theirs != ours:
                    raise LayoutMismatch(service, theirs, ours) from e
            raise BusError(f"cannot open service {service!r}: {_words(e)}") from e
        try:
            event = _retry_transient(open_event, _TRANSIENT_EVENT)
        except Exception as e:
            raise BusError(f"cannot open event service {service!r}: {_words(e)}") from e
        return pubsub, event

    def _forget(self, port: Any) -> None:
        try:
            self._ports.remove(port)
        except ValueError:
            pass
        for key in [k for k, (_ws, _g, subs) in self._waitsets.items() if port in subs]:
            ws, guards, _subs = self._waitsets.pop(key)
            for g in guards:
                g.delete()
            ws.delete()

    def cleanup_dead_nodes(self) -> None:
        """Removes the stale resources of the swarm's dead nodes now (iceoryx2 also does it when
        a node is created or dropped and when a service is opened)."""
        self._check_open()
        try:
            self._node.try_cleanup_dead_nodes()
        except Exception as e:
            raise BusError(f"cannot clean up the dead nodes of {self.name!r}: {_words(e)}") from e

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` ran."""
        return self._node is None

    def close(self) -> None:
        """Drops every port, then the node, then the claims taken through it. Idempotent."""
        with _SignalsHeld():
            for _key, (ws, guards, _subs) in list(self._waitsets.items()):
                for g in guards:
                    g.delete()
                ws.delete()
            self._waitsets.clear()
            for port in reversed(self._ports):
                port._release()
            self._ports.clear()
            self._node = None  # the node goes with its last reference
            self.config = None
            for c in reversed(self._claims):
                try:
                    c.release()
                except Exception:
                    pass
            self._claims.clear()
            _OPEN_SWARMS.discard(self)

    def __enter__(self) -> "Swarm":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass

    def __repr__(self) -> str:
        state = "closed" if self.closed else f"node {self.node_id:032x}"
        return f"Swarm({self.name!r}, root={self.root!r}, prefix={self.prefix!r}, {state})"


def _make_management_file_private(prefix: str) -> None:
    """iceoryx2 creates the prefix's ``..._node..global_mgmt`` file in /dev/shm with mode 0666
    whatever the umask: 0600 like every other file of the swarm (best effort)."""
    try:
        names = os.listdir(SHM_DIR)
    except OSError:
        return
    for n in names:
        if n.startswith(prefix) and n.endswith(".global_mgmt"):
            try:
                os.chmod(os.path.join(SHM_DIR, n), 0o600)
            except OSError:
                pass


def remove_namespace(name: str, root_base: Optional[str] = None) -> List[str]:
    """Deletes a stopped swarm's namespace: its root folder and its files in /dev/shm (the
    prefix's). Refuses (:class:`EchelonError`, removing nothing) while a claim of the swarm is
    held or a node of it is alive, like ``echelon clean``. Returns what it removed."""
    import shutil

    prefix = namespace_prefix(name)
    root_dir = root_dir_of(os.fspath(root_base) if root_base is not None else None, name)
    root = root_dir.rstrip("/")
    removed: List[str] = []
    lock = _claim._RootLock.lock(root, exclusive=True)
    try:
        if lock is not None:
            held = held_claims(root)
            if held:
                roles = ", ".join(r for r, _h in held)
                raise EchelonError(f"swarm {name!r} is in use ({roles}): not removing it")
            config = iox.config.default()
            config.global_cfg.prefix = iox.FileName.new(prefix)
            config.global_cfg.root_path = iox.Path.new(root_dir)
            nodes = iox.Node.list(iox.ServiceType.Ipc, config)
            alive = [n for n in nodes if type(n).__name__ == "Alive"]
            if alive:
                raise EchelonError(
                    f"swarm {name!r} still has {len(alive)} live node(s): not removing it"
                )
            shutil.rmtree(root)
            removed.append(root)
    finally:
        if lock is not None:
            lock.release()
    try:
        names = os.listdir(SHM_DIR)
    except OSError:
        names = []
    for n in names:
        if n.startswith(prefix):
            try:
                os.remove(os.path.join(SHM_DIR, n))
                removed.append(os.path.join(SHM_DIR, n))
            except FileNotFoundError:
                pass
    return removed
