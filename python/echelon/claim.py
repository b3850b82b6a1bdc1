"""Claims: one live owner per name of a swarm, with the file protocol of
``shared/bus/src/claim.rs``, so Python and Rust processes refuse each other.

A claim is the file ``<root>/claims/<role>`` (roles ``launcher``, ``mocap``, ``brain.<vehicle>``,
``plant.<vehicle>``, ``recorder.<name>``) holding an exclusive ``flock(2)``; its holder writes
``pid=<pid>``, once it has its node ``node=<032x>``, and ``check=<016x>`` (FNV-1a of the lines
before it). A claimant holds a shared lock on the root folder while it claims (a cleaner takes
it exclusively while it removes the folder). The kernel releases the lock with the process, so a
holder killed with SIGKILL frees its name by itself.
"""

from __future__ import annotations

import errno
import fcntl
import os
import time
from dataclasses import dataclass
from typing import List, Optional, Tuple

from .errors import ClaimBusy, EchelonError, InvalidName, NameHeld
from .namespace import fnv1a64, validate_name

__all__ = [
    "CLAIMS_DIR",
    "Claim",
    "Holder",
    "check_role",
    "describe_role",
    "claim_path",
    "read_claim",
    "held_at",
    "held_claims",
]

#: The folder of the claim files inside a swarm's root folder.
CLAIMS_DIR = "claims"
#: How long a claimant keeps trying while a claim is in transition, s.
PATIENCE_S = 2.0
#: Pause between two tries, s.
RETRY_S = 0.005


def check_role(role: str) -> str:
    """Checks a claim role (its file name): ``launcher``, ``mocap``, ``brain.<name>``,
    ``plant.<name>``, ``recorder.<name>``."""
    if role in ("launcher", "mocap"):
        return role
    kind, dot, name = role.partition(".")
    if not dot or kind not in ("brain", "plant", "recorder"):
        raise InvalidName(
            f"unknown claim role {role!r} (expected launcher, mocap, brain.<vehicle>, "
            "plant.<vehicle> or recorder.<name>)"
        )
    validate_name(name, f"{kind} name in claim role {role!r}")
    return role


def describe_role(role: str) -> str:
    """The role in words, as Rust's ``Role`` displays it ("vehicle f1's brain")."""
    if role == "launcher":
        return "the launcher (echelon run)"
    if role == "mocap":
        return "the mocap emulator"
    kind, _, name = role.partition(".")
    if kind in ("brain", "plant"):
        return f"vehicle {name}'s {kind}"
    if kind == "recorder":
        return f'recorder "{name}"'
    return role


def claim_path(root: str, role: str) -> str:
    """The claim file of ``role`` in the swarm's root folder ``root``."""
    return os.path.join(root, CLAIMS_DIR, check_role(role))


@dataclass(frozen=True)
class Holder:
    """What a claim file says of its holder."""

    pid: Optional[int] = None
    node: Optional[int] = None

    def to_text(self) -> str:
        """The file's text (``pid=``, ``node=``, ``check=`` lines)."""
        text = ""
        if self.pid is not None:
            text += f"pid={self.pid}\n"
        if self.node is not None:
            text += f"node={self.node:032x}\n"
        return text + f"check={fnv1a64(text.encode()):016x}\n"

    @staticmethod
    def parse(text: str) -> Optional["Holder"]:
        """Parses a file's text; ``None`` unless it is complete and its check matches."""
        body, sep, check = text.rstrip("\n").rpartition("check=")
        if not sep:
            return None
        try:
            if int(check, 16) != fnv1a64(body.encode()):
                return None
        except ValueError:
            return None
        pid = node = None
        for line in body.splitlines():
            key, eq, value = line.partition("=")
            if not eq:
                return None
            try:
                if key == "pid":
                    pid = int(value)
                elif key == "node":
                    node = int(value, 16)
            except ValueError:
                return None
        return Holder(pid=pid, node=node)


# What reading a claim file found: ABSENT (no file), a Holder, or UNKNOWN (being written).
ABSENT = "absent"
UNKNOWN = "unknown"


def read_claim(path: str):
    """Reads the claim file at ``path`` (not whether it is held): ``ABSENT``, a
    :class:`Holder`, or ``UNKNOWN`` when unreadable or incomplete."""
    try:
        with open(path, "rb") as f:
            data = f.read(4096)
    except FileNotFoundError:
        return ABSENT
    except OSError:
        return UNKNOWN
    try:
        holder = Holder.parse(data.decode())
    except UnicodeDecodeError:
        return UNKNOWN
    return UNKNOWN if holder is None else holder


def _read_open(fd: int) -> Optional[Holder]:
    try:
        return Holder.parse(os.pread(fd, 512, 0).decode())
    except (OSError, UnicodeDecodeError):
        return None


def _names(path: str, fd: int) -> bool:
    """Whether ``fd`` is what ``path`` names now (same device and inode)."""
    try:
        p, f = os.stat(path), os.fstat(fd)
    except OSError:
        return False
    return (p.st_dev, p.st_ino) == (f.st_dev, f.st_ino)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except (OverflowError, ValueError):
        return False
    return True


def _make_dirs(path: str) -> None:
    """Makes ``path`` and every missing folder above it with mode 0750, as iceoryx2 does."""
    missing = []
    d = path
    while d and not os.path.isdir(d):
        missing.append(d)
        parent = os.path.dirname(d)
        if parent == d:
            break
        d = parent
    for d in reversed(missing):
        try:
            os.mkdir(d, 0o750)
            os.chmod(d, 0o750)
        except FileExistsError:
            pass


class _RootLock:
    """A lock on a swarm's root folder (shared while claiming, exclusive while cleaning)."""

    def __init__(self, fd: int) -> None:
        self.fd = fd

    @staticmethod
    def lock(root: str, exclusive: bool) -> Optional["_RootLock"]:
        deadline = time.monotonic() + PATIENCE_S
        while True:
            try:
                fd = os.open(root, os.O_RDONLY | os.O_CLOEXEC)
            except FileNotFoundError:
                return None
            try:
                fcntl.flock(fd, (fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH) | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                if time.monotonic() < deadline:
                    time.sleep(RETRY_S)
                    continue
                raise ClaimBusy(
                    f"{root} stayed locked by a cleaner (echelon clean) for {PATIENCE_S} s"
                ) from None
            except OSError:
                os.close(fd)
                raise
            if _names(root, fd):
                return _RootLock(fd)
            os.close(fd)  # removed (and perhaps made again) meanwhile

    def release(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


class Claim:
    """One held name of a swarm. :meth:`release` (or the ``Swarm``'s ``close()``) gives it up
    and removes its file; a killed holder's name is free at once (the kernel drops the lock)."""

    def __init__(self, fd: int, path: str, swarm: str, role: str) -> None:
        self._fd = fd
        self.path = path
        self.swarm = swarm
        self.role = role
        self.holder = Holder(pid=os.getpid())
        self._write()

    @staticmethod
    def take(root: str, swarm: str, role: str) -> "Claim":
        """Takes ``role`` in the swarm whose root folder is ``root``; :class:`NameHeld` (with
        the holder's pid) while another live process holds it. Never blocks for long."""
        check_role(role)
        path = claim_path(root, role)
        deadline = time.monotonic() + PATIENCE_S
        seen: Optional[Holder] = None
        while True:
            if time.monotonic() >= deadline + PATIENCE_S:
                raise ClaimBusy(f"{root} keeps vanishing (a cleaner in a loop?)")
            try:
                _make_dirs(os.path.dirname(path))
            except FileNotFoundError:
                continue
            root_lock = _RootLock.lock(root, exclusive=False)
            if root_lock is None:
                continue
            try:
                fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o600)
            except FileNotFoundError:
                root_lock.release()
                continue
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                root_lock.release()
                holder = _read_open(fd)
                if holder is not None:
                    seen = holder
                pid = holder.pid if holder is not None else None
                still = _names(path, fd)
                os.close(fd)
                if pid is not None and _alive(pid) and still:
                    raise NameHeld(swarm, role, pid) from None
                if time.monotonic() >= deadline:
                    raise NameHeld(swarm, role, seen.pid if seen else None) from None
                time.sleep(RETRY_S)
                continue
            except OSError:
                root_lock.release()
                os.close(fd)
                raise
            if not _names(path, fd):
                # Locked after its holder removed it: not the name's file any more.
                root_lock.release()
                os.close(fd)
                continue
            try:
                return Claim(fd, path, swarm, role)
            except BaseException:
                os.close(fd)
                raise
            finally:
                root_lock.release()

    def _write(self) -> None:
        text = self.holder.to_text().encode()
        try:
            os.pwrite(self._fd, text, 0)
            os.ftruncate(self._fd, len(text))
        except OSError as e:
            raise EchelonError(f"claim {self.path}: {e}") from e

    def record_node(self, swarm) -> None:
        """Writes the iceoryx2 id of ``swarm``'s node into the claim file, so subscribers with
        this owner accept its publishers. Call it before creating a publisher."""
        if self._fd < 0:
            raise EchelonError(f"claim {self.path} was released")
        self.holder = Holder(pid=self.holder.pid, node=swarm.node_id)
        self._write()

    @property
    def held(self) -> bool:
        """Whether this claim is still held (not released)."""
        return self._fd >= 0

    def release(self) -> None:
        """Gives the name up: removes the file (still the name's file), then drops the lock."""
        if self._fd < 0:
            return
        try:
            if _names(self.path, self._fd):
                try:
                    os.remove(self.path)
                except OSError:
                    pass
        finally:
            os.close(self._fd)
            self._fd = -1

    def __enter__(self) -> "Claim":
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def __del__(self) -> None:
        try:
            self.release()
        except Exception:
            pass

    def __repr__(self) -> str:
        return f"Claim(swarm={self.swarm!r}, role={self.role!r}, held={self.held})"


def held_at(path: str) -> Optional[Holder]:
    """Whether the claim file at ``path`` is held, and what it says (``None``: not held)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
    except FileNotFoundError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
            return None
        except BlockingIOError:
            pass
        deadline = time.monotonic() + PATIENCE_S
        while True:
            holder = _read_open(fd)
            alive = holder is not None and holder.pid is not None and _alive(holder.pid)
            if alive or time.monotonic() >= deadline:
                return holder if holder is not None else Holder()
            time.sleep(RETRY_S)
    finally:
        os.close(fd)


def held_claims(root: str) -> List[Tuple[str, Holder]]:
    """The held claims in the swarm's root folder ``root``, sorted by role."""
    folder = os.path.join(root, CLAIMS_DIR)
    try:
        names = os.listdir(folder)
    except FileNotFoundError:
        return []
    except OSError as e:
        if e.errno == errno.ENOTDIR:
            return []
        raise
    held = []
    for name in names:
        try:
            check_role(name)
        except InvalidName:
            continue
        holder = held_at(os.path.join(folder, name))
        if holder is not None:
            held.append((name, holder))
    return sorted(held)
