//! [`DemoReader`]: opens an MCAP demo set (ours or a `ros2 bag record -s mcap` bag) or a rosbag2
//! sqlite3 bag (`.db3`, [`crate::rosbag2`]), validates it in one streaming pass, and iterates
//! the frames of an image topic in log-time order.
//!
//! The validating pass checks chunk CRCs (before any message of the chunk is used), the data and
//! summary section CRCs, the end magic (MCAP; for a `.db3` file SQLite's own checks and every
//! row's types), every CDR message of the image and camera-info topics and every JSON message
//! of the metadata and ground-truth topics. In salvage mode the first damage ends the file:
//! everything before it is kept, nothing after it.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use image::{DynamicImage, ImageBuffer};
use serde::Serialize;
use serde_json::Value;

use crate::msgs::{
    CAMERA_INFO_SCHEMA, CDR, COMPRESSED_IMAGE_SCHEMA, CameraInfo, CompressedImage, IMAGE_SCHEMA,
    ImageView, PixelEncoding, STRING_SCHEMA, Time,
};
use crate::{Error, GROUND_TRUTH_TOPIC, JSON, METADATA_TOPIC, Result};

/// One channel of a file, as `inspect` reports it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct TopicInfo {
    /// Topic name.
    pub name: String,
    /// Schema name (`sensor_msgs/msg/Image`, ...; empty when the channel has no schema).
    pub schema: String,
    /// Message encoding (`cdr`, `json`, ...).
    pub encoding: String,
    /// Messages on the topic (before the damage, in salvage mode).
    pub count: u64,
}

/// An image topic: its first frame's size and encoding, and its frame count.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ImageTopicInfo {
    /// Topic name.
    pub topic: String,
    /// Width of the first frame in pixels.
    pub width: u32,
    /// Height of the first frame in pixels.
    pub height: u32,
    /// Pixel encoding of the first frame (`rgb8`, ...) or compressed format (`png`, `jpeg`).
    pub encoding: String,
    /// Frames on the topic.
    pub frames: u64,
}

/// A JSON message with its log time.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TimedJson {
    /// Log time in nanoseconds.
    pub time_nanos: u64,
    /// The message.
    pub value: Value,
}

/// A decoded camera frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// 0-based position in the video (log-time order).
    pub index: usize,
    /// Log time in nanoseconds (for a folder video, `index / fps`).
    pub time_nanos: u64,
    /// The message header's stamp (equal to the log time for files this crate writes).
    pub stamp: Time,
    /// The source encoding (`rgb8`, `bgr8`, `mono8`, `png`, ...).
    pub encoding: String,
    /// The pixels: `Rgb8` for rgb8/bgr8 and colour PNG/JPEG, `Luma8` for mono8, `Rgba8` for
    /// rgba8/bgra8, `Luma16` for mono16.
    pub image: DynamicImage,
}

/// How strictly to read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ReadOptions {
    /// `false` (default): any damage is an error. `true`: stop at the first damage and keep
    /// exactly the messages before it ([`DemoReader::damage`] says what was wrong).
    pub salvage: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Kind {
    Image,
    Compressed,
    CameraInfo,
    Metadata,
    GroundTruth,
    /// JSON text inside a `std_msgs/msg/String` (how a `.db3` bag carries it).
    MetadataString,
    GroundTruthString,
    Other,
}

impl Kind {
    /// Whether the topic's messages are frames.
    pub(crate) fn is_image(self) -> bool {
        matches!(self, Self::Image | Self::Compressed)
    }
}

#[derive(Debug, Clone)]
struct TopicState {
    info: TopicInfo,
    kind: Kind,
    sorted: bool,
    last_time: Option<u64>,
    first: Option<(u32, u32, String)>,
}

fn classify(schema: &str, message_encoding: &str, topic: &str) -> Kind {
    match (schema, message_encoding) {
        (IMAGE_SCHEMA, CDR) => Kind::Image,
        (COMPRESSED_IMAGE_SCHEMA, CDR) => Kind::Compressed,
        (CAMERA_INFO_SCHEMA, CDR) => Kind::CameraInfo,
        (_, JSON) if topic == METADATA_TOPIC => Kind::Metadata,
        (_, JSON) if topic == GROUND_TRUTH_TOPIC => Kind::GroundTruth,
        (STRING_SCHEMA, CDR) if topic == METADATA_TOPIC => Kind::MetadataString,
        (STRING_SCHEMA, CDR) if topic == GROUND_TRUTH_TOPIC => Kind::GroundTruthString,
        _ => Kind::Other,
    }
}

fn is_image_schema(schema: &str) -> bool {
    schema == IMAGE_SCHEMA || schema == COMPRESSED_IMAGE_SCHEMA
}

/// The compressed formats this crate decodes.
fn compressed_format(format: &str) -> Option<image::ImageFormat> {
    let f = format.to_ascii_lowercase();
    if f.contains("compresseddepth") {
        None
    } else if f.contains("png") {
        Some(image::ImageFormat::Png)
    } else if f.contains("jpeg") || f.contains("jpg") {
        Some(image::ImageFormat::Jpeg)
    } else {
        None
    }
}

/// The reading options of the `mcap` crate that make every check count.
fn mcap_options(file_len: u64) -> mcap::sans_io::LinearReaderOptions {
    // A corrupt length field must not make us allocate gigabytes: no record may be larger
    // than 1024 times the file (chunks compress well, but not that well), capped at 1 GiB.
    let limit = file_len.saturating_mul(1024).clamp(16 << 20, 1 << 30);
    mcap::sans_io::LinearReaderOptions::default()
        .with_prevalidate_chunk_crcs(true)
        .with_validate_data_section_crc(true)
        .with_validate_summary_section_crc(true)
        .with_check_finishes_after_end_magic(true)
        .with_record_length_limit(usize::try_from(limit).unwrap_or(usize::MAX))
}

/// The `mcap` crate's streaming reader, with its panics turned into errors.
///
/// `mcap` 0.26.0 panics (overflow-checked builds) or misreads (release builds) on an
/// uncompressed chunk whose inner record claims more bytes than the chunk holds
/// (`sans_io/linear_reader.rs:745`, an unchecked `compressed_remaining -= ...`; found by this
/// crate's fuzz target). A panic inside it ends the stream with [`Error::Corrupt`] instead.
pub(crate) struct Messages {
    inner: mcap::io::MessageReader<BufReader<File>>,
    path: PathBuf,
    done: bool,
}

impl Iterator for Messages {
    type Item = Result<mcap::Message<'static>>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        let inner = &mut self.inner;
        match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| inner.next())) {
            Ok(Some(Ok(m))) => Some(Ok(m)),
            Ok(Some(Err(e))) => {
                self.done = true;
                Some(Err(Error::from_mcap(&self.path, e)))
            }
            Ok(None) => {
                self.done = true;
                None
            }
            Err(_) => {
                self.done = true;
                Some(Err(Error::Corrupt {
                    path: self.path.clone(),
                    detail: "a record overruns its chunk".into(),
                }))
            }
        }
    }
}

pub(crate) fn open_messages(path: &Path) -> Result<Messages> {
    let file = File::open(path).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        action: "opening",
        source,
    })?;
    let len = file
        .metadata()
        .map_err(|source| Error::Io {
            path: path.to_path_buf(),
            action: "reading the size of",
            source,
        })?
        .len();
    Ok(Messages {
        inner: mcap::io::MessageReader::new_with_options(
            BufReader::with_capacity(1 << 20, file),
            mcap_options(len),
        ),
        path: path.to_path_buf(),
        done: false,
    })
}

/// One message of either storage, as the validating pass sees it.
pub(crate) struct RawMessage<'a> {
    /// The storage's channel: (file, MCAP channel id or `.db3` topic id).
    pub channel: (usize, i64),
    pub topic: &'a str,
    /// Schema name (MCAP) or message type (rosbag2 `topics.type`).
    pub schema: &'a str,
    /// Message encoding (MCAP) or `serialization_format` (rosbag2).
    pub encoding: &'a str,
    pub log_time: u64,
    pub data: &'a [u8],
}

/// Where the messages live.
#[derive(Debug)]
enum Storage {
    Mcap,
    Db3(crate::rosbag2::Db3Index),
}

/// An opened, validated demo set: an MCAP file or a rosbag2 sqlite3 bag.
#[derive(Debug)]
pub struct DemoReader {
    path: PathBuf,
    storage: Storage,
    topics: Vec<TopicState>,
    metadata: Option<Value>,
    camera_info: Vec<(u64, CameraInfo)>,
    ground_truth: Vec<TimedJson>,
    valid_messages: u64,
    damage: Option<Error>,
}

impl DemoReader {
    /// Opens and validates `path`; any damage is an error.
    ///
    /// `path` is an MCAP file, a rosbag2 `.db3` file (by its extension or SQLite's header),
    /// or a rosbag2 bag folder (`metadata.yaml` with `*.db3` files, or one MCAP file).
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        Self::open_with(path, ReadOptions::default())
    }

    /// Opens `path` with the given options.
    pub fn open_with(path: impl AsRef<Path>, options: ReadOptions) -> Result<Self> {
        match crate::rosbag2::resolve(path.as_ref())? {
            crate::rosbag2::Resolved::Mcap(file) => Self::open_mcap(file, options),
            crate::rosbag2::Resolved::Db3(files) => {
                crate::rosbag2::read(path.as_ref(), &files, options)
            }
        }
    }

    fn open_mcap(path: PathBuf, options: ReadOptions) -> Result<Self> {
        let mut reader = Self::empty(path.clone());
        let messages = open_messages(&path)?;
        let mut by_channel: HashMap<(usize, i64), usize> = HashMap::new();
        for message in messages {
            let step = message.and_then(|m| {
                let schema = m.channel.schema.as_ref().map_or("", |s| s.name.as_str());
                let raw = RawMessage {
                    channel: (0, i64::from(m.channel.id)),
                    topic: &m.channel.topic,
                    schema,
                    encoding: &m.channel.message_encoding,
                    log_time: m.log_time,
                    data: &m.data,
                };
                reader.take(&mut by_channel, &path, &raw)
            });
            if let Err(e) = step {
                if options.salvage && e.is_damage() {
                    reader.damage = Some(e);
                    break;
                }
                return Err(e);
            }
            reader.valid_messages += 1;
        }
        reader.finish_open();
        Ok(reader)
    }

    /// A reader of `path` with nothing read yet (MCAP storage until told otherwise).
    pub(crate) fn empty(path: PathBuf) -> Self {
        Self {
            path,
            storage: Storage::Mcap,
            topics: Vec::new(),
            metadata: None,
            camera_info: Vec::new(),
            ground_truth: Vec::new(),
            valid_messages: 0,
            damage: None,
        }
    }

    /// Ends the validating pass: the ground truth in log-time order (stable: ties keep file
    /// order), for `ground_truth_at`'s binary search.
    pub(crate) fn finish_open(&mut self) {
        self.ground_truth.sort_by_key(|g| g.time_nanos);
    }

    /// Makes this reader's frames come from `.db3` files.
    pub(crate) fn set_db3(&mut self, index: crate::rosbag2::Db3Index) {
        self.storage = Storage::Db3(index);
    }

    /// Records that the validating pass stopped at `damage` (salvage mode).
    pub(crate) fn set_damage(&mut self, damage: Error) {
        self.damage = Some(damage);
    }

    /// Counts one more message of the valid prefix.
    pub(crate) fn count_valid(&mut self) {
        self.valid_messages += 1;
    }

    /// The kind of the topic at `index` (as [`Self::take`] returned it).
    pub(crate) fn topic_kind(&self, index: usize) -> Kind {
        self.topics.get(index).map_or(Kind::Other, |t| t.kind)
    }

    /// Validates and records one message (errors name `file`); fails without changing any
    /// state. Returns the index of the message's topic.
    pub(crate) fn take(
        &mut self,
        by_channel: &mut HashMap<(usize, i64), usize>,
        file: &Path,
        m: &RawMessage<'_>,
    ) -> Result<usize> {
        let idx = match by_channel.get(&m.channel) {
            Some(&i) => i,
            None => {
                let schema = m.schema.to_string();
                let kind = classify(&schema, m.encoding, m.topic);
                // Two channels on one topic (a bag split over publishers) share one entry.
                let i = match self
                    .topics
                    .iter()
                    .position(|t| t.info.name == m.topic && t.info.schema == schema)
                {
                    Some(i) => i,
                    None => {
                        self.topics.push(TopicState {
                            info: TopicInfo {
                                name: m.topic.to_string(),
                                schema,
                                encoding: m.encoding.to_string(),
                                count: 0,
                            },
                            kind,
                            sorted: true,
                            last_time: None,
                            first: None,
                        });
                        self.topics.len() - 1
                    }
                };
                by_channel.insert(m.channel, i);
                i
            }
        };
        let topic = &self.topics[idx];
        let index = usize::try_from(topic.info.count).unwrap_or(usize::MAX);
        let name = topic.info.name.clone();
        let mut first = None;
        match topic.kind {
            Kind::Image => {
                let view = ImageView::decode(m.data).map_err(|e| Error::Cdr {
                    path: file.to_path_buf(),
                    topic: name.clone(),
                    index,
                    detail: e.to_string(),
                })?;
                check_image_sizes(file, &name, index, &view)?;
                if topic.first.is_none() {
                    first = Some((view.width, view.height, view.encoding.clone()));
                }
            }
            Kind::Compressed => {
                let msg = CompressedImage::decode(m.data).map_err(|e| Error::Cdr {
                    path: file.to_path_buf(),
                    topic: name.clone(),
                    index,
                    detail: e.to_string(),
                })?;
                if topic.first.is_none() {
                    first = Some(match compressed_format(&msg.format) {
                        // An unsupported format (e.g. compressedDepth) still opens: its frames
                        // are an UnknownEncoding error when decoded.
                        None => (0, 0, msg.format.clone()),
                        Some(format) => {
                            let (w, h) = compressed_dimensions(file, &name, index, &msg)?;
                            let label = if format == image::ImageFormat::Png {
                                "png"
                            } else {
                                "jpeg"
                            };
                            (w, h, label.to_string())
                        }
                    });
                }
            }
            Kind::CameraInfo => {
                let info = CameraInfo::decode(m.data).map_err(|e| Error::Cdr {
                    path: file.to_path_buf(),
                    topic: name.clone(),
                    index,
                    detail: e.to_string(),
                })?;
                self.camera_info.push((m.log_time, info));
            }
            Kind::Metadata | Kind::GroundTruth | Kind::MetadataString | Kind::GroundTruthString => {
                let text;
                let json = if matches!(topic.kind, Kind::Metadata | Kind::GroundTruth) {
                    m.data
                } else {
                    text = crate::msgs::decode_string(m.data).map_err(|e| Error::Cdr {
                        path: file.to_path_buf(),
                        topic: name.clone(),
                        index,
                        detail: e.to_string(),
                    })?;
                    text.as_bytes()
                };
                let value: Value = serde_json::from_slice(json).map_err(|e| Error::Json {
                    path: file.to_path_buf(),
                    topic: name.clone(),
                    index,
                    detail: e.to_string(),
                })?;
                if matches!(topic.kind, Kind::Metadata | Kind::MetadataString) {
                    if self.metadata.is_none() {
                        self.metadata = Some(value);
                    }
                } else {
                    self.ground_truth.push(TimedJson {
                        time_nanos: m.log_time,
                        value,
                    });
                }
            }
            Kind::Other => {}
        }
        let topic = &mut self.topics[idx];
        if first.is_some() {
            topic.first = first;
        }
        if topic.last_time.is_some_and(|t| m.log_time < t) {
            topic.sorted = false;
        }
        topic.last_time = Some(m.log_time);
        topic.info.count += 1;
        Ok(idx)
    }

    /// The file (for a bag folder, the folder).
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Every topic in order of first appearance.
    pub fn topics(&self) -> Vec<TopicInfo> {
        self.topics.iter().map(|t| t.info.clone()).collect()
    }

    /// The image topics (raw and compressed) that have at least one frame, in order of first
    /// appearance.
    pub fn image_topics(&self) -> Vec<ImageTopicInfo> {
        self.topics
            .iter()
            .filter_map(|t| {
                let (width, height, encoding) = t.first.clone()?;
                Some(ImageTopicInfo {
                    topic: t.info.name.clone(),
                    width,
                    height,
                    encoding,
                    frames: t.info.count,
                })
            })
            .collect()
    }

    /// Resolves a requested image topic, or the default: the first image topic whose encoding
    /// this crate decodes (else the first image topic).
    pub fn image_topic(&self, topic: Option<&str>) -> Result<ImageTopicInfo> {
        let images = self.image_topics();
        let names = || {
            self.topics
                .iter()
                .map(|t| format!("{} [{}]", t.info.name, t.info.schema))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let decodable = |i: &ImageTopicInfo| {
            PixelEncoding::parse(&i.encoding).is_some()
                || i.encoding == "png"
                || i.encoding == "jpeg"
        };
        match topic {
            // The first image topic this crate can decode, else the first image topic.
            None => images
                .iter()
                .position(decodable)
                .or(if images.is_empty() { None } else { Some(0) })
                .map(|i| images[i].clone())
                .ok_or_else(|| Error::NoImageTopic {
                    path: self.path.clone(),
                    topics: names(),
                }),
            Some(want) => {
                if let Some(found) = images.into_iter().find(|i| i.topic == want) {
                    return Ok(found);
                }
                match self.topics.iter().find(|t| t.info.name == want) {
                    Some(t) if is_image_schema(&t.info.schema) && t.info.encoding != CDR => {
                        Err(Error::UnknownEncoding {
                            path: self.path.clone(),
                            topic: want.into(),
                            kind: "message encoding",
                            encoding: t.info.encoding.clone(),
                        })
                    }
                    Some(t) => Err(Error::MissingTopic {
                        path: self.path.clone(),
                        topic: want.into(),
                        detail: format!(
                            "it is a {} topic, not an image topic",
                            if t.info.schema.is_empty() {
                                "schemaless"
                            } else {
                                &t.info.schema
                            }
                        ),
                    }),
                    None => Err(Error::MissingTopic {
                        path: self.path.clone(),
                        topic: want.into(),
                        detail: format!("topics: {}", names()),
                    }),
                }
            }
        }
    }

    /// The metadata JSON object, when the file has a [`METADATA_TOPIC`] message.
    pub fn metadata(&self) -> Option<&Value> {
        self.metadata.as_ref()
    }

    /// The first camera-info message.
    pub fn camera_info(&self) -> Option<&CameraInfo> {
        self.camera_info.first().map(|(_, c)| c)
    }

    /// Every camera-info message with its log time, in file order.
    pub fn camera_infos(&self) -> &[(u64, CameraInfo)] {
        &self.camera_info
    }

    /// The ground-truth messages in log-time order (ties in file order).
    pub fn ground_truth(&self) -> &[TimedJson] {
        &self.ground_truth
    }

    /// The ground truth logged at exactly `time_nanos` (a frame's time), if any (the first
    /// of several at that time).
    pub fn ground_truth_at(&self, time_nanos: u64) -> Option<&Value> {
        let i = self
            .ground_truth
            .partition_point(|g| g.time_nanos < time_nanos);
        self.ground_truth
            .get(i)
            .filter(|g| g.time_nanos == time_nanos)
            .map(|g| &g.value)
    }

    /// The storage: `mcap` or `sqlite3` (rosbag2's identifiers).
    pub fn storage(&self) -> &'static str {
        match self.storage {
            Storage::Mcap => "mcap",
            Storage::Db3(_) => crate::rosbag2::STORAGE_SQLITE3,
        }
    }

    /// In salvage mode, what damaged the file (`None` for an intact file).
    pub fn damage(&self) -> Option<&Error> {
        self.damage.as_ref()
    }

    /// Messages (all topics) read before the damage, or in the whole file.
    pub fn valid_messages(&self) -> u64 {
        self.valid_messages
    }

    /// The frames of `topic` (default: the first image topic) in log-time order (ties in file
    /// order), decoded. In salvage mode only the frames before the damage.
    pub fn frames(&self, topic: Option<&str>) -> Result<Frames> {
        let info = self.image_topic(topic)?;
        let position = self
            .topics
            .iter()
            .position(|t| t.info.name == info.topic && t.first.is_some())
            .ok_or_else(|| Error::MissingTopic {
                path: self.path.clone(),
                topic: info.topic.clone(),
                detail: "no frames".into(),
            })?;
        let state = &self.topics[position];
        let total = usize::try_from(info.frames).unwrap_or(usize::MAX);
        if let Storage::Db3(index) = &self.storage {
            // The validating pass kept each frame's row, already in log-time order.
            let rows = index.frames(position);
            return Ok(Frames {
                path: self.path.clone(),
                topic: info.topic.clone(),
                kind: state.kind,
                source: Source::Db3(Box::new(rows)),
                remaining_messages: 0,
                next_index: 0,
                total,
            });
        }
        let messages = open_messages(&self.path)?;
        let mut frames = Frames {
            path: self.path.clone(),
            topic: info.topic.clone(),
            kind: state.kind,
            source: Source::Stream(Box::new(messages)),
            remaining_messages: self.valid_messages,
            next_index: 0,
            total,
        };
        if !state.sorted {
            // Out-of-order log times: gather the topic's messages, order them, then decode.
            let mut all = Vec::new();
            while let Some(m) = frames.next_raw() {
                let m = m?;
                all.push((m.0, all.len(), m.1));
            }
            all.sort_by_key(|(t, i, _)| (*t, *i));
            frames.source = Source::Sorted(
                all.into_iter()
                    .map(|(t, _, d)| (t, d))
                    .collect::<Vec<_>>()
                    .into_iter(),
            );
        }
        Ok(frames)
    }

    /// Message counts per topic.
    pub fn counts(&self) -> BTreeMap<String, u64> {
        self.topics
            .iter()
            .map(|t| (t.info.name.clone(), t.info.count))
            .collect()
    }
}

fn check_image_sizes(path: &Path, topic: &str, index: usize, view: &ImageView<'_>) -> Result<()> {
    let mismatch = |detail: String| Error::SizeMismatch {
        path: path.to_path_buf(),
        topic: topic.into(),
        index,
        detail,
    };
    if let Some(enc) = PixelEncoding::parse(&view.encoding) {
        let row = view.width as u64 * enc.bytes_per_pixel() as u64;
        if u64::from(view.step) < row {
            return Err(mismatch(format!(
                "step {} is shorter than a row of {} {} pixels ({row} bytes)",
                view.step, view.width, view.encoding
            )));
        }
    }
    let expected = u64::from(view.step) * u64::from(view.height);
    if view.data.len() as u64 != expected {
        return Err(mismatch(format!(
            "data holds {} bytes but step {} x height {} = {expected}",
            view.data.len(),
            view.step,
            view.height
        )));
    }
    Ok(())
}

fn compressed_dimensions(
    path: &Path,
    topic: &str,
    index: usize,
    msg: &CompressedImage,
) -> Result<(u32, u32)> {
    let format = compressed_format(&msg.format).ok_or_else(|| Error::UnknownEncoding {
        path: path.to_path_buf(),
        topic: topic.into(),
        kind: "compressed image format",
        encoding: msg.format.clone(),
    })?;
    let mut reader = image::ImageReader::new(std::io::Cursor::new(&msg.data));
    reader.set_format(format);
    reader.into_dimensions().map_err(|e| Error::ImageDecode {
        path: path.to_path_buf(),
        topic: topic.into(),
        index,
        detail: e.to_string(),
    })
}

enum Source {
    Stream(Box<Messages>),
    Sorted(std::vec::IntoIter<(u64, Vec<u8>)>),
    Db3(Box<crate::rosbag2::Db3Frames>),
}

/// Iterator over the decoded frames of one image topic (see [`DemoReader::frames`]).
pub struct Frames {
    path: PathBuf,
    topic: String,
    kind: Kind,
    source: Source,
    remaining_messages: u64,
    next_index: usize,
    total: usize,
}

impl std::fmt::Debug for Frames {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Frames")
            .field("path", &self.path)
            .field("topic", &self.topic)
            .field("next_index", &self.next_index)
            .field("total", &self.total)
            .finish_non_exhaustive()
    }
}

impl Frames {
    /// The topic being read.
    pub fn topic(&self) -> &str {
        &self.topic
    }

    /// Frames on the topic in total.
    pub fn total(&self) -> usize {
        self.total
    }

    /// The next raw message of the topic in file order, within the valid prefix.
    fn next_raw(&mut self) -> Option<Result<(u64, Vec<u8>)>> {
        let Source::Stream(messages) = &mut self.source else {
            return None;
        };
        while self.remaining_messages > 0 {
            let m = match messages.next()? {
                Ok(m) => m,
                Err(e) => return Some(Err(e)),
            };
            self.remaining_messages -= 1;
            if m.channel.topic == self.topic
                && m.channel
                    .schema
                    .as_ref()
                    .is_some_and(|s| is_image_schema(&s.name))
            {
                return Some(Ok((m.log_time, m.data.into_owned())));
            }
        }
        None
    }

    fn decode(&self, index: usize, time_nanos: u64, data: &[u8]) -> Result<Frame> {
        let cdr = |e: crate::cdr::CdrError| Error::Cdr {
            path: self.path.clone(),
            topic: self.topic.clone(),
            index,
            detail: e.to_string(),
        };
        if self.kind == Kind::Compressed {
            let msg = CompressedImage::decode(data).map_err(cdr)?;
            let format = compressed_format(&msg.format).ok_or_else(|| Error::UnknownEncoding {
                path: self.path.clone(),
                topic: self.topic.clone(),
                kind: "compressed image format",
                encoding: msg.format.clone(),
            })?;
            let img = image::load_from_memory_with_format(&msg.data, format).map_err(|e| {
                Error::ImageDecode {
                    path: self.path.clone(),
                    topic: self.topic.clone(),
                    index,
                    detail: e.to_string(),
                }
            })?;
            let img = match img {
                DynamicImage::ImageLuma8(_) | DynamicImage::ImageRgb8(_) => img,
                DynamicImage::ImageRgba8(_) => img,
                DynamicImage::ImageLuma16(_) => img,
                other => DynamicImage::ImageRgb8(other.to_rgb8()),
            };
            let label = if format == image::ImageFormat::Png {
                "png"
            } else {
                "jpeg"
            };
            return Ok(Frame {
                index,
                time_nanos,
                stamp: msg.header.stamp,
                encoding: label.into(),
                image: img,
            });
        }
        let view = ImageView::decode(data).map_err(cdr)?;
        check_image_sizes(&self.path, &self.topic, index, &view)?;
        let image = raw_to_image(&view).ok_or_else(|| Error::UnknownEncoding {
            path: self.path.clone(),
            topic: self.topic.clone(),
            kind: "pixel encoding",
            encoding: view.encoding.clone(),
        })?;
        Ok(Frame {
            index,
            time_nanos,
            stamp: view.header.stamp,
            encoding: view.encoding.clone(),
            image,
        })
    }
}

/// Converts a checked raw image (sizes already validated) into an `image` buffer; `None` for
/// an unsupported encoding.
pub(crate) fn raw_to_image(view: &ImageView<'_>) -> Option<DynamicImage> {
    let enc = PixelEncoding::parse(&view.encoding)?;
    let (w, h) = (view.width, view.height);
    let bpp = enc.bytes_per_pixel();
    let row = w as usize * bpp;
    let mut packed = Vec::with_capacity(row * h as usize);
    for r in 0..h as usize {
        let start = r * view.step as usize;
        packed.extend_from_slice(view.data.get(start..start + row)?);
    }
    Some(match enc {
        PixelEncoding::Rgb8 => DynamicImage::ImageRgb8(ImageBuffer::from_raw(w, h, packed)?),
        PixelEncoding::Bgr8 => {
            for px in packed.chunks_exact_mut(3) {
                px.swap(0, 2);
            }
            DynamicImage::ImageRgb8(ImageBuffer::from_raw(w, h, packed)?)
        }
        PixelEncoding::Mono8 => DynamicImage::ImageLuma8(ImageBuffer::from_raw(w, h, packed)?),
        PixelEncoding::Rgba8 => DynamicImage::ImageRgba8(ImageBuffer::from_raw(w, h, packed)?),
        PixelEncoding::Bgra8 => {
            for px in packed.chunks_exact_mut(4) {
                px.swap(0, 2);
            }
            DynamicImage::ImageRgba8(ImageBuffer::from_raw(w, h, packed)?)
        }
        PixelEncoding::Mono16 => {
            let values: Vec<u16> = packed
                .chunks_exact(2)
                .map(|b| {
                    if view.is_bigendian != 0 {
                        u16::from_be_bytes([b[0], b[1]])
                    } else {
                        u16::from_le_bytes([b[0], b[1]])
                    }
                })
                .collect();
            DynamicImage::ImageLuma16(ImageBuffer::from_raw(w, h, values)?)
        }
    })
}

impl Iterator for Frames {
    type Item = Result<Frame>;

    fn next(&mut self) -> Option<Self::Item> {
        let raw = match &mut self.source {
            Source::Sorted(it) => it.next().map(Ok),
            Source::Db3(rows) => rows.next(),
            Source::Stream(_) => self.next_raw(),
        }?;
        let index = self.next_index;
        self.next_index += 1;
        Some(raw.and_then(|(t, data)| self.decode(index, t, &data)))
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        let left = self.total.saturating_sub(self.next_index);
        (0, Some(left))
    }
}
