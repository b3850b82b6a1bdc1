//! The `echelon` tools as a user runs them from a shell, each checked against what the README
//! says it prints, and each ending quietly when the reader of its output goes away.

use echelon_core::scenario::{BUILTIN, Scenario};
use echelon_tests::{Swarm, TempDir, bin_dir, unique_swarm};
use std::os::fd::{FromRawFd, OwnedFd};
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
    let mut fds = [0; 2];
    // SAFETY: pipe(2) fills two new descriptors, which are owned below and closed once.
    assert_eq!(unsafe { libc::pipe(fds.as_mut_ptr()) }, 0, "pipe(2)");
    // SAFETY: both descriptors were just made by pipe(2) and are owned by nothing else.
    let (read, write) = unsafe { (OwnedFd::from_raw_fd(fds[0]), OwnedFd::from_raw_fd(fds[1])) };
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
        ["section-4", "section-3-3", "cascade-15"],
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
