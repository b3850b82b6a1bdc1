"""Fixtures shared by the ``echelon`` package's tests (the contract of /work/py-api.md):

- ``bin_dir``: the folder of the Rust binaries (``$ECHELON_BIN_DIR``, default
  ``<repo>/target/debug``);
- ``swarm_name``: a short swarm name unique to the test;
- ``iox_root``: a fresh ``ECHELON_IOX_ROOT`` for the test (short: iceoryx2's socket paths), set
  in the environment of the test and of every process it starts; removed afterwards with the
  ``/dev/shm`` files of every swarm under it;
- ``procs``: the processes a test starts (``procs.start(args, log_name)`` -> ``Popen``); on
  teardown SIGTERM, SIGKILL after 2 s, every one reaped by pid; their logs are printed when the
  test failed.
"""

from __future__ import annotations

import itertools
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Union

import pytest

REPO = Path(__file__).resolve().parents[2]

# The checkout's package first, whatever is installed: the tests test this tree.
sys.path.insert(0, str(REPO / "python"))

from echelon.namespace import purge_root_base  # noqa: E402  (the path above first)

_counter = itertools.count()


@pytest.hookimpl(tryfirst=True, hookwrapper=True)
def pytest_runtest_makereport(item, call):
    # Each phase's report on the item, so fixtures can tell a failed test at teardown.
    outcome = yield
    rep = outcome.get_result()
    setattr(item, "rep_" + rep.when, rep)


def _failed(request) -> bool:
    return any(
        getattr(getattr(request.node, "rep_" + when, None), "failed", False)
        for when in ("setup", "call")
    )


@pytest.fixture(scope="session")
def bin_dir() -> Path:
    """The folder with ``echelon``, ``mocap-emulator``, ``plant-proc``, ``leader-proc`` and
    ``follower-proc``."""
    return Path(os.environ.get("ECHELON_BIN_DIR") or REPO / "target" / "debug")


def rust_binary(bin_dir: Path, name: str) -> Path:
    """``bin_dir/name``; fails the test, saying how to build it, when it is not there."""
    path = bin_dir / name
    if not path.is_file():
        pytest.fail(
            f"{path} does not exist: build the binaries (cargo build --workspace --bins) or set "
            "ECHELON_BIN_DIR to their folder"
        )
    return path


@pytest.fixture
def swarm_name() -> str:
    """A swarm name unique to this test and process, short enough to stay readable in the
    iceoryx2 prefix (at most 12 characters for pids up to 7 digits)."""
    return f"p{os.getpid()}x{next(_counter)}"


@pytest.fixture
def iox_root(monkeypatch) -> str:
    """A fresh, short ``ECHELON_IOX_ROOT`` (``/tmp/ei<8 chars>``: a 32-character swarm name
    still fits iceoryx2's socket paths), removed after the test with the ``/dev/shm`` files of
    every swarm that has a folder under it."""
    root = tempfile.mkdtemp(prefix="ei", dir="/tmp")
    monkeypatch.setenv("ECHELON_IOX_ROOT", root)
    yield root
    purge_root_base(root)



def _signals_as_a_terminal_gives_them() -> None:
    # A suite started in the background by a non-interactive shell (`cmd &`, `nohup`) inherits
    # SIGINT and SIGQUIT ignored, and Python keeps an ignored SIGINT ignored: a test of what
    # Ctrl-C does would then test the shell. Each process starts with them as a terminal has
    # them.
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGQUIT, signal.SIG_DFL)

class Procs:
    """The processes one test started; see the module doc."""

    def __init__(self, bin_dir: Path, log_dir: Path) -> None:
        self.bin_dir = bin_dir
        self.dir = log_dir
        self._procs: List[subprocess.Popen] = []
        self._logs: Dict[int, Path] = {}
        self._commands: Dict[int, str] = {}

    def start(
        self,
        args: Sequence[Union[str, os.PathLike]],
        log_name: str,
        stdout: Optional[int] = None,
        env: Optional[Dict[str, str]] = None,
    ) -> subprocess.Popen:
        """Starts ``args`` with stdin closed and stdout and stderr in ``<log_name>.log`` (stdout
        elsewhere when ``stdout`` is given, e.g. ``subprocess.PIPE``); returns its ``Popen``. A
        bare first word runs the Rust binary of that name in ``bin_dir`` (or a program on
        ``PATH`` when there is no such binary)."""
        args = [os.fspath(a) for a in args]
        if os.sep not in args[0]:
            if (self.bin_dir / args[0]).is_file() or shutil.which(args[0]) is None:
                args[0] = str(rust_binary(self.bin_dir, args[0]))
        log = self.dir / f"{log_name}.log"
        f = open(log, "wb")
        try:
            p = subprocess.Popen(
                args,
                stdin=subprocess.DEVNULL,
                stdout=f if stdout is None else stdout,
                stderr=f,
                env=env,
                preexec_fn=_signals_as_a_terminal_gives_them,
            )
        finally:
            f.close()
        self._procs.append(p)
        self._logs[p.pid] = log
        self._commands[p.pid] = " ".join(args)
        return p

    def log(self, p: subprocess.Popen) -> str:
        """What process ``p`` wrote to its log so far."""
        try:
            return self._logs[p.pid].read_text(errors="replace")
        except OSError:
            return ""

    def stop_all(self) -> None:
        """SIGTERM (and SIGCONT) to every process still running, SIGKILL to those left after
        2 s; every one reaped."""
        for p in self._procs:
            if p.poll() is None:
                for sig in (signal.SIGTERM, signal.SIGCONT):
                    try:
                        p.send_signal(sig)
                    except ProcessLookupError:
                        pass
        deadline = time.monotonic() + 2.0
        for p in self._procs:
            try:
                p.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()

    def report(self) -> str:
        """Every command with its status and log."""
        out = []
        for p in self._procs:
            out.append(f"--- {self._commands[p.pid]} (pid {p.pid}): exit {p.returncode}")
            out.append(self.log(p))
        return "\n".join(out)


@pytest.fixture
def procs(request, bin_dir, iox_root, tmp_path):
    """The processes this test starts (see :class:`Procs`); torn down before ``iox_root``."""
    ps = Procs(bin_dir, tmp_path)
    yield ps
    ps.stop_all()
    if _failed(request):
        sys.stderr.write(ps.report() + "\n")
