//! The paper's scenarios flown by the single-process simulator (the same brains, plants and
//! motion capture the processes run), with the tolerances stated in each test.

use echelon_core::scenario::Scenario;
use echelon_core::sim::{FrameRecord, Simulation};

/// Runs a built-in scenario for `duration_s` and keeps every frame.
fn fly(
    name: &str,
    duration_s: f64,
    edit: impl FnOnce(&mut Scenario),
) -> (Simulation, Vec<FrameRecord>) {
    let mut scenario = Scenario::parse_builtin(name).expect("built-in scenario");
    edit(&mut scenario);
    let mut sim = Simulation::new(&scenario).expect("valid scenario");
    let mut frames = Vec::new();
    sim.run(duration_s, |r| frames.push(r.clone()));
    (sim, frames)
}

fn distance(r: &FrameRecord, a: usize, b: usize) -> f64 {
    (r.vehicles[a].truth.position_m - r.vehicles[b].truth.position_m).norm()
}

/// Largest deviation from the mean of a series.
fn spread(xs: &[f64]) -> (f64, f64) {
    let mean = xs.iter().sum::<f64>() / xs.len() as f64;
    let dev = xs.iter().map(|x| (x - mean).abs()).fold(0.0, f64::max);
    (mean, dev)
}

/// Section 3.3, "Quadrotors in formation": leader on the lemniscate (32) at h = -1.5 m, two
/// followers with d = [0.35, +-0.35, -0.3], every state measured with the paper's noise (0.2 m,
/// 0.1 m/s, 0.01 m/s^2, 0.02 deg/s, 0.02 deg), torque actuation. The paper reports distances
/// "not varying more than 0.1 m between leader and followers and 0.15 m between followers". We
/// read "varying" as the largest deviation from the mean distance, over the 60 s that follow 30 s
/// of convergence after the trigger, and assert the paper's bounds.
#[test]
fn section_3_3_formation_holds_its_distances_under_the_papers_noise() {
    let (sim, frames) = fly("section-3-3", 100.0, |_| {});
    let t0 = sim
        .summary()
        .trigger_time_s()
        .expect("the trigger (35) fired")
        + 30.0;
    let after: Vec<&FrameRecord> = frames.iter().filter(|r| r.time_s >= t0).collect();
    assert!(
        after.len() > 2500,
        "only {} frames after convergence",
        after.len()
    );
    let (lf1, dlf1) = spread(&after.iter().map(|r| distance(r, 0, 1)).collect::<Vec<_>>());
    let (lf2, dlf2) = spread(&after.iter().map(|r| distance(r, 0, 2)).collect::<Vec<_>>());
    let (ff, dff) = spread(&after.iter().map(|r| distance(r, 1, 2)).collect::<Vec<_>>());
    eprintln!(
        "leader-f1 {lf1:.3} +- {dlf1:.3} m, leader-f2 {lf2:.3} +- {dlf2:.3} m, f1-f2 {ff:.3} +- {dff:.3} m"
    );
    assert!(
        dlf1 <= 0.1 && dlf2 <= 0.1,
        "leader-follower distance varies by {dlf1:.3} / {dlf2:.3} m"
    );
    assert!(
        dff <= 0.15,
        "follower-follower distance varies by {dff:.3} m"
    );
}

/// Section 4, the lab experiment: lemniscate (73) rotated by pi/4 at z = -1.6, body-rate
/// actuation, 50 Hz poses only, the paper's 100-tap moving average. Both followers converge and
/// stay in formation: from 20 s after the trigger, their generator errors (with respect to the
/// estimated leader, the paper's Fig. 15) stay below 5 cm, their tracking errors (true position
/// against reference, Fig. 14) below 5 cm, and, as Section 2.4 predicts for equal d_x, the
/// followers are |d_y1 - d_y2| = 0.7 m apart to within 5 cm. The distance to the leader carries
/// the moving average's ~1 s delay at 0.5 m/s; it is reported, not asserted.
#[test]
fn section_4_experiment_converges_and_holds_the_formation() {
    let (sim, frames) = fly("section-4", 80.0, |_| {});
    let t0 = sim
        .summary()
        .trigger_time_s()
        .expect("the trigger (35) fired")
        + 20.0;
    let after: Vec<&FrameRecord> = frames.iter().filter(|r| r.time_s >= t0).collect();
    assert!(after.len() > 2000);
    let mut worst_gen: f64 = 0.0;
    let mut worst_track: f64 = 0.0;
    for r in &after {
        for v in &r.vehicles[1..] {
            let g = v.output.generator.expect("followers run the generator");
            assert!(g.on, "generator off at t = {}", r.time_s);
            worst_gen = worst_gen.max(g.errors.e1_m.norm().hypot(g.errors.e_z_m));
            worst_track =
                worst_track.max((v.truth.position_m - v.output.reference.position).norm());
        }
    }
    let (ff, dff) = spread(&after.iter().map(|r| distance(r, 1, 2)).collect::<Vec<_>>());
    let summary = sim.summary().finish();
    eprintln!("{}", summary.table());
    eprintln!(
        "worst generator error {worst_gen:.4} m, worst tracking error {worst_track:.4} m, f1-f2 {ff:.3} +- {dff:.3} m"
    );
    assert!(worst_gen < 0.05, "generator error {worst_gen}");
    assert!(worst_track < 0.05, "tracking error {worst_track}");
    assert!(
        (ff - 0.7).abs() < 0.05 && dff < 0.05,
        "followers {ff} +- {dff} m apart"
    );
}

/// The cascade of depth 3 converges at every level: from 25 s after the trigger every follower's
/// generator error stays below 5 cm and its tracking error below 5 cm.
#[test]
fn cascade_of_depth_3_converges_at_every_level() {
    let (sim, frames) = fly("cascade-15", 60.0, |_| {});
    let scenario = sim.scenario();
    assert_eq!(
        scenario
            .vehicles
            .iter()
            .map(|v| scenario.depth_of(&v.name))
            .max(),
        Some(3)
    );
    let t0 = sim.summary().trigger_time_s().expect("the trigger fired") + 25.0;
    let mut worst = vec![0.0_f64; 4];
    for r in frames.iter().filter(|r| r.time_s >= t0) {
        for (i, v) in r.vehicles.iter().enumerate().skip(1) {
            let depth = scenario.depth_of(&scenario.vehicles[i].name);
            let g = v.output.generator.unwrap();
            let e = g.errors.e1_m.norm().hypot(g.errors.e_z_m);
            let t = (v.truth.position_m - v.output.reference.position).norm();
            worst[depth] = worst[depth].max(e).max(t);
        }
    }
    eprintln!("worst error by depth: {worst:?}");
    for (depth, w) in worst.iter().enumerate().skip(1) {
        assert!(*w < 0.05, "depth {depth}: worst error {w} m");
    }
}
