//! `cargo xtask demo`: the main job on an embedded default; grows as the pipeline lands.
//! Its last stage is the thesis's main job: a human video in, the simulated Gen3 doing the
//! task out (`teach` on insertion's point-to-point constraint).

use crate::output::Report;
use anyhow::Context;
use geotask_geometry::{
    AdmissibleParams, AdmissibleSpace, Constraint, ConstraintKind, ImageSize, Task, coverage, prior,
};
use geotask_sim::generate::{GenRequest, generate};
use geotask_sim::task::{ObjectVariant, TaskName};
use geotask_sim::video::VideoKind;
use geotask_system::plot::write_curves;
use geotask_system::provider::ProviderKind;
use geotask_system::servo::{self, ServoConfig};
use serde_json::json;
use std::fmt::Write;

/// Arguments of `demo`.
#[derive(clap::Args)]
pub struct Args {
    /// Where the demo writes its files (demo set, preview, servo curves).
    #[arg(long, default_value = "out/demo")]
    pub out: std::path::PathBuf,
    /// Frames of the generated demonstration video.
    #[arg(long, default_value_t = 90)]
    pub frames: u32,
    /// Frames of the robot video the learned task function is evaluated on.
    #[arg(long, default_value_t = 40)]
    pub eval_frames: u32,
    /// Training epochs of the learning stage.
    #[arg(long, default_value_t = 6)]
    pub epochs: usize,
    /// Closed-loop trials of the learned stage (insertion, taught from one human video).
    #[arg(long, default_value_t = 4)]
    pub learned_trials: usize,
}

/// Runs every stage that exists on the embedded default scene.
pub fn run(args: Args) -> anyhow::Result<Report> {
    let mut human = String::new();
    writeln!(human, "== geometry ==")?;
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

    // Stage 2: a generated demonstration set (simulator -> MCAP), with its preview sheet.
    writeln!(human, "== demonstration (simulator -> MCAP) ==")?;
    let demo_dir = args.out.join("sorting-human");
    let preview = args.out.join("sorting-human-preview.png");
    let request = GenRequest {
        task: TaskName::Sorting,
        variant: ObjectVariant::A,
        kind: VideoKind::Human,
        videos: 1,
        frames: args.frames,
        variation: None,
        clutter: 1,
        seed: 0,
        out_dir: demo_dir.clone(),
        threads: crate::output::all_cores(),
        image_format: Default::default(),
        jpeg_quality: None,
    };
    let bar = indicatif::ProgressBar::new(u64::from(args.frames));
    let videos =
        generate(&request, Some(&preview), &|| bar.inc(1)).context("generating the demo set")?;
    bar.finish_and_clear();
    let inspection = geotask_dataset::Inspection::of(&videos[0].path, None, false)
        .with_context(|| format!("reading back {}", videos[0].path.display()))?;
    writeln!(
        human,
        "1 human sorting video, {} frames -> {} ({:.1} MB, reads back with {} topics); preview {}",
        videos[0].frames,
        videos[0].path.display(),
        videos[0].bytes as f64 / 1e6,
        inspection.topics.len(),
        preview.display()
    )?;

    // Stage 3: learn the sorting task from the human video (VGS-IL, deep-feature PP graph) and
    // evaluate the selection on a robot video of the same task (Table 5.1's protocol, small).
    writeln!(
        human,
        "== learning (VGS-IL on the human video, eval on a robot video) =="
    )?;
    let robot_dir = args.out.join("sorting-robot");
    let robot_request = GenRequest {
        kind: VideoKind::RobotRandom,
        frames: args.eval_frames,
        seed: 1,
        out_dir: robot_dir.clone(),
        ..request
    };
    let bar = indicatif::ProgressBar::new(u64::from(args.eval_frames));
    generate(&robot_request, None, &|| bar.inc(1)).context("generating the robot video")?;
    bar.finish_and_clear();
    let model_dir = args.out.join("model-sorting-pp");
    // The default run at the demo's small sizes, on the design card's ndarray backend.
    let mut config = geotask_trainers::run::RunConfig::new(
        ConstraintKind::PointToPoint,
        geotask_taskfn::EncoderKind::Deep,
    );
    config.training.epochs = args.epochs;
    config.training.patience = 8;
    config.features.max_keypoints = 30;
    config.features.max_segments = 16;
    let trained = crate::train::train(
        &config,
        std::slice::from_ref(&demo_dir),
        &model_dir,
        &geotask_trainers::run::TrainOptions {
            progress: true,
            device: geotask_taskfn::DeviceChoice::Ndarray,
            ..geotask_trainers::run::TrainOptions::default()
        },
    )
    .context("training")?;
    let overlay = args.out.join("overlay");
    let evaluated = geotask_eval::evaluate_run(
        &model_dir,
        std::slice::from_ref(&robot_dir),
        &geotask_eval::EvalOptions {
            device: geotask_taskfn::DeviceChoice::default(),
            cache: None,
            overlay: Some(geotask_eval::OverlayOptions {
                dir: overlay.clone(),
                every: 10,
            }),
        },
    )
    .context("evaluating")?;
    for o in evaluated.videos.iter().filter_map(|v| v.overlay.as_ref()) {
        eprintln!("overlay: {} frames in {}", o.frames, o.dir.display());
    }
    let pct = |v: Option<f64>| v.map_or_else(|| "n/a".to_owned(), |a| format!("{:.1}%", 100.0 * a));
    writeln!(
        human,
        "trained on {} ({} epochs, {:.1} s); on the robot video: Acc {}, ConAcc {}; overlays {}",
        demo_dir.display(),
        trained.train.epochs,
        trained.train.wall_secs,
        pct(evaluated.acc),
        evaluated
            .con_acc
            .map_or_else(|| "n/a".to_owned(), |c| format!("{c:.3}")),
        overlay.display()
    )?;

    // Stage 4: closed-loop servoing of the simulated Gen3 on oracle features.
    writeln!(human, "== servo (oracle features, uncalibrated VS) ==")?;
    let mut config = ServoConfig::new(TaskName::Hammering, ProviderKind::Oracle);
    config.trials = 1;
    let mut records = Vec::new();
    let servo = servo::run(
        &config,
        |v| {
            records.push(v.record.clone());
            Ok(())
        },
        |_| {},
    )
    .context("servo run")?;
    let curves = args.out.join("servo-hammering.png");
    write_curves(&records, &curves)?;
    let t = &servo.trials[0];
    writeln!(
        human,
        "hammering, 1 trial: {} in {} steps ({:.1} s at 30 Hz), final image error {:.1} px@580, 3D error {:.4} m / {:.3} rad; curves {}",
        if t.success { "success" } else { "FAILED" },
        t.steps,
        t.steps as f64 / 30.0,
        t.final_image_error_px,
        t.final_position_error_m,
        t.final_angle_error_rad,
        curves.display()
    )?;
    // Stage 5: the learned closed loop (Ch. 7): teach insertion's PP constraint from one
    // human video, then servo the Gen3 with the learned provider and the tracker.
    writeln!(
        human,
        "== the learned closed loop (a human video in, the robot doing the task out) =="
    )?;
    let taught = crate::teach::execute(&crate::teach::Args {
        task: TaskName::Insertion,
        out: Some(args.out.join("teach-insertion")),
        data: Vec::new(),
        model: Vec::new(),
        constraints: Some(vec![1]),
        demos: 1,
        demo_frames: 400,
        epochs: geotask_trainers::run::RunConfig::new(
            ConstraintKind::PointToPoint,
            geotask_taskfn::EncoderKind::Deep,
        )
        .training
        .epochs,
        trials: args.learned_trials,
        seed: 0,
        start: servo::StartProtocol::RowSpace,
        variation: None,
        no_lstt: false,
        log_trials: 1,
        image: Default::default(),
    })
    .context("teaching insertion")?;
    writeln!(
        human,
        "insertion (PP) taught from one 400-frame human video: {:.0}% of {} learned closed-loop trials; {}",
        100.0 * taught.success_rate,
        args.learned_trials,
        args.out.join("teach-insertion").display()
    )?;
    Report::new(
        &json!({
            "learned_loop": taught.json,
            "task_error": error,
            "constraints": priors,
            "kappa_table_4_4": kappa,
            "coverage_threshold": threshold,
            "demo_set": { "videos": videos, "preview": preview },
            "learning": { "train": crate::train::report_json(&model_dir, &trained), "eval": serde_json::to_value(&evaluated)?, "overlay": overlay },
            "servo": { "task": "hammering", "trial": t, "curves": curves },
        }),
        human,
    )
}
