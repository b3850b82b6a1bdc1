//! `echelon-bridge`: parses its arguments and runs [`echelon_bridge::run`].
use clap::Parser;

fn main() -> std::process::ExitCode {
    let args = echelon_bridge::BridgeArgs::parse();
    echelon_runtime::exit::report("echelon-bridge", echelon_bridge::run(args))
}
