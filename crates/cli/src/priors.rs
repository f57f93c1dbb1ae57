//! `cargo xtask priors`: the graph priors of PP, PL and LL, derived from their groupings (5.4.1).

use crate::output::Report;
use anyhow::Context;
use geotask_geometry::{ConstraintKind, Grouping, derive};
use serde_json::{Map, Value, json};
use std::fmt::Write;

/// Arguments of `priors` (none beyond the global `--json`).
#[derive(clap::Args)]
pub struct Args {}

/// Derives and reports the three priors.
pub fn run(_args: Args) -> anyhow::Result<Report> {
    let mut doc = Map::new();
    let mut human = String::new();
    for kind in ConstraintKind::ALL {
        let d = derive(&Grouping::of(kind))
            .with_context(|| format!("deriving the {} prior", kind.short_name()))?;
        let [graph] = d.selected.as_slice() else {
            anyhow::bail!(
                "the {} derivation left {} graphs",
                kind.short_name(),
                d.selected.len()
            );
        };
        let edges = graph.edges();
        doc.insert(
            kind.short_name().into(),
            json!({ "candidates": d.candidates, "edges": edges }),
        );
        writeln!(
            human,
            "{}: {} connected candidates, {} permutation-invariant, prior edges {:?}",
            kind.short_name(),
            d.candidates,
            d.permutation_invariant.len(),
            edges
        )?;
    }
    Report::new(&Value::Object(doc), human)
}
