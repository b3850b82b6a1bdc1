//! One owner per name, and foreign data on Echelon's topics: each test flies a real swarm in
//! lockstep and makes a mistake a user could make (a second launcher on a swarm name; a second
//! brain, plant, mocap emulator or recorder; a foreign program on a topic), and checks that the
//! mistake is refused (exit 3, naming the holder's pid) or ignored and counted, and that the
//! swarm flies on as if it had not happened: in formation by the truth, nothing crashed, a
//! clean stop. A killed holder frees its name at once: fifty kill-and-restart cycles of one
//! brain each claim it again.

use echelon_bus::{Role, TopicKind, claim_holder, service_name};
use echelon_messages::{Command, CommandMode};
use echelon_tests::faults::{FaultSwarm, SECTION_4, WINDOW, assert_truly_in_formation};
use echelon_tests::{JOIN_WITHIN, assert_matches_reference, bin_dir, echelon_start};
use std::process::{Child, Command as Process, ExitStatus, Stdio};
use std::time::{Duration, Instant};

const WALL: Duration = Duration::from_secs(120);
/// Section 4 converges within ~20 s of its trigger (frame ~416): the mistakes come at 30 s.
const AT: u64 = 1500;
/// Generous: a refused claimant exits within milliseconds.
const REFUSED_WITHIN: Duration = Duration::from_secs(30);
/// The pid that `role`'s claim in `swarm` names, if it is held.
fn holder_pid(swarm: &str, role: &Role) -> Option<u32> {
    claim_holder(swarm, role)
        .unwrap_or_else(|e| panic!("reading {role}'s claim: {e}"))
        .and_then(|h| h.pid)
}

/// Waits (at most [`REFUSED_WITHIN`]) for a child that must exit on its own; kills it and
/// panics if it does not.
fn wait_exit(child: &mut Child, what: &str) -> ExitStatus {
    let deadline = Instant::now() + REFUSED_WITHIN;
    loop {
        if let Some(st) = child.try_wait().expect("try_wait") {
            return st;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{what} did not exit within {REFUSED_WITHIN:?}");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// A stopped process (SIGSTOP), continued (SIGCONT) when dropped, also if the test panics.
struct Stopped(u32);

impl Stopped {
    fn new(pid: u32) -> Self {
        // SAFETY: kill(2) on a child this test started and has not reaped.
        unsafe {
            libc::kill(pid as i32, libc::SIGSTOP);
        }
        Self(pid)
    }
}

impl Drop for Stopped {
    fn drop(&mut self) {
        // SAFETY: as in `Stopped::new`.
        unsafe {
            libc::kill(self.0 as i32, libc::SIGCONT);
        }
    }
}

/// Two `echelon run section-4 --clock lockstep` on one swarm name: the second exits with code
/// 3 at once, naming the first's pid and how to stop it, before it makes anything (no run
/// folder); the first flies on, and its summary is, byte for byte, the solo reference
/// `tests/reference/section-4-seed-1-60s.json`. (The first is held with SIGSTOP while the
/// second tries, so that the second cannot come after the first's ~2-s flight; a pause
/// changes nothing in lockstep.)
#[test]
fn a_second_launcher_on_one_swarm_name_is_refused_and_the_first_flies_as_if_alone() {
    let args = [
        "section-4",
        "--clock",
        "lockstep",
        "--seed",
        "1",
        "--duration-s",
        "60",
    ];
    let first = echelon_start("dupl", &args);
    let pid = first.pid();
    let deadline = Instant::now() + REFUSED_WITHIN;
    while holder_pid(&first.swarm, &Role::Launcher) != Some(pid) {
        assert!(
            Instant::now() < deadline,
            "the first launcher (pid {pid}) did not claim swarm {:?}",
            first.swarm
        );
        std::thread::sleep(Duration::from_millis(2));
    }
    let second_dir = first.dir.path().join("second-run");
    let out = {
        let _stopped = Stopped::new(pid);
        let mut second = Process::new(bin_dir().join("echelon"))
            .arg("run")
            .args(args)
            .args(["--quiet", "--swarm", &first.swarm])
            .arg("--run-dir")
            .arg(&second_dir)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("the second echelon run");
        wait_exit(&mut second, "the second echelon run");
        second.wait_with_output().expect("its output")
    };
    let stderr = String::from_utf8_lossy(&out.stderr);
    eprintln!("the second launcher said: {stderr}");
    assert_eq!(out.status.code(), Some(3), "{stderr}");
    let said = format!(
        "echelon: swarm {:?}: the launcher (echelon run) is already running as pid {pid}; stop it with kill {pid} or pick another --swarm",
        first.swarm
    );
    assert!(stderr.contains(&said), "not {said:?} in {stderr:?}");
    assert!(
        !second_dir.exists(),
        "the refused launcher made {}",
        second_dir.display()
    );
    let run = first.finish();
    assert_matches_reference(&run, "section-4-seed-1-60s.json");
}

/// `echelon run` on a swarm name where a process of its scenario was started by hand (f1's
/// brain, waiting for its clock) is refused with code 3 at once, naming that process's pid, and
/// starts nothing (no run folder); the hand-started brain runs on.
#[test]
fn a_launch_over_a_hand_started_vehicle_is_refused() {
    let mut swarm = echelon_tests::Swarm::new("hand");
    let f1 = swarm.start(
        "f1",
        "follower-proc",
        &[
            "--scenario",
            "section-4",
            "--clock",
            "lockstep",
            "--vehicle",
            "f1",
        ],
    );
    let pid = swarm.pid(f1);
    let deadline = Instant::now() + REFUSED_WITHIN;
    while holder_pid(&swarm.name, &Role::Brain("f1".into())) != Some(pid) {
        assert!(
            swarm.wait(f1, Duration::ZERO).is_none(),
            "{}",
            swarm.log(f1)
        );
        assert!(Instant::now() < deadline, "f1's brain did not claim");
        std::thread::sleep(Duration::from_millis(5));
    }
    let run_dir = swarm.dir.path().join("run");
    let mut launch = Process::new(bin_dir().join("echelon"))
        .args([
            "run",
            "section-4",
            "--clock",
            "lockstep",
            "--quiet",
            "--swarm",
        ])
        .arg(&swarm.name)
        .arg("--run-dir")
        .arg(&run_dir)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("echelon run");
    wait_exit(&mut launch, "echelon run");
    let out = launch.wait_with_output().expect("its output");
    let stderr = String::from_utf8_lossy(&out.stderr);
    eprintln!("echelon run said: {stderr}");
    assert_eq!(out.status.code(), Some(3), "{stderr}");
    let said = format!(
        "echelon: swarm {:?}: vehicle f1's brain is already running as pid {pid}; stop it with kill {pid}",
        swarm.name
    );
    assert!(stderr.contains(&said), "not {said:?} in {stderr:?}");
    assert!(
        !run_dir.exists(),
        "the refused launcher made {}",
        run_dir.display()
    );
    assert!(
        swarm.wait(f1, Duration::ZERO).is_none(),
        "the hand-started brain stopped"
    );
    assert_eq!(
        holder_pid(&swarm.name, &Role::Launcher),
        None,
        "the refused launcher's claim is left"
    );
}

/// A swarm started by hand flies; a second follower-proc for f1, a second plant-proc for f1, a
/// second mocap-emulator and a second recorder with the same observer name are each started
/// with the first's arguments: each exits with code 3, saying which name the first holds, its
/// pid and how to stop it (the recorder before it makes a file); `echelon clean` on the
/// flying swarm is refused, naming the processes that hold its names. The first of each flies on:
/// the formation is in formation by the truth over the next 5 s. Then f1's plant is killed
/// with SIGKILL and started again at once: the restarted plant claims its name (its claim
/// names its pid) and the formation is back (30 s later, by the brains and by the truth).
#[test]
fn a_second_brain_plant_mocap_or_recorder_is_refused_and_the_first_flies_on() {
    let mut s = FaultSwarm::start("dupp", "section-4");
    s.run_to(AT, WALL);
    assert!(s.all_in_formation(0.05), "{:?}", s.states());
    let swarm = s.swarm.name.clone();
    let cases = [
        ("brain:f1", Role::Brain("f1".into())),
        ("plant:f1", Role::Plant("f1".into())),
        ("mocap", Role::Mocap),
        ("recorder", Role::Recorder("recorder".into())),
    ];
    for (name, role) in &cases {
        let holder = s.pid(name);
        assert_eq!(holder_pid(&swarm, role), Some(holder), "{role}'s claim");
        let i = s.start_second(name);
        let st = s
            .fly_until_exit(i, REFUSED_WITHIN)
            .unwrap_or_else(|| panic!("a second {name} was not refused"));
        let log = s.swarm.log(i);
        eprintln!("a second {name} said: {log}");
        assert_eq!(st.code(), Some(3), "a second {name}: {log}");
        let said = format!(
            "swarm {swarm:?}: {role} is already running as pid {holder}; stop it with kill {holder} or pick another --swarm"
        );
        assert!(log.contains(&said), "not {said:?} in {log:?}");
        assert!(s.alive(name), "the first {name} stopped");
        assert_eq!(
            holder_pid(&swarm, role),
            Some(holder),
            "{role}'s claim moved"
        );
    }
    // `echelon clean` on the flying swarm: refused, naming who holds its names; nothing removed.
    let out = Process::new(bin_dir().join("echelon"))
        .args(["clean", "--swarm", &swarm])
        .output()
        .expect("echelon clean");
    let said = String::from_utf8_lossy(&out.stderr);
    eprintln!("echelon clean said: {said}");
    assert_eq!(out.status.code(), Some(1), "{said}");
    let f1 = s.pid("brain:f1");
    assert!(
        said.contains(&format!("swarm {swarm:?} is in use: "))
            && said.contains(&format!("vehicle f1's brain runs as pid {f1}")),
        "{said}"
    );
    let second_file = s.recording.with_file_name("recording-1.mcap");
    assert!(
        !second_file.exists(),
        "the refused recorder made {}",
        second_file.display()
    );
    s.run_to(s.frame + 20, WALL);
    assert!(s.all_in_formation(0.05), "{:?}", s.states());
    let refused_to = s.fly_window(WALL);
    // A holder killed with SIGKILL frees its name by itself: started again at once, it claims.
    s.kill("plant:f1");
    s.restart("plant:f1");
    let pid = s.pid("plant:f1");
    let deadline = Instant::now() + REFUSED_WITHIN;
    while holder_pid(&swarm, &Role::Plant("f1".into())) != Some(pid) {
        assert!(s.alive("plant:f1"), "{}", s.log("plant:f1"));
        assert!(
            Instant::now() < deadline,
            "the restarted plant did not claim"
        );
        s.idle(Duration::from_millis(5));
    }
    // The airframe restarted on the floor; its brain may not leave `formation` (its own pose
    // was lost for a few frames only): 30 s to climb back before it is judged.
    s.run_to(s.frame + 1500, WALL);
    assert!(
        s.run_until(2000, |s| s.all_in_formation(0.05)),
        "not back in formation: {:?}",
        s.states()
    );
    let to = s.fly_window(WALL);
    let rec = s.finish_clean();
    assert_truly_in_formation(
        &rec,
        &s,
        refused_to,
        &SECTION_4,
        "after the refused second processes",
    );
    assert_truly_in_formation(&rec, &s, to, &SECTION_4, "after f1's plant was restarted");
}

/// Fifty fast restarts: f1's brain is killed with SIGKILL and started again at once, fifty
/// times. Every restart claims the name (its claim names its pid and its bus node) without
/// waiting for anything; every tenth flies (reports a status) before it is killed; the others
/// are killed as soon as they claimed. After the fiftieth, which is left alone, the formation
/// is back (every brain in formation within 80 s of sim time, and by the truth over the next
/// 5 s); nothing else crashed, no dead node is left for anyone to clean up, and everything
/// stops cleanly.
#[test]
fn fifty_fast_restarts() {
    let mut s = FaultSwarm::start("fifty", "section-4");
    s.run_to(AT, WALL);
    assert!(s.all_in_formation(0.05), "{:?}", s.states());
    let swarm = s.swarm.name.clone();
    let role = Role::Brain("f1".into());
    for round in 0..50 {
        s.kill("brain:f1");
        s.restart("brain:f1");
        let pid = s.pid("brain:f1");
        let deadline = Instant::now() + REFUSED_WITHIN;
        loop {
            let holder = claim_holder(&swarm, &role).expect("f1's brain's claim");
            if holder.is_some_and(|h| h.pid == Some(pid) && h.node.is_some()) {
                break;
            }
            assert!(
                s.alive("brain:f1"),
                "round {round}: the restarted brain exited: {}",
                s.log("brain:f1")
            );
            assert!(
                Instant::now() < deadline,
                "round {round}: the restarted brain (pid {pid}) did not claim f1: {holder:?}\n{}",
                echelon_tests::where_is(pid)
            );
            s.idle(Duration::from_millis(2));
        }
        if round % 10 == 9 {
            let from = s.frame;
            let took = s.fly_until_within(JOIN_WITHIN, |s| {
                s.traces["f1"].last().is_some_and(|(f, ..)| f > from + 1)
            });
            if let Some((wall, frames)) = took {
                eprintln!(
                    "round {round}: the restarted brain's first status after {wall:?} ({frames} frames)"
                );
                continue;
            }
            // Which side took nothing: the test's subscriber before and after a new one (the
            // brain's log says what its own clock subscriber saw).
            let before = s.status_counters("f1");
            let probe = s.fresh_status_probe("f1");
            panic!(
                "round {round}: the restarted brain reports nothing within {JOIN_WITHIN:?}: the test's f1 status subscriber: {before}; {probe}; then {}; the test maps removed files {:?}\nthe brain's log: {}\n{}\nthe mocap: {}",
                s.status_counters("f1"),
                echelon_tests::removed_shm_maps(std::process::id()),
                s.log("brain:f1"),
                echelon_tests::where_is(pid),
                echelon_tests::where_is(s.pid("mocap"))
            );
        }
    }
    assert!(
        s.run_until(4000, |s| s.all_in_formation(0.05)),
        "not back in formation after fifty restarts: {:?}",
        s.traces
            .iter()
            .map(|(n, t)| (n.clone(), t.last()))
            .collect::<std::collections::BTreeMap<_, _>>()
    );
    let to = s.fly_window(WALL);
    assert_eq!(s.stale_nodes(), 0, "dead nodes left behind");
    let rec = s.finish_clean();
    assert_truly_in_formation(
        &rec,
        &s,
        to,
        &SECTION_4,
        "after fifty restarts of f1's brain",
    );
}

/// A payload of Echelon's command type name with another size.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
struct ShortCommand {
    frame: u64,
}

// SAFETY: a plain #[repr(C)] integer, no pointers (what ZeroCopySend requires).
unsafe impl iceoryx2::prelude::ZeroCopySend for ShortCommand {
    unsafe fn type_name() -> &'static str {
        "echelon::Command.v1"
    }
}

/// Echelon's command layout under another type name.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
struct RenamedCommand(Command);

// SAFETY: the layout of echelon_messages::Command, itself ZeroCopySend.
unsafe impl iceoryx2::prelude::ZeroCopySend for RenamedCommand {
    unsafe fn type_name() -> &'static str {
        "other::Command"
    }
}

/// A foreign program (iceoryx2 used directly, with the swarm's own configuration from
/// echelon_bus) opens f1's command topic and the leader's pose topic with another type name or
/// another payload size, as a publisher would: iceoryx2 refuses every open with
/// `IncompatibleTypes`, and the swarm flies on in formation (by the truth over the next 5 s),
/// nothing crashed.
#[test]
fn a_topic_opened_with_another_type_is_refused_and_the_owner_flies_on() {
    use iceoryx2::prelude::{NodeBuilder, ServiceName, SignalHandlingMode, ipc};
    use iceoryx2::service::builder::publish_subscribe::{
        PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
    };
    let mut s = FaultSwarm::start("ftype", "section-4");
    s.run_to(AT, WALL);
    assert!(s.all_in_formation(0.05), "{:?}", s.states());
    let config = s.bus().iceoryx2_config().clone();
    let node = NodeBuilder::new()
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .expect("a foreign node in the swarm's namespace");
    let mut refused = 0;
    for (vehicle, kind) in [("f1", TopicKind::Cmd), ("leader", TopicKind::Pose)] {
        let topic = service_name(&s.swarm.name, vehicle, kind);
        let name = ServiceName::new(&topic).expect("service name");
        let open = node.service_builder(&name);
        let short = open.publish_subscribe::<ShortCommand>().open().err();
        assert_eq!(
            short,
            Some(PublishSubscribeOpenError::IncompatibleTypes),
            "{topic}: opened with another size"
        );
        let open = node.service_builder(&name);
        let renamed = open.publish_subscribe::<RenamedCommand>().open_or_create();
        assert!(
            matches!(
                renamed.as_ref().err(),
                Some(
                    PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                        PublishSubscribeOpenError::IncompatibleTypes
                    )
                )
            ),
            "{topic}: opened with another type name: {:?}",
            renamed.err()
        );
        refused += 2;
        eprintln!("{topic}: both foreign opens refused with IncompatibleTypes");
    }
    assert_eq!(refused, 4);
    drop(node);
    s.run_to(s.frame + 20, WALL);
    assert!(s.all_in_formation(0.05), "{:?}", s.states());
    let to = s.fly_window(WALL);
    let rec = s.finish_clean();
    assert_truly_in_formation(&rec, &s, to, &SECTION_4, "after the foreign opens");
}

/// `n` from "ignored <n> commands on" in a plant's log.
fn ignored_commands(log: &str) -> Option<u64> {
    let (_, rest) = log.split_once("ignored ")?;
    rest.split_whitespace().next()?.parse().ok()
}

/// A foreign publisher floods f1's command topic with full-thrust, full-roll-rate commands (ten
/// per frame, stamped with the current frame, as a second brain would) while f1's brain lives:
/// f1's plant ignores them (f1 is in formation by the truth over those 5 s), says once in its
/// log whom it ignores and whose commands it takes, and at its end how many it ignored (at
/// least one, at most as many as were sent) and from whom. Still flooding, f1's brain is
/// killed (its plant's failsafe descends) and started again 2 s later: the new brain's
/// commands are accepted (the formation is back, by the brains and by the truth).
#[test]
fn a_foreign_publisher_on_a_vehicles_commands_is_ignored_and_counted() {
    let mut s = FaultSwarm::start("fcmd", "section-4");
    s.run_to(AT, WALL);
    assert!(s.all_in_formation(0.05), "{:?}", s.states());
    let brain = s.pid("brain:f1");
    let mut foreign = s
        .bus()
        .publisher::<Command>("f1", TopicKind::Cmd)
        .expect("a foreign command publisher");
    let mut sent = 0u64;
    let mut flood = |s: &mut FaultSwarm| {
        for _ in 0..10 {
            let c = Command {
                frame: s.frame,
                time_s: s.frame as f64 * 0.02,
                thrust_n: 3.924,
                body_rate_body_radps: [3.0, 0.0, 0.0],
                mode: CommandMode::ThrustBodyRates as u8,
                ..Command::default()
            };
            foreign.publish(&c).expect("publish");
            sent += 1;
        }
        s.run_to(s.frame + 1, WALL);
    };
    let start = s.frame;
    while s.frame < start + WINDOW + 5 {
        flood(&mut s);
    }
    assert!(
        s.all_in_formation(0.05),
        "the foreign commands moved f1: {:?}",
        s.states()
    );
    let flooded_to = start + WINDOW;
    s.kill("brain:f1");
    // Long enough for f1's last statuses to be stale (its plant's failsafe takes over).
    for _ in 0..100 {
        flood(&mut s);
    }
    s.restart("brain:f1");
    let restarted = s.frame;
    while !s.all_in_formation(0.05) {
        assert!(
            s.frame < restarted + 2000,
            "not back in formation after f1's brain restarted: {:?}",
            s.states()
        );
        flood(&mut s);
    }
    for _ in 0..WINDOW + 5 {
        flood(&mut s);
    }
    let to = s.frame - 5;
    drop(foreign);
    let rec = s.finish_clean();
    let plant_log = s.log("plant:f1");
    eprintln!("f1's plant said: {plant_log}");
    let topic = service_name(&s.swarm.name, "f1", TopicKind::Cmd);
    let me = std::process::id();
    let first = format!(
        "plant f1: ignoring commands on {topic:?} from pid {me}: only vehicle f1's brain (pid {brain}) publishes them"
    );
    assert!(plant_log.contains(&first), "not {first:?} in {plant_log}");
    assert_eq!(
        plant_log.matches("plant f1: ignoring commands").count(),
        1,
        "said more than once: {plant_log}"
    );
    let n = ignored_commands(&plant_log)
        .unwrap_or_else(|| panic!("no count of ignored commands in {plant_log}"));
    assert!(
        (1..=sent).contains(&n),
        "ignored {n} of {sent} foreign commands"
    );
    assert!(
        plant_log.contains(&format!("from foreign publishers: pid {me} ({n})")),
        "the count does not name pid {me}: {plant_log}"
    );
    eprintln!("f1's plant ignored {n} of the {sent} foreign commands");
    assert_truly_in_formation(
        &rec,
        &s,
        flooded_to,
        &SECTION_4,
        "under the foreign commands",
    );
    assert_truly_in_formation(
        &rec,
        &s,
        to,
        &SECTION_4,
        "after f1's brain restarted, still flooded",
    );
}
