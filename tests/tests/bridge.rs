//! One swarm across hosts over the Zenoh bridge (`echelon-bridge`). Hosts are network
//! namespaces made by the test ([`echelon_tests::hosts`]; root only, else skipped with a
//! notice, and never skipped under CI), each with its own iceoryx2 root and prefix, so nothing
//! passes between them but their link.

use std::collections::BTreeMap;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use echelon_bus::{Bus, CLOCK_SOURCE, Subscriber, TopicKind};
use echelon_core::scenario::{HostConfig, Scenario};
use echelon_messages::{BrainState, Pose, Status, Tick, Truth};
use echelon_tests::hosts::Hosts;
use echelon_tests::{Swarm, assert_summary_matches_reference, refs, write_scenario};

const VEHICLES: [&str; 3] = ["leader", "f1", "f2"];

/// One test of this file at a time: each flies 8 to 12 processes (two swarms for the lockstep
/// comparison), in real time for most, and several at once on 2 cores starve each other.
fn serial() -> echelon_tests::lock::TestLock {
    echelon_tests::lock::exclusive("bridge")
}
const COMMON: [&str; 4] = ["--scenario", "section-4", "--clock", "lockstep"];
/// Frames flown: the trigger (35) fires and the followers fly in formation for most of it.
const FRAMES: u64 = 1200;

fn with(extra: &[&str]) -> Vec<String> {
    COMMON.iter().chain(extra).map(|s| s.to_string()).collect()
}

/// The flags of a real-time flight of `scenario` (a name or a file).
fn real_time(scenario: &str) -> Vec<String> {
    ["--scenario", scenario, "--clock", "real-time"]
        .iter()
        .map(|s| s.to_string())
        .collect()
}

/// Starts vehicle `v`'s plant and brain (`leader-proc` for the leader, else `follower-proc`)
/// on host `host` with `common` (the scenario and the clock) and `--vehicle v`; returns their
/// indices.
fn start_vehicle(hosts: &mut Hosts, host: usize, v: &str, common: &[String]) -> [usize; 2] {
    let mut args = common.to_vec();
    args.extend(["--vehicle".to_string(), v.to_string()]);
    let brain = if v == "leader" {
        "leader-proc"
    } else {
        "follower-proc"
    };
    [
        hosts.start(host, &format!("plant-{v}"), "plant-proc", &refs(&args)),
        hosts.start(host, v, brain, &refs(&args)),
    ]
}

/// What a lockstep flight did: every plant's truth of every frame, and each follower's last
/// status.
struct Flight {
    truths: BTreeMap<(String, u64), Truth>,
    last_status: BTreeMap<String, Status>,
    /// Frames per second of wall time from frame 0 on (printed, never judged).
    frames_per_s: f64,
}

/// Flies until the mocap (process `mocap` of `swarm`) has published `FRAMES` frames, as the
/// lockstep observer "obs" on `bus`: the clock waits for its acknowledgements, so nothing is
/// lost from its queues.
fn observe(bus: &Bus, swarm: &mut Swarm, mocap: usize) -> Flight {
    let mut ack = bus.publisher::<Tick>("obs", TopicKind::Frame).expect("ack");
    let mut tick = bus
        .subscriber::<Tick>(CLOCK_SOURCE, TopicKind::Frame)
        .expect("clock");
    let mut truths: Vec<Subscriber<Truth>> = VEHICLES
        .iter()
        .map(|v| bus.subscriber::<Truth>(v, TopicKind::Truth).expect("truth"))
        .collect();
    let mut statuses: Vec<Subscriber<Status>> = VEHICLES
        .iter()
        .map(|v| {
            bus.subscriber::<Status>(v, TopicKind::Status)
                .expect("status")
        })
        .collect();
    let mut flight = Flight {
        truths: BTreeMap::new(),
        last_status: BTreeMap::new(),
        frames_per_s: 0.0,
    };
    let mut first: Option<Instant> = None;
    let deadline = Instant::now() + Duration::from_secs(240);
    let mut newest = 0;
    while newest + 1 < FRAMES {
        assert!(
            Instant::now() < deadline,
            "at frame {newest} after 240 s\n{}",
            swarm.report()
        );
        for (v, sub) in VEHICLES.iter().zip(&mut truths) {
            sub.drain(|t| {
                flight.truths.insert((v.to_string(), t.frame), t);
            });
        }
        for (v, sub) in VEHICLES.iter().zip(&mut statuses) {
            if let Some(s) = sub.latest() {
                flight.last_status.insert(v.to_string(), s);
            }
        }
        if let Some(t) = tick.latest() {
            first.get_or_insert_with(Instant::now);
            newest = t.frame;
            ack.publish(&t.acknowledgement()).expect("acknowledging");
        } else if swarm.wait(mocap, Duration::from_millis(1)).is_some() {
            panic!("the mocap exited at frame {newest}\n{}", swarm.report());
        }
    }
    if let Some(f) = first {
        flight.frames_per_s = newest as f64 / f.elapsed().as_secs_f64();
    }
    flight
}

/// Flies the Section 4 swarm in lockstep with f1 (brain and plant) on host b and everything
/// else on host a, the bridges already running, as [`observe`] on host a; checks that f1 ends
/// in formation.
fn fly_f1_on_b(hosts: &mut Hosts) -> Flight {
    start_vehicle(hosts, 1, "f1", &with(&[]));
    for v in ["leader", "f2"] {
        start_vehicle(hosts, 0, v, &with(&[]));
    }
    let mocap = hosts.start(0, "mocap", "mocap-emulator", &refs(&mocap_args()));
    let bus = hosts.bus(0, "test-observer");
    let flight = observe(&bus, &mut hosts.swarm, mocap);
    drop(bus);
    let f1 = &flight.last_status["f1"];
    assert_eq!(
        BrainState::try_from(f1.state).ok(),
        Some(BrainState::Formation),
        "f1 on host b is not in formation at frame {}\n{}",
        f1.frame,
        hosts.swarm.report()
    );
    flight
}

fn mocap_args() -> Vec<String> {
    with(&["--expect", "3", "--observers", "obs", "--frames", "100000"])
}

/// The physical state of a truth, bit for bit (its wall stamp aside).
fn state_bits(t: &Truth) -> Vec<u64> {
    t.position_ned_m
        .iter()
        .chain(&t.velocity_ned_mps)
        .chain(&t.attitude_wxyz)
        .chain(&t.angular_velocity_body_radps)
        .map(|x| x.to_bits())
        .collect()
}

/// The Section 4 swarm in lockstep, once on one host and once with f1 (brain and plant) on a
/// second host behind the bridge: the same seed gives the same flight, bit for bit, frame by
/// frame, for every vehicle; and f1 flies in formation from across the link.
#[test]
fn lockstep_across_two_hosts_is_the_one_host_flight_bit_for_bit() {
    let _serial = serial();
    let Some(mut hosts) = Hosts::new("bridge2", &["a", "b"]) else {
        return;
    };
    // On one host: the reference.
    let mut one = Swarm::new("bridge1");
    let mocap = one.start("mocap", "mocap-emulator", &refs(&mocap_args()));
    for v in VEHICLES {
        one.start(
            &format!("plant-{v}"),
            "plant-proc",
            &refs(&with(&["--vehicle", v])),
        );
        let brain = if v == "leader" {
            "leader-proc"
        } else {
            "follower-proc"
        };
        one.start(v, brain, &refs(&with(&["--vehicle", v])));
    }
    let bus = Bus::open(&one.name, "test-observer").expect("bus");
    let reference = observe(&bus, &mut one, mocap);
    drop(bus);
    drop(one);

    // On two hosts: f1 on b, everything else on a.
    let listen = format!("tcp/{}:7447", hosts.hub_address_for(1));
    hosts.start(
        0,
        "bridge-a",
        "echelon-bridge",
        &["--host", "a", "--listen", &listen],
    );
    hosts.start(
        1,
        "bridge-b",
        "echelon-bridge",
        &["--host", "b", "--connect", &listen],
    );
    let across = fly_f1_on_b(&mut hosts);
    let mut compared = 0;
    for v in VEHICLES {
        for frame in 0..FRAMES - 1 {
            let key = (v.to_string(), frame);
            let (Some(r), Some(a)) = (reference.truths.get(&key), across.truths.get(&key)) else {
                panic!(
                    "{v}'s truth of frame {frame} missing: one host {}, two hosts {}",
                    reference.truths.contains_key(&key),
                    across.truths.contains_key(&key)
                );
            };
            assert_eq!(
                state_bits(r),
                state_bits(a),
                "{v} at frame {frame}: one host {r:?}\ntwo hosts {a:?}"
            );
            compared += 1;
        }
    }
    assert_eq!(compared, 3 * (FRAMES - 1) as usize);
    eprintln!(
        "lockstep, {FRAMES} frames: one host {:.0} frames/s, two hosts {:.0} frames/s",
        reference.frames_per_s, across.frames_per_s
    );
}

/// What a test does to the link between the leader's host and the others for 2 s.
#[derive(Debug, Clone, Copy)]
enum Cut {
    /// `ip link set … down`, then up.
    LinkDown,
    /// The leader host's bridge killed with SIGKILL, then started again with the same flags.
    BridgeKilled,
}

/// How long the cut lasts.
const CUT: Duration = Duration::from_secs(2);
/// Wall time a real-time swarm gets to reach formation, and to come back to it.
const REAL_TIME_BUDGET: Duration = Duration::from_secs(90);

/// The newest state of each brain, from its status on host b, with the frame it changed.
#[derive(Default)]
struct Seen {
    state: BTreeMap<String, (BrainState, u64)>,
    /// Frames (of the mocap, on host b) at which each follower first held after the cut.
    first_hold: BTreeMap<String, u64>,
    /// The newest leader status frame that reached host b.
    leader_frame: u64,
    /// Consecutive frames (of f1's statuses) f1 and f2 were both in formation.
    formation_frames: u64,
}

impl Seen {
    /// Takes every status that arrived. `formation_frames` counts f1's frames (not calls)
    /// with both followers' newest state in formation.
    fn take(&mut self, subs: &mut [(String, Subscriber<Status>)], watching_for_hold: bool) {
        for (v, sub) in subs.iter_mut() {
            sub.drain(|s| {
                let st = BrainState::try_from(s.state).unwrap_or(BrainState::Waiting);
                if v == "leader" {
                    self.leader_frame = self.leader_frame.max(s.frame);
                } else if watching_for_hold && st == BrainState::Hold {
                    self.first_hold.entry(v.clone()).or_insert(s.frame);
                }
                self.state.insert(v.clone(), (st, s.frame));
                if v == "f1" {
                    let both = ["f1", "f2"].iter().all(|f| {
                        self.state
                            .get(*f)
                            .is_some_and(|(s, _)| *s == BrainState::Formation)
                    });
                    self.formation_frames = if both { self.formation_frames + 1 } else { 0 };
                }
            });
        }
    }
}

/// `echelon run --host a` and `echelon run --host b` of one scenario file (Section 4 with f1 and
/// f2 on host b, seed 1, 60 s in lockstep) fly one swarm: each starts its host's share and its
/// bridge, b's launcher ends with the flight and says where the summary is, and the summary
/// that a's launcher gathers is, byte for byte, the committed one-host reference of the same
/// seed (`tests/reference/section-4-seed-1-60s.json`, which `section_4_experiment_in_lockstep`
/// checks on one host).
#[test]
fn echelon_run_on_each_host_flies_the_one_host_summary() {
    let _serial = serial();
    let Some(mut hosts) = Hosts::new("runhosts", &["a", "b"]) else {
        return;
    };
    let mut scenario = Scenario::parse_builtin("section-4").expect("built-in");
    scenario.hosts = [0, 1]
        .into_iter()
        .map(|i| HostConfig {
            name: hosts.hosts()[i].name.clone(),
            endpoint: format!("tcp/{}:7447", hosts.hosts()[i].address),
            listen: None,
        })
        .collect();
    for v in &mut scenario.vehicles[1..] {
        v.host = Some("b".into());
    }
    let dir = hosts.swarm.dir.path().to_path_buf();
    let file = write_scenario(&dir, "two-hosts", &scenario.to_toml());
    let swarm = hosts.name();
    let summary = dir.join("summary.json").display().to_string();
    let run = |host: &str| -> Vec<String> {
        let run_dir = dir.join(format!("run-{host}")).display().to_string();
        [
            "run",
            &file,
            "--host",
            host,
            "--swarm",
            &swarm,
            "--clock",
            "lockstep",
            "--seed",
            "1",
            "--duration-s",
            "60",
            "--barrier-timeout-ms",
            "20000",
            "--quiet",
            "--run-dir",
            &run_dir,
        ]
        .iter()
        .map(|s| s.to_string())
        .collect()
    };
    // b first: its launcher waits for a's clock.
    let b = hosts.start_exactly(1, "run-b", "echelon", &refs(&run("b")));
    let mut on_a = run("a");
    on_a.extend(["--summary".to_string(), summary.clone()]);
    let a = hosts.start_exactly(0, "run-a", "echelon", &refs(&on_a));
    for (i, host) in [(a, "a"), (b, "b")] {
        let status = hosts.swarm.wait(i, Duration::from_secs(240));
        assert!(
            status.is_some_and(|s| s.success()),
            "echelon run --host {host}: {status:?}\n{}",
            hosts.swarm.report()
        );
    }
    let log_b = hosts.swarm.log(b);
    assert!(
        log_b
            .contains("vehicles f1, f2; the mocap, the recorder and the summary are on host \"a\"")
            && log_b.contains("summary: gathered on host \"a\""),
        "{log_b}"
    );
    for bridge in ["run-a", "run-b"] {
        let log = std::fs::read_to_string(dir.join(bridge).join("logs").join("bridge.log"))
            .expect("the bridge's log");
        // No conflicts: a bridge never takes its own samples back (Zenoh's locality).
        assert!(
            log.contains("echelon-bridge: stopped:")
                && log.contains(" 0 refused")
                && log.contains(" 0 conflicts"),
            "{log}"
        );
    }
    let summary_json = std::fs::read_to_string(&summary).expect("a's summary");
    assert_summary_matches_reference(&summary_json, "section-4-seed-1-60s.json");
}

/// The Section 4 swarm in real time, the leader (brain and plant) on host a, the mocap and both
/// followers on host b, cut apart for 2 s (`cut`). The followers hold within 3 frames of the
/// leader's last status that reached them; the leader's plant, without commands (its poses
/// come from b), goes into its failsafe; when the link returns everything rejoins without a
/// restart: both followers back in formation, the leader's brain and plant the same processes.
fn cut_for_2_s(cut: Cut) {
    let _serial = serial();
    let Some(mut hosts) = Hosts::new("bridgecut", &["a", "b"]) else {
        return;
    };
    let rt = real_time("section-4");
    let endpoint = format!("tcp/{}:7447", hosts.hub_address_for(1));
    let bridge_a_args = ["--host", "a", "--listen", endpoint.as_str()];
    let mut bridge_a = hosts.start(0, "bridge-a", "echelon-bridge", &bridge_a_args);
    hosts.start(
        1,
        "bridge-b",
        "echelon-bridge",
        &["--host", "b", "--connect", &endpoint],
    );
    let mut procs = start_vehicle(&mut hosts, 0, "leader", &rt).to_vec();
    for f in ["f1", "f2"] {
        procs.extend(start_vehicle(&mut hosts, 1, f, &rt));
    }
    procs.push(hosts.start(1, "mocap", "mocap-emulator", &refs(&rt)));
    let bus_b = hosts.bus(1, "test-observer");
    let bus_a = hosts.bus(0, "test-observer");
    let mut statuses: Vec<(String, Subscriber<Status>)> = VEHICLES
        .iter()
        .map(|v| {
            let s = bus_b
                .subscriber::<Status>(v, TopicKind::Status)
                .expect("status");
            (v.to_string(), s)
        })
        .collect();
    let mut leader_truth = bus_a
        .subscriber::<Truth>("leader", TopicKind::Truth)
        .expect("leader truth");
    let mut seen = Seen::default();
    let alive = |hosts: &mut Hosts, procs: &[usize]| {
        for &p in procs {
            assert!(
                hosts.swarm.wait(p, Duration::ZERO).is_none(),
                "a process exited\n{}",
                hosts.swarm.report()
            );
        }
    };
    // 1. In formation, 100 frames on end.
    let started = Instant::now();
    while seen.formation_frames < 100 {
        assert!(
            started.elapsed() < REAL_TIME_BUDGET,
            "not in formation after {REAL_TIME_BUDGET:?}: {:?}\n{}",
            seen.state,
            hosts.swarm.report()
        );
        alive(&mut hosts, &procs);
        seen.take(&mut statuses, false);
        std::thread::sleep(Duration::from_millis(20));
    }
    // 2. The cut.
    let pids: Vec<u32> = procs.iter().map(|&p| hosts.swarm.pid(p)).collect();
    seen.take(&mut statuses, false);
    match cut {
        Cut::LinkDown => hosts.set_link(1, false),
        Cut::BridgeKilled => hosts.swarm.signal(bridge_a, libc::SIGKILL),
    }
    let cut_at = Instant::now();
    let mut failsafe = false;
    while cut_at.elapsed() < CUT {
        seen.take(&mut statuses, true);
        leader_truth.drain(|t| failsafe |= t.flags & Truth::FAILSAFE != 0);
        std::thread::sleep(Duration::from_millis(5));
    }
    let last_leader = seen.leader_frame;
    match cut {
        Cut::LinkDown => hosts.set_link(1, true),
        Cut::BridgeKilled => {
            assert!(hosts.swarm.wait(bridge_a, Duration::from_secs(5)).is_some());
            bridge_a = hosts.start(0, "bridge-a2", "echelon-bridge", &bridge_a_args);
        }
    }
    assert!(
        failsafe,
        "the leader's plant never went into its failsafe in the {CUT:?} without commands"
    );
    for f in ["f1", "f2"] {
        let hold = seen.first_hold.get(f).copied().unwrap_or_else(|| {
            panic!(
                "{f} never held while cut off its leader ({:?})\n{}",
                seen.state,
                hosts.swarm.report()
            )
        });
        assert!(
            hold <= last_leader + 3,
            "{f} held at frame {hold}, the leader's last status at {last_leader}"
        );
    }
    // 3. Back: both followers in formation again, 100 frames on end, nothing restarted.
    let back = Instant::now();
    seen.formation_frames = 0;
    let mut failsafe_after = true;
    while seen.formation_frames < 100 {
        assert!(
            back.elapsed() < REAL_TIME_BUDGET,
            "not back in formation {REAL_TIME_BUDGET:?} after the cut: {:?}\n{}",
            seen.state,
            hosts.swarm.report()
        );
        alive(&mut hosts, &procs);
        seen.take(&mut statuses, false);
        leader_truth.drain(|t| failsafe_after = t.flags & Truth::FAILSAFE != 0);
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(
        !failsafe_after,
        "the leader's plant is still in its failsafe"
    );
    let now: Vec<u32> = procs.iter().map(|&p| hosts.swarm.pid(p)).collect();
    assert_eq!(pids, now, "a process was replaced");
    assert!(hosts.swarm.wait(bridge_a, Duration::ZERO).is_none());
    eprintln!(
        "{cut:?}: leader's last status at frame {last_leader}, holds at {:?}, back in formation {:?} after the cut ended",
        seen.first_hold,
        back.elapsed()
    );
}

#[test]
fn the_link_cut_for_2_s_in_real_time() {
    cut_for_2_s(Cut::LinkDown);
}

#[test]
fn the_leader_hosts_bridge_killed_and_restarted_in_real_time() {
    cut_for_2_s(Cut::BridgeKilled);
}

/// Frames over which the added-latency test averages the errors at each delay, after
/// [`SETTLE_FRAMES`] at that delay.
const MEASURED_FRAMES: usize = 250;
/// Frames flown at a new delay before its errors count.
const SETTLE_FRAMES: usize = 100;
/// The added latencies, one way, of one flight, in this order (0 again at the end: the errors
/// also fall with the time flown in formation, and the last step shows which part was delay).
const DELAYS_MS: [u64; 5] = [0, 5, 20, 50, 0];
/// Bounds of the added-latency test at every delay, m: the followers' mean formation error and
/// the leader's mean tracking error (measured in five runs on 2026-12-20 and 21: at most 0.016 m
/// and 0.70 m, the latter at 50 ms, where the leader's own loop runs through the link twice on
/// a loaded machine; README, "Across hosts").
const MAX_FORMATION_ERROR_M: f64 = 0.05;
const MAX_TRACKING_ERROR_M: f64 = 1.0;

/// Frames (200 ms) the test adds to `formation.status_stale_frames` and
/// `formation.leader_lost_frames` for the bridges' own delay on a loaded, shared machine: on
/// 2026-12-21 (futex floor 36-47 µs) their frame to command p99 was 27-60 ms with 3 vehicles
/// (`echelon-bench bridge`), and with 0 or 2 frames of slack a follower held in 2 of 4 runs.
/// What the test measures is the formation's errors against the added delay, not the
/// hold thresholds.
const SLACK_FRAMES: u32 = 10;

/// `formation.status_stale_frames` for a link with `delay` each way: the default 2, plus the
/// frames (20 ms) of the leader's round trip (its poses out and its status back), plus
/// [`SLACK_FRAMES`].
fn stale_frames_for(delay: Duration) -> u32 {
    2 + (2 * delay.as_millis()).div_ceil(20) as u32 + SLACK_FRAMES
}

/// The Section 4 swarm in real time with the leader on host a and the mocap and both followers
/// on host b, the two bridges talking through a relay that holds every byte for a delay in each
/// direction: 0, 5, 20 and 50 ms in turn, in one flight. The leader's loop (its poses from b,
/// its truth to b) is twice the delay longer, and its status reaches the followers that much
/// later, so the scenario's `formation.status_stale_frames` is [`stale_frames_for`] the
/// largest delay (17, [`SLACK_FRAMES`] included; the default 2 holds a follower whose leader's status is 3 frames old, as
/// it is at 20 ms). At each delay, after [`SETTLE_FRAMES`], it averages over
/// [`MEASURED_FRAMES`] frames the followers' formation error and the leader's tracking error
/// (their own statuses); every one of those frames must be in formation.
#[test]
fn added_latency_of_0_5_20_and_50_ms_each_way() {
    let _serial = serial();
    let Some(mut hosts) = Hosts::new("bridgelat", &["a", "b"]) else {
        return;
    };
    let largest = Duration::from_millis(DELAYS_MS.iter().copied().max().unwrap_or(0));
    let section_4 = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/section-4.toml"),
    )
    .expect("section-4.toml");
    let text = section_4.replacen(
        "[formation]\n",
        &format!(
            "[formation]\nstatus_stale_frames = {}\nleader_lost_frames = {}\n",
            stale_frames_for(largest),
            3 + SLACK_FRAMES
        ),
        1,
    );
    assert_ne!(text, section_4, "section-4.toml has no [formation] table");
    let scenario = echelon_tests::write_scenario(hosts.swarm.dir.path(), "slow-link", &text);
    let rt = real_time(&scenario);
    let a_end = format!("{}:7447", hosts.hub_address_for(1));
    let relay = echelon_tests::relay::Relay::start(
        &hosts.hosts()[1].netns,
        "127.0.0.1:17447".parse().expect("address"),
        a_end.parse().expect("address"),
        Duration::ZERO,
    );
    hosts.start(
        0,
        "bridge-a",
        "echelon-bridge",
        &["--host", "a", "--listen", &format!("tcp/{a_end}")],
    );
    hosts.start(
        1,
        "bridge-b",
        "echelon-bridge",
        &["--host", "b", "--connect", &relay.endpoint()],
    );
    start_vehicle(&mut hosts, 0, "leader", &rt);
    for f in ["f1", "f2"] {
        start_vehicle(&mut hosts, 1, f, &rt);
    }
    hosts.start(1, "mocap", "mocap-emulator", &refs(&rt));
    let bus = hosts.bus(1, "test-observer");
    let mut subs: Vec<(String, Subscriber<Status>)> = VEHICLES
        .iter()
        .map(|v| {
            (
                v.to_string(),
                bus.subscriber::<Status>(v, TopicKind::Status)
                    .expect("status"),
            )
        })
        .collect();
    let mut newest: BTreeMap<String, Status> = BTreeMap::new();
    let mut last_frame = 0;
    // Frames in formation on end before the first delay; then, per delay, frames flown at it.
    let mut in_formation = 0usize;
    let mut step = 0usize;
    let mut at_delay = 0usize;
    let (mut formation_err, mut tracking_err) = (Vec::new(), Vec::new());
    let mut results = Vec::new();
    let started = Instant::now();
    while step < DELAYS_MS.len() {
        assert!(
            started.elapsed() < REAL_TIME_BUDGET + Duration::from_secs(60),
            "{in_formation} frames in formation, delay step {step} at frame {last_frame} after {:?}: {:?}\n{}",
            started.elapsed(),
            newest
                .values()
                .map(|s| (s.frame, s.state))
                .collect::<Vec<_>>(),
            hosts.swarm.report()
        );
        for (v, sub) in subs.iter_mut() {
            if let Some(s) = sub.latest() {
                newest.insert(v.clone(), s);
            }
        }
        std::thread::sleep(Duration::from_millis(5));
        let (Some(f1), Some(f2), Some(l)) =
            (newest.get("f1"), newest.get("f2"), newest.get("leader"))
        else {
            continue;
        };
        if f1.frame == last_frame || f1.frame != f2.frame {
            continue;
        }
        last_frame = f1.frame;
        let both = [f1, f2]
            .iter()
            .all(|s| BrainState::try_from(s.state).ok() == Some(BrainState::Formation));
        if in_formation < 100 {
            in_formation = if both { in_formation + 1 } else { 0 };
            continue;
        }
        let delay = Duration::from_millis(DELAYS_MS[step]);
        at_delay += 1;
        if at_delay > SETTLE_FRAMES {
            assert!(
                both,
                "{delay:?}: out of formation at frame {last_frame}\n{}",
                hosts.swarm.report()
            );
            formation_err.extend([f1.formation_error_m, f2.formation_error_m]);
            tracking_err.push(l.tracking_error_m);
        }
        if at_delay == SETTLE_FRAMES + MEASURED_FRAMES {
            let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
            results.push((DELAYS_MS[step], mean(&formation_err), mean(&tracking_err)));
            formation_err.clear();
            tracking_err.clear();
            at_delay = 0;
            step += 1;
            if let Some(next) = DELAYS_MS.get(step) {
                relay.set_delay(Duration::from_millis(*next));
            }
        }
    }
    for (d, f, t) in &results {
        eprintln!(
            "added latency {d} ms each way: formation error {f:.4} m, leader tracking error {t:.4} m (mean of {MEASURED_FRAMES} frames, status_stale_frames = {})",
            stale_frames_for(largest)
        );
    }
    assert_eq!(results.len(), DELAYS_MS.len());
    for (d, f, t) in &results {
        assert!(
            *f <= MAX_FORMATION_ERROR_M && *t <= MAX_TRACKING_ERROR_M,
            "at {d} ms: formation error {f:.4} m (bound {MAX_FORMATION_ERROR_M}), leader tracking error {t:.4} m (bound {MAX_TRACKING_ERROR_M})"
        );
    }
    drop(relay);
}

/// Another language on another host: `examples/zenoh_tap.py` (PyPI's `eclipse-zenoh`) on host c,
/// a Zenoh client of host a's bridge, prints the live poses of a real-time swarm whose mocap
/// and leader fly on host a and whose followers fly on host b. Every vehicle appears, nothing is
/// refused, and every line is a pose host a's bus published: its frame, and its position to the
/// millimetre the script prints.
#[test]
fn a_python_zenoh_tap_on_a_third_host_prints_the_swarms_poses() {
    let _serial = serial();
    let test = "a_python_zenoh_tap_on_a_third_host_prints_the_swarms_poses";
    let Some(python) = python_with_zenoh(test, &["numpy"]) else {
        return;
    };
    let Some(mut hosts) = Hosts::new("bridgetap", &["a", "b", "c"]) else {
        return;
    };
    let rt = real_time("section-4");
    let to_b = format!("tcp/{}:7447", hosts.hub_address_for(1));
    let to_c = format!("tcp/{}:7447", hosts.hub_address_for(2));
    hosts.start(
        0,
        "bridge-a",
        "echelon-bridge",
        &["--host", "a", "--listen", &to_b, "--listen", &to_c],
    );
    hosts.start(
        1,
        "bridge-b",
        "echelon-bridge",
        &["--host", "b", "--connect", &to_b],
    );
    start_vehicle(&mut hosts, 0, "leader", &rt);
    for f in ["f1", "f2"] {
        start_vehicle(&mut hosts, 1, f, &rt);
    }
    hosts.start(0, "mocap", "mocap-emulator", &refs(&rt));
    let bus = hosts.bus(0, "test-observer");
    let mut poses: Vec<(String, Subscriber<Pose>)> = VEHICLES
        .iter()
        .map(|v| {
            (
                v.to_string(),
                bus.subscriber::<Pose>(v, TopicKind::Pose).expect("pose"),
            )
        })
        .collect();
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/zenoh_tap.py");
    let name = hosts.name();
    let out_path = hosts.swarm.dir.path().join("tap.out");
    let out = std::fs::File::create(&out_path).expect("tap output");
    let err = std::fs::File::create(hosts.swarm.dir.path().join("tap.err")).expect("tap log");
    let mut tap = Command::new("ip")
        .args(["netns", "exec", &hosts.hosts()[2].netns, &python])
        .arg(&script)
        .args(["--swarm", &name, "--connect", &to_c, "--count", "300"])
        .env(
            "PYTHONPATH",
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../python"),
        )
        .env("PYTHONDONTWRITEBYTECODE", "1")
        .stdin(Stdio::null())
        .stdout(out)
        .stderr(err)
        .spawn()
        .expect("starting the tap");
    let mut seen: BTreeMap<(String, u64), Pose> = BTreeMap::new();
    let started = Instant::now();
    let status = loop {
        for (v, sub) in poses.iter_mut() {
            sub.drain(|p| {
                seen.insert((v.clone(), p.frame), p);
            });
        }
        if let Ok(Some(s)) = tap.try_wait() {
            break s;
        }
        if started.elapsed() > Duration::from_secs(60) {
            let _ = tap.kill();
            let _ = tap.wait();
            panic!(
                "the tap printed no 300 poses in 60 s:\n{}\n{}",
                std::fs::read_to_string(&out_path).unwrap_or_default(),
                hosts.swarm.report()
            );
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    for (v, sub) in poses.iter_mut() {
        sub.drain(|p| {
            seen.insert((v.clone(), p.frame), p);
        });
    }
    let printed = std::fs::read_to_string(&out_path).expect("tap output");
    let log = std::fs::read_to_string(hosts.swarm.dir.path().join("tap.err")).unwrap_or_default();
    assert!(status.success(), "the tap exited {status}: {log}");
    assert!(log.contains("300 poses, 0 refused"), "{log}");
    let lines: Vec<&str> = printed.lines().collect();
    assert_eq!(lines.len(), 300, "{printed}");
    let mut vehicles = std::collections::BTreeSet::new();
    for line in lines {
        let w: Vec<&str> = line.split_whitespace().collect();
        // <vehicle> frame <n> t <s> position <x> <y> <z>, or <vehicle> frame <n> t <s> untracked
        assert!(w.len() >= 6 && w[1] == "frame", "{line:?}");
        let frame: u64 = w[2].parse().expect("frame");
        let p = seen
            .get(&(w[0].to_string(), frame))
            .unwrap_or_else(|| panic!("{line:?}: no such pose on host a's bus"));
        if p.is_tracked() {
            assert!(
                w.len() == 9 && w[5] == "position",
                "{line:?} of a tracked pose"
            );
            let at = p.position_ned_m;
            for k in 0..3 {
                assert_eq!(w[6 + k], format!("{:.3}", at[k]), "{line:?} against {at:?}");
            }
        } else {
            assert!(
                w.len() == 6 && w[5] == "untracked",
                "{line:?} of an untracked pose"
            );
        }
        vehicles.insert(w[0].to_string());
    }
    assert_eq!(vehicles.len(), 3, "poses of {vehicles:?} only");
}

/// Names have owners across hosts: while f1's brain flies on host a, a second `follower-proc
/// --vehicle f1` started on host b is refused with exit code 3, naming b's bridge (which holds
/// f1's brain's name on b for host a), and the first flies on.
#[test]
fn a_vehicle_already_flying_on_another_host_is_refused() {
    let _serial = serial();
    let Some(mut hosts) = Hosts::new("bridgedup", &["a", "b"]) else {
        return;
    };
    let endpoint = format!("tcp/{}:7447", hosts.hub_address_for(1));
    hosts.start(
        0,
        "bridge-a",
        "echelon-bridge",
        &["--host", "a", "--listen", &endpoint],
    );
    let bridge_b = hosts.start(
        1,
        "bridge-b",
        "echelon-bridge",
        &["--host", "b", "--connect", &endpoint],
    );
    let rt = real_time("section-4");
    let first = hosts.start(
        0,
        "f1",
        "follower-proc",
        &refs(&[rt.clone(), vec!["--vehicle".into(), "f1".into()]].concat()),
    );
    let started = Instant::now();
    while !hosts
        .swarm
        .log(bridge_b)
        .contains("bringing in f1/status from host a")
    {
        assert!(
            started.elapsed() < Duration::from_secs(30),
            "host b never brought in f1's status\n{}",
            hosts.swarm.report()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let second = hosts.start(
        1,
        "f1-again",
        "follower-proc",
        &refs(&[rt.clone(), vec!["--vehicle".into(), "f1".into()]].concat()),
    );
    let exit = hosts.swarm.wait(second, Duration::from_secs(30));
    assert_eq!(
        exit.and_then(|e| e.code()),
        Some(3),
        "{}",
        hosts.swarm.report()
    );
    let log = hosts.swarm.log(second);
    let pid = hosts.swarm.pid(bridge_b).to_string();
    assert!(log.contains("f1") && log.contains(&pid), "not named: {log}");
    assert!(
        hosts.swarm.wait(first, Duration::ZERO).is_none(),
        "the first f1 exited"
    );
}

/// `--topics` narrows what a host brings out: host b's bridge, told `--topics f1/status`, brings
/// out f1's status, which host a then brings in and publishes, and none of f1's other topics
/// (its reference, its truth, its commands), though they have publishers on b (where the mocap
/// flies too, and so the brain publishes a status every frame).
#[test]
fn topics_narrows_what_a_host_brings_out() {
    let _serial = serial();
    let Some(mut hosts) = Hosts::new("bridgetop", &["a", "b"]) else {
        return;
    };
    let endpoint = format!("tcp/{}:7447", hosts.hub_address_for(1));
    let bridge_a = hosts.start(
        0,
        "bridge-a",
        "echelon-bridge",
        &["--host", "a", "--listen", &endpoint],
    );
    let bridge_b = hosts.start(
        1,
        "bridge-b",
        "echelon-bridge",
        &[
            "--host",
            "b",
            "--connect",
            &endpoint,
            "--topics",
            "f1/status",
        ],
    );
    let rt = real_time("section-4");
    start_vehicle(&mut hosts, 1, "f1", &rt);
    hosts.start(1, "mocap", "mocap-emulator", &refs(&rt));
    // Read on host a, so that a's bridge subscribes to them.
    let bus = hosts.bus(0, "test-observer");
    let mut status = bus
        .subscriber::<Status>("f1", TopicKind::Status)
        .expect("status");
    let _reference = bus
        .subscriber::<echelon_messages::Reference>("f1", TopicKind::Reference)
        .expect("reference");
    let _truth = bus
        .subscriber::<Truth>("f1", TopicKind::Truth)
        .expect("truth");
    let started = Instant::now();
    let mut statuses = 0;
    while statuses < 20 {
        assert!(
            started.elapsed() < Duration::from_secs(30),
            "{statuses} statuses of f1 reached host a in 30 s\n{}",
            hosts.swarm.report()
        );
        status.drain(|_| statuses += 1);
        std::thread::sleep(Duration::from_millis(20));
    }
    let (a, b) = (hosts.swarm.log(bridge_a), hosts.swarm.log(bridge_b));
    assert!(b.contains("bringing out f1/status"), "{b}");
    for other in ["f1/reference", "f1/truth", "f1/cmd"] {
        assert!(!b.contains(&format!("bringing out {other}")), "{b}");
        assert!(!a.contains(&format!("bringing in {other}")), "{a}");
    }
}

/// A `python3` that imports PyPI's `eclipse-zenoh` (`zenoh`) and `also`, or `None` after the
/// skip notice (never under CI).
fn python_with_zenoh(test: &str, also: &[&str]) -> Option<String> {
    let modules: Vec<&str> = ["zenoh"].iter().chain(also).copied().collect();
    let python = echelon_tests::python_with(&modules);
    if python.is_none() {
        echelon_tests::skip_outside_ci(
            test,
            &format!(
                "python3 cannot import {} (PyPI eclipse-zenoh)",
                modules.join(", ")
            ),
            ".ci/run installs eclipse-zenoh==1.10.2",
        );
    }
    python.map(|p| p.display().to_string())
}

/// Waits up to 30 s for process `i`'s log to contain `line`.
fn wait_for_log(hosts: &mut Hosts, i: usize, line: &str) {
    let started = Instant::now();
    while !hosts.swarm.log(i).contains(line) {
        assert!(
            started.elapsed() < Duration::from_secs(30)
                && hosts.swarm.wait(i, Duration::ZERO).is_none(),
            "no {line:?} from process {i} in 30 s\n{}",
            hosts.swarm.report()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A Zenoh router, PyPI eclipse-zenoh's session in mode "router" (what `zenohd` runs), listening
/// on `sys.argv[1]`.
const ROUTER: &str = r#"
import signal, sys, threading, zenoh
c = zenoh.Config()
c.insert_json5("mode", '"router"')
c.insert_json5("listen/endpoints", '["' + sys.argv[1] + '"]')
c.insert_json5("scouting/multicast/enabled", "false")
done = threading.Event()
signal.signal(signal.SIGTERM, lambda *_: done.set())
with zenoh.open(c) as s:
    print("router listening on", sys.argv[1], flush=True)
    done.wait()
"#;

/// Through a Zenoh router: both bridges in `--mode client`, connected to a router on host a
/// and to nothing else (clients talk only through their router). The Section 4 swarm in
/// lockstep with f1 on host b flies every frame: the barrier waits for b's plant through the
/// router, every one of f1's truths reaches host a, and f1 flies in formation.
#[test]
fn through_a_zenoh_router_with_the_bridges_as_its_clients() {
    let _serial = serial();
    let test = "through_a_zenoh_router_with_the_bridges_as_its_clients";
    let Some(python) = python_with_zenoh(test, &[]) else {
        return;
    };
    let Some(mut hosts) = Hosts::new("bridgerouter", &["a", "b"]) else {
        return;
    };
    let router = format!("tcp/{}:7447", hosts.hub_address_for(1));
    let r = hosts.start_exactly(0, "router", &python, &["-c", ROUTER, &router]);
    wait_for_log(&mut hosts, r, "router listening");
    for (i, host) in [(0, "a"), (1, "b")] {
        hosts.start(
            i,
            &format!("bridge-{host}"),
            "echelon-bridge",
            &["--host", host, "--mode", "client", "--connect", &router],
        );
    }
    let flight = fly_f1_on_b(&mut hosts);
    let missing: Vec<u64> = (0..FRAMES - 1)
        .filter(|f| !flight.truths.contains_key(&("f1".to_string(), *f)))
        .collect();
    assert!(
        missing.is_empty(),
        "f1's truth of frames {missing:?} never reached host a"
    );
}

/// Another build's samples are refused, counted and never reinterpreted: a PyPI eclipse-zenoh
/// program on host b (`tests/scripts/zenoh_foreign_build.py`) announces itself as a bridge
/// publishing f9's status and sends rounds of one valid status and three that differ from this
/// build's (another type's name, 8 bytes too many, another layout's fingerprint). Host a's
/// bridge publishes every valid one there (the control: the path works) and none of the others
/// (their frames are marked), says each reason once, and counts them all.
#[test]
fn another_builds_samples_are_refused_and_counted() {
    let _serial = serial();
    let test = "another_builds_samples_are_refused_and_counted";
    let Some(python) = python_with_zenoh(test, &[]) else {
        return;
    };
    let Some(mut hosts) = Hosts::new("bridgeforeign", &["a", "b"]) else {
        return;
    };
    let endpoint = format!("tcp/{}:7447", hosts.hub_address_for(1));
    let bridge_a = hosts.start(
        0,
        "bridge-a",
        "echelon-bridge",
        &["--host", "a", "--listen", &endpoint],
    );
    let bus = hosts.bus(0, "test-observer");
    let mut status = bus
        .subscriber::<Status>("f9", TopicKind::Status)
        .expect("status");
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scripts/zenoh_foreign_build.py")
        .display()
        .to_string();
    let name = hosts.name();
    let foreign = hosts.start_exactly(
        1,
        "foreign",
        &python,
        &[
            &script,
            "--swarm",
            &name,
            "--connect",
            &endpoint,
            "--host",
            "py",
        ],
    );
    let mut frames: Vec<u64> = Vec::new();
    let started = Instant::now();
    while frames.len() < 50 {
        assert!(
            started.elapsed() < Duration::from_secs(60),
            "{} valid statuses of f9 reached host a's bus in 60 s\n{}",
            frames.len(),
            hosts.swarm.report()
        );
        status.drain(|s| frames.push(s.frame));
        std::thread::sleep(Duration::from_millis(20));
    }
    hosts.swarm.signal(foreign, libc::SIGTERM);
    assert!(
        hosts
            .swarm
            .wait(foreign, Duration::from_secs(20))
            .is_some_and(|s| s.success()),
        "{}",
        hosts.swarm.report()
    );
    std::thread::sleep(Duration::from_millis(200));
    status.drain(|s| frames.push(s.frame));
    hosts.swarm.signal(bridge_a, libc::SIGTERM);
    assert!(
        hosts
            .swarm
            .wait(bridge_a, Duration::from_secs(20))
            .is_some_and(|s| s.success()),
        "{}",
        hosts.swarm.report()
    );
    let marked: Vec<u64> = frames.iter().copied().filter(|f| *f >= 1_000_000).collect();
    assert!(
        marked.is_empty(),
        "refused samples were published: frames {marked:?}"
    );
    assert!(frames.windows(2).all(|w| w[0] < w[1]), "{frames:?}");
    let log = hosts.swarm.log(bridge_a);
    for reason in [
        "type \"echelon::Tick.v1\"",
        "136 bytes where the payload is 128",
        "(another version of Echelon)",
    ] {
        assert!(
            log.lines()
                .any(|l| l.contains("refused a sample of f9/status from host py")
                    && l.contains(reason)),
            "no refusal naming {reason:?}:\n{log}"
        );
    }
    // Every round whose valid status arrived sent its three others after it, in order on one
    // link: all but (perhaps) the last round's were refused before the bridge stopped.
    let stopped = log
        .lines()
        .find(|l| l.contains("echelon-bridge: stopped:"))
        .unwrap_or_else(|| panic!("no stop line:\n{log}"));
    let refused: u64 = stopped
        .split(", ")
        .find_map(|p| p.strip_suffix(" refused"))
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no refused count in {stopped:?}"));
    let valid = frames.len() as u64;
    assert!(
        refused >= 3 * (valid - 1),
        "{refused} refused for {valid} valid statuses: {stopped}"
    );
    eprintln!("{valid} valid statuses published, {refused} refused: {stopped}");
}
