//! The tracker on synthetic frames with known reactions, recoveries, landings and separations.

use super::*;
use crate::faults::FaultTarget;
use crate::summary::SummaryBuilder;
use nalgebra::Vector3;

/// leader, f1 -> leader, f2 -> f1 (a cascade), f3 -> leader.
fn tracker() -> RecoveryTracker {
    RecoveryTracker::new(
        ["leader", "f1", "f2", "f3"].map(String::from).to_vec(),
        vec![None, Some(0), Some(1), Some(0)],
        0.1,
    )
}

fn sample(p: [f64; 3], state: &'static str, error: f64) -> Option<VehicleSample> {
    Some(VehicleSample {
        position_m: Vector3::from(p),
        on_ground: p[2] >= 0.0,
        virtual_heading_rad: None,
        tracking_error_m: None,
        formation_started: true,
        state,
        formation_error_m: Some(error),
    })
}

fn occurrence(
    target: FaultTarget,
    action: ActionKind,
    phase: Phase,
    frame: u64,
    span_frames: u32,
) -> FaultOccurrence {
    FaultOccurrence {
        frame,
        time_s: frame as f64 * 0.02,
        index: Some(0),
        action,
        target,
        phase,
        span_frames,
        value: 0.0,
    }
}

/// f1's brain killed at frame 100 and restarted at 150: f1 itself never reacts (its brain is
/// gone, then re-initialises), f2 (its follower) holds 3 frames after; the formation is back at
/// frame 210 (f2 back in formation; f1 from 200), 60 frames after the restart; the worst error
/// is f1's 0.5 m while it rejoins (f2's true error of 0.7 m while f1 is unseen is not used: its
/// leader has no sample, so its brain's 0.3 m counts); f2 comes within 0.25 m of f1 at frame
/// 180 (f3's 0.1 m from the leader at frame 50 is before the fault); f3 lands at frame 300.
#[test]
fn a_killed_brain_restarted_gives_its_followers_reaction_and_the_formation_back() {
    let mut t = tracker();
    let applied = occurrence(
        FaultTarget::Brain("f1".into()),
        ActionKind::Kill,
        Phase::Applied,
        100,
        50,
    );
    let restarted = Phase::Restarted;
    for k in 0..400u64 {
        // As the launcher: a frame's occurrence before the frame before it.
        if k == 99 {
            t.add_occurrence(&applied);
        }
        if k == 149 {
            t.add_occurrence(&FaultOccurrence {
                phase: restarted,
                ..occurrence(
                    FaultTarget::Brain("f1".into()),
                    ActionKind::Kill,
                    restarted,
                    150,
                    50,
                )
            });
        }
        let leader = sample([0.0, 0.0, -1.0], "formation", 0.0);
        let f1 = match k {
            100..150 => None,
            150..160 => sample([0.0, 1.0, -1.0], "waiting", 0.5),
            160..200 => sample([0.0, 1.0, -1.0], "rejoin", 0.5),
            _ => sample([0.0, 1.0, -1.0], "formation", 0.05),
        };
        let f2_state = match k {
            103..210 => "hold",
            _ => "formation",
        };
        let f2_error = if (100..210).contains(&k) { 0.3 } else { 0.02 };
        let f2_at = if k == 180 { 1.25 } else { 2.0 };
        let f2 = sample([0.0, f2_at, -1.0], f2_state, f2_error);
        let f3_at = match k {
            50 => [0.0, -0.1, -1.0],
            300.. => [0.0, -1.0, 0.0],
            _ => [0.0, -1.0, -1.0],
        };
        let f3 = sample(f3_at, "formation", 0.01);
        let true_f2 = if (100..150).contains(&k) {
            0.7
        } else {
            f2_error
        };
        let true_errors = [
            None,
            f1.map(|s| s.formation_error_m.unwrap_or(0.0)),
            Some(true_f2),
            Some(0.01),
        ];
        t.add_frame(k, &[leader, f1, f2, f3], &true_errors);
    }
    let r = t.finish();
    assert_eq!(r.len(), 1, "{r:?}");
    let r = &r[0];
    assert_eq!(
        r.fault,
        "f1/brain kill at frame 100 (2.00 s), restarted after 50 frames"
    );
    assert_eq!(
        (r.action.as_str(), r.target.as_str(), r.index),
        ("kill", "f1/brain", Some(0))
    );
    assert_eq!((r.applied_frame, r.applied_time_s), (100, 2.0));
    assert_eq!((r.ended_frame, r.ended_time_s), (Some(150), Some(3.0)));
    assert_eq!(r.episode_frames, 300);
    assert_eq!(
        r.reactions,
        vec![
            Reaction {
                vehicle: "f1".into(),
                state: None,
                frames_after_fault: None
            },
            Reaction {
                vehicle: "f2".into(),
                state: Some("hold".into()),
                frames_after_fault: Some(3)
            },
        ]
    );
    assert_eq!(r.frames_to_formation, Some(60));
    assert_eq!(r.worst_formation_error_m, Some(0.5));
    assert_eq!(r.least_separation_m, Some(0.25));
    assert_eq!(r.landed, vec!["f3".to_string()]);
}

/// Two faults: a rogue NaN publisher on f1 at frame 100 for 20 frames, then a frozen motion
/// capture at frame 130 for 10 frames, after which f2 holds for good. The first fault's episode
/// ends at frame 129 (30 frames): nobody reacted in it (state None), and its formation is not
/// back (10 frames from its end to the second fault, fewer than 50). The second's dependents
/// are every vehicle; only f2 reacts, 15 frames after, and its formation is never back.
/// Occurrences come in any order, one of them twice.
#[test]
fn a_fault_nobody_reacts_to_and_one_never_recovered_from() {
    let mut t = tracker();
    let a = occurrence(
        FaultTarget::Vehicle("f1".into()),
        ActionKind::Nan,
        Phase::Applied,
        100,
        20,
    );
    let a_end = FaultOccurrence {
        phase: Phase::Ended,
        frame: 120,
        time_s: 2.4,
        ..a.clone()
    };
    let b = FaultOccurrence {
        index: Some(1),
        ..occurrence(
            FaultTarget::Mocap,
            ActionKind::Freeze,
            Phase::Applied,
            130,
            10,
        )
    };
    let b_end = FaultOccurrence {
        phase: Phase::Ended,
        frame: 140,
        time_s: 2.8,
        ..b.clone()
    };
    for o in [&b_end, &b, &a_end, &a, &a] {
        t.add_occurrence(o);
    }
    for k in 0..300u64 {
        let f2_state = if k >= 145 { "hold" } else { "formation" };
        let samples = [
            sample([0.0, 0.0, -1.0], "formation", 0.0),
            sample([0.0, 1.0, -1.0], "formation", 0.05),
            sample([0.0, 2.0, -1.0], f2_state, 0.02),
            sample([0.0, -1.0, -1.0], "formation", 0.01),
        ];
        t.add_frame(k, &samples, &[None, Some(0.05), Some(0.02), Some(0.01)]);
    }
    let r = t.finish();
    assert_eq!(r.len(), 2, "{r:?}");
    let (first, second) = (&r[0], &r[1]);
    assert_eq!((first.applied_frame, first.ended_frame), (100, Some(120)));
    assert_eq!(first.episode_frames, 30);
    let none = |v: &str| Reaction {
        vehicle: v.into(),
        state: None,
        frames_after_fault: None,
    };
    assert_eq!(first.reactions, vec![none("f1"), none("f2")]);
    assert_eq!(first.frames_to_formation, None);
    assert_eq!(first.worst_formation_error_m, Some(0.05));
    assert_eq!(first.least_separation_m, Some(1.0));
    assert!(first.landed.is_empty());
    assert_eq!(first.fault, "f1 nan at frame 100 (2.00 s) for 20 frames");

    assert_eq!((second.applied_frame, second.ended_frame), (130, Some(140)));
    assert_eq!(second.index, Some(1));
    assert_eq!(second.episode_frames, 170);
    assert_eq!(
        second.reactions,
        vec![
            none("leader"),
            none("f1"),
            Reaction {
                vehicle: "f2".into(),
                state: Some("hold".into()),
                frames_after_fault: Some(15)
            },
            none("f3"),
        ]
    );
    assert_eq!(second.frames_to_formation, None);
    assert_eq!(second.worst_formation_error_m, Some(0.05));
    assert!(second.landed.is_empty());
}

/// Through the summary builder, frames numbered by their time at 50 Hz (the first frame added
/// is frame 10): f1 flies exactly at its offset behind the leader, so its true error is 0
/// while its brain says 0.5 m; the true error counts (its leader flies); f1's hold at frame 33
/// is 3 frames after the fault at frame 30, and the formation is back from frame 34, 4 frames
/// after the fault (it has no end). A summary without faults has no `faults` in its JSON; with one, the
/// JSON reads back equal and the table has the faults section.
#[test]
fn the_summary_builder_numbers_frames_by_time_and_reports_faults() {
    use crate::generator::FormationOffset;
    let names = vec!["leader".to_string(), "f1".to_string()];
    let leaders = vec![
        None,
        Some((
            0,
            FormationOffset {
                dx_m: 0.5,
                dy_m: 0.0,
                dz_m: 0.0,
            },
        )),
    ];
    let mut b = SummaryBuilder::new("t", names, leaders, 0.0).with_frame_rate_hz(50.0);
    let json = serde_json::to_string(&b.finish()).unwrap();
    assert!(!json.contains("faults"), "{json}");
    b.add_fault(&occurrence(
        FaultTarget::Vehicle("f1".into()),
        ActionKind::Noise,
        Phase::Applied,
        30,
        0,
    ));
    for k in 10..120u64 {
        // Exact binary fractions: every error and distance is exact.
        let x = k as f64 * 0.25;
        let state = if k == 33 { "hold" } else { "formation" };
        let leader = sample([x, 0.0, -1.0], "formation", 0.0);
        let mut f1 = sample([x - 0.5, 0.0, -1.0], state, 0.5);
        if let Some(s) = &mut f1 {
            s.virtual_heading_rad = Some(0.0);
        }
        b.add_frame(k as f64 * 0.02, &[leader, f1]);
    }
    assert_eq!(b.last_recovery_errors(), &[None, Some(0.0)]);
    let s = b.finish();
    assert_eq!(s.faults.len(), 1, "{s:?}");
    let r = &s.faults[0];
    assert_eq!(r.applied_frame, 30);
    assert_eq!(r.episode_frames, 90);
    assert_eq!(
        r.reactions,
        vec![Reaction {
            vehicle: "f1".into(),
            state: Some("hold".into()),
            frames_after_fault: Some(3)
        }]
    );
    // Frame 33 (hold) breaks the run: back from frame 34, 4 frames after the fault.
    assert_eq!(r.frames_to_formation, Some(4));
    assert_eq!(r.worst_formation_error_m, Some(0.0));
    assert_eq!(r.least_separation_m, Some(0.5));
    let json = serde_json::to_string_pretty(&s).unwrap();
    assert!(json.contains("\"faults\""), "{json}");
    let back: crate::summary::RunSummary = serde_json::from_str(&json).unwrap();
    assert_eq!(back, s);
    let table = s.table();
    println!("{table}");
    assert!(table.contains("faults"), "{table}");
    assert!(
        table.contains("f1 noise at frame 30 (0.60 s), sigma 0 m"),
        "{table}"
    );
    assert!(table.contains("f1 hold after 3"), "{table}");
}

#[test]
fn the_formation_is_back_after_fifty_frames_in_a_row_from_the_end() {
    let frames: Vec<(u64, bool)> = (0..200).map(|k| (k, !(60..70).contains(&k))).collect();
    assert_eq!(back_after(&frames, 0), Some(0));
    assert_eq!(back_after(&frames, 20), Some(50));
    assert_eq!(back_after(&frames, 65), Some(5));
    assert_eq!(back_after(&frames, 151), None);
    assert_eq!(back_after(&frames, 150), Some(0));
}
