//! `plant-proc`: one airframe, or several. It integrates the quadrotor model (36)-(42) behind its
//! firmware (rate loop, failsafe) and publishes its truth on `<swarm>/<vehicle>/truth`; it takes
//! commands from `<swarm>/<vehicle>/cmd`.
//!
//! In lockstep it answers the clock: for each frame `k` of the mocap it waits for its brain's
//! command of frame `k` (at most `--barrier-timeout-ms` of wall time; a brain that misses it is
//! taken as absent until it sends again), integrates `[t_k, t_k+1]` and publishes its truth for
//! `k + 1`. A plant that starts while the swarm flies joins at the next frame. In real time it
//! integrates on the wall clock with the latest command held, waking on each command, and
//! publishes its truth for the next motion-capture frame's instant (see the doc of its real-time loop, `real_time`).
//!
//! With `--vehicles a,b,c` one process hosts the airframes of several vehicles: each keeps its
//! own claim (`plant.<vehicle>`), topics, firmware and brain, exactly as a process of its own
//! would, but one wake-up serves every command that came in while the process slept, and in
//! lockstep a frame costs the process one wait for all its brains instead of one per airframe.
//! A kill of the process takes every airframe it hosts out of the swarm; one airframe per process
//! is the default for that reason.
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

/// `plant-proc`: the airframe of one vehicle (or of several, `--vehicles`).
#[derive(Debug, Clone, clap::Parser)]
#[command(
    name = "plant-proc",
    version,
    about = "Quadrotor airframes of an Echelon swarm: rigid-body model, firmware and failsafe"
)]
pub struct PlantArgs {
    /// The swarm it flies in, and its scenario.
    #[command(flatten)]
    pub swarm: SwarmArgs,
    /// Vehicle name (its topics are <swarm>/<vehicle>/truth and /cmd).
    #[arg(long, required_unless_present = "vehicles")]
    pub vehicle: Option<String>,
    /// Several vehicles of the scenario (`a,b,c`), whose airframes this one process hosts, each
    /// with its own claim, topics and firmware: fewer wake-ups per frame, but a kill of the
    /// process takes all of them out. Needs --scenario (each airframe's settings come from it).
    #[arg(long, value_delimiter = ',', conflicts_with_all = ["vehicle", "position", "yaw_rad", "mass_kg"], requires = "scenario")]
    pub vehicles: Vec<String>,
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
    /// The airframes it hosts, in the order given: each vehicle's name and airframe, from the
    /// validated scenario (one but with `--vehicles`).
    pub airframes: Vec<(String, PlantConfig)>,
    /// Real time or lockstep.
    pub clock: ClockMode,
    /// Lockstep: wall time to wait for the brain's command of a frame.
    pub barrier_timeout: Duration,
}

impl PlantArgs {
    /// The vehicles whose airframes it hosts, in the order given: `--vehicle`'s, or
    /// `--vehicles`' (refused when empty, with an empty name or with a name twice).
    pub fn vehicle_names(&self) -> Result<Vec<String>, RunError> {
        if let Some(v) = &self.vehicle {
            return Ok(vec![v.clone()]);
        }
        if self.vehicles.is_empty() {
            return Err(RunError::Usage("--vehicles: no vehicle named".into()));
        }
        for (i, v) in self.vehicles.iter().enumerate() {
            if v.trim().is_empty() {
                return Err(RunError::Usage(format!(
                    "--vehicles {:?}: name {} is empty",
                    self.vehicles.join(","),
                    i + 1
                )));
            }
            if self.vehicles[..i].contains(v) {
                return Err(RunError::Usage(format!(
                    "--vehicles {:?}: {v:?} is named twice (one process hosts an airframe once)",
                    self.vehicles.join(",")
                )));
            }
        }
        Ok(self.vehicles.clone())
    }

    /// Resolves the configuration: the scenario (or, without one, a one-vehicle scenario whose
    /// vehicle flies the default path, which a plant never reads) with the flags, validated.
    pub fn config(&self) -> Result<PlantRunConfig, RunError> {
        self.swarm.validate()?;
        let names = self.vehicle_names()?;
        let first = names[0].clone();
        let mut fs = FlagScenario::new(&self.swarm, || {
            Ok(one_vehicle(VehicleConfig {
                path: Some(PathConfig::default()),
                ..flag_vehicle(&first)
            }))
        })?;
        if !fs.from_file() {
            fs.blame("--vehicle", &["name".into(), "vehicles[0].name".into()]);
        }
        let mut indices = Vec::with_capacity(names.len());
        for name in &names {
            indices.push(fs.vehicle_index(name).map_err(|e| match &self.vehicle {
                Some(_) => e,
                None => RunError::Usage(format!("--vehicles: {e}")),
            })?);
        }
        // Per-airframe flags exist with --vehicle only (clap refuses them with --vehicles).
        let i = indices[0];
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
        let airframes = names
            .iter()
            .map(|name| {
                valid
                    .plant_config(name)
                    .map(|p| (name.clone(), p))
                    .ok_or_else(|| RunError::Usage(format!("--vehicle {name:?}: no such vehicle")))
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(PlantRunConfig {
            swarm: self.swarm.swarm.clone(),
            airframes,
            clock: self.swarm.clock_mode(Some(&valid)),
            barrier_timeout: Duration::from_millis(self.barrier_timeout_ms),
        })
    }
}

/// One hosted airframe: its model, its ports, and what the loops keep about its brain.
struct Airframe {
    /// Who it is in the log ("plant f1").
    who: String,
    vehicle: String,
    plant: Plant,
    truth: Publisher<Truth>,
    cmd: Subscriber<Command>,
    /// The frame of the newest command applied (lockstep: none yet; real time: 0).
    last_cmd_frame: Option<u64>,
    /// Lockstep: whether the frame waits for its brain's command.
    brain_present: bool,
    /// Lockstep: the publisher of the brain that was last taken as absent (a publisher of the
    /// brain's process other than it is a restarted brain).
    absent_publisher: Option<u128>,
    /// Lockstep: the command taken for the frame being waited on.
    taken: Option<Command>,
    /// Real time: the frame instant whose truth was published last (sim time, s).
    predicted_for: f64,
}

struct Ports {
    /// The node the ports belong to, kept for as long as they live.
    _bus: Bus,
    tick: Subscriber<Tick>,
    /// Lockstep: the swarm's fault events, for a fault that stops or freezes a brain (the
    /// plant then stops waiting for its commands at once, not after the barrier timeout).
    faults: Option<Subscriber<FaultEvent>>,
    airframes: Vec<Airframe>,
}

impl Ports {
    /// Who the process is in the log: "plant f1", or "plants 8" for eight airframes.
    fn who(&self) -> String {
        match self.airframes.as_slice() {
            [a] => a.who.clone(),
            _ => format!("plants {}", self.airframes.len()),
        }
    }
}

/// The process's bus node: `<vehicle>-plant` for one airframe, `<first>+<n - 1>-plants` for `n`.
fn node_name(airframes: &[(String, PlantConfig)]) -> String {
    match airframes {
        [(v, _)] => format!("{v}-plant"),
        [(v, _), rest @ ..] => format!("{v}+{}-plants", rest.len()),
        [] => "plants".into(),
    }
}

fn open(config: &PlantRunConfig, claims: &mut [Claim]) -> Result<Ports, RunError> {
    let bus = Bus::open(&config.swarm, &node_name(&config.airframes))
        .map_err(|e| RunError::failed("opening the bus", e))?;
    for claim in claims.iter_mut() {
        crate::owners::record_node(claim, &bus)?;
    }
    bus.cleanup_dead_nodes();
    let mut airframes = Vec::with_capacity(config.airframes.len());
    for (vehicle, plant) in &config.airframes {
        let truth = bus
            .publisher::<Truth>(vehicle, TopicKind::Truth)
            .map_err(|e| RunError::failed(&format!("{vehicle}'s truth publisher"), e))?;
        // Commands only from the vehicle's brain, the clock only from the mocap emulator: anyone
        // else publishing there is ignored and counted (echelon_bus::Bus::subscriber_owned_by).
        let cmd = bus
            .subscriber_owned_by::<Command>(vehicle, TopicKind::Cmd, &Role::Brain(vehicle.clone()))
            .map_err(|e| RunError::failed(&format!("{vehicle}'s command subscriber"), e))?;
        airframes.push(Airframe {
            who: format!("plant {vehicle}"),
            vehicle: vehicle.clone(),
            plant: plant.build().map_err(|e| RunError::Usage(e.to_string()))?,
            truth,
            cmd,
            last_cmd_frame: None,
            brain_present: true,
            absent_publisher: None,
            taken: None,
            predicted_for: 0.0,
        });
    }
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
        _bus: bus,
        tick,
        faults,
        airframes,
    })
}

/// Runs the plant until SIGINT/SIGTERM.
pub fn run(args: PlantArgs) -> Result<(), RunError> {
    let config = args.config()?;
    let stop = StopFlag::install().map_err(|e| RunError::failed("signal handlers", e))?;
    run_with(&config, &stop)
}

/// Runs the plant with a given configuration until `stop` is set. Refused (exit 3) while
/// another plant of one of its vehicles runs in the swarm (then it takes none of them).
pub fn run_with(config: &PlantRunConfig, stop: &StopFlag) -> Result<(), RunError> {
    // The rates are the scenario's, the same for every airframe: the first's serve all.
    let Some((_, first)) = config.airframes.first() else {
        return Err(RunError::Usage("no airframe to host".into()));
    };
    let mut claims = config
        .airframes
        .iter()
        .map(|(v, _)| crate::owners::claim(&config.swarm, Role::Plant(v.clone())))
        .collect::<Result<Vec<_>, _>>()?;
    let mut ports = open(config, &mut claims)?;
    let result = match config.clock {
        ClockMode::Lockstep => lockstep(config, first, &mut ports, stop),
        ClockMode::RealTime => real_time(first, &mut ports, stop),
    };
    for a in &ports.airframes {
        crate::owners::say_foreign_total(&a.who, "commands", &a.cmd);
        crate::owners::say_refused_total(&a.who, "commands", &a.cmd);
    }
    crate::owners::say_foreign_total(&ports.who(), "clock frames", &ports.tick);
    result
}

/// Says once per foreign publisher of commands or of the clock that it is ignored (two field
/// checks per airframe when there is none).
fn say_foreign(ports: &mut Ports) {
    for a in &mut ports.airframes {
        if a.cmd.counters().rejected_foreign > 0 {
            crate::owners::say_foreign(&a.who, "commands", &mut a.cmd);
        }
    }
    if ports.tick.counters().rejected_foreign > 0 {
        let who = ports.who();
        crate::owners::say_foreign(&who, "clock frames", &mut ports.tick);
    }
}

/// The newest of the brain's commands waiting, up to `up_to_frame`'s (not applied: the caller
/// applies the newest it took once it stops waiting, so that the firmware sees one command per
/// frame, whichever way the commands were split between drains).
fn take_commands(a: &mut Airframe, up_to_frame: Option<u64>) -> Option<Command> {
    let mut newest = None;
    a.cmd.drain(|c| {
        if up_to_frame.is_none_or(|f| c.frame <= f) {
            newest = Some(c);
        }
    });
    newest
}

fn lockstep(
    config: &PlantRunConfig,
    rates: &PlantConfig,
    ports: &mut Ports,
    stop: &StopFlag,
) -> Result<(), RunError> {
    let dt = 1.0 / rates.mocap_rate_hz;
    let substeps = rates.substeps();
    // With its brains present the plant waits on commands alone: the command for frame k comes
    // after the mocap's frame k, so waking on the frame as well would cost a second wake-up per
    // frame (and the mocap a notification). Without a brain it answers the frames.
    let wait_set = |ports: &Ports, tick: bool| -> Result<Waiter, RunError> {
        let mut w = Waiter::new().map_err(|e| RunError::failed("wait set", e))?;
        if tick {
            w.attach(&ports.tick)
                .map_err(|e| RunError::failed("wait set", e))?;
        }
        for a in &ports.airframes {
            w.attach(&a.cmd)
                .map_err(|e| RunError::failed("wait set", e))?;
        }
        Ok(w)
    };
    let mut frames_or_commands = wait_set(ports, true)?;
    let mut commands = wait_set(ports, false)?;
    // Join: after the newest frame already published, or at frame 0.
    let mut frame = 0;
    let joined = ports.tick.latest();
    if let Some(t) = joined {
        frame = t.frame + 1;
        for a in &mut ports.airframes {
            a.plant.time_s = t.time_s + t.dt_s;
        }
    }
    // A swarm that has not started yet starts when every plant has published its first truth:
    // before that, give each brain up to BRAIN_START_TIMEOUT to open its command topic (its
    // last port), so that every brain is subscribed to everything before frame 0 and the run
    // does not depend on which process the scheduler ran first.
    if joined.is_none() {
        let brain_deadline = Instant::now() + BRAIN_START_TIMEOUT.max(config.barrier_timeout);
        while ports.airframes.iter().any(|a| a.cmd.publishers() == 0)
            && Instant::now() < brain_deadline
            && !stop.is_set()
        {
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    let publish = |a: &mut Airframe, frame: u64| {
        let t = truth_of(
            &a.plant,
            frame,
            a.plant.time_s,
            a.last_cmd_frame.unwrap_or(0),
        );
        a.truth
            .publish(&t)
            .map_err(|e| RunError::failed(&format!("publishing {}'s truth", a.vehicle), e))
    };
    for a in &mut ports.airframes {
        publish(a, frame)?;
    }
    let mut newest_tick: Option<Tick> = None;
    let mut stopped = vec![false; ports.airframes.len()];
    while !stop.is_set() {
        // 1. The mocap's frame `frame` (its poses are out).
        ports.tick.drain(|t| newest_tick = Some(t));
        let tick = match newest_tick {
            Some(t) if t.frame >= frame || t.frame + 1 < frame => t,
            _ => {
                let waiter = if ports.airframes.iter().all(|a| a.brain_present) {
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
                    for a in &ports.airframes {
                        a.truth.update_connections().map_err(|e| {
                            RunError::failed(&format!("{}'s truth publisher", a.vehicle), e)
                        })?;
                    }
                }
                continue;
            }
        };
        if tick.frame != frame {
            // We fell behind (dropped from the barrier) or the mocap restarted: resynchronise.
            frame = tick.frame;
            for a in &mut ports.airframes {
                a.plant.time_s = tick.time_s;
            }
        }
        // 2. Each brain's command for this frame. A brain whose command topic has no publisher
        // left (killed, and its port cleaned up) is absent at once, without a wait; an absent
        // brain is present again when a command of its arrives or when a new publisher of its
        // process appears (restarted): so a lockstep launcher that removes a killed brain's
        // ports and starts it again before a frame decides exactly which frames wait for it.
        // Every frame reads the fault events, so that no old event is left to act later.
        brains_stopped_by_fault(ports, &mut stopped);
        for (a, &stopped) in ports.airframes.iter_mut().zip(&stopped) {
            if a.brain_present && a.cmd.publishers() == 0 {
                a.brain_present = false;
                a.absent_publisher = None;
            }
            if stopped && a.brain_present {
                a.brain_present = false;
                a.absent_publisher = a.cmd.owner_publisher();
            }
            if !a.brain_present
                && let Some(p) = a.cmd.owner_publisher()
                && Some(p) != a.absent_publisher
            {
                a.brain_present = true;
            }
            a.taken = None;
        }
        let deadline = Instant::now() + config.barrier_timeout;
        loop {
            let mut waiting = false;
            for a in &mut ports.airframes {
                if let Some(c) = take_commands(a, Some(frame)) {
                    a.last_cmd_frame = Some(c.frame);
                    a.brain_present = true;
                    a.taken = Some(c);
                }
                waiting |= a.brain_present && a.last_cmd_frame != Some(frame);
            }
            say_foreign(ports);
            if !waiting || stop.is_set() {
                break;
            }
            let now = Instant::now();
            if now >= deadline {
                for a in &mut ports.airframes {
                    if a.brain_present && a.last_cmd_frame != Some(frame) {
                        a.brain_present = false;
                        a.absent_publisher = a.cmd.owner_publisher();
                    }
                }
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
        // 3. Integrate [t_k, t_k+1] and publish the truth of frame k + 1.
        frame += 1;
        for a in &mut ports.airframes {
            if let Some(fc) = a.taken.as_ref().and_then(firmware_command_of) {
                a.plant.command(fc);
            }
            a.plant.advance(dt, substeps);
            publish(a, frame)?;
        }
    }
    Ok(())
}

/// Sets `stopped[i]` to whether the fault events since the last call say that airframe `i`'s
/// brain was stopped or frozen (its process is there, or its port not yet removed, but it will
/// not answer); `false` where no event is about it.
fn brains_stopped_by_fault(ports: &mut Ports, stopped: &mut [bool]) {
    stopped.fill(false);
    let Some(faults) = ports.faults.as_mut() else {
        return;
    };
    let airframes = &ports.airframes;
    // The newest event about a brain wins (applied, then ended or restarted: back).
    faults.drain(|e| {
        if let Some(o) = e.occurrence()
            && o.action.on_process()
            && let FaultTarget::Brain(v) = &o.target
            && let Some(i) = airframes.iter().position(|a| &a.vehicle == v)
        {
            match o.phase {
                Phase::Applied => stopped[i] = true,
                Phase::Ended | Phase::Restarted => stopped[i] = false,
                Phase::Requested => {}
            }
        }
    });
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
/// With several airframes, each is integrated and predicted on its own commands exactly as it
/// would be in a process of its own; a wake-up serves every command that came in meanwhile.
fn real_time(rates: &PlantConfig, ports: &mut Ports, stop: &StopFlag) -> Result<(), RunError> {
    let mut waiter = Waiter::new().map_err(|e| RunError::failed("wait set", e))?;
    for a in &ports.airframes {
        waiter
            .attach(&a.cmd)
            .map_err(|e| RunError::failed("wait set", e))?;
    }
    let rate = rates.mocap_rate_hz;
    let plant_rate_hz = rates.plant_rate_hz;
    let period_s = 1.0 / rate;
    // Sim time = wall time minus `offset_ns`; before any tick, time since start.
    let mut offset_ns: i128 = monotonic_ns() as i128;
    let mut have_tick = false;
    let sim_now = |offset_ns: i128| (monotonic_ns() as i128 - offset_ns) as f64 * 1e-9;
    let next_frame_after = |t_s: f64| ((t_s * rate + 1e-6).floor() + 1.0) / rate;
    let start_s = sim_now(offset_ns);
    for a in &mut ports.airframes {
        a.plant.time_s = start_s;
        a.predicted_for = start_s;
        a.last_cmd_frame = Some(0);
    }
    // The clock's (frame, time) anchor.
    let mut anchor: (u64, f64) = (0, 0.0);
    let mut prediction = ports.airframes[0].plant.clone();
    while !stop.is_set() {
        let wake_s = ports
            .airframes
            .iter()
            .map(|a| a.predicted_for)
            .fold(f64::INFINITY, f64::min)
            + period_s
            - TRUTH_LEAD.as_secs_f64();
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
        let next_s = next_frame_after(now_s);
        for a in &mut ports.airframes {
            let plant = &mut a.plant;
            let jumped = !(now_s - plant.time_s).is_finite() || (now_s - plant.time_s).abs() > 1.0;
            if jumped {
                // A jump of the clock (mocap restarted): take its time.
                plant.time_s = now_s;
            }
            // Each command takes effect at the instant it was published, not when this process
            // got to run: the physics does not depend on how the scheduler treated the plant.
            let mut commanded = None;
            a.cmd.drain(|c| {
                let at_s = (c.stamp_wall_ns as i128 - offset_ns) as f64 * 1e-9;
                advance_to(plant, at_s.min(now_s), plant_rate_hz);
                if let Some(fc) = firmware_command_of(&c) {
                    plant.command(fc);
                }
                commanded = Some(c.frame);
            });
            if commanded.is_some() {
                a.last_cmd_frame = commanded;
            }
            if commanded.is_some() || jumped || next_s > a.predicted_for + 0.5 * period_s {
                advance_to(plant, now_s, plant_rate_hz);
                prediction.clone_from(plant);
                advance_to(&mut prediction, next_s, plant_rate_hz);
                let frames_ahead = ((next_s - anchor.1) * rate).round().max(0.0) as u64;
                let t = truth_of(
                    &prediction,
                    anchor.0 + frames_ahead,
                    prediction.time_s,
                    a.last_cmd_frame.unwrap_or(0),
                );
                a.truth.publish(&t).map_err(|e| {
                    RunError::failed(&format!("publishing {}'s truth", a.vehicle), e)
                })?;
                a.predicted_for = next_s;
            }
        }
        say_foreign(ports);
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
