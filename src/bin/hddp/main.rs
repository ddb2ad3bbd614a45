//! `hddp`: the command line of the toolchain (`hddp --help`).

mod model_info;
mod output;
mod reproduce;
mod robot_cmds;
mod solve;
mod view;

use clap::{Parser, Subcommand};
use std::ffi::OsString;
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
    CheckDerivatives(robot_cmds::CheckArgs),
    /// Reproduce the paper's section V on CoMan: Table I (HDDP vs dense POC), Table II (weighted costs), scaling.
    Reproduce(reproduce::Args),
    /// Evaluate a generated robot's step and Jacobians at one state; prints JSON (rows of fx are dx'_r/dx).
    Eval(robot_cmds::EvalArgs),
    /// Solve a problem described in a TOML file (robot, horizon, tasks, settings); --out writes the trajectory, gains and log as JSON.
    Solve(solve::Args),
    /// Write a self-contained HTML page that animates a solution (written by solve --out) in 3D, beside its costs, torques and velocities.
    View(view::Args),
}

/// Splits every argument that is a comma-separated list of numbers starting with a minus sign
/// (`-0.1,0.2`) into its numbers. clap reads a token that starts with `-` as a flag unless the
/// whole token is one number, so `--q -0.1,0.2` would fail; its numbers, as separate tokens,
/// are accepted by every numeric flag (they all allow negative numbers).
fn split_negative_lists(args: impl IntoIterator<Item = OsString>) -> Vec<OsString> {
    let mut out = Vec::new();
    for arg in args {
        match arg.to_str() {
            Some(s)
                if s.starts_with('-') && s.contains(',') && s.split(',').all(|p| p.trim().parse::<f64>().is_ok()) =>
            {
                out.extend(s.split(',').map(|p| OsString::from(p.trim())));
            }
            _ => out.push(arg),
        }
    }
    out
}

/// Exit status of a command whose standard output was closed (128 + SIGPIPE, as a shell
/// reports a Unix tool stopped by a broken pipe).
const BROKEN_PIPE_EXIT: i32 = 141;

/// A closed standard output (`hddp solve P.toml | head -1`) ends the command quietly, as Unix
/// tools do, instead of with a panic's backtrace: Rust ignores SIGPIPE, so `println!` panics on
/// a broken pipe.
fn quiet_on_broken_pipe() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let payload = info.payload();
        let message =
            payload.downcast_ref::<String>().map(String::as_str).or_else(|| payload.downcast_ref::<&str>().copied());
        if message.is_some_and(|m| m.starts_with("failed printing to stdout") && m.contains("Broken pipe")) {
            std::process::exit(BROKEN_PIPE_EXIT);
        }
        default(info)
    }));
}

fn main() -> ExitCode {
    quiet_on_broken_pipe();
    let cli = Cli::parse_from(split_negative_lists(std::env::args_os()));
    let result = match cli.command {
        Command::Model(args) => model_info::run(&args),
        Command::Robots => robot_cmds::robots(),
        Command::CheckDerivatives(args) => robot_cmds::check_derivatives(&args),
        Command::Eval(args) => robot_cmds::eval(&args),
        Command::Reproduce(args) => reproduce::run(&args),
        Command::Solve(args) => solve::run(&args),
        Command::View(args) => view::run(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::split_negative_lists;

    #[test]
    fn only_lists_of_numbers_that_start_with_a_minus_sign_are_split() {
        let args = ["hddp", "eval", "--q", "-0.1,0.2,-3e-2", "--v=-1,2", "--u", "0,1", "-x,1", "--flag"];
        let split: Vec<String> =
            split_negative_lists(args.iter().map(Into::into)).into_iter().map(|s| s.into_string().unwrap()).collect();
        assert_eq!(split, ["hddp", "eval", "--q", "-0.1", "0.2", "-3e-2", "--v=-1,2", "--u", "0,1", "-x,1", "--flag"]);
    }
}
