//! Interoperability: a recording made by the writer is read by the PyPI `mcap` package
//! (`recorder/tests/read_with_pypi_mcap.py`), which checks topics, schema names and
//! encodings and message counts against a JSON sidecar written here.
//! The same for a recording that stopped early (a full disk), ended by its recorder.
//! Skipped, with a notice, when `python3 -c "import mcap"` fails
//! (install with `python3 -m pip install mcap`).

use std::path::PathBuf;
use std::process::Command;

use echelon_core::scenario::Scenario;
use echelon_recorder::{Recording, RecordingStopped, record_simulation, seal_stopped};

/// Whether python3 can import the PyPI `mcap` package; without it the test is skipped with a
/// notice (a failure under CI, which installs it).
fn has_pypi_mcap(test: &str) -> bool {
    let has_mcap = Command::new("python3")
        .args(["-c", "import mcap"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !has_mcap {
        // CI installs it (.ci/run): there, a missing reader is a failure, not a skip.
        assert!(
            std::env::var_os("CI").is_none(),
            "CI is set but python3 cannot import mcap: .ci/run must install it"
        );
        eprintln!(
            "SKIPPED {test}: python3 with the `mcap` package not found \
             (python3 -m pip install mcap)"
        );
    }
    has_mcap
}

/// Has the PyPI reader check `file` against what our reader reads of it.
fn check_with_pypi(dir: &std::path::Path, file: &std::path::Path, require_summary: bool) {
    let rec = Recording::open(file).expect("read");
    // Echelon's channels and the Foxglove ones (echelon_recorder::foxglove); a topic on two
    // channels (a stopped recording's `/log`: the seal adds its own) counted once, in sum.
    let mut channels = serde_json::Map::new();
    for c in rec.channels.iter().chain(&rec.foxglove_channels) {
        let before = channels
            .get(&c.topic)
            .and_then(|v| v["count"].as_u64())
            .unwrap_or(0);
        channels.insert(
            c.topic.clone(),
            serde_json::json!({
                "schema_name": c.schema_name,
                "schema_encoding": "jsonschema",
                "message_encoding": "json",
                "count": before + c.messages,
            }),
        );
    }
    assert!(channels.len() >= 10, "{channels:?}");
    let sidecar = dir.join("py.expected.json");
    let expected = serde_json::json!({ "channels": channels, "require_summary": require_summary });
    std::fs::write(&sidecar, expected.to_string()).expect("sidecar");
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/read_with_pypi_mcap.py");
    let out = Command::new("python3")
        .arg(script)
        .arg(file)
        .arg(&sidecar)
        .output()
        .expect("run python3");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    println!("{text}");
    assert!(out.status.success(), "python3 {script} failed:\n{text}");
}

#[test]
fn pypi_mcap_reads_our_recording() {
    if !has_pypi_mcap("pypi_mcap_reads_our_recording") {
        return;
    }
    let dir =
        PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("pypi-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let file = dir.join("py.mcap");
    let scenario = Scenario::builtin("section-3-3").expect("scenario");
    record_simulation(&scenario, 3.0, "py", &file).expect("record");
    check_with_pypi(&dir, &file, true);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A recording whose file could not be written to the end (a full disk): the byte stream is
/// cut in the middle of a chunk, as a failed write leaves it, and the recorder ends it
/// ([`seal_stopped`]). PyPI's default reader (`make_reader(f).iter_messages()`, which refuses a
/// file without a footer) reads every message of its complete chunks, as ours does.
#[test]
fn pypi_mcap_reads_a_recording_that_stopped_early() {
    if !has_pypi_mcap("pypi_mcap_reads_a_recording_that_stopped_early") {
        return;
    }
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("pypi-stopped-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let file = dir.join("py.mcap");
    let scenario = Scenario::builtin("section-3-3").expect("scenario");
    record_simulation(&scenario, 6.0, "py", &file).expect("record");
    let whole = Recording::open(&file).expect("read");
    let bytes = std::fs::read(&file).expect("bytes");
    std::fs::write(&file, &bytes[..bytes.len() * 3 / 5]).expect("cut");
    let stopped = RecordingStopped {
        frame: Some(1000),
        time_s: Some(4.0),
        reason: "py.mcap: No space left on device (os error 28)".into(),
    };
    seal_stopped(&file, &stopped.to_metadata()).expect("sealed");
    let rec = Recording::open(&file).expect("read");
    assert_eq!(rec.stopped_early, Some(stopped));
    assert!(
        !rec.clock.is_empty() && rec.clock.len() < whole.clock.len(),
        "{} of {} frames",
        rec.clock.len(),
        whole.clock.len()
    );
    check_with_pypi(&dir, &file, false);
    let _ = std::fs::remove_dir_all(&dir);
}
