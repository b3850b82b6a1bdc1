//! Figures and report from a recording of the single-process simulator (no processes): the
//! paper's Section 4 scenario flown for 40 s is written with the recorder's writer, read back,
//! plotted, reported and exported. Every figure must decode as a PNG and show many colours.

use std::collections::HashSet;
use std::path::PathBuf;

use echelon_core::scenario::Scenario;
use echelon_recorder::{Recording, export_csv, plot, record_simulation, report};

fn out_dir(name: &str) -> PathBuf {
    let dir =
        PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

#[test]
fn section_4_figures_report_and_csv() {
    let dir = out_dir("plots-section-4");
    let scenario = Scenario::builtin("section-4").expect("built-in scenario");
    let file = dir.join("section-4.mcap");
    let stats = record_simulation(&scenario, 40.0, "plots", &file).expect("record");
    assert!(stats.messages > 2000 * 4, "{stats:?}");

    let rec = Recording::open(&file).expect("read back");
    assert!(rec.complete);
    assert_eq!(rec.clock.len(), 2000);
    for v in ["leader", "f1", "f2"] {
        assert_eq!(rec.vehicles[v].truth.len(), 2000, "{v}");
        assert_eq!(rec.vehicles[v].status.len(), 2000, "{v}");
    }
    assert_eq!(rec.vehicles["f1"].reference.len(), 2000);
    assert_eq!(rec.vehicles["leader"].reference.len(), 2000);

    let figures = plot(&rec, &dir).expect("plot");
    let names: Vec<String> = figures
        .iter()
        .filter_map(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
        .collect();
    for expected in [
        "xy_paths.png",
        "height.png",
        "generator_errors.png",
        "tracking_errors.png",
        "velocities.png",
        "distances.png",
    ] {
        assert!(
            names.iter().any(|n| n == expected),
            "{expected} missing from {names:?}"
        );
    }
    for f in &figures {
        let img = image::open(f)
            .unwrap_or_else(|e| panic!("{}: {e}", f.display()))
            .to_rgb8();
        assert!(
            img.width() >= 1000 && img.height() >= 800,
            "{}",
            f.display()
        );
        let colours: HashSet<[u8; 3]> = img.pixels().map(|p| p.0).collect();
        let ink = img.pixels().filter(|p| p.0 != [255, 255, 255]).count();
        let share = ink as f64 / f64::from(img.width() * img.height());
        assert!(
            colours.len() > 50,
            "{}: only {} colours",
            f.display(),
            colours.len()
        );
        assert!(
            share > 0.01,
            "{}: only {:.3} of the pixels drawn",
            f.display(),
            share
        );
        println!(
            "{}: {} colours, {:.1}% ink",
            f.display(),
            colours.len(),
            100.0 * share
        );
    }

    let r = report(&rec).expect("report");
    let text = r.to_string();
    println!("{text}");
    assert!(r.summary.trigger_time_s.is_some(), "{text}");
    assert!(text.contains("distance between followers f1-f2"), "{text}");
    assert_eq!(r.pairs.len(), 3, "{text}");

    // The same numbers as the simulator's own summary (same formation-error inputs).
    let mut sim = echelon_core::sim::Simulation::new(&scenario).expect("sim");
    sim.run(40.0, |_| {});
    let own = sim.summary().finish();
    assert_eq!(own.trigger_time_s, r.summary.trigger_time_s);
    for (a, b) in own.vehicles.iter().zip(&r.summary.vehicles) {
        assert_eq!(a.name, b.name);
        let close = |x: Option<f64>, y: Option<f64>| match (x, y) {
            (Some(x), Some(y)) => (x - y).abs() < 1e-9,
            (None, None) => true,
            _ => false,
        };
        assert!(
            close(a.formation_rms_m, b.formation_rms_m),
            "{a:?} vs {b:?}"
        );
        assert!(
            close(a.min_separation_m, b.min_separation_m),
            "{a:?} vs {b:?}"
        );
    }

    let csv_dir = dir.join("csv");
    let files = export_csv(&rec, &csv_dir).expect("csv");
    assert_eq!(files.len(), 1 + 3 * 5, "{files:?}");
    let truth = std::fs::read_to_string(csv_dir.join("f1.truth.csv")).expect("f1 truth csv");
    let mut lines = truth.lines();
    let header = lines.next().unwrap_or_default();
    assert!(
        header.starts_with("frame,time_s [s],stamp_wall_ns [ns],position_ned_m_x [m]"),
        "{header}"
    );
    assert_eq!(lines.count(), 2000);
}

/// The paper's Section 3.3 formation (noisy full-state measurements), its whole 90 s: the
/// report puts the paper's distance variations (0.1 m leader-follower, 0.15 m between
/// followers, Fig. 10) beside ours, and the figures are drawn.
#[test]
fn section_3_3_report_has_the_papers_numbers() {
    let dir = out_dir("plots-section-3-3");
    let scenario = Scenario::builtin("section-3-3").expect("built-in scenario");
    let file = dir.join("section-3-3.mcap");
    record_simulation(&scenario, scenario.duration_s, "s33", &file).expect("record");
    let rec = Recording::open(&file).expect("read back");
    let r = report(&rec).expect("report");
    let text = r.to_string();
    println!("{text}");
    assert_eq!(r.paper.len(), 2, "{text}");
    // Both bands hold: each check measured (not "no data") and passed.
    assert!(r.paper.iter().all(|c| c.pass == Some(true)), "{text}");
    assert!(text.contains("varies not more than 0.1 m"), "{text}");
    let figures = plot(&rec, &dir).expect("plot");
    assert_eq!(figures.len(), 6);
    // ~90 MB: keep only the figures.
    let _ = std::fs::remove_file(&file);
}
