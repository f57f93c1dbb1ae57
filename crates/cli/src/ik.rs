//! `cargo xtask ik`: inverse kinematics of the Kinova Gen3 effector to a position and,
//! optionally, an orientation.

use crate::fk::{load_chain, parse_values};
use crate::output::Report;
use anyhow::Context;
use geotask_kinova::{IkConfig, IkTarget, rotation_from_values, rotation_rows};
use nalgebra::{Isometry3, Point3, Translation3};
use serde::Serialize;
use std::path::PathBuf;

/// Arguments of `ik`.
#[derive(clap::Args)]
pub struct Args {
    /// Target effector position in the base frame, metres: x,y,z.
    #[arg(long, allow_hyphen_values = true)]
    position: String,
    /// Target orientation: roll,pitch,yaw (rad, URDF convention), a quaternion w,x,y,z, or a
    /// row-major 3x3 matrix r00,r01,...,r22. Without it, any orientation is accepted.
    #[arg(long, allow_hyphen_values = true)]
    rotation: Option<String>,
    /// Start of the first attempt (radians, 7 values, within limits); otherwise random.
    #[arg(long, allow_hyphen_values = true)]
    initial: Option<String>,
    /// Seed of the random restarts.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Random restarts after the first attempt.
    #[arg(long, default_value_t = IkConfig::default().restarts)]
    restarts: usize,
    /// Use this URDF instead of the embedded Gen3 fixture.
    #[arg(long)]
    urdf: Option<PathBuf>,
}

#[derive(Serialize)]
struct Doc {
    converged: bool,
    q: Vec<f64>,
    position_error_m: f64,
    rotation_error_rad: f64,
    iterations: usize,
    attempts: usize,
    position: [f64; 3],
    rotation: [[f64; 3]; 3],
}

/// Solves and reports; a target the solver cannot reach is an error (exit non-zero).
pub fn run(args: Args) -> anyhow::Result<Report> {
    let chain = load_chain(args.urdf.as_ref())?;
    let position = parse_values(&args.position, "--position")?;
    let [x, y, z] = position[..] else {
        anyhow::bail!(
            "--position: expected 3 values x,y,z, got {}",
            position.len()
        );
    };
    let point = Point3::new(x, y, z);
    let target = match &args.rotation {
        None => IkTarget::Position(point),
        Some(text) => {
            let values = parse_values(text, "--rotation")?;
            let rotation = rotation_from_values(&values, "--rotation")?;
            IkTarget::Pose(Isometry3::from_parts(
                Translation3::from(point.coords),
                rotation,
            ))
        }
    };
    let initial = args
        .initial
        .as_deref()
        .map(|text| parse_values(text, "--initial"))
        .transpose()?;
    let config = IkConfig {
        restarts: args.restarts,
        seed: args.seed,
        ..IkConfig::default()
    };
    let solution = chain
        .inverse(&target, initial.as_deref(), &config)
        .context("inverse kinematics")?;
    anyhow::ensure!(
        solution.converged,
        "inverse kinematics did not converge in {} attempts: best {:.3e} m, {:.3e} rad from the target",
        solution.attempts,
        solution.position_error_m,
        solution.rotation_error_rad
    );
    let pose = chain.base_from_effector(&solution.q)?;
    let p = pose.translation.vector;
    let q_text: Vec<String> = solution.q.iter().map(|v| format!("{v:.6}")).collect();
    let human = format!(
        "q = {} rad\nreached ({:.6}, {:.6}, {:.6}) m; error {:.2e} m, {:.2e} rad; {} iterations, {} attempts",
        q_text.join(","),
        p.x,
        p.y,
        p.z,
        solution.position_error_m,
        solution.rotation_error_rad,
        solution.iterations,
        solution.attempts
    );
    let doc = Doc {
        converged: solution.converged,
        q: solution.q,
        position_error_m: solution.position_error_m,
        rotation_error_rad: solution.rotation_error_rad,
        iterations: solution.iterations,
        attempts: solution.attempts,
        position: [p.x, p.y, p.z],
        rotation: rotation_rows(&pose),
    };
    Report::new(&doc, human)
}
