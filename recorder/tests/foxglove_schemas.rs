//! The Foxglove channels of real recordings, validated by an independent checker: Node.js runs
//! `tests/node/validate.cjs`, which checks sampled messages of every kind against the official
//! JSON Schemas of the npm package `@foxglove/schemas` (pinned in `tests/node/package.json`,
//! installed with `npm ci --prefix tests/node`) with Ajv (strict mode), and against the schema
//! the recording registered. The recordings: `record_simulation` of section-4 and cascade-15,
//! and section-4-faults simulated through [`RecordingWriter::write_frame`] with fault events and
//! recorder warnings written into it as the recorder writes them (the single-process simulator
//! applies no faults).
//!
//! Without `node`/`npm` or `tests/node/node_modules`, the validation prints
//! `SKIPPED <test>: <why>` and the test checks only the coverage; under CI (env `CI` set) that is
//! a failure. The layout file `docs/foxglove-layout.json` is checked here too: JSON, and every
//! topic it names exists in a real recording.

mod common;

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;

use echelon_core::faults::{ActionKind, FaultOccurrence, FaultTarget, Phase};
use echelon_core::scenario::Scenario;
use echelon_core::sim::Simulation;
use echelon_messages::FaultEvent;
use echelon_recorder::foxglove::is_foxglove_schema;
use echelon_recorder::foxglove_layout::layout_json;
use echelon_recorder::{Recording, RecordingInfo, RecordingWriter, record_simulation};
use serde_json::{Value, json};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("the repository root")
        .to_path_buf()
}

/// section-4-faults, simulated, with a brain kill and restart, a leader dropout and a recorder
/// warning written into the recording, and f2 removed from the scene once (a deletion).
fn faults_recording(path: &Path) {
    let scenario = Scenario::builtin("section-4-faults").expect("scenario");
    let names: Vec<String> = scenario.vehicles.iter().map(|v| v.name.clone()).collect();
    let mut sim = Simulation::new(&scenario).expect("sim");
    let info = RecordingInfo::with_scenario("fgfaults", &scenario);
    let mut w = RecordingWriter::create(path, &info).expect("create");
    let fault = |frame: u64, action, target: FaultTarget, phase| {
        FaultEvent::of(&FaultOccurrence {
            frame,
            time_s: frame as f64 * 0.02,
            index: Some(0),
            action,
            target,
            phase,
            span_frames: 25,
            value: 0.0,
        })
    };
    let events = [
        fault(
            1000,
            ActionKind::Kill,
            FaultTarget::Brain("f1".into()),
            Phase::Applied,
        ),
        fault(
            1100,
            ActionKind::Kill,
            FaultTarget::Brain("f1".into()),
            Phase::Restarted,
        ),
        fault(
            1250,
            ActionKind::Untracked,
            FaultTarget::Vehicle("leader".into()),
            Phase::Applied,
        ),
        fault(
            1275,
            ActionKind::Untracked,
            FaultTarget::Vehicle("leader".into()),
            Phase::Ended,
        ),
    ];
    let mut result = Ok(());
    sim.run(30.0, |r| {
        if result.is_err() {
            return;
        }
        for e in events.iter().filter(|e| e.frame == r.frame) {
            result = w.write(echelon_messages::topic::FAULT_SOURCE, e);
        }
        if r.frame == 500 {
            let _ = w.warning(
                Some(r.time_s),
                "cannot subscribe to f3/truth (will retry): test",
            );
        }
        if r.frame == 700
            && let Some(f) = w.foxglove()
        {
            f.remove_vehicle("f2");
        }
        if result.is_ok() {
            result = w.write_frame(&names, r);
        }
    });
    result.expect("written");
    w.finish().expect("finished");
}

/// Every `foxglove.*` message of `path`: (topic, schema name, schema text, JSON).
fn foxglove_messages(path: &Path) -> Vec<(String, String, String, Value)> {
    let bytes = std::fs::read(path).expect("read");
    let mut out = Vec::new();
    for m in mcap::MessageStream::new(&bytes).expect("mcap") {
        let m = m.expect("message");
        let Some(schema) = &m.channel.schema else {
            continue;
        };
        if !is_foxglove_schema(&schema.name) {
            continue;
        }
        assert_eq!(schema.encoding, "jsonschema");
        assert_eq!(m.channel.message_encoding, "json");
        let v: Value = serde_json::from_slice(&m.data).expect("JSON");
        out.push((
            m.channel.topic.clone(),
            schema.name.clone(),
            String::from_utf8_lossy(&schema.data).into_owned(),
            v,
        ));
    }
    out
}

/// The kinds a message shows: its schema, each scene primitive list that is not empty, each
/// line type, deletions, each log level.
fn kinds_of(schema: &str, v: &Value) -> BTreeSet<String> {
    let mut k = BTreeSet::new();
    k.insert(schema.to_string());
    if schema == "foxglove.SceneUpdate" {
        for e in v["entities"].as_array().into_iter().flatten() {
            for list in [
                "arrows",
                "cubes",
                "spheres",
                "cylinders",
                "lines",
                "triangles",
                "texts",
                "models",
            ] {
                if e[list].as_array().is_some_and(|a| !a.is_empty()) {
                    k.insert(format!("entity.{list}"));
                }
            }
            for l in e["lines"].as_array().into_iter().flatten() {
                k.insert(format!("line.type{}", l["type"]));
            }
        }
        if v["deletions"].as_array().is_some_and(|a| !a.is_empty()) {
            k.insert("deletions".into());
        }
    }
    if schema == "foxglove.Log" {
        k.insert(format!("log.level{}", v["level"]));
    }
    k
}

/// Samples: every log, every message that shows a kind not seen before, and every 25th of each
/// topic.
fn sample(
    msgs: &[(String, String, String, Value)],
    out: &mut Vec<Value>,
    seen: &mut BTreeSet<String>,
) {
    let mut per_topic: BTreeMap<&str, usize> = BTreeMap::new();
    for (topic, schema_name, schema, v) in msgs {
        let n = per_topic.entry(topic).or_insert(0);
        let kinds = kinds_of(schema_name, v);
        let new = kinds.iter().any(|k| !seen.contains(k));
        if new || schema_name == "foxglove.Log" || n.is_multiple_of(25) {
            seen.extend(kinds);
            out.push(json!({
                "topic": topic, "schema_name": schema_name, "schema": schema, "message": v,
            }));
        }
        *n += 1;
    }
}

/// Why the Node.js validator cannot run (`None`: it can).
fn missing_node(dir: &Path) -> Option<String> {
    for tool in ["node", "npm"] {
        match Command::new(tool).arg("--version").output() {
            Ok(o) if o.status.success() => {}
            Ok(o) => return Some(format!("{tool} --version failed: {}", o.status)),
            Err(e) => return Some(format!("cannot run {tool}: {e}")),
        }
    }
    for package in ["@foxglove/schemas", "ajv"] {
        if !dir.join("node_modules").join(package).is_dir() {
            return Some(format!(
                "{} is not installed (npm ci --prefix tests/node)",
                dir.join("node_modules").join(package).display()
            ));
        }
    }
    None
}

#[test]
fn foxglove_messages_of_real_recordings_are_valid_under_the_official_schemas() {
    let dir = common::temp_dir("fgschemas");
    let mut samples = Vec::new();
    let mut seen = BTreeSet::new();
    let mut topics = BTreeSet::new();
    for name in ["section-4", "cascade-15"] {
        let path = dir.join(format!("{name}.mcap"));
        let scenario = Scenario::builtin(name).expect("scenario");
        record_simulation(&scenario, 30.0, "fg", &path).expect("recorded");
        let msgs = foxglove_messages(&path);
        topics.extend(msgs.iter().map(|m| m.0.clone()));
        sample(&msgs, &mut samples, &mut seen);
        // Echelon's own view of the file is untouched: no undecodable message, the Foxglove
        // channels listed apart.
        let rec = Recording::open(&path).expect("opens");
        assert_eq!(rec.undecodable, 0);
        assert!(
            rec.channels
                .iter()
                .all(|c| !is_foxglove_schema(&c.schema_name))
        );
        assert!(
            rec.foxglove_channels.len() >= 4,
            "{:?}",
            rec.foxglove_channels
        );
    }
    let path = dir.join("faults.mcap");
    faults_recording(&path);
    let msgs = foxglove_messages(&path);
    sample(&msgs, &mut samples, &mut seen);
    let logs: Vec<&Value> = msgs
        .iter()
        .filter(|m| m.0 == "/log")
        .map(|m| &m.3)
        .collect();
    assert!(
        logs.iter().any(|l| l["name"] == "recorder"),
        "the recorder's warning is logged"
    );
    assert_eq!(
        logs.iter()
            .filter(|l| l["message"].as_str().is_some_and(|m| m.contains("fault 0")))
            .count(),
        4,
        "one log per fault event: {logs:?}"
    );

    // Every kind we emit was sampled (a check that passes on no data is a defect).
    for kind in [
        "foxglove.FrameTransforms",
        "foxglove.SceneUpdate",
        "foxglove.PosesInFrame",
        "foxglove.Log",
        "entity.arrows",
        "entity.cubes",
        "entity.spheres",
        "entity.cylinders",
        "entity.lines",
        "entity.texts",
        "line.type0",
        "line.type2",
        "deletions",
        "log.level2",
        "log.level3",
        "log.level4",
    ] {
        assert!(seen.contains(kind), "{kind} not sampled: {seen:?}");
    }
    for t in [
        "/tf",
        "/scene",
        "/log",
        "/f1/reference_path",
        "/f2/reference_path",
    ] {
        assert!(topics.contains(t), "{t}: {topics:?}");
    }

    let node_dir = repo().join("tests/node");
    if let Some(why) = missing_node(&node_dir) {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI is set but {why} (.ci/run runs npm ci --prefix tests/node)"
        );
        eprintln!("SKIPPED foxglove schema validation: {why}");
        let _ = std::fs::remove_dir_all(&dir);
        return;
    }
    let file = dir.join("samples.json");
    std::fs::write(&file, serde_json::to_vec(&samples).expect("JSON")).expect("write");
    let out = Command::new("node")
        .arg(node_dir.join("validate.cjs"))
        .arg(&file)
        .output()
        .expect("node runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let _ = std::fs::remove_dir_all(&dir);
    assert!(
        out.status.success(),
        "validate.cjs: {}\n{stdout}\n{stderr}",
        out.status
    );
    assert!(
        stdout.contains(&format!("all {} valid", samples.len())),
        "{stdout}"
    );
    eprintln!("{stdout}");
}

/// The topic of a Foxglove message path: `"section-4/f1/status".formation_error_m` (a quoted
/// topic: it has a `-`) or `/tf.transforms`.
fn path_topic(path: &str) -> String {
    match path.strip_prefix('"') {
        Some(rest) => rest.split('"').next().unwrap_or("").to_string(),
        None => path.split('.').next().unwrap_or("").to_string(),
    }
}

/// The layout's topics (the 3D panel's topic settings, the Log panel's topic, and each plot
/// series' message path) all exist in a recording of `scenario` flown as swarm `swarm`.
fn check_layout_topics(layout_text: &str, swarm: &str, scenario: &Scenario) {
    let layout: Value = serde_json::from_str(layout_text).expect("the layout is JSON");
    let config = layout["configById"].as_object().expect("configById");
    assert!(layout["layout"].is_object(), "a layout tree");
    let mut topics = BTreeSet::new();
    for (id, panel) in config {
        if let Some(t) = panel["topics"].as_object() {
            topics.extend(t.keys().cloned());
        }
        if let Some(t) = panel["topicToRender"].as_str() {
            topics.insert(t.to_string());
        }
        for p in panel["paths"].as_array().into_iter().flatten() {
            let path = p["value"]
                .as_str()
                .unwrap_or_else(|| panic!("{id}: a plot path"));
            topics.insert(path_topic(path));
        }
    }
    // /tf, /scene, /log, a reference path and a tracking series per vehicle, and a formation
    // and e_z series per follower.
    let followers = scenario
        .vehicles
        .iter()
        .filter(|v| v.leader.is_some())
        .count();
    assert_eq!(
        topics.len(),
        3 + 2 * scenario.vehicles.len() + followers,
        "{topics:?}"
    );
    let dir = common::temp_dir(&format!("fglayout-{swarm}"));
    let path = dir.join(format!("{}.mcap", scenario.name));
    record_simulation(scenario, 2.0, swarm, &path).expect("recorded");
    let bytes = std::fs::read(&path).expect("read");
    let _ = std::fs::remove_dir_all(&dir);
    let summary = mcap::Summary::read(&bytes)
        .expect("summary")
        .expect("summary");
    let recorded: BTreeSet<String> = summary.channels.values().map(|c| c.topic.clone()).collect();
    for t in &topics {
        assert!(
            recorded.contains(t),
            "the layout names {t}, not in {recorded:?}"
        );
    }
    // The 3D panel shows the transforms and the scene, from the display frame.
    let three_d = config
        .iter()
        .find(|(k, _)| k.starts_with("3D!"))
        .map(|(_, v)| v)
        .expect("a 3D panel");
    assert_eq!(three_d["followTf"], "world");
    assert_eq!(three_d["topics"]["/scene"]["visible"], true);
    assert!(
        config.keys().any(|k| k.starts_with("RosOut!")),
        "a Log panel"
    );
}

#[test]
fn the_committed_foxglove_layout_is_the_generated_one_for_section_4() {
    let path = repo().join("docs/foxglove-layout.json");
    let scenario = Scenario::builtin("section-4").expect("scenario");
    let generated = layout_json("section-4", &scenario);
    if std::env::var_os("ECHELON_BLESS").is_some() {
        std::fs::write(&path, &generated).expect("bless");
    }
    let text = std::fs::read_to_string(&path).expect("layout");
    assert_eq!(
        text, generated,
        "docs/foxglove-layout.json differs from layout_json(\"section-4\", section-4): \
         ECHELON_BLESS=1 cargo test -p echelon-recorder --test foxglove_schemas layout"
    );
    check_layout_topics(&text, "section-4", &scenario);
}

#[test]
fn a_generated_layout_names_only_topics_its_recording_has() {
    let scenario = Scenario::builtin("cascade-15").expect("scenario");
    check_layout_topics(
        &layout_json("cascade-run-7", &scenario),
        "cascade-run-7",
        &scenario,
    );
}

/// The README's figure: the Foxglove channels are about a fifth of a 60 s `section-4` recording
/// (measured 19.4 %: 6.6 MB with them, 5.3 MB without; bound 15-25 %).
#[test]
fn the_foxglove_channels_are_about_a_fifth_of_a_recording() {
    let scenario = Scenario::builtin("section-4").expect("scenario");
    let names: Vec<String> = scenario.vehicles.iter().map(|v| v.name.clone()).collect();
    let dir = common::temp_dir("fgsize");
    let size = |foxglove: bool| -> u64 {
        let path = dir.join(format!("size-{foxglove}.mcap"));
        let mut info = RecordingInfo::with_scenario("section-4", &scenario);
        if !foxglove {
            info.foxglove = None;
        }
        let mut w = RecordingWriter::create(&path, &info).expect("writer");
        let mut sim = Simulation::new(&scenario).expect("simulation");
        sim.run(60.0, |r| w.write_frame(&names, r).expect("written"));
        let stats = w.finish().expect("finished");
        assert_eq!(stats.foxglove_messages > 0, foxglove);
        std::fs::metadata(&path).expect("size").len()
    };
    let with = size(true);
    let without = size(false);
    let _ = std::fs::remove_dir_all(&dir);
    let share = (with - without) as f64 / with as f64;
    assert!(
        (0.15..=0.25).contains(&share),
        "the Foxglove channels are {:.1} % of the file ({with} bytes with, {without} without)",
        100.0 * share
    );
}
