//! `cargo xtask train --algo covgs-il`: CoVGS-IL (thesis Ch. 6, Algorithm 4) on one `--data`
//! directory of demo videos per object of a category, the command line over
//! [`geotask_trainers::covgs::train_covgs_run`]. The graph run's settings are `train`'s own
//! (`RunArgs`, defaults [`geotask_trainers::run::RunConfig::new`]); Algorithm 4's are
//! [`CovgsArgs`], each default [`CovgsParams::default`]'s.

use geotask_trainers::covgs::{CovgsParams, CovgsRunConfig, CovgsRunReport, train_covgs_run};
use geotask_trainers::run::{Algo, RunConfig, RunDir};

use crate::output::Report;
use crate::train::Args;

/// The settings of `--algo covgs-il` (Algorithm 4's; the VGS-IL steps take `train`'s).
#[derive(clap::Args, Clone, Copy)]
pub struct CovgsArgs {
    /// CoVGS-IL: VGS-IL steps (windows of transitions) per round, N1.
    #[arg(long, default_value_t = CovgsParams::default().n1)]
    pub n1: usize,
    /// CoVGS-IL: similarity steps of T_sim per round, N2 (0: no similarity phase, the
    /// ablation: VGS-IL on the pooled demos).
    #[arg(long, default_value_t = CovgsParams::default().n2)]
    pub n2: usize,
    /// CoVGS-IL: the momentum beta of `theta <- beta theta + (1 - beta) theta_sim`, in (0, 1).
    #[arg(long, default_value_t = CovgsParams::default().momentum)]
    pub momentum: f64,
    /// CoVGS-IL: the similarity loss's weight, as T_sim's learning rate over --lr.
    #[arg(long, default_value_t = CovgsParams::default().sim_weight)]
    pub sim_weight: f64,
    /// CoVGS-IL: frame pairs of two different objects (at the same task phase) per
    /// similarity step.
    #[arg(long, default_value_t = CovgsParams::default().sim_batch)]
    pub sim_batch: usize,
}

impl CovgsArgs {
    /// The parameters, validated.
    pub fn params(&self) -> anyhow::Result<CovgsParams> {
        let p = CovgsParams {
            n1: self.n1,
            n2: self.n2,
            momentum: self.momentum,
            sim_weight: self.sim_weight,
            sim_batch: self.sim_batch,
        };
        p.validate()?;
        Ok(p)
    }
}

/// The JSON of a CoVGS-IL training (`train --algo covgs-il --json`).
pub fn report_json(out: &std::path::Path, report: &CovgsRunReport) -> serde_json::Value {
    serde_json::json!({
        "out": out,
        "algo": Algo::CovgsIl.name(),
        "objects": report.objects,
        "videos": report.videos,
        "cached": report.cached,
        "report": report.train,
    })
}

/// `train --algo covgs-il`: every `--data` argument is one object.
pub fn run(args: &Args, dir: &RunDir) -> anyhow::Result<Report> {
    let constraint = args
        .constraint
        .ok_or_else(|| anyhow::anyhow!("--algo covgs-il needs --constraint (pp, pl or ll)"))?;
    let run = args
        .run
        .apply(RunConfig::new(constraint, args.encoder), args.seed);
    let config = CovgsRunConfig::new(run, args.covgs.params()?);
    let report = train_covgs_run(&config, &args.data, dir, &args.train_options())?;
    let t = &report.train;
    let last = t.history.last();
    let human = format!(
        "trained {} by CoVGS-IL on {} objects ({} videos, {} from the features cache): {} epochs, {} VGS-IL steps, {} similarity steps in {} rounds, {:.1} s{}\n\
         final objective {:.4}, RSW {:.4}, top-1 weight {:.3}; similarity loss {:.4}, probe similarity {:.3}\nmodel: {}",
        args.encoder.name(),
        t.objects,
        report.videos.iter().sum::<usize>(),
        report.cached,
        t.epochs,
        t.steps,
        t.sim_steps,
        t.rounds,
        t.wall_secs,
        if t.stopped_early { " (early stop)" } else { "" },
        last.map_or(f64::NAN, |s| s.vgsil.objective),
        last.map_or(f64::NAN, |s| s.vgsil.rsw),
        last.map_or(f64::NAN, |s| s.vgsil.top1_weight),
        last.map_or(f64::NAN, |s| s.sim_loss),
        last.map_or(f64::NAN, |s| s.similarity),
        args.out.display()
    );
    Report::new(&report_json(&args.out, &report), human)
}
