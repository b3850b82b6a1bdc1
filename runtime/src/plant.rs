//! `plant-proc`: one airframe. It integrates the quadrotor model (36)-(42) behind its firmware
//! (rate loop, failsafe) and publishes its truth on `<swarm>/<vehicle>/truth`; it takes commands
//! from `<swarm>/<vehicle>/cmd`.
//!
//! In lockstep it answers the clock: for each frame `k` of the mocap it waits for its brain's
//! command of frame `k` (at most `--barrier-timeout-ms` of wall time; a brain that misses it is
//! taken as absent until it sends again), integrates `[t_k, t_k+1]` and publishes its truth for
//! `k + 1`. A plant that starts while the swarm flies joins at the next frame. In real time it
//! integrates on the wall clock with the latest command held, waking on each command, and
//! publishes its truth for the next motion-capture frame's instant (see the doc of its real-time loop, `real_time`).
//!
//! It takes commands from its brain's node alone (the `brain.<vehicle>` claim); of those it
//! refuses the non-finite ones and those whose frame goes backwards, and says at its end how many
//! it refused and why (`echelon_bus::RxCounters`).

use crate::args::{FlagScenario, SwarmArgs, flag_vehicle, one_vehicle, parse_vec3};
use crate::exit::RunError;
use crate::signals::StopFlag;
use echelon_bus::{
    Bus, CLOCK_SOURCE, Claim, FAULT_SOURCE, Publisher, Role, Subscriber, TopicKind, WaitOutcome,
    Waiter,
};
use echelon_core::faults::{FaultTarget, Phase};
use echelon_core::paths::PathConfig;
use echelon_core::plant::{Plant, PlantConfig};
use echelon_core::scenario::{ClockMode, VehicleConfig};
use echelon_messages::wire::{firmware_command_of, truth_of};
use echelon_messages::{Command, FaultEvent, Tick, Truth, monotonic_ns};
use std::time::{Duration, Instant};

/// `plant-proc`: the airframe of one vehicle.
#[derive(Debug, Clone, clap::Parser)]
#[command(
    name = "plant-proc",
    version,
    about = "One quadrotor airframe of an Echelon swarm: rigid-body model, firmware and failsafe"
)]
pub struct PlantArgs {
    /// The swarm it flies in, and its scenario.
    #[command(flatten)]
    pub swarm: SwarmArgs,
    /// Vehicle name (its topics are <swarm>/<vehicle>/truth and /cmd).
    #[arg(long)]
    pub vehicle: String,
    /// Initial position x,y,z in NED, m; z = 0 is on the floor (heights are negative).
    /// Default: the scenario's, else 0,0,0.
    #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true)]
    pub position: Option<[f64; 3]>,
    /// Initial heading, rad from north towards east. Default: the scenario's, else 0.
    #[arg(long, allow_hyphen_values = true)]
    pub yaw_rad: Option<f64>,
    /// Mass, kg. Default: the scenario's, else 0.1 (Section 3.3).
    #[arg(long)]
    pub mass_kg: Option<f64>,
    /// Integration rate, Hz; a whole multiple of the mocap rate. Default: the scenario's, else 1000.
    #[arg(long)]
    pub plant_rate_hz: Option<f64>,
    /// Motion-capture rate, Hz (the lockstep frame length). Default: the scenario's, else 50.
    #[arg(long)]
    pub mocap_rate_hz: Option<f64>,
    /// Time without a command after which the failsafe levels, descends and lands, s.
    /// Default: the scenario's, else 0.5.
    #[arg(long)]
    pub command_timeout_s: Option<f64>,
    /// Lockstep: wall time to wait for the brain's command of a frame before taking the brain as
    /// absent, ms.
    #[arg(long, default_value_t = 1000)]
    pub barrier_timeout_ms: u64,
}

/// Everything the plant needs, resolved from the scenario and the flags.
#[derive(Debug, Clone)]
pub struct PlantRunConfig {
    /// The swarm's name.
    pub swarm: String,
    /// The vehicle's name.
    pub vehicle: String,
    /// Real time or lockstep.
    pub clock: ClockMode,
    /// The airframe, from the validated scenario.
    pub plant: PlantConfig,
    /// Lockstep: wall time to wait for the brain's command of a frame.
    pub barrier_timeout: Duration,
}

impl PlantArgs {
    /// Resolves the configuration: the scenario (or, without one, a one-vehicle scenario whose
    /// vehicle flies the default path, which a plant never reads) with the flags, validated.
    pub fn config(&self) -> Result<PlantRunConfig, RunError> {
        self.swarm.validate()?;
        let mut fs = FlagScenario::new(&self.swarm, || {
            Ok(one_vehicle(VehicleConfig {
                path: Some(PathConfig::default()),
                ..flag_vehicle(&self.vehicle)
            }))
        })?;
        if !fs.from_file() {
            fs.blame("--vehicle", &["name".into(), "vehicles[0].name".into()]);
        }
        let i = fs.vehicle_index(&self.vehicle)?;
        let at = |f: &str| format!("vehicles[{i}].{f}");
        if let Some(p) = self.position {
            fs.set("--position", &[at("initial_position_m")], |s| {
                s.vehicles[i].initial_position_m = p
            });
        }
        if let Some(y) = self.yaw_rad {
            fs.set("--yaw-rad", &[at("initial_attitude_rpy_rad[2]")], |s| {
                s.vehicles[i].initial_attitude_rpy_rad[2] = y
            });
        }
        if let Some(m) = self.mass_kg {
            fs.set("--mass-kg", &[at("params")], |s| {
                let mut params = s.settings_of(&s.vehicles[i]).params;
                params.mass_kg = m;
                params.max_thrust_n = 4.0 * m * params.gravity_mps2;
                s.vehicles[i].params = Some(params);
            });
        }
        if let Some(t) = self.command_timeout_s {
            fs.set(
                "--command-timeout-s",
                &["defaults.failsafe.command_timeout_s".into()],
                |s| s.defaults.failsafe.command_timeout_s = t,
            );
        }
        if let Some(r) = self.plant_rate_hz {
            fs.set("--plant-rate-hz", &["plant_rate_hz".into()], |s| {
                s.plant_rate_hz = r
            });
        }
        if let Some(r) = self.mocap_rate_hz {
            let mut fields = vec!["mocap.rate_hz".to_string()];
            if self.plant_rate_hz.is_none() {
                fields.push("plant_rate_hz".into());
            }
            fs.set("--mocap-rate-hz", &fields, |s| s.mocap.rate_hz = r);
        }
        let valid = fs.validated()?;
        let plant = valid.plant_config(&self.vehicle).ok_or_else(|| {
            RunError::Usage(format!("--vehicle {:?}: no such vehicle", self.vehicle))
        })?;
        Ok(PlantRunConfig {
            swarm: self.swarm.swarm.clone(),
            vehicle: self.vehicle.clone(),
            clock: self.swarm.clock_mode(Some(&valid)),
            plant,
            barrier_timeout: Duration::from_millis(self.barrier_timeout_ms),
        })
    }
}

struct Ports {
    /// Who it is in the log ("plant f1").
    who: String,
    /// The node the ports belong to, kept for as long as they live.
    _bus: Bus,
    truth: Publisher<Truth>,
    cmd: Subscriber<Command>,
    tick: Subscriber<Tick>,
    /// Lockstep: the swarm's fault events, for a fault that stops or freezes its brain (the
    /// plant then stops waiting for its commands at once, not after the barrier timeout).
    faults: Option<Subscriber<FaultEvent>>,
}

fn open(config: &PlantRunConfig, claim: &mut Claim) -> Result<Ports, RunError> {
    let bus = Bus::open(&config.swarm, &format!("{}-plant", config.vehicle))
        .map_err(|e| RunError::failed("opening the bus", e))?;
    crate::owners::record_node(claim, &bus)?;
    bus.cleanup_dead_nodes();
    let truth = bus
        .publisher::<Truth>(&config.vehicle, TopicKind::Truth)
        .map_err(|e| RunError::failed("truth publisher", e))?;
    // Commands only from the vehicle's brain, the clock only from the mocap emulator: anyone
    // else publishing there is ignored and counted (echelon_bus::Bus::subscriber_owned_by).
    let cmd = bus
        .subscriber_owned_by::<Command>(
            &config.vehicle,
            TopicKind::Cmd,
            &Role::Brain(config.vehicle.clone()),
        )
        .map_err(|e| RunError::failed("command subscriber", e))?;
    let tick = bus
        .subscriber_owned_by::<Tick>(CLOCK_SOURCE, TopicKind::Frame, &Role::Mocap)
        .map_err(|e| RunError::failed("clock subscriber", e))?;
    let faults = match config.clock {
        ClockMode::Lockstep => Some(
            bus.subscriber::<FaultEvent>(FAULT_SOURCE, TopicKind::Fault)
                .map_err(|e| RunError::failed("fault subscriber", e))?,
        ),
        ClockMode::RealTime => None,
    };
    Ok(Ports {
        who: format!("plant {}", config.vehicle),
        _bus: bus,
        truth,
        cmd,
        tick,
        faults,
    })
}

/// Runs the plant until SIGINT/SIGTERM.
pub fn run(args: PlantArgs) -> Result<(), RunError> {
    let config = args.config()?;
    let stop = StopFlag::install().map_err(|e| RunError::failed("signal handlers", e))?;
    run_with(&config, &stop)
}

/// Runs the plant with a given configuration until `stop` is set. Refused (exit 3) while
/// another plant of the vehicle runs in the swarm.
pub fn run_with(config: &PlantRunConfig, stop: &StopFlag) -> Result<(), RunError> {
    let mut claim = crate::owners::claim(&config.swarm, Role::Plant(config.vehicle.clone()))?;
    let mut ports = open(config, &mut claim)?;
    let mut plant = config
        .plant
        .build()
        .map_err(|e| RunError::Usage(e.to_string()))?;
    let result = match config.clock {
        ClockMode::Lockstep => lockstep(config, &mut ports, &mut plant, stop),
        ClockMode::RealTime => real_time(config, &mut ports, &mut plant, stop),
    };
    crate::owners::say_foreign_total(&ports.who, "commands", &ports.cmd);
    crate::owners::say_refused_total(&ports.who, "commands", &ports.cmd);
    crate::owners::say_foreign_total(&ports.who, "clock frames", &ports.tick);
    result
}

/// Says once per foreign publisher of commands or of the clock that it is ignored (two field
/// checks when there is none).
fn say_foreign(ports: &mut Ports) {
    if ports.cmd.counters().rejected_foreign > 0 {
        crate::owners::say_foreign(&ports.who, "commands", &mut ports.cmd);
    }
    if ports.tick.counters().rejected_foreign > 0 {
        crate::owners::say_foreign(&ports.who, "clock frames", &mut ports.tick);
    }
}

/// Applies every command waiting on the port; returns the newest frame seen.
/// The newest of the brain's commands waiting, up to `up_to_frame`'s (not applied: the caller
/// applies the newest it took once it stops waiting, so that the firmware sees one command per
/// frame, whichever way the commands were split between drains).
fn take_commands(ports: &mut Ports, up_to_frame: Option<u64>) -> Option<Command> {
    let mut newest = None;
    ports.cmd.drain(|c| {
        if up_to_frame.is_none_or(|f| c.frame <= f) {
            newest = Some(c);
        }
    });
    say_foreign(ports);
    newest
}

fn lockstep(
    config: &PlantRunConfig,
    ports: &mut Ports,
    plant: &mut Plant,
    stop: &StopFlag,
) -> Result<(), RunError> {
    let dt = 1.0 / config.plant.mocap_rate_hz;
    let substeps = config.plant.substeps();
    // With its brain present the plant waits on commands alone: the command for frame k comes
    // after the mocap's frame k, so waking on the frame as well would cost a second wake-up per
    // frame (and the mocap a notification). Without a brain it answers the frames.
    let wait_set = |tick: bool| -> Result<Waiter, RunError> {
        let mut w = Waiter::new().map_err(|e| RunError::failed("wait set", e))?;
        if tick {
            w.attach(&ports.tick)
                .map_err(|e| RunError::failed("wait set", e))?;
        }
        w.attach(&ports.cmd)
            .map_err(|e| RunError::failed("wait set", e))?;
        Ok(w)
    };
    let mut frames_or_commands = wait_set(true)?;
    let mut commands = wait_set(false)?;
    // Join: after the newest frame already published, or at frame 0.
    let mut frame = 0;
    let joined = ports.tick.latest();
    if let Some(t) = joined {
        frame = t.frame + 1;
        plant.time_s = t.time_s + t.dt_s;
    }
    // A swarm that has not started yet starts when every plant has published its first truth:
    // before that, give the brain up to BRAIN_START_TIMEOUT to open its command topic (its
    // last port), so that every brain is subscribed to everything before frame 0 and the run
    // does not depend on which process the scheduler ran first.
    if joined.is_none() {
        let brain_deadline = Instant::now() + BRAIN_START_TIMEOUT.max(config.barrier_timeout);
        while ports.cmd.publishers() == 0 && Instant::now() < brain_deadline && !stop.is_set() {
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    let mut last_cmd_frame: Option<u64> = None;
    let publish = |ports: &mut Ports, plant: &Plant, frame: u64, cmd: Option<u64>| {
        let t = truth_of(plant, frame, plant.time_s, cmd.unwrap_or(0));
        ports
            .truth
            .publish(&t)
            .map_err(|e| RunError::failed("publishing truth", e))
    };
    publish(ports, plant, frame, last_cmd_frame)?;
    let mut brain_present = true;
    // The publisher of the brain that was last taken as absent: a publisher of the brain's
    // process other than it is a restarted brain.
    let mut absent_publisher: Option<u128> = None;
    let mut newest_tick: Option<Tick> = None;
    while !stop.is_set() {
        // 1. The mocap's frame `frame` (its poses are out).
        ports.tick.drain(|t| newest_tick = Some(t));
        let tick = match newest_tick {
            Some(t) if t.frame >= frame || t.frame + 1 < frame => t,
            _ => {
                let waiter = if brain_present {
                    &mut commands
                } else {
                    &mut frames_or_commands
                };
                if let WaitOutcome::Timeout = waiter
                    .wait(Duration::from_millis(100))
                    .map_err(|e| RunError::failed("waiting", e))?
                {
                    // A subscriber that connected since (the mocap starting after us) receives
                    // the history sample only once the publisher updates its connections.
                    ports
                        .truth
                        .update_connections()
                        .map_err(|e| RunError::failed("truth publisher", e))?;
                }
                continue;
            }
        };
        if tick.frame != frame {
            // We fell behind (dropped from the barrier) or the mocap restarted: resynchronise.
            frame = tick.frame;
            plant.time_s = tick.time_s;
        }
        // 2. The brain's command for this frame. A brain whose command topic has no publisher
        // left (killed, and its port cleaned up) is absent at once, without a wait; an absent
        // brain is present again when a command of its arrives or when a new publisher of its
        // process appears (restarted): so a lockstep launcher that removes a killed brain's
        // ports and starts it again before a frame decides exactly which frames wait for it.
        if brain_present && ports.cmd.publishers() == 0 {
            brain_present = false;
            absent_publisher = None;
        }
        // Read every frame, so that no old event is left to act later.
        if brain_stopped_by_fault(ports, &config.vehicle) && brain_present {
            brain_present = false;
            absent_publisher = ports.cmd.owner_publisher();
        }
        if !brain_present
            && let Some(p) = ports.cmd.owner_publisher()
            && Some(p) != absent_publisher
        {
            brain_present = true;
        }
        let deadline = Instant::now() + config.barrier_timeout;
        let mut taken: Option<Command> = None;
        loop {
            if let Some(c) = take_commands(ports, Some(frame)) {
                last_cmd_frame = Some(c.frame);
                brain_present = true;
                taken = Some(c);
            }
            if !brain_present || last_cmd_frame == Some(frame) || stop.is_set() {
                break;
            }
            let now = Instant::now();
            if now >= deadline {
                brain_present = false;
                absent_publisher = ports.cmd.owner_publisher();
                break;
            }
            commands
                .wait(deadline - now)
                .map_err(|e| RunError::failed("waiting", e))?;
            // A newer frame on the clock means the mocap gave up on us: stop waiting.
            ports.tick.drain(|t| newest_tick = Some(t));
            if newest_tick.is_some_and(|t| t.frame > frame) {
                break;
            }
        }
        if let Some(fc) = taken.as_ref().and_then(firmware_command_of) {
            plant.command(fc);
        }
        // 3. Integrate [t_k, t_k+1] and publish the truth of frame k + 1.
        plant.advance(dt, substeps);
        frame += 1;
        publish(ports, plant, frame, last_cmd_frame)?;
    }
    Ok(())
}

/// Whether a fault event since the last call says that this vehicle's brain was stopped or
/// frozen (its process is there, or its port not yet removed, but it will not answer).
fn brain_stopped_by_fault(ports: &mut Ports, vehicle: &str) -> bool {
    let Some(faults) = ports.faults.as_mut() else {
        return false;
    };
    // The newest event about the brain wins (applied, then ended or restarted: back).
    let mut stopped = false;
    faults.drain(|e| {
        if let Some(o) = e.occurrence()
            && o.action.on_process()
            && o.target == FaultTarget::Brain(vehicle.to_string())
        {
            match o.phase {
                Phase::Applied => stopped = true,
                Phase::Ended | Phase::Restarted => stopped = false,
                Phase::Requested => {}
            }
        }
    });
    stopped
}

/// Lockstep, before the first frame: the longest wait for the brain's command topic.
const BRAIN_START_TIMEOUT: Duration = Duration::from_secs(10);

/// Without commands (no brain), how long before a motion-capture frame is due the plant wakes
/// to publish its truth for it.
const TRUTH_LEAD: Duration = Duration::from_millis(2);
/// A change of the clock's schedule larger than this is a jump (the mocap restarted, or caught
/// up after a suspension), not jitter.
pub const SCHEDULE_JUMP_NS: i128 = 5_000_000;

/// Real time: the plant integrates on the wall clock with the latest command held, exactly up to
/// each event, and sleeps in between instead of ticking at the plant rate.
///
/// On each command it integrates up to the command's publication instant, applies it, and
/// publishes its truth **for
/// the next motion-capture frame's instant**, predicted by integrating a copy of itself up to
/// that instant under the command it now holds. The prediction is the truth: nothing can change
/// the airframe's motion before then except another command, and another command publishes a new
/// prediction. So the mocap, which samples the newest truth when its frame is due, sees the
/// state at the frame's instant, and a plant wakes once per frame (its brain commands once per
/// frame, just after the frame). Without commands it wakes [`TRUTH_LEAD`] before each frame.
/// The truth's `frame` is the number of the frame whose instant it describes, as in lockstep.
///
/// The frame schedule comes from the clock: frame `k` is due at `time_s(k)` on the mocap's
/// timeline, which the ticks place on the wall clock (the earliest offset seen, so that
/// publishing jitter does not delay it). Before any tick the plant keeps its own timeline.
/// Measured: 1.7 % of a vCPU per plant when it ticked at 1 kHz, most of it context switches
/// (`BENCHMARKS.md`); the physics is the same, integrated in steps of at most 1 / plant rate.
fn real_time(
    config: &PlantRunConfig,
    ports: &mut Ports,
    plant: &mut Plant,
    stop: &StopFlag,
) -> Result<(), RunError> {
    let mut waiter = Waiter::new().map_err(|e| RunError::failed("wait set", e))?;
    waiter
        .attach(&ports.cmd)
        .map_err(|e| RunError::failed("wait set", e))?;
    let rate = config.plant.mocap_rate_hz;
    let period_s = 1.0 / rate;
    // Sim time = wall time minus `offset_ns`; before any tick, time since start.
    let mut offset_ns: i128 = monotonic_ns() as i128;
    let mut have_tick = false;
    let sim_now = |offset_ns: i128| (monotonic_ns() as i128 - offset_ns) as f64 * 1e-9;
    let next_frame_after = |t_s: f64| ((t_s * rate + 1e-6).floor() + 1.0) / rate;
    plant.time_s = sim_now(offset_ns);
    // The frame instant whose truth was published last, and the clock's (frame, time) anchor.
    let mut predicted_for = plant.time_s;
    let mut anchor: (u64, f64) = (0, 0.0);
    let mut last_cmd_frame = 0;
    let mut prediction = plant.clone();
    while !stop.is_set() {
        let wake_s = predicted_for + period_s - TRUTH_LEAD.as_secs_f64();
        let timeout_ns = (offset_ns + (wake_s * 1e9) as i128 - monotonic_ns() as i128).max(0);
        let outcome = waiter
            .wait(Duration::from_nanos(timeout_ns as u64))
            .map_err(|e| RunError::failed("waiting", e))?;
        if let WaitOutcome::Interrupted = outcome {
            continue;
        }
        // The clock's schedule.
        if let Some(t) = ports.tick.latest() {
            anchor = (t.frame, t.time_s);
            let candidate = t.stamp_wall_ns as i128 - (t.time_s * 1e9) as i128;
            if !have_tick || candidate < offset_ns || candidate - offset_ns > SCHEDULE_JUMP_NS {
                offset_ns = candidate;
            }
            have_tick = true;
        }
        let now_s = sim_now(offset_ns);
        let jumped = !(now_s - plant.time_s).is_finite() || (now_s - plant.time_s).abs() > 1.0;
        if jumped {
            // A jump of the clock (mocap restarted): take its time.
            plant.time_s = now_s;
        }
        // Each command takes effect at the instant it was published, not when this process got
        // to run: the physics does not depend on how the scheduler treated the plant.
        let mut commanded = None;
        ports.cmd.drain(|c| {
            let at_s = (c.stamp_wall_ns as i128 - offset_ns) as f64 * 1e-9;
            advance_to(plant, at_s.min(now_s), config.plant.plant_rate_hz);
            if let Some(fc) = firmware_command_of(&c) {
                plant.command(fc);
            }
            commanded = Some(c.frame);
        });
        advance_to(plant, now_s, config.plant.plant_rate_hz);
        say_foreign(ports);
        if let Some(f) = commanded {
            last_cmd_frame = f;
        }
        let next_s = next_frame_after(now_s);
        if commanded.is_some() || jumped || next_s > predicted_for + 0.5 * period_s {
            prediction.clone_from(plant);
            advance_to(&mut prediction, next_s, config.plant.plant_rate_hz);
            let frames_ahead = ((next_s - anchor.1) * rate).round().max(0.0) as u64;
            let t = truth_of(
                &prediction,
                anchor.0 + frames_ahead,
                prediction.time_s,
                last_cmd_frame,
            );
            ports
                .truth
                .publish(&t)
                .map_err(|e| RunError::failed("publishing truth", e))?;
            predicted_for = next_s;
        }
    }
    Ok(())
}

/// Integrates from the plant's time to `t_s` in steps of at most `1 / plant_rate_hz`; nothing
/// when `t_s` is not ahead.
fn advance_to(plant: &mut Plant, t_s: f64, plant_rate_hz: f64) {
    let elapsed = t_s - plant.time_s;
    if elapsed > 0.0 {
        let n = (elapsed * plant_rate_hz).ceil().max(1.0) as u32;
        plant.advance(elapsed, n);
    }
}
