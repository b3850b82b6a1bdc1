//! One swarm across hosts over the Zenoh bridge (`echelon-bridge`). Hosts are network
//! namespaces made by the test ([`echelon_tests::hosts`]; root only, else skipped with a
//! notice, and never skipped under CI), each with its own iceoryx2 root and prefix, so nothing
//! passes between them but their link.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use echelon_bus::{Bus, CLOCK_SOURCE, Subscriber, TopicKind};
use echelon_messages::{BrainState, Status, Tick, Truth};
use echelon_tests::Swarm;
use echelon_tests::hosts::Hosts;

const VEHICLES: [&str; 3] = ["leader", "f1", "f2"];
const COMMON: [&str; 4] = ["--scenario", "section-4", "--clock", "lockstep"];
/// Frames flown: the trigger (35) fires and the followers fly in formation for most of it.
const FRAMES: u64 = 1200;

fn with(extra: &[&str]) -> Vec<String> {
    COMMON.iter().chain(extra).map(|s| s.to_string()).collect()
}

fn refs(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

/// What a lockstep flight did: every plant's truth of every frame, and each follower's last
/// status.
struct Flight {
    truths: BTreeMap<(String, u64), Truth>,
    last_status: BTreeMap<String, Status>,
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
    };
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
            newest = t.frame;
            ack.publish(&t.acknowledgement()).expect("acknowledging");
        } else if swarm.wait(mocap, Duration::from_millis(1)).is_some() {
            panic!("the mocap exited at frame {newest}\n{}", swarm.report());
        }
    }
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
    hosts.start(
        1,
        "plant-f1",
        "plant-proc",
        &refs(&with(&["--vehicle", "f1"])),
    );
    hosts.start(1, "f1", "follower-proc", &refs(&with(&["--vehicle", "f1"])));
    for v in ["leader", "f2"] {
        hosts.start(
            0,
            &format!("plant-{v}"),
            "plant-proc",
            &refs(&with(&["--vehicle", v])),
        );
        let brain = if v == "leader" {
            "leader-proc"
        } else {
            "follower-proc"
        };
        hosts.start(0, v, brain, &refs(&with(&["--vehicle", v])));
    }
    let mocap = hosts.start(0, "mocap", "mocap-emulator", &refs(&mocap_args()));
    let bus = hosts.bus(0, "test-observer");
    let across = observe(&bus, &mut hosts.swarm, mocap);
    drop(bus);

    let f1 = &across.last_status["f1"];
    assert_eq!(
        BrainState::try_from(f1.state).ok(),
        Some(BrainState::Formation),
        "f1 on host b is not in formation at frame {}\n{}",
        f1.frame,
        hosts.swarm.report()
    );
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
    /// Consecutive frames f1 and f2 were both in formation.
    formation_frames: u64,
}

impl Seen {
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
            });
        }
        let both = ["f1", "f2"].iter().all(|f| {
            self.state
                .get(*f)
                .is_some_and(|(s, _)| *s == BrainState::Formation)
        });
        self.formation_frames = if both { self.formation_frames + 1 } else { 0 };
    }
}

/// The Section 4 swarm in real time, the leader (brain and plant) on host a, the mocap and both
/// followers on host b, cut apart for 2 s (`cut`). The followers hold within 3 frames of the
/// leader's last status that reached them; the leader's plant, without commands (its poses
/// come from b), goes into its failsafe; when the link returns everything rejoins without a
/// restart: both followers back in formation, the leader's brain and plant the same processes.
fn cut_for_2_s(cut: Cut) {
    let Some(mut hosts) = Hosts::new("bridgecut", &["a", "b"]) else {
        return;
    };
    let rt = |extra: &[&str]| -> Vec<String> {
        ["--scenario", "section-4", "--clock", "real-time"]
            .iter()
            .chain(extra)
            .map(|s| s.to_string())
            .collect()
    };
    let endpoint = format!("tcp/{}:7447", hosts.hub_address_for(1));
    let bridge_a_args = ["--host", "a", "--listen", endpoint.as_str()];
    let mut bridge_a = hosts.start(0, "bridge-a", "echelon-bridge", &bridge_a_args);
    hosts.start(
        1,
        "bridge-b",
        "echelon-bridge",
        &["--host", "b", "--connect", &endpoint],
    );
    let mut procs = vec![
        hosts.start(
            0,
            "plant-leader",
            "plant-proc",
            &refs(&rt(&["--vehicle", "leader"])),
        ),
        hosts.start(
            0,
            "leader",
            "leader-proc",
            &refs(&rt(&["--vehicle", "leader"])),
        ),
    ];
    for f in ["f1", "f2"] {
        procs.push(hosts.start(
            1,
            &format!("plant-{f}"),
            "plant-proc",
            &refs(&rt(&["--vehicle", f])),
        ));
        procs.push(hosts.start(1, f, "follower-proc", &refs(&rt(&["--vehicle", f]))));
    }
    procs.push(hosts.start(1, "mocap", "mocap-emulator", &refs(&rt(&[]))));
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
