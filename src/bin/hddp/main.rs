//! `hddp`: the command line of the toolchain (`hddp --help`).

mod generated_cmds;
mod model_info;
mod output;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "hddp", version, about = "Prioritized optimal control by Hierarchical DDP")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Load a URDF and print its dimensions, gravity torques and frame positions at q = 0.
    Model(model_info::Args),
    /// List the generated robots compiled into this build: joints, time step, task frames.
    Robots,
    /// Check a generated robot's functions against the native model and finite differences.
    CheckDerivatives(generated_cmds::CheckArgs),
    /// Evaluate a generated robot's step and Jacobians at one state; prints JSON (rows of fx are dx'_r/dx).
    Eval(generated_cmds::EvalArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Model(args) => model_info::run(&args),
        Command::Robots => generated_cmds::robots(),
        Command::CheckDerivatives(args) => generated_cmds::check_derivatives(&args),
        Command::Eval(args) => generated_cmds::eval(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
