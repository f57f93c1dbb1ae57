//! `table6`'s stages: the videos (human demos, evaluation videos per hammer and kind), the
//! trained runs (VGS-IL per hammer and on the pooled category, CoVGS-IL on the category:
//! reused when finished with this table's settings, resumed from their last checkpoint
//! otherwise) and the cells (evaluated, or read back from `<out>/cells/`).

use std::path::{Path, PathBuf};

use anyhow::Context;
use geotask_sim::generate::GenRequest;
use geotask_sim::task::{ObjectVariant, TaskName};
use geotask_sim::video::VideoKind;
use geotask_taskfn::EncoderKind;
use geotask_trainers::covgs::{CovgsParams, CovgsRunConfig, train_covgs_run};
use geotask_trainers::run::{RunConfig, RunDir, TrainOptions};
use serde_json::json;

use super::Args;
use super::layout::{CATEGORY, Method, Row, TableId, Thesis, letter, thesis_of};

/// A trained model a cell uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Model {
    /// VGS-IL on one hammer's human demos.
    Single(ObjectVariant),
    /// VGS-IL on the pooled demos of [`CATEGORY`] (the ablation).
    Pooled,
    /// CoVGS-IL on [`CATEGORY`].
    Covgs,
}

impl Model {
    /// The run's folder name under `<out>/runs/<row>/`.
    pub(super) fn name(self) -> String {
        let category = CATEGORY.map(letter).concat();
        match self {
            Model::Single(o) => format!("vgsil-{}", letter(o)),
            Model::Pooled => format!("vgsil-{category}"),
            Model::Covgs => format!("covgs-{category}"),
        }
    }

    /// The hammers whose demos it trains on.
    fn objects(self) -> Vec<ObjectVariant> {
        match self {
            Model::Single(o) => vec![o],
            Model::Pooled | Model::Covgs => CATEGORY.to_vec(),
        }
    }

    /// The model of a learned cell (`None`: hand-tracking trains nothing).
    pub(super) fn of(table: TableId, method: Method, o: ObjectVariant) -> Option<Self> {
        match method {
            Method::CovgsIl => Some(Model::Covgs),
            Method::VgsIl if table.single() => Some(Model::Single(o)),
            Method::VgsIl => Some(Model::Pooled),
            Method::HandTracking => None,
        }
    }
}

/// Mean and sd of the defined values of a column (`None` without any).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub(super) struct MeanSd {
    pub(super) mean: f64,
    pub(super) sd: f64,
    /// Videos with a value.
    pub(super) n: usize,
}

impl MeanSd {
    fn of(values: impl Iterator<Item = Option<f64>>) -> Option<Self> {
        let v: Vec<f64> = values.flatten().collect();
        (!v.is_empty()).then(|| {
            let (mean, sd) = crate::table3::mean_sd(&v);
            Self {
                mean,
                sd,
                n: v.len(),
            }
        })
    }
}

/// One evaluation video's figures.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub(super) struct VideoFigures {
    pub(super) file: String,
    pub(super) acc: Option<f64>,
    pub(super) con_acc: Option<f64>,
}

/// A cell's result (also its file `<out>/cells/<id>.json`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub(super) struct CellOut {
    pub(super) id: String,
    pub(super) table: String,
    pub(super) row: String,
    pub(super) hammer: String,
    pub(super) method: String,
    /// Acc over the videos (fraction, mean +/- sample sd).
    pub(super) acc: Option<MeanSd>,
    /// ConAcc over the videos where it is defined.
    pub(super) con_acc: Option<MeanSd>,
    pub(super) videos: Vec<VideoFigures>,
    /// The thesis's figure beside it (VGS-IL has none).
    pub(super) thesis: Option<Thesis>,
    pub(super) model: Option<PathBuf>,
    pub(super) data: PathBuf,
    /// The first evaluation video's ranking overlays (learned cells).
    pub(super) overlay: Option<PathBuf>,
    /// What decides the cell (a stored cell of another key is evaluated again).
    pub(super) key: serde_json::Value,
    /// Whether it was read back from an earlier run.
    #[serde(default, skip_deserializing)]
    pub(super) reused: bool,
}

impl CellOut {
    /// The thesis's figure, as printed (`-`: none).
    pub(super) fn thesis_text(&self) -> String {
        self.thesis
            .map_or_else(|| "-".to_owned(), |t| t.to_string())
    }

    /// The cell as printed: `Acc±sd% ConAcc±sd`.
    pub(super) fn figure(&self) -> String {
        let acc = self.acc.map_or("n/a".to_owned(), |a| {
            format!("{:.1}±{:.1}%", 100.0 * a.mean, 100.0 * a.sd)
        });
        // ConAcc is undefined on some videos (hand-tracking: none of its pairs kept): the
        // share it stands for is said.
        let con = self.con_acc.map_or("n/a".to_owned(), |c| {
            let of = if c.n < self.videos.len() {
                format!(" ({}/{} videos)", c.n, self.videos.len())
            } else {
                String::new()
            };
            format!("{:.2}±{:.2}{of}", c.mean, c.sd)
        });
        format!("{acc} {con}")
    }
}

/// The table's context.
pub(super) struct Stages<'a> {
    pub(super) args: &'a Args,
    pub(super) threads: usize,
    /// Whether a training draws its epoch bar (not when several train at once).
    pub(super) progress: bool,
}

impl Stages<'_> {
    /// The graph run's settings of a row (the library's defaults, this table's epochs and
    /// seed).
    pub(super) fn run_config(&self, row: Row) -> RunConfig {
        let mut run = RunConfig::new(row.constraint(), EncoderKind::Deep);
        run.training.epochs = self.args.epochs;
        run.training.seed = self.args.seed;
        run.features.max_segments = self.args.max_segments;
        run.model = run.model.with_max_segments(self.args.max_segments);
        run
    }

    /// A video set of hammer `o`: `<out>/videos/<o>/<name>`, generated unless there.
    pub(super) fn videos_of(&self, o: ObjectVariant, kind: VideoKind) -> anyhow::Result<PathBuf> {
        let (name, videos, frames, seed) = match kind {
            VideoKind::Human => (
                "demos",
                self.args.demos,
                self.args.demo_frames,
                self.args.seed,
            ),
            _ => (
                kind.as_str(),
                self.args.eval_videos,
                self.args.eval_frames,
                self.args.seed + 1,
            ),
        };
        let request = GenRequest {
            task: TaskName::Hammering,
            variant: o,
            kind,
            videos,
            frames,
            variation: None,
            clutter: 1,
            seed,
            out_dir: self.args.out.join("videos").join(letter(o)).join(name),
            threads: self.threads,
            image_format: self.args.image.image_format,
            jpeg_quality: self.args.image.jpeg_quality(),
        };
        // `--merge` too generates what it evaluates on (the shards only train).
        crate::table51::ensure_videos(&request)?;
        Ok(request.out_dir)
    }

    /// Generates the demos a model trains on (before the runs train on worker threads: two
    /// workers must not generate one folder); `--merge` trains nothing and needs none.
    pub(super) fn prepare(&self, model: Model) -> anyhow::Result<()> {
        if !self.args.shards.merge {
            for o in model.objects() {
                self.videos_of(o, VideoKind::Human)?;
            }
        }
        Ok(())
    }

    /// The evaluation videos of a table's hammer.
    pub(super) fn eval_videos(&self, table: TableId, o: ObjectVariant) -> anyhow::Result<PathBuf> {
        self.videos_of(o, table.videos())
    }

    /// The run folder of a model.
    pub(super) fn run_dir(&self, row: Row, model: Model) -> PathBuf {
        self.args
            .out
            .join("runs")
            .join(row.name())
            .join(model.name())
    }

    /// A model's run: trained (or resumed from its last checkpoint) unless a finished run of
    /// these settings is there; a finished run of these settings but fewer epochs continues
    /// from its last checkpoint (the epochs' draws and the keypoint warm-up depend on the
    /// epoch's index only, so it ends as a run of this many epochs from the start would);
    /// other settings are refused; `--merge` trains nothing. Returns the folder and the
    /// training's wall time (`None`: reused).
    pub(super) fn train(&self, row: Row, model: Model) -> anyhow::Result<(PathBuf, Option<f64>)> {
        let dir = self.run_dir(row, model);
        let run = RunDir::new(&dir);
        let config = self.run_config(row);
        let covgs = CovgsRunConfig::new(config.clone(), CovgsParams::default());
        if run.has_model() {
            // The saved run's settings, and this table's with the saved run's epochs.
            let (saved_epochs, same, same_but_epochs) = match model {
                Model::Covgs => {
                    let saved = run.load_covgs_config()?;
                    let mine = CovgsRunConfig {
                        run: config.resolved(saved.run.model.input_dim)?,
                        ..covgs.clone()
                    };
                    let mut shorter = mine.clone();
                    shorter.run.training.epochs = saved.run.training.epochs;
                    (saved.run.training.epochs, mine == saved, shorter == saved)
                }
                _ => {
                    let saved = run.load_config()?;
                    let mine = config.resolved(saved.model.input_dim)?;
                    let mut shorter = mine.clone();
                    shorter.training.epochs = saved.training.epochs;
                    (saved.training.epochs, mine == saved, shorter == saved)
                }
            };
            if same {
                eprintln!("table6: reusing the model in {}", dir.display());
                return Ok((dir, None));
            }
            anyhow::ensure!(
                same_but_epochs && saved_epochs < self.args.epochs,
                "{} holds a run trained with other settings than this table's (compare its \
                 run.json): remove it or choose another --out",
                dir.display()
            );
            eprintln!(
                "table6: continuing {} from {saved_epochs} to {} epochs",
                dir.display(),
                self.args.epochs
            );
        }
        anyhow::ensure!(
            !self.args.shards.merge,
            "--merge: {} holds no trained run; run its shard first (`--plan` lists them)",
            dir.display()
        );
        let data = model
            .objects()
            .into_iter()
            .map(|o| self.videos_of(o, VideoKind::Human))
            .collect::<anyhow::Result<Vec<_>>>()?;
        let options = TrainOptions {
            resume: true,
            progress: self.progress,
            device: self.args.device,
            ..TrainOptions::default()
        };
        eprintln!("table6: training {}", dir.display());
        let secs = match model {
            Model::Covgs => {
                train_covgs_run(&covgs, &data, &RunDir::new(&dir), &options)
                    .with_context(|| format!("training {}", dir.display()))?
                    .train
                    .wall_secs
            }
            _ => {
                crate::train::train(&config, &data, &dir, &options)
                    .with_context(|| format!("training {}", dir.display()))?
                    .train
                    .wall_secs
            }
        };
        Ok((dir, Some(secs)))
    }

    /// What decides a cell's figures: the table's settings.
    fn key(&self) -> serde_json::Value {
        let a = self.args;
        let mut key = json!({
            "demos": a.demos, "demo_frames": a.demo_frames, "eval_videos": a.eval_videos,
            "eval_frames": a.eval_frames, "epochs": a.epochs, "seed": a.seed,
            "device": a.device.name(), "overlay_every": a.overlay_every,
            "image_format": a.image.image_format, "max_segments": a.max_segments,
        });
        // Only JPEG names a quality, so the keys of raw and PNG cells stay as they were.
        if let (Some(q), Some(map)) = (a.image.jpeg_quality(), key.as_object_mut()) {
            map.insert("jpeg_quality".to_owned(), json!(q));
        }
        key
    }

    /// A cell: read back from `<out>/cells/<id>.json` when it holds this key, else
    /// evaluated (the learned methods through `eval`'s [`geotask_eval::evaluate_run`], the
    /// first video with its ranking overlays; hand-tracking through
    /// [`geotask_eval::hand_track_videos`]) and stored.
    pub(super) fn cell(
        &self,
        table: TableId,
        row: Row,
        o: ObjectVariant,
        method: Method,
    ) -> anyhow::Result<CellOut> {
        let id = format!(
            "{}-{}-{}-{}",
            table.name(),
            row.name(),
            letter(o),
            method.name()
        );
        let path = self.args.out.join("cells").join(format!("{id}.json"));
        let key = self.key();
        if let Ok(bytes) = std::fs::read(&path)
            && let Ok(mut stored) = serde_json::from_slice::<CellOut>(&bytes)
            && stored.key == key
        {
            stored.reused = true;
            return Ok(stored);
        }
        let data = self.eval_videos(table, o)?;
        let (videos, model, overlay) = match Model::of(table, method, o) {
            None => {
                let features = self.run_config(row).features;
                let options = geotask_eval::HandTrackingOptions::new(row.constraint());
                let report = geotask_eval::hand_track_videos(
                    std::slice::from_ref(&data),
                    &features,
                    None,
                    &options,
                )
                .with_context(|| format!("hand tracking on {}", data.display()))?;
                let videos = report
                    .videos
                    .iter()
                    .map(|v| VideoFigures {
                        file: v.file.clone(),
                        acc: Some(v.acc),
                        con_acc: v.con_acc,
                    })
                    .collect();
                (videos, None, None)
            }
            Some(m) => {
                let run = self.run_dir(row, m);
                anyhow::ensure!(
                    RunDir::new(&run).has_model(),
                    "{} holds no trained run",
                    run.display()
                );
                let overlay_dir = self.args.out.join("overlays").join(&id);
                let (videos, overlay) = self.evaluate(&run, &data, &overlay_dir)?;
                (videos, Some(run), overlay)
            }
        };
        let cell = CellOut {
            id,
            table: table.name().to_owned(),
            row: row.name().to_owned(),
            hammer: letter(o).to_owned(),
            method: method.name().to_owned(),
            acc: MeanSd::of(videos.iter().map(|v: &VideoFigures| v.acc)),
            con_acc: MeanSd::of(videos.iter().map(|v| v.con_acc)),
            videos,
            thesis: thesis_of(table, row, o, method),
            model,
            data,
            overlay,
            key,
            reused: false,
        };
        let parent = self.args.out.join("cells");
        std::fs::create_dir_all(&parent)
            .with_context(|| format!("creating {}", parent.display()))?;
        geotask_atomic::write(&path, &serde_json::to_vec_pretty(&cell)?)
            .with_context(|| format!("writing {}", path.display()))?;
        Ok(cell)
    }

    /// A run on every video of `data`: the first with its ranking overlays into `overlay`
    /// (every `--overlay-every`-th frame; an earlier attempt's frames replaced), the others
    /// without.
    fn evaluate(
        &self,
        run: &Path,
        data: &Path,
        overlay: &Path,
    ) -> anyhow::Result<(Vec<VideoFigures>, Option<PathBuf>)> {
        let files: Vec<PathBuf> =
            geotask_trainers::video::video_sources(&[data.to_path_buf()], None)?
                .into_iter()
                .map(|(p, _)| p)
                .collect();
        let mut videos = Vec::new();
        let mut drawn = None;
        for (k, file) in files.iter().enumerate() {
            let options = geotask_eval::EvalOptions {
                device: self.args.device,
                cache: None,
                overlay: (k == 0 && self.args.overlay_every > 0).then(|| {
                    geotask_eval::OverlayOptions {
                        dir: overlay.to_path_buf(),
                        every: self.args.overlay_every,
                    }
                }),
            };
            let report = geotask_eval::evaluate_run(run, std::slice::from_ref(file), &options)
                .with_context(|| format!("evaluating {} on {}", run.display(), file.display()))?;
            for v in report.videos {
                if let Some(o) = &v.overlay {
                    drawn = Some(o.dir.clone());
                }
                videos.push(VideoFigures {
                    file: v.file,
                    acc: v.acc,
                    con_acc: v.con_acc,
                });
            }
        }
        Ok((videos, drawn))
    }
}
