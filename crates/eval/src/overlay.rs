//! Overlays of an evaluation (Fig. 5.12): a video's frames with the kept top instances drawn
//! (`geotask_trainers::overlay`), written as PNG files.

use std::path::Path;

use geotask_dataset::{Video, VideoOptions};
use geotask_geometry::ConstraintKind;
use geotask_taskfn::FrameInput;

use crate::error::{Error, Result};
use crate::metrics::VideoEval;

/// Draws the kept top instances of every `every`-th frame of the video at `path` into
/// `dir/frame-NNNN.png` (creating `dir`); returns how many frames it wrote. `frames` and
/// `eval.top` are the video's, in frame order; a frame either lacks is skipped.
///
/// # Errors
/// When `dir` cannot be created, the video not decoded or a PNG not written.
pub fn write_overlays(
    path: &Path,
    eval: &VideoEval,
    frames: &[FrameInput],
    kind: ConstraintKind,
    dir: &Path,
    every: usize,
) -> Result<usize> {
    std::fs::create_dir_all(dir).map_err(|source| Error::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let video = Video::open(path, &VideoOptions::default())?;
    let mut written = 0;
    for frame in video.frames()? {
        let frame = frame?;
        let t = frame.index;
        if t % every.max(1) != 0 {
            continue;
        }
        let (Some(input), Some(top)) = (frames.get(t), eval.top.get(t)) else {
            continue;
        };
        let mut image = frame.image.to_rgb8();
        geotask_trainers::overlay::draw_ranking(&mut image, kind, input, top);
        let out = dir.join(format!("frame-{t:04}.png"));
        geotask_features::save_png_atomic(&image, &out)?;
        written += 1;
    }
    Ok(written)
}
