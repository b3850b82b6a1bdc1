//! `echelon-foxglove`: a live Foxglove WebSocket server for a running swarm until SIGINT/SIGTERM.
//! Parses arguments and calls [`echelon_foxglove::run_server`].
//!
//! Its standard output holds one line once it listens (`echelon-foxglove: serving swarm S on
//! ws://ADDR (N topics)`), for a launcher or test; its counts go to standard error at the end.
//!
//! Exit status: 0; 1 when it cannot serve (an unknown swarm, an address it cannot listen on, the
//! bus fails); 2 for bad arguments; 3 when `--observer`'s name is held by another process.

use std::io::Write;
use std::net::SocketAddr;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use clap::Parser;
use echelon_bus::say;
use echelon_core::scenario::Scenario;
use echelon_foxglove::{DEFAULT_LISTEN, OBSERVER_NAME, ServerConfig, ServerError, run_server};

/// Serves a running Echelon swarm live to Foxglove over WebSocket (open ws://ADDR in Foxglove).
#[derive(Debug, Parser)]
#[command(name = "echelon-foxglove", version)]
struct Args {
    /// The swarm to serve.
    #[arg(long)]
    swarm: String,
    /// The address to listen on, HOST:PORT (port 0: any free port, printed).
    #[arg(long, default_value = DEFAULT_LISTEN)]
    listen: String,
    /// Join the lockstep barrier as an observer (acknowledge each clock frame on
    /// <swarm>/<NAME>/frame, holding the claim recorder.<NAME>); the clock must be told to wait
    /// for NAME (`echelon run --observer NAME`). Without it the server never slows the flight.
    #[arg(long, value_name = "NAME", num_args = 0..=1, default_missing_value = OBSERVER_NAME)]
    observer: Option<String>,
    /// The queue between the bus and the WebSocket side, samples (full: dropped and counted).
    #[arg(long, default_value_t = 65_536)]
    queue: usize,
    /// The SDK's backlog per client, messages (full: the oldest is dropped).
    #[arg(long, default_value_t = 16_384)]
    backlog: usize,
    /// The swarm's scenario (a file, or a built-in scenario's name): the scene's formation links
    /// and the leader's path ahead come from it (without it, the scene has neither).
    #[arg(long, value_name = "FILE|NAME")]
    scenario: Option<String>,
}

fn main() -> ExitCode {
    let code = run();
    echelon_bus::diagnostics::report_dropped();
    code
}

/// Writes `line` on standard output (best effort).
fn tell(line: &str) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{line}").and_then(|()| out.flush());
}

fn run() -> ExitCode {
    let args = Args::parse();
    let listen: SocketAddr = match args.listen.parse() {
        Ok(a) => a,
        Err(e) => {
            say!(
                "echelon-foxglove: --listen {:?}: not an address HOST:PORT such as {DEFAULT_LISTEN} ({e})",
                args.listen
            );
            return ExitCode::from(2);
        }
    };
    if let Err(e) = echelon_core::names::validate_name(&args.swarm) {
        say!("echelon-foxglove: --swarm {:?}: {e}", args.swarm);
        return ExitCode::from(2);
    }
    if let Some(o) = &args.observer
        && let Err(e) = echelon_core::names::validate_name(o)
    {
        say!("echelon-foxglove: --observer {o:?}: {e}");
        return ExitCode::from(2);
    }
    for (flag, v) in [("--queue", args.queue), ("--backlog", args.backlog)] {
        if v == 0 {
            say!("echelon-foxglove: {flag} must be at least 1, got 0");
            return ExitCode::from(2);
        }
    }
    let scenario = match args.scenario.as_deref().map(Scenario::load_or_builtin) {
        None => None,
        Some(Ok(s)) => Some(s.into_scenario()),
        Some(Err(e)) => {
            say!("echelon-foxglove: --scenario: {e}");
            return ExitCode::from(2);
        }
    };
    let stop = Arc::new(AtomicBool::new(false));
    echelon_bus::private_files();
    echelon_bus::prepare_signal_handling();
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        if let Err(e) = signal_hook::flag::register(sig, Arc::clone(&stop)) {
            say!("echelon-foxglove: cannot handle signal {sig}: {e}");
            return ExitCode::FAILURE;
        }
    }
    let config = ServerConfig {
        observer: args.observer,
        queue: args.queue,
        backlog: args.backlog,
        ..ServerConfig::new(&args.swarm, listen)
    };
    let scene = echelon_foxglove::scene::default_scene(scenario.as_ref());
    let result = run_server(&config, &stop, scene, |ready| {
        tell(&format!(
            "echelon-foxglove: serving swarm {} on ws://{} ({} topics)",
            config.swarm, ready.addr, ready.topics
        ));
    });
    match result {
        Ok(stats) => {
            say!("echelon-foxglove: {stats}");
            for (client, subs) in &stats.subscriptions {
                say!("echelon-foxglove: client {client}: {subs} subscriptions");
            }
            ExitCode::SUCCESS
        }
        Err(ServerError::Claim(e)) if e.is_held() => {
            say!("echelon-foxglove: {}", ServerError::Claim(e));
            ExitCode::from(3)
        }
        Err(e) => {
            say!("echelon-foxglove: {e}");
            ExitCode::FAILURE
        }
    }
}
