//! Faults in recordings: a `FaultEvent` through a file and back, and a flow-controlled
//! (lockstep) recording of a fake `section-4` swarm on a real bus with a fault the test
//! publishes on `<swarm>/faults/fault` at a known frame. The report's faults section must be the
//! one a summary builder fed the same data gives (the launcher's), with the numbers the data
//! were made for; the CSV export and the figures show the fault.

mod common;

use std::collections::HashSet;
use std::time::Duration;

use common::{FakeSwarm, RecorderChild, cleanup, swarm_name, temp_dir};
use echelon_bus::{FAULT_SOURCE, TopicKind};
use echelon_core::faults::{ActionKind, FaultOccurrence, FaultTarget, Phase};
use echelon_core::scenario::Scenario;
use echelon_core::summary::{SummaryBuilder, VehicleSample};
use echelon_messages::{BrainState, FaultEvent, Reference, Status, Tick, Truth};
use echelon_recorder::{Recording, RecordingInfo, RecordingWriter, export_csv, plot, report};

const READY: Duration = Duration::from_secs(20);
const ACK: Duration = Duration::from_secs(10);

fn occurrence(phase: Phase, frame: u64) -> FaultOccurrence {
    FaultOccurrence {
        frame,
        time_s: frame as f64 * 0.02,
        index: Some(0),
        action: ActionKind::Freeze,
        target: FaultTarget::Brain("f2".into()),
        phase,
        span_frames: 40,
        value: 0.0,
    }
}

/// Every field of a fault event written to a file reads back equal, on the swarm-wide topic
/// `<swarm>/faults/fault`, with its occurrence; the CSV export writes `faults.csv`.
#[test]
fn a_fault_event_round_trips_through_a_recording() {
    let dir = temp_dir("fault-rt");
    let path = dir.join("faults.mcap");
    let mut noise = FaultEvent::of(&FaultOccurrence {
        frame: 1500,
        time_s: 30.0,
        index: None,
        action: ActionKind::Noise,
        target: FaultTarget::Vehicle("f1".into()),
        phase: Phase::Applied,
        span_frames: 100,
        value: 0.05,
    });
    noise.stamp_wall_ns = 123_456_789;
    let events = [
        noise,
        FaultEvent::of(&occurrence(Phase::Applied, 100)),
        FaultEvent::of(&occurrence(Phase::Ended, 140)),
    ];
    let mut w = RecordingWriter::create(&path, &RecordingInfo::new("rt")).expect("create");
    w.write("mocap", &Tick::default()).expect("tick");
    // Out of frame order in the file: read back sorted by frame.
    for e in [events[0], events[2], events[1]] {
        w.write(FAULT_SOURCE, &e).expect("fault");
    }
    w.finish().expect("finish");

    let rec = Recording::open(&path).expect("read back");
    assert_eq!(rec.undecodable, 0);
    assert_eq!(rec.faults, vec![events[1], events[2], events[0]]);
    assert!(rec.vehicles.is_empty(), "{:?}", rec.vehicles.keys());
    let topics: Vec<&str> = rec.channels.iter().map(|c| c.topic.as_str()).collect();
    assert!(topics.contains(&"rt/faults/fault"), "{topics:?}");
    let expected: Vec<FaultOccurrence> = [events[1], events[2], events[0]]
        .iter()
        .map(|e| e.occurrence().expect("decodes"))
        .collect();
    assert_eq!(rec.fault_occurrences(), expected);
    assert_eq!(rec.fault_occurrences()[2].value, 0.05);
    assert_eq!(rec.faults[2].stamp_wall_ns, 123_456_789);

    let csv = dir.join("csv");
    let files = export_csv(&rec, &csv).expect("csv");
    assert!(files.contains(&csv.join("faults.csv")), "{files:?}");
    let text = std::fs::read_to_string(csv.join("faults.csv")).expect("faults.csv");
    let mut lines = text.lines();
    assert!(
        lines
            .next()
            .unwrap_or_default()
            .starts_with("frame,time_s [s]"),
        "{text}"
    );
    assert_eq!(lines.count(), 3, "{text}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Frames of the fake flight (see [`messages`]).
const FRAMES: u64 = 260;
/// f2's brain is frozen at this frame ...
const APPLIED: u64 = 100;
/// ... and thawed at this one.
const ENDED: u64 = 140;

/// The messages of `frame` for leader, f1 and f2 (truth, reference, status): the leader flies
/// north at 0.5 m/s, the followers exactly at their offsets `d = [0.35, ±0.35, -0.3]` (virtual
/// heading 0), except f2, 0.5 m to the east of its place from frame 100 to 139 and holding from
/// frame 103 to 149; f1 is on the floor from frame 200 on.
fn messages(frame: u64) -> [(Truth, Option<Reference>, Status); 3] {
    let t = frame as f64 * 0.02;
    let x = 0.01 * frame as f64;
    let displaced = (APPLIED..ENDED).contains(&frame);
    let holding = (APPLIED + 3..150).contains(&frame);
    let make = |v: usize, p: [f64; 3], state: BrainState, error: f64| {
        let on_ground = p[2] >= 0.0;
        let truth = Truth {
            frame,
            time_s: t,
            position_ned_m: p,
            flags: if on_ground {
                Truth::ON_GROUND
            } else {
                Truth::ARMED
            },
            ..Truth::default()
        };
        let reference = (v > 0).then(|| Reference {
            frame,
            time_s: t,
            position_ned_m: p,
            ref_position_ned_m: p,
            heading_rad: 0.0,
            generator_on: 1,
            ..Reference::default()
        });
        let status = Status {
            frame,
            time_s: t,
            state: state as u8,
            role: u8::from(v > 0),
            formation_started: 1,
            formation_error_m: error,
            ..Status::default()
        };
        (truth, reference, status)
    };
    let f1_z = if frame >= 200 { 0.0 } else { -1.2 };
    [
        make(0, [x, 0.0, -1.5], BrainState::Formation, 0.0),
        make(1, [x - 0.35, -0.35, f1_z], BrainState::Formation, 0.0),
        make(
            2,
            [x - 0.35, if displaced { 0.85 } else { 0.35 }, -1.2],
            if holding {
                BrainState::Hold
            } else {
                BrainState::Formation
            },
            if displaced { 0.5 } else { 0.0 },
        ),
    ]
}

/// The report of a flow-controlled recording with a fault published at a known frame: its
/// faults section is the one a summary builder fed the same occurrences and samples gives
/// (as the launcher feeds its own), and what the data were made for: f2 (the frozen brain's
/// own vehicle, and nobody follows it) holds 3 frames after; the formation is back 10 frames
/// after the thaw (f2 in formation from frame 150, for more than 50 frames); the worst error is
/// f2's 0.5 m; f1 landed (at frame 200, within the episode). The table prints it, `faults.csv`
/// has both events, and every figure against time, `recovery.png` among them, is marked.
#[test]
fn the_report_of_a_recorded_fault_is_the_builders() {
    let swarm = swarm_name("rec-fault");
    let dir = temp_dir("rec-fault");
    let file = dir.join("fault.mcap");
    let applied = occurrence(Phase::Applied, APPLIED);
    let ended = occurrence(Phase::Ended, ENDED);
    {
        let mut fake = FakeSwarm::new(&swarm);
        let mut faults = fake
            .bus
            .publisher::<FaultEvent>(FAULT_SOURCE, TopicKind::Fault)
            .expect("fault publisher");
        let mut rec = RecorderChild::spawn(&swarm, &file, &[]);
        rec.wait_ready(READY);
        for k in 0..FRAMES {
            // As the launcher: a fault is published before the frame it acts at.
            if k == APPLIED {
                faults.publish(&FaultEvent::of(&applied)).expect("applied");
            }
            if k == ENDED {
                faults.publish(&FaultEvent::of(&ended)).expect("ended");
            }
            for (v, (truth, reference, status)) in messages(k).into_iter().enumerate() {
                fake.truth[v].publish(&truth).expect("truth");
                fake.status[v].publish(&status).expect("status");
                if let Some(r) = reference {
                    fake.reference[v - 1].publish(&r).expect("reference");
                }
            }
            let tick = Tick {
                frame: k,
                time_s: k as f64 * 0.02,
                lockstep: 1,
                ..Tick::default()
            };
            fake.clock.publish(&tick).expect("tick");
            if k >= 2 {
                fake.wait_ack(k - 2, ACK);
            }
        }
        fake.wait_ack(FRAMES - 1, ACK);
        rec.signal(libc::SIGTERM);
        let (status, out) = rec.wait(Duration::from_secs(10));
        assert!(status.success(), "{}: {status}\n{out}", rec.command);
    }
    cleanup(&swarm);

    let rec = Recording::open(&file).expect("read back");
    assert!(rec.complete, "{:?}", rec.stopped_at);
    assert_eq!(rec.clock.len() as u64, FRAMES);
    assert_eq!(
        rec.fault_occurrences(),
        vec![applied.clone(), ended.clone()]
    );

    // The builder fed as the launcher feeds it: the occurrence of frame F before frame F - 1.
    let scenario = Scenario::builtin("section-4")
        .expect("section-4")
        .into_scenario();
    let mut builder = SummaryBuilder::for_scenario(&scenario);
    for k in 0..FRAMES {
        if k + 1 == APPLIED {
            builder.add_fault(&applied);
        }
        if k + 1 == ENDED {
            builder.add_fault(&ended);
        }
        let samples: Vec<Option<VehicleSample>> = messages(k)
            .iter()
            .map(|(t, r, s)| {
                Some(VehicleSample {
                    position_m: t.position(),
                    on_ground: t.has(Truth::ON_GROUND),
                    virtual_heading_rad: r.map(|r| r.heading_rad),
                    tracking_error_m: r.map(|r| (t.position() - r.ref_position()).norm()),
                    formation_started: s.formation_has_started(),
                    state: s.brain_state().expect("state").as_str(),
                    formation_error_m: Some(s.formation_error_m),
                })
            })
            .collect();
        builder.add_frame(k as f64 * 0.02, &samples);
    }
    let own = builder.finish();

    let r = report(&rec).expect("report");
    let text = r.to_string();
    println!("{text}");
    assert_eq!(r.summary.faults.len(), 1, "{text}");
    assert_eq!(r.summary.faults, own.faults, "{text}");
    assert_eq!(r.summary.faults_table(), own.faults_table());
    let f = &r.summary.faults[0];
    assert_eq!((f.applied_frame, f.ended_frame), (APPLIED, Some(ENDED)));
    assert_eq!(f.episode_frames, FRAMES - APPLIED);
    assert_eq!(f.reactions.len(), 1, "{f:?}");
    assert_eq!(f.reactions[0].vehicle, "f2");
    assert_eq!(f.reactions[0].state.as_deref(), Some("hold"));
    assert_eq!(f.reactions[0].frames_after_fault, Some(3));
    assert_eq!(f.frames_to_formation, Some(10));
    let worst = f.worst_formation_error_m.expect("worst error");
    assert!((worst - 0.5).abs() < 1e-9, "{worst}");
    // The leader-f1 distance, ‖(0.35, 0.35, 0.3)‖, is the least.
    let least = f.least_separation_m.expect("least separation");
    assert!((least - 0.5788).abs() < 1e-4, "{least}");
    assert_eq!(f.landed, vec!["f1".to_string()]);
    assert!(
        text.contains("f2/brain freeze at frame 100 (2.00 s) for 40 frames"),
        "{text}"
    );
    assert!(text.contains("f2 hold after 3"), "{text}");

    // The figures against time mark the fault (its colour), the recovery figure among them.
    let figures = plot(&rec, &dir.join("figures")).expect("plot");
    let names: Vec<String> = figures
        .iter()
        .filter_map(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
        .collect();
    assert!(names.iter().any(|n| n == "recovery.png"), "{names:?}");
    for name in ["height.png", "tracking_errors.png", "recovery.png"] {
        let img = image::open(dir.join("figures").join(name))
            .unwrap_or_else(|e| panic!("{name}: {e}"))
            .to_rgb8();
        let colours: HashSet<[u8; 3]> = img.pixels().map(|p| p.0).collect();
        let marked = img.pixels().filter(|p| p.0 == [170, 0, 90]).count();
        assert!(colours.len() > 20, "{name}: {} colours", colours.len());
        assert!(marked > 200, "{name}: {marked} pixels of the fault colour");
    }
    let csv = dir.join("csv");
    export_csv(&rec, &csv).expect("csv");
    let faults_csv = std::fs::read_to_string(csv.join("faults.csv")).expect("faults.csv");
    assert_eq!(faults_csv.lines().count(), 3, "{faults_csv}");
    let _ = std::fs::remove_dir_all(&dir);
}
