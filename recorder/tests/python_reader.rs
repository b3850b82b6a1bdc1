//! Interoperability: a recording made by the writer is read by the PyPI `mcap` package
//! (`recorder/tests/read_with_pypi_mcap.py`), which checks topics, schema names and
//! encodings and message counts against a JSON sidecar written here.
//! Skipped, with a notice, when `python3 -c "import mcap"` fails
//! (install with `python3 -m pip install mcap`).

use std::path::PathBuf;
use std::process::Command;

use echelon_core::scenario::Scenario;
use echelon_recorder::{Recording, record_simulation};

#[test]
fn pypi_mcap_reads_our_recording() {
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
            "SKIPPED pypi_mcap_reads_our_recording: python3 with the `mcap` package not found \
             (python3 -m pip install mcap)"
        );
        return;
    }
    let dir =
        PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("pypi-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let file = dir.join("py.mcap");
    let scenario = Scenario::builtin("section-3-3").expect("scenario");
    record_simulation(&scenario, 3.0, "py", &file).expect("record");
    let rec = Recording::open(&file).expect("read");
    let channels: serde_json::Map<String, serde_json::Value> = rec
        .channels
        .iter()
        .map(|c| {
            (
                c.topic.clone(),
                serde_json::json!({
                    "schema_name": c.schema_name,
                    "schema_encoding": "jsonschema",
                    "message_encoding": "json",
                    "count": c.messages,
                }),
            )
        })
        .collect();
    assert!(channels.len() >= 10, "{channels:?}");
    let sidecar = dir.join("py.expected.json");
    let expected = serde_json::json!({ "channels": channels, "require_summary": true });
    std::fs::write(&sidecar, expected.to_string()).expect("sidecar");
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/read_with_pypi_mcap.py");
    let out = Command::new("python3")
        .arg(script)
        .arg(&file)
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
    let _ = std::fs::remove_dir_all(&dir);
}
