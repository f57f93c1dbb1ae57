//! `cargo xtask fk`: forward kinematics (and optionally the Jacobian) of the Kinova Gen3 for
//! one configuration or a file of configurations.

use crate::output::Report;
use anyhow::Context;
use geotask_kinova::{Chain, ChainSpec, gen3, rotation_rows};
use serde::Serialize;
use std::fmt::Write;
use std::path::PathBuf;

/// Arguments of `fk`.
#[derive(clap::Args)]
#[command(group(clap::ArgGroup::new("input").required(true).args(["q", "q_file"])))]
pub struct Args {
    /// Joint positions in radians, comma-separated: q1,q2,q3,q4,q5,q6,q7.
    #[arg(long, allow_hyphen_values = true)]
    q: Option<String>,
    /// A file with one comma-separated configuration per line (blank lines and lines
    /// starting with `#` are skipped).
    #[arg(long)]
    q_file: Option<PathBuf>,
    /// Also report the 6x7 geometric Jacobian (base frame; rows vx, vy, vz, wx, wy, wz).
    #[arg(long)]
    jacobian: bool,
    /// Use this URDF instead of the embedded Gen3 fixture (chain base_link -> EndEffector_Link, 7 joints).
    #[arg(long)]
    urdf: Option<PathBuf>,
}

/// One configuration's result.
#[derive(Serialize)]
struct Pose {
    position: [f64; 3],
    rotation: [[f64; 3]; 3],
    #[serde(skip_serializing_if = "Option::is_none")]
    jacobian: Option<Vec<Vec<f64>>>,
    /// Joints of the configuration outside their position limits (empty when within).
    outside_limits: Vec<OutsideLimit>,
}

/// One joint beyond its position limits. FK of such a configuration is still computed (it is
/// well defined, and a recorded trajectory that overshot is worth analysing), but flagged in
/// the JSON and warned about on stderr: no arm can be commanded there.
#[derive(Serialize)]
struct OutsideLimit {
    joint: String,
    index: usize,
    q_rad: f64,
    lower_rad: f64,
    upper_rad: f64,
}

#[derive(Serialize)]
struct Doc {
    poses: Vec<Pose>,
}

/// Parses `a,b,c` into numbers; `what` names the input in errors.
pub fn parse_values(text: &str, what: &str) -> anyhow::Result<Vec<f64>> {
    text.split(',')
        .enumerate()
        .map(|(i, item)| {
            item.trim().parse::<f64>().with_context(|| {
                format!(
                    "{what}: value {} ({:?}) is not a number",
                    i + 1,
                    item.trim()
                )
            })
        })
        .collect()
}

/// Loads the chain: the embedded Gen3, or `--urdf`.
pub fn load_chain(urdf: Option<&PathBuf>) -> anyhow::Result<Chain> {
    Ok(match urdf {
        None => gen3()?,
        Some(path) => Chain::from_urdf_file(path, &ChainSpec::gen3())?,
    })
}

/// Runs FK for every configuration.
pub fn run(args: Args) -> anyhow::Result<Report> {
    let chain = load_chain(args.urdf.as_ref())?;
    let configurations: Vec<(String, Vec<f64>)> = match (&args.q, &args.q_file) {
        (Some(q), _) => vec![("--q".to_owned(), parse_values(q, "--q")?)],
        (None, Some(path)) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            let mut out = Vec::new();
            for (n, line) in text.lines().enumerate() {
                let line = line.trim();
                if line.is_empty() || line.starts_with('#') {
                    continue;
                }
                let label = format!("{} line {}", path.display(), n + 1);
                out.push((label.clone(), parse_values(line, &label)?));
            }
            anyhow::ensure!(!out.is_empty(), "{}: no configurations", path.display());
            out
        }
        (None, None) => anyhow::bail!("give --q or --q-file"),
    };
    let mut poses = Vec::with_capacity(configurations.len());
    let mut human = String::new();
    for (label, q) in &configurations {
        let pose = chain.base_from_effector(q).with_context(|| label.clone())?;
        let p = pose.translation.vector;
        let jacobian = if args.jacobian {
            let j = chain.jacobian(q).with_context(|| label.clone())?;
            Some(
                (0..6)
                    .map(|r| j.row(r).iter().copied().collect())
                    .collect::<Vec<Vec<f64>>>(),
            )
        } else {
            None
        };
        let outside_limits: Vec<OutsideLimit> = chain
            .joints()
            .iter()
            .zip(q)
            .enumerate()
            .filter(|(_, (j, v))| **v < j.lower || **v > j.upper)
            .map(|(index, (j, &v))| OutsideLimit {
                joint: j.name.clone(),
                index,
                q_rad: v,
                lower_rad: j.lower,
                upper_rad: j.upper,
            })
            .collect();
        for o in &outside_limits {
            let line = format!(
                "warning: {label}: joint {} ({}) = {:.6} rad is outside its limits [{:.6}, {:.6}]",
                o.index + 1,
                o.joint,
                o.q_rad,
                o.lower_rad,
                o.upper_rad
            );
            // On stderr in both modes (stdout is the one JSON document with --json).
            eprintln!("{line}");
        }
        let (roll, pitch, yaw) = pose.rotation.euler_angles();
        writeln!(
            human,
            "effector at ({:.6}, {:.6}, {:.6}) m, rpy ({:.6}, {:.6}, {:.6}) rad",
            p.x, p.y, p.z, roll, pitch, yaw
        )?;
        if let Some(rows) = &jacobian {
            for (name, row) in ["vx", "vy", "vz", "wx", "wy", "wz"].iter().zip(rows) {
                let cells: Vec<String> = row.iter().map(|v| format!("{v:9.5}")).collect();
                writeln!(human, "  J {name}: {}", cells.join(" "))?;
            }
        }
        poses.push(Pose {
            position: [p.x, p.y, p.z],
            rotation: rotation_rows(&pose),
            jacobian,
            outside_limits,
        });
    }
    Report::new(&Doc { poses }, human)
}
