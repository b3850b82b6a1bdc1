//! End-to-end flights of the real processes (mocap emulator, plants, brains, launcher), each in
//! its own swarm. Every test says the scenario and what must hold.

use echelon_core::scenario::Scenario;
use echelon_core::sim::Simulation;
use echelon_core::summary::RunSummary;
use echelon_tests::{TempDir, assert_matches_reference, echelon_run, write_scenario};

fn follower<'a>(s: &'a RunSummary, name: &str) -> &'a echelon_core::summary::VehicleSummary {
    s.vehicles
        .iter()
        .find(|v| v.name == name)
        .unwrap_or_else(|| panic!("no vehicle {name} in {s:?}"))
}

/// A 10 s real-time flight of section-4: the mocap kept 50 Hz (frame count within 2 % of 500),
/// the trigger fired and both followers are in formation at the end.
fn kept_50_hz_and_flew(s: &RunSummary) {
    eprintln!("{}", s.table());
    assert!(
        (490..=510).contains(&s.frames),
        "{} frames in 10 s",
        s.frames
    );
    assert!(s.trigger_time_s.is_some(), "no trigger in 10 s");
    for name in ["f1", "f2"] {
        assert_eq!(follower(s, name).final_state, "formation", "{name}");
    }
}

/// Section 4 in lockstep, 60 s, seed 1 (the README's sample output): the trigger fires; from 20 s
/// after it both followers fly in formation with the README's figures, each bound the measured
/// value with a stated margin: tracking error RMS 0.009 m (bound 0.012 m), formation error (true
/// positions, eq (7), (33)) 0.465 m RMS (bound 0.42-0.51 m: it carries the paper's 100-tap moving
/// average, ~1 s of delay at 0.5 m/s), and the followers 0.709 +- 0.013 m apart, as Section 2.4
/// predicts 0.7 m for equal d_x (bounds: mean within 0.02 m of 0.7, deviation below 0.02 m). The
/// summary is bit-identical to the committed reference (`tests/reference/`, made before the
/// crates were split by layer): refactors change no flight.
#[test]
fn section_4_experiment_in_lockstep() {
    let run = echelon_run(
        "sec4",
        &[
            "section-4",
            "--clock",
            "lockstep",
            "--seed",
            "1",
            "--duration-s",
            "60",
        ],
    );
    let s = &run.summary;
    eprintln!("{}", s.table());
    assert_matches_reference(&run, "section-4-seed-1-60s.json");
    assert!(s.trigger_time_s.is_some(), "the trigger (35) never fired");
    for name in ["f1", "f2"] {
        let v = follower(s, name);
        assert_eq!(v.final_state, "formation", "{name}");
        let f = v.formation_rms_m.expect("formation error");
        let t = v.tracking_rms_m.expect("tracking error");
        assert!((0.42..0.51).contains(&f), "{name}: formation RMS {f} m");
        assert!(t < 0.012, "{name}: tracking RMS {t} m");
    }
    assert_eq!(s.siblings.len(), 1, "{:?}", s.siblings);
    let sib = &s.siblings[0];
    assert_eq!((sib.a.as_str(), sib.b.as_str()), ("f1", "f2"));
    let mean = sib.mean_m.expect("measured sibling distance");
    assert!((mean - 0.7).abs() < 0.02, "followers {mean} m apart");
    let dev = sib.max_deviation_m.expect("measured deviation");
    assert!(dev < 0.02, "followers' distance varies by {dev} m");
    assert!(s.min_separation_m.expect("separation") > 0.5);
}

/// The cascade of depth 3 (1 + 2 + 4 + 8 vehicles, 31 processes) in lockstep: every follower, at
/// every level, ends in formation with a formation error of at most 0.017 m RMS (bound 0.025 m)
/// and a tracking error of at most 0.004 m RMS (bound 0.006 m) from 25 s after the trigger; its
/// summary is bit-identical to the reference.
#[test]
fn cascade_of_depth_3_in_lockstep() {
    let run = echelon_run(
        "casc",
        &[
            "cascade-15",
            "--clock",
            "lockstep",
            "--seed",
            "1",
            "--duration-s",
            "45",
        ],
    );
    let s = &run.summary;
    eprintln!("{}", s.table());
    assert_matches_reference(&run, "cascade-15-seed-1-45s.json");
    let scenario = Scenario::builtin("cascade-15").unwrap();
    let mut deepest = 0;
    for v in s.vehicles.iter().filter(|v| v.role == "follower") {
        deepest = deepest.max(scenario.depth_of(&v.name));
        assert_eq!(v.final_state, "formation", "{}", v.name);
        let f = v.formation_rms_m.unwrap();
        let t = v.tracking_rms_m.unwrap();
        assert!(
            f < 0.025 && t < 0.006,
            "{} (depth {}): formation {f} m, tracking {t} m",
            v.name,
            scenario.depth_of(&v.name)
        );
    }
    assert_eq!(deepest, 3);
}

/// The cascade of depth 3 with its 15 airframes four to a `plant-proc` (`--plants-per-process
/// 4`: 4 processes, not 15) flies the same flight as one airframe per process: the summary is
/// bit-identical to the reference, and the run's logs are the four plant processes'.
#[test]
fn cascade_with_four_airframes_per_plant_process_matches_the_reference() {
    let dir = TempDir::new("cas4");
    let run_dir = dir.path().join("run");
    let run_dir_arg = run_dir.display().to_string();
    let run = echelon_run(
        "cas4",
        &[
            "cascade-15",
            "--clock",
            "lockstep",
            "--seed",
            "1",
            "--duration-s",
            "45",
            "--plants-per-process",
            "4",
            "--run-dir",
            &run_dir_arg,
        ],
    );
    assert_matches_reference(&run, "cascade-15-seed-1-45s.json");
    let mut plant_logs: Vec<String> = std::fs::read_dir(run_dir.join("logs"))
        .expect("the run's logs")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("plant"))
        .collect();
    plant_logs.sort();
    let scenario = Scenario::builtin("cascade-15").unwrap();
    let names: Vec<&str> = scenario.vehicles.iter().map(|v| v.name.as_str()).collect();
    let want: Vec<String> = names
        .chunks(4)
        .map(|g| format!("plants-{}.log", g.join(",")))
        .collect();
    let mut want_sorted = want.clone();
    want_sorted.sort();
    assert_eq!(plant_logs, want_sorted);
}

/// Real time, 10 s, the three airframes of Section 4 in one `plant-proc`
/// (`--plants-per-process 3`): the mocap keeps 50 Hz (frame count within 2 % of 500) and the
/// formation flies, as with a process per airframe.
#[test]
fn real_time_with_every_airframe_in_one_plant_process_flies() {
    let run = echelon_run(
        "rt3",
        &[
            "section-4",
            "--clock",
            "real-time",
            "--duration-s",
            "10",
            "--plants-per-process",
            "3",
        ],
    );
    kept_50_hz_and_flew(&run.summary);
}

/// `echelon run --priorities fifo` in real time: while the swarm flies, the mocap runs
/// SCHED_FIFO 3, each brain 2, each plant 1, and the recorder as it was inherited (nice 0).
/// Where SCHED_FIFO is refused (not root: CI runs as root and gets the first) the launcher says
/// so once and they run at nice 0, 1 and 2 instead. The trigger (35) fires within the 12 s either
/// way (at about 8.3 s).
#[test]
fn priorities_rank_the_mocap_above_the_brains_above_the_plants() {
    use echelon_runtime::priority::{Priorities, Sched, of_process};
    let launch = echelon_tests::echelon_start(
        "prio",
        &[
            "section-4",
            "--clock",
            "real-time",
            "--duration-s",
            "12",
            "--priorities",
            "fifo",
        ],
    );
    let fifo = Priorities::Fifo.resolve().0 == Priorities::Fifo;
    let want = |comm: &str| -> Sched {
        let rank = match comm {
            "mocap-emulator" => 3,
            "leader-proc" | "follower-proc" => 2,
            "plant-proc" => 1,
            _ => return Sched::Nice(0),
        };
        if fifo {
            Sched::Fifo(rank)
        } else {
            Sched::Nice(3 - rank)
        }
    };
    // The launcher's children: mocap, recorder, 3 brains, 3 plants.
    let children = |pid: u32| -> Vec<u32> {
        std::fs::read_to_string(format!("/proc/{pid}/task/{pid}/children"))
            .unwrap_or_default()
            .split_whitespace()
            .filter_map(|p| p.parse().ok())
            .collect()
    };
    let started = std::time::Instant::now();
    let mut seen = Vec::new();
    while started.elapsed() < std::time::Duration::from_secs(60) {
        let kids = children(launch.pid());
        seen = kids
            .iter()
            .filter_map(|&c| {
                let comm = std::fs::read_to_string(format!("/proc/{c}/comm")).ok()?;
                Some((comm.trim().to_string(), of_process(c)?))
            })
            .collect::<Vec<_>>();
        if seen.len() == 8 {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    seen.sort_by(|a, b| a.0.cmp(&b.0));
    assert_eq!(seen.len(), 8, "the launcher's children: {seen:?}");
    for (comm, sched) in &seen {
        assert_eq!(*sched, want(comm), "{comm}: {seen:?}");
    }
    let kinds: Vec<&str> = seen.iter().map(|(c, _)| c.as_str()).collect();
    assert_eq!(
        kinds.iter().filter(|c| **c == "plant-proc").count(),
        3,
        "{kinds:?}"
    );
    let run = launch.finish();
    let stderr = String::from_utf8_lossy(&run.output.stderr);
    assert_eq!(
        stderr.contains("SCHED_FIFO is not permitted here"),
        !fifo,
        "{stderr}"
    );
    assert!(run.summary.trigger_time_s.is_some(), "no trigger in 12 s");
}

/// The same scenario and seed run twice in lockstep give identical summaries, to the last bit.
#[test]
fn lockstep_is_deterministic() {
    let args = [
        "section-4",
        "--clock",
        "lockstep",
        "--duration-s",
        "30",
        "--seed",
        "7",
    ];
    let a = echelon_run("det1", &args);
    let b = echelon_run("det2", &args);
    assert_eq!(
        serde_json::to_value(&a.summary).unwrap(),
        serde_json::to_value(&b.summary).unwrap()
    );
}

/// A noise-free lockstep run matches the single-process simulator: the bus changes nothing. The
/// summaries (formation and tracking errors, separations, trigger time) agree to 1e-9.
#[test]
fn noise_free_lockstep_matches_the_single_process_simulator() {
    let dir = TempDir::new("match");
    let mut scenario = Scenario::parse_builtin("section-4").unwrap();
    scenario.mocap.model = scenario.mocap.model.noiseless();
    scenario.name = "section-4-noiseless".into();
    let file = write_scenario(dir.path(), "noiseless", &scenario.to_toml());
    let run = echelon_run(
        "match",
        &[&file, "--clock", "lockstep", "--duration-s", "30"],
    );
    let mut sim = Simulation::new(&scenario).unwrap();
    sim.run(30.0, |_| {});
    let expected = sim.summary().finish();
    let got = &run.summary;
    eprintln!(
        "processes:\n{}\nsimulator:\n{}",
        got.table(),
        expected.table()
    );
    // Every compared figure is measured on both sides and agrees.
    let close = |a: Option<f64>, b: Option<f64>, what: &str| match (a, b) {
        (Some(a), Some(b)) => assert!((a - b).abs() <= 1e-9, "{what}: {a} vs {b}"),
        (a, b) => panic!("{what}: {a:?} vs {b:?} (a figure is missing)"),
    };
    // A leader has no formation error: None on both sides, and nothing else.
    let close_formation = |a: Option<f64>, b: Option<f64>, what: &str, role: &str| {
        if role == "leader" {
            assert_eq!((a, b), (None, None), "{what}");
        } else {
            close(a, b, what);
        }
    };
    close(got.trigger_time_s, expected.trigger_time_s, "trigger time");
    assert_eq!(
        got.vehicles.len(),
        expected.vehicles.len(),
        "vehicles: {:?}",
        got.vehicles.iter().map(|v| &v.name).collect::<Vec<_>>()
    );
    assert_eq!(got.vehicles.len(), scenario.vehicles.len());
    for (g, e) in got.vehicles.iter().zip(&expected.vehicles) {
        assert_eq!(g.name, e.name);
        close_formation(
            g.formation_rms_m,
            e.formation_rms_m,
            &format!("{} formation RMS", g.name),
            &g.role,
        );
        close_formation(
            g.formation_max_m,
            e.formation_max_m,
            &format!("{} formation max", g.name),
            &g.role,
        );
        close(
            g.tracking_rms_m,
            e.tracking_rms_m,
            &format!("{} tracking RMS", g.name),
        );
        close(
            g.min_separation_m,
            e.min_separation_m,
            &format!("{} separation", g.name),
        );
    }
}

/// Real time, 10 s: the mocap keeps 50 Hz (frame count within 2 % of 500) and the formation
/// flies (the trigger fires and both followers are in formation at the end).
#[test]
fn real_time_keeps_50_hz_and_flies() {
    let run = echelon_run(
        "rt",
        &["section-4", "--clock", "real-time", "--duration-s", "10"],
    );
    kept_50_hz_and_flew(&run.summary);
}

/// A lockstep run's recording holds every message of every topic: 10 s at 50 Hz is 500 frames;
/// every vehicle's pose, status, reference and command appear once per frame, its truth once per
/// frame plus its initial state, and decoding gives back consistent values (every status frame
/// number once, in order).
#[test]
fn a_lockstep_recording_holds_every_message() {
    let dir = TempDir::new("rec");
    let run_dir = dir.path().join("run");
    let run = echelon_run(
        "rec",
        &[
            "section-4",
            "--clock",
            "lockstep",
            "--duration-s",
            "10",
            "--run-dir",
            run_dir.to_str().unwrap(),
        ],
    );
    let rec =
        echelon_recorder::Recording::open(&run_dir.join("recording.mcap")).expect("recording");
    assert!(rec.complete, "the recorder did not close the file");
    let frames = rec.clock.len() as u64;
    assert!(
        frames >= run.summary.frames,
        "{frames} clock frames, summary saw {}",
        run.summary.frames
    );
    for name in ["leader", "f1", "f2"] {
        let v = &rec.vehicles[name];
        // Frames are 0..frames; brains answer each; plants publish frame 0 and one per answer.
        for (kind, n) in [
            ("pose", v.pose.len()),
            ("status", v.status.len()),
            ("reference", v.reference.len()),
            ("cmd", v.cmd.len()),
        ] {
            assert!(
                n as u64 + 1 >= frames && n as u64 <= frames,
                "{name} {kind}: {n} messages for {frames} frames"
            );
        }
        assert!(
            v.truth.len() as u64 >= frames,
            "{name} truth: {} for {frames} frames",
            v.truth.len()
        );
        for (i, s) in v.status.iter().enumerate() {
            assert_eq!(
                s.frame, i as u64,
                "{name}: status {i} has frame {}",
                s.frame
            );
        }
    }
    assert_eq!(
        rec.scenario.as_ref().map(|s| s.name.as_str()),
        Some("section-4")
    );
}
