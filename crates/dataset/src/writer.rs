//! [`DemoWriter`]: writes a demo set as one chunked, compressed, indexed MCAP file, atomically
//! (a temporary file beside the target, renamed into place by [`DemoWriter::finish`]).

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use image::DynamicImage;
use serde_json::Value;

use crate::joint_state::{JOINT_STATE_SCHEMA, JointState, joint_state_schema_text};
use crate::msgs::{
    self, CAMERA_INFO_SCHEMA, CDR, COMPRESSED_IMAGE_SCHEMA, CameraInfo, CompressedImage, Header,
    IMAGE_SCHEMA, Image, ImageView, PixelEncoding, ROS2MSG, Time,
};
use crate::{
    CAMERA_INFO_TOPIC, COMPRESSED_IMAGE_TOPIC, Error, GROUND_TRUTH_SCHEMA, GROUND_TRUTH_TOPIC,
    IMAGE_TOPIC, JSON, JSONSCHEMA, METADATA_SCHEMA, METADATA_TOPIC, Result,
};

/// Chunk compression of a written file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Compression {
    /// zstd (the default; best ratio, what `ros2 bag record -s mcap` uses by default).
    #[default]
    Zstd,
    /// lz4 (faster, larger).
    Lz4,
    /// Chunks stored uncompressed.
    None,
}

/// Options of a [`DemoWriter`]. Build with [`WriterOptions::new`] (validated) or take
/// [`WriterOptions::default`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WriterOptions {
    compression: Compression,
    chunk_size_bytes: u64,
    frame_id: String,
    zstd_level: u32,
}

impl Default for WriterOptions {
    /// zstd, 4 MiB chunks, frame id `camera_optical_frame`.
    fn default() -> Self {
        Self {
            compression: Compression::Zstd,
            chunk_size_bytes: Self::DEFAULT_CHUNK_SIZE_BYTES,
            frame_id: "camera_optical_frame".into(),
            zstd_level: 0,
        }
    }
}

impl WriterOptions {
    /// Default target uncompressed chunk size: 4 MiB (a few 640x480 RGB frames per chunk).
    pub const DEFAULT_CHUNK_SIZE_BYTES: u64 = 4 * 1024 * 1024;

    /// Validated options: `chunk_size_bytes` in 1 KiB ..= 1 GiB (a chunk closes once its
    /// uncompressed contents pass it), `frame_id` non-empty (written into every message header).
    pub fn new(
        compression: Compression,
        chunk_size_bytes: u64,
        frame_id: impl Into<String>,
    ) -> Result<Self> {
        if !(1024..=1 << 30).contains(&chunk_size_bytes) {
            return Err(Error::InvalidParameter {
                field: "chunk_size_bytes",
                detail: format!("{chunk_size_bytes} is outside 1024 ..= 1073741824"),
            });
        }
        let frame_id = frame_id.into();
        if frame_id.is_empty() {
            return Err(Error::InvalidParameter {
                field: "frame_id",
                detail: "must not be empty".into(),
            });
        }
        Ok(Self {
            compression,
            chunk_size_bytes,
            frame_id,
            zstd_level: 0,
        })
    }

    /// The same options with zstd compression level `level` in 1 ..= 19 (0: zstd's default,
    /// 3). On noisy rendered camera frames level 1 takes a small part of level 3's time for
    /// about 2% more bytes; ignored unless the compression is [`Compression::Zstd`].
    pub fn with_zstd_level(mut self, level: u32) -> Result<Self> {
        if level > 19 {
            return Err(Error::InvalidParameter {
                field: "zstd_level",
                detail: format!("{level} is outside 0 ..= 19"),
            });
        }
        self.zstd_level = level;
        Ok(self)
    }

    /// The zstd compression level (0: zstd's default).
    pub fn zstd_level(&self) -> u32 {
        self.zstd_level
    }

    /// The chunk compression.
    pub fn compression(&self) -> Compression {
        self.compression
    }

    /// The target uncompressed chunk size in bytes.
    pub fn chunk_size_bytes(&self) -> u64 {
        self.chunk_size_bytes
    }

    /// The header frame id of written messages.
    pub fn frame_id(&self) -> &str {
        &self.frame_id
    }
}

/// Image compression for [`DemoWriter::write_compressed_image`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CompressedFormat {
    /// Lossless PNG.
    Png,
    /// JPEG at the given quality, 1..=100.
    Jpeg {
        /// Quality 1..=100.
        quality: u8,
    },
}

/// What [`DemoWriter::finish`] wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WriteSummary {
    /// The final path.
    pub path: PathBuf,
    /// Messages per topic.
    pub messages: BTreeMap<String, u64>,
    /// File size in bytes.
    pub bytes: u64,
}

struct Channel {
    id: u16,
    last_time_nanos: Option<u64>,
    count: u64,
}

/// Writes one demo set file. Messages on each topic must come in non-decreasing time order;
/// times are nanoseconds (MCAP log time = publish time = header stamp).
///
/// ```
/// # fn main() -> geotask_dataset::Result<()> {
/// use geotask_dataset::{DemoWriter, WriterOptions};
/// let dir = std::env::temp_dir().join(format!("geotask-doc-writer-{}", std::process::id()));
/// std::fs::create_dir_all(&dir).unwrap();
/// let path = dir.join("demo.mcap");
/// let mut w = DemoWriter::create(&path, WriterOptions::default())?;
/// w.write_metadata(&serde_json::json!({"task": "sorting", "seed": 7}))?;
/// let frame = image::DynamicImage::ImageRgb8(image::RgbImage::new(8, 6));
/// w.write_image(0, &frame)?;
/// w.write_ground_truth(0, &serde_json::json!({"target_px": [3.0, 2.0]}))?;
/// let summary = w.finish()?;
/// assert_eq!(summary.messages["/camera/image_raw"], 1);
/// # std::fs::remove_dir_all(&dir).unwrap();
/// # Ok(()) }
/// ```
pub struct DemoWriter {
    path: PathBuf,
    temp_path: PathBuf,
    writer: Option<mcap::Writer<BufWriter<geotask_atomic::AtomicFile>>>,
    options: WriterOptions,
    channels: BTreeMap<String, Channel>,
    schemas: BTreeMap<String, u16>,
}

impl std::fmt::Debug for DemoWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DemoWriter")
            .field("path", &self.path)
            .field("temp_path", &self.temp_path)
            .field("options", &self.options)
            .finish_non_exhaustive()
    }
}

impl DemoWriter {
    /// Starts writing `path` (through a temporary file in the same folder; `path` itself is
    /// only replaced by [`finish`](Self::finish)).
    pub fn create(path: impl AsRef<Path>, options: WriterOptions) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        let file = geotask_atomic::AtomicFile::create(&path).map_err(|source| Error::Io {
            path: path.clone(),
            action: "creating the temporary file for",
            source,
        })?;
        let temp_path = file.temp_path().to_path_buf();
        let compression = match options.compression {
            Compression::Zstd => Some(mcap::Compression::Zstd),
            Compression::Lz4 => Some(mcap::Compression::Lz4),
            Compression::None => None,
        };
        let write_options = mcap::WriteOptions::new()
            .compression(compression)
            .chunk_size(Some(options.chunk_size_bytes))
            .use_chunks(true)
            // Single-threaded compression: same input, same bytes, and no thread fan-out on a
            // shared 2-core machine.
            .compression_threads(0)
            .compression_level(match options.compression {
                Compression::Zstd => options.zstd_level,
                _ => 0,
            })
            .library(format!("geotask-dataset/{}", env!("CARGO_PKG_VERSION")));
        // On error the temporary file is removed with the dropped `AtomicFile`.
        let writer = write_options
            .create(BufWriter::new(file))
            .map_err(|e| Error::from_mcap(&temp_path, e))?;
        Ok(Self {
            path,
            temp_path,
            writer: Some(writer),
            options,
            channels: BTreeMap::new(),
            schemas: BTreeMap::new(),
        })
    }

    /// The final path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn mcap(&mut self) -> Result<&mut mcap::Writer<BufWriter<geotask_atomic::AtomicFile>>> {
        let path = self.path.clone();
        self.writer.as_mut().ok_or_else(|| Error::InvalidMessage {
            path,
            topic: String::new(),
            detail: "the writer has already failed".into(),
        })
    }

    fn header(&self, time_nanos: u64, topic: &str) -> Result<Header> {
        let stamp = Time::from_nanos(time_nanos).ok_or_else(|| Error::InvalidMessage {
            path: self.path.clone(),
            topic: topic.into(),
            detail: format!("time {time_nanos} ns does not fit a ROS time (int32 seconds)"),
        })?;
        Ok(Header {
            stamp,
            frame_id: self.options.frame_id.clone(),
        })
    }

    /// Registers (once) and returns the channel of `topic`.
    fn channel(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema_encoding: &str,
        schema_data: &[u8],
        message_encoding: &str,
    ) -> Result<u16> {
        if let Some(c) = self.channels.get(topic) {
            return Ok(c.id);
        }
        let path = self.path.clone();
        let key = format!(
            "{schema_encoding}\u{0}{schema_name}\u{0}{}",
            schema_data.len()
        );
        let schema_id = match self.schemas.get(&key) {
            Some(&id) => id,
            None => {
                let id = self
                    .mcap()?
                    .add_schema(schema_name, schema_encoding, schema_data)
                    .map_err(|e| Error::from_mcap(&path, e))?;
                self.schemas.insert(key, id);
                id
            }
        };
        let id = self
            .mcap()?
            .add_channel(schema_id, topic, message_encoding, &BTreeMap::new())
            .map_err(|e| Error::from_mcap(&path, e))?;
        self.channels.insert(
            topic.to_string(),
            Channel {
                id,
                last_time_nanos: None,
                count: 0,
            },
        );
        Ok(id)
    }

    fn write_message(&mut self, topic: &str, time_nanos: u64, data: &[u8]) -> Result<()> {
        let path = self.path.clone();
        let channel = self
            .channels
            .get_mut(topic)
            .ok_or_else(|| Error::InvalidMessage {
                path: path.clone(),
                topic: topic.into(),
                detail: "channel not registered".into(),
            })?;
        if let Some(last) = channel.last_time_nanos
            && time_nanos < last
        {
            return Err(Error::InvalidMessage {
                path,
                topic: topic.into(),
                detail: format!("time {time_nanos} ns is before the previous message ({last} ns)"),
            });
        }
        let header = mcap::records::MessageHeader {
            channel_id: channel.id,
            sequence: u32::try_from(channel.count).unwrap_or(u32::MAX),
            log_time: time_nanos,
            publish_time: time_nanos,
        };
        channel.last_time_nanos = Some(time_nanos);
        channel.count += 1;
        let result = self.mcap()?.write_to_known_channel(&header, data);
        result.map_err(|e| Error::from_mcap(&path, e))
    }

    fn cdr_error(&self, topic: &str, e: crate::cdr::CdrError) -> Error {
        Error::InvalidMessage {
            path: self.path.clone(),
            topic: topic.into(),
            detail: e.to_string(),
        }
    }

    /// Writes the demo set's metadata (task, object, video kind, seed, generator version, ...:
    /// the producer defines the content) on [`METADATA_TOPIC`] at time 0. It must be a JSON
    /// object and is written at most once.
    pub fn write_metadata(&mut self, metadata: &Value) -> Result<()> {
        let path = self.path.clone();
        if !metadata.is_object() {
            return Err(Error::InvalidMessage {
                path,
                topic: METADATA_TOPIC.into(),
                detail: "metadata must be a JSON object".into(),
            });
        }
        if self.channels.contains_key(METADATA_TOPIC) {
            return Err(Error::InvalidMessage {
                path,
                topic: METADATA_TOPIC.into(),
                detail: "metadata was already written".into(),
            });
        }
        let schema = crate::metadata_json_schema().to_string();
        self.channel(
            METADATA_TOPIC,
            METADATA_SCHEMA,
            JSONSCHEMA,
            schema.as_bytes(),
            JSON,
        )?;
        let bytes = metadata.to_string();
        self.write_message(METADATA_TOPIC, 0, bytes.as_bytes())
    }

    /// Writes the ground truth of the frame at `time_nanos` (a JSON object defined by the
    /// producer, e.g. the simulator) on [`GROUND_TRUTH_TOPIC`].
    pub fn write_ground_truth(&mut self, time_nanos: u64, ground_truth: &Value) -> Result<()> {
        let schema = crate::ground_truth_json_schema();
        self.write_json(
            GROUND_TRUTH_TOPIC,
            GROUND_TRUTH_SCHEMA,
            &schema,
            time_nanos,
            ground_truth,
        )
    }

    /// Writes a JSON object on any topic with a `jsonschema` schema (registered by the first
    /// message on the topic; later messages on the topic reuse it).
    pub fn write_json(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema: &Value,
        time_nanos: u64,
        value: &Value,
    ) -> Result<()> {
        let schema_text = schema.to_string();
        self.write_json_with_schema_text(topic, schema_name, &schema_text, time_nanos, value)
    }

    /// Writes a JSON object on any topic with a `jsonschema` schema given as text, stored
    /// byte for byte (a published schema document, e.g. Foxglove's `foxglove.ImageAnnotations`,
    /// which viewers recognise by `schema_name`). The schema is registered by the first message
    /// on the topic; later messages on the topic reuse it.
    pub fn write_json_with_schema_text(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema_text: &str,
        time_nanos: u64,
        value: &Value,
    ) -> Result<()> {
        if !value.is_object() {
            return Err(Error::InvalidMessage {
                path: self.path.clone(),
                topic: topic.into(),
                detail: "a JSON message must be an object".into(),
            });
        }
        self.channel(topic, schema_name, JSONSCHEMA, schema_text.as_bytes(), JSON)?;
        let bytes = value.to_string();
        self.write_message(topic, time_nanos, bytes.as_bytes())
    }

    /// Writes a `sensor_msgs/msg/JointState` on `topic` (ROS drivers use `/joint_states`). The
    /// header stamp is set from `time_nanos`; the frame id is left as given (joint states
    /// usually have none).
    pub fn write_joint_state(
        &mut self,
        topic: &str,
        time_nanos: u64,
        state: &JointState,
    ) -> Result<()> {
        let mut state = state.clone();
        state.header.stamp = self.header(time_nanos, topic)?.stamp;
        let bytes = state.encode().map_err(|e| self.cdr_error(topic, e))?;
        let schema = joint_state_schema_text();
        self.channel(topic, JOINT_STATE_SCHEMA, ROS2MSG, schema.as_bytes(), CDR)?;
        self.write_message(topic, time_nanos, &bytes)
    }

    /// Writes camera intrinsics on [`CAMERA_INFO_TOPIC`]. The header stamp and frame id are
    /// set from `time_nanos` and the writer's frame id.
    pub fn write_camera_info(&mut self, time_nanos: u64, info: &CameraInfo) -> Result<()> {
        let mut info = info.clone();
        info.header = self.header(time_nanos, CAMERA_INFO_TOPIC)?;
        let bytes = info
            .encode()
            .map_err(|e| self.cdr_error(CAMERA_INFO_TOPIC, e))?;
        let schema = msgs::camera_info_schema_text();
        self.channel(
            CAMERA_INFO_TOPIC,
            CAMERA_INFO_SCHEMA,
            ROS2MSG,
            schema.as_bytes(),
            CDR,
        )?;
        self.write_message(CAMERA_INFO_TOPIC, time_nanos, &bytes)
    }

    /// Writes a frame on [`IMAGE_TOPIC`] as `sensor_msgs/msg/Image`: `Rgb8` as `rgb8`,
    /// `Luma8` as `mono8`, `Rgba8` as `rgba8`, `Luma16` as `mono16` (little-endian). Other
    /// buffer types are an error (convert first).
    pub fn write_image(&mut self, time_nanos: u64, frame: &DynamicImage) -> Result<()> {
        let wide;
        let (encoding, data): (PixelEncoding, &[u8]) = match frame {
            DynamicImage::ImageRgb8(b) => (PixelEncoding::Rgb8, b.as_raw()),
            DynamicImage::ImageLuma8(b) => (PixelEncoding::Mono8, b.as_raw()),
            DynamicImage::ImageRgba8(b) => (PixelEncoding::Rgba8, b.as_raw()),
            DynamicImage::ImageLuma16(b) => {
                wide = b
                    .as_raw()
                    .iter()
                    .flat_map(|v| v.to_le_bytes())
                    .collect::<Vec<u8>>();
                (PixelEncoding::Mono16, &wide)
            }
            other => {
                return Err(Error::InvalidMessage {
                    path: self.path.clone(),
                    topic: IMAGE_TOPIC.into(),
                    detail: format!(
                        "cannot store a {:?} buffer; convert to Rgb8, Luma8, Rgba8 or Luma16",
                        other.color()
                    ),
                });
            }
        };
        let width = frame.width();
        let step = u32::try_from(width as usize * encoding.bytes_per_pixel()).map_err(|_| {
            Error::InvalidMessage {
                path: self.path.clone(),
                topic: IMAGE_TOPIC.into(),
                detail: format!("row of {width} pixels is too long"),
            }
        })?;
        let view = ImageView {
            header: Header::default(),
            height: frame.height(),
            width,
            encoding: encoding.as_str().into(),
            is_bigendian: 0,
            step,
            data,
        };
        self.write_image_view(IMAGE_TOPIC, time_nanos, view)
    }

    /// Writes a ready-made `sensor_msgs/msg/Image` on `topic` (any of the pixel encodings of
    /// [`PixelEncoding`], e.g. `bgr8` from a camera driver). Checks that `step` covers a row and
    /// that `data` holds exactly `step * height` bytes. The header stamp and frame id are set
    /// from `time_nanos` and the writer's frame id.
    pub fn write_image_message(
        &mut self,
        topic: &str,
        time_nanos: u64,
        image: &Image,
    ) -> Result<()> {
        self.write_image_view(topic, time_nanos, image.view())
    }

    fn write_image_view(
        &mut self,
        topic: &str,
        time_nanos: u64,
        mut image: ImageView<'_>,
    ) -> Result<()> {
        let invalid = |detail: String| Error::InvalidMessage {
            path: self.path.clone(),
            topic: topic.into(),
            detail,
        };
        let encoding = PixelEncoding::parse(&image.encoding)
            .ok_or_else(|| invalid(format!("unsupported pixel encoding `{}`", image.encoding)))?;
        let row = image.width as usize * encoding.bytes_per_pixel();
        if (image.step as usize) < row {
            return Err(invalid(format!(
                "step {} is shorter than a row of {} {} pixels ({row} bytes)",
                image.step,
                image.width,
                encoding.as_str()
            )));
        }
        let expected = image.step as usize * image.height as usize;
        if image.data.len() != expected {
            return Err(invalid(format!(
                "data holds {} bytes but step {} x height {} = {expected}",
                image.data.len(),
                image.step,
                image.height
            )));
        }
        image.header = self.header(time_nanos, topic)?;
        let bytes = image.encode().map_err(|e| self.cdr_error(topic, e))?;
        let schema = msgs::image_schema_text();
        self.channel(topic, IMAGE_SCHEMA, ROS2MSG, schema.as_bytes(), CDR)?;
        self.write_message(topic, time_nanos, &bytes)
    }

    /// Writes a frame as `sensor_msgs/msg/CompressedImage` (PNG or JPEG) on
    /// [`COMPRESSED_IMAGE_TOPIC`]. JPEG stores no alpha: `Rgba8` frames are written as RGB.
    pub fn write_compressed_image(
        &mut self,
        time_nanos: u64,
        frame: &DynamicImage,
        format: CompressedFormat,
    ) -> Result<()> {
        let topic = COMPRESSED_IMAGE_TOPIC;
        let mut data = Vec::new();
        let (name, result) = match format {
            CompressedFormat::Png => (
                "png",
                frame.write_with_encoder(image::codecs::png::PngEncoder::new(&mut data)),
            ),
            CompressedFormat::Jpeg { quality } => {
                if !(1..=100).contains(&quality) {
                    return Err(Error::InvalidParameter {
                        field: "jpeg quality",
                        detail: format!("{quality} is outside 1..=100"),
                    });
                }
                let rgb_or_grey = match frame {
                    DynamicImage::ImageLuma8(_) => frame.clone(),
                    _ => DynamicImage::ImageRgb8(frame.to_rgb8()),
                };
                (
                    "jpeg",
                    rgb_or_grey.write_with_encoder(
                        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut data, quality),
                    ),
                )
            }
        };
        result.map_err(|e| Error::InvalidMessage {
            path: self.path.clone(),
            topic: topic.into(),
            detail: format!("cannot encode {name}: {e}"),
        })?;
        let msg = CompressedImage {
            header: self.header(time_nanos, topic)?,
            format: name.into(),
            data,
        };
        let bytes = msg.encode().map_err(|e| self.cdr_error(topic, e))?;
        let schema = msgs::compressed_image_schema_text();
        self.channel(
            topic,
            COMPRESSED_IMAGE_SCHEMA,
            ROS2MSG,
            schema.as_bytes(),
            CDR,
        )?;
        self.write_message(topic, time_nanos, &bytes)
    }

    /// Finishes the file (last chunk, summary with statistics, chunk and message indexes,
    /// footer), syncs it to disk and renames it to its final path.
    pub fn finish(mut self) -> Result<WriteSummary> {
        let path = self.path.clone();
        let temp = self.temp_path.clone();
        let writer = self.writer.take().ok_or_else(|| Error::InvalidMessage {
            path: path.clone(),
            topic: String::new(),
            detail: "the writer has already failed".into(),
        })?;
        // On error nothing is left behind (the dropped `AtomicFile` removes its temporary
        // file) and the target keeps its old contents.
        let bytes = Self::close(writer, &temp, &path)?;
        let messages = self
            .channels
            .iter()
            .map(|(t, c)| (t.clone(), c.count))
            .collect();
        Ok(WriteSummary {
            path,
            messages,
            bytes,
        })
    }

    /// Writes the summary, syncs, renames; returns the file size.
    fn close(
        mut writer: mcap::Writer<BufWriter<geotask_atomic::AtomicFile>>,
        temp: &Path,
        path: &Path,
    ) -> Result<u64> {
        writer.finish().map_err(|e| Error::from_mcap(temp, e))?;
        let file = writer.into_inner().into_inner().map_err(|e| Error::Io {
            path: temp.to_path_buf(),
            action: "flushing",
            source: e.into_error(),
        })?;
        file.commit().map_err(|source| Error::Io {
            path: path.to_path_buf(),
            action: "syncing and renaming the temporary file into place",
            source,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zstd_level_is_validated() {
        assert_eq!(WriterOptions::default().zstd_level(), 0);
        let o = WriterOptions::default().with_zstd_level(1).unwrap();
        assert_eq!(o.zstd_level(), 1);
        assert!(WriterOptions::default().with_zstd_level(20).is_err());
    }

    #[test]
    fn joint_states_and_verbatim_json_schemas_read_back() {
        let dir = std::env::temp_dir().join(format!("geotask-writer-js-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("log.mcap");
        // Keys out of alphabetical order and odd spacing: stored as given.
        let schema = "{\"title\": \"x.Y\",  \"type\": \"object\"}";
        let state = JointState {
            name: vec!["joint_1".into(), "joint_2".into()],
            position: vec![0.5, -0.25],
            velocity: vec![0.1, 0.0],
            ..JointState::default()
        };
        let mut w = DemoWriter::create(&path, WriterOptions::default()).unwrap();
        w.write_joint_state("/joint_states", 1_500_000_000, &state)
            .unwrap();
        w.write_json_with_schema_text("/a", "x.Y", schema, 7, &serde_json::json!({"v": 1}))
            .unwrap();
        assert!(
            w.write_json_with_schema_text("/a", "x.Y", schema, 8, &serde_json::json!([1]))
                .is_err()
        );
        w.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let mut seen = 0;
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            let s = m.channel.schema.as_ref().unwrap();
            match m.channel.topic.as_str() {
                "/joint_states" => {
                    assert_eq!(s.name, JOINT_STATE_SCHEMA);
                    assert_eq!(s.encoding, ROS2MSG);
                    assert_eq!(m.channel.message_encoding, CDR);
                    let got = JointState::decode(&m.data).unwrap();
                    assert_eq!(
                        got.header.stamp,
                        Time {
                            sec: 1,
                            nanosec: 500_000_000
                        }
                    );
                    assert_eq!(got.position, state.position);
                    assert_eq!(got.name, state.name);
                }
                "/a" => {
                    assert_eq!(s.encoding, JSONSCHEMA);
                    assert_eq!(&s.data[..], schema.as_bytes());
                    assert_eq!(m.log_time, 7);
                }
                other => panic!("unexpected topic {other}"),
            }
            seen += 1;
        }
        assert_eq!(seen, 2);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
