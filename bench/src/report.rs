//! The table, the JSON and the PNG of cost against swarm size.

use crate::hop::{HopResult, Transport};
use crate::swarm::{LockstepResult, RealTimeResult};
use plotters::prelude::*;
use plotters::style::FontStyle;
use serde::Serialize;
use std::fmt::Write as _;
use std::path::Path;
use std::sync::Once;

/// The machine of a run.
#[derive(Debug, Clone, Serialize, Default)]
pub struct Machine {
    /// CPU model name from `/proc/cpuinfo` (`model name`); empty if not found.
    pub cpu_model: String,
    /// vCPUs available to this process (`std::thread::available_parallelism`); 0 if unknown.
    pub vcpus: usize,
    /// Total memory (`MemTotal` of `/proc/meminfo`), GiB.
    pub mem_gib: f64,
    /// Linux kernel release (`/proc/sys/kernel/osrelease`).
    pub kernel: String,
    /// Date of the run, UTC, `YYYY-MM-DD`.
    pub date_utc: String,
}

/// Everything one `echelon-bench all` measured.
#[derive(Debug, Clone, Serialize, Default)]
pub struct Results {
    /// The machine the benchmarks ran on.
    pub machine: Machine,
    /// The command line of the run, arguments joined by spaces.
    pub command: String,
    /// One-hop latency, one entry per transport and placement.
    pub hop: Vec<HopResult>,
    /// Real-time mocap-frame-to-command runs, one per swarm size that ran (failures: `errors`).
    pub frame_to_command: Vec<RealTimeResult>,
    /// The real-time runs of the scale search, in the order tried.
    pub scale: Vec<RealTimeResult>,
    /// Largest swarm size of the scale search that held 50 Hz; `None` if none did.
    pub largest_real_time_swarm: Option<usize>,
    /// Lockstep-speed runs, one per swarm size and CPU placement that ran (failures: `errors`).
    pub lockstep: Vec<LockstepResult>,
    /// Airframes per plant process in the swarms of this run.
    pub plants_per_process: usize,
    /// Scheduling of the swarms' mocap, brains and plants (`off`, `nice`, `fifo`).
    pub priorities: String,
    /// The vehicle-frame of each frame-to-command run, beside its floor.
    pub vehicle_frame: Vec<crate::frame_cost::VehicleFrame>,
    /// The single-process simulator at each frame-to-command size (the floor's mathematics).
    pub mathematics: Vec<crate::frame_cost::Mathematics>,
    /// The bare wake graph at each frame-to-command size ([`crate::wake_graph`]).
    pub wake_graph: Vec<crate::wake_graph::WakeGraphResult>,
    /// Runs that failed (the rest still ran), with why.
    pub errors: Vec<String>,
}

/// The futex handoff's one-way p50 on one vCPU, µs (NaN when `hops` has none).
pub fn futex_same_vcpu_us(hops: &[HopResult]) -> f64 {
    hops.iter()
        .find(|h| h.transport == Transport::Futex && h.placement.ping_cpu == h.placement.peer_cpu)
        .map_or(f64::NAN, |h| h.one_way_us.p50)
}

/// The bare wake graph's table ([`crate::wake_graph`]), beside `futex_us` (the same run's
/// futex handoff on one vCPU, hot): what the graph costs per vehicle-frame, how many hot
/// handoffs that is per wake-up, and whether it held 50 Hz.
pub fn wake_graph_table(runs: &[crate::wake_graph::WakeGraphResult], futex_us: f64) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "the bare wake graph, real time: the swarm's processes woken as the swarm wakes them (mocap -> every brain -> its plant process) at 50 Hz, by a futex each, with a 160-byte copy between; CPU (schedstat) / (vehicles x frames); per wake = CPU / wake-ups needed; x futex = per wake / futex handoff (same vCPU, hot, this run: {futex_us:.2} µs)"
    );
    let _ = writeln!(
        s,
        "{:>8} {:>7} {:>6} {:>6} {:>7} {:>8} {:>7} {:>7} {:>7} {:>7} {:>8} {:>8} {:>7} {:>8} {:>8} {:>8} {:>7} {:>5} {:>5}",
        "vehicles",
        "plants/p",
        "touch",
        "prio",
        "frames",
        "CPU",
        "brain",
        "plant",
        "mocap",
        "woken",
        "per wake",
        "x futex",
        "f2c p50",
        "f2c p99",
        "f2c max",
        "missing",
        "late",
        "lateF",
        "held"
    );
    let _ = writeln!(
        s,
        "{:>8} {:>7} {:>6} {:>6} {:>7} {:>8} {:>7} {:>7} {:>7} {:>7} {:>8} {:>8} {:>7} {:>8} {:>8} {:>8} {:>7} {:>5} {:>5}",
        "",
        "",
        "KiB",
        "",
        "",
        "µs",
        "µs",
        "µs",
        "µs",
        "",
        "µs",
        "",
        "µs",
        "µs",
        "µs",
        "",
        "",
        "",
        ""
    );
    for g in runs {
        let per_wake = g.cpu_per_vehicle_frame_us / g.wakeups;
        let _ = writeln!(
            s,
            "{:>8} {:>7} {:>6} {:>6} {:>7} {:>8.1} {:>7.1} {:>7.1} {:>7.1} {:>7.2} {:>8.1} {:>8.1} {:>7.0} {:>8.0} {:>8.0} {:>8} {:>7} {:>5} {:>5}",
            g.vehicles,
            g.plants_per_process,
            g.touch_kb,
            g.priorities,
            g.frames,
            g.cpu_per_vehicle_frame_us,
            g.brain_us,
            g.plant_us,
            g.mocap_us,
            g.measured_wakeups,
            per_wake,
            per_wake / futex_us,
            g.frame_to_command_us.p50,
            g.frame_to_command_us.p99,
            g.frame_to_command_us.max,
            g.missing_commands,
            g.late_commands,
            g.late_mocap_frames,
            if g.held_rate { "yes" } else { "no" }
        );
    }
    s
}

/// The vehicle-frame table: measured CPU per vehicle-frame, broken down, beside its floor.
pub fn vehicle_frame_table(runs: &[crate::frame_cost::VehicleFrame]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "one vehicle-frame, real time: CPU of the swarm / (vehicles x frames), beside its floor = wake-ups needed x futex handoff (same vCPU, this run) + the single-process simulator's CPU, and beside the bare wake graph of the same size (graph: futex wake-ups and 160-byte copies only, this run); woken = the processes' voluntary context switches / (vehicles x frames)"
    );
    let _ = writeln!(
        s,
        "{:>8} {:>7} {:>9} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>9} {:>7} {:>8} {:>7}",
        "vehicles",
        "plants/p",
        "measured",
        "brain",
        "plant",
        "mocap",
        "wakeups",
        "woken",
        "futex",
        "maths",
        "floor",
        "x floor",
        "graph",
        "x graph"
    );
    let _ = writeln!(
        s,
        "{:>8} {:>7} {:>9} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>9} {:>7} {:>8} {:>7}",
        "", "", "µs", "µs", "µs", "µs", "needed", "measured", "µs", "µs", "µs", "", "µs", ""
    );
    for v in runs {
        let _ = writeln!(
            s,
            "{:>8} {:>7} {:>9.1} {:>8.1} {:>8.1} {:>8.1} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>9.2} {:>7.1} {:>8.1} {:>7.1}",
            v.vehicles,
            v.plants_per_process,
            v.measured_us,
            v.brain_us,
            v.plant_us,
            v.mocap_us,
            v.wakeups,
            v.measured_wakeups,
            v.futex_us,
            v.mathematics_us,
            v.floor_us,
            v.ratio,
            v.graph_us,
            v.x_graph
        );
    }
    s
}

/// The hop table: one row per transport and placement, with the ratio of each percentile to
/// the futex floor of the same placement in the same run.
pub fn hop_table(hops: &[HopResult]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<32} {:<26} {:>9} {:>9} {:>9} {:>7} {:>7} {:>7}",
        "one hop, 160 B, one way",
        "placement",
        "p50 µs",
        "p99 µs",
        "p99.9 µs",
        "p50/fl",
        "p99/fl",
        "p999/fl"
    );
    for h in hops {
        let floor = hops
            .iter()
            .find(|f| f.transport == Transport::Futex && f.placement == h.placement)
            .map(|f| f.one_way_us);
        let ratio = |a: f64, b: Option<f64>| b.map_or(f64::NAN, |b| a / b);
        let o = h.one_way_us;
        let _ = writeln!(
            s,
            "{:<32} {:<26} {:>9.2} {:>9.2} {:>9.2} {:>7.2} {:>7.2} {:>7.2}",
            h.transport.name(),
            h.placement.label(),
            o.p50,
            o.p99,
            o.p999,
            ratio(o.p50, floor.map(|f| f.p50)),
            ratio(o.p99, floor.map(|f| f.p99)),
            ratio(o.p999, floor.map(|f| f.p999)),
        );
    }
    let _ = writeln!(
        s,
        "({} timed round trips each, halved; ratios to the futex floor of the same placement)",
        hops.first().map_or(0, |h| h.one_way_us.n)
    );
    s
}

/// The real-time table.
pub fn real_time_table(title: &str, runs: &[RealTimeResult]) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "{title}");
    let _ = writeln!(
        s,
        "{:>8} {:>6} {:>7} {:>9} {:>9} {:>9} {:>7} {:>7} {:>7} {:>7} {:>8} {:>8} {:>7} {:>8}",
        "vehicles",
        "procs",
        "frames",
        "f2c p50",
        "f2c p99",
        "f2c max",
        "missing",
        "late",
        "mocapL",
        "brainM",
        "cpu tot",
        "cpu/veh",
        "held",
        "shm/veh"
    );
    let _ = writeln!(
        s,
        "{:>8} {:>6} {:>7} {:>9} {:>9} {:>9} {:>7} {:>7} {:>7} {:>7} {:>8} {:>8} {:>7} {:>8}",
        "",
        "",
        "",
        "µs",
        "µs",
        "µs",
        "cmds",
        "cmds",
        "frames",
        "frames",
        "% vCPU",
        "% vCPU",
        "50 Hz",
        "KiB"
    );
    for r in runs {
        let f = r.frame_to_command_us;
        let _ = writeln!(
            s,
            "{:>8} {:>6} {:>7} {:>9.0} {:>9.0} {:>9.0} {:>7} {:>7} {:>7} {:>7} {:>8.1} {:>8.2} {:>7} {:>8.0}",
            r.vehicles,
            r.cost.processes,
            r.frames,
            f.p50,
            f.p99,
            f.max,
            r.missing_commands,
            r.late_commands,
            r.late_mocap_frames,
            r.brain_frames_missed + r.brain_frames_late,
            r.cost.cpu_total_pct,
            r.cost.cpu_per_vehicle_pct,
            if r.held_rate { "yes" } else { "NO" },
            r.cost.shm_allocated_bytes as f64 / 1024.0 / r.vehicles.max(1) as f64,
        );
    }
    s
}

/// Per-process cost of real-time runs.
pub fn cost_table(runs: &[RealTimeResult]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:>8} {:>8} {:>8} {:>8} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "vehicles",
        "mocap%",
        "plant%",
        "leader%",
        "follow%",
        "machine%",
        "rss mocap",
        "rss plant",
        "rss lead",
        "rss foll",
        "anon plnt"
    );
    for r in runs {
        let c = &r.cost;
        let _ = writeln!(
            s,
            "{:>8} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>9.1} {:>8}K {:>8}K {:>8}K {:>8}K {:>8}K",
            r.vehicles,
            c.cpu_mocap_pct,
            c.cpu_plant_pct,
            c.cpu_leader_pct,
            c.cpu_follower_pct,
            c.machine_busy_pct,
            c.rss_kib[0],
            c.rss_kib[1],
            c.rss_kib[2],
            c.rss_kib[3],
            c.rss_anon_kib[1],
        );
    }
    s
}

/// The lockstep table.
pub fn lockstep_table(runs: &[LockstepResult]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:>8} {:>6} {:>5} {:>8} {:>8} {:>12} {:>14} {:>8}",
        "vehicles", "procs", "cpus", "sim s", "wall s", "sim s/wall s", "cpu s/sim s/veh", "drops"
    );
    for r in runs {
        let _ = writeln!(
            s,
            "{:>8} {:>6} {:>5} {:>8.1} {:>8.2} {:>12.1} {:>14.4} {:>8}",
            r.vehicles,
            r.cost.processes,
            r.cpus,
            r.sim_s,
            r.wall_s,
            r.speed,
            r.cost.cpu_per_vehicle_pct / 100.0,
            r.barrier_drops
        );
    }
    s
}

/// The whole table of an `all` run.
pub fn table(r: &Results) -> String {
    let mut s = String::new();
    let m = &r.machine;
    let _ = writeln!(
        s,
        "machine: {}, {} vCPU, {:.1} GiB, Linux {}, {}; {} airframe(s) per plant process; priorities {}",
        m.cpu_model, m.vcpus, m.mem_gib, m.kernel, m.date_utc, r.plants_per_process, r.priorities
    );
    if !r.hop.is_empty() {
        s.push('\n');
        s.push_str(&hop_table(&r.hop));
    }
    if !r.frame_to_command.is_empty() {
        s.push('\n');
        s.push_str(&real_time_table(
            "mocap frame to command, real time, 50 Hz (unpinned)",
            &r.frame_to_command,
        ));
        s.push_str(&cost_table(&r.frame_to_command));
    }
    if !r.vehicle_frame.is_empty() {
        s.push('\n');
        s.push_str(&vehicle_frame_table(&r.vehicle_frame));
    }
    if !r.wake_graph.is_empty() {
        s.push('\n');
        s.push_str(&wake_graph_table(&r.wake_graph, futex_same_vcpu_us(&r.hop)));
    }
    if !r.scale.is_empty() {
        s.push('\n');
        s.push_str(&real_time_table(
            "real-time scale: 50 Hz held with zero missing/late (unpinned)",
            &r.scale,
        ));
        s.push_str(&cost_table(&r.scale));
        let _ = writeln!(
            s,
            "largest swarm at 50 Hz: {}",
            r.largest_real_time_swarm
                .map_or("none of the sizes tried".to_string(), |n| format!(
                    "{n} vehicles"
                ))
        );
    }
    if !r.lockstep.is_empty() {
        s.push('\n');
        s.push_str("lockstep speed (cpus: where the processes ran, \"all\" = unpinned)\n");
        s.push_str(&lockstep_table(&r.lockstep));
    }
    for e in &r.errors {
        let _ = writeln!(s, "failed: {e}");
    }
    s
}

static FONTS: Once = Once::new();

/// Registers the embedded DejaVu Sans with plotters (once per process).
pub(crate) fn register_fonts() {
    FONTS.call_once(|| {
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            dejavu::sans::regular(),
        );
    });
}

/// Cost against swarm size: real-time CPU (% of one vCPU, total and per vehicle) and lockstep
/// speed (simulated s per wall s), against vehicles, log-log.
pub fn plot(
    path: &Path,
    real_time: &[RealTimeResult],
    lockstep: &[LockstepResult],
) -> Result<(), String> {
    register_fonts();
    let e = |x: &dyn std::fmt::Display| x.to_string();
    let root = BitMapBackend::new(path, (1000, 420)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let (left, right) = root.split_horizontally(500);
    let xmax = real_time
        .iter()
        .map(|r| r.vehicles)
        .chain(lockstep.iter().map(|r| r.vehicles))
        .max()
        .unwrap_or(1)
        .max(2) as f64
        * 1.5;
    let mut rt: Vec<(f64, f64, f64)> = real_time
        .iter()
        .map(|r| {
            (
                r.vehicles as f64,
                r.cost.cpu_total_pct,
                r.cost.cpu_per_vehicle_pct,
            )
        })
        .filter(|p| p.1.is_finite() && p.1 > 0.0)
        .collect();
    rt.sort_by(|a, b| a.0.total_cmp(&b.0));
    let ymax = rt.iter().map(|p| p.1).fold(250.0, f64::max) * 1.5;
    let ymin = rt.iter().map(|p| p.2).fold(1.0, f64::min) * 0.5;
    let mut c = ChartBuilder::on(&left)
        .caption("real time, 50 Hz: CPU", ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(52)
        .build_cartesian_2d((0.8f64..xmax).log_scale(), (ymin..ymax).log_scale())
        .map_err(|x| e(&x))?;
    c.configure_mesh()
        .x_desc("vehicles")
        .y_desc("% of one vCPU")
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(|x| e(&x))?;
    c.draw_series(LineSeries::new(
        [(0.8, 200.0), (xmax, 200.0)],
        BLACK.stroke_width(1),
    ))
    .map_err(|x| e(&x))?
    .label("the machine (2 vCPU)")
    .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], BLACK));
    let blue = RGBColor(31, 119, 180);
    let red = RGBColor(214, 39, 40);
    c.draw_series(LineSeries::new(
        rt.iter().map(|p| (p.0, p.1)),
        blue.stroke_width(1),
    ))
    .map_err(|x| e(&x))?
    .label("whole swarm")
    .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], blue));
    c.draw_series(rt.iter().map(|p| Circle::new((p.0, p.1), 3, blue.filled())))
        .map_err(|x| e(&x))?;
    c.draw_series(LineSeries::new(
        rt.iter().map(|p| (p.0, p.2)),
        red.stroke_width(1),
    ))
    .map_err(|x| e(&x))?
    .label("per vehicle")
    .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], red));
    c.draw_series(rt.iter().map(|p| Circle::new((p.0, p.2), 3, red.filled())))
        .map_err(|x| e(&x))?;
    c.configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 12))
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .map_err(|x| e(&x))?;

    let mut ls: Vec<(f64, f64)> = lockstep
        .iter()
        .map(|r| (r.vehicles as f64, r.speed))
        .filter(|p| p.1.is_finite() && p.1 > 0.0)
        .collect();
    ls.sort_by(|a, b| a.0.total_cmp(&b.0));
    let smax = ls.iter().map(|p| p.1).fold(300.0, f64::max) * 2.0;
    let smin = ls.iter().map(|p| p.1).fold(1.0, f64::min) * 0.5;
    let mut c = ChartBuilder::on(&right)
        .caption("lockstep: speed", ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(52)
        .build_cartesian_2d((0.8f64..xmax).log_scale(), (smin..smax).log_scale())
        .map_err(|x| e(&x))?;
    c.configure_mesh()
        .x_desc("vehicles")
        .y_desc("simulated s per wall s")
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(|x| e(&x))?;
    let green = RGBColor(44, 160, 44);
    c.draw_series(LineSeries::new(ls.iter().copied(), green.stroke_width(1)))
        .map_err(|x| e(&x))?
        .label("measured")
        .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], green));
    c.draw_series(ls.iter().map(|p| Circle::new(*p, 3, green.filled())))
        .map_err(|x| e(&x))?;
    let targets = [(1.0, 300.0), (16.0, 25.0), (256.0, 1.0)];
    c.draw_series(
        targets
            .iter()
            .map(|p| Cross::new(*p, 5, BLACK.stroke_width(1))),
    )
    .map_err(|x| e(&x))?
    .label("target")
    .legend(|(x, y)| Cross::new((x + 8, y), 4, BLACK));
    c.configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 12))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(|x| e(&x))?;
    root.present().map_err(|x| e(&x))?;
    Ok(())
}
