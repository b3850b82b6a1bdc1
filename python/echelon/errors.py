"""The exceptions of the ``echelon`` package (re-exported by ``echelon.swarm`` and ``echelon``)."""

from __future__ import annotations

from typing import Optional, Tuple

__all__ = [
    "EchelonError",
    "InvalidName",
    "RootTooLong",
    "BusError",
    "LayoutMismatch",
    "NameHeld",
    "ClaimBusy",
    "Terminated",
]


class EchelonError(Exception):
    """Every error of the ``echelon`` package."""


class InvalidName(EchelonError, ValueError):
    """A swarm, vehicle or observer name that is not 1..=32 ASCII letters, digits, '-' or '_',
    a topic kind that names none, or a claim role that names none."""


class RootTooLong(EchelonError, ValueError):
    """The swarm's root folder is too long for iceoryx2's Unix socket paths."""


class BusError(EchelonError):
    """iceoryx2 refused something (a node, a service, a port, a wait): what was being done and
    what iceoryx2 said."""


class LayoutMismatch(EchelonError):
    """A topic whose payload type (name, size or alignment) is not the one this package has for
    its kind: another program, or another version of Echelon, created it.

    ``theirs`` and ``ours`` are ``(type name, size, alignment)``; ``theirs`` is ``None`` when the
    existing service could not be read."""

    def __init__(
        self,
        service: str,
        theirs: Optional[Tuple[str, int, int]],
        ours: Tuple[str, int, int],
    ) -> None:
        self.service = service
        self.theirs = theirs
        self.ours = ours
        if theirs is None:
            what = "a payload type that iceoryx2 finds incompatible (unreadable)"
        else:
            what = f"payload {theirs[0]} ({theirs[1]} bytes, alignment {theirs[2]})"
        super().__init__(
            f"topic {service!r} carries {what}, not {ours[0]} ({ours[1]} bytes, alignment "
            f"{ours[2]}): another program or another version of Echelon made it"
        )


class NameHeld(EchelonError):
    """Another live process holds the claim (``pid`` from its claim file, ``None`` if it names
    none)."""

    def __init__(self, swarm: str, role: str, pid: Optional[int]) -> None:
        self.swarm = swarm
        self.role = role
        self.pid = pid
        from .claim import describe_role

        who = describe_role(role)
        if pid is not None:
            text = (
                f"swarm {swarm!r}: {who} is already running as pid {pid}; stop it with kill {pid} "
                "or pick another swarm or name"
            )
        else:
            text = (
                f"swarm {swarm!r}: {who} is already running (its claim file names no pid); stop "
                "it or pick another swarm or name"
            )
        super().__init__(text)


class ClaimBusy(EchelonError):
    """The swarm's root folder stayed locked by a cleaner (``echelon clean``) for 2 s."""


class Terminated(SystemExit):
    """Raised by the SIGTERM handler that ``Swarm`` installs (when SIGTERM had its default
    action): it unwinds like ``KeyboardInterrupt`` does on SIGINT, so ``with`` blocks close their
    swarms and no dead node is left. Uncaught, the script exits quietly with status 0, like
    Echelon's Rust processes on SIGTERM."""

    def __init__(self, signum: int = 15) -> None:
        super().__init__(0)
        self.signum = signum
