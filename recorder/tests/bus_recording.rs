//! The recorder as a process on a real bus. A fake swarm (publishers of every kind for the
//! three vehicles of `section-4`, and a clock that waits for the recorder's acknowledgement of
//! each frame, as the lockstep mocap does) publishes known values; the `echelon-recorder`
//! binary records them. Each test has its own swarm and removes its namespace at the end.

mod common;

use std::time::Duration;

use common::{FakeSwarm, RecorderChild, VEHICLES, cleanup, swarm_name, temp_dir};
use echelon_bus::TopicKind;
use echelon_recorder::Recording;

const READY: Duration = Duration::from_secs(20);
const ACK: Duration = Duration::from_secs(10);

/// Every message published under flow control is in the file, with the values published, and
/// SIGTERM finishes the file: the standard reader finds its summary (statistics, indexes).
#[test]
fn records_every_message_and_sigterm_finishes_the_file() {
    let swarm = swarm_name("rec-all");
    let dir = temp_dir("rec-all");
    let file = dir.join("all.mcap");
    const FRAMES: u64 = 150;
    {
        let mut fake = FakeSwarm::new(&swarm);
        let mut rec = RecorderChild::spawn(&swarm, &file, &[]);
        rec.wait_ready(READY);
        for k in 0..FRAMES {
            fake.publish_frame(k);
            // At most 2 frames ahead of the recorder, as the lockstep mocap.
            if k >= 2 {
                fake.wait_ack(k - 2, ACK);
            }
        }
        fake.wait_ack(FRAMES - 1, ACK);
        rec.signal(libc::SIGTERM);
        let (status, out) = rec.wait(Duration::from_secs(10));
        assert!(status.success(), "{}: {status}\n{out}", rec.command);
        println!("{out}");
    }
    cleanup(&swarm);

    let bytes = std::fs::read(&file).expect("file");
    let summary = mcap::Summary::read(&bytes).expect("summary readable");
    let summary = summary.expect("SIGTERM left a summary section");
    let stats = summary.stats.as_ref().expect("statistics");
    // 3 truth + 3 pose + 3 cmd + 2 reference + 3 status + 1 clock per frame, on Echelon's
    // channels (the foxglove.* ones beside them: echelon_recorder::foxglove).
    let echelon: u64 = stats
        .channel_message_counts
        .iter()
        .filter(|(id, _)| {
            summary.channels[*id]
                .schema
                .as_ref()
                .is_some_and(|s| !s.name.starts_with("foxglove."))
        })
        .map(|(_, n)| n)
        .sum();
    assert_eq!(echelon, FRAMES * 15, "{stats:?}");
    // Every vehicle's transform once per frame, at its truth's time. (A frame's truths can reach
    // the recorder in two of its passes, and each pass ends with a /tf message: so there may be
    // more /tf messages than frames, each with the transforms that arrived.)
    let mut stamps: std::collections::BTreeMap<String, Vec<u64>> = Default::default();
    for m in mcap::MessageStream::new(&bytes).expect("messages") {
        let m = m.expect("message");
        if m.channel.topic != "/tf" {
            continue;
        }
        let v: serde_json::Value = serde_json::from_slice(&m.data).expect("/tf JSON");
        for tf in v["transforms"].as_array().expect("transforms") {
            let child = tf["child_frame_id"].as_str().expect("child").to_string();
            if child == "ned" {
                continue;
            }
            let t = &tf["timestamp"];
            stamps.entry(child).or_default().push(
                t["sec"].as_u64().expect("sec") * 1_000_000_000 + t["nsec"].as_u64().expect("nsec"),
            );
        }
    }
    assert_eq!(stamps.len(), VEHICLES.len(), "{:?}", stamps.keys());
    for (child, mut t) in stamps {
        let n = t.len();
        t.sort_unstable();
        t.dedup();
        assert_eq!(
            (n, t.len() as u64),
            (FRAMES as usize, FRAMES),
            "{child}'s transforms"
        );
    }
    assert!(!summary.chunk_indexes.is_empty());
    assert_eq!(summary.attachment_indexes.len(), 1);
    assert_eq!(summary.metadata_indexes.len(), 1);

    let rec = Recording::open(&file).expect("read back");
    assert!(rec.complete, "{:?}", rec.stopped_at);
    assert_eq!(rec.undecodable, 0);
    assert_eq!(rec.swarm.as_deref(), Some(swarm.as_str()));
    assert_eq!(
        rec.scenario.as_ref().map(|s| s.name.as_str()),
        Some("section-4")
    );
    assert_eq!(rec.metadata["echelon"]["scenario"], "section-4");
    assert_eq!(rec.clock.len() as u64, FRAMES);
    for (v, name) in VEHICLES.iter().enumerate() {
        let t = &rec.vehicles[*name];
        for kind in [
            TopicKind::Truth,
            TopicKind::Pose,
            TopicKind::Cmd,
            TopicKind::Status,
        ] {
            assert_eq!(t.count(kind) as u64, FRAMES, "{name}/{kind}");
        }
        let expected_refs = if v == 0 { 0 } else { FRAMES };
        assert_eq!(t.reference.len() as u64, expected_refs, "{name}/reference");
        for k in 0..FRAMES {
            let i = k as usize;
            // stamp_wall_ns is set by the publisher: compare everything else.
            let mut truth = t.truth[i];
            truth.stamp_wall_ns = 0;
            assert_eq!(truth, common::truth(v, k), "{name} truth {k}");
            let mut pose = t.pose[i];
            pose.stamp_wall_ns = 0;
            assert_eq!(pose, common::pose(v, k), "{name} pose {k}");
            let mut cmd = t.cmd[i];
            cmd.stamp_wall_ns = 0;
            assert_eq!(cmd, common::cmd(v, k), "{name} cmd {k}");
            let mut status = t.status[i];
            status.stamp_wall_ns = 0;
            assert_eq!(status, common::status(v, k), "{name} status {k}");
            if v > 0 {
                let mut r = t.reference[i];
                r.stamp_wall_ns = 0;
                assert_eq!(r, common::reference(v, k), "{name} reference {k}");
            }
            assert!(t.truth[i].stamp_wall_ns > 0);
        }
    }
    let topics: Vec<&str> = rec.channels.iter().map(|c| c.topic.as_str()).collect();
    assert!(
        topics.contains(&format!("{swarm}/f1/reference").as_str()),
        "{topics:?}"
    );
    assert!(
        topics.contains(&format!("{swarm}/mocap/frame").as_str()),
        "{topics:?}"
    );
    for c in &rec.channels {
        assert_eq!(c.message_encoding, "json");
        assert_eq!(c.schema_encoding, "jsonschema");
        assert!(c.schema_name.starts_with("echelon::"), "{c:?}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A recorder killed with SIGKILL leaves a file without summary from which every chunk
/// written before the kill reads back: all frames published more than a flush interval
/// before the kill are there, complete.
#[test]
fn sigkill_leaves_every_complete_chunk_readable() {
    let swarm = swarm_name("rec-kill");
    let dir = temp_dir("rec-kill");
    let file = dir.join("killed.mcap");
    const SAFE: u64 = 100;
    const MORE: u64 = 60;
    {
        let mut fake = FakeSwarm::new(&swarm);
        let mut rec = RecorderChild::spawn(&swarm, &file, &[]);
        rec.wait_ready(READY);
        for k in 0..SAFE {
            fake.publish_frame(k);
            fake.wait_ack(k, ACK);
        }
        // Frames < SAFE in a chunk on disk (the recorder closes one every second): wait until
        // the file, read as it is, holds them all.
        let started = std::time::Instant::now();
        loop {
            let on_disk = Recording::open(&file).ok().map_or(0, |r| {
                let kinds = [
                    TopicKind::Truth,
                    TopicKind::Pose,
                    TopicKind::Cmd,
                    TopicKind::Status,
                ];
                VEHICLES
                    .iter()
                    .flat_map(|v| kinds.map(|k| r.vehicles.get(*v).map_or(0, |t| t.count(k))))
                    .chain([r.clock.len()])
                    .min()
                    .unwrap_or(0)
            });
            if on_disk as u64 >= SAFE {
                break;
            }
            assert!(
                started.elapsed() < Duration::from_secs(30),
                "after 30 s the file holds {on_disk} of the first {SAFE} frames"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
        for k in SAFE..SAFE + MORE {
            fake.publish_frame(k);
            if k >= 2 {
                fake.wait_ack(k - 2, ACK);
            }
        }
        rec.signal(libc::SIGKILL);
        let (status, _) = rec.wait(Duration::from_secs(10));
        assert!(!status.success());
    }
    cleanup(&swarm);

    let bytes = std::fs::read(&file).expect("file");
    assert!(
        !matches!(mcap::Summary::read(&bytes), Ok(Some(_))),
        "a killed recorder cannot have written a summary"
    );
    let rec = Recording::open(&file).expect("a truncated file still opens");
    assert!(!rec.complete);
    println!(
        "killed file: {} bytes, {} messages read, stopped at: {:?}",
        bytes.len(),
        rec.message_count(),
        rec.stopped_at
    );
    assert_eq!(
        rec.scenario.as_ref().map(|s| s.name.as_str()),
        Some("section-4")
    );
    assert!(rec.clock.len() as u64 >= SAFE, "{} ticks", rec.clock.len());
    for (k, tick) in rec.clock.iter().take(SAFE as usize).enumerate() {
        assert_eq!(tick.frame, k as u64);
    }
    for (v, name) in VEHICLES.iter().enumerate() {
        let t = &rec.vehicles[*name];
        for kind in [
            TopicKind::Truth,
            TopicKind::Pose,
            TopicKind::Cmd,
            TopicKind::Status,
        ] {
            assert!(
                t.count(kind) as u64 >= SAFE,
                "{name}/{kind}: {}",
                t.count(kind)
            );
        }
        for k in 0..SAFE as usize {
            assert_eq!(t.truth[k].frame, k as u64);
            assert_eq!(
                t.truth[k].position_ned_m,
                common::truth(v, k as u64).position_ned_m
            );
            assert_eq!(t.status[k].frame, k as u64);
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
