"""Python in an Echelon swarm, over the same iceoryx2 shared memory as the Rust processes.

- :mod:`echelon.messages`: the bus payloads (``ctypes`` classes and numpy dtypes with the Rust
  ``#[repr(C)]`` layouts);
- :mod:`echelon.swarm` (re-exported here): :class:`Swarm`, its subscribers, publishers and
  claims;
- ``echelon.load``: a recording as numpy arrays (``echelon.recording``).
"""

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
from .messages import (
    CLOCK_SOURCE,
    DTYPES,
    FAULT_SOURCE,
    KINDS,
    MESSAGE_OF_KIND,
    MESSAGES,
    BrainState,
    Command,
    CommandMode,
    FaultEvent,
    Message,
    Pose,
    Reference,
    Role,
    Status,
    Tick,
    Truth,
    TruthFlag,
)
from .swarm import (
    Claim,
    ForeignPublisher,
    Holder,
    Publisher,
    Qos,
    RxCounters,
    Subscriber,
    Swarm,
    held_claims,
    namespace_prefix,
    namespace_root_in,
    qos_of,
    remove_namespace,
    root_base_from_env,
    validate_name,
)

__version__ = "0.1.0"


def __getattr__(name):
    # echelon.load lives in echelon.recording (imported on first use: it needs mcap).
    if name == "load":
        from .recording import load

        return load
    raise AttributeError(f"module 'echelon' has no attribute {name!r}")
