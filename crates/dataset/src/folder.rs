//! A folder of numbered PNG/JPEG frames read as a video: files in natural order
//! (`frame2.png` before `frame10.png`), timestamps `index / fps`.
//!
//! A `camera_info.yaml` in the folder is read as the intrinsics and a `metadata.json` as the
//! metadata; other files are ignored.

use std::cmp::Ordering;
use std::path::{Path, PathBuf};

use image::DynamicImage;
use serde_json::Value;

use crate::calibration::CameraCalibration;
use crate::reader::Frame;
use crate::{Error, FOLDER_TOPIC, Result};

/// Compares file names the way a person numbers frames: runs of digits compare as numbers
/// (`2 < 10`), everything else byte-wise; on a tie, fewer leading zeros first, then byte-wise.
pub fn natural_cmp(a: &str, b: &str) -> Ordering {
    fn runs(s: &str) -> Vec<(bool, &str)> {
        let mut out = Vec::new();
        let mut start = 0;
        let bytes = s.as_bytes();
        for i in 1..=bytes.len() {
            if i == bytes.len() || bytes[i].is_ascii_digit() != bytes[start].is_ascii_digit() {
                out.push((bytes[start].is_ascii_digit(), &s[start..i]));
                start = i;
            }
        }
        out
    }
    let (ra, rb) = (runs(a), runs(b));
    for ((da, sa), (db, sb)) in ra.iter().zip(rb.iter()) {
        let ord = if *da && *db {
            let ta = sa.trim_start_matches('0');
            let tb = sb.trim_start_matches('0');
            ta.len()
                .cmp(&tb.len())
                .then_with(|| ta.cmp(tb))
                .then_with(|| sa.len().cmp(&sb.len()))
        } else {
            sa.cmp(sb)
        };
        if ord != Ordering::Equal {
            return ord;
        }
    }
    ra.len().cmp(&rb.len()).then_with(|| a.cmp(b))
}

fn frame_format(path: &Path) -> Option<image::ImageFormat> {
    let ext = path.extension()?.to_str()?.to_ascii_lowercase();
    match ext.as_str() {
        "png" => Some(image::ImageFormat::Png),
        "jpg" | "jpeg" => Some(image::ImageFormat::Jpeg),
        _ => None,
    }
}

/// A folder video.
#[derive(Debug, Clone)]
pub struct FolderVideo {
    dir: PathBuf,
    files: Vec<PathBuf>,
    fps: f64,
    calibration: Option<CameraCalibration>,
    metadata: Option<Value>,
}

impl FolderVideo {
    /// Default frame rate of a folder video (the thesis's camera: 30 fps).
    pub const DEFAULT_FPS: f64 = 30.0;

    /// Lists the frames of `dir`. `fps` must be finite and positive.
    pub fn open(dir: impl AsRef<Path>, fps: f64) -> Result<Self> {
        let dir = dir.as_ref().to_path_buf();
        if !(fps.is_finite() && fps > 0.0) {
            return Err(Error::InvalidParameter {
                field: "fps",
                detail: format!("{fps} is not a finite positive frame rate"),
            });
        }
        let io = |action: &'static str| {
            let dir = dir.clone();
            move |source| Error::Io {
                path: dir,
                action,
                source,
            }
        };
        let mut files = Vec::new();
        for entry in std::fs::read_dir(&dir).map_err(io("listing"))? {
            let path = entry.map_err(io("listing"))?.path();
            if path.is_file() && frame_format(&path).is_some() {
                files.push(path);
            }
        }
        if files.is_empty() {
            return Err(Error::EmptyFolder { path: dir });
        }
        files.sort_by(|a, b| {
            let na = a
                .file_name()
                .map(|n| n.to_string_lossy())
                .unwrap_or_default();
            let nb = b
                .file_name()
                .map(|n| n.to_string_lossy())
                .unwrap_or_default();
            natural_cmp(&na, &nb)
        });
        let yaml = dir.join("camera_info.yaml");
        let calibration = if yaml.is_file() {
            Some(CameraCalibration::read(&yaml)?)
        } else {
            None
        };
        let meta = dir.join("metadata.json");
        let metadata = if meta.is_file() {
            let text = std::fs::read(&meta).map_err(|source| Error::Io {
                path: meta.clone(),
                action: "reading",
                source,
            })?;
            Some(serde_json::from_slice(&text).map_err(|e| Error::Json {
                path: meta.clone(),
                topic: FOLDER_TOPIC.into(),
                index: 0,
                detail: e.to_string(),
            })?)
        } else {
            None
        };
        Ok(Self {
            dir,
            files,
            fps,
            calibration,
            metadata,
        })
    }

    /// The folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The frame files in video order.
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }

    /// The frame rate used for timestamps.
    pub fn fps(&self) -> f64 {
        self.fps
    }

    /// `camera_info.yaml` of the folder, if there is one.
    pub fn calibration(&self) -> Option<&CameraCalibration> {
        self.calibration.as_ref()
    }

    /// `metadata.json` of the folder, if there is one.
    pub fn metadata(&self) -> Option<&Value> {
        self.metadata.as_ref()
    }

    /// Timestamp of frame `index` in nanoseconds: `round(index * 1e9 / fps)`.
    pub fn time_nanos(&self, index: usize) -> u64 {
        // Precision: exact for any realistic video length (< 2^53 ns ~ 104 days).
        let t = (index as f64 * 1e9 / self.fps).round();
        if t >= u64::MAX as f64 {
            u64::MAX
        } else {
            t as u64
        }
    }

    /// Decodes frame `index`.
    pub fn frame(&self, index: usize) -> Result<Frame> {
        let path = self
            .files
            .get(index)
            .ok_or_else(|| Error::InvalidParameter {
                field: "frame index",
                detail: format!("{index} >= {} frames", self.files.len()),
            })?;
        let format = frame_format(path).unwrap_or(image::ImageFormat::Png);
        let bytes = std::fs::read(path).map_err(|source| Error::Io {
            path: path.clone(),
            action: "reading",
            source,
        })?;
        let image = image::load_from_memory_with_format(&bytes, format).map_err(|e| {
            Error::ImageDecode {
                path: path.clone(),
                topic: FOLDER_TOPIC.into(),
                index,
                detail: e.to_string(),
            }
        })?;
        let image = match image {
            DynamicImage::ImageLuma8(_)
            | DynamicImage::ImageRgb8(_)
            | DynamicImage::ImageRgba8(_)
            | DynamicImage::ImageLuma16(_) => image,
            other => DynamicImage::ImageRgb8(other.to_rgb8()),
        };
        let time_nanos = self.time_nanos(index);
        Ok(Frame {
            index,
            time_nanos,
            stamp: crate::msgs::Time::from_nanos(time_nanos).unwrap_or_default(),
            encoding: if format == image::ImageFormat::Png {
                "png".into()
            } else {
                "jpeg".into()
            },
            image,
        })
    }

    /// Decodes every frame in order.
    pub fn frames(&self) -> impl Iterator<Item = Result<Frame>> + '_ {
        (0..self.files.len()).map(|i| self.frame(i))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn natural_order() {
        let mut names = vec![
            "frame10.png",
            "frame2.png",
            "frame1.png",
            "frame002.png",
            "frame02.png",
            "a.png",
            "frame1b.png",
        ];
        names.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(
            names,
            vec![
                "a.png",
                "frame1.png",
                "frame1b.png",
                "frame2.png",
                "frame02.png",
                "frame002.png",
                "frame10.png",
            ]
        );
    }

    #[test]
    fn rejects_bad_fps() {
        for fps in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(matches!(
                FolderVideo::open(".", fps),
                Err(Error::InvalidParameter { field: "fps", .. })
            ));
        }
    }
}
