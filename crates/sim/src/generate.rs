//! `gen`'s logic: videos of a task written as MCAP demo sets through the dataset crate (one
//! file per video: camera_info, metadata, `sensor_msgs/msg/Image` frames and per-frame
//! ground-truth JSON), deterministic for the same request (same seed, same bytes), rendered in
//! parallel (one video per worker thread), with an optional annotated contact sheet.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use geotask_dataset::{CameraInfo, CompressedFormat, DemoWriter, WriterOptions};
use serde::Serialize;

use crate::camera::Intrinsics;
use crate::error::{Error, Result, invalid};
use crate::preview::{annotate, contact_sheet, save_png};
use crate::task::{ObjectVariant, TaskName};
use crate::video::{Video, VideoKind, VideoSpec};
use crate::world::{Variation, WorldConfig};

/// zstd level of the written chunks: level 1 compresses rendered frames (2 DN sensor noise)
/// to about 75% of raw `rgb8`, as zstd's default level 3 does within a few percent, at a
/// fraction of its time (measured with `cargo bench -p geotask-sim --bench gen`).
pub const ZSTD_LEVEL: u32 = 1;

/// How a generated video stores its frames (docs/DATASET.md "Image formats").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "kebab-case")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum ImageFormat {
    /// `sensor_msgs/msg/Image` `rgb8`, zstd-compressed chunks (the default).
    #[default]
    Raw,
    /// `sensor_msgs/msg/CompressedImage`, lossless PNG.
    Png,
    /// `sensor_msgs/msg/CompressedImage`, JPEG at the request's quality (`--jpeg-quality`,
    /// default 90).
    Jpeg,
}

/// The default JPEG quality of [`ImageFormat::Jpeg`] (`gen --jpeg-quality`). The `image`
/// crate's baseline encoder keeps chroma at full resolution (4:4:4, no subsampling) and uses
/// the standard Huffman tables; docs/DATASET.md "Image formats" has sizes and learning figures
/// per quality.
pub const JPEG_QUALITY: u8 = 90;

/// What to generate.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GenRequest {
    /// The task.
    pub task: TaskName,
    /// The object variant.
    pub variant: ObjectVariant,
    /// Who performs.
    pub kind: VideoKind,
    /// Number of videos (1..=1000).
    pub videos: u32,
    /// Frames per video.
    pub frames: u32,
    /// Variation, if any.
    pub variation: Option<Variation>,
    /// Background clutter level (0..=2).
    pub clutter: u8,
    /// Base seed; video `i` uses world seed `seed * 1000 + i`.
    pub seed: u64,
    /// Output folder.
    pub out_dir: PathBuf,
    /// Worker threads (1..=64).
    pub threads: usize,
    /// How frames are stored.
    pub image_format: ImageFormat,
    /// JPEG quality 1..=100 with [`ImageFormat::Jpeg`] (`None`: [`JPEG_QUALITY`]); refused
    /// with the other formats. Absent from the serialised request when `None`, so the stamps
    /// of raw and PNG folders do not change.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub jpeg_quality: Option<u8>,
}

/// A worker's result: the video and its kept (annotated) frames.
type VideoResult = Result<(GeneratedVideo, Vec<image::RgbImage>)>;

/// One written video.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GeneratedVideo {
    /// The MCAP file.
    pub path: PathBuf,
    /// Frames written.
    pub frames: u32,
    /// File size, bytes.
    pub bytes: u64,
    /// Whether the last frame satisfies the task's 3D success condition.
    pub ends_in_success: bool,
}

impl GenRequest {
    /// Checks counts and threads.
    pub fn validate(&self) -> Result<()> {
        if !(1..=1000).contains(&self.videos) {
            return Err(invalid(
                "videos",
                format!("{} not in 1..=1000", self.videos),
            ));
        }
        if !(1..=64).contains(&self.threads) {
            return Err(invalid(
                "threads",
                format!("{} not in 1..=64", self.threads),
            ));
        }
        if let Some(q) = self.jpeg_quality {
            if self.image_format != ImageFormat::Jpeg {
                return Err(invalid(
                    "jpeg_quality",
                    format!(
                        "{q} given for image format {:?} (only jpeg takes it)",
                        self.image_format
                    ),
                ));
            }
            if !(1..=100).contains(&q) {
                return Err(invalid("jpeg_quality", format!("{q} not in 1..=100")));
            }
        }
        self.spec(0).validate()
    }

    /// How frames are written: `None` for raw `rgb8`, else the compressed format (JPEG at
    /// [`Self::jpeg_quality`], default [`JPEG_QUALITY`]).
    pub fn compressed_format(&self) -> Option<CompressedFormat> {
        match self.image_format {
            ImageFormat::Raw => None,
            ImageFormat::Png => Some(CompressedFormat::Png),
            ImageFormat::Jpeg => Some(CompressedFormat::Jpeg {
                quality: self.jpeg_quality.unwrap_or(JPEG_QUALITY),
            }),
        }
    }

    /// The spec of video `index`.
    pub fn spec(&self, index: u32) -> VideoSpec {
        let mut world = WorldConfig::new(self.task);
        world.variant = self.variant;
        world.variation = self.variation;
        world.clutter = self.clutter;
        world.seed = self.seed.wrapping_mul(1000).wrapping_add(u64::from(index));
        VideoSpec {
            frames: self.frames,
            ..VideoSpec::new(world, self.kind)
        }
    }

    /// The file name of video `index`.
    pub fn file_name(&self, index: u32) -> String {
        format!(
            "{}-{:?}-{}-{index:03}.mcap",
            self.task.as_str(),
            self.variant,
            self.kind.as_str()
        )
    }
}

/// The ROS `CameraInfo` message of intrinsics (plumb-bob, identity rectification).
pub fn camera_info(k: &Intrinsics) -> CameraInfo {
    let d = k.distortion;
    CameraInfo {
        height: k.height,
        width: k.width,
        distortion_model: "plumb_bob".into(),
        d: vec![d.k1, d.k2, d.p1, d.p2, d.k3],
        k: [k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [
            k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
        ..Default::default()
    }
}

fn dataset_error(path: &Path, e: geotask_dataset::Error) -> Error {
    Error::Io {
        path: path.display().to_string(),
        source: std::io::Error::other(e.to_string()),
    }
}

/// Renders one video into an MCAP file, its frames raw `rgb8` (`format` `None`) or compressed
/// ([`GenRequest::compressed_format`]); `tick` is called once per frame; frames whose index
/// is in `keep` come back annotated (for a preview).
pub fn write_video(
    spec: VideoSpec,
    path: &Path,
    format: Option<CompressedFormat>,
    keep: &[usize],
    tick: &(dyn Fn() + Sync),
) -> Result<(GeneratedVideo, Vec<image::RgbImage>)> {
    let mut video = Video::new(spec)?;
    let options = WriterOptions::default()
        .with_zstd_level(ZSTD_LEVEL)
        .map_err(|e| dataset_error(path, e))?;
    let mut writer = DemoWriter::create(path, options).map_err(|e| dataset_error(path, e))?;
    writer
        .write_metadata(&video.metadata())
        .map_err(|e| dataset_error(path, e))?;
    writer
        .write_camera_info(0, &camera_info(&video.spec.world.intrinsics))
        .map_err(|e| dataset_error(path, e))?;
    let mut kept = Vec::new();
    let mut last_success = false;
    let n = video.len();
    for i in 0..n {
        let (frame, truth) = video.frame(i)?;
        let t = (truth.time_secs * 1e9).round() as u64;
        if keep.contains(&i) {
            kept.push(annotate(&frame, &truth));
        }
        last_success = truth.success;
        let json =
            serde_json::to_value(&truth).map_err(|e| invalid("ground_truth", e.to_string()))?;
        let img = image::DynamicImage::ImageRgb8(
            image::RgbImage::from_raw(frame.width, frame.height, frame.rgb)
                .ok_or_else(|| invalid("frame", "buffer size"))?,
        );
        match format {
            None => writer.write_image(t, &img),
            Some(f) => writer.write_compressed_image(t, &img, f),
        }
        .map_err(|e| dataset_error(path, e))?;
        writer
            .write_ground_truth(t, &json)
            .map_err(|e| dataset_error(path, e))?;
        tick();
    }
    let summary = writer.finish().map_err(|e| dataset_error(path, e))?;
    Ok((
        GeneratedVideo {
            path: summary.path,
            frames: n as u32,
            bytes: summary.bytes,
            ends_in_success: last_success,
        },
        kept,
    ))
}

/// Generates every video of a request (in parallel) and, with `preview`, a contact sheet of
/// 12 annotated frames of the first video. `tick` is called once per rendered frame.
pub fn generate(
    req: &GenRequest,
    preview: Option<&Path>,
    tick: &(dyn Fn() + Sync),
) -> Result<Vec<GeneratedVideo>> {
    req.validate()?;
    std::fs::create_dir_all(&req.out_dir).map_err(|source| Error::Io {
        path: req.out_dir.display().to_string(),
        source,
    })?;
    let keep: Vec<usize> = if preview.is_some() {
        (0..12)
            .map(|k| k * (req.frames as usize - 1) / 11)
            .collect()
    } else {
        Vec::new()
    };
    let next = AtomicUsize::new(0);
    let mut results: Vec<Option<VideoResult>> = (0..req.videos).map(|_| None).collect();
    let slots = std::sync::Mutex::new(&mut results);
    std::thread::scope(|scope| {
        for _ in 0..req.threads.min(req.videos as usize) {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::SeqCst);
                    if i >= req.videos as usize {
                        break;
                    }
                    let path = req.out_dir.join(req.file_name(i as u32));
                    let r = write_video(
                        req.spec(i as u32),
                        &path,
                        req.compressed_format(),
                        if i == 0 { &keep } else { &[] },
                        tick,
                    );
                    if let Ok(mut s) = slots.lock() {
                        s[i] = Some(r);
                    }
                }
            });
        }
    });
    let mut out = Vec::new();
    let mut sheet_frames = Vec::new();
    for r in results {
        let (v, kept) = r.ok_or_else(|| Error::Unsupported {
            what: "a worker thread died".into(),
        })??;
        if sheet_frames.is_empty() {
            sheet_frames = kept;
        }
        out.push(v);
    }
    if let Some(p) = preview {
        save_png(&contact_sheet(&sheet_frames, 4, 2)?, p)?;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn request(dir: &Path, seed: u64) -> GenRequest {
        GenRequest {
            task: TaskName::Sorting,
            variant: ObjectVariant::A,
            kind: VideoKind::Human,
            videos: 2,
            frames: 4,
            variation: None,
            clutter: 1,
            seed,
            out_dir: dir.to_path_buf(),
            threads: 2,
            image_format: Default::default(),
            jpeg_quality: None,
        }
    }

    #[test]
    fn same_seed_same_bytes_other_seed_other_bytes() {
        let base = std::env::temp_dir().join(format!("geotask-sim-gen-{}", std::process::id()));
        let (a, b, c) = (base.join("a"), base.join("b"), base.join("c"));
        let ra = generate(&request(&a, 5), Some(&a.join("sheet.png")), &|| {}).unwrap();
        generate(&request(&b, 5), None, &|| {}).unwrap();
        generate(&request(&c, 6), None, &|| {}).unwrap();
        assert_eq!(ra.len(), 2);
        for i in 0..2 {
            let name = request(&a, 5).file_name(i);
            let fa = std::fs::read(a.join(&name)).unwrap();
            assert_eq!(
                fa,
                std::fs::read(b.join(&name)).unwrap(),
                "{name} differs for the same seed"
            );
            assert_ne!(
                fa,
                std::fs::read(c.join(&name)).unwrap(),
                "{name} equal for other seeds"
            );
        }
        // The files read back through the dataset crate, with ground truth per frame.
        let video = geotask_dataset::Video::open(
            a.join(request(&a, 5).file_name(0)),
            &geotask_dataset::VideoOptions::default(),
        )
        .unwrap();
        assert_eq!(video.len(), 4);
        assert_eq!(video.metadata().unwrap()["task"], "sorting");
        assert!(a.join("sheet.png").exists());
        std::fs::remove_dir_all(&base).unwrap();
    }

    #[test]
    fn human_random_files_are_the_same_bytes_with_truth_on_every_frame() {
        let base = std::env::temp_dir().join(format!("geotask-sim-hr-{}", std::process::id()));
        let req = |dir: &Path| GenRequest {
            task: TaskName::Hammering,
            kind: VideoKind::HumanRandom,
            videos: 1,
            frames: 3,
            ..request(dir, 7)
        };
        let (a, b) = (base.join("a"), base.join("b"));
        let written = generate(&req(&a), None, &|| {}).unwrap();
        generate(&req(&b), None, &|| {}).unwrap();
        assert!(!written[0].ends_in_success);
        let name = req(&a).file_name(0);
        assert_eq!(name, "hammering-A-human-random-000.mcap");
        assert_eq!(
            std::fs::read(a.join(&name)).unwrap(),
            std::fs::read(b.join(&name)).unwrap()
        );
        let video =
            geotask_dataset::Video::open(a.join(&name), &geotask_dataset::VideoOptions::default())
                .unwrap();
        assert_eq!(video.metadata().unwrap()["kind"], "human-random");
        let mut frames = 0;
        for frame in video.frames().unwrap() {
            let frame = frame.unwrap();
            let truth: crate::truth::FrameTruth =
                serde_json::from_value(video.ground_truth_at(frame.time_nanos).unwrap().clone())
                    .unwrap();
            assert_eq!(truth.frame_index as usize, frame.index);
            assert!(!truth.success);
            frames += 1;
        }
        assert_eq!(frames, 3);
        std::fs::remove_dir_all(&base).unwrap();
    }

    #[test]
    fn png_frames_equal_raw_ones_and_jpeg_ones_are_close() {
        let base = std::env::temp_dir().join(format!("geotask-sim-fmt-{}", std::process::id()));
        let frames = |format: ImageFormat| {
            let dir = base.join(format!("{format:?}"));
            let mut req = request(&dir, 2);
            req.videos = 1;
            req.image_format = format;
            generate(&req, None, &|| {}).unwrap();
            let video = geotask_dataset::Video::open(
                dir.join(req.file_name(0)),
                &geotask_dataset::VideoOptions::default(),
            )
            .unwrap();
            assert!(video.ground_truth_at(0).is_some());
            video
                .frames()
                .unwrap()
                .map(|f| f.unwrap().image.to_rgb8())
                .collect::<Vec<_>>()
        };
        let (raw, png, jpeg) = (
            frames(ImageFormat::Raw),
            frames(ImageFormat::Png),
            frames(ImageFormat::Jpeg),
        );
        assert_eq!(raw.len(), 4);
        assert_eq!(raw, png, "PNG is lossless");
        for (r, j) in raw.iter().zip(&jpeg) {
            let diff: f64 = r
                .as_raw()
                .iter()
                .zip(j.as_raw())
                .map(|(a, b)| f64::from(a.abs_diff(*b)))
                .sum::<f64>()
                / r.as_raw().len() as f64;
            assert!(diff > 0.0 && diff < 4.0, "mean |raw - jpeg| = {diff}");
        }
        std::fs::remove_dir_all(&base).unwrap();
    }

    #[test]
    fn jpeg_quality_changes_the_bytes_and_is_validated() {
        let base = std::env::temp_dir().join(format!("geotask-sim-q-{}", std::process::id()));
        let written = |quality: Option<u8>| {
            let dir = base.join(format!("{quality:?}"));
            let mut req = request(&dir, 3);
            (req.videos, req.frames) = (1, 2);
            req.image_format = ImageFormat::Jpeg;
            req.jpeg_quality = quality;
            generate(&req, None, &|| {}).unwrap()[0].bytes
        };
        let (default, q90, q98) = (written(None), written(Some(90)), written(Some(98)));
        assert_eq!(default, q90, "the default quality is JPEG_QUALITY");
        assert!(q98 > q90, "q 98 ({q98} B) not larger than q 90 ({q90} B)");
        let refused = |format: ImageFormat, quality: u8| {
            let mut req = request(&base, 3);
            req.image_format = format;
            req.jpeg_quality = Some(quality);
            match req.validate() {
                Err(Error::InvalidParameter { field, .. }) => field,
                other => panic!("q {quality} with {format:?}: {other:?}"),
            }
        };
        assert_eq!(refused(ImageFormat::Jpeg, 0), "jpeg_quality");
        assert_eq!(refused(ImageFormat::Jpeg, 101), "jpeg_quality");
        assert_eq!(refused(ImageFormat::Raw, 95), "jpeg_quality");
        std::fs::remove_dir_all(&base).unwrap();
    }
}
