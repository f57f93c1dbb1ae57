//! The crate's error type: every failure names the file, and where it applies the topic, the
//! message and what was wrong.

use std::path::PathBuf;

/// Everything that can go wrong reading or writing a demo set.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The operating system refused a read, write, rename or listing.
    #[error("{}: {action}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// What was being done, e.g. "opening", "renaming the temporary file into place".
        action: &'static str,
        /// The OS error (the error's source, not repeated in its message).
        source: std::io::Error,
    },
    /// The file ends in the middle of a record (an interrupted recording, a partial copy).
    #[error("{}: truncated MCAP file: {detail}", path.display())]
    Truncated {
        /// The file.
        path: PathBuf,
        /// Where it ended.
        detail: String,
    },
    /// A CRC stored in the file disagrees with the bytes.
    #[error(
        "{}: bad {section} CRC (stored {saved:08x}, computed {calculated:08x})",
        path.display()
    )]
    BadCrc {
        /// The file.
        path: PathBuf,
        /// `chunk`, `data section`, `summary section` or `attachment`.
        section: &'static str,
        /// CRC stored in the file.
        saved: u32,
        /// CRC of the bytes read.
        calculated: u32,
    },
    /// The file is not a well-formed MCAP file (bad magic, malformed record, bad index, ...).
    #[error("{}: corrupt MCAP file: {detail}", path.display())]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        detail: String,
    },
    /// A channel, image or compressed frame uses an encoding this crate does not read.
    #[error("{}: topic {topic}: unknown {kind} `{encoding}`", path.display())]
    UnknownEncoding {
        /// The file.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// `message encoding`, `schema encoding`, `schema`, `pixel encoding` or
        /// `compressed image format`.
        kind: &'static str,
        /// The encoding found.
        encoding: String,
    },
    /// The requested topic is not in the file (or not an image topic).
    #[error("{}: no topic {topic} ({detail})", path.display())]
    MissingTopic {
        /// The file.
        path: PathBuf,
        /// The topic asked for.
        topic: String,
        /// The topics that are there.
        detail: String,
    },
    /// The file has no `sensor_msgs/msg/Image` or `CompressedImage` topic at all.
    #[error("{}: no image topic (topics: {topics})", path.display())]
    NoImageTopic {
        /// The file.
        path: PathBuf,
        /// The topics that are there, comma-separated.
        topics: String,
    },
    /// A CDR message could not be decoded (too short, bad string, bad header).
    #[error("{}: topic {topic}: message {index}: bad CDR: {detail}", path.display())]
    Cdr {
        /// The file.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// 0-based index of the message on its topic, in file order.
        index: usize,
        /// What was wrong, with the byte offset.
        detail: String,
    },
    /// A message's declared sizes disagree with its data (e.g. `step * height` vs the bytes).
    #[error("{}: topic {topic}: message {index}: size mismatch: {detail}", path.display())]
    SizeMismatch {
        /// The file.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// 0-based index of the message on its topic, in file order.
        index: usize,
        /// The declared and actual sizes.
        detail: String,
    },
    /// A JSON message is not valid JSON, or not the expected shape.
    #[error("{}: topic {topic}: message {index}: bad JSON: {detail}", path.display())]
    Json {
        /// The file.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// 0-based index of the message on its topic, in file order.
        index: usize,
        /// What was wrong.
        detail: String,
    },
    /// A PNG/JPEG frame could not be decoded.
    #[error("{}: {topic}: frame {index}: cannot decode image: {detail}", path.display())]
    ImageDecode {
        /// The file (for a folder video, the frame file).
        path: PathBuf,
        /// The topic (for a folder video, [`crate::FOLDER_TOPIC`]).
        topic: String,
        /// 0-based frame index.
        index: usize,
        /// The decoder's message.
        detail: String,
    },
    /// A folder given as a video holds no PNG/JPEG frames.
    #[error("{}: no PNG or JPEG frames in the folder", path.display())]
    EmptyFolder {
        /// The folder.
        path: PathBuf,
    },
    /// SQLite could not read a rosbag2 `.db3` file: not an SQLite database, a truncated or
    /// corrupt one (damage), or a failure of SQLite itself.
    #[error("{}: rosbag2 sqlite3 file: {action}: {detail}", path.display())]
    Sqlite {
        /// The `.db3` file.
        path: PathBuf,
        /// What was being done, e.g. "reading the messages table".
        action: &'static str,
        /// What SQLite's result code means here, in words.
        detail: String,
        /// SQLite's error (its result code and message; boxed, it is large).
        #[source]
        source: Box<rusqlite::Error>,
    },
    /// A readable SQLite database or folder that is not a rosbag2 bag: no `topics` or
    /// `messages` table, a column missing, a folder with neither `metadata.yaml` nor `.db3`
    /// files.
    #[error("{}: not a rosbag2 bag: {detail}", path.display())]
    NotABag {
        /// The file or folder.
        path: PathBuf,
        /// What is missing, and what is there.
        detail: String,
    },
    /// A rosbag2 bag this crate does not read (a storage other than `sqlite3` or a single
    /// MCAP file, compressed files or messages).
    #[error("{}: unsupported rosbag2 bag: {detail}", path.display())]
    UnsupportedBag {
        /// The bag folder (or its `metadata.yaml`).
        path: PathBuf,
        /// What it uses, and what to do.
        detail: String,
    },
    /// A row of a `.db3` file's `topics` or `messages` table whose value does not fit
    /// rosbag2's schema (a NULL or mistyped column, a negative timestamp, a `topic_id` that
    /// names no topic).
    #[error("{}: table {table}: row {id}: column {column}: {detail}", path.display())]
    BadRow {
        /// The `.db3` file.
        path: PathBuf,
        /// `topics` or `messages`.
        table: &'static str,
        /// The row's `id`.
        id: i64,
        /// The column, e.g. `timestamp`.
        column: &'static str,
        /// What was wrong.
        detail: String,
    },
    /// A `camera_info` YAML file (or a rosbag2 `metadata.yaml`) is malformed or inconsistent.
    #[error("{}: line {line}: {detail}", path.display())]
    Yaml {
        /// The file (or `<string>` when parsing text).
        path: PathBuf,
        /// 1-based line number (0 when the problem is the file as a whole, e.g. a missing key).
        line: usize,
        /// What was wrong.
        detail: String,
    },
    /// A parameter is out of its documented range (rejected at construction).
    #[error("invalid {field}: {detail}")]
    InvalidParameter {
        /// The parameter, e.g. `fps`.
        field: &'static str,
        /// Why.
        detail: String,
    },
    /// The writer was given something it cannot store (out-of-order time, a frame whose
    /// buffer disagrees with its size, metadata that is not an object, ...).
    #[error("{}: topic {topic}: {detail}", path.display())]
    InvalidMessage {
        /// The file being written.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// What was wrong.
        detail: String,
    },
}

/// The crate's result type.
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    /// Converts an `mcap` crate error into the typed variant, naming the file.
    pub(crate) fn from_mcap(path: &std::path::Path, err: mcap::McapError) -> Self {
        use mcap::McapError as M;
        let path = path.to_path_buf();
        match err {
            M::UnexpectedEof => Self::Truncated {
                path,
                detail: "the file ends in the middle of a record".into(),
            },
            M::UnexpectedEoc => Self::Truncated {
                path,
                detail: "a chunk ends in the middle of a record".into(),
            },
            M::BadChunkCrc { saved, calculated } => Self::BadCrc {
                path,
                section: "chunk",
                saved,
                calculated,
            },
            M::BadDataCrc { saved, calculated } => Self::BadCrc {
                path,
                section: "data section",
                saved,
                calculated,
            },
            M::BadSummaryCrc { saved, calculated } => Self::BadCrc {
                path,
                section: "summary section",
                saved,
                calculated,
            },
            M::BadAttachmentCrc { saved, calculated } => Self::BadCrc {
                path,
                section: "attachment",
                saved,
                calculated,
            },
            M::Io(source) if source.kind() == std::io::ErrorKind::UnexpectedEof => {
                Self::Truncated {
                    path,
                    detail: "the file ends in the middle of a record".into(),
                }
            }
            M::Io(source) => Self::Io {
                path,
                action: "reading or writing MCAP",
                source,
            },
            M::Parse(e) => Self::Corrupt {
                path,
                detail: format!("malformed record: {e}"),
            },
            other => Self::Corrupt {
                path,
                detail: other.to_string(),
            },
        }
    }

    /// Whether this error means the file's bytes are damaged (truncated, bad CRC, corrupt
    /// records or message bodies; for a `.db3` file also a corrupt database or row) rather
    /// than unreadable or unsupported.
    pub fn is_damage(&self) -> bool {
        matches!(
            self,
            Self::Truncated { .. }
                | Self::BadCrc { .. }
                | Self::Corrupt { .. }
                | Self::Cdr { .. }
                | Self::SizeMismatch { .. }
                | Self::Json { .. }
                | Self::ImageDecode { .. }
                | Self::BadRow { .. }
        ) || matches!(self, Self::Sqlite { source, .. } if crate::rosbag2::is_damage_code(source))
    }
}
