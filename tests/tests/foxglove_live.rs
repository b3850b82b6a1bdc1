//! The live Foxglove server (`echelon-foxglove`) against Foxglove's own WebSocket client
//! (`tests/node/foxglove_client.mjs`: `@foxglove/ws-protocol`'s FoxgloveClient over `ws`,
//! pinned in `tests/node/package.json`, installed with `npm ci --prefix tests/node`), and its
//! killing leaving a flight untouched.
//!
//! Without `node` or `tests/node/node_modules`, the client test prints `SKIPPED <test>: <why>`
//! and passes; under CI (env `CI` set, where `.ci/run` installs them) it fails.

use echelon_bus::{Bus, Role, TopicKind, claim_holder_in, remove_namespace_in};
use echelon_messages::{Command, FaultEvent, Pose, Reference, Status, Tick, Truth};
use echelon_recorder::Recording;
use echelon_recorder::codec::{Payload, schema_name};
use echelon_recorder::foxglove::{
    FRAME_TRANSFORMS, LOG, POSES_IN_FRAME, SCENE_UPDATE, reference_path_topic, schema_text,
};
use echelon_tests::{TempDir, bin_dir, echelon_run, echelon_start, unique_swarm};
use std::path::{Path, PathBuf};
use std::process::{Child, Command as Process, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// The repository's root (the tests crate is `<root>/tests`).
fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("the repository root")
        .to_path_buf()
}

/// Why the Node client cannot run (`None`: it can).
fn missing_node() -> Option<String> {
    match Process::new("node").arg("--version").output() {
        Err(e) => return Some(format!("cannot run node: {e}")),
        Ok(o) if !o.status.success() => return Some("node --version failed".into()),
        Ok(_) => {}
    }
    let modules = repo().join("tests/node/node_modules/@foxglove/ws-protocol");
    if !modules.is_dir() {
        return Some(format!(
            "{} is missing (npm ci --prefix tests/node)",
            modules.display()
        ));
    }
    None
}

/// Whether the Node client can run; if not, says `SKIPPED <test>: <why>` (a failure under CI,
/// where `.ci/run` installs it).
fn node_or_skip(test: &str) -> bool {
    let Some(why) = missing_node() else {
        return true;
    };
    echelon_tests::skip_outside_ci(test, &why, ".ci/run runs npm ci --prefix tests/node");
    false
}

/// Processes started by one test, all with the test's own `ECHELON_IOX_ROOT`: dropped, SIGTERM
/// to those still running, SIGKILL after 2 s, every one reaped, the swarm's namespace removed,
/// and (when the test panics) every log printed.
struct Procs {
    swarm: String,
    root: TempDir,
    dir: TempDir,
    procs: Vec<(String, Child, PathBuf, Option<ExitStatus>)>,
}

impl Procs {
    fn new(tag: &str) -> Self {
        bin_dir();
        Self {
            swarm: unique_swarm(tag),
            // Short: iceoryx2's socket paths live under it.
            root: TempDir::new("fgi"),
            dir: TempDir::new(tag),
            procs: Vec::new(),
        }
    }

    /// Starts `program` (a workspace binary unless `node`) with `args`; output into its log.
    fn start(&mut self, label: &str, program: &str, args: &[&str]) -> usize {
        let log = self.dir.path().join(format!("{label}.log"));
        let file = std::fs::File::create(&log).expect("log file");
        let bin = if program == "node" {
            PathBuf::from("node")
        } else {
            bin_dir().join(program)
        };
        let child = Process::new(&bin)
            .args(args)
            .env("ECHELON_IOX_ROOT", self.root.path())
            .current_dir(repo())
            .stdin(Stdio::null())
            .stdout(file.try_clone().expect("log"))
            .stderr(file)
            .spawn()
            .unwrap_or_else(|e| panic!("starting {program}: {e}"));
        self.procs.push((label.to_string(), child, log, None));
        self.procs.len() - 1
    }

    /// Starts a swarm binary flying section-4 in lockstep in this test's swarm, with `extra`.
    fn lockstep(&mut self, label: &str, program: &str, extra: &[&str]) -> usize {
        let swarm = self.swarm.clone();
        let mut args = vec![
            "--swarm",
            swarm.as_str(),
            "--scenario",
            "section-4",
            "--clock",
            "lockstep",
        ];
        args.extend_from_slice(extra);
        self.start(label, program, &args)
    }

    fn log(&self, i: usize) -> String {
        std::fs::read_to_string(&self.procs[i].2).unwrap_or_default()
    }

    /// Waits up to `timeout` for process `i` to exit.
    fn wait(&mut self, i: usize, timeout: Duration) -> Option<ExitStatus> {
        let deadline = Instant::now() + timeout;
        loop {
            let p = &mut self.procs[i];
            if p.3.is_none() {
                p.3 = p.1.try_wait().ok().flatten();
            }
            if p.3.is_some() || Instant::now() > deadline {
                return p.3;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Waits (generously) until process `i`'s log holds `text`; panics if it exits first.
    fn wait_for(&mut self, i: usize, text: &str) {
        let deadline = Instant::now() + Duration::from_secs(60);
        while !self.log(i).contains(text) {
            if let Some(s) = self.wait(i, Duration::from_millis(20)) {
                panic!("{} exited ({s}) before saying {text:?}", self.procs[i].0);
            }
            assert!(Instant::now() < deadline, "no {text:?} in 60 s");
        }
    }

    fn terminate(&mut self, i: usize) -> Option<ExitStatus> {
        if self.procs[i].3.is_none() {
            // SAFETY: kill(2) on our own child, not yet reaped.
            unsafe {
                libc::kill(self.procs[i].1.id() as i32, libc::SIGTERM);
            }
        }
        self.wait(i, Duration::from_secs(20))
    }
}

impl Drop for Procs {
    fn drop(&mut self) {
        for i in 0..self.procs.len() {
            if self.procs[i].3.is_none() {
                // SAFETY: kill(2) on our own child, not yet reaped.
                unsafe {
                    libc::kill(self.procs[i].1.id() as i32, libc::SIGTERM);
                }
            }
        }
        for i in 0..self.procs.len() {
            if self.wait(i, Duration::from_secs(2)).is_none() {
                let p = &mut self.procs[i];
                let _ = p.1.kill();
                p.3 = p.1.wait().ok();
            }
        }
        if std::thread::panicking() {
            for (i, p) in self.procs.iter().enumerate() {
                eprintln!("--- {}: {:?}\n{}", p.0, p.3, self.log(i));
            }
        }
        let _ = remove_namespace_in(self.root.path(), &self.swarm);
    }
}

/// A free TCP port on 127.0.0.1 (bound, then released).
fn free_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").expect("a free port");
    l.local_addr().expect("its address").port()
}

/// Whether `json`, decoded as `T`, is one of `recorded` exactly (every field, stamps included).
fn recorded<T: Payload + PartialEq>(json: &str, recorded: &[T]) -> bool {
    let m = T::from_json(json.as_bytes()).unwrap_or_else(|e| panic!("{json}: {e}"));
    recorded.contains(&m)
}

/// A lockstep Section 4 swarm started by hand with the recorder and the server as observers of
/// the clock; Foxglove's client connects, sees every topic advertised with its schema, subscribes
/// to all, and every message it decodes is, field for field, one the recording holds; the clock
/// reaches it without a gap; the server dropped nothing.
#[test]
fn foxglove_client_sees_every_topic_and_the_values_the_bus_carried() {
    if !node_or_skip("foxglove_client_sees_every_topic_and_the_values_the_bus_carried") {
        return;
    }
    let mut p = Procs::new("fglive");
    let swarm = p.swarm.clone();
    let vehicles = ["leader", "f1", "f2"];
    // The clock waits for both observers (without a timeout), and for the three plants.
    let mocap = p.lockstep(
        "mocap",
        "mocap-emulator",
        &[
            "--expect",
            "3",
            "--frames",
            "400",
            "--observers",
            "foxglove,recorder",
            "--patient-observers",
            "foxglove,recorder",
        ],
    );
    let base = p.root.path().to_path_buf();
    let deadline = Instant::now() + Duration::from_secs(60);
    while claim_holder_in(&base, &swarm, &Role::Mocap)
        .ok()
        .flatten()
        .is_none()
    {
        assert!(
            Instant::now() < deadline,
            "the mocap did not take its claim"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    // The recorder opens every vehicle's topics of the scenario at once: the server finds them.
    let mcap = p.dir.path().join("recording.mcap");
    let mcap_arg = mcap.display().to_string();
    let recorder = p.start(
        "recorder",
        "echelon-recorder",
        &[
            "--swarm",
            &swarm,
            "--out",
            &mcap_arg,
            "--scenario",
            "section-4",
            "--observer-name",
            "recorder",
        ],
    );
    p.wait_for(recorder, "recording swarm");
    let port = free_port();
    let listen = format!("127.0.0.1:{port}");
    let server = p.start(
        "server",
        "echelon-foxglove",
        &[
            "--swarm",
            &swarm,
            "--listen",
            &listen,
            "--observer",
            "--scenario",
            "section-4",
        ],
    );
    p.wait_for(
        server,
        &format!("serving swarm {swarm} on ws://{listen} (17 topics)"),
    );

    // Bad input, while a swarm runs: an address in use, a bad address, an unknown swarm.
    let refused = |args: &[&str]| {
        let o = Process::new(bin_dir().join("echelon-foxglove"))
            .args(args)
            .env("ECHELON_IOX_ROOT", &base)
            .output()
            .expect("echelon-foxglove");
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stderr).to_string(),
        )
    };
    let (code, err) = refused(&["--swarm", &swarm, "--listen", &listen]);
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains(&format!("--listen {listen}: cannot listen")),
        "{err}"
    );
    let (code, err) = refused(&["--swarm", &swarm, "--listen", "localhost"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("--listen \"localhost\": not an address"),
        "{err}"
    );
    let (code, err) = refused(&["--swarm", "nosuchswarm", "--listen", "127.0.0.1:0"]);
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("--swarm nosuchswarm: no such swarm is running"),
        "{err}"
    );
    let (code, err) = refused(&["--swarm", &swarm, "--listen", "127.0.0.1:0", "--observer"]);
    assert_eq!(code, Some(3), "a second observer 'foxglove': {err}");
    assert!(!err.contains("panicked"), "{err}");

    let out = p.dir.path().join("client.json");
    let out_arg = out.display().to_string();
    let url = format!("ws://{listen}");
    let client = p.start(
        "client",
        "node",
        &[
            "tests/node/foxglove_client.mjs",
            "--url",
            &url,
            "--out",
            &out_arg,
            "--until-frame",
            "350",
        ],
    );
    // Every topic exists already (the recorder made them): all advertised at once.
    let clock_topic = format!("{swarm}/mocap/frame");
    p.wait_for(client, &format!("subscribed {clock_topic}"));
    for v in vehicles {
        p.wait_for(client, &format!("subscribed {swarm}/{v}/truth"));
    }
    for v in vehicles {
        p.lockstep(&format!("plant-{v}"), "plant-proc", &["--vehicle", v]);
    }
    p.lockstep("leader", "leader-proc", &["--vehicle", "leader"]);
    p.lockstep("f1", "follower-proc", &["--vehicle", "f1"]);
    p.lockstep("f2", "follower-proc", &["--vehicle", "f2"]);
    let st = p.wait(client, Duration::from_secs(180));
    assert!(
        st.is_some_and(|s| s.success()),
        "the client: {st:?}\n{}",
        p.log(client)
    );
    let st = p.wait(mocap, Duration::from_secs(180));
    assert!(st.is_some_and(|s| s.success()), "the mocap: {st:?}");
    assert!(p.terminate(recorder).is_some_and(|s| s.success()));
    assert!(
        p.terminate(server).is_some_and(|s| s.success()),
        "the server on SIGTERM"
    );
    let server_log = p.log(server);
    assert!(
        server_log.contains(" 0 dropped (bridge queue full)"),
        "{server_log}"
    );

    let rec = Recording::open(&mcap).expect("the recording");
    let got: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).expect("the client's file"))
            .expect("the client's JSON");
    let all_channels = got["channels"].as_array().expect("channels");
    // The server took a subscription to every channel the client saw. The SDK 0.30.3 can
    // refuse a subscription to a channel made while a client is connected (it advertises the
    // channel before it records it); the client then asks again (`resubscribed`).
    let subscriptions: usize = server_log
        .split("client 1: ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no subscription count: {server_log}"));
    assert_eq!(
        subscriptions,
        all_channels.len(),
        "{server_log}\nthe client resubscribed {} times; its channels: {:?}",
        got["resubscribed"],
        all_channels.iter().map(|c| &c["topic"]).collect::<Vec<_>>()
    );
    // The scene channels, as a recording has them (/tf, /scene, /log, reference paths).
    let (scene_channels, channels): (Vec<&serde_json::Value>, Vec<&serde_json::Value>) =
        all_channels
            .iter()
            .partition(|c| c["topic"].as_str().is_some_and(|t| t.starts_with('/')));
    let mut scene_expected = vec![
        ("/tf".to_string(), FRAME_TRANSFORMS),
        ("/scene".to_string(), SCENE_UPDATE),
        ("/log".to_string(), LOG),
    ];
    for v in vehicles {
        scene_expected.push((reference_path_topic(v), POSES_IN_FRAME));
    }
    assert_eq!(
        scene_channels.len(),
        scene_expected.len(),
        "{scene_channels:?}"
    );
    for (topic, name) in &scene_expected {
        let c = scene_channels
            .iter()
            .find(|c| c["topic"] == *topic)
            .unwrap_or_else(|| panic!("{topic} not advertised: {scene_channels:?}"));
        assert_eq!(c["encoding"], "json", "{topic}");
        assert_eq!(c["schemaEncoding"], "jsonschema", "{topic}");
        assert_eq!(c["schemaName"], *name, "{topic}");
        assert_eq!(c["schema"].as_str(), schema_text(name), "{topic}");
    }
    // Every topic advertised, as a recording's channel.
    let mut expected: Vec<(String, TopicKind)> = vec![
        (clock_topic.clone(), TopicKind::Frame),
        (format!("{swarm}/faults/fault"), TopicKind::Fault),
    ];
    for v in vehicles {
        for k in [
            TopicKind::Truth,
            TopicKind::Pose,
            TopicKind::Cmd,
            TopicKind::Reference,
            TopicKind::Status,
        ] {
            expected.push((format!("{swarm}/{v}/{k}"), k));
        }
    }
    assert_eq!(channels.len(), expected.len(), "{channels:?}");
    for (topic, kind) in &expected {
        let c = channels
            .iter()
            .find(|c| c["topic"] == *topic)
            .unwrap_or_else(|| panic!("{topic} not advertised"));
        assert_eq!(c["encoding"], "json", "{topic}");
        assert_eq!(c["schemaEncoding"], "jsonschema", "{topic}");
        assert_eq!(c["schemaName"], schema_name(*kind), "{topic}");
        let schema: serde_json::Value =
            serde_json::from_str(c["schema"].as_str().expect("schema text")).expect("schema");
        assert_eq!(
            schema,
            echelon_recorder::codec::json_schema(*kind),
            "{topic}"
        );
    }
    // Every message decoded is one the bus carried (the recording holds it, field for field).
    let messages = got["messages"].as_array().expect("messages");
    let mut per_topic = std::collections::BTreeMap::<String, usize>::new();
    let mut frames = Vec::new();
    let mut transforms_checked = 0usize;
    let mut states_logged = 0usize;
    for m in messages {
        let topic = m["topic"].as_str().expect("topic");
        let json = m["json"].as_str().expect("json");
        if topic.starts_with('/') {
            let v: serde_json::Value = serde_json::from_str(json).expect("scene JSON");
            if topic == "/tf" {
                // Each vehicle's transform is its plant's truth of that time (the bus's values).
                for tf in v["transforms"].as_array().expect("transforms") {
                    let child = tf["child_frame_id"].as_str().expect("child");
                    if child == "ned" {
                        continue;
                    }
                    let stamp = &tf["timestamp"];
                    let t_ns = stamp["sec"].as_u64().expect("sec") * 1_000_000_000
                        + stamp["nsec"].as_u64().expect("nsec");
                    let truth = rec.vehicles[child]
                        .truth
                        .iter()
                        .find(|t| (t.time_s * 1e9).round() as u64 == t_ns)
                        .unwrap_or_else(|| panic!("{child}: no truth at {t_ns} ns"));
                    let tr = &tf["translation"];
                    assert_eq!(
                        [tr["x"].as_f64(), tr["y"].as_f64(), tr["z"].as_f64()],
                        truth.position_ned_m.map(Some),
                        "{child} at {t_ns} ns"
                    );
                    let q = &tf["rotation"];
                    assert_eq!(
                        [
                            q["w"].as_f64(),
                            q["x"].as_f64(),
                            q["y"].as_f64(),
                            q["z"].as_f64()
                        ],
                        truth.attitude_wxyz.map(Some),
                        "{child} at {t_ns} ns"
                    );
                    transforms_checked += 1;
                }
            } else if topic == "/log" && v["name"].as_str().is_some_and(|n| vehicles.contains(&n)) {
                states_logged += 1;
            }
            *per_topic.entry(topic.to_string()).or_default() += 1;
            continue;
        }
        let (_, rest) = topic.split_once('/').expect("swarm/vehicle/kind");
        let (vehicle, kind) = rest.split_once('/').expect("vehicle/kind");
        let ok = match kind {
            "frame" => {
                let t = Tick::from_json(json.as_bytes()).expect("tick");
                frames.push(t.frame);
                assert_eq!(
                    m["logTime"].as_str(),
                    Some(((t.time_s * 1e9).round() as u64).to_string().as_str()),
                    "log time = sim time"
                );
                recorded(json, &rec.clock)
            }
            "fault" => recorded::<FaultEvent>(json, &rec.faults),
            _ => {
                let track = &rec.vehicles[vehicle];
                match kind {
                    "truth" => recorded::<Truth>(json, &track.truth),
                    "pose" => recorded::<Pose>(json, &track.pose),
                    "cmd" => recorded::<Command>(json, &track.cmd),
                    "reference" => recorded::<Reference>(json, &track.reference),
                    "status" => recorded::<Status>(json, &track.status),
                    other => panic!("unknown kind {other}"),
                }
            }
        };
        assert!(ok, "{topic}: {json} is not in the recording");
        *per_topic.entry(topic.to_string()).or_default() += 1;
    }
    // The clock, from the client's first frame to 350, without a gap; every vehicle's truth,
    // pose and status received.
    let first = *frames.first().expect("clock messages");
    assert_eq!(frames, (first..=350).collect::<Vec<u64>>());
    for v in vehicles {
        for k in ["truth", "pose", "cmd", "status"] {
            let n = per_topic
                .get(&format!("{swarm}/{v}/{k}"))
                .copied()
                .unwrap_or(0);
            assert!(n > 0, "no {v}/{k} message received: {per_topic:?}");
        }
    }
    // The scene flowed: transforms of every vehicle checked against the truths, scenes,
    // reference paths, and the brains' states on /log.
    assert!(
        transforms_checked >= 3 * 300,
        "{transforms_checked} transforms checked: {per_topic:?}"
    );
    for (topic, _) in &scene_expected {
        assert!(
            per_topic.get(topic).copied().unwrap_or(0) > 0,
            "no {topic} message received: {per_topic:?}"
        );
    }
    assert!(
        states_logged >= 3,
        "{states_logged} formation logs: {per_topic:?}"
    );
    eprintln!(
        "foxglove_live: {} messages compared with the recording ({transforms_checked} transforms \
         against the truths), clock frames {first}..=350",
        messages.len()
    );
}

/// The children of `pid` (every thread's).
fn children(pid: u32) -> Vec<u32> {
    let mut out = Vec::new();
    if let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) {
        for t in tasks.flatten() {
            if let Ok(s) = std::fs::read_to_string(t.path().join("children")) {
                out.extend(s.split_whitespace().filter_map(|p| p.parse::<u32>().ok()));
            }
        }
    }
    out
}

/// A lockstep run with the server beside it (no observer): the server SIGKILLed mid-flight (after
/// frame 100, the launcher says it exited), the run's summary is byte for byte that of the same
/// run without it.
#[test]
fn killing_the_server_mid_flight_leaves_the_flight_untouched() {
    let args = [
        "section-4",
        "--clock",
        "lockstep",
        "--duration-s",
        "40",
        "--seed",
        "11",
    ];
    let mut with: Vec<&str> = args.to_vec();
    with.extend(["--foxglove", "127.0.0.1:0"]);
    let launch = echelon_start("fgkill", &with);
    let deadline = Instant::now() + Duration::from_secs(60);
    let server = loop {
        let found = children(launch.pid()).into_iter().find(|c| {
            std::fs::read_to_string(format!("/proc/{c}/comm"))
                .is_ok_and(|n| n.trim() == "echelon-foxglov")
        });
        if let Some(pid) = found {
            break pid;
        }
        assert!(
            Instant::now() < deadline,
            "no echelon-foxglove under the launcher"
        );
        std::thread::sleep(Duration::from_millis(5));
    };
    {
        // Mid-flight: once the clock passed frame 100.
        let bus = Bus::open(&launch.swarm, "test-fgkill").expect("bus");
        let mut clock = bus
            .subscriber::<Tick>("mocap", TopicKind::Frame)
            .expect("clock");
        let mut frame = 0;
        while frame < 100 {
            clock.drain(|t| frame = frame.max(t.frame));
            assert!(
                Instant::now() < deadline,
                "the clock did not reach frame 100"
            );
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    // SAFETY: kill(2) on the launcher's child, found above; the launcher reaps it.
    unsafe {
        libc::kill(server as i32, libc::SIGKILL);
    }
    // The run's Foxglove layout names this swarm's topics (echelon run writes it at the start).
    let layout = std::fs::read_to_string(launch.run_dir().join("foxglove-layout.json"))
        .expect("the run's foxglove-layout.json");
    for v in ["leader", "f1", "f2"] {
        assert!(
            layout.contains(&format!("\\\"{}/{v}/status\\\"", launch.swarm)),
            "{layout}"
        );
    }
    let killed = launch.finish();
    let stderr = String::from_utf8_lossy(&killed.output.stderr);
    assert!(
        stderr.contains(&format!(
            "the Foxglove server (pid {server}) exited: signal: 9"
        )),
        "the launcher did not see the server die mid-flight:\n{stderr}"
    );
    let alone = echelon_run("fgalone", &args);
    assert_eq!(killed.summary_json, alone.summary_json);
    assert!(!killed.summary.vehicles.is_empty());
}

/// A client that stops reading (SIGSTOP, its socket left open) does not slow the swarm, even
/// with the server in the lockstep barrier: the clock waits for the server without a timeout
/// (a patient observer), and 1500 frames (about 25 000 messages on the client's 17
/// subscriptions, more than its backlog of 16384) still fly to the end; the server then stops
/// cleanly on SIGTERM with its counts.
#[test]
fn a_stalled_client_does_not_slow_a_lockstep_swarm_with_the_server_in_its_barrier() {
    if !node_or_skip("a_stalled_client_does_not_slow_a_lockstep_swarm") {
        return;
    }
    let mut p = Procs::new("fgstall");
    let swarm = p.swarm.clone();
    let mocap = p.lockstep(
        "mocap",
        "mocap-emulator",
        &[
            "--expect",
            "3",
            "--frames",
            "1500",
            "--observers",
            "foxglove,recorder",
            "--patient-observers",
            "foxglove,recorder",
        ],
    );
    let base = p.root.path().to_path_buf();
    let deadline = Instant::now() + Duration::from_secs(60);
    while claim_holder_in(&base, &swarm, &Role::Mocap)
        .ok()
        .flatten()
        .is_none()
    {
        assert!(
            Instant::now() < deadline,
            "the mocap did not take its claim"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    // The recorder makes every vehicle's topics at once: the client subscribes to all 17.
    let mcap = p.dir.path().join("recording.mcap").display().to_string();
    let recorder = p.start(
        "recorder",
        "echelon-recorder",
        &[
            "--swarm",
            &swarm,
            "--out",
            &mcap,
            "--scenario",
            "section-4",
            "--observer-name",
            "recorder",
        ],
    );
    p.wait_for(recorder, "recording swarm");
    let listen = format!("127.0.0.1:{}", free_port());
    let server = p.start(
        "server",
        "echelon-foxglove",
        &["--swarm", &swarm, "--listen", &listen, "--observer"],
    );
    p.wait_for(server, &format!("serving swarm {swarm} on ws://{listen}"));
    let out = p.dir.path().join("client.json");
    let out_arg = out.display().to_string();
    let url = format!("ws://{listen}");
    let client = p.start(
        "client",
        "node",
        &[
            "tests/node/foxglove_client.mjs",
            "--url",
            &url,
            "--out",
            &out_arg,
            "--until-frame",
            "1499",
        ],
    );
    p.wait_for(client, &format!("subscribed {swarm}/mocap/frame"));
    for v in ["leader", "f1", "f2"] {
        p.wait_for(client, &format!("subscribed {swarm}/{v}/status"));
    }
    // Its subscriptions reach the server before it stops reading.
    std::thread::sleep(Duration::from_millis(500));
    // SAFETY: kill(2) on our own child, not yet reaped; continued below and reaped by Procs.
    unsafe {
        libc::kill(p.procs[client].1.id() as i32, libc::SIGSTOP);
    }
    for v in ["leader", "f1", "f2"] {
        p.lockstep(&format!("plant-{v}"), "plant-proc", &["--vehicle", v]);
    }
    p.lockstep("leader", "leader-proc", &["--vehicle", "leader"]);
    p.lockstep("f1", "follower-proc", &["--vehicle", "f1"]);
    p.lockstep("f2", "follower-proc", &["--vehicle", "f2"]);
    let st = p.wait(mocap, Duration::from_secs(300));
    // SAFETY: as above.
    unsafe {
        libc::kill(p.procs[client].1.id() as i32, libc::SIGCONT);
    }
    assert!(
        st.is_some_and(|s| s.success()),
        "the mocap did not fly its 1500 frames with the client stalled: {st:?}\n{}",
        p.log(mocap)
    );
    assert!(
        p.terminate(server).is_some_and(|s| s.success()),
        "the server on SIGTERM"
    );
    let log = p.log(server);
    let line = log
        .lines()
        .find(|l| l.contains("samples from the bus"))
        .unwrap_or_else(|| panic!("no counts: {log}"));
    let sent: u64 = line
        .split_once(" forwarded, ")
        .and_then(|(_, rest)| rest.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{line}"));
    // Handed to the SDK for the stopped client (every topic, 1500 frames): more than its
    // backlog, so its oldest were dropped there while the swarm flew on.
    assert!(sent > 16_384, "{line}");
    assert!(line.contains(" 0 dropped (bridge queue full)"), "{line}");
}

/// Vehicles that join after the server started are discovered and advertised to a connected
/// client: the server starts on a swarm of only its mocap emulator (2 topics), then the three
/// vehicles' processes start, and the client is offered each of their 15 topics.
#[test]
fn late_joining_vehicles_are_advertised_to_a_connected_client() {
    if !node_or_skip("late_joining_vehicles_are_advertised_to_a_connected_client") {
        return;
    }
    let mut p = Procs::new("fglate");
    let swarm = p.swarm.clone();
    p.lockstep("mocap", "mocap-emulator", &["--expect", "3"]);
    let base = p.root.path().to_path_buf();
    let deadline = Instant::now() + Duration::from_secs(60);
    while claim_holder_in(&base, &swarm, &Role::Mocap)
        .ok()
        .flatten()
        .is_none()
    {
        assert!(
            Instant::now() < deadline,
            "the mocap did not take its claim"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let listen = format!("127.0.0.1:{}", free_port());
    let server = p.start(
        "server",
        "echelon-foxglove",
        &["--swarm", &swarm, "--listen", &listen],
    );
    p.wait_for(
        server,
        &format!("serving swarm {swarm} on ws://{listen} (2 topics)"),
    );
    let out = p.dir.path().join("client.json").display().to_string();
    let url = format!("ws://{listen}");
    let client = p.start(
        "client",
        "node",
        &[
            "tests/node/foxglove_client.mjs",
            "--url",
            &url,
            "--out",
            &out,
            "--until-frame",
            "100000000",
        ],
    );
    p.wait_for(client, &format!("subscribed {swarm}/mocap/frame"));
    for v in ["leader", "f1", "f2"] {
        p.lockstep(&format!("plant-{v}"), "plant-proc", &["--vehicle", v]);
    }
    p.lockstep("leader", "leader-proc", &["--vehicle", "leader"]);
    p.lockstep("f1", "follower-proc", &["--vehicle", "f1"]);
    p.lockstep("f2", "follower-proc", &["--vehicle", "f2"]);
    for v in ["leader", "f1", "f2"] {
        for k in ["truth", "pose", "cmd", "reference", "status"] {
            p.wait_for(client, &format!("subscribed {swarm}/{v}/{k}"));
        }
    }
}
