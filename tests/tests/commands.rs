//! The `echelon` tools as a user runs them from a shell, each checked against what the README
//! says it prints, and each ending quietly when the reader of its output goes away.

use echelon_core::scenario::{BUILTIN, Scenario};
use echelon_tests::{Swarm, TempDir, bin_dir, echelon_run, unique_swarm};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Runs `echelon ARGS` to completion with stdin closed; panics with its output if it cannot run.
fn echelon(args: &[&str]) -> Output {
    Command::new(bin_dir().join("echelon"))
        .args(args)
        .stdin(Stdio::null())
        .output()
        .unwrap_or_else(|e| panic!("echelon {}: {e}", args.join(" ")))
}

/// Runs `echelon ARGS` with its standard output a pipe whose reader has already closed it, as
/// in `echelon ... | head -n 0`: every write gets EPIPE.
fn echelon_into_a_closed_pipe(args: &[&str]) -> Output {
    let (read, write) = std::io::pipe().expect("pipe(2)");
    drop(read);
    Command::new(bin_dir().join("echelon"))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::from(write))
        .stderr(Stdio::piped())
        .output()
        .unwrap_or_else(|e| panic!("echelon {}: {e}", args.join(" ")))
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// `echelon scenarios` lists every built-in scenario with its description, one per line, as the
/// README's "Scenarios" section names them.
#[test]
fn scenarios_lists_the_built_ins() {
    let out = echelon(&["scenarios"]);
    assert!(out.status.success(), "{out:?}");
    let stdout = text(&out.stdout);
    let names: Vec<&str> = stdout
        .lines()
        .map(|l| l.split_whitespace().next().unwrap_or(""))
        .collect();
    assert_eq!(
        names,
        ["section-4", "section-3-3", "cascade-15", "section-4-faults"],
        "{stdout}"
    );
    assert_eq!(names.len(), BUILTIN.len());
    for line in stdout.lines() {
        assert!(
            line.split_whitespace().count() > 3,
            "no description: {line}"
        );
    }
}

/// `echelon check NAME` prints the scenario with every default filled in, as TOML that reads
/// back as the same scenario; a bad file is refused with its path, field and value, exit 2.
#[test]
fn check_prints_the_full_scenario_and_refuses_a_bad_one() {
    let out = echelon(&["check", "section-4"]);
    assert!(out.status.success(), "{out:?}");
    let printed = Scenario::parse(&text(&out.stdout), None).expect("check prints valid TOML");
    let builtin = Scenario::builtin("section-4").expect("built-in");
    assert_eq!(&printed, builtin.scenario());
    let dir = TempDir::new("check");
    let bad = dir.path().join("bad.toml");
    // f1's offset as `echelon check` writes it (one number a line), with d_x = 0.
    let printed_text = text(&out.stdout);
    let with_zero_dx = printed_text.replacen(
        "offset_m = [\n    0.35,\n    0.35,",
        "offset_m = [\n    0.0,\n    0.35,",
        1,
    );
    assert_ne!(
        with_zero_dx, printed_text,
        "f1's offset is in the printed file"
    );
    std::fs::write(&bad, with_zero_dx).expect("write");
    let out = echelon(&["check", &bad.display().to_string()]);
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    let err = text(&out.stderr);
    assert!(
        err.contains(&format!(
            "{}: vehicles[1].offset_m[0]: d_x = 0",
            bad.display()
        )),
        "{err}"
    );
    assert!(out.stdout.is_empty());
}

/// `echelon clean` on a swarm that left nothing says so in a sentence and exits 0; on a bad name
/// it says what is wrong with it, exit 2.
#[test]
fn clean_says_what_it_removed() {
    let swarm = unique_swarm("clean");
    let out = echelon(&["clean", "--swarm", &swarm]);
    assert!(out.status.success(), "{out:?}");
    let err = text(&out.stderr);
    assert!(
        err.contains(&format!("swarm {swarm:?}: nothing to remove")),
        "{err}"
    );
    assert!(!err.contains('{'), "a Debug print reached the user: {err}");
    let out = echelon(&["clean", "--swarm", "no spaces"]);
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    assert!(text(&out.stderr).contains("--swarm"), "{out:?}");
}

/// Every command that prints ends quietly, with status 0 and nothing on stderr, when its
/// standard output is a pipe nobody reads any more (`echelon watch --swarm x --once | true`
/// panicked with status 101).
#[test]
fn a_closed_output_pipe_ends_every_command_quietly() {
    let swarm = unique_swarm("pipe");
    for args in [
        vec!["scenarios"],
        vec!["check", "cascade-15"],
        vec!["watch", "--swarm", &swarm, "--once"],
    ] {
        let out = echelon_into_a_closed_pipe(&args);
        assert_eq!(
            out.status.code(),
            Some(0),
            "echelon {}: {}\n{}",
            args.join(" "),
            out.status,
            text(&out.stderr)
        );
        let err = text(&out.stderr);
        assert!(
            !err.contains("panicked"),
            "echelon {}: {err}",
            args.join(" ")
        );
    }
    let _ = echelon_bus::remove_swarm_namespace(&swarm);
}

/// SIGINT (Ctrl-C) stops a launched real-time swarm cleanly: `echelon run` stops every child,
/// prints its summary, exits 0 within 10 s, and leaves no iceoryx2 files behind.
#[test]
fn ctrl_c_stops_a_launched_swarm_cleanly() {
    let mut swarm = Swarm::new("ctrlc");
    let run_dir = swarm.dir.path().join("run");
    let run_dir = run_dir.display().to_string();
    let name = swarm.name.clone();
    let i = swarm.start_exactly(
        "echelon",
        "echelon",
        &[
            "run",
            "section-4",
            "--duration-s",
            "60",
            "--no-record",
            "--quiet",
            "--swarm",
            &name,
            "--run-dir",
            &run_dir,
        ],
    );
    // Wait until the brains report (their status topics exist), then interrupt.
    let started = Instant::now();
    loop {
        let brains = echelon_bus::Bus::open(&swarm.name, "ctrlc-test")
            .ok()
            .and_then(|b| b.discover_vehicles(echelon_bus::TopicKind::Status).ok())
            .map_or(0, |v| v.len());
        if brains == 3 {
            break;
        }
        assert!(
            started.elapsed() < Duration::from_secs(60),
            "the swarm did not come up:\n{}",
            swarm.log(i)
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    std::thread::sleep(Duration::from_secs(2));
    swarm.signal(i, libc::SIGINT);
    let status = swarm
        .wait(i, Duration::from_secs(10))
        .unwrap_or_else(|| panic!("still running 10 s after SIGINT:\n{}", swarm.log(i)));
    let log = swarm.log(i);
    assert_eq!(status.code(), Some(0), "{status}\n{log}");
    assert!(log.contains("stopped by signal"), "{log}");
    assert!(log.contains("vehicle    role"), "no summary table:\n{log}");
    assert!(
        echelon_bus::shm_files_of(&swarm.name)
            .expect("name")
            .is_empty(),
        "shared memory left behind"
    );
    let root =
        echelon_bus::namespace_root_in(&echelon_bus::root_base_from_env(), &swarm.name).unwrap();
    assert!(!root.exists(), "{} left behind", root.display());
}

/// The summary table's header and units lines exactly as the README's sample shows them.
const TABLE_HEADER: [&str; 2] = [
    "vehicle    role      leader     form.rms   form.max  track.rms   min.sep  missed state",
    "                                     [m]        [m]        [m]       [m] [frames]",
];

/// The summary table in `text`: its two header lines (trailing blanks trimmed) and the row of
/// each vehicle, split into columns.
fn table_rows(text: &str, vehicles: &[&str]) -> Vec<Vec<String>> {
    let lines: Vec<&str> = text.lines().map(str::trim_end).collect();
    let at = lines
        .iter()
        .position(|l| *l == TABLE_HEADER[0])
        .unwrap_or_else(|| panic!("no table header {:?} in:\n{text}", TABLE_HEADER[0]));
    assert_eq!(
        lines.get(at + 1),
        Some(&TABLE_HEADER[1]),
        "units line:\n{text}"
    );
    vehicles
        .iter()
        .enumerate()
        .map(|(i, v)| {
            let row: Vec<String> = lines
                .get(at + 2 + i)
                .map(|l| l.split_whitespace().map(str::to_string).collect())
                .unwrap_or_default();
            assert_eq!(row.len(), 9, "row {i} ({v}) of the table:\n{text}");
            assert_eq!(row[0], *v, "row {i} of the table:\n{text}");
            row
        })
        .collect()
}

/// `echelon report`, `export` and `plot` on a recording, run as the README's "Tools" shows them.
/// The recording is a 32 s lockstep flight of `section-4` (long enough for the summary window,
/// trigger at 8.32 s + 20 s of settling, to hold about 180 frames).
/// - `echelon report REC` prints the summary table with the README's header and a row for
///   leader, f1 and f2 with the same figures as the flight's own table (the recording alone
///   gives them), and the paper's Section 2.4 check (followers 0.7 m apart) beside ours, met.
/// - `echelon export REC --csv DIR` prints "N CSV files in DIR", and DIR holds exactly N CSV
///   files, one per topic (5 per vehicle and the clock), each with a header with units and a row
///   per message.
/// - `echelon plot REC --out DIR` prints one path per line, each a PNG file (signature, more than
///   10 kB), the six figures the README lists, and nothing else in DIR.
#[test]
fn report_export_and_plot_read_a_recording_as_a_user_runs_them() {
    let dir = TempDir::new("tools");
    let run_dir = dir.path().join("run");
    let run = echelon_run(
        "tools",
        &[
            "section-4",
            "--clock",
            "lockstep",
            "--duration-s",
            "32",
            "--run-dir",
            &run_dir.display().to_string(),
        ],
    );
    let rec = run_dir.join("recording.mcap");
    let rec_arg = rec.display().to_string();
    let vehicles = ["leader", "f1", "f2"];
    let flown = table_rows(&run.summary.table(), &vehicles);

    // echelon report
    let out = echelon(&["report", &rec_arg]);
    let report = text(&out.stdout);
    assert!(out.status.success(), "{out:?}");
    assert!(out.stderr.is_empty(), "{}", text(&out.stderr));
    assert!(
        report.starts_with(&format!("Recording {rec_arg} (swarm ")),
        "{report}"
    );
    assert!(report.contains("scenario section-4"), "{report}");
    let reported = table_rows(&report, &vehicles);
    assert_eq!(reported.len(), flown.len(), "{report}");
    for (r, f) in reported.iter().zip(&flown) {
        // Every column as flown: the recording's frames are the clock's (a plant's truth for the
        // instant after the last tick made the report count one frame more, and a "missed" one).
        assert_eq!(r, f, "report:\n{report}\nflight:\n{}", run.summary.table());
        assert_eq!(r[8], "formation", "{report}");
    }
    assert_eq!(
        (reported[1][1].as_str(), reported[1][2].as_str()),
        ("follower", "leader")
    );
    assert!(
        report.contains("followers f1 and f2: 0.7"),
        "no sibling line:\n{report}"
    );
    // The frames the flight summarised, not the few the lockstep clock ran on before the stop
    // reached the plants (the launcher stores the flight's length in the recording).
    let frames_line = |t: &str| {
        t.lines()
            .find(|l| l.contains(" frames, ") && l.contains(" s sim time"))
            .map(str::to_string)
    };
    let flown_frames = frames_line(&run.summary.table());
    assert!(
        flown_frames.is_some(),
        "no frames line in the flight's table"
    );
    assert_eq!(frames_line(&report), flown_frames, "report:\n{report}");
    assert!(
        report.contains("The paper beside this run:\n- distance between followers f1-f2 [ok]\n"),
        "no met Section 2.4 check:\n{report}"
    );
    assert!(
        report.contains("converges to |d_y1 - d_y2| = 0.35 + 0.35 = 0.7 m (Section 2.4)"),
        "{report}"
    );
    assert!(!report.contains("NOT MET"), "{report}");

    // echelon export
    let csv = dir.path().join("csv");
    let csv_arg = csv.display().to_string();
    let out = echelon(&["export", &rec_arg, "--csv", &csv_arg]);
    assert!(out.status.success(), "{out:?}");
    let said = text(&out.stdout);
    let n: usize = said
        .strip_suffix(&format!(" CSV files in {csv_arg}\n"))
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("not \"N CSV files in {csv_arg}\": {said:?}"));
    let mut files: Vec<String> = std::fs::read_dir(&csv)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    files.sort();
    assert_eq!(files.len(), n, "{said}: {files:?}");
    assert_eq!(n, 5 * vehicles.len() + 1, "{files:?}");
    for v in vehicles {
        for kind in ["truth", "pose", "cmd", "reference", "status"] {
            assert!(files.contains(&format!("{v}.{kind}.csv")), "{files:?}");
        }
    }
    assert!(files.contains(&"mocap.frame.csv".to_string()), "{files:?}");
    for f in &files {
        let body = std::fs::read_to_string(csv.join(f)).unwrap();
        let header = body.lines().next().unwrap_or("");
        assert!(header.contains("time_s [s]"), "{f}: header {header:?}");
        let columns = header.split(',').count();
        let rows: Vec<&str> = body.lines().skip(1).collect();
        assert!(rows.len() > 1000, "{f}: {} rows", rows.len());
        assert!(
            rows.iter().all(|r| r.split(',').count() == columns),
            "{f}: a row without {columns} cells"
        );
    }
    let truth = std::fs::read_to_string(csv.join("f1.truth.csv")).unwrap();
    let header = truth.lines().next().unwrap();
    for col in [
        "position_ned_m_x [m]",
        "velocity_ned_mps_z [m/s]",
        "attitude_wxyz_w",
        "thrust_n [N]",
    ] {
        assert!(header.split(',').any(|c| c == col), "{col} not in {header}");
    }

    // echelon plot
    let png = dir.path().join("png");
    let out = echelon(&["plot", &rec_arg, "--out", &png.display().to_string()]);
    assert!(out.status.success(), "{out:?}");
    let said = text(&out.stdout);
    let mut printed: Vec<String> = said.lines().map(str::to_string).collect();
    let names: Vec<String> = printed
        .iter()
        .map(|p| {
            let p = std::path::Path::new(p);
            assert_eq!(p.parent(), Some(png.as_path()), "{said}");
            let bytes = std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            assert!(
                bytes.starts_with(b"\x89PNG\r\n\x1a\n"),
                "{} is no PNG",
                p.display()
            );
            assert!(
                bytes.len() > 10_000,
                "{}: {} bytes",
                p.display(),
                bytes.len()
            );
            p.file_name().unwrap().to_string_lossy().into_owned()
        })
        .collect();
    for figure in [
        "xy_paths.png",
        "height.png",
        "generator_errors.png",
        "tracking_errors.png",
        "velocities.png",
        "distances.png",
    ] {
        assert!(names.iter().any(|n| n == figure), "no {figure}: {said}");
    }
    let mut present: Vec<String> = std::fs::read_dir(&png)
        .unwrap()
        .map(|e| e.unwrap().path().display().to_string())
        .collect();
    present.sort();
    printed.sort();
    assert_eq!(
        present,
        printed,
        "files in {} and the lines printed",
        png.display()
    );
}
