//! Demo sets: the videos every trainer learns from, as ROS 2-compatible MCAP files, rosbag2
//! sqlite3 bags (`.db3`, ROS 2 Humble's default storage) or folders of numbered PNG/JPEG frames
//! (DECISIONS §32).
//!
//! - Camera frames are `sensor_msgs/msg/Image` (`ros2msg` schema, CDR; `rgb8`, `bgr8`, `mono8`,
//!   `rgba8`, `bgra8`, `mono16`) on [`IMAGE_TOPIC`], so Foxglove opens the files and a bag from
//!   `ros2 bag record -s mcap` reads as a demo set; `sensor_msgs/msg/CompressedImage` (PNG,
//!   JPEG) is read and written too. Intrinsics are `sensor_msgs/msg/CameraInfo` on
//!   [`CAMERA_INFO_TOPIC`]; metadata and per-frame ground truth are JSON messages with a
//!   `jsonschema` schema on [`METADATA_TOPIC`] and [`GROUND_TRUTH_TOPIC`] (their content is the
//!   producer's: this crate carries them as opaque JSON objects). Robot logs add
//!   `sensor_msgs/msg/JointState` ([`JointState`]) and JSON messages with a published schema
//!   given as text ([`DemoWriter::write_json_with_schema_text`], e.g. Foxglove's image
//!   annotations).
//! - [`DemoWriter`] writes atomically, chunked and compressed, with summary and indexes.
//! - [`DemoReader`] validates a file in one streaming pass and iterates frames of an image
//!   topic in log-time order; [`Video`] opens a file, a bag or a folder alike.
//! - [`rosbag2`]: a `.db3` file or a bag folder (`metadata.yaml` + `*.db3`) reads through the
//!   same [`DemoReader`] (same validation, same salvage), the JSON topics carried as
//!   `std_msgs/msg/String`; [`write_db3_from`] writes an MCAP demo set as such a bag.
//! - [`CameraCalibration`] reads and writes the ROS `camera_info` YAML.
//!
//! ```
//! # fn main() -> geotask_dataset::Result<()> {
//! use geotask_dataset::{DemoWriter, Video, VideoOptions, WriterOptions};
//! let dir = std::env::temp_dir().join(format!("geotask-doc-lib-{}", std::process::id()));
//! std::fs::create_dir_all(&dir).unwrap();
//! let path = dir.join("demo.mcap");
//! let mut writer = DemoWriter::create(&path, WriterOptions::default())?;
//! writer.write_metadata(&serde_json::json!({"task": "insertion-pp", "seed": 1}))?;
//! for i in 0..3u8 {
//!     let frame = image::RgbImage::from_pixel(4, 2, image::Rgb([i, 0, 0]));
//!     let t = u64::from(i) * 33_333_333;
//!     writer.write_image(t, &image::DynamicImage::ImageRgb8(frame))?;
//!     writer.write_ground_truth(t, &serde_json::json!({"frame": i}))?;
//! }
//! writer.finish()?;
//!
//! let video = Video::open(&path, &VideoOptions::default())?;
//! assert_eq!(video.len(), 3);
//! let frames = video.frames()?.collect::<geotask_dataset::Result<Vec<_>>>()?;
//! assert_eq!(frames[2].time_nanos, 66_666_666);
//! assert_eq!(frames[2].image.to_rgb8().get_pixel(0, 0).0, [2, 0, 0]);
//! assert_eq!(video.ground_truth_at(frames[1].time_nanos).unwrap()["frame"], 1);
//! assert_eq!(video.metadata().unwrap()["task"], "insertion-pp");
//! # std::fs::remove_dir_all(&dir).unwrap();
//! # Ok(()) }
//! ```

pub mod calibration;
pub mod cdr;
mod error;
pub mod folder;
pub mod inspect;
pub mod joint_state;
pub mod msgs;
pub mod reader;
pub mod rosbag2;
pub mod video;
pub mod writer;

use std::path::Path;

pub use calibration::CameraCalibration;
pub use error::{Error, Result};
pub use folder::FolderVideo;
pub use inspect::Inspection;
pub use joint_state::JointState;
pub use msgs::{CameraInfo, CompressedImage, Header, Image, PixelEncoding, Time};
pub use reader::{DemoReader, Frame, Frames, ImageTopicInfo, ReadOptions, TimedJson, TopicInfo};
pub use rosbag2::{Db3Options, Db3Summary, is_bag_dir, write_db3_from};
pub use video::{Video, VideoOptions};
pub use writer::{CompressedFormat, Compression, DemoWriter, WriteSummary, WriterOptions};

/// Topic of raw camera frames (`sensor_msgs/msg/Image`), as a ROS camera driver names it.
pub const IMAGE_TOPIC: &str = "/camera/image_raw";
/// Topic of compressed frames (`sensor_msgs/msg/CompressedImage`), `image_transport`'s name.
pub const COMPRESSED_IMAGE_TOPIC: &str = "/camera/image_raw/compressed";
/// Topic of camera intrinsics (`sensor_msgs/msg/CameraInfo`).
pub const CAMERA_INFO_TOPIC: &str = "/camera/camera_info";
/// Topic of the demo set's metadata (one JSON object at time 0).
pub const METADATA_TOPIC: &str = "/geotask/metadata";
/// Topic of per-frame ground truth (one JSON object per frame, at the frame's log time).
pub const GROUND_TRUTH_TOPIC: &str = "/geotask/ground_truth";
/// Topic name under which a folder video reports its frames.
pub const FOLDER_TOPIC: &str = "frames";

/// Schema name of the metadata messages.
pub const METADATA_SCHEMA: &str = "geotask/Metadata";
/// Schema name of the ground-truth messages.
pub const GROUND_TRUTH_SCHEMA: &str = "geotask/GroundTruth";
/// Schema encoding of JSON schemas.
pub const JSONSCHEMA: &str = "jsonschema";
/// Message encoding of JSON messages.
pub const JSON: &str = "json";

/// The JSON schema stored with [`METADATA_TOPIC`]: an object; the usual fields are described,
/// none is required, others are allowed.
pub fn metadata_json_schema() -> serde_json::Value {
    serde_json::json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": METADATA_SCHEMA,
        "description": "What this demo set is: task, object, video kind, seed, generator.",
        "type": "object",
        "properties": {
            "task": {"type": "string", "description": "task name, e.g. sorting"},
            "object": {"type": "string", "description": "object instance, e.g. hammer-A"},
            "video_kind": {"type": "string", "description": "human demo, robot run, ..."},
            "seed": {"type": "integer", "description": "random seed of the generator"},
            "generator_version": {"type": "string", "description": "producer and version"}
        },
        "additionalProperties": true
    })
}

/// The JSON schema stored with [`GROUND_TRUTH_TOPIC`]: an object defined by the producer.
pub fn ground_truth_json_schema() -> serde_json::Value {
    serde_json::json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": GROUND_TRUTH_SCHEMA,
        "description": "Per-frame ground truth of the producer (e.g. the simulator): task-relevant parts, poses, joint states; logged at the frame's log time.",
        "type": "object",
        "additionalProperties": true
    })
}

/// Writes `bytes` to `path` atomically (`geotask_atomic`: a temporary file in the same
/// folder, synced, renamed into place).
pub(crate) fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    geotask_atomic::write(path, bytes).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        action: "writing atomically",
        source,
    })
}
