"""``echelon.load`` (echelon.recording) on real recordings, checked against independent readers.

Two recordings are flown once per module with ``echelon run`` (lockstep, so every message of
every frame is in the file): section-4 for 5 s, and section-4 for 6 s with the recorder killed
(SIGKILL) at 3 s and restarted, which leaves a file without its end (``recording.mcap``) and a
complete ``recording-1.mcap``. What ``load`` gives is compared with:

- ``echelon export`` (the Rust reader, ``recorder/src/export.rs``): every CSV cell of every topic
  equal to the loaded value (Rust prints shortest round-trip floats, so equality is exact), the
  units of the CSV header equal to ``units()``;
- the file's own MCAP summary (statistics: messages per channel) read by PyPI's indexed reader
  (``mcap.reader.make_reader``), and the launcher's summary JSON (frames flown);
- the frame numbers themselves: contiguous per topic, each vehicle's topics on the clock's frames.

Bad input: a missing file, a file that is not MCAP, files cut at many places, a later schema
version, a schema that disagrees with echelon.messages, and a message of the wrong type.
"""

from __future__ import annotations

import csv
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path
from typing import Dict, List

import numpy as np
import pytest

import echelon
import echelon.recording as R
from echelon.messages import DTYPES
from echelon.namespace import purge_root_base

REPO = Path(__file__).resolve().parents[2]
BIN_DIR = Path(os.environ.get("ECHELON_BIN_DIR") or REPO / "target" / "debug")
KINDS = ("truth", "pose", "cmd", "reference", "status")
VEHICLES = ("leader", "f1", "f2")
# Components of an N-vector in a CSV header (recorder/src/codec.rs, `suffixes`).
SUFFIXES = {2: ("x", "y"), 3: ("x", "y", "z"), 4: ("w", "x", "y", "z")}


# --- flying the recordings ---------------------------------------------------------------------


def _run(args: List[str], env: Dict[str, str], timeout_s: float, log: Path) -> int:
    """Runs a binary of BIN_DIR to its end (at most ``timeout_s``: then SIGTERM, SIGKILL after
    5 s), reaped by pid whatever happens; returns its exit status."""
    exe = BIN_DIR / args[0]
    if not exe.is_file():
        pytest.fail(f"{exe} does not exist: build the binaries or set ECHELON_BIN_DIR")
    with open(log, "wb") as f:
        p = subprocess.Popen(
            [str(exe), *args[1:]], stdin=subprocess.DEVNULL, stdout=f, stderr=f, env=env
        )
    try:
        return p.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{' '.join(args)} did not end within {timeout_s} s; log {log}")
    finally:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


class Flight:
    """One ``echelon run`` in lockstep, its recording, CSV export, report and summary."""

    def __init__(self, tmp: Path, tag: str, scenario: str, duration_s: float):
        self.dir = tmp / tag
        self.dir.mkdir()
        self.swarm = f"r{os.getpid()}{tag}"
        root = tempfile.mkdtemp(prefix="ei", dir="/tmp")
        env = dict(os.environ, ECHELON_IOX_ROOT=root)
        self.summary_path = self.dir / "summary.json"
        try:
            status = _run(
                [
                    "echelon", "run", scenario, "--clock", "lockstep",
                    "--duration-s", str(duration_s), "--swarm", self.swarm,
                    "--run-dir", str(self.dir / "run"), "--summary", str(self.summary_path),
                    "--quiet", "--barrier-timeout-ms", "20000",
                ],
                env, 600, self.dir / "echelon-run.log",
            )
        finally:
            purge_root_base(root)
        assert status == 0, (self.dir / "echelon-run.log").read_text(errors="replace")
        self.recording = self.dir / "run" / "recording.mcap"
        self.summary = json.loads(self.summary_path.read_text())

    def report(self, recording: Path) -> str:
        """``echelon report RECORDING``'s output."""
        log = self.dir / "report.log"
        status = _run(["echelon", "report", str(recording)], dict(os.environ), 120, log)
        text = log.read_text(errors="replace")
        assert status == 0, text
        return text

    def export(self, recording: Path, name: str) -> Path:
        """``echelon export RECORDING --csv DIR``: the Rust reader's CSV files."""
        out = self.dir / name
        status = _run(
            ["echelon", "export", str(recording), "--csv", str(out)],
            dict(os.environ), 120, self.dir / f"{name}.log",
        )
        assert status == 0, (self.dir / f"{name}.log").read_text(errors="replace")
        return out


@pytest.fixture(scope="module")
def tmp(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("rec")


@pytest.fixture(scope="module")
def flight(tmp) -> Flight:
    """section-4, 5 s, lockstep."""
    return Flight(tmp, "a", "section-4", 5.0)


@pytest.fixture(scope="module")
def killed(tmp) -> Flight:
    """section-4, 6 s, lockstep, the recorder killed with SIGKILL at 3 s and restarted 0.5 s
    later (a restarted recorder records into recording-1.mcap)."""
    text = (REPO / "scenarios" / "section-4.toml").read_text()
    text += (
        '\n[[faults]]\nat_s = 3.0\ntarget = "recorder"\naction = "kill"\nrestart_after_s = 0.5\n'
    )
    path = tmp / "section-4-recorder-killed.toml"
    path.write_text(text)
    return Flight(tmp, "k", str(path), 6.0)


@pytest.fixture(scope="module")
def rec(flight) -> R.Recording:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a complete recording loads without a warning
        return echelon.load(flight.recording)


# --- independent readers -----------------------------------------------------------------------


def read_csv(path: Path):
    """A CSV of ``echelon export``: (column names without units, {column: unit}, rows)."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    names, units = [], {}
    for h in rows[0]:
        if h.endswith("]") and " [" in h:
            name, unit = h[:-1].split(" [", 1)
        else:
            name, unit = h, ""
        names.append(name)
        units[name] = unit
    return names, units, rows[1:]


def csv_topic(swarm: str, file: Path) -> str:
    """The topic of an exported CSV: ``<vehicle>.<kind>.csv``, the fault topic ``faults.csv``."""
    if file.name == "faults.csv":
        return f"{swarm}/faults/fault"
    vehicle, kind, _ = file.name.split(".")
    return f"{swarm}/{vehicle}/{kind}"


def columns(arr: np.ndarray) -> Dict[str, np.ndarray]:
    """The array's fields split as the CSV splits them (without log_time_ns)."""
    out = {}
    for name in arr.dtype.names:
        if name == R.LOG_TIME_FIELD:
            continue
        v = arr[name]
        if v.ndim == 1:
            out[name] = v
        else:
            for i, s in enumerate(SUFFIXES[v.shape[1]]):
                out[f"{name}_{s}"] = v[:, i]
    return out


def assert_equals_csv(loaded: R.Recording, csv_dir: Path, swarm: str) -> int:
    """Every cell of every CSV equal to the loaded arrays; returns the cells compared."""
    files = sorted(csv_dir.glob("*.csv"))
    assert files, f"no CSV in {csv_dir}"
    assert {csv_topic(swarm, f) for f in files} == set(loaded), (files, sorted(loaded))
    cells = 0
    for file in files:
        topic = csv_topic(swarm, file)
        names, units, rows = read_csv(file)
        cols = columns(loaded[topic])
        assert names == list(cols), f"{file.name}: {names} != {list(cols)}"
        assert len(rows) == len(loaded[topic]), f"{file.name}: {len(rows)} rows"
        got_units = R.units(loaded[topic])
        for name in names:
            field = name if name in got_units else name.rsplit("_", 1)[0]  # position_ned_m_x
            assert units[name] == got_units[field], f"{file.name}: {name} unit"
            values = cols[name]
            if values.dtype.kind == "f":
                want = np.array([float(r[names.index(name)]) for r in rows])
                same = (want == values) | (np.isnan(want) & np.isnan(values))
                assert same.all(), f"{file.name}: {name} row {int(np.argmin(same))}"
            elif values.dtype.kind in "ui":
                want = [int(r[names.index(name)]) for r in rows]
                assert values.tolist() == want, f"{file.name}: {name}"
            else:
                want = [r[names.index(name)] for r in rows]
                assert values.tolist() == want, f"{file.name}: {name}"
            cells += len(rows)
    return cells


def summary_counts(path: Path) -> Dict[str, int]:
    """Messages per topic from the file's MCAP summary (statistics), by PyPI's indexed reader."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    # Echelon's channels (the foxglove.* ones beside them are listed in Recording.foxglove).
    return {
        summary.channels[cid].topic: n
        for cid, n in summary.statistics.channel_message_counts.items()
        if not summary.schemas[summary.channels[cid].schema_id].name.startswith("foxglove.")
    }


# --- a complete recording ----------------------------------------------------------------------


def test_every_topic_equals_the_csv_export_cell_by_cell(flight, rec):
    csv_dir = flight.export(flight.recording, "csv")
    cells = assert_equals_csv(rec, csv_dir, flight.swarm)
    assert cells > 10_000, cells


def test_topics_frames_counts_and_log_times(flight, rec):
    assert rec.complete and rec.stopped_at is None and not rec.skipped
    # Foxglove's channels: listed apart, quietly (the simplefilter("error") load above).
    assert {"/tf", "/scene", "/log"} <= set(rec.foxglove), rec.foxglove
    assert all(c.messages > 0 and c.schema.startswith("foxglove.") for c in rec.foxglove.values())
    assert not set(rec.foxglove) & set(rec.channels)
    assert rec.swarm == flight.swarm
    want = {f"{flight.swarm}/{v}/{k}" for v in VEHICLES for k in KINDS}
    want.add(f"{flight.swarm}/mocap/frame")
    assert set(rec) == want
    # Counts: the file's own statistics, read by the indexed reader, and `echelon report`'s
    # "4017 messages on 16 topics, complete".
    assert {t: len(a) for t, a in rec.items()} == summary_counts(flight.recording)
    report = flight.report(flight.recording)
    m = re.search(r"(\d+) messages on (\d+) topics, complete", report)
    assert m, report
    assert (int(m.group(1)), int(m.group(2))) == (sum(map(len, rec.values())), len(rec))
    # The clock: every frame from 0, at least every frame the launcher flew.
    clock = rec.topic("mocap", "frame")
    frames = clock["frame"]
    assert frames[0] == 0 and (np.diff(frames) == 1).all()
    flown = flight.summary["frames"]
    assert len(frames) >= flown, (len(frames), flown)
    assert np.allclose(clock["dt_s"], 0.02) and (clock["lockstep"] == 1).all()
    for v in VEHICLES:
        for k in KINDS:
            a = rec.topic(v, k)
            f = a["frame"]
            # From 0, contiguous, one on every frame the launcher flew (a lockstep recording
            # holds every message of them; the clock may run a few frames past the flight
            # before everything stops, and those last frames may lack a brain's messages; a
            # plant may publish the truth of one frame more than the clock).
            assert f[0] == 0 and (np.diff(f) == 1).all(), (v, k)
            assert f[-1] >= flown - 1, (v, k, f[-1], flown)
            assert f[-1] <= frames[-1] + 1, (v, k, f[-1], frames[-1])
            # log_time = time_s in ns (recorder/src/writer.rs)
            assert (a[R.LOG_TIME_FIELD] == np.round(a["time_s"] * 1e9).astype(np.uint64)).all()
            assert np.isfinite(a["time_s"]).all() and (a["stamp_wall_ns"] > 0).all()
    # The leader flies: its truth rises from the floor (NED z negative up).
    z = rec.topic("leader", "truth")["position_ned_m"][:, 2]
    assert z[0] == 0.0 and z.min() < -0.5, z.min()
    assert rec.scenario_toml and 'name = "section-4"' in rec.scenario_toml
    assert rec.metadata[R.METADATA_NAME]["swarm"] == flight.swarm


def test_topics_selects_what_is_decoded(flight, rec):
    poses = echelon.load(flight.recording, topics="*/pose")
    assert set(poses) == {f"{flight.swarm}/{v}/pose" for v in VEHICLES}
    for topic, arr in poses.items():
        assert np.array_equal(arr, rec[topic])
    assert set(poses.channels) == set(rec)  # every topic of the file is still listed
    two = echelon.load(flight.recording, topics=[f"{flight.swarm}/mocap/frame", "*/f2/cmd"])
    assert set(two) == {f"{flight.swarm}/mocap/frame", f"{flight.swarm}/f2/cmd"}
    assert echelon.load(flight.recording, topics=[]) == {}


def test_dtypes_follow_the_schema_and_agree_with_echelon_messages(rec):
    kind_of = {cls.TYPE_NAME: kind for kind, cls in echelon.MESSAGE_OF_KIND.items()}
    for topic, arr in rec.items():
        info = rec.channels[topic]
        kind = kind_of[info.schema]
        assert topic.endswith("/" + kind) and info.kind == kind
        assert info.messages == len(arr)
        bus = DTYPES[kind]
        wire = [n for n in bus.names if not n.startswith("reserved")]
        assert list(arr.dtype.names) == [R.LOG_TIME_FIELD] + wire, topic
        assert arr.dtype[R.LOG_TIME_FIELD] == np.dtype("<u8")
        for name in wire:
            assert arr.dtype[name] == bus[name], (topic, name, arr.dtype[name], bus[name])
        assert arr.dtype.metadata["schema"] == info.schema
        assert arr.dtype.metadata["topic"] == topic


def test_units_and_descriptions_come_from_the_schema(flight, rec):
    pose = rec.topic("f1", "pose")
    u = R.units(pose)
    assert u["position_ned_m"] == "m" and u["velocity_ned_mps"] == "m/s"
    assert u["angular_velocity_body_radps"] == "rad/s" and u["time_s"] == "s"
    assert u["frame"] == "" and u[R.LOG_TIME_FIELD] == "ns"
    f = R.fields(pose)
    assert f["position_ned_m"] == R.Field("m", "measured position, NED", (3,))
    assert f["tracked"].description == "1 when tracked in this frame, 0 on a dropout"
    assert rec.fields[pose.dtype.metadata["topic"]] == f
    # A slice or a selection keeps them; an array of another dtype has none.
    assert R.units(pose[pose["frame"] > 10]) == u
    with pytest.raises(ValueError, match="not an array or DataFrame made by"):
        R.units(np.zeros(3))
    # The same descriptions as the schema in the file (read by PyPI's reader).
    from mcap.reader import make_reader

    with open(flight.recording, "rb") as fh:
        summary = make_reader(fh).get_summary()
    schema = next(s for s in summary.schemas.values() if s.name == "echelon::Reference.v1")
    props = json.loads(schema.data)["properties"]
    ref = R.fields(rec.topic("f1", "reference"))
    for name, p in props.items():
        d = p["description"]
        assert d == (f"{ref[name].description} [{ref[name].unit}]" if ref[name].unit else ref[name].description)


def _pandas_or_skip():
    try:
        import pandas  # noqa: F401
    except ImportError:
        assert "CI" not in os.environ, "CI is set but pandas is not installed (.ci/run installs it)"
        pytest.skip("pandas is not installed")


def test_pandas_gives_the_same_values(flight, rec):
    _pandas_or_skip()
    dfs = echelon.load(flight.recording, pandas=True)
    assert set(dfs) == set(rec)
    csv_dir = flight.export(flight.recording, "csv-pd")
    for file in sorted(csv_dir.glob("*.csv")):
        topic = csv_topic(flight.swarm, file)
        names, units, rows = read_csv(file)
        df = dfs[topic]
        # The CSV's columns (without units), after log_time_ns; the units in attrs.
        assert list(df.columns) == [R.LOG_TIME_FIELD] + names, topic
        assert {c: df.attrs["units"][c] for c in names} == units
        assert R.units(df) == df.attrs["units"] and df.attrs["topic"] == topic
        for name, values in columns(rec[topic]).items():
            got = df[name].to_numpy()
            if values.dtype.kind == "f":
                assert np.array_equal(got, values, equal_nan=True), (topic, name)
            else:
                assert got.tolist() == values.tolist(), (topic, name)
        assert df[R.LOG_TIME_FIELD].tolist() == rec[topic][R.LOG_TIME_FIELD].tolist()


def test_pandas_missing_is_a_clear_error(flight, monkeypatch):
    monkeypatch.setitem(sys.modules, "pandas", None)  # `import pandas` raises ImportError
    with pytest.raises(ImportError, match=r"needs pandas.*pip install pandas"):
        echelon.load(flight.recording, pandas=True)


# --- a killed recorder -------------------------------------------------------------------------


def test_a_killed_recorders_file_loads_what_is_complete(killed):
    with pytest.warns(R.TruncatedRecordingWarning, match="incomplete recording"):
        cut = echelon.load(killed.recording)
    assert not cut.complete and cut.stopped_at
    assert cut.stopped_early is None
    # Every cell equal to what the Rust reader reads of the same file.
    assert_equals_csv(cut, killed.export(killed.recording, "csv-killed"), killed.swarm)
    clock = cut.topic("mocap", "frame")["frame"]
    assert clock[0] == 0 and (np.diff(clock) == 1).all()
    # It holds something, and less than the flight (killed at 3 s of 6).
    assert 10 <= len(clock) < killed.summary["frames"], len(clock)
    for v in VEHICLES:
        t = cut.topic(v, "truth")["frame"]
        assert t[0] == 0 and (np.diff(t) == 1).all(), v
    with pytest.raises(R.TruncatedRecording, match="incomplete recording"):
        echelon.load(killed.recording, strict=True)
    # The restarted recorder's file is another, complete one.
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        again = echelon.load(killed.recording.with_name("recording-1.mcap"))
    assert again.complete and again.swarm == killed.swarm
    for topic, arr in again.items():
        assert arr["frame"][0] > clock[-1], topic


# --- cut, stopped and bad files ----------------------------------------------------------------


def test_files_cut_anywhere_load_a_prefix_or_say_why_not(flight, rec, tmp):
    data = flight.recording.read_bytes()
    full = sum(len(a) for a in rec.values())
    path = tmp / "cut.mcap"
    loaded_some = 0
    # From inside the header to just before the end, including inside chunks and the summary.
    for at in sorted({20, 60, 300, 1000, *range(2000, len(data), max(1, len(data) // 23)), len(data) - 30, len(data) - 1}):
        path.write_bytes(data[:at])
        if at < 40:
            with pytest.raises(R.TruncatedRecording, match="before its MCAP header record ended"):
                echelon.load(path)
            continue
        with pytest.warns(R.TruncatedRecordingWarning) as w:
            cut = echelon.load(path)
        assert not cut.complete and cut.stopped_at and str(at) in str(w[0].message), at
        n = 0
        for topic, arr in cut.items():
            assert np.array_equal(arr, rec[topic][: len(arr)]), (at, topic)  # a prefix of each
            n += len(arr)
        assert n <= full
        if n:
            loaded_some += 1
    assert loaded_some >= 10
    # Magic only, and an empty file.
    path.write_bytes(data[:8])
    with pytest.raises(R.TruncatedRecording):
        echelon.load(path)
    path.write_bytes(b"")
    with pytest.raises(R.NotMcap, match="not an MCAP file"):
        echelon.load(path)


def test_a_recording_its_recorder_stopped_early_says_why(flight, rec, tmp):
    # What recorder/src/writer.rs `seal_stopped` leaves after a full disk: the complete records,
    # an echelon-stopped metadata record, Data End, a footer without a summary, the magic.
    data = flight.recording.read_bytes()
    pos, keep = 8, 8
    import struct

    while True:
        op, length = struct.unpack_from("<BQ", data, pos)
        if op == 0x0F:  # Data End
            break
        pos += 9 + length
        if op == 0x06 and pos < len(data) * 0.6:  # keep the chunks of the first 60 %
            keep = pos

    def record(op: int, body: bytes) -> bytes:
        return struct.pack("<BQ", op, len(body)) + body

    def string(s: str) -> bytes:
        return struct.pack("<I", len(s)) + s.encode()

    why = {"frame": "123", "time_s": "2.46", "reason": "run/recording.mcap: No space left on device (os error 28)"}
    pairs = b"".join(string(k) + string(v) for k, v in sorted(why.items()))
    meta = string(R.STOPPED_METADATA_NAME) + struct.pack("<I", len(pairs)) + pairs
    sealed = data[:keep] + record(0x0C, meta) + record(0x0F, b"\0" * 4) + record(0x02, b"\0" * 20) + data[:8]
    path = tmp / "sealed.mcap"
    path.write_bytes(sealed)
    with pytest.warns(R.TruncatedRecordingWarning, match="No space left on device"):
        got = echelon.load(path)
    assert not got.complete and got.stopped_early == why
    assert "at t = 2.46 s (frame 123)" in got.stopped_at
    assert 0 < sum(len(a) for a in got.values()) < sum(len(a) for a in rec.values())
    for topic, arr in got.items():
        assert np.array_equal(arr, rec[topic][: len(arr)])


def test_missing_and_non_mcap_files_raise_clear_errors(tmp):
    with pytest.raises(FileNotFoundError, match="nowhere.mcap"):
        echelon.load(tmp / "nowhere.mcap")
    text = tmp / "not-mcap.mcap"
    text.write_text("frame,time_s\n0,0.0\n")
    with pytest.raises(R.NotMcap, match=r"not-mcap.mcap: not an MCAP file \(no MCAP magic"):
        echelon.load(text)
    assert issubclass(R.NotMcap, echelon.EchelonError)
    with pytest.raises(IsADirectoryError):
        echelon.load(tmp)


def _rewrite(src: Path, dst: Path, schema_fix=None, message_fix=None) -> None:
    """Copies a recording with PyPI's mcap writer, changing a schema or messages on the way."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with open(src, "rb") as f, open(dst, "wb") as out:
        reader = make_reader(f)
        w = Writer(out)
        w.start(profile="echelon", library="test")
        schemas, channels = {}, {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if channel.id not in channels:
                name, data = schema.name, schema.data
                if schema_fix:
                    name, data = schema_fix(channel.topic, name, data)
                if (name, data) not in schemas:
                    schemas[(name, data)] = w.register_schema(name, schema.encoding, data)
                channels[channel.id] = w.register_channel(
                    channel.topic, channel.message_encoding, schemas[(name, data)], channel.metadata
                )
            data = message.data
            if message_fix:
                data = message_fix(channel.topic, data)
            w.add_message(channels[channel.id], message.log_time, data, message.publish_time, message.sequence)
        w.finish()


def test_an_unknown_schema_is_skipped_with_a_warning_or_refused(flight, rec, tmp):
    pose = f"{flight.swarm}/f1/pose"

    def later(topic, name, data):
        return ("echelon::Pose.v2", data) if topic == pose else (name, data)

    path = tmp / "v2.mcap"
    _rewrite(flight.recording, path, schema_fix=later)
    with pytest.warns(R.UnknownSchemaWarning, match=rf"topic '{pose}' skipped .*'echelon::Pose.v2'"):
        got = echelon.load(path)
    assert set(got) == set(rec) - {pose} and pose in got.skipped
    assert got.channels[pose].schema == "echelon::Pose.v2"
    for topic, arr in got.items():
        assert np.array_equal(arr, rec[topic]), topic
    with pytest.raises(R.UnknownSchema, match=rf"{pose}.*echelon::Pose.v2"):
        echelon.load(path, strict=True)


def test_a_schema_that_disagrees_with_echelon_messages_is_refused(flight, tmp):
    truth = f"{flight.swarm}/leader/truth"

    def drop_thrust(topic, name, data):
        if topic != truth:
            return name, data
        s = json.loads(data)
        del s["properties"]["thrust_n"]
        s["required"].remove("thrust_n")
        return name, json.dumps(s).encode()

    path = tmp / "mismatch.mcap"
    _rewrite(flight.recording, path, schema_fix=drop_thrust)
    with pytest.raises(R.SchemaMismatch, match=rf"{truth}.*echelon::Truth.v1.*missing from the schema: \['thrust_n'\]"):
        echelon.load(path)

    def short_vector(topic, name, data):
        if topic != truth:
            return name, data
        s = json.loads(data)
        s["properties"]["position_ned_m"]["minItems"] = s["properties"]["position_ned_m"]["maxItems"] = 2
        return name, json.dumps(s).encode()

    _rewrite(flight.recording, path, schema_fix=short_vector)
    with pytest.raises(R.SchemaMismatch, match=r"field 'position_ned_m'"):
        echelon.load(path)


def test_a_message_of_the_wrong_type_names_topic_message_and_field(flight, tmp):
    status = f"{flight.swarm}/f2/status"
    seen = {"n": 0}

    def spoil(topic, data):
        if topic != status:
            return data
        seen["n"] += 1
        if seen["n"] == 4:
            m = json.loads(data)
            m["state"] = "formation"
            return json.dumps(m).encode()
        return data

    path = tmp / "spoilt.mcap"
    _rewrite(flight.recording, path, message_fix=spoil)
    with pytest.raises(R.RecordingError, match=rf"topic '{status}', message 3: field 'state': \"formation\" is not an integer"):
        echelon.load(path)

    def drop(topic, data):
        if topic != status:
            return data
        m = json.loads(data)
        m.pop("heading_rad")
        return json.dumps(m).encode()

    _rewrite(flight.recording, path, message_fix=drop)
    with pytest.raises(R.RecordingError, match=r"message 0: field 'heading_rad': missing"):
        echelon.load(path)
