//! `echelon-recorder`: records every topic of a swarm into one MCAP file until SIGINT/SIGTERM
//! (or `--duration-s`). Parses arguments and calls [`echelon_recorder::run_recorder`].
//!
//! Exit status: 0; 1 when the recording cannot start (the file cannot be created, the bus
//! fails); 2 for bad arguments; 5 when the file could not be written during the run (a full
//! disk): the recording stopped early, the recorder went on acknowledging the clock to the end.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use clap::Parser;
use echelon_bus::say;
use echelon_core::scenario::Scenario;
use echelon_recorder::{RecorderConfig, RecorderEvent, run_recorder_with};

/// Records every topic of an Echelon swarm into one MCAP file (Foxglove-readable).
#[derive(Debug, Parser)]
#[command(name = "echelon-recorder", version)]
struct Args {
    /// The swarm to record.
    #[arg(long)]
    swarm: String,
    /// The MCAP file to write. An existing file is never overwritten: the recording then goes to
    /// the first free `<name>-N.mcap` beside it (a recorder restarted with the same arguments
    /// keeps its predecessor's file).
    #[arg(long)]
    out: PathBuf,
    /// A scenario file, or a built-in scenario's name, to store in the recording.
    #[arg(long)]
    scenario: Option<String>,
    /// Acknowledge each drained clock frame on <swarm>/<NAME>/frame (lockstep flow control).
    #[arg(long, value_name = "NAME")]
    observer_name: Option<String>,
    /// Stop once the clock reaches this sim time, s (or the clock is silent after it).
    #[arg(long, value_name = "S")]
    duration_s: Option<f64>,
    /// The flight's length, s, as a launcher flies it (`echelon run` passes its duration): stored
    /// in the recording so that `echelon report` and `plot` end where the run's summary ends
    /// (the lockstep clock may run a few frames past it before the stop). Not a stop condition.
    #[arg(long, value_name = "S")]
    flight_duration_s: Option<f64>,
    /// The recorder's iceoryx2 node name.
    #[arg(long, default_value = "recorder")]
    node_name: String,
}

fn main() -> ExitCode {
    let code = run();
    // Lines its standard error could not take (a full disk under its log) are said last.
    echelon_bus::diagnostics::report_dropped();
    code
}

/// Writes `line` on standard output for a launcher (or test) reading it. A closed or full
/// standard output must not stop the recording: the line is best effort.
fn tell(line: &str) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{line}").and_then(|()| out.flush());
}

fn run() -> ExitCode {
    let args = Args::parse();
    let scenario = match args.scenario.as_deref().map(Scenario::load_or_builtin) {
        None => None,
        Some(Ok(s)) => Some(s.into_scenario()),
        Some(Err(e)) => {
            say!("echelon-recorder: {e}");
            return ExitCode::from(2);
        }
    };
    if let Some(d) = args.duration_s
        && !(d.is_finite() && d > 0.0)
    {
        say!("echelon-recorder: --duration-s must be a positive number of seconds, got {d}");
        return ExitCode::from(2);
    }
    if let Some(d) = args.flight_duration_s
        && !(d.is_finite() && d > 0.0)
    {
        say!("echelon-recorder: --flight-duration-s must be a positive number of seconds, got {d}");
        return ExitCode::from(2);
    }
    let stop = Arc::new(AtomicBool::new(false));
    echelon_bus::private_files();
    echelon_bus::prepare_signal_handling();
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        if let Err(e) = signal_hook::flag::register(sig, Arc::clone(&stop)) {
            say!("echelon-recorder: cannot handle signal {sig}: {e}");
            return ExitCode::FAILURE;
        }
    }
    let config = RecorderConfig {
        scenario,
        observer_name: args.observer_name,
        duration_s: args.duration_s,
        flight_duration_s: args.flight_duration_s,
        node_name: args.node_name,
        ..RecorderConfig::new(&args.swarm, free_path(&args.out))
    };
    let on_event = |event: RecorderEvent<'_>| match event {
        // One line on stdout once subscribed: launchers and tests start their clock after it.
        RecorderEvent::Ready { topics } => tell(&format!(
            "echelon-recorder: recording swarm {} into {} ({topics} topics)",
            config.swarm,
            config.out.display()
        )),
        // Once, on stdout for the launcher (`echelon run` prints when and why), and in the log.
        RecorderEvent::Stopped(s) => {
            say!(
                "echelon-recorder: {s}; {} is readable up to its last complete chunk; still \
                 acknowledging the clock, so the flight goes on",
                config.out.display()
            );
            tell(&s.line());
        }
    };
    match run_recorder_with(&config, &stop, on_event) {
        Ok(stats) => {
            let last = stats
                .last_frame
                .map_or_else(|| "-".to_string(), |f| f.to_string());
            match &stats.stopped {
                None => say!(
                    "echelon-recorder: {} messages on {} topics into {} ({}; last frame {last}, {} acknowledgements, {} rejected)",
                    stats.written.messages,
                    stats.topics,
                    config.out.display(),
                    stats.reason,
                    stats.acks,
                    stats.rejected,
                ),
                Some(s) => say!(
                    "echelon-recorder: {s}: {} holds what its complete chunks hold of {} messages on {} topics ({}; last frame {last}, {} acknowledgements, {} rejected)",
                    config.out.display(),
                    stats.written.messages,
                    stats.topics,
                    stats.reason,
                    stats.acks,
                    stats.rejected,
                ),
            }
            if stats.stopped.is_some() {
                // The flight went on, the recording did not: the launcher's code for it.
                ExitCode::from(5)
            } else {
                ExitCode::SUCCESS
            }
        }
        // Another recorder holds the observer name: refused, exit 3 (runtime/src/exit.rs).
        Err(echelon_recorder::RecordingError::Claim(e)) if e.is_held() => {
            say!("echelon-recorder: {e}");
            ExitCode::from(3)
        }
        Err(e) => {
            say!("echelon-recorder: {e}");
            ExitCode::FAILURE
        }
    }
}

/// `path` if it does not exist, else the first free `<stem>-N.<ext>` beside it.
fn free_path(path: &std::path::Path) -> PathBuf {
    if !path.exists() {
        return path.to_path_buf();
    }
    let stem = path
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("recording");
    let ext = path.extension().and_then(|s| s.to_str()).unwrap_or("mcap");
    (1..)
        .map(|n| path.with_file_name(format!("{stem}-{n}.{ext}")))
        .find(|p| !p.exists())
        .expect("a free name")
}
