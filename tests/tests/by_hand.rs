//! Processes started by hand, with flags, as a lab would: no launcher.

use echelon_bus::{Bus, TopicKind};
use echelon_messages::{BrainState, Status};
use echelon_tests::{JOIN_WITHIN, Swarm, bin_dir};
use std::process::Command;
use std::time::{Duration, Instant};

/// A plant started late is picked up by the mocap emulator and its vehicle joins. The Section 4
/// swarm runs in lockstep with f2's plant missing; once the others have flown 200 frames, f2's
/// plant starts. The emulator must track it, the leader's trigger (35) must wait for f2, and f2
/// must fly in formation for 500 frames (10 s of sim time) on end. The plant's start-up is
/// wall time and the lockstep clock runs on meanwhile (at several hundred frames a second), so
/// the budget is wall time: [`JOIN_WITHIN`] from the plant's start to f2's first frame in
/// formation. The emulator is then stopped with SIGINT.
#[test]
fn a_plant_started_late_is_picked_up_and_its_vehicle_joins() {
    let mut swarm = Swarm::new("late");
    let common = ["--scenario", "section-4", "--clock", "lockstep"];
    let with = |extra: &[&'static str]| -> Vec<&'static str> {
        let mut v = common.to_vec();
        v.extend_from_slice(extra);
        v
    };
    let mocap = swarm.start(
        "mocap",
        "mocap-emulator",
        &with(&["--expect", "2", "--frames", "100000"]),
    );
    swarm.start(
        "plant-leader",
        "plant-proc",
        &with(&["--vehicle", "leader"]),
    );
    swarm.start("plant-f1", "plant-proc", &with(&["--vehicle", "f1"]));
    swarm.start("leader", "leader-proc", &with(&["--vehicle", "leader"]));
    swarm.start("f1", "follower-proc", &with(&["--vehicle", "f1"]));
    swarm.start("f2", "follower-proc", &with(&["--vehicle", "f2"]));
    let bus = Bus::open(&swarm.name, "test-observer").expect("bus");
    let mut f2 = bus
        .subscriber::<Status>("f2", TopicKind::Status)
        .expect("f2 status");
    let mut f1 = bus
        .subscriber::<Status>("f1", TopicKind::Status)
        .expect("f1 status");
    let mut f1_frame = 0;
    let mut leader = bus
        .subscriber::<Status>("leader", TopicKind::Status)
        .expect("leader status");
    let mut late_started: Option<Instant> = None;
    let (mut f2_state, mut f2_frame, mut trigger_frame) = (None, 0, None);
    // The first frame of f2's current run in formation, and when it came.
    let mut in_formation_since: Option<(u64, Duration)> = None;
    loop {
        assert!(
            swarm.wait(mocap, Duration::from_millis(5)).is_none(),
            "the mocap emulator exited: {}",
            swarm.report()
        );
        f1.drain(|s| f1_frame = s.frame);
        if late_started.is_none() && f1_frame >= 200 {
            swarm.start("plant-f2", "plant-proc", &with(&["--vehicle", "f2"]));
            late_started = Some(Instant::now());
        }
        f2.drain(|s| {
            f2_state = BrainState::try_from(s.state).ok();
            f2_frame = s.frame;
        });
        if let Some(started) = late_started {
            match f2_state {
                Some(BrainState::Formation) => {
                    in_formation_since.get_or_insert((f2_frame, started.elapsed()));
                }
                _ => in_formation_since = None,
            }
            if in_formation_since.is_some_and(|(f, _)| f2_frame >= f + 500) {
                break;
            }
            assert!(
                in_formation_since.is_some() || started.elapsed() < JOIN_WITHIN,
                "f2 not in formation {JOIN_WITHIN:?} after its plant started: {f2_state:?} at frame {f2_frame}\n{}",
                swarm.report()
            );
        }
        leader.drain(|s| {
            if s.formation_has_started() && trigger_frame.is_none() {
                trigger_frame = Some(s.frame);
            }
        });
    }
    let (joined_frame, joined_after) = in_formation_since.expect("the loop ends in formation");
    eprintln!("f2 in formation at frame {joined_frame}, {joined_after:?} after its plant started");
    swarm.signal(mocap, libc::SIGINT);
    let exit = swarm.wait(mocap, Duration::from_secs(30));
    assert!(
        exit.is_some_and(|e| e.success()),
        "the mocap emulator did not stop cleanly on SIGINT: {exit:?}\n{}",
        swarm.report()
    );
    let t = trigger_frame.expect("the trigger fired");
    assert!(
        t > 200,
        "the trigger fired at frame {t}, before f2's plant existed"
    );
}

/// Wrong flags on any binary are a usage error with exit code 2; bad values name the flag.
#[test]
fn wrong_flags_are_usage_errors_with_exit_code_2() {
    let cases: &[(&str, &[&str], &str)] = &[
        ("plant-proc", &["--no-such-flag"], "unexpected argument"),
        (
            "plant-proc",
            &["--vehicle", "a", "--position", "1,2"],
            "three",
        ),
        (
            "plant-proc",
            &["--vehicle", "a", "--position", "0,0,1"],
            "under the floor",
        ),
        ("mocap-emulator", &["--rate-hz", "0"], "--rate-hz"),
        ("mocap-emulator", &["--model", "sonar"], "--model"),
        (
            "leader-proc",
            &["--vehicle", "l", "--path", "spiral"],
            "--path",
        ),
        (
            "follower-proc",
            &["--vehicle", "f", "--leader", "l", "--offset", "0,0.3,0"],
            "d_x = 0",
        ),
        (
            "follower-proc",
            &["--vehicle", "f", "--leader", "f", "--offset", "0.3,0.3,0"],
            "lead itself",
        ),
        (
            "follower-proc",
            &["--vehicle", "f", "--offset", "0.3,0.3,0"],
            "--leader",
        ),
        (
            "follower-proc",
            &[
                "--vehicle",
                "f",
                "--leader",
                "l",
                "--offset",
                "0.3,0.3,0",
                "--successor",
                "s",
            ],
            "--handover-offset",
        ),
        (
            "follower-proc",
            &[
                "--vehicle",
                "f",
                "--leader",
                "l",
                "--offset",
                "0.3,0.3,0",
                "--successor",
                "s",
                "--handover-offset",
                "0,-0.6",
            ],
            "d_x = 0",
        ),
        (
            "follower-proc",
            &[
                "--vehicle",
                "f",
                "--leader",
                "l",
                "--offset",
                "0.3,0.3,0",
                "--handover-offset",
                "0.3,-0.6",
            ],
            "--successor",
        ),
        (
            "follower-proc",
            &[
                "--vehicle",
                "f",
                "--leader",
                "l",
                "--offset",
                "0.3,0.3,0",
                "--successor",
                "f",
                "--handover-offset",
                "0.3,-0.6",
            ],
            "it leads",
        ),
        (
            "follower-proc",
            &[
                "--vehicle",
                "f",
                "--leader",
                "l",
                "--offset",
                "0.3,0.3,0",
                "--successor",
                "l",
            ],
            "the leader itself",
        ),
        (
            "follower-proc",
            &[
                "--vehicle",
                "f",
                "--leader",
                "l",
                "--offset",
                "0.3,0.3,0",
                "--successor",
                "s",
                "--handover-offset",
                "0.3",
            ],
            "dx,dy",
        ),
        ("plant-proc", &["--vehicles", "f1,f2"], "--scenario"),
        (
            "plant-proc",
            &["--scenario", "section-4", "--vehicles", "f1,f1"],
            "\"f1\" is named twice",
        ),
        (
            "plant-proc",
            &["--scenario", "section-4", "--vehicles", "f1,,f2"],
            "name 2 is empty",
        ),
        (
            "plant-proc",
            &["--scenario", "section-4", "--vehicles", "f1,f9"],
            "--vehicles: --vehicle \"f9\" is not in scenario",
        ),
        (
            "plant-proc",
            &[
                "--scenario",
                "section-4",
                "--vehicles",
                "f1,f2",
                "--mass-kg",
                "0.2",
            ],
            "cannot be used with",
        ),
        (
            "echelon",
            &["run", "section-4", "--plants-per-process", "0"],
            "--plants-per-process",
        ),
        (
            "echelon",
            &["run", "section-4-faults", "--plants-per-process", "3"],
            "[[faults]][2] acts on f2/plant, whose airframe shares a plant-proc with leader, f1, f2",
        ),
        (
            "echelon",
            &[
                "run",
                "section-4",
                "--clock",
                "lockstep",
                "--priorities",
                "fifo",
            ],
            "a lockstep swarm runs as fast as it can",
        ),
        ("echelon", &["run", "no-such-scenario"], "no such file"),
        ("echelon", &["fly"], "unrecognized subcommand"),
    ];
    for (bin, args, needle) in cases {
        let out = Command::new(bin_dir().join(bin))
            .args(*args)
            .output()
            .expect("run");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{bin} {args:?}: {stderr}");
        assert!(
            stderr.contains(needle),
            "{bin} {args:?}: {needle:?} not in {stderr}"
        );
    }
}

/// A scenario with d_x = 0 is refused before anything starts, naming the file, the field and the
/// value.
#[test]
fn a_bad_scenario_is_refused_naming_file_field_and_value() {
    let swarm = Swarm::new("bad");
    let text = include_str!("../../scenarios/section-4.toml").replace(
        "offset_m = [0.35, -0.35, -0.3]",
        "offset_m = [0.0, -0.35, -0.3]",
    );
    let file = echelon_tests::write_scenario(swarm.dir.path(), "bad", &text);
    let out = Command::new(bin_dir().join("echelon"))
        .args(["run", &file])
        .output()
        .expect("run");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains(&file)
            && stderr.contains("vehicles[2].offset_m[0]")
            && stderr.contains("d_x = 0"),
        "{stderr}"
    );
}

/// Bad hand-over fields are refused before anything starts, naming the file, the field and the
/// value: a successor that is no vehicle, a successor that is not a direct follower of its
/// vehicle, and an explicit hand-over offset with d_x = 0.
#[test]
fn bad_hand_over_fields_are_refused_naming_file_field_and_value() {
    let swarm = Swarm::new("badho");
    let base = include_str!("../../scenarios/section-4.toml");
    let leader_path = "speed_mps = 0.5 }\n";
    let f1 = "initial_position_m = [-0.57, -0.37, 0.0]\n";
    let f2 = "initial_position_m = [-1.26, -0.77, 0.0]";
    let cases = [
        (
            base.replacen(
                leader_path,
                &format!("{leader_path}successor = \"f9\"\n"),
                1,
            ),
            "vehicles[0].successor",
            "\"f9\"",
        ),
        (
            base.replacen(f1, &format!("{f1}successor = \"f2\"\n"), 1),
            "vehicles[1].successor",
            "not a direct follower",
        ),
        (
            base.replacen(
                leader_path,
                &format!("{leader_path}successor = \"f1\"\n"),
                1,
            )
            .replacen(
                f2,
                &format!("{f2}\nhandover = {{ d_x = 0.0, d_y = -0.7 }}"),
                1,
            ),
            "vehicles[2].handover.d_x",
            "d_x = 0",
        ),
    ];
    for (i, (text, field, value)) in cases.iter().enumerate() {
        assert_ne!(text, base, "case {i}: the edit did not apply");
        let file = echelon_tests::write_scenario(swarm.dir.path(), &format!("bad{i}"), text);
        let out = Command::new(bin_dir().join("echelon"))
            .args(["run", &file])
            .output()
            .expect("run");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "case {i}: {stderr}");
        assert!(
            stderr.contains(&file) && stderr.contains(field) && stderr.contains(value),
            "case {i}: {field} / {value} not in {stderr}"
        );
    }
}

/// The bus's files are private to their user: while a swarm flies, every file of its namespace
/// has exactly the mode the README lists: folders 0750, static files 0400 (iceoryx2's node
/// monitor and its owner lock 0600), sockets 0600, shared-memory segments in /dev/shm 0600, the
/// processes' claims (`claims/`, echelon_bus::Claim) 0600. After
/// a clean stop (SIGTERM) no node or service file is left: only the namespace's empty folders and
/// iceoryx2's one management segment, which `echelon clean` removes, leaving nothing.
#[test]
fn the_bus_files_are_private_and_a_clean_stop_leaves_only_what_clean_removes() {
    use std::os::unix::fs::PermissionsExt;
    let mut swarm = Swarm::new("modes");
    let common = ["--scenario", "section-4", "--clock", "real-time"];
    let with = |extra: &[&'static str]| -> Vec<&'static str> {
        let mut v = common.to_vec();
        v.extend_from_slice(extra);
        v
    };
    let mut ids = vec![swarm.start("mocap", "mocap-emulator", &with(&[]))];
    for v in ["leader", "f1", "f2"] {
        ids.push(swarm.start(
            &format!("plant-{v}"),
            "plant-proc",
            &with(&["--vehicle", v]),
        ));
    }
    ids.push(swarm.start("leader", "leader-proc", &with(&["--vehicle", "leader"])));
    ids.push(swarm.start("f1", "follower-proc", &with(&["--vehicle", "f1"])));
    ids.push(swarm.start("f2", "follower-proc", &with(&["--vehicle", "f2"])));
    // Every process is on the bus once each brain reports a frame (the mocap ticks, the plants
    // are tracked, the brains publish): `echelon watch --once`, a process of its own that leaves
    // no file behind, lists leader, f1 and f2, each with a status.
    let started = Instant::now();
    loop {
        let out = Command::new(bin_dir().join("echelon"))
            .args(["watch", "--swarm", &swarm.name, "--once"])
            .output()
            .expect("echelon watch");
        let table = String::from_utf8_lossy(&out.stdout).into_owned();
        let reporting = ["leader", "f1", "f2"].iter().all(|v| {
            table.lines().any(|l| {
                let w: Vec<&str> = l.split_whitespace().collect();
                w.len() == 9 && w[0] == *v && w[2].parse::<u64>().is_ok_and(|f| f > 0)
            })
        });
        if reporting {
            break;
        }
        assert!(
            started.elapsed() < Duration::from_secs(60),
            "the swarm did not come up in 60 s; echelon watch shows:\n{table}"
        );
        for i in &ids {
            assert!(
                swarm.wait(*i, Duration::ZERO).is_none(),
                "process {i} exited"
            );
        }
    }
    let root =
        echelon_bus::namespace_root_in(&echelon_bus::root_base_from_env(), &swarm.name).unwrap();
    let mut files: Vec<(std::path::PathBuf, u32)> = Vec::new();
    let mut stack = vec![root.clone()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let Ok(m) = e.metadata() else {
                continue; // gone since it was listed: a transient file
            };
            if m.is_dir() {
                stack.push(e.path());
            }
            files.push((e.path(), m.permissions().mode() & 0o777));
        }
    }
    for f in echelon_bus::shm_files_of(&swarm.name).unwrap() {
        let p = std::path::Path::new("/dev/shm").join(&f);
        // A segment listed and gone before its stat was a transient one (a port being opened or
        // closed while the swarm flies): nothing to judge.
        match std::fs::metadata(&p) {
            Ok(m) => files.push((p.clone(), m.permissions().mode() & 0o777)),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => panic!("{}: {e}", p.display()),
        }
    }
    assert!(files.len() > 50, "only {} files", files.len());
    let mut kinds = std::collections::BTreeMap::<&str, usize>::new();
    for (p, mode) in &files {
        use std::os::unix::fs::FileTypeExt;
        let Ok(meta) = std::fs::metadata(p) else {
            continue; // gone since it was listed: a transient file
        };
        let name = p.file_name().unwrap().to_string_lossy();
        let (kind, want) = if meta.is_dir() {
            ("folder", 0o750)
        } else if meta.file_type().is_socket() {
            ("socket", 0o600)
        } else if p.starts_with("/dev/shm") {
            ("shared memory", 0o600)
        } else if name.ends_with(".node_monitor") || name.ends_with(".node_monitor_owner_lock") {
            ("node monitor", 0o600)
        } else if p.parent().and_then(|d| d.file_name()) == Some(echelon_bus::CLAIMS_DIR.as_ref()) {
            ("claim", 0o600)
        } else {
            ("static file", 0o400)
        };
        *kinds.entry(kind).or_default() += 1;
        assert_eq!(*mode, want, "{} ({kind}) has mode {mode:o}", p.display());
    }
    eprintln!("modes checked: {kinds:?}");
    for kind in [
        "folder",
        "socket",
        "shared memory",
        "node monitor",
        "static file",
        "claim",
    ] {
        assert!(kinds.contains_key(kind), "no {kind} seen: {kinds:?}");
    }
    for i in ids.iter().rev() {
        swarm.signal(*i, libc::SIGTERM);
    }
    for i in &ids {
        let st = swarm
            .wait(*i, Duration::from_secs(5))
            .expect("exited on SIGTERM");
        assert_eq!(st.code(), Some(0), "exit status {st}");
    }
    // Left: empty folders, and the one management segment.
    let mut left_files = Vec::new();
    let mut stack = vec![root.clone()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            if e.metadata().unwrap().is_dir() {
                stack.push(e.path());
            } else {
                left_files.push(e.path());
            }
        }
    }
    assert!(
        left_files.is_empty(),
        "left after a clean stop: {left_files:?}"
    );
    let shm = echelon_bus::shm_files_of(&swarm.name).unwrap();
    assert!(
        shm.len() == 1 && shm[0].ends_with(".global_mgmt"),
        "shared memory left after a clean stop: {shm:?}"
    );
    // `echelon clean`, as a user runs it, removes the rest.
    let out = Command::new(bin_dir().join("echelon"))
        .args(["clean", "--swarm", &swarm.name])
        .output()
        .expect("echelon clean");
    assert!(out.status.success(), "{out:?}");
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(said.contains("and 1 shared-memory file"), "{said}");
    assert!(echelon_bus::shm_files_of(&swarm.name).unwrap().is_empty());
    assert!(
        !root.exists(),
        "{} left after echelon clean",
        root.display()
    );
}
