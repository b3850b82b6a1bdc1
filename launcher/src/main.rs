//! `echelon`: parses its arguments and runs [`echelon_runtime::launcher`].
use clap::Parser;

fn main() -> std::process::ExitCode {
    let args = echelon_runtime::launcher::EchelonArgs::parse();
    echelon_runtime::exit::report("echelon", echelon_runtime::launcher::run(args))
}
