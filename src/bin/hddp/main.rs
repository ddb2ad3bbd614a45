//! `hddp`: the command line of the toolchain (`hddp --help`).

mod generated_cmds;
mod model_info;
mod output;
mod reproduce;
mod problem_file;
mod solve;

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
    /// Reproduce the paper's section V on CoMan: Table I (HDDP vs dense POC), Table II (weighted costs), scaling.
    Reproduce(reproduce::Args),
    /// Evaluate a generated robot's step and Jacobians at one state; prints JSON (rows of fx are dx'_r/dx).
    Eval(generated_cmds::EvalArgs),
    /// Solve a problem described in a TOML file (robot, horizon, tasks, settings); --out writes the trajectory, gains and log as JSON.
    Solve(solve::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Model(args) => model_info::run(&args),
        Command::Robots => generated_cmds::robots(),
        Command::CheckDerivatives(args) => generated_cmds::check_derivatives(&args),
        Command::Eval(args) => generated_cmds::eval(&args),
        Command::Reproduce(args) => reproduce::run(&args),
        Command::Solve(args) => solve::run(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
