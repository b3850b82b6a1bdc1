#!/usr/bin/env python3
"""A live tap on an Echelon swarm over Zenoh, from any machine that reaches one of its bridges:
prints every pose the swarm's motion capture publishes.

    pip install eclipse-zenoh==1.10.2 numpy
    python3 examples/zenoh_tap.py --swarm lab --connect tcp/10.0.0.1:7447
    python3 examples/zenoh_tap.py --swarm lab --connect tcp/10.0.0.1:7447 --count 100

It subscribes to ``echelon/<swarm>/*/pose``, the keys ``echelon-bridge`` puts every pose of the
swarm on (``echelon/<swarm>/<vehicle>/<kind>`` for every topic; ``*/status``, ``mocap/frame``
likewise). A sample is the payload's fixed-size bytes as they are in shared memory, with the
type name as the encoding's schema (``zenoh/bytes;echelon::Pose.v1``); the tap checks the
schema and the size before it reads the bytes with the ``echelon`` package's ``ctypes`` layout
(``python/echelon/messages.py``, checked against ``shared/messages/layout.json`` by the
package's tests), and counts what it refuses.

One line per pose: ``<vehicle> frame <n> t <s> position <x> <y> <z>`` (NED, m), ``untracked``
when the motion capture did not see the body. Ends after ``--count`` poses, on SIGINT or SIGTERM,
and quietly when standard output's reader goes away (``| head``).
"""

from __future__ import annotations

import argparse
import ctypes
import signal
import sys
import threading
from pathlib import Path

import zenoh

try:
    from echelon.messages import Pose
except ImportError:  # run from a checkout without the package installed
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "python"))
    from echelon.messages import Pose

SCHEMA = "zenoh/bytes;" + Pose.type_name()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--swarm", required=True, help="the swarm's name")
    ap.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="a bridge's (or router's) Zenoh endpoint, e.g. tcp/10.0.0.1:7447 (repeatable)",
    )
    ap.add_argument("--count", type=int, default=0, help="stop after this many poses (0: never)")
    args = ap.parse_args()

    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"' if args.connect else '"peer"')
    conf.insert_json5("connect/endpoints", str(args.connect).replace("'", '"'))
    conf.insert_json5("scouting/multicast/enabled", "false")

    done = threading.Event()
    lock = threading.Lock()
    seen = {"poses": 0, "refused": 0}

    def on_sample(sample: zenoh.Sample) -> None:
        vehicle = str(sample.key_expr).split("/")[2]
        data = sample.payload.to_bytes()
        if str(sample.encoding) != SCHEMA or len(data) != ctypes.sizeof(Pose):
            with lock:
                seen["refused"] += 1
            return
        p = Pose.from_buffer_copy(data)
        where = (
            "position {:.3f} {:.3f} {:.3f}".format(*p.position_ned_m)
            if p.tracked
            else "untracked"
        )
        with lock:
            if done.is_set():
                return
            try:
                print(f"{vehicle} frame {p.frame} t {p.time_s:.2f} {where}", flush=True)
            except BrokenPipeError:
                done.set()
                return
            seen["poses"] += 1
            if args.count and seen["poses"] >= args.count:
                done.set()

    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: done.set())
    with zenoh.open(conf) as session:
        sub = session.declare_subscriber(f"echelon/{args.swarm}/*/pose", on_sample)
        while not done.wait(0.1):
            pass
        sub.undeclare()
    with lock:
        print(f"zenoh_tap: {seen['poses']} poses, {seen['refused']} refused", file=sys.stderr)
    try:
        sys.stdout.close()
    except BrokenPipeError:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
