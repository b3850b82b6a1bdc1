"""The live tap (``examples/python_tap.py``) on a hand-started lockstep swarm: the Section 4
leader alone (``mocap-emulator --observers tap``, ``plant-proc``, ``leader-proc``, flags as in
``tests/tests/by_hand.rs``), read by the tap as observer ``tap``.

What must hold: the tap sees every frame from the swarm's first (frame 0) on, no gap, in
order, with the clock's time; each frame brings the leader's pose of that frame, tracked, finite,
within the mocap's noise (sigma 0.5 mm) of the plant's truth of that frame, and the leader flies
(its truth moves); as an observer it holds the clock (the swarm waits for its acknowledgements);
the command line prints one line per frame and ends quietly (``--frames``, SIGINT, a closed
pipe)."""

from __future__ import annotations

import importlib.util
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import echelon

REPO = Path(__file__).resolve().parents[2]
TAP = REPO / "examples" / "python_tap.py"
#: The pose model's position noise in section-4 (scenarios/section-4.toml), m.
SIGMA_M = 0.0005
#: Lockstep frame length, s (50 Hz).
DT_S = 0.02
#: Generous: a loaded machine may starve a process for seconds; nothing here is timed.
PATIENT_MS = "60000"


def _load_tap():
    spec = importlib.util.spec_from_file_location("python_tap", TAP)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


tap_mod = _load_tap()


def start_swarm(procs, swarm: str, observer: str, frames: int) -> None:
    """The Section 4 leader alone, lockstep, with ``observer`` in the clock's barrier."""
    common = ["--swarm", swarm, "--scenario", "section-4", "--clock", "lockstep"]
    procs.start(
        ["mocap-emulator", *common, "--expect", "1", "--frames", str(frames)]
        + ["--observers", observer, "--barrier-timeout-ms", PATIENT_MS]
        + ["--observer-timeout-ms", PATIENT_MS],
        "mocap",
    )
    procs.start(
        ["plant-proc", *common, "--vehicle", "leader", "--barrier-timeout-ms", PATIENT_MS],
        "plant-leader",
    )
    procs.start(["leader-proc", *common, "--vehicle", "leader"], "leader")


def test_the_tap_as_observer_sees_every_frame_and_every_pose_of_a_lockstep_swarm(
    swarm_name, procs
):
    n = 150
    with echelon.Swarm(swarm_name, node_name="test") as swarm:
        # The truth the poses measure, subscribed before the plant exists (nothing is missed:
        # the clock cannot run more than the observer lag, 8 frames, past our acknowledgement).
        truth_sub = swarm.subscribe("leader", "truth", owner="plant.leader")
        tap = tap_mod.Tap(swarm, vehicles=["leader"], observer="tap")
        start_swarm(procs, swarm_name, "tap", frames=n + 50)
        truths = {}
        seen = []
        held = None
        for frame in tap.frames(timeout_s=60):
            for t in truth_sub.drain():
                truths[t.frame] = t
            seen.append(frame)
            if len(seen) == 60 and held is None:
                # Stop reading for a second: the clock waits for us (lag 8), so the plant's
                # truths do not run away.
                time.sleep(1.0)
                for t in truth_sub.drain():
                    truths[t.frame] = t
                held = (frame.tick.frame, max(truths))
            if len(seen) == n:
                break
        for t in truth_sub.drain():
            truths[t.frame] = t
        assert len(seen) == n, f"the tap saw {len(seen)} frames: {procs.report()}"
        frames = [f.tick.frame for f in seen]
        assert frames == list(range(n)), f"gaps or disorder: {frames}"
        for f in seen:
            assert math.isclose(f.tick.time_s, f.tick.frame * DT_S, abs_tol=1e-9)
            assert f.tick.lockstep == 1 and math.isclose(f.tick.dt_s, DT_S)
        poses = [f.poses["leader"] for f in seen]
        missing = [f.tick.frame for f, p in zip(seen, poses) if p is None]
        assert not missing, f"frames without the leader's pose: {missing}"
        for f, p in zip(seen, poses):
            assert p.frame == f.tick.frame and p.time_s == f.tick.time_s
            assert p.tracked == 1 and p.is_finite()
            assert math.isclose(sum(q * q for q in p.attitude_wxyz), 1.0, abs_tol=1e-9)
        # Against the truth of the same frame, within the noise.
        assert set(frames) <= set(truths), "frames without the plant's truth"
        err = np.array(
            [np.subtract(p.position_ned_m, truths[p.frame].position_ned_m) for p in poses]
        )
        assert np.all(np.abs(err) < 10 * SIGMA_M), f"largest error {np.abs(err).max()} m"
        # A measurement, not a copy: the residuals have the noise's size.
        assert 0.3 * SIGMA_M < err.std() < 3 * SIGMA_M, f"residual std {err.std()} m"
        # The leader flies: its height changed over the frames (it takes off towards -1.6 m).
        z = [truths[f].position_ned_m[2] for f in frames]
        assert z[0] == 0.0 and z[-1] < -0.01, f"leader z from {z[0]} to {z[-1]} m"
        # Held: while the tap slept, the truths stopped within the lag of its acknowledgement.
        at, newest = held
        assert newest <= at + 8 + 1, f"acknowledged {at}, the plant ran to {newest}"
        assert truth_sub.counters.rejected == 0 and tap.clock.counters.rejected == 0


def _tap_cmd(swarm: str, *extra: str):
    return [sys.executable, str(TAP), "--swarm", swarm, *extra]


def _env():
    return dict(os.environ, PYTHONPATH=str(REPO / "python"))


def wait_until_subscribed(swarm_name: str, observer: str, proc, procs) -> None:
    """Waits until the tap made its acknowledgement topic (it does once it is subscribed).

    Started later, it could miss the first frames: a lockstep mocap runs ``--observer-lag``
    frames before it waits for a first acknowledgement, and a subscriber that arrives while
    the clock waits gets no tick (iceoryx2 hands the history over on the publisher's next
    publish), so the tap and the clock would wait for each other until the observer timeout."""
    with echelon.Swarm(swarm_name, node_name="probe") as s:
        deadline = time.monotonic() + 60
        while observer not in s.discover_vehicles("frame"):
            assert proc.poll() is None and time.monotonic() < deadline, procs.log(proc)
            time.sleep(0.05)


def test_the_tap_command_prints_n_frames_then_ends_quietly(swarm_name, procs):
    n = 60
    tap = procs.start(
        _tap_cmd(swarm_name, "--observer", "tap", "--frames", str(n)),
        "tap",
        stdout=subprocess.PIPE,
        env=_env(),
    )
    wait_until_subscribed(swarm_name, "tap", tap, procs)
    start_swarm(procs, swarm_name, "tap", frames=n + 50)
    out, _ = tap.communicate(timeout=120)
    assert tap.returncode == 0, procs.log(tap)
    assert procs.log(tap) == "", "the tap wrote to stderr"
    lines = out.decode().splitlines()
    assert len(lines) == n, out
    rows = [line.split() for line in lines]
    # From the swarm's first frame on, every frame.
    assert [int(r[0]) for r in rows] == list(range(n))
    for r in rows:
        assert math.isclose(float(r[1]), int(r[0]) * DT_S, abs_tol=5e-4)
    # The leader is discovered (its plant's claim, its pose topic) within the frames the clock
    # may run past the tap's acknowledgements (2 x the observer lag of 8), then in every line.
    has_leader = ["leader" in r and r[r.index("leader") + 1] != "-" for r in rows]
    first = has_leader.index(True)
    assert first <= 16 and all(has_leader[first:]), out
    for r in rows[first:]:
        i = r.index("leader")
        xyz = [float(v) for v in r[i + 1 : i + 4]]
        assert all(math.isfinite(v) for v in xyz), r
    with_leader = rows[first:]
    # The leader starts on the floor at its scenario's initial position (-1.0, 0.48, 0).
    i = with_leader[0].index("leader")
    x0, y0 = (float(v) for v in with_leader[0][i + 1 : i + 3])
    assert abs(x0 + 1.0) < 0.05 and abs(y0 - 0.48) < 0.05, with_leader[0]


def test_the_tap_command_ends_quietly_on_sigint_and_on_a_closed_pipe(swarm_name, procs):
    # Not an observer: the swarm runs at its own pace (no --observers: only the tap is slow).
    common = ["--swarm", swarm_name, "--scenario", "section-4", "--clock", "lockstep"]
    procs.start(["mocap-emulator", *common, "--expect", "1"], "mocap")
    procs.start(["plant-proc", *common, "--vehicle", "leader"], "plant-leader")
    procs.start(["leader-proc", *common, "--vehicle", "leader"], "leader")
    # A reader that takes three lines and goes away: the tap's next write finds the pipe closed.
    head = subprocess.Popen(["head", "-n", "3"], stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    try:
        tap = procs.start(
            _tap_cmd(swarm_name, "--vehicles", "leader"), "tap-pipe", stdout=head.stdin, env=_env()
        )
        head.stdin.close()
        got = head.stdout.read()
        head.wait(timeout=120)
    finally:
        if head.poll() is None:
            head.kill()
            head.wait()
    assert len(got.decode().splitlines()) == 3
    assert tap.wait(timeout=60) == 0, procs.log(tap)
    assert procs.log(tap) == ""
    # SIGINT while it reads.
    tap = procs.start(
        _tap_cmd(swarm_name, "--vehicles", "leader"), "tap-int", stdout=subprocess.PIPE, env=_env()
    )
    assert tap.stdout.readline(), procs.log(tap)
    tap.send_signal(signal.SIGINT)
    tap.communicate(timeout=60)
    assert tap.returncode == 0, procs.log(tap)
    assert procs.log(tap) == ""


def test_the_tap_command_refuses_bad_flags_and_a_taken_observer_name(swarm_name, iox_root):
    bad = subprocess.run(_tap_cmd("a.b"), capture_output=True, env=_env(), timeout=60)
    assert bad.returncode == 2 and b"'a.b'" in bad.stderr
    bad = subprocess.run(
        _tap_cmd(swarm_name, "--frames", "0"), capture_output=True, env=_env(), timeout=60
    )
    assert bad.returncode == 2 and b"--frames 0" in bad.stderr
    if importlib.util.find_spec("matplotlib") is None:
        plot = subprocess.run(
            _tap_cmd(swarm_name, "--plot"), capture_output=True, env=_env(), timeout=60
        )
        assert plot.returncode == 2 and b"--plot needs matplotlib" in plot.stderr
    with echelon.Swarm(swarm_name) as s:
        s.claim("recorder.tap")
        taken = subprocess.run(
            _tap_cmd(swarm_name, "--observer", "tap"), capture_output=True, env=_env(), timeout=60
        )
    assert taken.returncode == 3, taken.stderr
    assert f"recorder \"tap\" is already running as pid {os.getpid()}".encode() in taken.stderr
