#!/usr/bin/env python3
"""A live tap on a running Echelon swarm: prints (or plots) every vehicle's pose, frame by frame,
at the motion capture's rate.

    python3 examples/python_tap.py --swarm lab                 # every vehicle, until Ctrl-C
    python3 examples/python_tap.py --swarm lab --vehicles leader,f1 --frames 500
    python3 examples/python_tap.py --swarm lab --plot          # needs matplotlib

It reads the clock ``<swarm>/mocap/frame`` and each vehicle's ``<swarm>/<vehicle>/pose`` (only
the mocap emulator's: the owner claim ``mocap``), finding the vehicles from the swarm's pose
topics and its plants' claims unless ``--vehicles`` names them. It is not part of a lockstep
swarm's barrier, so it never slows the swarm: a tap that falls behind loses the oldest frames of
its 64-sample queues. With ``--observer NAME`` it acknowledges each frame on
``<swarm>/NAME/frame`` as the recorder does (holding the claim ``recorder.NAME``), so a lockstep
mocap started with ``--observers NAME`` waits for it and it sees every frame.

One line per frame: the frame number, its time (s), then per vehicle its NED position (m), or
``-`` when the frame brought no pose of it (untracked, or the vehicle is not flying). Ends
quietly on SIGINT, SIGTERM and when standard output's reader goes away (``| head``).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Dict, Iterator, List, NamedTuple, Optional, Sequence

try:
    import echelon
except ImportError:  # run from a checkout without the package installed
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "python"))
    import echelon

from echelon import Pose, Swarm, Tick

#: How often the tap looks for vehicles that appeared (without --vehicles): every this many
#: seconds of wall time or frames (0.5 s at 50 Hz; a lockstep swarm may fly much faster).
DISCOVER_EVERY_S = 0.5
DISCOVER_EVERY_FRAMES = 25
#: Frames of poses kept per vehicle while waiting for their clock tick.
KEEP_FRAMES = 64


class Frame(NamedTuple):
    """One motion-capture frame as the tap saw it."""

    #: The clock's tick (frame number, time, dt, lockstep).
    tick: Tick
    #: Each vehicle's pose of this frame (``None``: none arrived).
    poses: Dict[str, Optional[Pose]]


class Tap:
    """Follows a swarm's clock and the poses of its vehicles on ``swarm`` (an open
    :class:`echelon.Swarm`); :meth:`frames` yields each frame. With ``observer``, it takes the
    claim ``recorder.<observer>`` and acknowledges every frame it yields."""

    def __init__(
        self,
        swarm: Swarm,
        vehicles: Optional[Sequence[str]] = None,
        observer: Optional[str] = None,
    ) -> None:
        self.swarm = swarm
        self.fixed = list(vehicles) if vehicles else None
        self.poses: Dict[str, echelon.Subscriber] = {}
        self.pending: Dict[str, Dict[int, Pose]] = {}
        self.ack = None
        if observer is not None:
            # One acknowledger per observer name, as one recorder: refused while one runs.
            claim = swarm.claim(f"recorder.{observer}")
            claim.record_node(swarm)
        # Poses first: a lockstep mocap publishes a frame's poses before its tick.
        for v in self.fixed or []:
            self._follow(v)
        self.clock = swarm.subscribe(echelon.CLOCK_SOURCE, "frame", owner="mocap")
        if observer is not None:
            # Opened once the subscriptions exist (as the recorder does): a flow-controlled clock
            # may wait for this topic before its first frame.
            self.ack = swarm.publisher(observer, "frame")
        self.last_discover = float("-inf")
        self.frames_since_discover = 0
        self.acked: Optional[int] = None

    @property
    def vehicles(self) -> List[str]:
        """The vehicles followed, sorted."""
        return sorted(self.poses)

    def _follow(self, vehicle: str) -> None:
        if vehicle not in self.poses:
            self.poses[vehicle] = self.swarm.subscribe(vehicle, "pose", owner="mocap")
            self.pending[vehicle] = {}

    def discover(self) -> None:
        """Follows the vehicles that have a pose topic or a plant's claim (unless fixed)."""
        if self.fixed is not None:
            return
        found = set(self.swarm.discover_vehicles("pose"))
        for role, _holder in self.swarm.held_claims():
            if role.startswith("plant."):
                found.add(role.split(".", 1)[1])
        for v in sorted(found):
            self._follow(v)

    def _take_poses(self) -> None:
        for v, sub in self.poses.items():
            pending = self.pending[v]
            for p in sub.drain():
                pending[p.frame] = p
            if len(pending) > KEEP_FRAMES:
                for f in sorted(pending)[: len(pending) - KEEP_FRAMES]:
                    del pending[f]

    def frames(self, timeout_s: Optional[float] = None) -> Iterator[Frame]:
        """Each frame in order, as its tick arrives; ends when no tick came for ``timeout_s``
        (never when ``None``)."""
        last = time.monotonic()
        while True:
            now = time.monotonic()
            if (
                not self.poses  # none yet: look on every pass, so as to miss few frames
                or now - self.last_discover >= DISCOVER_EVERY_S
                or self.frames_since_discover >= DISCOVER_EVERY_FRAMES
            ):
                self.discover()
                self.last_discover = now
                self.frames_since_discover = 0
            self.clock.wait(0.1)
            ticks = self.clock.drain()
            if not ticks:
                if timeout_s is not None and time.monotonic() - last > timeout_s:
                    return
                continue
            last = time.monotonic()
            self.frames_since_discover += len(ticks)
            # Everything published before these ticks is queued now.
            self._take_poses()
            for tick in ticks:
                poses = {v: self.pending[v].pop(tick.frame, None) for v in self.vehicles}
                for pending in self.pending.values():
                    for f in [f for f in pending if f < tick.frame]:
                        del pending[f]
                if self.ack is not None and self.acked != tick.frame:
                    self.ack.publish(
                        Tick(
                            frame=tick.frame,
                            time_s=tick.time_s,
                            dt_s=tick.dt_s,
                            lockstep=tick.lockstep,
                        )
                    )
                    self.acked = tick.frame
                yield Frame(tick, poses)


def format_frame(frame: Frame) -> str:
    """One line: frame, time, then per vehicle ``name x y z`` (m, NED) or ``name -``."""
    parts = [f"{frame.tick.frame:7d} {frame.tick.time_s:9.3f}"]
    for v, p in frame.poses.items():
        if p is None or not p.tracked:
            parts.append(f"{v} -")
        else:
            x, y, z = p.position_ned_m
            parts.append(f"{v} {x:+.4f} {y:+.4f} {z:+.4f}")
    return "  ".join(parts)


class Plot:
    """A live top view (east right, north up) of every vehicle's track."""

    def __init__(self) -> None:
        import matplotlib.pyplot as plt  # only with --plot

        self.plt = plt
        plt.ion()
        self.fig, self.ax = plt.subplots()
        self.ax.set_xlabel("east, m")
        self.ax.set_ylabel("north, m")
        self.ax.set_aspect("equal")
        self.tracks: Dict[str, tuple] = {}
        self.last = 0.0

    def add(self, frame: Frame) -> None:
        for v, p in frame.poses.items():
            if p is None or not p.tracked:
                continue
            if v not in self.tracks:
                (line,) = self.ax.plot([], [], label=v)
                self.tracks[v] = (line, [], [])
                self.ax.legend(loc="upper right")
            line, east, north = self.tracks[v]
            east.append(p.position_ned_m[1])
            north.append(p.position_ned_m[0])
            del east[:-2000], north[:-2000]
        now = time.monotonic()
        if now - self.last >= 0.2:
            for line, east, north in self.tracks.values():
                line.set_data(east, north)
            self.ax.relim()
            self.ax.autoscale_view()
            self.ax.set_title(f"frame {frame.tick.frame}, t = {frame.tick.time_s:.2f} s")
            self.plt.pause(0.001)
            self.last = now


def parse_args(argv: Optional[Sequence[str]] = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        description="Print (or plot) every vehicle's pose of a running Echelon swarm, per frame."
    )
    ap.add_argument("--swarm", required=True, help="the swarm's name (its --swarm)")
    ap.add_argument("--vehicles", help="comma-separated vehicles (default: discover them)")
    ap.add_argument("--plot", action="store_true", help="draw a live top view (matplotlib)")
    ap.add_argument("--frames", type=int, help="stop after this many frames")
    ap.add_argument(
        "--observer",
        metavar="NAME",
        help="acknowledge every frame on <swarm>/NAME/frame (a lockstep mocap started with "
        "--observers NAME waits for it)",
    )
    args = ap.parse_args(argv)
    try:
        echelon.validate_name(args.swarm, "--swarm")
        if args.vehicles is not None:
            args.vehicles = [
                echelon.validate_name(v, "--vehicles name") for v in args.vehicles.split(",")
            ]
        if args.observer is not None:
            echelon.validate_name(args.observer, "--observer")
    except echelon.InvalidName as e:
        ap.error(str(e))
    if args.frames is not None and args.frames < 1:
        ap.error(f"--frames {args.frames}: expected at least 1")
    return args


def _quiet_stdout() -> None:
    # The reader went away: nothing more is written, and none at exit either.
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except OSError:
        pass


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = parse_args(argv)
    plot = None
    if args.plot:
        try:
            plot = Plot()
        except ImportError:
            print(
                "python_tap.py: --plot needs matplotlib (pip install matplotlib)", file=sys.stderr
            )
            return 2
    os.umask(0o077)  # the swarm's files are private to their user, as the Rust processes make them
    swarm = None
    try:
        swarm = Swarm(args.swarm, node_name=f"tap-{os.getpid()}")
        tap = Tap(swarm, args.vehicles, args.observer)
        shown = 0
        for frame in tap.frames():
            print(format_frame(frame), flush=True)
            if plot is not None:
                plot.add(frame)
            shown += 1
            if args.frames is not None and shown >= args.frames:
                break
    except (KeyboardInterrupt, echelon.Terminated):
        pass
    except BrokenPipeError:
        _quiet_stdout()
    except echelon.NameHeld as e:
        print(f"python_tap.py: {e}", file=sys.stderr)
        return 3
    except echelon.EchelonError as e:
        print(f"python_tap.py: {e}", file=sys.stderr)
        return 1
    finally:
        if swarm is not None:
            swarm.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
