//! `hddp model`: what the native model makes of a URDF.

use hddp::dynamics;
use hddp::model::JointKind;
use hddp::{LoadOptions, Model, Result};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// The URDF to load.
    #[arg(long, default_value = "models/coman.urdf")]
    urdf: PathBuf,
    /// Frames whose position to print (default: the CoMan task frames when present).
    #[arg(long, num_args = 1..)]
    frames: Vec<String>,
    /// Joints to lock, as NAME=VALUE.
    #[arg(long, num_args = 1.., value_parser = parse_lock)]
    lock: Vec<(String, f64)>,
}

fn parse_lock(s: &str) -> std::result::Result<(String, f64), String> {
    let (name, value) = s.split_once('=').ok_or("write JOINT=VALUE")?;
    Ok((name.to_string(), value.parse().map_err(|_| format!("'{value}' is not a number"))?))
}

pub fn run(args: &Args) -> Result<()> {
    let options = LoadOptions { locked: args.lock.clone(), ..LoadOptions::default() };
    let model = Model::from_urdf_file(&args.urdf, &options)?;
    let mut data = model.create_data();
    let q = vec![0.0; model.nq()];
    println!("robot {} from {}", model.name(), args.urdf.display());
    println!(
        "  nq = {}, nv = {}, moving mass = {:.4} kg, {} frames",
        model.nq(),
        model.nv(),
        model.moving_mass(),
        model.frames().len()
    );
    let g = dynamics::gravity_torques(&model, &mut data, &q)?.clone();
    println!("  {:<4} {:<22} {:>10} {:>14}", "idx", "joint", "effort", "gravity(q=0)");
    for (i, joint) in model.joints().iter().enumerate() {
        let unit = match joint.kind {
            JointKind::Revolute { .. } => "N m",
            JointKind::Prismatic { .. } => "N",
        };
        println!("  {:<4} {:<22} {:>6.1} {unit:<3} {:>+12.6} {unit}", i, joint.name, joint.limits.effort, g[i]);
    }
    let default_frames = ["l_wrist", "r_wrist", "torso"];
    let frames: Vec<&str> = if args.frames.is_empty() {
        default_frames.iter().copied().filter(|f| model.frame_id(f).is_ok()).collect()
    } else {
        args.frames.iter().map(String::as_str).collect()
    };
    for name in frames {
        let p = dynamics::frame_placement(&model, &mut data, &q, model.frame_id(name)?)?.translation;
        println!("  frame {name:<12} at q = 0: ({:+.4}, {:+.4}, {:+.4}) m", p.x, p.y, p.z);
    }
    Ok(())
}
