"""A Python vehicle in a Rust swarm (issue 13, items 3 and 6), every flight in lockstep:

- ``examples/python_follower.py`` started by hand beside a Rust leader (mocap emulator, two
  plants, ``leader-proc``) reaches ``formation``, and its plant's truth stays within a stated
  bound of where the paper's formation puts it (leader + rotated offset), not only its own
  formation error;
- a cascade through Python by ``echelon run``: leader -> p1 (the Python brain, a scenario
  ``brain_command``) -> f2 (a Rust ``follower-proc`` that follows p1): both reach formation in
  the run's summary, and the truths agree;
- bad input from Python: NaN and stale (backwards) frames published by the owner of a topic
  that a Rust process reads are refused and counted exactly: poses read by a Rust brain (its
  status's ``frames_rejected``), commands read by a Rust plant (its log at its end), and the
  flight goes on with the good ones.

The test process reads every flight as a lockstep observer (``--observers`` / ``--observer``),
acknowledging each clock frame it has drained, so it sees every frame's truths and statuses.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import echelon
from echelon.messages import (
    BrainState,
    Command,
    CommandMode,
    Pose,
    Tick,
)

REPO = Path(__file__).resolve().parents[2]
FOLLOWER = REPO / "examples" / "python_follower.py"
RATE_HZ = 50.0
OBSERVER = "pytap"
# Wall-time bound of a flight: generous (a loaded machine), the pass/fail checks are sim-time.
FLIGHT_WALL_S = 600.0
# By hand, the barrier's waits (a plant's for its brain, the mocap's for a plant and for the
# test's acknowledgements) are long enough that no participant is dropped on a loaded machine:
# the flight is then the same whatever the scheduler does.
PLANT_WAIT = ["--barrier-timeout-ms", "20000"]
MOCAP_WAIT = ["--barrier-timeout-ms", "40000", "--observer-timeout-ms", "60000"]

# The leader flies a circle of radius 3 m at 0.5 m/s, 1.5 m up (curvature 1/3 1/m); p1 follows
# it 0.5 m behind and 1 m to its right, f2 follows p1 0.5 m behind and 0.5 m to its right (the
# first two levels of cascade-15). Each starts on the floor 0.5 m north of its formation place.
D_P1 = (0.5, 1.0, 0.0)
D_F2 = (0.5, 0.5, 0.0)


def scenario_text(p1_brain: str | None, with_f2: bool) -> str:
    text = f"""
name = "python-vehicle"
seed = 1
duration_s = 40.0
clock = "lockstep"

[mocap]
rate_hz = {RATE_HZ}
model = {{ kind = "pose", position_sigma_m = 0.0005, attitude_sigma_rad = 0.0017 }}

[formation]
trigger_e_max_m = 0.15
settle_s = 20.0

[defaults]
actuation = "body_rate"
estimator = {{ kind = "kalman", position_sigma_m = 0.0005 }}

[[vehicles]]
name = "leader"
initial_position_m = [3.5, 0.0, 0.0]
path = {{ kind = "circle", center_m = [0.0, 0.0, -1.5], radius_m = 3.0, speed_mps = 0.5 }}

[[vehicles]]
name = "p1"
leader = "leader"
offset_m = [{D_P1[0]}, {D_P1[1]}, {D_P1[2]}]
initial_position_m = [4.5, -0.5, 0.0]
"""
    if p1_brain is not None:
        text += f"brain_command = {p1_brain}\n"
    if with_f2:
        text += f"""
[[vehicles]]
name = "f2"
leader = "p1"
offset_m = [{D_F2[0]}, {D_F2[1]}, {D_F2[2]}]
initial_position_m = [5.0, -1.0, 0.0]
"""
    return text


class Tap:
    """The test's view of a lockstep swarm: every frame's truths and statuses of ``vehicles``,
    each clock frame acknowledged on ``<swarm>/pytap/frame`` once drained."""

    def __init__(self, swarm: str, vehicles: list[str]):
        self.swarm = echelon.Swarm(swarm, node_name="pytest-tap")
        self.clock = self.swarm.subscribe(echelon.CLOCK_SOURCE, "frame", owner="mocap")
        self.truth_subs = {v: self.swarm.subscribe(v, "truth") for v in vehicles}
        self.status_subs = {v: self.swarm.subscribe(v, "status") for v in vehicles}
        self.ack = self.swarm.publisher(OBSERVER, "frame")
        self.truths: dict[str, dict[int, object]] = {v: {} for v in vehicles}
        self.statuses: dict[str, dict[int, object]] = {v: {} for v in vehicles}
        self.last_frame: int | None = None

    def pump(self) -> None:
        self.clock.wait(0.05)
        ticks = self.clock.drain()
        for v, sub in self.truth_subs.items():
            for t in sub.drain():
                self.truths[v][int(t.frame)] = t
        for v, sub in self.status_subs.items():
            for s in sub.drain():
                self.statuses[v][int(s.frame)] = s
        if ticks:
            t = ticks[-1]
            self.last_frame = int(t.frame)
            self.ack.publish(Tick(frame=t.frame, time_s=t.time_s, dt_s=t.dt_s, lockstep=1))

    def follow(self, done, what: str) -> None:
        """Pumps until ``done()``, at most :data:`FLIGHT_WALL_S` of wall time."""
        deadline = time.monotonic() + FLIGHT_WALL_S
        while not done():
            assert time.monotonic() < deadline, f"{what} did not end in {FLIGHT_WALL_S} s"
            self.pump()
        for _ in range(3):  # what the last frames published
            self.pump()

    def close(self) -> None:
        self.swarm.close()


def first_frame(statuses: dict, state: BrainState) -> int | None:
    return next((k for k in sorted(statuses) if statuses[k].state == int(state)), None)


def formation_place(leader_truth, d) -> np.ndarray:
    """Where the formation of Section 2 puts a follower of a leader moving as ``leader_truth``
    says, from the truth alone: p_F = p_L - [R(ψ) d_xy, d_z], with the virtual follower's
    heading ψ = ψ_L - asin(d_x κ_L) (Lemma 2: e₁ = ė₁ = 0 in (8) asks sin(ψ_L - ψ) = d_x κ_L,
    κ_L the signed curvature of the leader's horizontal path)."""
    p = np.array(leader_truth.position_ned_m[:])
    v = np.array(leader_truth.velocity_ned_mps[:])
    a = np.array(leader_truth.acceleration_ned_mps2[:])
    speed = math.hypot(v[0], v[1])
    kappa = (v[0] * a[1] - v[1] * a[0]) / speed**3
    psi = math.atan2(v[1], v[0]) - math.asin(d[0] * kappa)
    c, s = math.cos(psi), math.sin(psi)
    return p - np.array([c * d[0] - s * d[1], s * d[0] + c * d[1], d[2]])


def place_errors(tap: Tap, leader: str, follower: str, d, frames) -> np.ndarray:
    """‖p_follower - formation_place(leader)‖ from the truths, per frame of ``frames``."""
    out = []
    for k in frames:
        lt, ft = tap.truths[leader][k], tap.truths[follower][k]
        out.append(np.linalg.norm(np.array(ft.position_ned_m[:]) - formation_place(lt, d)))
    return np.array(out)


# The last 10 s of a flight: where the truths are checked.
CHECK_S = 10.0
# A follower's true position within this distance of its formation place over those 10 s.
PLACE_BOUND_M = 0.10
#: The cascade's formation rms from the summary, both followers, m (measured 0.0134 and 0.0171).
CASCADE_FORMATION_RMS_BOUND_M = 0.02


def test_the_python_follower_flies_by_hand_to_formation(procs, swarm_name, iox_root, tmp_path):
    scenario = tmp_path / "s.toml"
    scenario.write_text(scenario_text(None, with_f2=False))
    frames = 1500  # 30 s
    common = ["--swarm", swarm_name, "--scenario", str(scenario), "--clock", "lockstep"]
    tap = Tap(swarm_name, ["leader", "p1"])
    try:
        mocap = procs.start(
            ["mocap-emulator", *common, "--frames", str(frames), "--observers", OBSERVER,
             *MOCAP_WAIT],
            "mocap",
        )
        for v in ("leader", "p1"):
            procs.start(["plant-proc", *common, "--vehicle", v, *PLANT_WAIT], f"plant-{v}")
        procs.start(["leader-proc", *common, "--vehicle", "leader"], "leader")
        p1 = procs.start([sys.executable, str(FOLLOWER), *common, "--vehicle", "p1"], "p1")
        tap.follow(lambda: mocap.poll() is not None, "the flight")
        assert mocap.returncode == 0, procs.log(mocap)
    finally:
        tap.close()
    st = tap.statuses["p1"]
    assert sorted(st) == list(range(frames)), "a status of p1 for every frame"
    ready = first_frame(st, BrainState.Ready)
    formation = first_frame(st, BrainState.Formation)
    trigger = next(k for k in sorted(tap.statuses["leader"])
                   if tap.statuses["leader"][k].formation_started)
    print(f"p1: ready at frame {ready}, formation at frame {formation}; trigger at {trigger}")
    assert ready is not None and formation is not None
    # The leader's trigger (35) counted p1 ready: it fired after p1 was ready, and p1 saw it
    # in the leader's status one frame later.
    assert ready < trigger < formation
    assert formation == trigger + 1
    last = st[frames - 1]
    assert last.state == int(BrainState.Formation)
    assert last.role == int(echelon.Role.Follower) and last.formation_started == 1
    assert last.has_start == 1
    assert (last.frames_received, last.frames_rejected, last.frames_missed) == (frames, 0, 0)
    # Its plant's truth, not its own formation error: the last 10 s at its formation place.
    check = range(frames - int(CHECK_S * RATE_HZ), frames)
    err = place_errors(tap, "leader", "p1", D_P1, check)
    own = np.array([st[k].formation_error_m for k in check])
    print(f"p1: true distance to its formation place over the last {CHECK_S} s: "
          f"rms {np.sqrt(np.mean(err**2)):.4f} m, max {err.max():.4f} m; "
          f"its own formation error: max {own.max():.4f} m")
    assert err.max() < PLACE_BOUND_M
    # SIGTERM: it ends cleanly (exit 0), saying so.
    p1.terminate()
    assert p1.wait(timeout=10) == 0, procs.log(p1)
    assert "p1: stopping" in procs.log(p1)


def fly_p1_by_hand(procs, swarm_name, tmp_path, brain: str, frames: int) -> Tap:
    """The by-hand flight of p1 with ``brain`` ("python" or "rust"), read by a tap."""
    scenario = tmp_path / f"s-{brain}.toml"
    scenario.write_text(scenario_text(None, with_f2=False))
    swarm = f"{swarm_name}{brain[0]}"
    common = ["--swarm", swarm, "--scenario", str(scenario), "--clock", "lockstep"]
    tap = Tap(swarm, ["leader", "p1"])
    try:
        mocap = procs.start(
            ["mocap-emulator", *common, "--frames", str(frames), "--observers", OBSERVER,
             *MOCAP_WAIT],
            f"mocap-{brain}",
        )
        for v in ("leader", "p1"):
            procs.start(["plant-proc", *common, "--vehicle", v, *PLANT_WAIT], f"plant-{v}-{brain}")
        procs.start(["leader-proc", *common, "--vehicle", "leader"], f"leader-{brain}")
        if brain == "python":
            procs.start([sys.executable, str(FOLLOWER), *common, "--vehicle", "p1"], "p1-python")
        else:
            procs.start(["follower-proc", *common, "--vehicle", "p1"], "p1-rust")
        tap.follow(lambda: mocap.poll() is not None, f"the flight with the {brain} brain")
        assert mocap.returncode == 0, procs.log(mocap)
    finally:
        tap.close()
    return tap


def test_the_python_follower_flies_the_flight_of_follower_proc(procs, swarm_name, iox_root, tmp_path):
    """The same lockstep flight with p1's brain in Python and in Rust: the generator, the
    estimator, the own-state filter and the tracking law are ports, so the flights agree to
    rounding (measured: 1.2e-14 m over 60 s), frame by frame and state by state."""
    frames = 1000
    py = fly_p1_by_hand(procs, swarm_name, tmp_path, "python", frames)
    rs = fly_p1_by_hand(procs, swarm_name, tmp_path, "rust", frames)

    def positions(tap):
        return np.array([tap.truths["p1"][k].position_ned_m[:] for k in range(frames)])

    diff = np.abs(positions(py) - positions(rs)).max()
    print(f"p1's truth, Python brain against follower-proc, over {frames} frames: max {diff:.3g} m")
    assert diff < 1e-9
    for k in range(frames):
        a, b = py.statuses["p1"][k], rs.statuses["p1"][k]
        assert (a.state, a.formation_started, a.has_start) == (b.state, b.formation_started, b.has_start), k
        assert abs(a.formation_error_m - b.formation_error_m) < 1e-9, k
        assert abs(a.start_heading_rad - b.start_heading_rad) < 1e-12, k
    assert py.statuses["p1"][frames - 1].state == int(BrainState.Formation)


def test_a_cascade_through_python_by_echelon_run(procs, bin_dir, swarm_name, iox_root, tmp_path):
    """leader -> p1 (the Python brain, a scenario ``brain_command`` with a path relative to the
    scenario's folder) -> f2 (follower-proc, following p1) by ``echelon run`` in lockstep, the
    test an ``--observer`` of the clock."""
    folder = tmp_path / "scenario"
    folder.mkdir()
    script = os.path.relpath(FOLLOWER, folder)
    scenario = folder / "cascade.toml"
    scenario.write_text(scenario_text(json.dumps([sys.executable, script]), with_f2=True))
    summary_file = tmp_path / "summary.json"
    run_dir = tmp_path / "run"
    tap = Tap(swarm_name, ["leader", "p1", "f2"])
    try:
        run = procs.start(
            [
                "echelon", "run", str(scenario), "--clock", "lockstep", "--swarm", swarm_name,
                "--summary", str(summary_file), "--run-dir", str(run_dir), "--quiet",
                "--no-record", "--bin-dir", str(bin_dir), "--observer", OBSERVER,
                "--barrier-timeout-ms", "20000",
            ],
            "echelon-run",
        )
        tap.follow(lambda: run.poll() is not None, "echelon run")
    finally:
        tap.close()
    assert run.returncode == 0, procs.log(run)
    summary = json.loads(summary_file.read_text())
    by_name = {v["name"]: v for v in summary["vehicles"]}
    frames = int(summary["frames"])
    trigger = summary["trigger_time_s"]
    assert trigger is not None
    # The Python brain ran under its program's name, with its own log.
    prog = Path(sys.executable).name
    log = run_dir / "logs" / f"{prog}-p1.log"
    assert log.is_file(), sorted(p.name for p in (run_dir / "logs").iterdir())
    assert "p1: python follower of leader" in log.read_text()
    first = {}
    for v in ("p1", "f2"):
        s = by_name[v]
        first[v] = first_frame(tap.statuses[v], BrainState.Formation)
        print(
            f"{v}: formation rms {s['formation_rms_m']:.4f} m (max {s['formation_max_m']:.4f}), "
            f"tracking rms {s['tracking_rms_m']:.4f} m, formation at frame {first[v]} "
            f"(trigger at {trigger} s), final state {s['final_state']}"
        )
        assert s["final_state"] == "formation"
        assert s["leader"] == ("leader" if v == "p1" else "p1")
        # The README's figures (0.013 m p1, 0.017 m f2; lockstep repeats them) with a margin.
        assert s["formation_rms_m"] < CASCADE_FORMATION_RMS_BOUND_M, s
        assert s["formation_max_m"] < PLACE_BOUND_M
        assert s["tracking_rms_m"] < 0.05
        assert s["frames_missed"] == 0
    # The trigger (35) fires at frame round(t f); p1 sees it one frame later, f2 one after p1.
    k_trigger = round(trigger * RATE_HZ)
    assert (first["p1"], first["f2"]) == (k_trigger + 1, k_trigger + 2)
    # The truths, read live by the test: each follower at its formation place for the last 10 s
    # (f2's place from p1's true motion).
    last = max(k for k in tap.truths["f2"] if k in tap.truths["p1"] and k in tap.truths["leader"])
    assert last >= frames - 2
    check = range(last - int(CHECK_S * RATE_HZ), last)
    for leader, v, d in (("leader", "p1", D_P1), ("p1", "f2", D_F2)):
        err = place_errors(tap, leader, v, d, check)
        print(f"{v}: true distance to its formation place over the last {CHECK_S} s: "
              f"rms {np.sqrt(np.mean(err**2)):.4f} m, max {err.max():.4f} m")
        assert err.max() < PLACE_BOUND_M
    # The launcher's end left the swarm clean; the tap's node was the last one.
    subprocess.run([str(bin_dir / "echelon"), "clean", "--swarm", swarm_name], check=False,
                   capture_output=True)


# Bad input: at these frames the Python publisher adds a NaN sample before the good one, and a
# stale one (a frame 4 back, numbers finite) after it.
NAN_FRAMES = (10, 11, 12, 30, 31)
STALE_FRAMES = (20, 21, 40)
STALE_BY = 4
BAD_RUN_FRAMES = 60
WAIT_S = 30.0


def refused_up_to(k: int) -> int:
    """The samples refused once frame ``k`` is drained: the NaN ones and the stale ones so far."""
    return sum(1 for j in NAN_FRAMES if j <= k) + sum(1 for j in STALE_FRAMES if j <= k)


def wait_for(sub, frame: int, what: str):
    """The first sample of ``sub`` with ``frame``, waiting at most :data:`WAIT_S`."""
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        sub.wait(0.05)
        for m in sub.drain():
            if m.frame == frame:
                return m
    pytest.fail(f"no {what} of frame {frame} in {WAIT_S} s")


def test_nan_and_stale_poses_from_python_are_refused_and_counted_by_a_rust_brain(
    procs, swarm_name, iox_root
):
    """The test is the swarm's motion capture (it holds the ``mocap`` claim, so a Rust brain
    takes its poses and clock): a Rust leader brain refuses its NaN and backwards poses, counts
    each in its status's ``frames_rejected`` at the frame it drained it, and uses the good pose
    of every frame."""
    with echelon.Swarm(swarm_name, node_name="py-mocap") as mocap:
        claim = mocap.claim("mocap")
        claim.record_node(mocap)
        poses = mocap.publisher("leader", "pose")
        clock = mocap.publisher(echelon.CLOCK_SOURCE, "frame")
        status = mocap.subscribe("leader", "status")
        brain = procs.start(
            ["leader-proc", "--swarm", swarm_name, "--vehicle", "leader", "--clock", "lockstep",
             "--path", "{ kind = \"hover\", position_m = [1.0, 0.5, -1.0] }"],
            "leader",
        )

        def pose(k: int, x: float = 1.0) -> Pose:
            return Pose(frame=k, time_s=k / RATE_HZ, position_ned_m=(x, 0.5, -1.0), tracked=1)

        def tick(k: int) -> Tick:
            return Tick(frame=k, time_s=k / RATE_HZ, dt_s=1 / RATE_HZ, lockstep=1)

        # Frame 0 until the brain answers it (it subscribes at its own pace).
        deadline = time.monotonic() + WAIT_S
        first = None
        while first is None:
            assert brain.poll() is None, procs.log(brain)
            assert time.monotonic() < deadline, "leader-proc never answered frame 0"
            poses.publish(pose(0))
            clock.publish(tick(0))
            if status.wait(0.1):
                first = next((s for s in status.drain() if s.frame == 0), None)
        assert (first.frames_received, first.frames_rejected) == (1, 0)
        statuses = {0: first}
        for k in range(1, BAD_RUN_FRAMES):
            if k in NAN_FRAMES:
                poses.publish(pose(k, x=math.nan))
            poses.publish(pose(k))
            if k in STALE_FRAMES:
                poses.publish(pose(k - STALE_BY))
            clock.publish(tick(k))
            statuses[k] = wait_for(status, k, "leader status")
        brain.terminate()
        assert brain.wait(timeout=10) == 0, procs.log(brain)
    for k, s in statuses.items():
        assert (s.frames_received, s.frames_rejected, s.frames_missed) == (
            k + 1, refused_up_to(k), 0
        ), f"frame {k}"
    last = statuses[BAD_RUN_FRAMES - 1]
    print(f"leader-proc refused {last.frames_rejected} poses "
          f"({len(NAN_FRAMES)} NaN, {len(STALE_FRAMES)} stale), used {last.frames_received}")
    assert last.frames_rejected == len(NAN_FRAMES) + len(STALE_FRAMES) == 8


def test_nan_and_stale_commands_from_a_python_brain_are_refused_and_counted_by_a_rust_plant(
    procs, swarm_name, iox_root
):
    """The test is p1's brain (it holds ``brain.p1``: the plant takes its commands) and the
    swarm's clock: the Rust plant refuses its NaN and backwards commands, applies the good
    command of every frame (its truth of frame k + 1 says command frame k, and stays finite),
    and says at its end how many it refused, and why."""
    with echelon.Swarm(swarm_name, node_name="py-mocap") as mocap, \
            echelon.Swarm(swarm_name, node_name="py-brain") as brain:
        mocap.claim("mocap").record_node(mocap)
        clock = mocap.publisher(echelon.CLOCK_SOURCE, "frame")
        brain.claim("brain.p1").record_node(brain)
        truth = brain.subscribe("p1", "truth", owner="plant.p1")
        cmd = brain.publisher("p1", "cmd")
        plant = procs.start(
            ["plant-proc", "--swarm", swarm_name, "--vehicle", "p1", "--clock", "lockstep",
             "--barrier-timeout-ms", "20000"],
            "plant-p1",
        )
        wait_for(truth, 0, "truth")

        def command(k: int, thrust: float = 0.5) -> Command:
            return Command(frame=k, time_s=k / RATE_HZ, thrust_n=thrust,
                           mode=int(CommandMode.ThrustBodyRates))

        for k in range(BAD_RUN_FRAMES):
            clock.publish(Tick(frame=k, time_s=k / RATE_HZ, dt_s=1 / RATE_HZ, lockstep=1))
            if k in NAN_FRAMES:
                cmd.publish(command(k, thrust=math.nan))
            cmd.publish(command(k))
            if k in STALE_FRAMES:
                cmd.publish(command(k - STALE_BY, thrust=4.0))
            t = wait_for(truth, k + 1, "truth")
            assert t.command_frame == k and t.is_finite(), f"frame {k}: {t.to_dict()}"
        assert truth.rejected == 0
        plant.terminate()
        assert plant.wait(timeout=10) == 0, procs.log(plant)
    log = procs.log(plant)
    said = [line for line in log.splitlines() if "refused" in line]
    print("\n".join(said))
    assert len(said) == 1, log
    assert said[0].startswith("plant p1: refused 8 commands on ")
    assert said[0].endswith(
        f": {len(NAN_FRAMES)} non-finite, {len(STALE_FRAMES)} with a frame going backwards, "
        "0 from a replaced publisher"
    ), said[0]


def test_echelon_run_refuses_a_bad_brain_command_or_observer_before_anything_flies(
    bin_dir, swarm_name, iox_root, tmp_path
):
    """Exit status 2 and one line naming the file and field, or the flag, and nothing made."""
    scenario = tmp_path / "bad.toml"
    scenario.write_text(scenario_text("[]", with_f2=False))
    good = tmp_path / "good.toml"
    good.write_text(scenario_text(None, with_f2=False))
    run_dir = tmp_path / "run"

    def run(*args):
        return subprocess.run(
            [str(bin_dir / "echelon"), "run", *args, "--swarm", swarm_name, "--run-dir",
             str(run_dir), "--no-record", "--quiet", "--bin-dir", str(bin_dir)],
            capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL,
        )

    cases = [
        ((str(scenario),), f"{scenario}: vehicles[1].brain_command: an external brain's command "
                           "needs a program"),
        ((str(good), "--clock", "lockstep", "--observer", "a b"), '--observer "a b": '),
        ((str(good), "--clock", "lockstep", "--observer", "recorder"),
         '--observer "recorder": the launcher\'s own observers'),
    ]
    for args, says in cases:
        r = run(*args)
        assert r.returncode == 2, (args, r.stderr)
        assert says in r.stderr, (args, r.stderr)
        assert not run_dir.exists(), args
