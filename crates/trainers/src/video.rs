//! A demo video (MCAP file or frame folder, dataset crate) turned into task-function input:
//! features per frame (features crate), consecutive-frame matches, and the per-frame ground
//! truth JSON if the file has it. The features are cached per video under a hash of the
//! feature settings and of the video's identity (size, modification time), so changing a
//! setting or the video rebuilds the cache and a cached file can never be read with other
//! settings.

use std::path::{Path, PathBuf};

use geotask_dataset::{Video, VideoOptions};
use geotask_features::correspond::{self, MatchGate};
use geotask_features::{FeatureExtractor, KltParams, KltPyramid, KltTracker, PatchColour, to_gray};
use geotask_taskfn::FrameInput;

use crate::cache::{
    FeatureSettings, VideoSource, cache_path, frame_input, frame_matches, load_frames, save_frames,
    select_features,
};
use crate::data::{Demo, FrameMatches};
use crate::error::{Error, Result};

/// Largest BRIEF distance (bits) of a keypoint match between consecutive frames
/// ([`MatchGate::VIDEO`]).
pub const MAX_MATCH_HAMMING: f32 = MatchGate::VIDEO.max_hamming_bits;
/// Largest displacement of a keypoint match between consecutive frames (normalised units:
/// 0.1 is 32 px on a 640-wide frame; [`MatchGate::VIDEO`]).
pub const MAX_MATCH_SHIFT: f64 = MatchGate::VIDEO.max_shift;
/// Version of the frame-to-frame matching, part of the features cache's name: a cache
/// written by an earlier matching is rebuilt (2: spatially gated keypoint matching; 3: KLT
/// flow of every keypoint and segment endpoint into the next frame; 4: BRIEF rows of
/// segment endpoints for the ORB-graph; 5: KLT's eigenvalue test on OpenCV's scale).
pub const MATCHING_VERSION: u32 = 5;
/// Largest midpoint displacement of a segment match between consecutive frames (normalised;
/// [`MatchGate::VIDEO`]).
pub const MAX_MATCH_MIDPOINT: f64 = MatchGate::VIDEO.max_midpoint;

/// One loaded video.
#[derive(Debug, Clone)]
pub struct LoadedVideo {
    /// The file.
    pub path: PathBuf,
    /// Frames and matches as a [`Demo`].
    pub demo: Demo,
    /// Per-frame ground truth JSON (`None` where the file has none).
    pub truth: Vec<Option<serde_json::Value>>,
    /// Frame size in pixels.
    pub size: (u32, u32),
    /// Whether the features came from the cache.
    pub cached: bool,
}

/// Every `.mcap` and `.db3` file and every rosbag2 bag folder directly inside `dir` (sorted),
/// or `dir` itself if it is a file, a bag folder or a folder of frames.
pub fn list_videos(dir: &Path) -> Result<Vec<PathBuf>> {
    if dir.is_file() || geotask_dataset::is_bag_dir(dir) {
        return Ok(vec![dir.to_path_buf()]);
    }
    let entries = std::fs::read_dir(dir).map_err(|e| crate::error::io_err(dir, e))?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            (p.is_file() && p.extension().is_some_and(|x| x == "mcap" || x == "db3"))
                || geotask_dataset::is_bag_dir(p)
        })
        .collect();
    files.sort();
    if files.is_empty() {
        // A folder of numbered frames is a video of its own.
        files.push(dir.to_path_buf());
    }
    Ok(files)
}

/// Every video of the data arguments `data` (directories or files, as [`list_videos`]), in
/// order, each with the features cache it uses: `cache` if given, else its argument's
/// [`default_cache_dir`].
///
/// # Errors
/// When a directory cannot be listed.
pub fn video_sources(data: &[PathBuf], cache: Option<&Path>) -> Result<Vec<(PathBuf, PathBuf)>> {
    let mut sources = Vec::new();
    for dir in data {
        let cache_dir = cache.map_or_else(|| default_cache_dir(dir), Path::to_path_buf);
        for path in list_videos(dir)? {
            sources.push((path, cache_dir.clone()));
        }
    }
    Ok(sources)
}

/// The default features cache of a data argument: `.features-cache` inside a directory, or
/// beside a file or a rosbag2 bag folder (a bag is left as it was recorded).
pub fn default_cache_dir(data: &Path) -> PathBuf {
    if data.is_file() || geotask_dataset::is_bag_dir(data) {
        data.with_file_name(".features-cache")
    } else {
        data.join(".features-cache")
    }
}

/// A video's frames in order, with the dataset crate's errors as this crate's.
pub(crate) fn frames_of(
    video: &Video,
) -> Result<impl Iterator<Item = Result<geotask_dataset::Frame>> + '_> {
    let frames = video.frames().map_err(|e| Error::Invalid {
        what: "video",
        detail: e.to_string(),
    })?;
    Ok(frames.map(|frame| {
        frame.map_err(|e| Error::Invalid {
            what: "video frame",
            detail: e.to_string(),
        })
    }))
}

/// FNV-1a of a video's identity: byte length and modification time of the file, or of every
/// entry of a frame folder (names, lengths, times).
fn source_stamp(path: &Path) -> Result<u64> {
    let stamp = |p: &Path| -> Result<String> {
        let meta = std::fs::metadata(p).map_err(|e| crate::error::io_err(p, e))?;
        let modified = meta
            .modified()
            .ok()
            .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
            .map_or(0, |d| d.as_nanos());
        Ok(format!("{}:{}:{modified};", p.display(), meta.len()))
    };
    let mut text = stamp(path)?;
    if path.is_dir() {
        let entries = std::fs::read_dir(path).map_err(|e| crate::error::io_err(path, e))?;
        let mut names: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
        names.sort();
        for p in names.iter().filter(|p| p.is_file()) {
            text.push_str(&stamp(p)?);
        }
    }
    Ok(crate::cache::fnv1a(text.as_bytes()))
}

/// Loads a video's features from `cache_dir` if present for these settings, else extracts
/// them (and writes the cache).
pub fn load_video(
    path: &Path,
    settings: &FeatureSettings,
    cache_dir: &Path,
) -> Result<LoadedVideo> {
    let video = Video::open(path, &VideoOptions::default()).map_err(|e| Error::Invalid {
        what: "video",
        detail: format!("{}: {e}", path.display()),
    })?;
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "video".to_owned());
    let hash = settings.hash()?;
    // The cache is keyed by the settings and by the video's identity (size and modification
    // time), so a regenerated or replaced video with the same name is re-extracted.
    let source = source_stamp(path)?;
    let cache = cache_path(
        cache_dir,
        &format!("{stem}-{source:016x}-m{MATCHING_VERSION}"),
        hash,
    );
    let mut truth = Vec::with_capacity(video.len());
    let mut size = (0, 0);
    let (frames, matches, cached) = if cache.exists() {
        let (f, m, source) = load_frames(&cache)?;
        match source {
            // Size and frame times recorded: no frame needs decoding.
            Some(src) => {
                size = src.size_px;
                truth.extend(
                    src.times_nanos
                        .iter()
                        .map(|&t| video.ground_truth_at(t).cloned()),
                );
            }
            // A cache written before sources were recorded: decode for size and times.
            None => {
                for frame in frames_of(&video)? {
                    let frame = frame?;
                    size = (frame.image.width(), frame.image.height());
                    truth.push(video.ground_truth_at(frame.time_nanos).cloned());
                }
            }
        }
        (f, m, true)
    } else {
        let extractor = FeatureExtractor::new(settings.orb.clone(), settings.lines.clone())?
            .with_patch_side(settings.patch_side_px)?;
        let mut frames: Vec<FrameInput> = Vec::with_capacity(video.len());
        let mut matches: Vec<FrameMatches> = Vec::new();
        let mut times_nanos = Vec::with_capacity(video.len());
        let mut previous = None;
        let klt = KltTracker::new(KltParams::default())?;
        let mut previous_pyramid: Option<KltPyramid> = None;
        for frame in frames_of(&video)? {
            let frame = frame?;
            size = (frame.image.width(), frame.image.height());
            times_nanos.push(frame.time_nanos);
            truth.push(video.ground_truth_at(frame.time_nanos).cloned());
            let gray = to_gray(&frame.image)?;
            let colour = match settings.patch_colour {
                PatchColour::Rgb => Some(frame.image.to_rgb8()),
                PatchColour::Grey => None,
            };
            let all = extractor.extract_with(&gray, colour.as_ref())?;
            let features = select_features(&all, settings);
            let input = frame_input(&features, settings)?;
            let pyramid = klt.pyramid(&gray)?;
            if let (Some((prev_input, prev_features)), Some(prev_pyramid)) =
                (&previous, &previous_pyramid)
            {
                let mut m = frame_matches(
                    prev_input,
                    prev_features,
                    &input,
                    &features,
                    MAX_MATCH_HAMMING,
                    MAX_MATCH_SHIFT,
                    MAX_MATCH_MIDPOINT,
                )?;
                // Where KLT carries frame t's keypoints and segment endpoints in frame t + 1.
                // The input's points and segments are all of the selected features, in order.
                if prev_input.points.len() != prev_features.keypoints.len()
                    || prev_input.segments.len() != prev_features.segments.len()
                {
                    return Err(Error::Invalid {
                        what: "frame input",
                        detail: "the input does not hold every selected feature".to_owned(),
                    });
                }
                let flow = correspond::flow(&klt, prev_pyramid, &pyramid, prev_features)?;
                m.flow_points = flow.points;
                m.flow_segments = flow.segments;
                matches.push(m);
            }
            previous_pyramid = Some(pyramid);
            frames.push(input.clone());
            previous = Some((input, features));
        }
        std::fs::create_dir_all(cache_dir).map_err(|e| crate::error::io_err(cache_dir, e))?;
        let source = VideoSource {
            size_px: size,
            times_nanos,
        };
        save_frames(&cache, &frames, &matches, Some(&source))?;
        (frames, matches, false)
    };
    if frames.len() != truth.len() {
        return Err(Error::Invalid {
            what: "features cache",
            detail: format!(
                "{}: {} cached frames for {} video frames",
                cache.display(),
                frames.len(),
                truth.len()
            ),
        });
    }
    Ok(LoadedVideo {
        path: path.to_path_buf(),
        demo: Demo {
            name: path.display().to_string(),
            frames,
            matches,
            truth: Vec::new(),
        },
        truth,
        size,
        cached,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use geotask_features::{LsdParams, OrbParams};
    use geotask_taskfn::EncoderKind;

    fn settings() -> FeatureSettings {
        FeatureSettings {
            orb: OrbParams::default(),
            lines: LsdParams::default(),
            encoder: EncoderKind::Deep,
            max_keypoints: 20,
            max_segments: 8,
            selection: crate::cache::KeypointSelection::Spread,
            patch_colour: Default::default(),
            patch_side_px: crate::cache::default_patch_side_px(),
        }
    }

    fn write_frame(dir: &Path, i: u32, seed: u64) {
        let grey = geotask_features::synthetic::texture(160, 120, seed);
        let rgb = image::DynamicImage::ImageLuma8(grey).to_rgb8();
        rgb.save(dir.join(format!("frame{i}.png"))).unwrap();
    }

    #[test]
    fn the_cache_is_reused_and_rebuilt_when_the_video_changes() {
        let root = std::env::temp_dir().join(format!("geotask-video-{}", std::process::id()));
        let frames = root.join("video");
        let cache = root.join("cache");
        std::fs::create_dir_all(&frames).unwrap();
        for i in 0..3 {
            write_frame(&frames, i, u64::from(i));
        }
        let first = load_video(&frames, &settings(), &cache).unwrap();
        assert!(!first.cached);
        assert_eq!(first.demo.frames.len(), 3);
        assert_eq!(first.demo.matches.len(), 2);
        let again = load_video(&frames, &settings(), &cache).unwrap();
        assert!(again.cached);
        assert_eq!(again.demo, first.demo);
        // The hit reads size and ground truth from the cache, without decoding a frame.
        assert_eq!(again.size, first.size);
        assert_eq!(again.truth, first.truth);
        // Another setting: another cache file.
        let mut other = settings();
        other.max_keypoints = 10;
        assert!(!load_video(&frames, &other, &cache).unwrap().cached);
        // The same name with other content: re-extracted.
        std::thread::sleep(std::time::Duration::from_millis(20));
        write_frame(&frames, 1, 99);
        let changed = load_video(&frames, &settings(), &cache).unwrap();
        assert!(!changed.cached);
        std::fs::remove_dir_all(&root).unwrap();
    }
}
