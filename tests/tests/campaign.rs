//! `echelon campaign`: a small campaign of real lockstep runs (8 runs of a 25 s section 4 with
//! one brain kill at a time drawn from [12, 18] s), its table and figure, a resumed campaign
//! that flies exactly the runs whose summaries are gone, two campaigns that give the same
//! summary for the same seed, a grid, SIGINT, and bad input refused with exit 2 before anything
//! flies.
#![allow(
    clippy::unwrap_used,
    reason = "a test's helpers panic with the failing call, as its body does"
)]

use echelon_core::faults::Drawn;
use echelon_core::scenario::{BUILTIN, Scenario};
use echelon_core::summary::RunSummary;
use echelon_tests::{Swarm, TempDir, bin_dir, unique_swarm, write_scenario};
use std::collections::BTreeSet;
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Every campaign's runs: a plant starved for seconds by the parallel tests must not be dropped
/// from the lockstep barrier (that would change a summary compared bit for bit).
const BARRIER: [&str; 2] = ["--barrier-timeout-ms", "20000"];

/// A campaign never takes this long, even on a loaded machine (it is no timing assertion).
const PATIENCE: Duration = Duration::from_secs(900);

/// section-4-faults trimmed to 25 s, with one fault: f1's brain killed at a time drawn from
/// [12, 18] s (the formation triggers at about 8.3 s) and restarted 1 s later.
fn short_faults(dir: &Path) -> String {
    let (_, text) = BUILTIN
        .iter()
        .find(|(n, _)| *n == "section-4-faults")
        .unwrap();
    let head = &text[..text.find("\n# Five seconds after").unwrap()];
    let text = head.replace("duration_s = 90.0", "duration_s = 25.0")
        + "\n[[faults]]\nat_s = { uniform = [12.0, 18.0] }\ntarget = \"f1/brain\"\naction = \"kill\"\nrestart_after_s = 1.0\n";
    assert!(text.contains("duration_s = 25.0"));
    write_scenario(dir, "short-faults", &text)
}

/// section-4-faults trimmed to 5 s whose motion capture is killed at 2 s for good: with a
/// stall timeout of 1 s, every run fails (exit 4) about a second later.
fn mocap_killed(dir: &Path) -> String {
    let (_, text) = BUILTIN
        .iter()
        .find(|(n, _)| *n == "section-4-faults")
        .unwrap();
    let head = &text[..text.find("\n# Five seconds after").unwrap()];
    let text = head.replace("duration_s = 90.0", "duration_s = 5.0")
        + "\n[supervision]\nstall_timeout_s = 1.0\n\n[[faults]]\nat_s = 2.0\ntarget = \"mocap\"\naction = \"kill\"\n";
    write_scenario(dir, "mocap-killed", &text)
}

/// Runs `echelon ARGS` to completion (for refusals: nothing flies).
fn echelon(args: &[&str]) -> Output {
    Command::new(bin_dir().join("echelon"))
        .args(args)
        .stdin(Stdio::null())
        .output()
        .unwrap_or_else(|e| panic!("echelon {}: {e}", args.join(" ")))
}

/// Runs a campaign as process `label` of `swarm` (reaped if the test fails) and returns its
/// output (stdout and stderr); panics unless it exits 0.
fn campaign(swarm: &mut Swarm, label: &str, args: &[&str]) -> String {
    let mut all = vec!["campaign"];
    all.extend_from_slice(args);
    all.extend(BARRIER);
    let i = swarm.start_exactly(label, "echelon", &all);
    let status = swarm
        .wait(i, PATIENCE)
        .unwrap_or_else(|| panic!("{label}: still running after {PATIENCE:?}"));
    let log = swarm.log(i);
    assert!(status.success(), "{label}: {status}\n{log}");
    log
}

/// The runs a campaign's output says it started: (run, swarm, pid).
fn started(log: &str) -> Vec<(usize, String, u32)> {
    log.lines()
        .filter_map(|l| {
            let rest = l.strip_prefix("campaign: run ")?;
            let (run, rest) = rest.split_once(" started (")?;
            let swarm = rest.split("swarm ").nth(1)?.split(',').next()?;
            let pid = rest.split("pid ").nth(1)?.trim_end_matches(')');
            Some((run.parse().ok()?, swarm.to_string(), pid.parse().ok()?))
        })
        .collect()
}

fn started_runs(log: &str) -> BTreeSet<usize> {
    started(log).into_iter().map(|(r, ..)| r).collect()
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The CSV table's rows, each split into its fields (no field of these tables is quoted).
fn csv_rows(out: &Path) -> Vec<Vec<String>> {
    let text = read(&out.join("table.csv"));
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    assert!(header.starts_with("variant,variant_label,kind,runs,failed_runs,faults,"));
    lines
        .map(|l| l.split(',').map(str::to_string).collect::<Vec<_>>())
        .inspect(|r| assert_eq!(r.len(), header.split(',').count(), "{r:?}"))
        .collect()
}

/// Whether any process's command line names `swarm` (a run's processes all take `--swarm`).
fn processes_of(swarm: &str) -> Vec<String> {
    let mut found = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        if let Ok(cmd) = std::fs::read(e.path().join("cmdline")) {
            let args: Vec<String> = cmd
                .split(|b| *b == 0)
                .map(|a| String::from_utf8_lossy(a).into_owned())
                .collect();
            if args.iter().any(|a| a == swarm) {
                found.push(format!(
                    "{}: {}",
                    e.file_name().to_string_lossy(),
                    args.join(" ")
                ));
            }
        }
    }
    found
}

/// Eight runs with two jobs: every run flown with its own seed's draw, the table's one row
/// counting all eight; then two summaries removed and the same command flies exactly those two
/// again, to the same bytes; then another campaign over two of the seeds, one job at a time,
/// gives the same summaries.
#[test]
fn a_small_campaign_flies_resumes_and_repeats_its_runs() {
    let mut swarm = Swarm::new("campaign");
    let dir = swarm.dir.path().to_path_buf();
    let scenario = short_faults(&dir);
    let out = dir.join("c");
    let out_s = out.display().to_string();
    let prefix = unique_swarm("cmp");
    let args = [
        scenario.as_str(),
        "--runs",
        "8",
        "--seed",
        "100",
        "--out",
        &out_s,
        "--jobs",
        "2",
        "--swarm-prefix",
        &prefix,
    ];
    let log = campaign(&mut swarm, "first", &args);
    assert_eq!(started_runs(&log), (0..8).collect(), "{log}");
    assert!(
        log.contains("campaign: 8 runs: 8 flown now, 0 done before, 0 failed in all"),
        "{log}"
    );
    assert!(log.contains("runs per minute"), "{log}");

    let base = Scenario::read(Path::new(&scenario)).unwrap();
    let mut summaries = Vec::new();
    let mut drawn_at = BTreeSet::new();
    for k in 0..8 {
        let run = out.join("runs").join(k.to_string());
        let text = read(&run.join("summary.json"));
        let s: RunSummary = serde_json::from_str(&text).unwrap();
        assert_eq!(s.scenario, "section-4-faults");
        assert_eq!(s.frames, 1250, "run {k}");
        assert!(s.trigger_time_s.is_some(), "run {k} never triggered");
        let record: serde_json::Value = serde_json::from_str(&read(&run.join("run.json"))).unwrap();
        assert_eq!(record["exit_code"], 0, "run {k}: {record}");
        assert_eq!(record["seed"], 100 + k as u64, "run {k}: {record}");
        // The run flew the kill its seed draws (the launcher's copy holds the drawn value).
        let flown = Scenario::read(&run.join("scenario.toml")).unwrap();
        let mut expected = base.clone();
        expected.draw_faults(100 + k as u64);
        assert_eq!(flown.faults, expected.faults, "run {k}");
        assert_eq!(flown.seed, 100 + k as u64);
        let Some(Drawn::Value(at)) = flown.faults[0].at_s else {
            panic!("run {k}: at_s not drawn: {:?}", flown.faults[0].at_s);
        };
        assert!((12.0..=18.0).contains(&at), "run {k}: at_s {at}");
        drawn_at.insert(at.to_bits());
        summaries.push(text);
    }
    assert!(
        drawn_at.len() >= 4,
        "the seeds drew the same times: {drawn_at:?}"
    );

    // One row: the kill, applied once in each of the 8 runs.
    let faults = serde_json::from_str::<serde_json::Value>(&summaries[0])
        .unwrap()
        .get("faults")
        .and_then(|f| f.as_array().map(Vec::len));
    assert_eq!(faults, Some(1), "the run's summary carries its fault");
    let rows = csv_rows(&out);
    assert_eq!(rows.len(), 1, "{rows:?}");
    let (kind, faults) = ("kill brain", "8");
    assert_eq!(
        rows[0][..6],
        ["0", "base", kind, "8", "0", faults],
        "{rows:?}"
    );
    let md = read(&out.join("table.md"));
    assert!(
        md.contains(&format!("| v0 | {kind} | 8 | 0 | {faults} |")),
        "{md}"
    );
    assert!(
        log.contains(&format!("| v0 | {kind} | 8 | 0 | {faults} |")),
        "{log}"
    );
    let png = std::fs::read(out.join("recovery.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    assert!(out.join("campaign.json").is_file() && out.join("variant-0.toml").is_file());
    Scenario::load(&out.join("variant-0.toml")).unwrap();

    // Resumed after two summaries are lost: exactly those two fly again, to the same bytes.
    for k in [2, 5] {
        std::fs::remove_file(out.join("runs").join(k.to_string()).join("summary.json")).unwrap();
    }
    let log = campaign(&mut swarm, "resumed", &args);
    assert_eq!(started_runs(&log), [2, 5].into(), "{log}");
    assert!(log.contains("8 runs: 2 flown now, 6 done before"), "{log}");
    for (k, before) in summaries.iter().enumerate() {
        let text = read(&out.join("runs").join(k.to_string()).join("summary.json"));
        assert_eq!(&text, before, "run {k} differs after the resume");
    }
    assert_eq!(csv_rows(&out), rows);

    // Done: the same command again flies nothing.
    let log = campaign(&mut swarm, "done", &args);
    assert!(started_runs(&log).is_empty(), "{log}");
    assert!(log.contains("campaign: no run flown now"), "{log}");

    // Another campaign over seeds 103 and 104, one run at a time: the same summaries.
    let other = dir.join("other").display().to_string();
    let log = campaign(
        &mut swarm,
        "other",
        &[
            scenario.as_str(),
            "--runs",
            "2",
            "--seed",
            "103",
            "--out",
            &other,
            "--jobs",
            "1",
            "--swarm-prefix",
            &unique_swarm("cmpo"),
        ],
    );
    assert_eq!(started_runs(&log), [0, 1].into(), "{log}");
    for k in 0..2 {
        let text = read(
            &dir.join("other/runs")
                .join(k.to_string())
                .join("summary.json"),
        );
        assert_eq!(
            text,
            summaries[3 + k],
            "seed {} differs between campaigns",
            103 + k
        );
    }
}

/// A grid of two values and two seeds flies four runs, one row per variant; the same folder
/// with another grid is refused (exit 2) and flies nothing.
#[test]
fn a_grid_multiplies_the_runs_and_another_campaigns_folder_is_refused() {
    let mut swarm = Swarm::new("campgrid");
    let out = swarm.dir.path().join("grid");
    let out_s = out.display().to_string();
    let prefix = unique_swarm("cmpg");
    let mut args = vec![
        "section-4",
        "--duration-s",
        "4",
        "--runs",
        "2",
        "--out",
        &out_s,
        "--grid",
        "formation.trigger_e_max_m=0.1,0.2",
        "--swarm-prefix",
        &prefix,
    ];
    let log = campaign(&mut swarm, "grid", &args);
    assert_eq!(started_runs(&log), (0..4).collect(), "{log}");
    let rows = csv_rows(&out);
    let heads: Vec<Vec<&str>> = rows
        .iter()
        .map(|r| r[..6].iter().map(String::as_str).collect())
        .collect();
    assert_eq!(
        heads,
        [
            [
                "0",
                "formation.trigger_e_max_m=0.1",
                "no fault",
                "2",
                "0",
                "0"
            ],
            [
                "1",
                "formation.trigger_e_max_m=0.2",
                "no fault",
                "2",
                "0",
                "0"
            ],
        ]
    );
    for (run, e_max) in [(0, 0.1), (1, 0.1), (2, 0.2), (3, 0.2)] {
        let flown = Scenario::read(&out.join(format!("runs/{run}/scenario.toml"))).unwrap();
        assert_eq!(flown.formation.trigger_e_max_m, e_max, "run {run}");
        assert_eq!(flown.seed, 1 + run as u64 % 2, "run {run}");
    }
    let v1 = Scenario::read(&out.join("variant-1.toml")).unwrap();
    assert_eq!(v1.formation.trigger_e_max_m, 0.2);

    // Another grid on the same folder.
    args[8] = "formation.trigger_e_max_m=0.1,0.3";
    let refused = echelon(&[&["campaign"], &args[..]].concat());
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert_eq!(refused.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("holds another campaign"), "{stderr}");
    assert!(
        stderr.contains(
            "--grid formation.trigger_e_max_m=0.1,0.2 there, --grid formation.trigger_e_max_m=0.1,0.3 here"
        ),
        "{stderr}"
    );
    assert!(started_runs(&stderr).is_empty(), "{stderr}");
    assert_eq!(
        csv_rows(&out),
        rows,
        "the refused campaign changed the table"
    );
}

/// Bad arguments are refused with exit 2, naming what is wrong, before anything is written.
#[test]
fn bad_input_is_refused_with_exit_2_before_anything_flies() {
    let dir = TempDir::new("campbad");
    let out = dir.path().join("c");
    let out_s = out.display().to_string();
    let cases: [(&[&str], &[&str]); 6] = [
        (&["--runs", "0"], &["--runs 0"]),
        (
            &["--runs", "2", "--grid", "defaults.generator.k9=0.2,0.3"],
            &["defaults.generator.k9=0.2", "no field \"k9\""],
        ),
        (
            &["--runs", "2", "--grid", "defaults.generator.k1=0.2,fast"],
            &["defaults.generator.k1=fast", "expected a float"],
        ),
        (
            &[
                "--runs",
                "2",
                "--grid",
                "vehicles.f9.offset_m=[0.3,0.3,-0.3]",
            ],
            &["vehicles.f9.offset_m", "no element \"f9\""],
        ),
        (
            &["--runs", "2", "--grid", "defaults.generator.k1=0.2,-1"],
            &["with --grid defaults.generator.k1=-1", "k1"],
        ),
        (&["--runs", "2", "--jobs", "0"], &["--jobs 0"]),
    ];
    for (extra, says) in cases {
        let args = [&["campaign", "section-4-faults", "--out", &out_s], extra].concat();
        let o = echelon(&args);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {stderr}");
        for s in says {
            assert!(stderr.contains(s), "{args:?}: no {s:?} in {stderr}");
        }
        assert!(!out.exists(), "{args:?} wrote {}", out.display());
    }
    // A folder that is not a campaign's.
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    let o = echelon(&[
        "campaign",
        "section-4-faults",
        "--runs",
        "2",
        "--out",
        &out_s,
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("holds no campaign.json"), "{stderr}");
    assert_eq!(std::fs::read_dir(&out).unwrap().count(), 1);
}

/// SIGINT stops every run the campaign started and leaves their swarms clean, with no partial
/// summary behind; the same command then flies them.
#[test]
fn sigint_stops_every_run_and_the_campaign_goes_on() {
    let mut swarm = Swarm::new("campint");
    let out = swarm.dir.path().join("c");
    let out_s = out.display().to_string();
    let prefix = unique_swarm("cmpi");
    // 90 s of flight: the runs are still flying when the signal comes.
    let scenario = short_faults(swarm.dir.path());
    let args = [
        "campaign",
        scenario.as_str(),
        "--duration-s",
        "90",
        "--runs",
        "2",
        "--jobs",
        "2",
        "--out",
        &out_s,
        "--swarm-prefix",
        &prefix,
        BARRIER[0],
        BARRIER[1],
    ];
    let c = swarm.start_exactly("interrupted", "echelon", &args);
    let deadline = Instant::now() + PATIENCE;
    // Both runs flying: their launchers have said what they fly.
    while !(0..2).all(|k| {
        std::fs::read_to_string(out.join(format!("runs/{k}/echelon.log")))
            .is_ok_and(|l| l.contains("echelon: flying"))
    }) {
        assert!(Instant::now() < deadline, "{}", swarm.log(c));
        assert!(swarm.wait(c, Duration::ZERO).is_none(), "{}", swarm.log(c));
        std::thread::sleep(Duration::from_millis(50));
    }
    let runs = started(&swarm.log(c));
    assert_eq!(runs.len(), 2, "{}", swarm.log(c));
    swarm.signal(c, libc::SIGINT);
    let status = swarm.wait(c, PATIENCE).expect("the campaign stops");
    let log = swarm.log(c);
    assert_eq!(status.code(), Some(1), "{log}");
    assert!(
        log.contains("stopped by signal with 0 of 2 runs done"),
        "{log}"
    );
    for (k, name, pid) in &runs {
        assert!(
            !Path::new(&format!("/proc/{pid}")).exists(),
            "run {k}'s launcher (pid {pid}) outlived the campaign"
        );
        assert_eq!(
            processes_of(name),
            Vec::<String>::new(),
            "run {k}'s swarm still flies"
        );
        let left = echelon_bus::remove_swarm_namespace(name).unwrap();
        assert!(left.is_empty(), "run {k}'s swarm was not cleaned: {left}");
        assert!(
            !out.join(format!("runs/{k}/summary.json")).exists(),
            "run {k}"
        );
        assert!(!out.join(format!("runs/{k}/run.json")).exists(), "run {k}");
    }
    let log = campaign(&mut swarm, "went-on", &args[1..args.len() - 2]);
    assert_eq!(started_runs(&log), [0, 1].into(), "{log}");
    assert!(
        log.contains("2 runs: 2 flown now, 0 done before, 0 failed in all"),
        "{log}"
    );
}

/// Runs that fail are recorded with their exit code and log, counted in the table, and kept
/// as failed when the campaign goes on, unless `--retry-failed`.
#[test]
fn failed_runs_are_recorded_counted_and_flown_again_only_when_asked() {
    let mut swarm = Swarm::new("campfail");
    let dir = swarm.dir.path().to_path_buf();
    let scenario = mocap_killed(&dir);
    let out = dir.join("c");
    let out_s = out.display().to_string();
    let prefix = unique_swarm("cmpf");
    let mut args = vec![
        scenario.as_str(),
        "--runs",
        "2",
        "--out",
        &out_s,
        "--swarm-prefix",
        &prefix,
    ];
    let log = campaign(&mut swarm, "failing", &args);
    assert_eq!(started_runs(&log), [0, 1].into(), "{log}");
    assert!(
        log.contains("2 runs: 2 flown now, 0 done before, 2 failed in all"),
        "{log}"
    );
    for k in 0..2 {
        let run = out.join(format!("runs/{k}"));
        let record: serde_json::Value = serde_json::from_str(&read(&run.join("run.json"))).unwrap();
        assert_eq!(record["exit_code"], 4, "run {k}: {record}");
        let run_log = record["log"].as_str().unwrap();
        assert!(
            read(Path::new(run_log)).contains("could no longer progress"),
            "run {k}"
        );
        assert!(
            log.contains(&format!(
                "run {k} (seed {}) failed: exit 4; log {run_log}",
                1 + k
            )),
            "{log}"
        );
    }
    let rows = csv_rows(&out);
    assert_eq!(rows.len(), 1, "{rows:?}");
    assert_eq!(
        rows[0][..6],
        ["0", "base", "kill mocap", "2", "2", "0"],
        "{rows:?}"
    );

    let log = campaign(&mut swarm, "kept", &args);
    assert!(started_runs(&log).is_empty(), "{log}");
    assert!(
        log.contains("2 runs: 0 flown now, 0 done before, 2 failed in all"),
        "{log}"
    );
    args.push("--retry-failed");
    let log = campaign(&mut swarm, "retried", &args);
    assert_eq!(started_runs(&log), [0, 1].into(), "{log}");
}
