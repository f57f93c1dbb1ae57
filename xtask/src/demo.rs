//! `cargo xtask demo`: the main job on an embedded default; grows as the pipeline lands.

use crate::output::Report;
use anyhow::Context;
use geotask_geometry::{
    AdmissibleParams, AdmissibleSpace, Constraint, ConstraintKind, ImageSize, Task, coverage, prior,
};
use serde_json::json;
use std::fmt::Write;

/// Arguments of `demo`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs every stage that exists on the embedded default scene.
pub fn run(_args: Args) -> anyhow::Result<Report> {
    let mut human = String::new();
    // The embedded default: a hammering frame at 640x480 — the hammer face and nail head in
    // pixels, the hammer-face edge and the nail shaft as segments.
    let size = ImageSize::new(640, 480)?;
    let n = |u: f64, v: f64| size.normalise(u, v);
    let face = n(300.0, 200.0)?;
    let nail = n(340.0, 230.0)?;
    let face_edge = [n(290.0, 180.0)?, n(300.0, 230.0)?];
    let shaft = [n(340.0, 230.0)?, n(342.0, 300.0)?];
    let task = Task::new(vec![
        Constraint::Pp { a: face, b: nail },
        Constraint::Ll {
            first: face_edge,
            second: shaft,
        },
    ]);
    let error = task.error().context("hammering task error")?;
    writeln!(
        human,
        "hammering task (PP + LL, {} rows): error = {error:.4?}",
        task.dim()
    )?;

    let mut priors = serde_json::Map::new();
    for kind in ConstraintKind::ALL {
        let edges = prior(kind)?.edges();
        let space = AdmissibleSpace::build(kind, 60, 64, &AdmissibleParams::default());
        writeln!(
            human,
            "{}: dim {}, prior edges {edges:?}, {} instances at 60 keypoints / 64 segments",
            kind.short_name(),
            kind.dim(),
            space.len()
        )?;
        priors.insert(
            kind.short_name().into(),
            json!({ "dim": kind.dim(), "edges": edges, "instances": space.len() }),
        );
    }

    let kappa = coverage::AgreementMatrix::new(2, vec![299, 12, 32, 50])?.kappa()?;
    let threshold = coverage::coverage_threshold(0.819, 393, 0.05)?;
    writeln!(
        human,
        "Chapter 4: kappa(Table 4.4) = {kappa:.3}, coverage threshold for 81.9% of 393 = {:?}",
        threshold
    )?;
    Report::new(
        &json!({
            "task_error": error,
            "constraints": priors,
            "kappa_table_4_4": kappa,
            "coverage_threshold": threshold,
        }),
        human,
    )
}
