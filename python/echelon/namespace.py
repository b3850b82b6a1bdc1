"""A swarm's namespace as ``shared/bus/src/namespace.rs`` and ``qos.rs`` make it: the iceoryx2
prefix, the root folder, the service names and the sizing of every service.

>>> namespace_prefix("lab")
'e.lab.'
>>> namespace_root_in("/tmp/echelon", "lab")
'/tmp/echelon/lab'
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from typing import Optional

from .errors import InvalidName, RootTooLong
from .messages import KINDS

__all__ = [
    "MAX_NAME_LEN",
    "READABLE_PREFIX_MAX",
    "ROOT_ENV",
    "DEFAULT_ROOT_BASE",
    "MAX_ROOT_DIR_LEN",
    "EVENT_SUFFIX",
    "SHM_DIR",
    "EVENT_ID_MAX",
    "Qos",
    "QOS_TOPIC",
    "QOS_CLOCK",
    "qos_of",
    "validate_name",
    "check_kind",
    "namespace_prefix",
    "root_base_from_env",
    "namespace_root_in",
    "root_dir_of",
    "service_name",
    "fnv1a64",
]

#: Longest swarm or vehicle name, characters.
MAX_NAME_LEN = 32
#: Swarm names up to this length appear verbatim in the prefix; longer ones hashed.
READABLE_PREFIX_MAX = 12
#: Environment variable naming the folder under which every swarm's root folder is made.
ROOT_ENV = "ECHELON_IOX_ROOT"
#: Folder under which swarm root folders are made when ``ROOT_ENV`` is not set.
DEFAULT_ROOT_BASE = "/tmp/echelon"
#: Suffix of the listeners' Unix sockets (iceoryx2's ``.event``, shortened).
EVENT_SUFFIX = ".ev"
#: Longest root folder path with its trailing '/', bytes (``sun_path`` holds 107 bytes: the
#: socket is ``<root>/<prefix, up to 15><port id, up to 39 digits><suffix>``).
MAX_ROOT_DIR_LEN = 107 - 15 - 39 - len(EVENT_SUFFIX)
#: Where POSIX shared memory lives on Linux (flat: only the prefix separates swarms there).
SHM_DIR = "/dev/shm"
#: The largest event id on the swarm's event services (every notification is id 0).
EVENT_ID_MAX = 0

_NAME = re.compile(r"[A-Za-z0-9_-]")


def validate_name(name: str, what: str = "name") -> str:
    """Checks a swarm, vehicle or observer name: 1..=32 ASCII letters, digits, '-' or '_'.
    Returns it; raises :class:`InvalidName` naming the value otherwise."""
    if not isinstance(name, str):
        raise InvalidName(f"{what} {name!r} is not a string")
    if not name:
        raise InvalidName(f"empty {what} (expected 1..={MAX_NAME_LEN} characters)")
    if len(name) > MAX_NAME_LEN:
        raise InvalidName(
            f"{what} {name!r} is {len(name)} characters long (at most {MAX_NAME_LEN})"
        )
    for c in name:
        if not _NAME.fullmatch(c):
            raise InvalidName(
                f"{what} {name!r} contains {c!r} (only ASCII letters, digits, '-' and '_')"
            )
    return name


def check_kind(kind: str) -> str:
    """Checks a topic kind (``"pose"``, ...); raises :class:`InvalidName` otherwise."""
    if kind not in KINDS:
        raise InvalidName(f"unknown topic kind {kind!r} (expected {', '.join(KINDS)})")
    return kind


def fnv1a64(data: bytes) -> int:
    """FNV-1a, 64 bit (the namespace hash and the claim files' check)."""
    h = 0xCBF2_9CE4_8422_2325
    for b in data:
        h ^= b
        h = (h * 0x0100_0000_01B3) & 0xFFFF_FFFF_FFFF_FFFF
    return h


def _base36(v: int) -> str:
    digits = "0123456789abcdefghijklmnopqrstuvwxyz"
    out = ""
    while True:
        out = digits[v % 36] + out
        v //= 36
        if v == 0:
            return out


def namespace_prefix(swarm: str) -> str:
    """The iceoryx2 ``global.prefix`` of a swarm: ``e.<swarm>.`` for names of at most 12
    characters, else ``e<h>.`` with ``h`` the base-36 FNV-1a hash of the name."""
    validate_name(swarm, "swarm name")
    if len(swarm) <= READABLE_PREFIX_MAX:
        return f"e.{swarm}."
    return f"e{_base36(fnv1a64(swarm.encode()))}."


def root_base_from_env() -> str:
    """``$ECHELON_IOX_ROOT`` if set and not empty, else ``/tmp/echelon``."""
    return os.environ.get(ROOT_ENV) or DEFAULT_ROOT_BASE


def namespace_root_in(base: str, swarm: str) -> str:
    """The root folder of a swarm under ``base``: ``<base>/<swarm>``."""
    validate_name(swarm, "swarm name")
    return os.path.join(os.fspath(base), swarm)


def root_dir_of(base: Optional[str], swarm: str) -> str:
    """The checked root folder with its trailing '/', as iceoryx2 takes it: absolute and at
    most :data:`MAX_ROOT_DIR_LEN` bytes (:class:`RootTooLong` otherwise)."""
    root = namespace_root_in(base if base is not None else root_base_from_env(), swarm)
    if not os.path.isabs(root):
        raise InvalidName(f"iceoryx2 root folder {root!r} is not absolute (set {ROOT_ENV})")
    root_dir = root.rstrip("/") + "/"
    if len(root_dir.encode()) > MAX_ROOT_DIR_LEN:
        raise RootTooLong(
            f"iceoryx2 root folder {root} is too long for Unix socket paths (at most "
            f"{MAX_ROOT_DIR_LEN} bytes; set {ROOT_ENV} to a shorter folder or use a shorter "
            "swarm name)"
        )
    return root_dir


def service_name(swarm: str, vehicle: str, kind: str) -> str:
    """The iceoryx2 service name ``<swarm>/<vehicle>/<kind>``."""
    return f"{swarm}/{vehicle}/{kind}"


@dataclass(frozen=True)
class Qos:
    """The sizing of a topic's publish-subscribe service and its event service (``qos.rs``, checked
    against ``shared/bus/namespace.json`` by the tests):
    whoever creates a service fixes these, so every opener uses the same."""

    history: int
    subscriber_buffer: int
    max_publishers: int
    max_subscribers: int
    max_nodes: int
    max_notifiers: int
    max_listeners: int


#: Per-vehicle topics (truth, pose, cmd, reference, status).
QOS_TOPIC = Qos(
    history=1,
    subscriber_buffer=64,
    max_publishers=4,
    max_subscribers=24,
    max_nodes=64,
    max_notifiers=4,
    max_listeners=24,
)
#: The swarm-wide clock and fault topics (and observers' acknowledgements: kind ``frame``).
QOS_CLOCK = Qos(
    history=1,
    subscriber_buffer=64,
    max_publishers=4,
    max_subscribers=1024,
    max_nodes=1024,
    max_notifiers=4,
    max_listeners=1024,
)


def qos_of(kind: str) -> Qos:
    """The sizing of a kind's services: ``frame`` and ``fault`` are swarm-wide."""
    check_kind(kind)
    return QOS_CLOCK if kind in ("frame", "fault") else QOS_TOPIC


#: How old a shared-memory file of size zero must be before it counts as half made (Rust's
#: ``HALF_MADE_MIN_AGE``).
HALF_MADE_MIN_AGE_S = 2.0


def remove_half_made_segments(prefix: str) -> int:
    """Removes the /dev/shm files of ``prefix`` with size zero, last changed at least
    :data:`HALF_MADE_MIN_AGE_S` ago: segments whose creator was killed between creating and
    sizing them, on which iceoryx2's clean-up of dead nodes (run by node creation) waits
    forever. What Rust's ``echelon_bus::remove_half_made_segments`` does; returns the count."""
    import time

    try:
        names = os.listdir(SHM_DIR)
    except OSError:
        return 0
    now = time.time()
    removed = 0
    for name in names:
        if not name.startswith(prefix):
            continue
        path = os.path.join(SHM_DIR, name)
        try:
            st = os.stat(path)
            if st.st_size == 0 and now - st.st_mtime >= HALF_MADE_MIN_AGE_S:
                os.remove(path)
                removed += 1
        except OSError:
            pass
    return removed


def purge_root_base(base: str) -> None:
    """Removes a root base folder (an ``ECHELON_IOX_ROOT``) with every swarm under it and their
    files in /dev/shm, without asking whether anything still uses them: for tests and
    benchmarks that made the folder themselves and stopped their processes.
    :func:`echelon.remove_namespace` is the checked removal of one swarm."""
    import shutil

    prefixes = []
    for name in os.listdir(base) if os.path.isdir(base) else []:
        try:
            prefixes.append(namespace_prefix(name))
        except Exception:  # not a swarm's folder
            pass
    shutil.rmtree(base, ignore_errors=True)
    try:
        shm = os.listdir(SHM_DIR)
    except OSError:
        shm = []
    for f in shm:
        if any(f.startswith(p) for p in prefixes):
            try:
                os.remove(os.path.join(SHM_DIR, f))
            except FileNotFoundError:
                pass
