//! The hot paths `cargo xtask bench` times: which criterion bench and id measure each, what
//! inputs it takes (the photographs, the KLT pairs, or the bench's synthetic fallback), its
//! reference script, and its target (docs/FEATURES.md "Speed", docs/LEARNING.md "Speed",
//! docs/UVS.md "Per-frame cost of the learned loop").

use anyhow::Context;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// One hot path (a row of the table).
#[derive(clap::ValueEnum, Serialize, Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
#[serde(rename_all = "kebab-case")]
pub enum HotPath {
    /// ORB detect+describe, 500 features (vs OpenCV's `ORB_create(500).detectAndCompute`).
    Orb,
    /// KLT, OpenCV's `calcOpticalFlowPyrLK` call shape, 100 points.
    Klt,
    /// The line segment detector (vs OpenCV's `createLineSegmentDetector`).
    Lsd,
    /// Task-function inference (`rank`), m = 60, hidden 64, K = 3.
    TaskfnInfer,
    /// One training step's taped forward + backward, m = 60, hidden 64, K = 5 (vs PyTorch).
    TaskfnTrain,
    /// The same at the thesis's sizes: hidden 512, K = 5 (vs PyTorch).
    #[value(name = "taskfn-train-512")]
    #[serde(rename = "taskfn-train-512")]
    TaskfnTrain512,
    /// The learned closed loop's average frame (re-ranking every 10th frame).
    LearnedLoop,
    /// One UVS controller step (3 error rows, 4 joints).
    Controller,
}

/// What a row is held to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Target {
    /// Ours over the reference's time at most this.
    RatioAtMost(f64),
    /// Ours at most this many milliseconds.
    MsAtMost(f64),
    /// No target (a figure to watch).
    None,
}

impl Target {
    /// As the table prints it.
    pub fn text(self) -> String {
        match self {
            Self::RatioAtMost(r) => format!("ratio <= {r}"),
            Self::MsAtMost(ms) => format!("<= {ms} ms"),
            Self::None => "-".to_owned(),
        }
    }

    /// Whether `ours_ms` (and the ratio, where there is one) meets it; `None` when it cannot
    /// be told (no reference) or there is no target.
    pub fn met(self, ours_ms: f64, ratio: Option<f64>) -> Option<bool> {
        match self {
            Self::RatioAtMost(r) => ratio.map(|x| x <= r),
            Self::MsAtMost(ms) => Some(ours_ms <= ms),
            Self::None => None,
        }
    }
}

/// One criterion run of a row: the input's label, the benchmark id, its environment.
#[derive(Debug, Clone, PartialEq)]
pub struct Run {
    /// The photograph or pair (`texture`, `synthetic` for the benches' fallbacks).
    pub label: String,
    /// The criterion id, run with `--exact`.
    pub id: String,
    /// Environment the bench reads.
    pub env: Vec<(String, String)>,
    /// Criterion arguments of this run beside the shared settings (a step of seconds takes
    /// `--sample-size 10`, criterion's least, or its 100 samples would take minutes).
    pub args: Vec<String>,
}

/// The inputs the reference scripts prepared, or why there are none.
pub struct Inputs {
    /// 640x480 grey PNGs (`orb_opencv.py --write-images` or `--images`).
    pub photos: Result<PathBuf, String>,
    /// `klt_opencv.py --write-pairs` output.
    pub pairs: Result<PathBuf, String>,
}

impl HotPath {
    /// Every row, in the table's order.
    pub const ALL: [Self; 8] = [
        Self::Orb,
        Self::Klt,
        Self::Lsd,
        Self::TaskfnInfer,
        Self::TaskfnTrain,
        Self::TaskfnTrain512,
        Self::LearnedLoop,
        Self::Controller,
    ];

    /// The `[[bench]]` target that times it.
    pub fn bench(self) -> &'static str {
        match self {
            Self::Orb => "orb",
            Self::Klt => "klt",
            Self::Lsd => "lsd",
            Self::TaskfnInfer | Self::TaskfnTrain | Self::TaskfnTrain512 => "taskfn",
            Self::LearnedLoop => "learned_loop",
            Self::Controller => "controller",
        }
    }

    /// The row's first column.
    pub fn what(self) -> &'static str {
        match self {
            Self::Orb => "orb: ORB detect+describe, 640x480, 500 features",
            Self::Klt => "klt: KLT call, 608x448 pair, 100 points, 21x21, 3 levels",
            Self::Lsd => "lsd: LSD detect, 640x480, default settings",
            Self::TaskfnInfer => "taskfn-infer: rank, 1770 PP instances, hidden 64, K 3",
            Self::TaskfnTrain => "taskfn-train: taped fwd+bwd, 1770 PP, hidden 64, K 5",
            Self::TaskfnTrain512 => "taskfn-train-512: taped fwd+bwd, 1770 PP, hidden 512, K 5",
            Self::LearnedLoop => "learned-loop: per frame, 640x480, re-rank every 10th",
            Self::Controller => "controller: UVS step, 3 rows x 4 joints",
        }
    }

    /// The row's target (the docs' figures: on par with OpenCV; no slower than PyTorch;
    /// inference within 15 ms; the loop at 60 Hz, twice the camera's 30 Hz).
    pub fn target(self) -> Target {
        match self {
            Self::Orb | Self::Klt | Self::Lsd | Self::TaskfnTrain | Self::TaskfnTrain512 => {
                Target::RatioAtMost(1.0)
            }
            Self::TaskfnInfer => Target::MsAtMost(15.0),
            Self::LearnedLoop => Target::MsAtMost(16.7),
            Self::Controller => Target::None,
        }
    }

    /// The hidden size of a training-step row, the one size `torch_taskfn.py` takes from the
    /// row (m = 60, K = 5, one thread); `None` for the rows without a PyTorch reference.
    pub fn torch_hidden(self) -> Option<&'static str> {
        match self {
            Self::TaskfnTrain => Some("64"),
            Self::TaskfnTrain512 => Some("512"),
            _ => None,
        }
    }

    /// Whether its reference is an OpenCV script (which needs the photographs).
    pub fn uses_opencv(self) -> bool {
        matches!(self, Self::Orb | Self::Klt | Self::Lsd)
    }

    /// Criterion's time per iteration over this is the row's time (the loop bench times ten
    /// frames).
    pub fn iterations_per_sample(self) -> f64 {
        if self == Self::LearnedLoop { 10.0 } else { 1.0 }
    }

    /// The criterion runs of the row on `inputs` (the benches' synthetic input where the
    /// photographs or pairs are missing).
    ///
    /// # Errors
    /// A folder that cannot be listed, or a pair file that cannot be read.
    pub fn runs(self, inputs: &Inputs) -> anyhow::Result<Vec<Run>> {
        let one = |label: &str, id: &str, env: &[(&str, &str)]| Run {
            label: label.to_owned(),
            id: id.to_owned(),
            env: env
                .iter()
                .map(|(k, v)| ((*k).to_owned(), (*v).to_owned()))
                .collect(),
            args: Vec::new(),
        };
        Ok(match self {
            Self::Orb => match &inputs.photos {
                Ok(dir) => pngs(dir)?
                    .into_iter()
                    .map(|(stem, path)| {
                        let path = path.to_string_lossy();
                        one(
                            &stem,
                            "orb_detect_describe_640x480_500_file",
                            &[("GEOTASK_BENCH_IMAGE", &path)],
                        )
                    })
                    .collect(),
                Err(_) => vec![one(
                    "texture",
                    "orb_detect_describe_640x480_500_texture",
                    &[],
                )],
            },
            Self::Klt => match &inputs.pairs {
                Ok(dir) => {
                    let d = dir.to_string_lossy();
                    klt_pairs(dir)?
                        .into_iter()
                        .map(|(stem, n)| {
                            let id = format!("klt_call_{stem}_{n}pts");
                            one(&stem, &id, &[("GEOTASK_KLT_PAIRS", &d)])
                        })
                        .collect()
                }
                Err(_) => vec![one("synthetic", "klt_call_synthetic_100pts", &[])],
            },
            Self::Lsd => match &inputs.photos {
                Ok(dir) => {
                    let d = dir.to_string_lossy();
                    pngs(dir)?
                        .into_iter()
                        .map(|(stem, _)| {
                            one(&stem, &format!("lsd_{stem}"), &[("GEOTASK_LSD_IMAGES", &d)])
                        })
                        .collect()
                }
                Err(_) => vec![one("texture", "lsd_texture", &[])],
            },
            Self::TaskfnInfer => vec![one(
                "",
                "flex/infer_pp_m60_h64_k3",
                &[("TASKFN_BENCH_K", "3"), ("TASKFN_BENCH_HIDDEN", "64")],
            )],
            Self::TaskfnTrain => vec![one(
                "",
                "flex/taped_fwd_bwd_pp_m60_h64_k5",
                &[("TASKFN_BENCH_K", "5"), ("TASKFN_BENCH_HIDDEN", "64")],
            )],
            Self::TaskfnTrain512 => vec![Run {
                args: vec!["--sample-size".to_owned(), "10".to_owned()],
                ..one(
                    "",
                    "flex/taped_fwd_bwd_pp_m60_h512_k5",
                    &[("TASKFN_BENCH_K", "5"), ("TASKFN_BENCH_HIDDEN", "512")],
                )
            }],
            Self::LearnedLoop => vec![one("", "learned_loop_10_frames_640", &[])],
            Self::Controller => vec![one("", "uvs_step_3x4", &[])],
        })
    }
}

/// The PNGs of `dir` (the rule of the LSD bench), sorted, as (stem, path).
pub fn pngs(dir: &Path) -> anyhow::Result<Vec<(String, PathBuf)>> {
    let mut out: Vec<(String, PathBuf)> = std::fs::read_dir(dir)
        .with_context(|| format!("reading folder {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "png"))
        .filter_map(|p| Some((p.file_stem()?.to_string_lossy().into_owned(), p.clone())))
        .collect();
    out.sort();
    Ok(out)
}

/// The pairs of a `klt_opencv.py --write-pairs` folder: (name, point count), sorted, as the
/// KLT bench names them (`klt_call_<name>_<count>pts`).
pub fn klt_pairs(dir: &Path) -> anyhow::Result<Vec<(String, usize)>> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))? {
        let path = entry?.path();
        let Some(stem) = path
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.strip_suffix(".json"))
        else {
            continue;
        };
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("reading {}", path.display()))?;
        let v: serde_json::Value =
            serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
        let n = v["points"]
            .as_array()
            .with_context(|| format!("{}: no points", path.display()))?
            .len();
        out.push((stem.to_owned(), n));
    }
    out.sort();
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn targets_are_judged_on_the_ratio_or_the_time() {
        assert_eq!(Target::RatioAtMost(1.0).met(5.0, Some(0.8)), Some(true));
        assert_eq!(Target::RatioAtMost(1.0).met(5.0, Some(1.2)), Some(false));
        assert_eq!(Target::RatioAtMost(1.0).met(5.0, None), None);
        assert_eq!(Target::MsAtMost(15.0).met(16.3, None), Some(false));
        assert_eq!(Target::None.met(1.0, Some(0.5)), None);
    }

    #[test]
    fn missing_inputs_fall_back_to_the_benches_synthetic_images() {
        let inputs = Inputs {
            photos: Err("no python".into()),
            pairs: Err("no python".into()),
        };
        let ids: Vec<String> = [HotPath::Orb, HotPath::Klt, HotPath::Lsd]
            .iter()
            .flat_map(|h| h.runs(&inputs).unwrap())
            .map(|r| r.id)
            .collect();
        assert_eq!(
            ids,
            [
                "orb_detect_describe_640x480_500_texture",
                "klt_call_synthetic_100pts",
                "lsd_texture"
            ]
        );
    }

    #[test]
    fn prepared_inputs_give_one_run_per_photograph_and_pair() {
        let dir = tempfile::tempdir().unwrap();
        for f in ["coffee.png", "brick.png", "notes.txt"] {
            std::fs::write(dir.path().join(f), b"").unwrap();
        }
        let pairs = tempfile::tempdir().unwrap();
        std::fs::write(
            pairs.path().join("brick.json"),
            r#"{"points": [[1.0, 2.0], [3.0, 4.0]], "affine": [[1, 0, 0], [0, 1, 0]]}"#,
        )
        .unwrap();
        let inputs = Inputs {
            photos: Ok(dir.path().to_path_buf()),
            pairs: Ok(pairs.path().to_path_buf()),
        };
        let orb = HotPath::Orb.runs(&inputs).unwrap();
        assert_eq!(orb.len(), 2);
        assert_eq!(orb[0].label, "brick");
        assert_eq!(orb[0].env[0].0, "GEOTASK_BENCH_IMAGE");
        let klt = HotPath::Klt.runs(&inputs).unwrap();
        assert_eq!(klt[0].id, "klt_call_brick_2pts");
        let lsd = HotPath::Lsd.runs(&inputs).unwrap();
        assert_eq!(lsd[1].id, "lsd_coffee");
    }
}
