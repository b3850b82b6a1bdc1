//! Motion-capture faults and rogue publishers: each test flies Section 4 in lockstep (processes
//! started by hand, the test an observer of the clock), injects fault events as the launcher
//! does (the event on `<swarm>/faults/fault` before the test acknowledges the frame that lets
//! the fault's frame out), and checks the effect frame by frame in the recording, the brains'
//! reaction that the safety behaviour predicts, and the formation back by the truth afterwards.
//!
//! - `untracked` on the leader for 1 s: its poses of exactly those frames are untracked; its
//!   followers hold within 3 frames (`formation.leader_lost_frames`), the leader's brain fails
//!   (`own_lost_frames`), and all are back in formation after.
//! - `noise`, then `latency`, on the leader: the poses of the noise's frames carry exactly the
//!   extra noise of the fault's own stream; the poses of the latency's frames are published
//!   2 frames late with their own frame numbers; neither makes any brain leave formation
//!   (noise is not a loss; a delay of 2 frames is below `leader_lost_frames`), and the leader's
//!   brain counts the delayed poses as late.
//! - `flood` on f1's commands and `nan` on the leader's poses at once: the swarm flies on in
//!   formation by the truth; the plant and the brains ignore them and say how many.

use echelon_core::faults::{ActionKind, FaultOccurrence, FaultTarget, Phase};
use echelon_core::mocap_faults::FaultNoise;
use echelon_messages::{BrainState, Pose, Truth};
use echelon_recorder::Recording;
use echelon_tests::faults::{FaultSwarm, SECTION_4, assert_truly_in_formation};
use std::collections::BTreeMap;
use std::time::Duration;

const WALL: Duration = Duration::from_secs(180);
/// Section 4 converges within ~20 s of its trigger (frame ~416): the faults come at 30 s.
const AT: u64 = 1500;
/// A position within this of its truth carries only the base noise (0.5 mm: 10 sigma), m.
const BASE_NOISE_M: f64 = 0.005;

fn occurrence(
    index: usize,
    action: ActionKind,
    vehicle: &str,
    frame: u64,
    span_frames: u32,
    value: f64,
) -> FaultOccurrence {
    FaultOccurrence {
        frame,
        time_s: frame as f64 * 0.02,
        index: Some(index),
        action,
        target: FaultTarget::Vehicle(vehicle.into()),
        phase: Phase::Applied,
        span_frames,
        value,
    }
}

/// `vehicle`'s recorded poses by frame (every one, in recording order).
fn poses(rec: &Recording, vehicle: &str) -> BTreeMap<u64, Vec<Pose>> {
    let mut out: BTreeMap<u64, Vec<Pose>> = BTreeMap::new();
    for p in &rec.vehicles[vehicle].pose {
        out.entry(p.frame).or_default().push(*p);
    }
    out
}

/// `vehicle`'s recorded truth by frame (the last of each frame: the one the mocap measured).
fn truths(rec: &Recording, vehicle: &str) -> BTreeMap<u64, Truth> {
    rec.vehicles[vehicle]
        .truth
        .iter()
        .map(|t| (t.frame, *t))
        .collect()
}

/// The pose of `frame`, which must be the only one of its frame.
fn the_pose(p: &BTreeMap<u64, Vec<Pose>>, vehicle: &str, frame: u64) -> Pose {
    match p.get(&frame).map(Vec::as_slice) {
        Some([one]) => *one,
        other => panic!("{vehicle}: not one pose of frame {frame}: {other:?}"),
    }
}

/// The measured minus the true position of `vehicle` at `frame`, m.
fn residual(p: &Pose, t: &BTreeMap<u64, Truth>, frame: u64) -> nalgebra::Vector3<f64> {
    let truth = t
        .get(&frame)
        .unwrap_or_else(|| panic!("no truth of frame {frame}"));
    p.position() - truth.position()
}

/// Every status of `vehicle` the test saw in `frames` is in state `state`, and there are some.
fn stayed(s: &FaultSwarm, vehicle: &str, frames: std::ops::Range<u64>, state: BrainState) {
    let seen: Vec<(u64, BrainState)> = s.traces[vehicle]
        .statuses
        .iter()
        .filter(|(f, ..)| frames.contains(f))
        .map(|(f, st, _)| (*f, *st))
        .collect();
    assert!(
        seen.len() as u64 >= frames.end - frames.start - 2,
        "{vehicle}: only {} statuses seen in {frames:?}",
        seen.len()
    );
    let other: Vec<&(u64, BrainState)> = seen.iter().filter(|(_, st)| *st != state).collect();
    assert!(
        other.is_empty(),
        "{vehicle} left {state:?} in {frames:?}: {:?}",
        &other[..other.len().min(10)]
    );
}

/// The leader untracked for 1 s (50 frames from frame 1500): the recording has exactly one pose
/// of the leader per frame, untracked for the frames [1500, 1550) (repeating the last tracked
/// position), tracked before and after; both followers hold within 3 frames of 1500
/// (`leader_lost_frames` = 3: at 1502), the leader's brain fails within `own_lost_frames` (10),
/// and once the leader is tracked again all are back in formation (by the brains, and by the
/// truth over the next 5 s); the mocap says when the fault started and ended.
///
/// Then a live injection that comes late: f2 untracked for 30 frames from a frame already
/// published. The mocap says from which frame it acts and how late it came; f2's poses are
/// untracked from exactly that frame to the end of the fault's span, and tracked before and
/// after; f2's brain fails (its own pose lost for 10 frames), and all are back in formation.
#[test]
fn the_leader_untracked_for_1_s() {
    let mut s = FaultSwarm::start("mfunt", "section-4");
    let span = 50u32;
    let end = AT + u64::from(span);
    s.inject_at(
        &occurrence(0, ActionKind::Untracked, "leader", AT, span, 0.0),
        WALL,
    );
    assert!(s.all_in_formation(0.05), "{:?}", s.states());
    s.run_to(end + 20, WALL);
    for f in ["f1", "f2"] {
        let hold = s.traces[f]
            .first_in(BrainState::Hold, AT - 100)
            .unwrap_or_else(|| panic!("{f} never held"));
        eprintln!("{f} held at frame {hold} (the leader untracked from {AT})");
        assert!(
            (AT..=AT + 3).contains(&hold),
            "{f} held at frame {hold}, the leader untracked from {AT}"
        );
    }
    let failed = s.traces["leader"]
        .first_in(BrainState::Failed, AT - 100)
        .expect("the leader's brain did not fail");
    assert!(
        (AT..=AT + 10).contains(&failed),
        "the leader failed at frame {failed}"
    );
    assert!(
        s.run_until(3000, |s| s.all_in_formation(0.05)),
        "not back in formation: {:?}",
        s.states()
    );
    eprintln!("back in formation at frame {}", s.frame);
    // Live, and late: for a frame the clock has already published.
    let live_at = s.frame - 3;
    let live_span = 30u32;
    let live_end = live_at + u64::from(live_span);
    s.publish_fault(&FaultOccurrence {
        index: None,
        ..occurrence(0, ActionKind::Untracked, "f2", live_at, live_span, 0.0)
    });
    s.run_to(live_end + 20, WALL);
    let f2_failed = s.traces["f2"]
        .first_in(BrainState::Failed, live_at)
        .expect("f2's brain did not fail");
    assert!(
        s.run_until(3000, |s| s.all_in_formation(0.05)),
        "not back in formation after f2 was untracked: {:?}",
        s.states()
    );
    eprintln!(
        "f2 failed at frame {f2_failed}; back in formation at frame {}",
        s.frame
    );
    let to = s.fly_window(WALL);
    let rec = s.finish_clean();
    let mocap = s.log("mocap");
    for line in [
        format!("mocap-emulator: leader untracked from frame {AT} for {span} frames"),
        format!("mocap-emulator: leader untracked ended at frame {end}"),
    ] {
        assert!(mocap.contains(&line), "not {line:?} in {mocap}");
    }
    let p = poses(&rec, "leader");
    let last_tracked = the_pose(&p, "leader", AT - 1);
    for k in AT - 100..end + 100 {
        let pose = the_pose(&p, "leader", k);
        let inside = (AT..end).contains(&k);
        assert_eq!(pose.is_tracked(), !inside, "the leader's pose of frame {k}");
        if inside {
            assert_eq!(
                pose.position_ned_m, last_tracked.position_ned_m,
                "frame {k}"
            );
        }
    }
    for f in ["f1", "f2"] {
        assert!(
            (AT - 100..end + 100).all(|k| the_pose(&poses(&rec, f), f, k).is_tracked()),
            "{f} was not tracked throughout"
        );
    }
    // The late one: from the frame the mocap says, to the end of its span.
    let head = "mocap-emulator: f2 untracked from frame ";
    let from: u64 = mocap
        .lines()
        .find_map(|l| l.split_once(head))
        .and_then(|(_, rest)| rest.split_whitespace().next()?.parse().ok())
        .unwrap_or_else(|| panic!("no {head:?} in {mocap}"));
    let line = format!(
        "{head}{from} for {} frames (injected for frame {live_at}: it arrived {} frames late and acts for the rest of its span)",
        live_end - from,
        from - live_at
    );
    assert!(mocap.contains(&line), "not {line:?} in {mocap}");
    let ended = format!("mocap-emulator: f2 untracked ended at frame {live_end}");
    assert!(mocap.contains(&ended), "not {ended:?} in {mocap}");
    assert!(
        from > live_at && from < live_end,
        "acted from {from}, for frame {live_at}"
    );
    assert!(
        (from..=from + 10).contains(&f2_failed),
        "f2 failed at {f2_failed}, untracked from {from}"
    );
    let p2 = poses(&rec, "f2");
    for k in live_at - 20..live_end + 20 {
        let inside = (from..live_end).contains(&k);
        assert_eq!(
            the_pose(&p2, "f2", k).is_tracked(),
            !inside,
            "f2's pose of frame {k} (untracked from {from} to {live_end})"
        );
    }
    assert_truly_in_formation(&rec, &s, to, &SECTION_4, "after the leader was untracked");
}

/// Noise of 2 cm on the leader's positions for 2 s (frames [1500, 1600)), then a latency of 2
/// frames for 2 s (frames [1800, 1900)).
///
/// Noise: in the recording, the leader's pose of each frame of the span minus its truth is the
/// fault's own noise stream (reproduced here from the seed, the fault's index and the vehicle)
/// within the base noise, and its RMS is 2 cm; outside the span only the base noise (< 5 mm).
/// No brain leaves formation (noise is no loss: Section 3.3 flies with 20 cm).
///
/// Latency: the leader's pose of frame k in [1800, 1898) is published between the clock's frames
/// k + 1 and k + 2 (by the publication stamps), with its own frame number and the position of
/// its own frame's truth; those of [1898, 1900) at frame 1900 (the backlog); on time before
/// and after. Two frames without a new pose are below `leader_lost_frames` (3) and
/// `own_lost_frames` (10): no brain leaves formation, and the leader's brain counts 98 poses
/// late (its followers none). All are in formation by the truth at the end.
#[test]
fn noise_then_latency_on_the_leader() {
    let mut s = FaultSwarm::start("mfnol", "section-4");
    let (noise_span, sigma) = (100u32, 0.02);
    let noise_end = AT + u64::from(noise_span);
    s.inject_at(
        &occurrence(0, ActionKind::Noise, "leader", AT, noise_span, sigma),
        WALL,
    );
    assert!(s.all_in_formation(0.05), "{:?}", s.states());
    let lat_at = AT + 300;
    let (lat_span, n) = (100u32, 2u64);
    let lat_end = lat_at + u64::from(lat_span);
    s.inject_at(
        &occurrence(1, ActionKind::Latency, "leader", lat_at, lat_span, n as f64),
        WALL,
    );
    for v in ["leader", "f1", "f2"] {
        stayed(&s, v, AT..lat_at - 1, BrainState::Formation);
    }
    s.run_to(lat_end + 50, WALL);
    for v in ["leader", "f1", "f2"] {
        stayed(&s, v, lat_at - 1..lat_end + 45, BrainState::Formation);
    }
    let to = s.fly_window(WALL);
    let rec = s.finish_clean();
    let mocap = s.log("mocap");
    for line in [
        format!(
            "mocap-emulator: leader noise from frame {AT} for {noise_span} frames, sigma {sigma} m"
        ),
        format!("mocap-emulator: leader noise ended at frame {noise_end}"),
        format!(
            "mocap-emulator: leader latency from frame {lat_at} for {lat_span} frames, each pose {n} frames late"
        ),
        format!("mocap-emulator: leader latency ended at frame {lat_end}"),
    ] {
        assert!(mocap.contains(&line), "not {line:?} in {mocap}");
    }

    // Noise, frame by frame.
    let p = poses(&rec, "leader");
    let t = truths(&rec, "leader");
    let mut stream =
        FaultNoise::new(s.scenario.seed, Some(0), AT, "leader", sigma).expect("noise stream");
    let mut sq = 0.0;
    for k in AT - 100..noise_end + 100 {
        let pose = the_pose(&p, "leader", k);
        let r = residual(&pose, &t, k);
        if (AT..noise_end).contains(&k) {
            let extra = stream.sample();
            let base = r - extra;
            assert!(
                base.amax() < BASE_NOISE_M,
                "frame {k}: residual {r:?} is not the fault's noise {extra:?} plus the base noise"
            );
            sq += r.norm_squared();
        } else {
            assert!(
                r.amax() < BASE_NOISE_M,
                "frame {k}: residual {r:?} outside the noise"
            );
        }
    }
    let rms = (sq / (3.0 * f64::from(noise_span))).sqrt();
    eprintln!("the leader's position residual in the noise's span: {rms:.4} m RMS per coordinate");
    assert!(
        (0.7 * sigma..1.3 * sigma).contains(&rms),
        "RMS {rms} m per coordinate, sigma {sigma} m"
    );

    // Latency, frame by frame: the clock's stamps bracket each pose's publication.
    let ticks: BTreeMap<u64, u64> = rec
        .clock
        .iter()
        .map(|c| (c.frame, c.stamp_wall_ns))
        .collect();
    let published_at = |pose: &Pose| -> u64 {
        // The frame whose tick is the first after the pose (the frame it went out with).
        let (f, _) = ticks
            .range(pose.frame..)
            .find(|(_, stamp)| **stamp >= pose.stamp_wall_ns)
            .unwrap_or_else(|| panic!("no tick after the pose of frame {}", pose.frame));
        *f
    };
    for k in lat_at - 50..lat_end + 50 {
        let pose = the_pose(&p, "leader", k);
        let expected = if (lat_at..lat_end - n).contains(&k) {
            k + n
        } else if (lat_end - n..lat_end).contains(&k) {
            lat_end
        } else {
            k
        };
        assert_eq!(
            published_at(&pose),
            expected,
            "the leader's pose of frame {k} went out with the wrong frame"
        );
        assert!(
            pose.is_tracked() && residual(&pose, &t, k).amax() < BASE_NOISE_M,
            "the pose of frame {k} is not its own frame's measurement"
        );
    }
    let late = |v: &str, frame: u64| {
        rec.vehicles[v]
            .status
            .iter()
            .find(|st| st.frame == frame)
            .unwrap_or_else(|| panic!("no status of {v} at frame {frame}"))
            .frames_late
    };
    let counted = |v: &str| late(v, lat_end + 10) - late(v, lat_at - 1);
    assert_eq!(
        counted("leader"),
        u64::from(lat_span) - n,
        "the leader's late poses"
    );
    for f in ["f1", "f2"] {
        assert_eq!(counted(f), 0, "{f}'s late poses");
    }
    assert_truly_in_formation(&rec, &s, to, &SECTION_4, "after noise and latency");
}

/// `n` from "<who>: ignored <n> <what> on <topic:?>" in a log.
fn ignored(log: &str, who: &str, what: &str, topic: &str) -> Option<u64> {
    let head = format!("{who}: ignored ");
    let line = log
        .lines()
        .find(|l| l.contains(&head) && l.contains(&format!(" {what} on {topic:?}")))?;
    let (_, rest) = line.split_once(&head)?;
    rest.split_whitespace().next()?.parse().ok()
}

/// A flood of 100 foreign commands per frame on f1's command topic and a NaN pose per frame on
/// the leader's pose topic, both for 5 s (frames [1500, 1750)), from the test's own node as the
/// launcher plays them: no brain leaves formation and the swarm is in formation by the truth
/// over those 5 s and the next; f1's plant says it ignores the test's commands and, at its end,
/// how many (some, at most as many as were sent); the leader's brain and both followers' (which
/// read the leader's poses) say they ignore the NaN poses and ignored all 250 of them; the
/// recorder refused the NaN poses (the recorded poses are the mocap's, one per frame, finite).
#[test]
fn a_flood_of_commands_and_nan_poses_are_ignored_and_counted() {
    let mut s = FaultSwarm::start("mfrog", "section-4");
    let span = 250u32;
    let end = AT + u64::from(span);
    s.inject_at(
        &occurrence(0, ActionKind::Flood, "f1", AT, span, 100.0),
        WALL,
    );
    s.inject_at(
        &occurrence(1, ActionKind::Nan, "leader", AT, span, 0.0),
        WALL,
    );
    assert!(s.all_in_formation(0.05), "{:?}", s.states());
    s.run_to(end + 5, WALL);
    for v in ["leader", "f1", "f2"] {
        stayed(&s, v, AT..end + 3, BrainState::Formation);
    }
    let mut published = s.rogues_published.clone();
    published.sort_by_key(|(a, ..)| a.code());
    assert_eq!(
        published,
        vec![
            (ActionKind::Flood, "f1".to_string(), 100 * u64::from(span)),
            (ActionKind::Nan, "leader".to_string(), u64::from(span)),
        ]
    );
    let to = s.fly_window(WALL);
    let rec = s.finish_clean();
    let me = std::process::id();
    let cmd = echelon_bus::service_name(&s.swarm.name, "f1", echelon_bus::TopicKind::Cmd);
    let plant = s.log("plant:f1");
    let said = format!("plant f1: ignoring commands on {cmd:?} from pid {me}");
    assert!(plant.contains(&said), "not {said:?} in {plant}");
    let n = ignored(&plant, "plant f1", "commands", &cmd)
        .unwrap_or_else(|| panic!("no count of ignored commands in {plant}"));
    eprintln!(
        "f1's plant ignored {n} of the {} foreign commands",
        100 * span
    );
    assert!(
        (1..=100 * u64::from(span)).contains(&n),
        "ignored {n} commands"
    );
    let pose = echelon_bus::service_name(&s.swarm.name, "leader", echelon_bus::TopicKind::Pose);
    for v in ["leader", "f1", "f2"] {
        let who = format!("{v}'s brain");
        let log = s.log(&format!("brain:{v}"));
        let said = format!("{who}: ignoring poses on {pose:?} from pid {me}");
        assert!(log.contains(&said), "not {said:?} in {log}");
        let n = ignored(&log, &who, "poses", &pose)
            .unwrap_or_else(|| panic!("no count of ignored poses in {log}"));
        assert_eq!(n, u64::from(span), "{who} ignored {n} NaN poses");
    }
    let commands = rec.vehicles["f1"].cmd.len();
    eprintln!(
        "the recorder recorded {commands} commands of f1 (it takes the topic from everyone: its brain's and the flood's)"
    );
    let p = poses(&rec, "leader");
    for k in AT..end {
        let one = the_pose(&p, "leader", k);
        assert!(one.is_finite() && one.is_tracked(), "frame {k}: {one:?}");
    }
    assert_truly_in_formation(
        &rec,
        &s,
        end,
        &SECTION_4,
        "under the flood and the NaN poses",
    );
    assert_truly_in_formation(
        &rec,
        &s,
        to,
        &SECTION_4,
        "after the flood and the NaN poses",
    );
}
