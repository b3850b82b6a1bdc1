//! `leader-proc`: parses its arguments and runs a leader's brain ([`echelon_runtime::brain`]).
use clap::Parser;

fn main() -> std::process::ExitCode {
    let args = echelon_runtime::brain::LeaderArgs::parse();
    echelon_runtime::exit::report("leader-proc", echelon_runtime::brain::run_leader(args))
}
