//! [`Video`]: one demo video, from an MCAP file or a rosbag2 `.db3` bag (one image topic of
//! it) or a folder of frames, behind one interface.

use std::path::{Path, PathBuf};

use serde_json::Value;

use crate::calibration::CameraCalibration;
use crate::folder::FolderVideo;
use crate::reader::{DemoReader, Frame, ImageTopicInfo, ReadOptions, TimedJson};
use crate::{Error, FOLDER_TOPIC, Result};

/// How to open a [`Video`].
#[derive(Debug, Clone, PartialEq)]
pub struct VideoOptions {
    /// The image topic of an MCAP file or bag; `None` (default): the first image topic. For a
    /// folder of frames, `None` or [`FOLDER_TOPIC`].
    pub topic: Option<String>,
    /// Frame rate of a folder video (default [`FolderVideo::DEFAULT_FPS`]); ignored for MCAP
    /// and bags, whose frames carry their own times.
    pub fps: f64,
    /// Keep the frames before the first damage instead of failing (MCAP and bags only).
    pub salvage: bool,
}

impl Default for VideoOptions {
    fn default() -> Self {
        Self {
            topic: None,
            fps: FolderVideo::DEFAULT_FPS,
            salvage: false,
        }
    }
}

#[derive(Debug)]
enum Inner {
    Reader {
        reader: DemoReader,
        info: ImageTopicInfo,
    },
    Folder(FolderVideo),
}

/// A demo video: frames with timestamps, plus the metadata, intrinsics and ground truth that
/// came with it.
#[derive(Debug)]
pub struct Video {
    path: PathBuf,
    inner: Inner,
    calibration: Option<CameraCalibration>,
}

impl Video {
    /// Opens a `.mcap` file, a rosbag2 bag (a `.db3` file, or a folder with `metadata.yaml`
    /// or `.db3` files: [`crate::rosbag2`]) or a folder of frames.
    pub fn open(path: impl AsRef<Path>, options: &VideoOptions) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        if path.is_dir() && !crate::rosbag2::is_bag_dir(&path) {
            if let Some(t) = options.topic.as_deref()
                && t != FOLDER_TOPIC
            {
                return Err(Error::MissingTopic {
                    path,
                    topic: t.into(),
                    detail: format!("a folder video has one topic, `{FOLDER_TOPIC}`"),
                });
            }
            let folder = FolderVideo::open(&path, options.fps)?;
            let calibration = folder.calibration().cloned();
            return Ok(Self {
                path,
                inner: Inner::Folder(folder),
                calibration,
            });
        }
        let reader = DemoReader::open_with(
            &path,
            ReadOptions {
                salvage: options.salvage,
            },
        )?;
        let info = reader.image_topic(options.topic.as_deref())?;
        let calibration = reader
            .camera_info()
            .map(|c| CameraCalibration::from_camera_info(&c.header.frame_id, c));
        Ok(Self {
            path,
            inner: Inner::Reader { reader, info },
            calibration,
        })
    }

    /// The file or folder.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The image topic read ([`FOLDER_TOPIC`] for a folder).
    pub fn topic(&self) -> &str {
        match &self.inner {
            Inner::Reader { info, .. } => &info.topic,
            Inner::Folder(_) => FOLDER_TOPIC,
        }
    }

    /// Number of frames (before the damage, in salvage mode).
    pub fn len(&self) -> usize {
        match &self.inner {
            Inner::Reader { info, .. } => usize::try_from(info.frames).unwrap_or(usize::MAX),
            Inner::Folder(f) => f.files().len(),
        }
    }

    /// Whether the video has no frames (never true for an opened video).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The frames in time order, decoded.
    pub fn frames(&self) -> Result<Box<dyn Iterator<Item = Result<Frame>> + '_>> {
        match &self.inner {
            Inner::Reader { reader, info } => Ok(Box::new(reader.frames(Some(&info.topic))?)),
            Inner::Folder(f) => Ok(Box::new(f.frames())),
        }
    }

    /// The metadata object (MCAP or bag: [`crate::METADATA_TOPIC`]; folder: `metadata.json`).
    pub fn metadata(&self) -> Option<&Value> {
        match &self.inner {
            Inner::Reader { reader, .. } => reader.metadata(),
            Inner::Folder(f) => f.metadata(),
        }
    }

    /// The intrinsics (MCAP or bag: the first camera-info message, named by its frame id; folder:
    /// `camera_info.yaml`).
    pub fn calibration(&self) -> Option<&CameraCalibration> {
        self.calibration.as_ref()
    }

    /// The per-frame ground truth (empty for a folder).
    pub fn ground_truth(&self) -> &[TimedJson] {
        match &self.inner {
            Inner::Reader { reader, .. } => reader.ground_truth(),
            Inner::Folder(_) => &[],
        }
    }

    /// The ground truth logged at exactly a frame's time.
    pub fn ground_truth_at(&self, time_nanos: u64) -> Option<&Value> {
        match &self.inner {
            Inner::Reader { reader, .. } => reader.ground_truth_at(time_nanos),
            Inner::Folder(_) => None,
        }
    }

    /// The reader underneath, of the MCAP file or bag (`None` for a folder of frames).
    pub fn reader(&self) -> Option<&DemoReader> {
        match &self.inner {
            Inner::Reader { reader, .. } => Some(reader),
            Inner::Folder(_) => None,
        }
    }

    /// In salvage mode, what damaged the file.
    pub fn damage(&self) -> Option<&Error> {
        self.reader().and_then(DemoReader::damage)
    }
}
