#!/usr/bin/env python3
"""What Python costs in an Echelon swarm (issue 13): the ``echelon`` package's receive and
publish cost per message against Rust processes over the bus, and how many vehicles one Python
tap can follow at 50 Hz. Not a test: it prints what it measured (and writes it as JSON).

    cargo build --release -p echelon-bench -p echelon-cli -p plant-proc -p leader-proc \\
        -p follower-proc -p mocap-emulator -p echelon-recorder
    python3 python/bench/bench_python.py all            # floor, hop, rx, tx, tap
    python3 python/bench/bench_python.py hop --messages 20000
    python3 python/bench/bench_python.py tap --sizes 16,32,64,96 --seconds 25

Parts:

- ``floor``: ``echelon-bench hop --transports bus,futex`` (the Rust bus hop and the futex floor of
  the same session, one way = half a round trip).
- ``hop``: a Pose ping-pong between this Python process and the Rust peer of ``echelon-bench hop``
  (``echelon-bench hop-peer --transport bus``: Rust ``Waiter`` + ``latest`` + ``publish``), both
  pinned as ``echelon-bench hop`` pins them (same vCPU: both on 1; different: Python on 0, the
  peer on 1). Per round: ``Publisher.publish`` (loan, copy, stamp, send, notify), the wake
  (``Subscriber.wait``), ``Subscriber.receive``; each timed with ``time.perf_counter_ns``.
- ``rx``: ``Subscriber.receive`` per call, and ``drain`` / ``drain_array`` per message, of the
  Poses the Rust mocap emulator publishes and the References (224 bytes) the Rust brains publish,
  in a lockstep section-4 flight (``echelon run``), the Python process an ordinary subscriber.
- ``tx``: ``Publisher.publish`` per call of Poses and References on a vehicle ``py``, received
  by a Rust subscriber, ``echelon-recorder``; its recording is loaded afterwards to count what
  it got (every message must be there).
- ``tap``: a real-time swarm of N vehicles (``echelon run`` of a generated scenario: formations
  of a leader and two followers, as ``echelon-bench scale`` generates them), and one Python tap
  that wakes on every clock tick and drains every vehicle's pose topic (``Subscriber.drain``).
  Over a window of ``--seconds`` after every vehicle's first pose: poses the tap missed (in the
  Rust recorder's recording of the same run but not seen by the tap), poses nobody got (the mocap
  did not publish: a stale plant), and the tap's time per frame. N grows until the tap misses a
  pose; the largest N with zero missed is the answer. Also the brains' own missed and late
  frames over the window (their statuses at its two ends).
- ``tap-control``: per N, the same swarm without the tap's pose subscriptions, then with them:
  the brains' missed and late frames side by side (does the tap slow the swarm?).
- ``tap-mocap``: the tap alone against the Rust mocap emulator publishing N poses a frame (the
  truths of N standing airframes fed at 50 Hz by one Python process, ``feed``), so that N can go
  past what a whole swarm of plants and brains holds on the machine: gaps in each vehicle's
  frames, the tap's largest backlog (ticks in one wake; the queues hold 64 frames).

``all`` runs floor, hop, rx, tx, tap and tap-mocap. Before each part it waits (at most 2 min)
for the 1-minute load to fall under ``--quiet-load`` (1.5) and prints the load it ran at.
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import platform
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Dict, List, Optional, Sequence

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "python"))

import numpy as np  # noqa: E402

import echelon  # noqa: E402
from echelon.namespace import purge_root_base  # noqa: E402

PERIOD_S = 0.02


# --- helpers -----------------------------------------------------------------------------------


def pct(values: Sequence[float], q: float) -> float:
    """The q-th percentile (nearest rank) of values."""
    if not len(values):
        return float("nan")
    v = sorted(values)
    k = min(len(v) - 1, max(0, math.ceil(q / 100.0 * len(v)) - 1))
    return float(v[k])


def summary_us(ns: Sequence[float]) -> Dict[str, float]:
    """p50 / p99 / p99.9 / mean of nanosecond samples, in µs."""
    return {
        "n": len(ns),
        "p50_us": pct(ns, 50) / 1e3,
        "p99_us": pct(ns, 99) / 1e3,
        "p99_9_us": pct(ns, 99.9) / 1e3,
        "mean_us": (statistics.fmean(ns) / 1e3) if len(ns) else float("nan"),
    }


def fmt(s: Dict[str, float]) -> str:
    return f"p50 {s['p50_us']:7.2f}  p99 {s['p99_us']:7.2f}  p99.9 {s['p99_9_us']:8.2f}  mean {s['mean_us']:7.2f} µs  (n={s['n']})"


def machine() -> Dict[str, object]:
    model = ""
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "date_utc": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M"),
        "nproc": os.cpu_count(),
        "cpu": model,
        "kernel": platform.release(),
        "python": platform.python_version(),
        "load": os.getloadavg(),
    }


def load_now() -> str:
    a, b, c = os.getloadavg()
    return f"load {a:.2f} {b:.2f} {c:.2f}"


def wait_quiet(limit: float, max_wait_s: float) -> float:
    """Waits (at most max_wait_s) for the 1-minute load to fall under limit; returns it."""
    deadline = time.monotonic() + max_wait_s
    while os.getloadavg()[0] >= limit and time.monotonic() < deadline:
        time.sleep(5)
    return os.getloadavg()[0]


class Root:
    """A fresh ECHELON_IOX_ROOT, removed (with its swarms' /dev/shm files) on exit."""

    def __enter__(self) -> str:
        self.path = tempfile.mkdtemp(prefix="eb", dir="/tmp")
        self.old = os.environ.get("ECHELON_IOX_ROOT")
        os.environ["ECHELON_IOX_ROOT"] = self.path
        return self.path

    def __exit__(self, *exc) -> None:
        purge_root_base(self.path)
        if self.old is None:
            os.environ.pop("ECHELON_IOX_ROOT", None)
        else:
            os.environ["ECHELON_IOX_ROOT"] = self.old


class Proc:
    """A child process, stopped (SIGINT/SIGTERM, then SIGKILL) and reaped by pid on exit."""

    def __init__(self, args: List[str], log: Path, stop_signal=signal.SIGINT):
        self.log = log
        self.stop_signal = stop_signal
        self.f = open(log, "wb")
        self.p = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=self.f, stderr=self.f)

    def __enter__(self) -> "Proc":
        return self

    def stop(self, timeout_s: float = 20.0) -> Optional[int]:
        if self.p.poll() is None:
            self.p.send_signal(self.stop_signal)
            try:
                self.p.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait()
        self.f.close()
        return self.p.returncode

    def __exit__(self, *exc) -> None:
        self.stop()


def pin(cpu: Optional[int]) -> None:
    os.sched_setaffinity(0, set(range(os.cpu_count() or 1)) if cpu is None else {cpu})


# --- floor -------------------------------------------------------------------------------------


def floor(bins: Path, messages: int, out: Dict) -> None:
    print(f"\n== floor: echelon-bench hop --messages {messages} --transports bus,futex ({load_now()})")
    with Root():
        r = subprocess.run(
            [str(bins / "echelon-bench"), "hop", "--messages", str(messages), "--transports", "bus,futex"],
            capture_output=True, text=True, timeout=900,
        )
    print(r.stdout.rstrip())
    if r.returncode != 0:
        print(r.stderr.rstrip())
    out["floor"] = {"command": f"echelon-bench hop --messages {messages} --transports bus,futex", "stdout": r.stdout}


# --- hop ---------------------------------------------------------------------------------------


def hop(bins: Path, messages: int, out: Dict, work: Path) -> None:
    print(f"\n== hop: Python <-> Rust hop-peer, Pose (160 B), {messages} timed round trips ({load_now()})")
    results = {}
    for label, me, peer in (("same vCPU (1 and 1)", 1, 1), ("different vCPUs (0 and 1)", 0, 1)):
        warm = max(100, messages // 10)
        total = warm + messages
        with Root():
            swarm = f"ph{os.getpid()}{me}"
            with Proc(
                [str(bins / "echelon-bench"), "hop-peer", "--transport", "bus", "--cpu", str(peer),
                 "--total", str(total), "--swarm", swarm],
                work / f"hop-peer-{me}.log", stop_signal=signal.SIGTERM,
            ) as proc:
                pin(me)
                try:
                    r = _ping(swarm, total, warm)
                finally:
                    pin(None)
                proc.stop(10)
        results[label] = r
        print(f"  {label}:")
        for k in ("round_trip_half", "publish", "wait", "receive"):
            print(f"    {k:16s} {fmt(r[k])}")
    out["hop"] = results


def _ping(swarm: str, total: int, warm: int) -> Dict:
    with echelon.Swarm(swarm, node_name="pyping") as sw:
        tx = sw.publisher("ping", "pose")
        rx = sw.subscribe("pong", "pose")
        msg = echelon.Pose()
        start = time.monotonic()
        while True:  # handshake: frame 0 until the peer echoes it
            tx.publish(msg)
            if rx.wait(0.01) and rx.latest() is not None:
                break
            if time.monotonic() - start > 20:
                raise RuntimeError("hop: the Rust peer never answered")
        time.sleep(0.05)
        rx.wait(0.001)
        rx.latest()
        pc = time.perf_counter_ns
        rtt, t_pub, t_wait, t_rx = [], [], [], []
        for i in range(1, total + 1):
            msg.frame = i
            t0 = pc()
            tx.publish(msg)
            t1 = pc()
            while True:
                if not rx.wait(2.0):
                    raise RuntimeError(f"hop: no answer to {i}")
                t2 = pc()
                got = rx.receive()
                t3 = pc()
                if got is not None and got.frame == i:
                    break
            if i > warm:
                rtt.append((t3 - t0) / 2)
                t_pub.append(t1 - t0)
                t_wait.append(t2 - t1)
                t_rx.append(t3 - t2)
    return {
        "round_trip_half": summary_us(rtt),
        "publish": summary_us(t_pub),
        "wait": summary_us(t_wait),
        "receive": summary_us(t_rx),
    }


# --- rx: from the Rust processes of a lockstep flight -------------------------------------------


def rx(bins: Path, seconds: float, out: Dict, work: Path) -> None:
    print(f"\n== rx: receive from Rust publishers (mocap: Pose; brains: Reference), lockstep section-4 ({load_now()})")
    with Root():
        swarm = f"pr{os.getpid()}"
        cmd = [str(bins / "echelon"), "run", "section-4", "--clock", "lockstep", "--duration-s", "36000",
               "--swarm", swarm, "--run-dir", str(work / "rx-run"), "--no-record", "--quiet"]
        with Proc(cmd, work / "rx-echelon.log") as proc:
            res = _rx(swarm, seconds, proc)
    out["rx"] = res
    for kind in ("pose", "reference"):
        print(f"  {kind}:")
        for k in ("receive_per_call", "drain_per_message", "drain_array_per_message"):
            print(f"    {k:24s} {fmt(res[kind][k])}")
        print(f"    received {res[kind]['messages']} messages; batches per drain p50 {res[kind]['batch_p50']}")


def _rx(swarm: str, seconds: float, proc: Proc) -> Dict:
    vehicles = ("leader", "f1", "f2")
    with echelon.Swarm(swarm, node_name="pyrx") as sw:
        subs = {(v, k): sw.subscribe(v, k) for v in vehicles for k in ("pose", "reference")}
        allsubs = list(subs.values())
        pc = time.perf_counter_ns
        per = {k: {"receive": [], "drain": [], "drain_array": [], "n": 0, "batches": []} for k in ("pose", "reference")}
        end = None
        wake = 0
        while True:
            if proc.p.poll() is not None:
                raise RuntimeError(f"echelon run ended early: see {proc.log}")
            fired = sw.wait_any(allsubs, 1.0)
            if not fired:
                continue
            if end is None:
                end = time.monotonic() + seconds
            if time.monotonic() > end:
                break
            wake += 1
            mode = wake % 3
            if mode:
                time.sleep(0.005)  # drain and drain_array: let a batch queue up
            for (v, k), s in subs.items():
                d = per[k]
                if mode == 0:
                    while True:
                        t0 = pc()
                        m = s.receive()
                        t1 = pc()
                        if m is None:
                            break
                        d["receive"].append(t1 - t0)
                        d["n"] += 1
                elif mode == 1:
                    t0 = pc()
                    ms = s.drain()
                    t1 = pc()
                    if ms:
                        d["drain"].append((t1 - t0) / len(ms))
                        d["batches"].append(len(ms))
                        d["n"] += len(ms)
                else:
                    t0 = pc()
                    a = s.drain_array()
                    t1 = pc()
                    if len(a):
                        d["drain_array"].append((t1 - t0) / len(a))
                        d["batches"].append(len(a))
                        d["n"] += len(a)
    return {
        k: {
            "receive_per_call": summary_us(d["receive"]),
            "drain_per_message": summary_us(d["drain"]),
            "drain_array_per_message": summary_us(d["drain_array"]),
            "messages": d["n"],
            "batch_p50": pct(d["batches"], 50),
        }
        for k, d in per.items()
    }


# --- tx: to a Rust subscriber (the recorder) ----------------------------------------------------


def tx(bins: Path, messages: int, out: Dict, work: Path) -> None:
    print(f"\n== tx: publish to a Rust subscriber (echelon-recorder), {messages} per type, 16 every 8 ms ({load_now()})")
    with Root():
        swarm = f"pt{os.getpid()}"
        path = work / "tx.mcap"
        if path.exists():
            path.unlink()
        with Proc([str(bins / "echelon-recorder"), "--swarm", swarm, "--out", str(path)], work / "tx-recorder.log") as proc:
            res = _tx(swarm, messages, proc)
            status = proc.stop(30)
    rec = echelon.load(path, topics=f"{swarm}/py/*")
    for kind in ("pose", "reference"):
        got = rec.get(f"{swarm}/py/{kind}")
        res[kind]["recorded"] = 0 if got is None else len(got)
        res[kind]["recorded_frames_contiguous"] = bool(got is not None and (np.diff(got["frame"]) == 1).all())
        print(f"  {kind:9s} publish {fmt(res[kind]['publish'])}; the recorder got {res[kind]['recorded']} of {res[kind]['published']}")
    res["recorder_exit"] = status
    out["tx"] = res


def _tx(swarm: str, messages: int, proc: Proc) -> Dict:
    pc = time.perf_counter_ns
    res = {}
    with echelon.Swarm(swarm, node_name="pytx") as sw:
        pubs = {"pose": sw.publisher("py", "pose"), "reference": sw.publisher("py", "reference")}
        # Until the recorder has subscribed to both (it looks for new topics every 0.5 s).
        deadline = time.monotonic() + 30
        while any(p._pubsub.dynamic_config.number_of_subscribers < 1 for p in pubs.values()):
            if time.monotonic() > deadline or proc.p.poll() is not None:
                raise RuntimeError(f"the recorder did not subscribe: see {proc.log}")
            time.sleep(0.1)
        time.sleep(0.5)
        for kind, pub in pubs.items():
            msg = echelon.MESSAGE_OF_KIND[kind]()
            times = []
            for i in range(messages):
                msg.frame = i
                msg.time_s = i * PERIOD_S
                t0 = pc()
                pub.publish(msg)
                times.append(pc() - t0)
                if i % 16 == 15:
                    time.sleep(0.008)
            res[kind] = {"publish": summary_us(times), "published": messages}
            time.sleep(0.5)
    return res


# --- tap: how many vehicles one Python tap follows at 50 Hz --------------------------------------


def layout(n: int) -> List[Dict]:
    """``echelon-bench``'s generated swarm (bench/src/swarm.rs ``layout``)."""
    formations = max(1, n // 3)
    cols = math.ceil(math.sqrt(formations))
    out: List[Dict] = []
    for i in range(formations):
        cx, cy = (i % cols) * 6.0, (i // cols) * 6.0
        leader = {"name": f"l{i}", "leader": None, "position": [cx - 1.0, cy + 0.48, 0.0], "center": [cx, cy]}
        out.append(leader)
        for tag, pos, off in (("a", [cx - 0.57, cy - 0.37, 0.0], [0.35, 0.35, -0.3]),
                              ("b", [cx - 1.26, cy - 0.77, 0.0], [0.35, -0.35, -0.3])):
            if len(out) >= n:
                break
            out.append({"name": f"f{i}{tag}", "leader": f"l{i}", "position": pos, "offset": off})
    j = 0
    while len(out) < n:
        out.append({"name": f"x{j}", "leader": "l0", "position": [0.5, 0.5 + 0.5 * j, 0.0],
                    "offset": [0.35, 0.0, -0.6 - 0.25 * j]})
        j += 1
    return out


def scenario_toml(name: str, vehicles: List[Dict], duration_s: float) -> str:
    s = (
        f'name = "{name}"\nseed = 1\nduration_s = {duration_s:.1f}\nclock = "real_time"\nplant_rate_hz = 1000.0\n\n'
        '[mocap]\nrate_hz = 50.0\nmodel = { kind = "pose", position_sigma_m = 0.0005, attitude_sigma_rad = 0.0017 }\n\n'
        "[formation]\ntrigger_e_max_m = 0.1\nsettle_s = 20.0\n\n"
        '[defaults]\nactuation = "body_rate"\nestimator = { kind = "moving_average", taps = 100 }\n\n'
    )
    for v in vehicles:
        p = v["position"]
        s += f'[[vehicles]]\nname = "{v["name"]}"\ninitial_position_m = [{p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}]\n'
        if v["leader"] is None:
            c = v["center"]
            s += ('path = { kind = "lemniscate73", height_m = -1.6, rotation_rad = 0.7853981633974483, '
                  f'speed_mps = 0.5, center_m = [{c[0]:.3f}, {c[1]:.3f}] }}\n\n')
        else:
            d = v["offset"]
            s += f'leader = "{v["leader"]}"\noffset_m = [{d[0]:.3f}, {d[1]:.3f}, {d[2]:.3f}]\n\n'
    return s


def tap(bins: Path, sizes: List[int], seconds: float, out: Dict, work: Path, quiet: float) -> None:
    print(f"\n== tap: one Python tap draining every pose of a real-time swarm, {seconds:.0f} s windows")
    rows = []
    for n in sizes:
        load = wait_quiet(quiet, 120)
        r = _tap_one(bins, n, seconds, work)
        r["load_before"] = load
        rows.append(r)
        print(
            f"  N={n:4d}: frames {r['frames']}, poses expected {r['expected']}, tap got {r['tap_got']}, "
            f"tap missed {r['tap_missed']}, not published {r['not_published']}, clock ticks missed {r['ticks_missed']}; "
            f"per frame {fmt(r['per_frame'])}; per pose p50 {r['per_pose_p50_us']:.2f} µs; tap CPU {r['tap_cpu_pct']:.1f} %; "
            f"brains' missed+late frames in the window {r['brains_missed_window']} ({r['brains_reporting']} brains; "
            f"whole run, start-up included: {r['brains_frames_missed']}); {load_now()} (before: {load:.2f})"
        )
        if r["tap_missed"] > 0:
            break
    ok = [r["vehicles"] for r in rows if r["tap_missed"] == 0]
    best = max(ok) if ok else None
    print(f"  largest N with zero poses missed by the tap over {seconds:.0f} s: {best}")
    out["tap"] = {"rows": rows, "largest_zero_missed": best, "window_s": seconds}


def tap_control(bins: Path, sizes: List[int], seconds: float, out: Dict, work: Path, quiet: float) -> None:
    """Per N: the same swarm without the tap's pose subscriptions (a process reading only the
    statuses at the window's ends), then with the tap: do the brains miss more with it?"""
    print(f"\n== tap-control: the brains' missed+late frames over {seconds:.0f} s without and with the tap")
    rows = []
    for n in sizes:
        for control in (True, False):
            load = wait_quiet(quiet, 120)
            r = _tap_one(bins, n, seconds, work, control=control)
            r["load_before"] = load
            rows.append(r)
            print(
                f"  N={n:4d} {'without' if control else 'with   '} the tap: brains' missed+late frames in the window "
                f"{r['brains_missed_window']} ({r['brains_reporting']} brains, {r['frames']} frames); tap missed "
                f"{r.get('tap_missed', '-')}; {load_now()} (before: {load:.2f})"
            )
    out["tap_control"] = rows


def _tap_one(bins: Path, n: int, seconds: float, work: Path, control: bool = False) -> Dict:
    vehicles = layout(n)
    names = [v["name"] for v in vehicles]
    d = work / f"tap-{n}"
    shutil.rmtree(d, ignore_errors=True)
    d.mkdir(parents=True)
    scen = d / "scenario.toml"
    scen.write_text(scenario_toml(f"tap{n}", vehicles, seconds + 120.0))
    with Root():
        swarm = f"pp{os.getpid()}n{n}"
        cmd = [str(bins / "echelon"), "run", str(scen), "--swarm", swarm, "--run-dir", str(d / "run"),
               "--summary", str(d / "summary.json"), "--quiet", "--bin-dir", str(bins)]
        with echelon.Swarm(swarm, node_name="pytap") as sw:
            clock = sw.subscribe("mocap", "frame")
            poses = {} if control else {v: sw.subscribe(v, "pose") for v in names}
            # Read at the window's start and end only: the brains' own missed and late frames.
            statuses = {v: sw.subscribe(v, "status") for v in names}
            with Proc(cmd, d / "echelon.log") as proc:
                r = _tap_loop(clock, poses, seconds, proc, n, statuses)
                proc.stop(60)
    if control:
        shutil.rmtree(d / "run", ignore_errors=True)
        r.pop("seen")
        r.pop("window")
        return r
    # Who else got the poses: the Rust recorder of the same run.
    rec = echelon.load(d / "run" / "recording.mcap", topics="*/pose")
    k0, k1 = r.pop("window")
    tap_missed = not_published = 0
    for v in names:
        recorded = set()
        arr = rec.get(f"{swarm}/{v}/pose")
        if arr is not None:
            f = arr["frame"]
            recorded = set(f[(f >= k0) & (f <= k1)].tolist())
        seen = r["seen"][v]
        tap_missed += len(recorded - seen)
        not_published += sum(1 for k in range(k0, k1 + 1) if k not in recorded and k not in seen)
    summary = json.loads((d / "summary.json").read_text()) if (d / "summary.json").exists() else {}
    r.update(
        tap_missed=tap_missed,
        not_published=not_published,
        brains_frames_missed=sum(v.get("frames_missed") or 0 for v in summary.get("vehicles", [])),
    )
    del r["seen"]
    shutil.rmtree(d / "run", ignore_errors=True)
    return r


def _brain_counts(statuses) -> Dict[str, int]:
    """Each brain's newest ``frames_missed + frames_late`` (draining its status queue)."""
    out = {}
    for v, s in statuses.items():
        st = s.latest()
        if st is not None:
            out[v] = st.frames_missed + st.frames_late
    return out


def _all_reporting(statuses, seen: set) -> bool:
    """Whether every brain has published a status (without a tap's poses: the swarm is up)."""
    for v, s in statuses.items():
        if v not in seen and s.latest() is not None:
            seen.add(v)
    return len(seen) == len(statuses)


def _tap_loop(clock, poses, seconds: float, proc: Proc, n: int, statuses) -> Dict:
    """Wakes on every tick and drains every pose topic. Ready once every vehicle has a pose;
    one second later the window opens: its frames are the ticks received from the next wake
    on, for ``seconds``; every pose drained from then on counts if its frame is in the window."""
    pc = time.perf_counter_ns
    seen: Dict[str, set] = {v: set() for v in poses}
    first_pose: Dict[str, bool] = {v: False for v in poses}
    start = time.monotonic()
    settle_until = window_end = None
    ticks: List[int] = []
    per_frame: List[int] = []
    per_pose: List[float] = []
    cpu0 = wall0 = 0.0
    max_ticks = 0
    brains0: Dict[str, int] = {}
    seen_status: set = set()
    while True:
        if proc.p.poll() is not None:
            raise RuntimeError(f"echelon run ended before the window did: see {proc.log}")
        if not clock.wait(0.5):
            if settle_until is None and time.monotonic() - start > 300:
                raise RuntimeError(f"N={n}: the swarm was not ready within 300 s")
            continue
        t0 = pc()
        new_ticks = [t.frame for t in clock.drain()]
        got = 0
        for v, s in poses.items():
            frames = [p.frame for p in s.drain()]
            if frames:
                got += len(frames)
                first_pose[v] = True
                if settle_until is not None:  # filtered to the window's frames at the end
                    seen[v].update(frames)
        t1 = pc()
        now = time.monotonic()
        if settle_until is None:
            if all(first_pose.values()) if poses else _all_reporting(statuses, seen_status):
                settle_until = now + 1.0
            continue
        if window_end is None:
            if now >= settle_until:
                brains0 = _brain_counts(statuses)
                window_end = time.monotonic() + seconds
                cpu0, wall0 = time.process_time(), time.monotonic()
            continue
        # From the first wake after the window opened: its ticks are the window's frames.
        ticks.extend(new_ticks)
        max_ticks = max(max_ticks, len(new_ticks))
        per_frame.append(t1 - t0)
        if got:
            per_pose.append((t1 - t0) / got)
        if now >= window_end:
            break
    cpu = time.process_time() - cpu0
    wall = time.monotonic() - wall0
    brains1 = _brain_counts(statuses)
    k0, k1 = min(ticks), max(ticks)
    for v in seen:
        seen[v] = {k for k in seen[v] if k0 <= k <= k1}
    return {
        "vehicles": n,
        "frames": k1 - k0 + 1,
        "expected": len(poses) * (k1 - k0 + 1),
        "tap_got": sum(len(x) for x in seen.values()),
        "ticks_missed": (k1 - k0 + 1) - len(set(ticks)),
        "max_ticks_per_wake": max_ticks,
        "per_frame": summary_us(per_frame),
        "per_pose_p50_us": pct(per_pose, 50) / 1e3,
        "tap_cpu_pct": 100.0 * cpu / wall,
        "brains_missed_window": sum(brains1[v] - brains0.get(v, 0) for v in brains1),
        "brains_reporting": len(brains1),
        "window": (k0, k1),
        "seen": seen,
    }


# --- tap-mocap: the tap alone against the Rust mocap emulator ----------------------------------


def feed(swarm: str, n: int) -> int:
    """``feed``: the truths of N standing airframes at 50 Hz (one Python process), so that the
    Rust mocap emulator tracks and publishes N poses a frame without N plants and brains."""
    names = [f"v{i}" for i in range(n)]
    with echelon.Swarm(swarm, node_name="pyfeed") as sw:
        pubs = [sw.publisher(v, "truth") for v in names]
        msg = echelon.Truth()
        msg.attitude_wxyz[0] = 1.0
        k = 0
        next_t = time.monotonic()
        worst = 0.0
        try:
            while True:
                msg.frame = k
                msg.time_s = k * PERIOD_S
                for i, pub in enumerate(pubs):
                    msg.position_ned_m[0] = float(i)
                    pub.publish(msg)
                k += 1
                next_t += PERIOD_S
                late = time.monotonic() - next_t
                worst = max(worst, late)
                if late < 0:
                    time.sleep(-late)
                elif late > 10 * PERIOD_S:
                    next_t = time.monotonic()
        except (KeyboardInterrupt, echelon.Terminated):
            pass
        print(f"feed: {k} frames of {n} truths; worst lateness {worst * 1e3:.1f} ms", flush=True)
    return 0


def tap_mocap(bins: Path, sizes: List[int], seconds: float, out: Dict, work: Path, quiet: float) -> None:
    print(f"\n== tap-mocap: one Python tap, the Rust mocap emulator publishing N poses a frame (truths fed by "
          f"one Python process), real time, {seconds:.0f} s windows")
    rows = []
    for n in sizes:
        load = wait_quiet(quiet, 120)
        d = work / f"tapm-{n}"
        shutil.rmtree(d, ignore_errors=True)
        d.mkdir(parents=True)
        with Root():
            swarm = f"pm{os.getpid()}n{n}"
            names = [f"v{i}" for i in range(n)]
            with echelon.Swarm(swarm, node_name="pytap") as sw:
                clock = sw.subscribe("mocap", "frame")
                poses = {v: sw.subscribe(v, "pose") for v in names}
                with Proc([sys.executable, __file__, "feed", "--swarm", swarm, "--vehicles", str(n)], d / "feed.log") as feeder, \
                        Proc([str(bins / "mocap-emulator"), "--swarm", swarm, "--clock", "real-time"], d / "mocap.log") as mocap:
                    r = _tap_loop(clock, poses, seconds, mocap, n, {})
                    mocap.stop(20)
                    feeder.stop(20)
        r.pop("window")
        seen = r.pop("seen")
        gaps = sum((max(f) - min(f) + 1 - len(f)) if f else r["frames"] for f in seen.values())
        r.update(load_before=load, gaps=gaps, feed=(d / "feed.log").read_text(errors="replace").strip().splitlines()[-1:])
        rows.append(r)
        print(
            f"  N={n:5d}: frames {r['frames']}, poses expected {r['expected']}, tap got {r['tap_got']}, gaps {gaps}, "
            f"clock ticks missed {r['ticks_missed']}, most ticks in one wake {r['max_ticks_per_wake']}; per frame {fmt(r['per_frame'])}; "
            f"per pose p50 {r['per_pose_p50_us']:.2f} µs; tap CPU {r['tap_cpu_pct']:.1f} %; {r['feed']}; {load_now()} (before: {load:.2f})"
        )
        if r["expected"] != r["tap_got"]:
            break
    ok = [r["vehicles"] for r in rows if r["expected"] == r["tap_got"]]
    print(f"  largest N with every pose received over {seconds:.0f} s: {max(ok) if ok else None}")
    out["tap_mocap"] = {"rows": rows, "largest_zero_missed": max(ok) if ok else None, "window_s": seconds}


# --- main --------------------------------------------------------------------------------------


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("part", choices=["all", "floor", "hop", "rx", "tx", "tap", "tap-mocap", "tap-control", "feed"])
    ap.add_argument("--swarm", help="feed: the swarm")
    ap.add_argument("--vehicles", type=int, help="feed: how many airframes")
    ap.add_argument("--bin-dir", type=Path, default=REPO / "target" / "release")
    ap.add_argument("--work-dir", type=Path, default=Path("/tmp/echelon-bench-python"))
    ap.add_argument("--messages", type=int, default=20000, help="hop round trips, tx messages per type")
    ap.add_argument("--floor-messages", type=int, default=100000)
    ap.add_argument("--rx-seconds", type=float, default=20.0)
    ap.add_argument("--sizes", default="16,32,48,64,96,128")
    ap.add_argument("--mocap-sizes", default="128,256,512,1024")
    ap.add_argument("--seconds", type=float, default=25.0, help="tap window per size")
    ap.add_argument("--quiet-load", type=float, default=1.5, help="wait (up to 2 min) for a load under this")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    if a.part == "feed":
        return feed(a.swarm, a.vehicles)
    for b in ("echelon", "echelon-bench", "echelon-recorder", "mocap-emulator", "plant-proc", "leader-proc", "follower-proc"):
        if not (a.bin_dir / b).is_file():
            print(f"{a.bin_dir / b} does not exist: cargo build --release -p echelon-bench -p echelon-cli -p plant-proc "
                  "-p leader-proc -p follower-proc -p mocap-emulator -p echelon-recorder", file=sys.stderr)
            return 2
    a.work_dir.mkdir(parents=True, exist_ok=True)
    out: Dict = {"machine": machine(), "bin_dir": str(a.bin_dir)}
    m = out["machine"]
    print(f"machine: {m['nproc']} vCPU, {m['cpu']}, Linux {m['kernel']}, Python {m['python']}, {m['date_utc']} UTC, {load_now()}")
    parts = ["floor", "hop", "rx", "tx", "tap", "tap-mocap"] if a.part == "all" else [a.part]
    for p in parts:
        if not p.startswith("tap"):
            wait_quiet(a.quiet_load, 120)
        if p == "floor":
            floor(a.bin_dir, a.floor_messages, out)
        elif p == "hop":
            hop(a.bin_dir, a.messages, out, a.work_dir)
        elif p == "rx":
            rx(a.bin_dir, a.rx_seconds, out, a.work_dir)
        elif p == "tx":
            tx(a.bin_dir, a.messages, out, a.work_dir)
        elif p == "tap":
            tap(a.bin_dir, [int(x) for x in a.sizes.split(",")], a.seconds, out, a.work_dir, a.quiet_load)
        elif p == "tap-control":
            tap_control(a.bin_dir, [int(x) for x in a.sizes.split(",")], a.seconds, out, a.work_dir, a.quiet_load)
        elif p == "tap-mocap":
            tap_mocap(a.bin_dir, [int(x) for x in a.mocap_sizes.split(",")], a.seconds, out, a.work_dir, a.quiet_load)
    out["machine"]["load_end"] = os.getloadavg()
    if a.json:
        a.json.write_text(json.dumps(out, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
