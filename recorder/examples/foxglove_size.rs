//! What the Foxglove channels add to a recording: records a scenario with the single-process
//! simulator twice, with and without them ([`RecordingInfo::foxglove`]), and prints both sizes.
//!
//! `cargo run -p echelon-recorder --example foxglove_size -- [SCENARIO...] [--seconds S]`
//! (default: section-4 and cascade-15, 60 s).

use std::path::Path;

use echelon_core::scenario::Scenario;
use echelon_core::sim::Simulation;
use echelon_recorder::{RecordingInfo, RecordingWriter};

fn record(
    scenario: &Scenario,
    seconds: f64,
    path: &Path,
    foxglove: bool,
) -> Result<u64, Box<dyn std::error::Error>> {
    let names: Vec<String> = scenario.vehicles.iter().map(|v| v.name.clone()).collect();
    let mut sim = Simulation::new(scenario)?;
    let mut info = RecordingInfo::with_scenario(&scenario.name, scenario);
    if !foxglove {
        info.foxglove = None;
    }
    let mut w = RecordingWriter::create(path, &info)?;
    let mut result = Ok(());
    sim.run(seconds, |r| {
        if result.is_ok() {
            result = w.write_frame(&names, r);
        }
    });
    result?;
    let stats = w.finish()?;
    let bytes = std::fs::metadata(path)?.len();
    std::fs::remove_file(path)?;
    println!(
        "  {:<8} {bytes:>10} bytes, {} Echelon messages, {} Foxglove messages",
        if foxglove { "with" } else { "without" },
        stats.messages,
        stats.foxglove_messages
    );
    Ok(bytes)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut names = Vec::new();
    let mut seconds = 60.0;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        if a == "--seconds" {
            let v = args.next().ok_or("--seconds needs a value")?;
            seconds = v.parse().map_err(|e| format!("--seconds {v:?}: {e}"))?;
        } else {
            names.push(a);
        }
    }
    if names.is_empty() {
        names = vec!["section-4".into(), "cascade-15".into()];
    }
    for name in names {
        let scenario = Scenario::load_or_builtin(&name)?;
        let path = std::env::temp_dir().join(format!("fgsize-{}-{name}.mcap", std::process::id()));
        println!("{name}, {seconds} s:");
        let with = record(&scenario, seconds, &path, true)?;
        let without = record(&scenario, seconds, &path, false)?;
        let added = with.saturating_sub(without);
        println!(
            "  added {added} bytes: {:.1} % of the file with them, +{:.1} % over the file without",
            100.0 * added as f64 / with as f64,
            100.0 * added as f64 / without as f64
        );
    }
    Ok(())
}
