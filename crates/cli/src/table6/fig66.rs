//! `table6 --fig66`: the analogue of the thesis's Fig. 6.6 (PP) and Fig. 6.7 (LL) — the first
//! component of the softmax-weighted task embedding `z~ = sum_j g_j z_j` (eq. 6.6) over 16
//! successive frames of hammers A-D, for the CoVGS-IL model trained on A, B, C and for a
//! random selector (the same network untrained, from the run's seed), as a PNG with one
//! panel each (`geotask_system::plot::write_panels`) and the values as JSON.

use std::path::{Path, PathBuf};

use anyhow::Context;
use geotask_sim::task::ObjectVariant;
use geotask_sim::video::VideoKind;
use geotask_taskfn::TaskFunction;
use geotask_trainers::covgs::task_embedding;
use geotask_trainers::run::RunDir;
use geotask_trainers::video::{load_video, video_sources};
use serde_json::json;

use super::cell::{Model, Stages};
use super::layout::{Row, letter};

/// Successive frames plotted (the thesis's 16 time steps).
pub const FIG66_FRAMES: usize = 16;

/// The hammers plotted.
const HAMMERS: [ObjectVariant; 4] = [
    ObjectVariant::A,
    ObjectVariant::B,
    ObjectVariant::C,
    ObjectVariant::D,
];

/// `z~_1` per frame of the first [`FIG66_FRAMES`] frames of `video` under `function`
/// (`None` for a frame without instances).
fn first_component(
    function: &TaskFunction,
    video: &Path,
    run: &RunDir,
) -> anyhow::Result<Vec<Option<f64>>> {
    let settings = run.load_config()?.features;
    let (path, cache) = video_sources(&[video.to_path_buf()], None)?
        .into_iter()
        .next()
        .with_context(|| format!("{} holds no video", video.display()))?;
    let loaded = load_video(&path, &settings, &cache)?;
    loaded
        .demo
        .frames
        .iter()
        .take(FIG66_FRAMES)
        .map(|frame| {
            let ranking = function.rank(frame)?;
            Ok(task_embedding(&ranking).first().copied())
        })
        .collect()
}

/// Draws the figure of `row` into `<out>/fig66-<row>.png` (and `.json`) from the row's
/// CoVGS-IL run and the first robot evaluation video of each hammer; returns its record.
pub(super) fn figure(stages: &Stages<'_>, row: Row) -> anyhow::Result<serde_json::Value> {
    let run_dir = stages.run_dir(row, Model::Covgs);
    let run = RunDir::new(&run_dir);
    anyhow::ensure!(
        run.has_model(),
        "--fig66: {} holds no trained CoVGS-IL run",
        run_dir.display()
    );
    let device = stages.args.device;
    let learned = TaskFunction::load(&run_dir, device)
        .with_context(|| format!("loading {}", run_dir.display()))?;
    let seed = run.load_config()?.training.seed;
    let random = TaskFunction::new(learned.config().clone(), seed, device.device())?;
    let mut videos: Vec<PathBuf> = Vec::new();
    let mut series = [Vec::new(), Vec::new()];
    for o in HAMMERS {
        let dir = stages.videos_of(o, VideoKind::RobotRandom)?;
        for (k, function) in [&learned, &random].into_iter().enumerate() {
            series[k].push((
                format!("hammer {}", letter(o)),
                first_component(function, &dir, &run)?,
            ));
        }
        videos.push(dir);
    }
    let thesis_fig = match row {
        Row::Pp => "6.6",
        Row::Ll => "6.7",
    };
    let [learned_series, random_series] = series;
    let panels = [
        geotask_system::plot::Panel {
            title: format!(
                "Fig. {thesis_fig} analogue (hammering-{}): CoVGS-IL trained on A, B, C",
                row.name().to_uppercase()
            ),
            x_label: "frame t".to_owned(),
            y_label: "first component of z~_t".to_owned(),
            series: learned_series.clone(),
            zero: false,
        },
        geotask_system::plot::Panel {
            title: format!("random selector (the same network untrained, seed {seed})"),
            x_label: "frame t".to_owned(),
            y_label: "first component of z~_t".to_owned(),
            series: random_series.clone(),
            zero: false,
        },
    ];
    let png = stages.args.out.join(format!("fig66-{}.png", row.name()));
    let ranges = geotask_system::plot::write_panels(&panels, &png)
        .with_context(|| format!("writing {}", png.display()))?;
    let spread = |s: &[(String, Vec<Option<f64>>)]| spread_across_hammers(s);
    let record = json!({
        "row": row.name(),
        "thesis_figure": thesis_fig,
        "png": png,
        "run": run_dir,
        "seed": seed,
        "frames": FIG66_FRAMES,
        "videos": videos,
        "learned": learned_series.iter().map(|(n, v)| json!({"hammer": n, "z1": v})).collect::<Vec<_>>(),
        "random": random_series.iter().map(|(n, v)| json!({"hammer": n, "z1": v})).collect::<Vec<_>>(),
        "learned_spread": spread(&learned_series),
        "random_spread": spread(&random_series),
        "ranges": ranges.iter().map(|r| [r.min, r.max]).collect::<Vec<_>>(),
    });
    let path = png.with_extension("json");
    geotask_atomic::write(&path, &serde_json::to_vec_pretty(&record)?)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(record)
}

/// How far apart the hammers' curves lie: the mean over frames of the sd of `z~_1` across
/// the hammers, absolute and over the mean `|z~_1|` (the figure's claim: small for the
/// learned selector, against the random one's).
fn spread_across_hammers(series: &[(String, Vec<Option<f64>>)]) -> serde_json::Value {
    let frames = series.iter().map(|(_, v)| v.len()).min().unwrap_or(0);
    let (mut sds, mut mags) = (Vec::new(), Vec::new());
    for t in 0..frames {
        let values: Vec<f64> = series.iter().filter_map(|(_, v)| v[t]).collect();
        if values.len() == series.len() && !values.is_empty() {
            sds.push(crate::table3::mean_sd(&values).1);
            mags.extend(values.iter().map(|v| v.abs()));
        }
    }
    if sds.is_empty() {
        return json!(null);
    }
    let sd = sds.iter().sum::<f64>() / sds.len() as f64;
    let mag = mags.iter().sum::<f64>() / mags.len() as f64;
    json!({ "sd": sd, "relative": sd / mag.max(1e-12) })
}
