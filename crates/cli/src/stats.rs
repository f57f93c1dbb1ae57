//! `cargo xtask stats`: the Chapter 4 statistics (Cohen's kappa, the coverage threshold).

use crate::output::Report;
use anyhow::{Context, bail};
use geotask_geometry::coverage::{AgreementMatrix, coverage_threshold};
use serde_json::json;

/// The statistics subcommands.
#[derive(clap::Subcommand)]
pub enum Command {
    /// Cohen's kappa of an agreement matrix given row-major (2x2 by default: A B C D).
    Kappa {
        /// The counts, row-major: `[[A, B], [C, D]]` for the default 2x2.
        #[arg(required = true, num_args = 1..)]
        counts: Vec<u64>,
        /// Number of categories k (the matrix is k x k).
        #[arg(long, default_value_t = 2)]
        size: usize,
    },
    /// The largest coverage tau (0.1% grid) that an observed rate exceeds with p < alpha.
    Coverage {
        /// The observed coverage rate, a fraction (e.g. 0.819).
        #[arg(long)]
        rate: f64,
        /// The sample size.
        #[arg(long)]
        n: u64,
        /// The significance level.
        #[arg(long, default_value_t = 0.05)]
        alpha: f64,
    },
}

/// Runs a statistics subcommand.
pub fn run(cmd: Command) -> anyhow::Result<Report> {
    match cmd {
        Command::Kappa { counts, size } => {
            if counts.len() != size * size {
                bail!(
                    "kappa: {} counts given for a {size}x{size} matrix (expected {})",
                    counts.len(),
                    size * size
                );
            }
            let kappa = AgreementMatrix::new(size, counts)
                .and_then(|m| m.kappa())
                .context("kappa")?;
            Report::new(
                &json!({ "kappa": kappa }),
                format!("Cohen's kappa = {kappa:.4}"),
            )
        }
        Command::Coverage { rate, n, alpha } => {
            let threshold = coverage_threshold(rate, n, alpha).context("coverage")?;
            let human = match threshold {
                Some(t) => format!(
                    "coverage threshold: {:.1}% (largest tau on a 0.1% grid with one-tailed p < {alpha} for rate {:.1}% of {n})",
                    100.0 * t,
                    100.0 * rate
                ),
                None => format!(
                    "no tau on the 0.1% grid has p < {alpha} for rate {:.1}% of {n}",
                    100.0 * rate
                ),
            };
            Report::new(&json!({ "threshold": threshold }), human)
        }
    }
}
