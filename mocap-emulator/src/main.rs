//! `mocap-emulator`: parses its arguments and runs [`echelon_runtime::mocap`].
use clap::Parser;

fn main() -> std::process::ExitCode {
    let args = echelon_runtime::mocap::MocapArgs::parse();
    echelon_runtime::exit::report("mocap-emulator", echelon_runtime::mocap::run(args))
}
