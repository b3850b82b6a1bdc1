"""echelon.swarm: the namespace as the Rust bus makes it, topics, receive-side checks, owners,
claims, and layout refusals; with the Rust binaries where the other side must be Rust's."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time

import iceoryx2 as iox
import numpy as np
import pytest

import echelon
from echelon import (
    Command,
    LayoutMismatch,
    NameHeld,
    Pose,
    Status,
    Swarm,
    Tick,
    Truth,
)
from echelon.namespace import MAX_ROOT_DIR_LEN, namespace_prefix, qos_of


def _nodes(swarm_name: str, root: str):
    cfg = iox.config.default()
    cfg.global_cfg.prefix = iox.FileName.new(namespace_prefix(swarm_name))
    cfg.global_cfg.root_path = iox.Path.new(os.path.join(root, swarm_name) + "/")
    return [type(n).__name__ for n in iox.Node.list(iox.ServiceType.Ipc, cfg)]


# -- namespace ----------------------------------------------------------------------------------


def test_a_short_name_is_readable_in_the_prefix_and_the_root_is_under_the_env(
    swarm_name, iox_root
):
    with Swarm(swarm_name) as s:
        assert s.prefix == f"e.{swarm_name}."
        assert s.root == os.path.join(iox_root, swarm_name)
        assert s.node_id > 0
        assert os.path.isdir(os.path.join(s.root, "nodes"))
        # The node's files in /dev/shm carry the swarm's prefix.
        assert any(f.startswith(s.prefix) for f in os.listdir("/dev/shm"))
    assert _nodes(swarm_name, iox_root) == []


def test_bad_names_and_roots_are_refused_naming_the_value(iox_root):
    with pytest.raises(echelon.InvalidName, match=r"'a\.b'.*'\.'"):
        Swarm("a.b")
    with pytest.raises(echelon.InvalidName, match="at most 32"):
        Swarm("x" * 33)
    with pytest.raises(echelon.RootTooLong, match=str(MAX_ROOT_DIR_LEN)):
        Swarm("lab", root_base="/tmp/" + "d" * 60)
    with Swarm("okname") as s:
        with pytest.raises(echelon.InvalidName, match="unknown topic kind 'posee'"):
            s.subscribe("v1", "posee")
        with pytest.raises(echelon.InvalidName, match="vehicle name 'v/1'"):
            s.publisher("v/1", "pose")
        with pytest.raises(echelon.InvalidName, match="claim role 'pilot.f1'"):
            s.claim("pilot.f1")


def test_qos_and_namespace_constants_are_the_rust_ones():
    # shared/bus/namespace.json is generated from shared/bus/src/qos.rs and namespace.rs (a Rust
    # test fails when they differ from it): the creator's sizing of a service is final, so a
    # Python opener with other values would fail at run time.
    import dataclasses
    import json
    from pathlib import Path

    from echelon import namespace

    path = Path(__file__).resolve().parents[2] / "shared" / "bus" / "namespace.json"
    rust = json.loads(path.read_text())
    assert namespace.EVENT_SUFFIX == rust["event_suffix"]
    assert namespace.EVENT_ID_MAX == rust["event_id_max"]
    assert namespace.READABLE_PREFIX_MAX == rust["readable_prefix_max"]
    assert namespace.MAX_ROOT_DIR_LEN == rust["max_root_dir_len"]
    assert len(rust["qos"]) == 7
    for kind, qos in rust["qos"].items():
        assert dataclasses.asdict(qos_of(kind)) == qos, kind


# -- topics and checks --------------------------------------------------------------------------


def test_publish_stamps_a_copy_and_a_subscriber_gets_copies_arrays_and_the_newest(
    swarm_name, iox_root
):
    with Swarm(swarm_name, node_name="a") as a, Swarm(swarm_name, node_name="b") as b:
        sub = b.subscribe("v1", "pose")
        pub = a.publisher("v1", "pose")
        assert not sub.wait(0.01)
        msg = Pose(frame=3, time_s=0.06, position_ned_m=(1.0, 2.0, -0.5), tracked=1)
        before = time.monotonic_ns()
        pub.publish(msg)
        assert msg.stamp_wall_ns == 0  # the caller's message is not changed
        assert sub.wait(2.0)
        got = sub.receive()
        assert isinstance(got, Pose) and got.frame == 3
        assert list(got.position_ned_m) == [1.0, 2.0, -0.5]
        assert before <= got.stamp_wall_ns <= time.monotonic_ns()
        assert sub.receive() is None
        for f in (4, 5, 6):
            pub.publish(Pose(frame=f, time_s=f * 0.02))
        arr = sub.drain_array()
        assert arr.dtype == echelon.DTYPES["pose"] and list(arr["frame"]) == [4, 5, 6]
        np.testing.assert_allclose(arr["time_s"], [0.08, 0.10, 0.12])
        arr["frame"][0] = 9  # writable
        for f in (7, 8):
            pub.publish(Pose(frame=f))
        assert sub.latest().frame == 8
        assert sub.counters.received == 6 and sub.counters.accepted == 6
        with pytest.raises(TypeError, match="echelon::Pose.v1"):
            pub.publish(Truth(frame=9))


def test_non_finite_and_backwards_frames_are_dropped_and_counted_restarts_accepted(
    swarm_name, iox_root
):
    with Swarm(swarm_name, node_name="a") as a, Swarm(swarm_name, node_name="b") as b:
        sub = b.subscribe("v1", "status")
        pub = a.publisher("v1", "status")
        for f in (10, 10, 8, 11):
            pub.publish(Status(frame=f))
        bad = Status(frame=12)
        bad.start_position_ned_m[2] = float("inf")
        pub.publish(bad)
        bad = Status(frame=12, heading_rad=float("nan"))
        pub.publish(bad)
        pub.publish(Status(frame=2))  # at most half the last: the frame source restarted
        pub.publish(Status(frame=3))
        assert [m.frame for m in sub.drain()] == [10, 10, 11, 2, 3]
        c = sub.counters
        assert (c.rejected_nonfinite, c.rejected_backwards, c.restarts) == (2, 1, 1)
        assert sub.rejected == 3 and c.received == 8
        # A new publisher (a restarted process) may start lower; the old one is superseded.
        with Swarm(swarm_name, node_name="c") as c2:
            pub2 = c2.publisher("v1", "status")
            pub2.publish(Status(frame=1))
            assert [m.frame for m in sub.drain()] == [1]
            assert sub.counters.restarts == 2
            pub.publish(Status(frame=50))
            pub2.publish(Status(frame=2))
            assert [m.frame for m in sub.drain()] == [2]
            assert sub.counters.rejected_superseded == 1


def test_wait_any_says_which_subscribers_were_notified(swarm_name, iox_root):
    with Swarm(swarm_name, node_name="a") as a, Swarm(swarm_name, node_name="b") as b:
        s1, s2 = b.subscribe("v1", "cmd"), b.subscribe("v2", "cmd")
        p2 = a.publisher("v2", "cmd")
        assert b.wait_any([s1, s2], 0.01) == []
        p2.publish(Command(frame=1))
        assert b.wait_any([s1, s2], 2.0) == [s2]
        assert b.wait_any([s1, s2], 0.01) == []  # the notification was consumed
        assert s2.receive().frame == 1


def test_a_subscriber_with_an_owner_takes_only_the_claim_holders_samples(swarm_name, iox_root):
    with Swarm(swarm_name, node_name="brain") as brain, Swarm(
        swarm_name, node_name="rogue"
    ) as rogue, Swarm(swarm_name, node_name="plant") as plant:
        claim = brain.claim("brain.f1")
        claim.record_node(brain)
        cmds = plant.subscribe("f1", "cmd", owner="brain.f1")
        mine, theirs = brain.publisher("f1", "cmd"), rogue.publisher("f1", "cmd")
        mine.publish(Command(frame=1))
        theirs.publish(Command(frame=2))
        theirs.publish(Command(frame=3))
        mine.publish(Command(frame=4))
        assert [c.frame for c in cmds.drain()] == [1, 4]
        assert cmds.foreign == 2 and cmds.rejected == 2
        (f,) = cmds.foreign_publishers
        assert f.pid == os.getpid() and f.ignored == 2 and f.owner_pid == os.getpid()
        # With the claim released nobody is the owner: everything is foreign.
        claim.release()
        with Swarm(swarm_name, node_name="late") as late:
            late.publisher("f1", "cmd").publish(Command(frame=5))
            assert cmds.drain() == [] and cmds.foreign == 3


def test_a_claim_is_refused_while_held_and_free_after_release_or_close(swarm_name, iox_root):
    with Swarm(swarm_name) as s:
        c = s.claim("plant.f1")
        with pytest.raises(NameHeld) as e:
            s.claim("plant.f1")
        assert e.value.pid == os.getpid()
        assert "vehicle f1's plant is already running as pid" in str(e.value)
        assert [r for r, _h in s.held_claims()] == ["plant.f1"]
        c.release()
        assert not os.path.exists(c.path)
        s.claim("plant.f1")
        path = os.path.join(s.root, "claims", "plant.f1")
        assert os.path.exists(path)
    assert not os.path.exists(path)


# -- layout refusals ----------------------------------------------------------------------------


def _foreign_service(swarm: Swarm, service: str, cls):
    """A topic made by another program, with its own payload type, through iceoryx2 directly."""
    return swarm._node.service_builder(iox.ServiceName.new(service)).publish_subscribe(
        cls
    ).open_or_create()


def test_a_topic_of_another_payload_type_is_refused_naming_both_types(swarm_name, iox_root):
    import ctypes

    class OldPose(ctypes.Structure):
        # A pose of another version: same name stem, one field less.
        _fields_ = [(n, t) for n, t in Pose._fields_ if n != "acceleration_ned_mps2"]

        @staticmethod
        def type_name():
            return "echelon::Pose.v1"

    class PoseV2(ctypes.Structure):
        _fields_ = Pose._fields_

        @staticmethod
        def type_name():
            return "echelon::Pose.v2"

    with Swarm(swarm_name, node_name="other") as other, Swarm(swarm_name) as s:
        keep = [
            _foreign_service(other, f"{swarm_name}/v1/pose", Truth),
            _foreign_service(other, f"{swarm_name}/v2/pose", OldPose),
            _foreign_service(other, f"{swarm_name}/v3/pose", PoseV2),
        ]
        with pytest.raises(LayoutMismatch) as e:
            s.subscribe("v1", "pose")
        text = str(e.value)
        assert "echelon::Truth.v1 (176 bytes" in text and "echelon::Pose.v1 (160 bytes" in text
        assert f"{swarm_name}/v1/pose" in text
        assert e.value.theirs == ("echelon::Truth.v1", 176, 8)
        with pytest.raises(LayoutMismatch, match=r"echelon::Pose\.v1 \(136 bytes"):
            s.publisher("v2", "pose")
        with pytest.raises(LayoutMismatch, match=r"echelon::Pose\.v2 \(160 bytes"):
            s.subscribe("v3", "pose")
        assert isinstance(e.value, echelon.EchelonError)
        del keep


# -- signals ------------------------------------------------------------------------------------

_BLOCKED = """
import sys, echelon
s = echelon.Swarm(sys.argv[1])
sub = s.subscribe("v1", "pose")
print("ready", flush=True)
while True:
    sub.wait(30.0)
"""


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_ends_a_blocked_wait_and_leaves_no_node(sig, swarm_name, iox_root, procs):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    p = procs.start(
        [sys.executable, "-c", _BLOCKED, swarm_name], "blocked", stdout=subprocess.PIPE, env=env
    )
    assert p.stdout.readline().strip() == b"ready", procs.log(p)
    assert _nodes(swarm_name, iox_root) == ["Alive"]
    p.send_signal(sig)
    rc = p.wait(timeout=10)
    # SIGTERM: Terminated, a quiet exit 0; SIGINT: KeyboardInterrupt, Python's own ending.
    assert rc == (0 if sig == signal.SIGTERM else -signal.SIGINT), procs.log(p)
    assert _nodes(swarm_name, iox_root) == []


# -- with the Rust processes ------------------------------------------------------------------

# 32 characters, unique to this process (the /dev/shm prefix is all that separates swarms there).
LONG = f"long-name-{os.getpid()}-".ljust(32, "z")


def _clean_output(bin_dir, swarm: str) -> str:
    out = subprocess.run(
        [str(bin_dir / "echelon"), "clean", "--swarm", swarm],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    return out.stderr


def test_a_long_name_is_hashed_into_the_prefix_the_rust_processes_use(bin_dir, iox_root, procs):
    assert len(LONG) == 32
    # What the Rust code says the prefix is ("... no /dev/shm/<prefix>*)").
    said = re.search(r"/dev/shm/(\S+)\*", _clean_output(bin_dir, LONG))
    assert said, "echelon clean named no prefix"
    with Swarm(LONG) as s:
        assert s.prefix == said.group(1)
        assert not s.prefix.startswith("e.") and len(s.prefix) <= 15
        # And a Rust plant in that swarm is seen: its first truth, at its initial position.
        truth = s.subscribe("leader", "truth", owner="plant.leader")
        # A command topic with a publisher: the plant does not wait 10 s for a brain to come.
        s.publisher("leader", "cmd")
        plant = procs.start(
            ["plant-proc", "--swarm", LONG, "--scenario", "section-4", "--clock", "lockstep"]
            + ["--vehicle", "leader"],
            "plant",
        )
        deadline = time.monotonic() + 60
        first = None
        while first is None and time.monotonic() < deadline and plant.poll() is None:
            truth.wait(0.5)
            first = truth.receive()
        assert first is not None, procs.log(plant)
        assert first.frame == 0 and list(first.position_ned_m) == [-1.0, 0.48, 0.0]
        assert first.has(Truth.ON_GROUND)
        assert any(f.startswith(s.prefix) for f in os.listdir("/dev/shm"))


def _wait_for_claim(swarm: Swarm, role: str, proc, procs):
    """Waits until ``proc`` holds ``role`` and its claim names its node (it records the node
    once it has opened the bus, a moment after it claimed)."""
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        held = dict(swarm.held_claims())
        if role in held and held[role].pid == proc.pid and held[role].node is not None:
            return held[role]
        assert proc.poll() is None, procs.log(proc)
        time.sleep(0.05)
    pytest.fail(f"{role} not claimed by pid {proc.pid}: {procs.log(proc)}")


def test_a_rust_brain_refuses_a_python_claimant_and_a_python_one_a_rust_brain(
    swarm_name, procs
):
    common = ["--swarm", swarm_name, "--scenario", "section-4", "--clock", "lockstep"]
    with Swarm(swarm_name) as s:
        # A Rust brain holds brain.leader (it waits for a clock that never comes).
        brain = procs.start(["leader-proc", *common, "--vehicle", "leader"], "leader")
        _wait_for_claim(s, "brain.leader", brain, procs)
        with pytest.raises(NameHeld) as e:
            s.claim("brain.leader")
        assert e.value.pid == brain.pid
        assert f"vehicle leader's brain is already running as pid {brain.pid}" in str(e.value)
        # A Python brain holds brain.f1: the Rust one is refused (exit 3) naming our pid.
        mine = s.claim("brain.f1")
        mine.record_node(s)
        rust = procs.start(
            ["follower-proc", *common, "--vehicle", "f1", "--leader", "leader"]
            + ["--offset", "0.35,0.35,-0.3"],
            "f1",
        )
        assert rust.wait(timeout=60) == 3, procs.log(rust)
        assert (
            f"vehicle f1's brain is already running as pid {os.getpid()}" in procs.log(rust)
        ), procs.log(rust)
        # Released, the Rust brain takes it.
        mine.release()
        again = procs.start(
            ["follower-proc", *common, "--vehicle", "f1", "--leader", "leader"]
            + ["--offset", "0.35,0.35,-0.3"],
            "f1-again",
        )
        _wait_for_claim(s, "brain.f1", again, procs)
        # A brain killed with SIGKILL frees its name: the Python claimant takes it at once.
        brain.kill()
        brain.wait()
        taken = s.claim("brain.leader")
        held = dict(s.held_claims())
        assert taken.held and held["brain.leader"].pid == os.getpid()
        assert held["brain.f1"].pid == again.pid


def test_rust_nan_poses_are_dropped_and_counted_and_a_foreign_publisher_ignored(
    swarm_name, procs
):
    # A lockstep leader alone, paced by this test as its observer (a frame every ~5 ms), and
    # `echelon inject ... leader nan`: its rogue publisher (not the mocap's node) sends one pose
    # full of NaN a frame for 0.5 s (25 frames) on the leader's pose topic.
    common = ["--swarm", swarm_name, "--scenario", "section-4", "--clock", "lockstep"]
    with Swarm(swarm_name) as s:
        plain = s.subscribe("leader", "pose")
        gated = s.subscribe("leader", "pose", owner="mocap")
        clock = s.subscribe("mocap", "frame", owner="mocap")
        ack = s.publisher("obs", "frame")
        procs.start(
            ["mocap-emulator", *common, "--expect", "1", "--observers", "obs"]
            + ["--observer-lag", "1", "--observer-timeout-ms", "60000"],
            "mocap",
        )
        plant = procs.start(["plant-proc", *common, "--vehicle", "leader"], "plant-leader")
        procs.start(["leader-proc", *common, "--vehicle", "leader"], "leader")
        # inject refuses a vehicle whose brain and plant are not running yet.
        _wait_for_claim(s, "plant.leader", plant, procs)
        inject = procs.start(
            ["echelon", "inject", "--swarm", swarm_name, "leader", "nan", "--for-s", "0.5"],
            "inject",
        )
        got_plain, got_gated = [], []
        deadline = time.monotonic() + 120
        while inject.poll() is None and time.monotonic() < deadline:
            clock.wait(0.05)
            ticks = clock.drain()
            got_plain += plain.drain()
            got_gated += gated.drain()
            if ticks:
                time.sleep(0.005)
                ack.publish(Tick(frame=ticks[-1].frame, time_s=ticks[-1].time_s))
        assert inject.returncode == 0, procs.log(inject)
        got_plain += plain.drain()
        got_gated += gated.drain()
        assert plain.counters.rejected_nonfinite > 0, (plain.counters, procs.log(inject))
        assert all(p.is_finite() for p in got_plain) and got_plain
        # With the owner, the rogue's poses are foreign: refused before they are looked at.
        assert gated.foreign > 0 and gated.counters.rejected_nonfinite == 0, gated.counters
        (rogue,) = gated.foreign_publishers
        assert rogue.ignored == plain.counters.rejected_nonfinite
        assert rogue.owner_pid is not None and rogue.pid != rogue.owner_pid
        assert all(p.is_finite() for p in got_gated) and got_gated


def test_a_half_made_segment_of_a_killed_process_is_swept_before_the_node_is_made(
    swarm_name, iox_root
):
    # Size zero and old: a creator killed between shm_open and ftruncate (iceoryx2's clean-up of
    # dead nodes waits forever on it). Size zero and new: a creator at work, left alone.
    prefix = namespace_prefix(swarm_name)
    old = os.path.join("/dev/shm", prefix + ".half_made_old.connection")
    new = os.path.join("/dev/shm", prefix + ".half_made_new.connection")
    try:
        for path in (old, new):
            open(path, "wb").close()
        long_ago = time.time() - 60
        os.utime(old, (long_ago, long_ago))
        with Swarm(swarm_name):
            assert not os.path.exists(old)
            assert os.path.exists(new)
    finally:
        for path in (old, new):
            if os.path.exists(path):
                os.remove(path)
