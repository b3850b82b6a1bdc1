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
