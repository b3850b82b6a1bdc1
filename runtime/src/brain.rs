//! `leader-proc` and `follower-proc`: one vehicle's brain ([`echelon_core::brain`]) on the bus.
//!
//! For every frame `k` on `<swarm>/mocap/frame` it reads its own pose of frame `k`, its plant's
//! gyro, and, for a follower, its leader's pose of frame `k` and the leader's newest status from
//! an earlier frame; a leader reads the newest earlier status of every brain it waits for (the
//! trigger (35)). It publishes its status, its reference and then its command for frame `k`, in
//! that order, so that in lockstep every status of frame `k` is out before any plant moves on.
//!
//! A pose of an earlier frame that arrives late (a motion-capture `latency` fault delays the
//! stream; the poses keep their own frame numbers) is used once, at the frame it arrives in, as a
//! measurement of its own instant, and counted in the status's `frames_late`; a pose stamped
//! after the current frame is rejected (`frames_rejected`).

use crate::args::{
    FlagScenario, NameList, SwarmArgs, flag_vehicle, one_vehicle, parse_names, parse_vec3,
};
use crate::exit::RunError;
use crate::signals::StopFlag;
use echelon_bus::Role as Owner;
use echelon_bus::{Bus, CLOCK_SOURCE, Subscriber, TopicKind, WaitOutcome, Waiter};
use echelon_core::brain::{Brain, BrainConfig, BrainInput, PeerStatus, Role};
use echelon_core::estimator::EstimatorConfig;
use echelon_core::firmware::ActuationMode;
use echelon_core::handover::Handover;
use echelon_core::mocap::Measurement;
use echelon_core::paths::PathConfig;
use echelon_core::scenario::{ValidScenario, VehicleConfig};
use echelon_core::sim::counts_as_ready;
use echelon_messages::wire::{command_of, measurement_of, peer_of, reference_of, status_of};
use echelon_messages::{Command, Pose, Reference, Status, Tick, Truth};
use std::time::{Duration, Instant};

/// Settings both brains take.
#[derive(Debug, Clone, clap::Args)]
pub struct BrainCommon {
    /// The swarm it flies in, and its scenario.
    #[command(flatten)]
    pub swarm: SwarmArgs,
    /// Vehicle name (its plant has the same name).
    #[arg(long)]
    pub vehicle: String,
    /// Actuation: "body-rate" (thrust + angular velocity, Section 4) or "torque" (thrust +
    /// torque, Section 3.2). Default: the scenario's, else body-rate.
    #[arg(long)]
    pub actuation: Option<String>,
    /// e_max of the trigger (35), m. Default: the scenario's, else 0.1.
    #[arg(long)]
    pub trigger_e_max_m: Option<f64>,
    /// Motion-capture rate, Hz (sizes the estimators). Default: the scenario's, else 50.
    #[arg(long)]
    pub mocap_rate_hz: Option<f64>,
    /// Motion-capture model the own-state filter assumes: "pose" or "full-state".
    /// Default: the scenario's, else pose.
    #[arg(long)]
    pub mocap_model: Option<String>,
}

/// `leader-proc`: a leader's brain.
#[derive(Debug, Clone, clap::Parser)]
#[command(
    name = "leader-proc",
    version,
    about = "The brain of a leader: flies a reference path with the tracking controller of Section 3.2"
)]
pub struct LeaderArgs {
    /// What every brain takes.
    #[command(flatten)]
    pub common: BrainCommon,
    /// The reference path: a kind (lemniscate73, lemniscate32, circle, line, hover, waypoints)
    /// with its defaults, or an inline TOML table such as
    /// '{ kind = "circle", radius_m = 2.0, speed_mps = 0.5, center_m = [0.0, 0.0, -1.5] }'.
    /// Default: the scenario's, else lemniscate73 (the experiment's, Section 4.1).
    #[arg(long)]
    pub path: Option<String>,
    /// Brains that must be at their initial references before the path starts (the trigger
    /// (35)), comma-separated. Default: every other vehicle of the scenario, else none.
    #[arg(long, value_parser = parse_names)]
    pub wait_for: Option<NameList>,
}

/// `follower-proc`: a follower's brain.
#[derive(Debug, Clone, clap::Parser)]
#[command(
    name = "follower-proc",
    version,
    about = "The brain of a follower: generates its trajectory from its leader's motion (Section 2) and tracks it (Section 3.2)"
)]
pub struct FollowerArgs {
    /// What every brain takes.
    #[command(flatten)]
    pub common: BrainCommon,
    /// The vehicle it follows: a leader or another follower (a cascade).
    /// Default: the scenario's.
    #[arg(long)]
    pub leader: Option<String>,
    /// The distance vector d = dx,dy,dz, m (7), (33): where the leader is seen from the virtual
    /// follower (x forward, y right, z down). d_x must not be 0. Default: the scenario's.
    #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true)]
    pub offset: Option<[f64; 3]>,
    /// Estimator of the leader's velocity and acceleration: "moving-average" (the paper's 100
    /// taps), "kalman", "savitzky-golay", or an inline TOML table
    /// '{ kind = "moving_average", taps = 50 }'. Default: the scenario's, else kalman.
    #[arg(long)]
    pub estimator: Option<String>,
    /// The successor of its leader (echelon_core::handover): this vehicle's own name makes it
    /// lead the others when its leader is lost; another name makes it follow that vehicle then.
    /// Default: the scenario's (its leader's `successor`), else none (it holds and waits).
    #[arg(long)]
    pub successor: Option<String>,
    // `[,dz]` in the help text below is an optional part, not a link.
    #[allow(rustdoc::broken_intra_doc_links)]
    /// d = dx,dy[,dz] to the successor after a hand-over, m. Default: the scenario's `handover`,
    /// else d - d_S (echelon_core::handover::handover_offset; needs the scenario).
    #[arg(long, value_parser = crate::args::parse_offset_2_or_3, allow_hyphen_values = true)]
    pub handover_offset: Option<[Option<f64>; 3]>,
}

fn parse_inline<T: serde::de::DeserializeOwned>(flag: &str, spec: &str) -> Result<T, RunError> {
    let text = if spec.trim_start().starts_with('{') {
        format!("value = {spec}")
    } else {
        format!("value = {{ kind = {:?} }}", spec.replace('-', "_"))
    };
    #[derive(serde::Deserialize)]
    struct Wrap<T> {
        value: T,
    }
    toml::from_str::<Wrap<T>>(&text)
        .map(|w| w.value)
        .map_err(|e| RunError::Usage(format!("{flag} {spec:?}: {}", e.message())))
}

/// The brain's configuration and what it listens to.
#[derive(Debug, Clone)]
pub struct BrainRunConfig {
    /// The swarm's name.
    pub swarm: String,
    /// The brain, from the validated scenario.
    pub brain: BrainConfig,
    /// Motion-capture rate, Hz (sizes the estimators).
    pub mocap_rate_hz: f64,
    /// Brains whose status feeds the trigger (leaders).
    pub wait_for: Vec<String>,
}

impl BrainCommon {
    /// The scenario of `--scenario`, else the one-vehicle scenario `make` makes from the flags,
    /// with the flags both brains take written into it; and this vehicle's index in it.
    fn scenario(
        &self,
        make: impl FnOnce() -> Result<VehicleConfig, RunError>,
    ) -> Result<(FlagScenario, usize), RunError> {
        self.swarm.validate()?;
        let mut fs = FlagScenario::new(&self.swarm, || make().map(one_vehicle))?;
        if !fs.from_file() {
            fs.blame("--vehicle", &["name".into(), "vehicles[0].name".into()]);
        }
        let i = fs.vehicle_index(&self.vehicle)?;
        if let Some(a) = &self.actuation {
            let mode = match a.as_str() {
                "body-rate" | "body_rate" => ActuationMode::BodyRate,
                "torque" => ActuationMode::Torque,
                other => {
                    return Err(RunError::Usage(format!(
                        "--actuation {other:?}: expected \"body-rate\" or \"torque\""
                    )));
                }
            };
            fs.set("--actuation", &[format!("vehicles[{i}].actuation")], |s| {
                s.vehicles[i].actuation = Some(mode)
            });
        }
        if let Some(e) = self.trigger_e_max_m {
            fs.set(
                "--trigger-e-max-m",
                &["formation.trigger_e_max_m".into()],
                |s| s.formation.trigger_e_max_m = e,
            );
        }
        if let Some(m) = &self.mocap_model {
            let model = crate::args::parse_measurement_model("--mocap-model", m)?;
            fs.set("--mocap-model", &["mocap.model".into()], |s| {
                s.mocap.model = model
            });
        }
        if let Some(r) = self.mocap_rate_hz {
            fs.set(
                "--mocap-rate-hz",
                &["mocap.rate_hz".into(), "plant_rate_hz".into()],
                |s| s.mocap.rate_hz = r,
            );
        }
        Ok((fs, i))
    }
}

/// The configuration of vehicle `name` of a validated scenario.
fn run_config(
    common: &BrainCommon,
    valid: &ValidScenario,
    wait_for: Vec<String>,
) -> Result<BrainRunConfig, RunError> {
    let brain = valid.brain_config(&common.vehicle).ok_or_else(|| {
        RunError::Usage(format!(
            "--vehicle {:?}: no such vehicle in the scenario",
            common.vehicle
        ))
    })?;
    Ok(BrainRunConfig {
        swarm: common.swarm.swarm.clone(),
        brain,
        mocap_rate_hz: valid.mocap.rate_hz,
        wait_for,
    })
}

impl LeaderArgs {
    /// Resolves the configuration: the scenario with the flags, validated.
    pub fn config(&self) -> Result<BrainRunConfig, RunError> {
        let path = self
            .path
            .as_deref()
            .map(|p| parse_inline::<PathConfig>("--path", p))
            .transpose()?;
        let name = &self.common.vehicle;
        let (mut fs, i) = self.common.scenario(|| {
            Ok(VehicleConfig {
                path: Some(PathConfig::default()),
                ..flag_vehicle(name)
            })
        })?;
        match path {
            // A path makes the vehicle a leader, whatever the scenario says it is.
            Some(p) => fs.set("--path", &[format!("vehicles[{i}].path")], |s| {
                let v = &mut s.vehicles[i];
                v.path = Some(p);
                v.leader = None;
                v.offset_m = None;
                v.handover = None;
            }),
            None if fs.scenario().vehicles[i].path.is_none() => {
                return Err(RunError::Usage(format!(
                    "vehicle {name:?} is a follower in the scenario: run follower-proc for it"
                )));
            }
            None => {}
        }
        let valid = fs.validated()?;
        let wait_for = match &self.wait_for {
            Some(w) => w.0.clone(),
            None => valid
                .vehicles
                .iter()
                .filter(|v| &v.name != name)
                .map(|v| v.name.clone())
                .collect(),
        };
        run_config(&self.common, &valid, wait_for)
    }
}

impl FollowerArgs {
    /// Resolves the configuration: the scenario with the flags, validated.
    pub fn config(&self) -> Result<BrainRunConfig, RunError> {
        let estimator = self
            .estimator
            .as_deref()
            .map(|e| parse_inline::<EstimatorConfig>("--estimator", e))
            .transpose()?;
        let name = &self.common.vehicle;
        let (mut fs, i) = self.common.scenario(|| {
            let leader = self.leader.clone().ok_or_else(|| {
                RunError::Usage("--leader NAME is required without --scenario".into())
            })?;
            let offset = self.offset.ok_or_else(|| {
                RunError::Usage("--offset dx,dy,dz is required without --scenario".into())
            })?;
            Ok(VehicleConfig {
                leader: Some(leader),
                offset_m: Some(offset),
                ..flag_vehicle(name)
            })
        })?;
        let at = |f: &str| format!("vehicles[{i}].{f}");
        match &self.leader {
            // A leader makes the vehicle a follower, whatever the scenario says it is.
            Some(l) => {
                let l = l.clone();
                fs.know(&l, "--leader");
                fs.set("--leader", &[at("leader")], |s| {
                    let v = &mut s.vehicles[i];
                    v.leader = Some(l);
                    v.path = None;
                });
            }
            None if fs.scenario().vehicles[i].leader.is_none() => {
                return Err(RunError::Usage(format!(
                    "vehicle {name:?} is a leader in the scenario: run leader-proc for it"
                )));
            }
            None => {}
        }
        if let Some(d) = self.offset {
            fs.set("--offset", &[at("offset_m")], |s| {
                s.vehicles[i].offset_m = Some(d)
            });
        }
        if let Some(e) = estimator {
            fs.set("--estimator", &[at("estimator")], |s| {
                s.vehicles[i].estimator = Some(e)
            });
        }
        crate::handover::apply_flags(&mut fs, i, self.successor.as_deref(), self.handover_offset)?;
        let valid = fs.validated()?;
        run_config(&self.common, &valid, Vec::new())
    }
}

/// The newest status of a peer published for a frame before the current one.
struct PeerTracker {
    sub: Subscriber<Status>,
    newest: Option<Status>,
    before: Option<Status>,
}

impl PeerTracker {
    fn new(sub: Subscriber<Status>) -> Self {
        Self {
            sub,
            newest: None,
            before: None,
        }
    }

    /// Drains the port and returns the newest status with `frame < k`.
    fn before_frame(&mut self, k: u64) -> Option<PeerStatus> {
        let (newest, before) = (&mut self.newest, &mut self.before);
        self.sub.drain(|s| {
            if newest.is_some_and(|n| n.frame < s.frame) {
                *before = *newest;
            }
            *newest = Some(s);
        });
        [self.newest, self.before]
            .into_iter()
            .flatten()
            .filter(|s| s.frame < k)
            .max_by_key(|s| s.frame)
            .map(|s| peer_of(&s))
    }
}

/// What a brain keeps of one pose topic between frames.
#[derive(Debug, Clone, Copy, Default)]
struct PoseSlot {
    /// The newest due pose received.
    newest: Option<Pose>,
    /// The frame of the last pose used.
    used: Option<u64>,
    /// Poses used at a later frame than their own (a delayed stream).
    late: u64,
}

/// The pose to use at frame `k` (time `time_s`) from a port: the newest pose received, if it is
/// of frame `k`, or of an earlier frame and newer than the last one used (a delayed stream: a
/// motion-capture `latency` fault delivers the pose of frame `j` at frame `j + n` with its own
/// frame number and time, `echelon_core::mocap_faults`; the brain uses it once, as a measurement
/// of its own instant, and counts it in `slot.late`); `None` when nothing new came (older
/// frames are skipped). A pose stamped for a later frame or a later time than the clock's (a
/// rogue or broken publisher: the mocap publishes a frame's poses just before the frame) is
/// rejected and counted in `rejected`.
fn pose_for(
    sub: &mut Subscriber<Pose>,
    k: u64,
    time_s: f64,
    slot: &mut PoseSlot,
    rejected: &mut u64,
) -> Option<Measurement> {
    let newest = &mut slot.newest;
    sub.drain(|p| {
        if pose_is_due(&p, k, time_s) {
            *newest = Some(p);
        } else {
            *rejected += 1;
        }
    });
    slot.take(k).map(|p| measurement_of(&p))
}

impl PoseSlot {
    /// The newest pose if it is of frame `k`, or of an earlier frame newer than the last one
    /// used (then counted late); it is used from then on.
    fn take(&mut self, k: u64) -> Option<Pose> {
        let used = self.used;
        let p = self
            .newest
            .filter(|p| p.frame == k || used.is_none_or(|u| p.frame > u))?;
        if p.frame != k {
            self.late += 1;
        }
        self.used = Some(p.frame);
        Some(p)
    }
}

/// Whether a pose may be used at frame `k` (time `time_s`): it is of frame `k` or earlier and
/// stamped no later than the frame's time (1 ns of rounding allowed). A pose from after the
/// current frame is a rogue or misconfigured publisher's and is rejected (and counted in
/// `frames_rejected`).
fn pose_is_due(p: &Pose, k: u64, time_s: f64) -> bool {
    p.frame <= k && p.time_s <= time_s + 1e-9
}

/// Runs a leader until SIGINT/SIGTERM.
pub fn run_leader(args: LeaderArgs) -> Result<(), RunError> {
    let config = args.config()?;
    let stop = StopFlag::install().map_err(|e| RunError::failed("signal handlers", e))?;
    run_with(&config, &stop)
}

/// Runs a follower until SIGINT/SIGTERM.
pub fn run_follower(args: FollowerArgs) -> Result<(), RunError> {
    let config = args.config()?;
    let stop = StopFlag::install().map_err(|e| RunError::failed("signal handlers", e))?;
    run_with(&config, &stop)
}

/// How long after its start a brain without a motion-capture frame says it waits for one.
const FIRST_FRAME_DUE: Duration = Duration::from_secs(2);

/// Runs a brain with a given configuration until `stop` is set. Refused (exit 3) while
/// another brain of the vehicle runs in the swarm.
pub fn run_with(config: &BrainRunConfig, stop: &StopFlag) -> Result<(), RunError> {
    let name = &config.brain.name;
    let mut claim = crate::owners::claim(&config.swarm, Owner::Brain(name.clone()))?;
    let bus = Bus::open(&config.swarm, &format!("{name}-brain"))
        .map_err(|e| RunError::failed("opening the bus", e))?;
    // Before the command publisher exists: its plant accepts commands from this node alone.
    crate::owners::record_node(&mut claim, &bus)?;
    bus.cleanup_dead_nodes();
    let f =
        |what: &'static str| move |e: echelon_bus::SubscriberOpenError| RunError::failed(what, e);
    let g =
        |what: &'static str| move |e: echelon_bus::PublisherOpenError| RunError::failed(what, e);
    let mut tick_sub = bus
        .subscriber_owned_by::<Tick>(CLOCK_SOURCE, TopicKind::Frame, &Owner::Mocap)
        .map_err(f("clock subscriber"))?;
    let mut own_pose = bus
        .subscriber_owned_by::<Pose>(name, TopicKind::Pose, &Owner::Mocap)
        .map_err(f("pose subscriber"))?;
    let mut own_truth = bus
        .subscriber::<Truth>(name, TopicKind::Truth)
        .map_err(f("truth subscriber"))?;
    let mut status_pub = bus
        .publisher::<Status>(name, TopicKind::Status)
        .map_err(g("status publisher"))?;
    let mut reference_pub = bus
        .publisher::<Reference>(name, TopicKind::Reference)
        .map_err(g("reference publisher"))?;
    let (mut leader_pose, mut leader_status) = match &config.brain.role {
        Role::Follower { leader, .. } => (
            Some(
                bus.subscriber_owned_by::<Pose>(leader, TopicKind::Pose, &Owner::Mocap)
                    .map_err(f("leader pose subscriber"))?,
            ),
            Some(PeerTracker::new(
                bus.subscriber::<Status>(leader, TopicKind::Status)
                    .map_err(f("leader status subscriber"))?,
            )),
        ),
        Role::Leader { .. } => (None, None),
    };
    // A hand-over's new leader, watched from the start so that the switch costs no frame.
    let (mut successor_pose, mut successor_status) = match &config.brain.role {
        Role::Follower {
            handover: Some(Handover::Rejoin { successor, .. }),
            ..
        } => (
            Some(
                bus.subscriber_owned_by::<Pose>(successor, TopicKind::Pose, &Owner::Mocap)
                    .map_err(f("successor pose subscriber"))?,
            ),
            Some(PeerTracker::new(
                bus.subscriber::<Status>(successor, TopicKind::Status)
                    .map_err(f("successor status subscriber"))?,
            )),
        ),
        _ => (None, None),
    };
    let mut last_successor = PoseSlot::default();
    let mut peers = Vec::with_capacity(config.wait_for.len());
    for p in &config.wait_for {
        peers.push(PeerTracker::new(
            bus.subscriber::<Status>(p, TopicKind::Status)
                .map_err(f("peer status subscriber"))?,
        ));
    }
    // Last: a lockstep plant starts the clock once this topic has a publisher, so every
    // subscription above exists before the first frame (and sees its leader's first status).
    let mut cmd_pub = bus
        .publisher::<Command>(name, TopicKind::Cmd)
        .map_err(g("command publisher"))?;
    let mut waiter = Waiter::new().map_err(|e| RunError::failed("wait set", e))?;
    waiter
        .attach(&tick_sub)
        .map_err(|e| RunError::failed("wait set", e))?;
    let mut brain = Brain::new(config.brain.clone(), config.mocap_rate_hz)
        .map_err(|e| RunError::Usage(e.to_string()))?;

    let mut last_own = PoseSlot::default();
    let mut last_leader = PoseSlot::default();
    let mut last_frame: Option<u64> = None;
    let mut last_time_s: Option<f64> = None;
    let (mut received, mut missed, mut late, mut from_future) = (0u64, 0u64, 0u64, 0u64);
    let mut last_tick_wall = Instant::now();
    let mut mocap_silent = false;
    let (started, mut said_no_first) = (Instant::now(), false);
    let who = format!("{name}'s brain");
    while !stop.is_set() {
        match waiter
            .wait(Duration::from_millis(200))
            .map_err(|e| RunError::failed("waiting", e))?
        {
            WaitOutcome::Interrupted => continue,
            WaitOutcome::Timeout => {
                // The mocap is the clock: without frames a brain can do nothing but say so. Its
                // plant's failsafe lands the vehicle in real time; lockstep simply pauses.
                if !mocap_silent
                    && let Some(last) = last_frame
                    && last_tick_wall.elapsed() > Duration::from_secs(1)
                {
                    crate::say!(
                        "{name}: no motion-capture frame for 1 s (last frame {last}): waiting for the mocap emulator"
                    );
                    mocap_silent = true;
                    // Off the frame path (there are no frames): remove what dead processes left.
                    bus.cleanup_dead_nodes();
                }
                // No wake-up, but a frame may be there all the same (a notifier that never
                // connected to this listener): look.
            }
            WaitOutcome::Fired(_) => {}
        }
        let mut newest: Option<Tick> = None;
        let mut ticks = 0u64;
        tick_sub.drain(|t| {
            ticks += 1;
            newest = Some(t);
        });
        let Some(tick) = newest else {
            // Woken (or timed out) without a frame: a brain woken every frame never times out.
            if last_frame.is_none() && !said_no_first && started.elapsed() > FIRST_FRAME_DUE {
                crate::say!(
                    "{name}: no motion-capture frame {FIRST_FRAME_DUE:?} after start: waiting for the mocap emulator ({})",
                    clock_seen(&tick_sub)
                );
                said_no_first = true;
            }
            continue;
        };
        if mocap_silent {
            crate::say!("{name}: motion-capture frames are back");
            mocap_silent = false;
        }
        last_tick_wall = Instant::now();
        if last_frame.is_some_and(|f| tick.frame <= f) && tick.frame + 1 >= last_frame.unwrap_or(0)
        {
            continue; // nothing new
        }
        if let Some(f) = last_frame
            && tick.frame > f + 1
        {
            missed += tick.frame - f - 1;
            late += ticks.saturating_sub(1);
        }
        let k = tick.frame;
        let own = pose_for(
            &mut own_pose,
            k,
            tick.time_s,
            &mut last_own,
            &mut from_future,
        );
        if own.is_some() {
            received += 1;
        }
        let leader = leader_pose
            .as_mut()
            .and_then(|s| pose_for(s, k, tick.time_s, &mut last_leader, &mut from_future));
        let leader_peer = leader_status.as_mut().and_then(|t| t.before_frame(k));
        let successor = successor_pose
            .as_mut()
            .and_then(|s| pose_for(s, k, tick.time_s, &mut last_successor, &mut from_future));
        let successor_peer = successor_status.as_mut().and_then(|t| t.before_frame(k));
        let swarm_ready = peers
            .iter_mut()
            .all(|p| p.before_frame(k).is_some_and(|s| counts_as_ready(s.state)));
        let gyro = own_truth.latest().map(|t| t.angular_velocity());
        let dt = match last_time_s {
            Some(t0) if tick.time_s > t0 => tick.time_s - t0,
            _ => tick.dt_s,
        };
        let input = BrainInput {
            frame: k,
            time_s: tick.time_s,
            dt_s: dt,
            own: own.as_ref(),
            gyro_radps: gyro,
            leader: leader.as_ref(),
            leader_status: leader_peer.as_ref(),
            successor: successor.as_ref(),
            successor_status: successor_peer.as_ref(),
            swarm_ready,
        };
        let out = brain.step(&input);
        let mut status = status_of(&out.status, k, tick.time_s);
        status.frames_received = received;
        status.frames_rejected = own_pose.counters().rejected()
            + leader_pose.as_ref().map_or(0, |s| s.counters().rejected())
            + from_future;
        status.frames_late = late + last_own.late;
        status.frames_missed = missed;
        status_pub
            .publish(&status)
            .map_err(|e| RunError::failed("publishing status", e))?;
        reference_pub
            .publish(&reference_of(&out, k, tick.time_s))
            .map_err(|e| RunError::failed("publishing reference", e))?;
        cmd_pub
            .publish(&command_of(&out.command, k, tick.time_s))
            .map_err(|e| RunError::failed("publishing command", e))?;
        last_frame = Some(k);
        last_time_s = Some(tick.time_s);
        say_foreign(
            &who,
            &mut tick_sub,
            &mut own_pose,
            &mut leader_pose,
            &mut successor_pose,
        );
    }
    if last_frame.is_none() {
        crate::say!(
            "{name}: stopped without a motion-capture frame ({})",
            clock_seen(&tick_sub)
        );
    }
    crate::owners::say_foreign_total(&who, "clock frames", &tick_sub);
    for p in [
        Some(&own_pose),
        leader_pose.as_ref(),
        successor_pose.as_ref(),
    ]
    .into_iter()
    .flatten()
    {
        crate::owners::say_foreign_total(&who, "poses", p);
    }
    Ok(())
}

/// What a brain without frames saw of the clock, for its messages: "1 publisher(s) on
/// \"lab/clock/frame\", 0 frame(s) taken, 0 refused".
fn clock_seen(tick: &Subscriber<Tick>) -> String {
    let c = tick.counters();
    format!(
        "{} publisher(s) on {:?}, {} frame(s) taken, {} refused; {}",
        tick.publishers(),
        tick.service_name(),
        c.received,
        c.rejected(),
        tick.wiring()
    )
}

/// Says once per foreign publisher of the clock or a pose that it is ignored (a field check
/// per subscriber when there is none).
fn say_foreign(
    who: &str,
    tick: &mut Subscriber<Tick>,
    own: &mut Subscriber<Pose>,
    leader: &mut Option<Subscriber<Pose>>,
    successor: &mut Option<Subscriber<Pose>>,
) {
    let foreign = tick.counters().rejected_foreign
        + own.counters().rejected_foreign
        + leader.as_ref().map_or(0, |s| s.counters().rejected_foreign)
        + successor
            .as_ref()
            .map_or(0, |s| s.counters().rejected_foreign);
    if foreign == 0 {
        return;
    }
    crate::owners::say_foreign(who, "clock frames", tick);
    for p in [Some(own), leader.as_mut(), successor.as_mut()]
        .into_iter()
        .flatten()
    {
        crate::owners::say_foreign(who, "poses", p);
    }
}

#[cfg(test)]
mod tests {
    use super::{FollowerArgs, LeaderArgs, Pose, PoseSlot, pose_is_due};
    use crate::exit::RunError;
    use clap::Parser;
    use echelon_core::scenario::ScenarioErrorKind as K;

    fn follower(args: &[&str]) -> Result<super::BrainRunConfig, RunError> {
        let mut v = vec!["follower-proc"];
        v.extend_from_slice(args);
        FollowerArgs::try_parse_from(v)
            .expect("flags parse")
            .config()
    }

    /// The kind and the flag of a refused configuration.
    fn refused(r: Result<super::BrainRunConfig, RunError>) -> (K, Option<String>) {
        match r {
            Err(RunError::Scenario(e)) => (e.kind, e.flag),
            other => panic!("not a scenario error: {other:?}"),
        }
    }

    #[test]
    fn an_invalid_flag_override_is_refused_with_its_kind_and_its_flag() {
        let flags = ["--vehicle", "f", "--leader", "l"];
        let with = |extra: &[&'static str]| {
            let mut v = flags.to_vec();
            v.extend_from_slice(extra);
            follower(&v)
        };
        assert_eq!(
            refused(with(&["--offset", "0,0.3,0"])),
            (K::SingularOffset, Some("--offset".into()))
        );
        assert_eq!(
            refused(with(&["--offset", "0.3,0.3,0", "--mocap-rate-hz", "0"])),
            (K::OutOfRange, Some("--mocap-rate-hz".into()))
        );
        assert_eq!(
            refused(with(&["--offset", "0.3,0.3,0", "--trigger-e-max-m=-1"])),
            (K::NonPositive, Some("--trigger-e-max-m".into()))
        );
        // Over a scenario file: the flag is blamed, not the file.
        assert_eq!(
            refused(follower(&[
                "--scenario",
                "section-4",
                "--vehicle",
                "f2",
                "--offset",
                "0,-0.35,-0.3"
            ])),
            (K::SingularOffset, Some("--offset".into()))
        );
        assert_eq!(
            refused(follower(&[
                "--scenario",
                "section-4",
                "--vehicle",
                "f2",
                "--offset",
                "50,-0.35,-0.3"
            ])),
            (K::CurvatureBound, Some("--offset".into()))
        );
        let e = with(&["--offset", "0,0.3,0"]).unwrap_err().to_string();
        assert_eq!(
            e,
            "--offset: d_x = 0: Gamma of eq (15) is singular; choose a non-zero d_x"
        );
        // A bad leader name is the flag's.
        assert_eq!(
            refused(follower(&[
                "--vehicle",
                "f",
                "--leader",
                "a b",
                "--offset",
                "0.3,0.3,0"
            ])),
            (K::BadName, Some("--leader".into()))
        );
    }

    #[test]
    fn a_one_vehicle_scenario_from_flags_equals_the_scenario_file_path() {
        let from_flags = follower(&[
            "--vehicle",
            "f",
            "--leader",
            "lead",
            "--offset",
            "0.3,-0.3,-0.2",
            "--estimator",
            "moving-average",
        ])
        .expect("valid");
        let dir = std::env::temp_dir().join(format!("echelon-flags-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let file = dir.join("f.toml");
        std::fs::write(
            &file,
            r#"
name = "f"
[[vehicles]]
name = "f"
leader = "lead"
offset_m = [0.3, -0.3, -0.2]
initial_position_m = [0.0, 0.0, 0.0]
estimator = { kind = "moving_average" }
[[external]]
name = "lead"
"#,
        )
        .expect("write");
        let file = file.display().to_string();
        let from_file = follower(&["--scenario", &file, "--vehicle", "f"]).expect("valid");
        std::fs::remove_dir_all(&dir).expect("clean up");
        assert_eq!(from_flags.brain, from_file.brain);
        assert_eq!(from_flags.mocap_rate_hz, from_file.mocap_rate_hz);
        assert_eq!(from_flags.wait_for, from_file.wait_for);
    }

    #[test]
    fn a_leader_from_flags_flies_the_default_path_and_waits_for_no_one() {
        let c = LeaderArgs::try_parse_from(["leader-proc", "--vehicle", "l"])
            .expect("flags parse")
            .config()
            .expect("valid");
        assert!(c.wait_for.is_empty());
        assert!(matches!(
            c.brain.role,
            echelon_core::brain::Role::Leader { .. }
        ));
        let c = LeaderArgs::try_parse_from([
            "leader-proc",
            "--scenario",
            "section-4",
            "--vehicle",
            "leader",
        ])
        .expect("flags parse")
        .config()
        .expect("valid");
        assert_eq!(c.wait_for, vec!["f1".to_string(), "f2".to_string()]);
    }

    /// A delayed stream (poses of frames 10, 11, ... arriving at frames 13, 14, ...) is used, each
    /// pose once and counted late; nothing new is `None`; an on-time pose after a restart of
    /// the numbering is used.
    #[test]
    fn a_delayed_pose_is_used_once_and_counted_late() {
        let pose = |frame| Pose {
            frame,
            tracked: 1,
            ..Pose::default()
        };
        let mut slot = PoseSlot {
            newest: Some(pose(9)),
            ..PoseSlot::default()
        };
        assert_eq!(slot.take(9).map(|p| p.frame), Some(9));
        // Frames 10..12: nothing new (the delay line fills).
        for k in 10..13 {
            assert_eq!(slot.take(k), None, "frame {k}");
        }
        for k in 13..20 {
            slot.newest = Some(pose(k - 3));
            assert_eq!(slot.take(k).map(|p| p.frame), Some(k - 3), "frame {k}");
            assert_eq!(slot.take(k), None, "used once");
        }
        assert_eq!(slot.late, 7);
        // On time again (the backlog's newest is this frame's).
        slot.newest = Some(pose(20));
        assert_eq!(slot.take(20).map(|p| p.frame), Some(20));
        assert_eq!(slot.late, 7);
        // The numbering restarted (a real-time mocap emulator restarted): frame 3 is on time.
        slot.newest = Some(pose(3));
        assert_eq!(slot.take(3).map(|p| p.frame), Some(3));
        assert_eq!(slot.late, 7);
    }

    /// A pose is used at frame k only if it is of frame k or earlier and not stamped after the
    /// frame's time: (pose frame, pose time, accepted?) at frame 100, t = 2.0 s.
    #[test]
    fn a_pose_stamped_after_the_current_frame_is_rejected() {
        let rows = [
            (100, 2.0, true),
            (99, 1.98, true),
            (100, 2.0 + 0.5e-9, true),
            (101, 2.02, false),
            (105, 2.10, false),
            (100, 2.02, false),
            (u64::MAX, 2.0, false),
        ];
        for (frame, time_s, due) in rows {
            let p = Pose {
                frame,
                time_s,
                tracked: 1,
                ..Pose::default()
            };
            assert_eq!(
                pose_is_due(&p, 100, 2.0),
                due,
                "pose of frame {frame} at {time_s} s"
            );
        }
    }
}
