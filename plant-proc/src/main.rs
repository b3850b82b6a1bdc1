//! `plant-proc`: parses its arguments and runs [`echelon_runtime::plant`].
use clap::Parser;

fn main() -> std::process::ExitCode {
    let args = echelon_runtime::plant::PlantArgs::parse();
    echelon_runtime::exit::report("plant-proc", echelon_runtime::plant::run(args))
}
