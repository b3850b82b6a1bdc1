//! `follower-proc`: parses its arguments and runs a follower's brain ([`echelon_runtime::brain`]).
use clap::Parser;

fn main() -> std::process::ExitCode {
    let args = echelon_runtime::brain::FollowerArgs::parse();
    echelon_runtime::exit::report("follower-proc", echelon_runtime::brain::run_follower(args))
}
