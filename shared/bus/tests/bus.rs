//! Integration tests of `echelon_bus` over real iceoryx2 shared memory.
//!
//! Every test uses its own swarm (test tag + pid), rooted under a test folder in the temp dir,
//! and removes the swarm's namespace when done (also on failure, through a drop guard).

use std::path::PathBuf;
use std::process::{Child, Command as Process, Stdio};
use std::time::{Duration, Instant};

use echelon_bus::{
    self, Bus, Publisher, Subscriber, TopicKind, WaitOutcome, Waiter, remove_namespace_in,
};
use echelon_messages::{
    BrainState, Command, CommandMode, Message, Pose, Reference, Status, Tick, Truth,
};

type TestResult = Result<(), Box<dyn std::error::Error>>;

const WAIT: Duration = Duration::from_secs(10);

fn base() -> PathBuf {
    std::env::temp_dir().join("echelon-bus-tests")
}

fn swarm_name(tag: &str) -> String {
    format!("{tag}-{}", std::process::id())
}

/// Removes the swarm's namespace on drop (declare it before the buses so it drops last).
struct Namespace(String);

impl Drop for Namespace {
    fn drop(&mut self) {
        let _ = remove_namespace_in(&base(), &self.0);
    }
}

/// Waits until `sub` yields an accepted sample or `WAIT` passes.
fn receive<T: Message>(waiter: &mut Waiter, sub: &mut Subscriber<T>) -> Option<T> {
    let deadline = Instant::now() + WAIT;
    loop {
        if let Some(v) = sub.latest() {
            return Some(v);
        }
        match waiter.wait_until(deadline) {
            Ok(WaitOutcome::Fired(_)) | Ok(WaitOutcome::Interrupted) => {}
            Ok(WaitOutcome::Timeout) | Err(_) => return sub.latest(),
        }
    }
}

fn round_trip<T: Message + PartialEq>(a: &Bus, b: &Bus, vehicle: &str, sample: T) -> TestResult {
    let mut tx: Publisher<T> = a.publisher(vehicle, T::KIND)?;
    let mut rx: Subscriber<T> = b.subscriber(vehicle, T::KIND)?;
    let mut waiter = Waiter::new()?;
    waiter.attach(&rx)?;
    tx.publish_unstamped(&sample)?;
    let got = receive(&mut waiter, &mut rx).ok_or("no sample received")?;
    assert_eq!(got, sample, "{}", rx.service_name());

    // `publish` stamps the publication time and changes nothing else.
    let before = echelon_bus::monotonic_ns();
    tx.publish(&sample)?;
    let got = receive(&mut waiter, &mut rx).ok_or("no stamped sample received")?;
    assert!(got.stamp_wall_ns() >= before);
    let mut expected = sample;
    expected.set_stamp_wall_ns(got.stamp_wall_ns());
    assert_eq!(got, expected);
    assert_eq!(rx.counters().accepted(), 2);
    assert_eq!(tx.published(), 2);
    Ok(())
}

#[test]
fn round_trip_of_every_payload() -> TestResult {
    let swarm = swarm_name("roundtrip");
    let _ns = Namespace(swarm.clone());
    let a = Bus::open_in(&base(), &swarm, "node-a")?;
    let b = Bus::open_in(&base(), &swarm, "node-b")?;

    let truth = Truth {
        frame: 42,
        time_s: 0.84,
        stamp_wall_ns: 123,
        position_ned_m: [1.0, -2.0, -1.5],
        velocity_ned_mps: [0.1, 0.2, -0.3],
        attitude_wxyz: [0.5, 0.5, -0.5, 0.5],
        angular_velocity_body_radps: [0.01, -0.02, 0.03],
        acceleration_ned_mps2: [0.5, -0.25, 9.0],
        thrust_n: 0.981,
        command_frame: 41,
        flags: Truth::ARMED | Truth::COMMAND_STALE,
        reserved: [0; 4],
    };
    round_trip(&a, &b, "v1", truth)?;

    let pose = Pose {
        frame: 7,
        time_s: 0.14,
        stamp_wall_ns: 9,
        position_ned_m: [3.0, 4.0, -5.0],
        attitude_wxyz: [0.0, 1.0, 0.0, 0.0],
        velocity_ned_mps: [0.1, 0.2, 0.3],
        acceleration_ned_mps2: [-0.1, -0.2, -0.3],
        angular_velocity_body_radps: [0.01, 0.02, 0.03],
        tracked: 1,
        rates_valid: 1,
        reserved: [0; 6],
    };
    round_trip(&a, &b, "v1", pose)?;

    let cmd = Command {
        frame: 7,
        time_s: 0.14,
        stamp_wall_ns: 1,
        thrust_n: 1.2,
        torque_body_nm: [1e-3, -2e-3, 3e-4],
        body_rate_body_radps: [0.1, 0.2, 0.3],
        mode: CommandMode::ThrustBodyRates as u8,
        reserved: [0; 7],
    };
    round_trip(&a, &b, "v1", cmd)?;

    let reference = Reference {
        frame: 8,
        time_s: 0.16,
        stamp_wall_ns: 2,
        position_ned_m: [1.0, 2.0, -1.6],
        heading_rad: 0.7,
        speed_mps: 0.5,
        yaw_rate_radps: 0.05,
        vertical_velocity_mps: -0.1,
        ref_position_ned_m: [1.1, 2.1, -1.7],
        ref_velocity_ned_mps: [0.3, 0.4, 0.0],
        ref_acceleration_ned_mps2: [0.01, 0.02, 0.03],
        e1_m: [0.35, -0.35],
        e2: [0.1, -0.2],
        xi: [0.01, 0.02],
        psi_r_rad: 0.7,
        e_z_m: -0.3,
        generator_on: 1,
        reserved: [0; 7],
    };
    round_trip(&a, &b, "v2", reference)?;

    let status = Status {
        frame: 9,
        time_s: 0.18,
        stamp_wall_ns: 3,
        start_error_m: 0.05,
        tracking_error_m: 0.02,
        formation_error_m: 0.01,
        frames_received: 100,
        frames_rejected: 2,
        frames_late: 1,
        frames_missed: 3,
        state: BrainState::Formation as u8,
        role: 1,
        start_position_ned_m: [1.0, 0.5, -1.3],
        start_heading_rad: 2.35,
        heading_rad: 1.0,
        formation_started: 1,
        has_start: 1,
        reserved: [0; 4],
    };
    round_trip(&a, &b, "v2", status)?;

    let tick = Tick {
        frame: 10,
        time_s: 0.2,
        stamp_wall_ns: 4,
        dt_s: 0.02,
        lockstep: 1,
        reserved: [0; 7],
    };
    round_trip(&a, &b, echelon_bus::CLOCK_SOURCE, tick)?;
    Ok(())
}

#[test]
fn wrong_payload_and_bad_names_are_refused() -> TestResult {
    let swarm = swarm_name("refused");
    let _ns = Namespace(swarm.clone());
    let a = Bus::open_in(&base(), &swarm, "node")?;
    let e = a.publisher::<Pose>("v1", TopicKind::Truth).err();
    assert!(matches!(
        e,
        Some(echelon_bus::PublisherOpenError::WrongPayload { .. })
    ));
    let e = a.subscriber::<Pose>("v 1", TopicKind::Pose).err();
    let text = e.map(|e| e.to_string()).unwrap_or_default();
    assert!(text.contains("\"v 1\""), "{text}");
    let e = Bus::open_in(&base(), "bad/swarm", "node").err();
    assert!(matches!(
        e,
        Some(echelon_bus::BusOpenError::InvalidSwarmName(_))
    ));
    Ok(())
}

#[test]
fn two_swarms_do_not_see_each_other() -> TestResult {
    let swarm_a = swarm_name("iso-a");
    let swarm_b = swarm_name("iso-b");
    let _ns_a = Namespace(swarm_a.clone());
    let _ns_b = Namespace(swarm_b.clone());
    let a = Bus::open_in(&base(), &swarm_a, "node")?;
    let b = Bus::open_in(&base(), &swarm_b, "node")?;

    let mut tx_a = a.publisher::<Pose>("v1", TopicKind::Pose)?;
    let mut rx_a = a.subscriber::<Pose>("v1", TopicKind::Pose)?;
    let mut rx_b = b.subscriber::<Pose>("v1", TopicKind::Pose)?;
    let mut waiter_a = Waiter::new()?;
    waiter_a.attach(&rx_a)?;
    let mut waiter_b = Waiter::new()?;
    waiter_b.attach(&rx_b)?;

    tx_a.publish(&Pose {
        frame: 1,
        ..Pose::default()
    })?;
    assert_eq!(receive(&mut waiter_a, &mut rx_a).map(|p| p.frame), Some(1));
    let outcome = waiter_b.wait(Duration::from_millis(200))?;
    assert_eq!(outcome, WaitOutcome::Timeout);
    assert_eq!(rx_b.latest(), None);
    assert_eq!(rx_b.counters().received, 0);

    // Each swarm lists only its own vehicles (b has only its subscriber's topic).
    assert_eq!(
        a.discover_vehicles(TopicKind::Pose)?,
        vec!["v1".to_string()]
    );
    let _tx_b2 = b.publisher::<Truth>("only-b", TopicKind::Truth)?;
    assert_eq!(a.discover_vehicles(TopicKind::Truth)?, Vec::<String>::new());
    assert_eq!(
        b.discover_vehicles(TopicKind::Truth)?,
        vec!["only-b".to_string()]
    );
    Ok(())
}

#[test]
fn discover_finds_a_publisher_created_later() -> TestResult {
    let swarm = swarm_name("discover");
    let _ns = Namespace(swarm.clone());
    let mocap = Bus::open_in(&base(), &swarm, "mocap")?;
    assert!(mocap.discover_vehicles(TopicKind::Truth)?.is_empty());

    let plant = Bus::open_in(&base(), &swarm, "plant-p2")?;
    let _t2 = plant.publisher::<Truth>("p2", TopicKind::Truth)?;
    let _t1 = plant.publisher::<Truth>("p1", TopicKind::Truth)?;
    let _c1 = plant.subscriber::<Command>("p1", TopicKind::Cmd)?;
    assert_eq!(
        mocap.discover_vehicles(TopicKind::Truth)?,
        vec!["p1".to_string(), "p2".to_string()]
    );
    assert_eq!(
        mocap.discover_vehicles(TopicKind::Cmd)?,
        vec!["p1".to_string()]
    );
    assert!(mocap.discover_vehicles(TopicKind::Pose)?.is_empty());
    let report = mocap.cleanup_dead_nodes();
    assert_eq!(report.failed, 0);
    Ok(())
}

#[test]
fn late_subscriber_gets_the_last_sample() -> TestResult {
    let swarm = swarm_name("history");
    let _ns = Namespace(swarm.clone());
    let a = Bus::open_in(&base(), &swarm, "leader")?;
    let b = Bus::open_in(&base(), &swarm, "late")?;
    let mut tx = a.publisher::<Status>("leader", TopicKind::Status)?;
    for frame in 1..=3 {
        tx.publish(&Status {
            frame,
            ..Status::default()
        })?;
    }
    let mut rx = b.subscriber::<Status>("leader", TopicKind::Status)?;
    // iceoryx2 0.10 hands the history over when the publisher updates its connections (on its
    // next publish, or explicitly): a publisher of rare messages calls update_connections.
    tx.update_connections()?;
    let got = rx.latest().map(|s| s.frame);
    assert_eq!(got, Some(3));
    assert_eq!(rx.counters().received, 1, "history is 1 sample");
    Ok(())
}

#[test]
fn waiter_wakes_on_publish_and_times_out() -> TestResult {
    let swarm = swarm_name("waiter");
    let _ns = Namespace(swarm.clone());
    let a = Bus::open_in(&base(), &swarm, "pub")?;
    let b = Bus::open_in(&base(), &swarm, "sub")?;
    let mut tx1 = a.publisher::<Pose>("v1", TopicKind::Pose)?;
    let mut tx2 = a.publisher::<Pose>("v2", TopicKind::Pose)?;
    let mut rx1 = b.subscriber::<Pose>("v1", TopicKind::Pose)?;
    let mut rx2 = b.subscriber::<Pose>("v2", TopicKind::Pose)?;
    let mut waiter = Waiter::new()?;
    assert!(matches!(
        waiter.wait(Duration::from_millis(1)),
        Err(echelon_bus::WaitError::NoAttachments)
    ));
    let k1 = waiter.attach(&rx1)?;
    let k2 = waiter.attach(&rx2)?;

    assert_eq!(
        waiter.wait(Duration::from_millis(50))?,
        WaitOutcome::Timeout
    );

    tx2.publish(&Pose {
        frame: 5,
        ..Pose::default()
    })?;
    match waiter.wait(WAIT)? {
        WaitOutcome::Fired(fired) => {
            assert!(fired.contains(k2));
            assert!(!fired.contains(k1));
        }
        other => return Err(format!("expected a wake-up, got {other:?}").into()),
    }
    assert_eq!(rx2.latest().map(|p| p.frame), Some(5));
    // drained: nothing pending, so the next wait times out rather than spinning
    assert_eq!(
        waiter.wait(Duration::from_millis(50))?,
        WaitOutcome::Timeout
    );

    tx1.publish(&Pose {
        frame: 6,
        ..Pose::default()
    })?;
    tx2.publish(&Pose {
        frame: 6,
        ..Pose::default()
    })?;
    let deadline = Instant::now() + WAIT;
    let (mut seen1, mut seen2) = (false, false);
    while !(seen1 && seen2) && Instant::now() < deadline {
        if let WaitOutcome::Fired(fired) = waiter.wait_until(deadline)? {
            seen1 |= fired.contains(k1);
            seen2 |= fired.contains(k2);
        }
    }
    assert!(seen1 && seen2);
    assert_eq!(rx1.latest().map(|p| p.frame), Some(6));
    assert_eq!(rx2.latest().map(|p| p.frame), Some(6));
    Ok(())
}

/// One waiter watches hundreds of subscribers (a mocap emulator watching every plant of a
/// 256-vehicle swarm) and names exactly the ones that fired.
#[test]
fn waiter_watches_hundreds_of_subscribers() -> TestResult {
    let swarm = swarm_name("waiter-many");
    let _ns = Namespace(swarm.clone());
    let a = Bus::open_in(&base(), &swarm, "pub")?;
    let b = Bus::open_in(&base(), &swarm, "sub")?;
    const N: usize = 300;
    let mut txs = Vec::new();
    let mut rxs = Vec::new();
    let mut waiter = Waiter::new()?;
    let mut keys = Vec::new();
    for i in 0..N {
        let name = format!("v{i}");
        txs.push(a.publisher::<Truth>(&name, TopicKind::Truth)?);
        let rx = b.subscriber::<Truth>(&name, TopicKind::Truth)?;
        keys.push(waiter.attach(&rx)?);
        rxs.push(rx);
    }
    assert_eq!(waiter.len(), N);
    for i in [7usize, 64, 299] {
        txs[i].publish(&Truth {
            frame: i as u64,
            ..Truth::default()
        })?;
    }
    let deadline = Instant::now() + WAIT;
    let mut seen = std::collections::BTreeSet::new();
    while seen.len() < 3 && Instant::now() < deadline {
        if let WaitOutcome::Fired(fired) = waiter.wait_until(deadline)? {
            seen.extend(fired.iter().map(|k| k.index()));
        }
    }
    assert_eq!(seen.into_iter().collect::<Vec<_>>(), vec![7, 64, 299]);
    assert_eq!(rxs[64].latest().map(|t| t.frame), Some(64));
    assert_eq!(
        waiter.wait(Duration::from_millis(20))?,
        WaitOutcome::Timeout
    );
    Ok(())
}

#[test]
fn rejections_are_counted() -> TestResult {
    let swarm = swarm_name("reject");
    let _ns = Namespace(swarm.clone());
    let a = Bus::open_in(&base(), &swarm, "pub")?;
    let b = Bus::open_in(&base(), &swarm, "sub")?;
    let mut rx = b.subscriber::<Pose>("v1", TopicKind::Pose)?;
    let mut got = Vec::new();
    {
        let mut tx = a.publisher::<Pose>("v1", TopicKind::Pose)?;
        let pose = |frame: u64| Pose {
            frame,
            tracked: 1,
            ..Pose::default()
        };
        tx.publish(&pose(10))?;
        let mut bad = pose(11);
        bad.position_ned_m[2] = f64::NAN;
        tx.publish(&bad)?;
        tx.publish(&pose(8))?; // backwards, not a restart (8 > 10 / 2)
        rx.drain(|p| got.push(p.frame));
        tx.publish(&pose(12))?;
        tx.publish(&pose(3))?; // much lower: the frame source restarted
        rx.drain(|p| got.push(p.frame));
    }
    // A restarted publisher (new port) may start from 0.
    let mut tx = a.publisher::<Pose>("v1", TopicKind::Pose)?;
    tx.publish(&Pose {
        frame: 0,
        ..Pose::default()
    })?;
    rx.drain(|p| got.push(p.frame));
    assert_eq!(got, vec![10, 12, 3, 0]);
    let c = rx.counters();
    assert_eq!(c.received, 6);
    assert_eq!(c.rejected_nonfinite, 1);
    assert_eq!(c.rejected_backwards, 1);
    assert_eq!(c.restarts, 2);
    assert_eq!(c.accepted(), 4);
    Ok(())
}

/// A topic with an owner ([`Bus::subscriber_owned_by`]) accepts only the publishers of the
/// node its owner's claim names: a second node's commands are ignored, counted and named once
/// (with this process's pid); a restarted owner (new node, new claim) is accepted from its
/// first sample, the replaced one's leftovers rejected as superseded; with no claim at all
/// nothing is accepted. And while the claim is held, the namespace cannot be removed.
#[test]
fn a_topic_with_an_owner_ignores_every_other_publisher() -> TestResult {
    use echelon_bus::{Claim, NamespaceRemoveError, Role};
    let swarm = swarm_name("owner");
    let _ns = Namespace(swarm.clone());
    let owner = Role::Brain("v1".into());
    let plant = Bus::open_in(&base(), &swarm, "plant")?;
    let mut rx = plant.subscriber_owned_by::<Command>("v1", TopicKind::Cmd, &owner)?;
    assert_eq!(rx.owner(), Some(&owner));
    let cmd = |frame: u64| Command {
        frame,
        mode: CommandMode::ThrustBodyRates as u8,
        ..Command::default()
    };
    let mut got = Vec::new();
    // Nobody holds the claim: nothing is accepted.
    let stranger = Bus::open_in(&base(), &swarm, "stranger")?;
    let mut foreign = stranger.publisher::<Command>("v1", TopicKind::Cmd)?;
    foreign.publish(&cmd(1))?;
    rx.drain(|c| got.push(c.frame));
    assert!(got.is_empty(), "accepted {got:?} with no owner");
    // The owner: its claim names its node before it publishes.
    let mut claim = Claim::take_in(&base(), &swarm, owner.clone())?;
    let brain = Bus::open_in(&base(), &swarm, "brain")?;
    claim.record_node(&brain)?;
    let mut tx = brain.publisher::<Command>("v1", TopicKind::Cmd)?;
    for f in 2..5 {
        tx.publish(&cmd(f))?;
        foreign.publish(&cmd(100 + f))?;
    }
    rx.drain(|c| got.push(c.frame));
    assert_eq!(got, vec![2, 3, 4]);
    let c = rx.counters();
    assert_eq!((c.rejected_foreign, c.accepted()), (4, 3));
    let named = rx
        .next_foreign()
        .ok_or("the foreign publisher is not named")?;
    assert_eq!(named.pid, Some(std::process::id()));
    assert_eq!(named.owner_pid, None, "no owner when it was first ignored");
    assert_eq!(rx.next_foreign(), None, "named twice");
    assert_eq!(rx.foreign().len(), 1);
    assert_eq!(rx.foreign()[0].ignored, 4);
    // The swarm's namespace stays while the claim is held.
    match remove_namespace_in(&base(), &swarm) {
        Err(NamespaceRemoveError::ClaimsHeld { held, .. }) => {
            assert_eq!(held.len(), 1);
            assert_eq!(held[0].0, owner);
        }
        other => panic!("removed a held claim's namespace: {other:?}"),
    }
    // The owner restarts (a new node and claim): accepted from its first sample; what the old
    // port still sends is superseded.
    drop(claim);
    let mut claim = Claim::take_in(&base(), &swarm, owner.clone())?;
    let brain2 = Bus::open_in(&base(), &swarm, "brain2")?;
    claim.record_node(&brain2)?;
    let mut tx2 = brain2.publisher::<Command>("v1", TopicKind::Cmd)?;
    tx2.publish(&cmd(0))?;
    rx.drain(|c| got.push(c.frame));
    tx.publish(&cmd(5))?;
    rx.drain(|c| got.push(c.frame));
    tx2.publish(&cmd(1))?;
    rx.drain(|c| got.push(c.frame));
    assert_eq!(got, vec![2, 3, 4, 0, 1]);
    let c = rx.counters();
    assert_eq!(
        (c.restarts, c.rejected_superseded, c.rejected_foreign),
        (1, 1, 4)
    );
    drop((tx, tx2, foreign, claim));
    Ok(())
}

#[test]
fn namespace_cleanup_leaves_nothing() -> TestResult {
    let swarm = swarm_name("cleanup");
    let _ns = Namespace(swarm.clone());
    let root;
    {
        let a = Bus::open_in(&base(), &swarm, "pub")?;
        let b = Bus::open_in(&base(), &swarm, "sub")?;
        root = a.root().to_path_buf();
        let mut tx = a.publisher::<Truth>("v1", TopicKind::Truth)?;
        let mut rx = b.subscriber::<Truth>("v1", TopicKind::Truth)?;
        tx.publish(&Truth::default())?;
        assert!(rx.latest().is_some());
        assert!(root.is_dir());
        assert!(!echelon_bus::shm_files_of(&swarm)?.is_empty());
        // A live node blocks removal.
        let refused = remove_namespace_in(&base(), &swarm);
        assert!(matches!(
            refused,
            Err(echelon_bus::NamespaceRemoveError::NodesAlive { .. })
        ));
        assert!(root.is_dir());
    }
    let removal = remove_namespace_in(&base(), &swarm)?;
    assert!(removal.root_removed);
    assert_eq!(removal.root, root);
    // what `echelon clean` prints
    let files = removal.shm_files_removed.len();
    assert!(files > 0);
    let plural = if files == 1 { "" } else { "s" };
    assert_eq!(
        removal.to_string(),
        format!(
            "removed {}/ and {files} shared-memory file{plural} (/dev/shm/{}*)",
            root.display(),
            removal.prefix
        )
    );
    assert!(!root.exists(), "{} still exists", root.display());
    assert_eq!(echelon_bus::shm_files_of(&swarm)?, Vec::<String>::new());
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Cross-process
// ---------------------------------------------------------------------------------------------

const CHILD_ENV: &str = "ECHELON_BUS_TEST_CHILD";
const CHILD_SWARM_ENV: &str = "ECHELON_BUS_TEST_SWARM";
const CROSS_SAMPLES: u64 = 200;

/// Kills (by pid) and reaps the child when dropped, whatever happened in the test.
struct ChildGuard(Child);

impl Drop for ChildGuard {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            let _ = self.0.kill();
        }
        let _ = self.0.wait();
    }
}

/// The child's side: publish frames 0..N on `child/pose`, each until the parent acknowledges it
/// on `parent/status`, then exit cleanly.
fn child_publisher(swarm: &str) -> TestResult {
    let bus = Bus::open(swarm, "child")?;
    let mut tx = bus.publisher::<Pose>("child", TopicKind::Pose)?;
    let mut acks = bus.subscriber::<Status>("parent", TopicKind::Status)?;
    let mut waiter = Waiter::new()?;
    waiter.attach(&acks)?;
    let give_up = Instant::now() + Duration::from_secs(60);
    let mut acked = None;
    for frame in 0..CROSS_SAMPLES {
        while acked.is_none_or(|a| a < frame) {
            if Instant::now() > give_up {
                return Err("parent stopped acknowledging".into());
            }
            tx.publish(&Pose {
                frame,
                time_s: frame as f64 * 0.02,
                position_ned_m: [frame as f64, 0.0, -1.0],
                tracked: 1,
                ..Pose::default()
            })?;
            waiter.wait(Duration::from_millis(100))?;
            if let Some(s) = acks.latest() {
                acked = Some(s.frame);
            }
        }
    }
    Ok(())
}

#[test]
fn cross_process_publisher_delivers_every_sample() -> TestResult {
    if std::env::var_os(CHILD_ENV).is_some() {
        let swarm = std::env::var(CHILD_SWARM_ENV)?;
        return child_publisher(&swarm);
    }
    let swarm = swarm_name("xproc");
    let _ns = Namespace(swarm.clone());
    let bus = Bus::open_in(&base(), &swarm, "parent")?;
    let mut rx = bus.subscriber::<Pose>("child", TopicKind::Pose)?;
    let mut ack = bus.publisher::<Status>("parent", TopicKind::Status)?;
    let mut waiter = Waiter::new()?;
    waiter.attach(&rx)?;

    let exe = std::env::current_exe()?;
    let child = Process::new(exe)
        .args([
            "cross_process_publisher_delivers_every_sample",
            "--exact",
            "--test-threads=1",
        ])
        .env(CHILD_ENV, "publisher")
        .env(CHILD_SWARM_ENV, &swarm)
        .env(echelon_bus::ROOT_ENV, base())
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()?;
    let mut child = ChildGuard(child);

    let mut seen = vec![false; CROSS_SAMPLES as usize];
    let deadline = Instant::now() + Duration::from_secs(60);
    while seen.iter().any(|s| !s) && Instant::now() < deadline {
        waiter.wait(Duration::from_millis(100))?;
        let mut newest = None;
        rx.drain(|p| {
            assert_eq!(p.position_ned_m[0], p.frame as f64);
            if let Some(s) = seen.get_mut(p.frame as usize) {
                *s = true;
            }
            newest = Some(p.frame);
        });
        if let Some(frame) = newest {
            ack.publish(&Status {
                frame,
                ..Status::default()
            })?;
        }
    }
    let missing = seen.iter().filter(|s| !**s).count();
    assert_eq!(
        missing, 0,
        "{missing} of {CROSS_SAMPLES} samples never arrived"
    );

    let exit_deadline = Instant::now() + Duration::from_secs(30);
    let status = loop {
        if let Some(status) = child.0.try_wait()? {
            break status;
        }
        if Instant::now() > exit_deadline {
            return Err("child did not exit".into());
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(status.success(), "child failed: {status}");
    assert_eq!(rx.counters().rejected(), 0);
    Ok(())
}

#[test]
fn longest_swarm_name_fits_under_the_default_root() -> TestResult {
    let pid = std::process::id().to_string();
    let swarm = format!("{}{pid}", "L".repeat(echelon_bus::MAX_NAME_LEN - pid.len()));
    assert_eq!(swarm.len(), echelon_bus::MAX_NAME_LEN);
    let default_base = PathBuf::from(echelon_bus::DEFAULT_ROOT_BASE);
    {
        let a = Bus::open_in(&default_base, &swarm, "a")?;
        let mut tx = a.publisher::<Status>("v", TopicKind::Status)?;
        let mut rx = a.subscriber::<Status>("v", TopicKind::Status)?;
        let mut waiter = Waiter::new()?;
        waiter.attach(&rx)?;
        tx.publish(&Status::default())?;
        assert!(receive(&mut waiter, &mut rx).is_some());
    }
    remove_namespace_in(&default_base, &swarm)?;
    assert!(echelon_bus::shm_files_of(&swarm)?.is_empty());

    // A base too long for the Unix socket paths is refused up front, with the limit.
    let long_base = PathBuf::from(format!("/tmp/{}", "d".repeat(60)));
    let e = Bus::open_in(&long_base, &swarm, "a").err();
    assert!(
        matches!(e, Some(echelon_bus::BusOpenError::RootTooLong { .. })),
        "{e:?}"
    );
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// A segment half made by a killed process
// ---------------------------------------------------------------------------------------------

const HALF_MADE_ENV: &str = "ECHELON_BUS_TEST_HALF_MADE";

/// The victim's side: a publisher and a subscriber of its own topic, connected (a sample goes
/// through), then "ready" on stdout and a long sleep until the parent kills it.
fn half_made_victim(swarm: &str) -> TestResult {
    let bus = Bus::open(swarm, "victim")?;
    let mut tx = bus.publisher::<Pose>("victim", TopicKind::Pose)?;
    let mut rx = bus.subscriber::<Pose>("victim", TopicKind::Pose)?;
    let deadline = Instant::now() + WAIT;
    while rx.latest().is_none() {
        if Instant::now() > deadline {
            return Err("the victim's own sample never arrived".into());
        }
        tx.publish(&Pose::default())?;
        std::thread::sleep(Duration::from_millis(10));
    }
    println!("ready");
    std::thread::sleep(Duration::from_secs(120));
    Ok(())
}

/// A process killed between creating a shared-memory segment and sizing it leaves a file of
/// size zero. iceoryx2 0.10's opener retries such a file without a deadline (as root, who may
/// open it despite its write-only mode), and a new node's clean-up of the dead node opens every
/// connection of its ports: before the bus swept half-made segments, `Bus::open` hung there for
/// good (a restarted brain in `fifty_fast_restarts` stalled over 30 s, #17).
#[test]
fn a_segment_half_made_by_a_killed_process_does_not_hang_the_next_node() -> TestResult {
    use std::io::{BufRead, BufReader};
    if let Ok(mode) = std::env::var(HALF_MADE_ENV) {
        let swarm = std::env::var(CHILD_SWARM_ENV)?;
        return match mode.as_str() {
            "victim" => half_made_victim(&swarm),
            _ => Bus::open(&swarm, "opener").map(drop).map_err(Into::into),
        };
    }
    let swarm = swarm_name("halfmade");
    let _ns = Namespace(swarm.clone());
    let child = |mode: &str, stdout: Stdio| -> std::io::Result<Child> {
        Process::new(std::env::current_exe()?)
            .args([
                "a_segment_half_made_by_a_killed_process_does_not_hang_the_next_node",
                "--exact",
                "--test-threads=1",
                "--nocapture",
            ])
            .env(HALF_MADE_ENV, mode)
            .env(CHILD_SWARM_ENV, &swarm)
            .env(echelon_bus::ROOT_ENV, base())
            .stdin(Stdio::null())
            .stdout(stdout)
            .stderr(Stdio::inherit())
            .spawn()
    };
    let mut victim = ChildGuard(child("victim", Stdio::piped())?);
    let out = victim.0.stdout.take().ok_or("no stdout")?;
    let mut saw_ready = false;
    for line in BufReader::new(out).lines() {
        if line?.contains("ready") {
            saw_ready = true;
            break;
        }
    }
    assert!(saw_ready, "the victim never connected its own ports");
    victim.0.kill()?;
    victim.0.wait()?;

    // Make its connection segments look half made: size zero, as between shm_open and ftruncate.
    let connections: Vec<String> = echelon_bus::shm_files_of(&swarm)?
        .into_iter()
        .filter(|f| f.contains("connection"))
        .collect();
    assert!(
        !connections.is_empty(),
        "the victim left no connection segment in {}: {:?}",
        echelon_bus::SHM_DIR,
        echelon_bus::shm_files_of(&swarm)?
    );
    // Just made, as when a killed brain is restarted at once: too young for the sweep before
    // node creation, so node creation's clean-up waits on it until it is old enough to go.
    for name in &connections {
        let file = std::fs::OpenOptions::new()
            .write(true)
            .open(std::path::Path::new(echelon_bus::SHM_DIR).join(name))?;
        file.set_len(0)?;
        file.set_modified(std::time::SystemTime::now())?;
    }

    let mut opener = ChildGuard(child("opener", Stdio::null())?);
    let deadline = Instant::now() + Duration::from_secs(30);
    let status = loop {
        if let Some(status) = opener.0.try_wait()? {
            break status;
        }
        assert!(
            Instant::now() < deadline,
            "Bus::open hung for 30 s on the half-made segments {connections:?}"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(status.success(), "the opener failed: {status}");
    let left: Vec<String> = echelon_bus::shm_files_of(&swarm)?
        .into_iter()
        .filter(|f| connections.contains(f))
        .collect();
    assert!(left.is_empty(), "half-made segments left behind: {left:?}");
    Ok(())
}

/// iceoryx2 0.10 loses a wake-up when a notifier sends while its listener drains, and the
/// listener then never becomes readable again (`waiter.rs`, `drain`). Two publishers send as
/// fast as they can for 3 s; the subscriber waits on a [`Waiter`] all along, and no wait may
/// last its 2 s timeout while samples arrive. The race needs a send to land inside a drain, so
/// the test makes a lost wake likely, not certain: with one drain per wake, a 5 s version of it
/// slept through for good in 4 of 5 runs under a second test suite, and this one (where the
/// timeout's drain of every listener ends the sleep) failed 1 of 4.
#[test]
fn a_listener_notified_while_it_drains_is_woken_again() -> TestResult {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};
    let swarm = swarm_name("drainrace");
    let _ns = Namespace(swarm.clone());
    let stop = Arc::new(AtomicBool::new(false));
    let senders: Vec<_> = (0..2)
        .map(|p| {
            let (stop, swarm) = (Arc::clone(&stop), swarm.clone());
            std::thread::spawn(move || -> Result<u64, String> {
                let bus = Bus::open_in(&base(), &swarm, &format!("sender-{p}"))
                    .map_err(|e| e.to_string())?;
                let mut tx: Publisher<Tick> = bus
                    .publisher("clock", TopicKind::Frame)
                    .map_err(|e| e.to_string())?;
                let mut frame = 0u64;
                while !stop.load(Ordering::Relaxed) {
                    frame += 1;
                    let tick = Tick {
                        frame,
                        time_s: frame as f64 * 0.02,
                        stamp_wall_ns: 0,
                        dt_s: 0.02,
                        lockstep: 1,
                        reserved: [0; 7],
                    };
                    tx.publish(&tick).map_err(|e| e.to_string())?;
                    std::thread::yield_now();
                }
                Ok(frame)
            })
        })
        .collect();
    let bus = Bus::open_in(&base(), &swarm, "drainer")?;
    let mut rx: Subscriber<Tick> = bus.subscriber("clock", TopicKind::Frame)?;
    let mut waiter = Waiter::new()?;
    waiter.attach(&rx)?;
    // Both senders connected: the first sample arrived.
    let first = receive(&mut waiter, &mut rx);
    let timeout = Duration::from_secs(2);
    let end = Instant::now() + Duration::from_secs(3);
    let (mut wakes, mut slept_through) = (0u64, Vec::new());
    while first.is_some() && Instant::now() < end {
        let start = Instant::now();
        let outcome = waiter.wait(timeout)?;
        if start.elapsed() >= timeout {
            slept_through.push((wakes, outcome));
        } else if matches!(outcome, WaitOutcome::Fired(_)) {
            wakes += 1;
        }
        while rx.latest().is_some() {}
    }
    stop.store(true, Ordering::Relaxed);
    let mut sent = 0;
    for s in senders {
        sent += s.join().map_err(|_| "a sender panicked")??;
    }
    assert!(first.is_some(), "no sample arrived from the senders");
    assert!(
        wakes > 1000 && sent > 1000,
        "too little traffic to mean anything: {wakes} wakes, {sent} samples sent"
    );
    assert!(
        slept_through.is_empty(),
        "waits slept through their {timeout:?} timeout while {sent} samples were sent \
         (after how many wakes, and what the wait said): {slept_through:?}"
    );
    Ok(())
}
