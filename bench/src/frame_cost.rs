//! What one vehicle-frame costs, beside what it must cost.
//!
//! A vehicle-frame is one vehicle's share of one 50 Hz frame: its brain's wake-up and step, its
//! plant's wake-up and integration, and its share of the mocap's frame. Its cost is the CPU time
//! of the whole swarm over a window, divided by vehicles × frames. Its floor is what no
//! process-per-vehicle design can avoid: one futex handoff (the bench's floor, [`crate::hop`],
//! same vCPU, measured in the same run) per wake-up it needs, plus its own mathematics, which is
//! the single-process simulator ([`echelon_core::sim::Simulation`]: the same brains, plants and
//! motion capture, with no transport at all) flying the same swarm, timed here in CPU time.
//!
//! Wake-ups per vehicle-frame: one for its brain (woken by the frame), its share of the
//! `ceil(N / M)` plant processes that host `M` airframes each (woken by the commands, once per
//! frame at best), and `1 / N` for the mocap of `N` vehicles (woken by its timer once per
//! frame).

use crate::swarm::{Clock, RATE_HZ, RealTimeResult, layout, scenario_toml};
use echelon_core::scenario::Scenario;
use echelon_core::sim::Simulation;
use serde::Serialize;

/// The single-process simulator's CPU time per vehicle-frame for a generated swarm.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Mathematics {
    /// Vehicles in the swarm.
    pub vehicles: usize,
    /// Frames simulated.
    pub frames: u64,
    /// Thread CPU time per vehicle-frame, µs.
    pub us_per_vehicle_frame: f64,
}

/// The CPU time of the calling thread, s (`CLOCK_THREAD_CPUTIME_ID`).
fn thread_cpu_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec into the valid, exclusively borrowed `ts`.
    unsafe {
        libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts);
    }
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// Flies the bench's generated swarm of `n` vehicles in the single-process simulator for
/// `sim_s` simulated seconds (after one untimed second) and returns its CPU time per
/// vehicle-frame.
pub fn mathematics(n: usize, sim_s: f64) -> Result<Mathematics, String> {
    let toml = scenario_toml("frame-cost", &layout(n), Clock::Lockstep.toml());
    let scenario =
        Scenario::parse(&toml, None).map_err(|e| format!("the generated scenario: {e}"))?;
    let mut sim = Simulation::new(&scenario).map_err(|e| e.to_string())?;
    let rate = scenario.mocap.rate_hz;
    for _ in 0..rate.round() as u64 {
        sim.step();
    }
    let frames = (sim_s * rate).round().max(1.0) as u64;
    let t0 = thread_cpu_s();
    for _ in 0..frames {
        sim.step();
    }
    let cpu_s = thread_cpu_s() - t0;
    Ok(Mathematics {
        vehicles: n,
        frames,
        us_per_vehicle_frame: cpu_s * 1e6 / (frames as f64 * n.max(1) as f64),
    })
}

/// One real-time run's vehicle-frame, measured and broken down, beside its floor.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct VehicleFrame {
    /// Vehicles in the swarm.
    pub vehicles: usize,
    /// Airframes per plant process.
    pub plants_per_process: usize,
    /// The whole swarm's CPU time per vehicle-frame, µs.
    pub measured_us: f64,
    /// Of it, the brain's (mean over leaders and followers, weighted by their number), µs.
    pub brain_us: f64,
    /// Of it, the plant's share (its process's CPU / airframes per process), µs.
    pub plant_us: f64,
    /// Of it, the mocap's share (its CPU / vehicles), µs.
    pub mocap_us: f64,
    /// Wake-ups per vehicle-frame the design needs: 1 + ceil(N / M) / N + 1 / N.
    pub wakeups: f64,
    /// Wake-ups per vehicle-frame measured: the processes' voluntary context switches over the
    /// window / (vehicles × frames).
    pub measured_wakeups: f64,
    /// The futex handoff of the same run (same vCPU, p50), µs.
    pub futex_us: f64,
    /// The single-process simulator's CPU time per vehicle-frame, µs.
    pub mathematics_us: f64,
    /// `wakeups × futex_us + mathematics_us`, µs.
    pub floor_us: f64,
    /// `measured_us / floor_us`.
    pub ratio: f64,
    /// The bare wake graph's CPU per vehicle-frame at the same size and plants per process
    /// ([`crate::wake_graph`], same run), µs; NaN when it was not measured.
    pub graph_us: f64,
    /// `measured_us / graph_us`.
    pub x_graph: f64,
}

impl VehicleFrame {
    /// Adds the bare wake graph of the same size (`g`) beside the measured vehicle-frame.
    pub fn set_graph(&mut self, g: &crate::wake_graph::WakeGraphResult) {
        self.graph_us = g.cpu_per_vehicle_frame_us;
        self.x_graph = self.measured_us / g.cpu_per_vehicle_frame_us;
    }
}

/// Wake-ups per vehicle-frame a swarm of `vehicles` needs with `per_plant` airframes per plant
/// process: 1 for the brain, ceil(N / M) / N for the plant processes, 1 / N for the mocap.
pub fn wakeups_needed(vehicles: usize, per_plant: usize) -> f64 {
    let n = vehicles.max(1) as f64;
    let plant_processes = vehicles.max(1).div_ceil(per_plant.max(1)) as f64;
    1.0 + plant_processes / n + 1.0 / n
}

/// The vehicle-frame of real-time run `r` against the futex handoff `futex_us` and the
/// simulator's `math` of the same size.
pub fn vehicle_frame(r: &RealTimeResult, futex_us: f64, math: &Mathematics) -> VehicleFrame {
    let n = r.vehicles.max(1) as f64;
    // % of one vCPU at RATE_HZ frames per second -> µs per frame.
    let per_frame_us = |pct: f64| pct / 100.0 / RATE_HZ * 1e6;
    let wakeups = wakeups_needed(r.vehicles, r.plants_per_process);
    let floor_us = wakeups * futex_us + math.us_per_vehicle_frame;
    let measured_us = per_frame_us(r.cost.cpu_per_vehicle_pct);
    VehicleFrame {
        vehicles: r.vehicles,
        plants_per_process: r.plants_per_process,
        measured_us,
        brain_us: per_frame_us(r.cost.cpu_brains_per_vehicle_pct),
        plant_us: per_frame_us(r.cost.cpu_plants_per_vehicle_pct),
        mocap_us: per_frame_us(r.cost.cpu_mocap_pct / n),
        wakeups,
        measured_wakeups: r.cost.voluntary_switches_per_s / (n * RATE_HZ),
        futex_us,
        mathematics_us: math.us_per_vehicle_frame,
        floor_us,
        ratio: measured_us / floor_us,
        graph_us: f64::NAN,
        x_graph: f64::NAN,
    }
}
