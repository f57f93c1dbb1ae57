//! Frame pairs with known motion for the KLT bench and the `klt_compare` example: the files
//! `bench/reference/klt_opencv.py --write-pairs DIR` writes (NAME.a.png, NAME.b.png,
//! NAME.json), or, without them, one synthetic pair (a seeded texture and a 2x1 px shifted
//! crop of it, 100 grid points).
#![allow(dead_code, clippy::panic, missing_docs)]

use geotask_features::{KltParams, load_gray, synthetic};
use image::GrayImage;
use std::path::Path;

/// One frame pair: the frames, the points of the first, the true motion, and what OpenCV
/// reported on it (when read from the script's files).
pub struct Pair {
    pub name: String,
    pub a: GrayImage,
    pub b: GrayImage,
    pub points: Vec<[f32; 2]>,
    /// Row-major 2x3 affine map from the first frame to the second.
    pub affine: [[f64; 3]; 2],
    pub opencv_status: Option<Vec<u8>>,
}

impl Pair {
    /// Where the motion takes `p`.
    pub fn truth(&self, p: [f32; 2]) -> [f64; 2] {
        let (x, y) = (f64::from(p[0]), f64::from(p[1]));
        let m = &self.affine;
        [
            m[0][0] * x + m[0][1] * y + m[0][2],
            m[1][0] * x + m[1][1] * y + m[1][2],
        ]
    }
}

/// The tracker settings compared with OpenCV's call: 21x21 window, 3 levels, defaults
/// otherwise, forward only.
pub fn opencv_params() -> KltParams {
    KltParams {
        max_fb_error_px: None,
        ..KltParams::default()
    }
}

/// The synthetic fallback pair.
pub fn synthetic_pair() -> Pair {
    let big = synthetic::texture(660, 500, 3);
    let a = image::imageops::crop_imm(&big, 2, 1, 640, 480).to_image();
    let b = image::imageops::crop_imm(&big, 0, 0, 640, 480).to_image();
    let points = (0..100)
        .map(|i| [40.0 + (i % 10) as f32 * 56.0, 40.0 + (i / 10) as f32 * 40.0])
        .collect();
    Pair {
        name: "synthetic".to_string(),
        a,
        b,
        points,
        affine: [[1.0, 0.0, 2.0], [0.0, 1.0, 1.0]],
        opencv_status: None,
    }
}

/// Every pair in `dir` (sorted by name); an error names the unreadable file.
pub fn read_pairs(dir: &Path) -> Result<Vec<Pair>, String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .map_err(|e| format!("{}: {e}", dir.display()))?
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let n = e.file_name().to_string_lossy().to_string();
            n.strip_suffix(".json").map(str::to_string)
        })
        .collect();
    names.sort();
    let mut out = Vec::new();
    for name in names {
        let json = dir.join(format!("{name}.json"));
        let text =
            std::fs::read_to_string(&json).map_err(|e| format!("{}: {e}", json.display()))?;
        let v: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| format!("{}: {e}", json.display()))?;
        let num = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
        let points = v["points"]
            .as_array()
            .ok_or_else(|| format!("{}: no points", json.display()))?
            .iter()
            .map(|p| [num(&p[0]) as f32, num(&p[1]) as f32])
            .collect();
        let m = &v["affine"];
        let affine = [
            [num(&m[0][0]), num(&m[0][1]), num(&m[0][2])],
            [num(&m[1][0]), num(&m[1][1]), num(&m[1][2])],
        ];
        let opencv_status = v["opencv_status"]
            .as_array()
            .map(|s| s.iter().map(|x| x.as_u64().unwrap_or(0) as u8).collect());
        let load = |suffix: &str| {
            load_gray(&dir.join(format!("{name}.{suffix}.png"))).map_err(|e| e.to_string())
        };
        out.push(Pair {
            a: load("a")?,
            b: load("b")?,
            name,
            points,
            affine,
            opencv_status,
        });
    }
    Ok(out)
}

/// The pairs named by `GEOTASK_KLT_PAIRS`, or the synthetic pair when it is unset.
pub fn pairs_from_env() -> Vec<Pair> {
    match std::env::var("GEOTASK_KLT_PAIRS") {
        Ok(dir) => match read_pairs(Path::new(&dir)) {
            Ok(p) if !p.is_empty() => p,
            Ok(_) => panic!("GEOTASK_KLT_PAIRS={dir}: no NAME.json pairs there"),
            Err(e) => panic!("GEOTASK_KLT_PAIRS={dir}: {e}"),
        },
        Err(_) => {
            eprintln!(
                "GEOTASK_KLT_PAIRS unset: timing the synthetic pair only (write the \
                 photographs' pairs with bench/reference/klt_opencv.py --write-pairs DIR)"
            );
            vec![synthetic_pair()]
        }
    }
}
