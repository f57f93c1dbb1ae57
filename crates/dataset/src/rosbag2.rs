//! rosbag2's sqlite3 storage (`.db3` bags, the default of `ros2 bag record` in ROS 2 Humble):
//! reading a bag into a [`DemoReader`], and [`write_db3_from`], which writes an MCAP demo set
//! as such a bag.
//!
//! A bag is a folder with `metadata.yaml` (`rosbag2_bagfile_information`: storage
//! `sqlite3`, `relative_file_paths`) and one or more `*.db3` SQLite files, or a lone `.db3`
//! file. Each file has rosbag2's tables `topics(id, name, type, serialization_format,
//! offered_qos_profiles[, type_description_hash])` and `messages(id, topic_id, timestamp,
//! data)` (Humble adds `schema` and `metadata`, Jazzy also `message_definitions`); a message's
//! `data` is its CDR serialisation, its `timestamp` the receive time in nanoseconds, which is
//! the frame's log time here. JSON metadata and ground truth travel as `std_msgs/msg/String`
//! (rosbag2 serialises every message of a topic as `cdr`); a topic with
//! `serialization_format: json` is read as raw JSON too.
//!
//! Reading follows the MCAP reader's rules: one validating pass over every file in
//! `relative_file_paths` order and, within a file, in `id` order (the insertion order: the
//! "file order" of salvage), every row's types checked (a NULL, a negative timestamp or an
//! unknown `topic_id` is [`Error::BadRow`]), every image, camera-info, metadata and
//! ground-truth message decoded; frames then come in `timestamp` order (ties in file order),
//! fetched by row id. SQLite's own damage reports (`SQLITE_CORRUPT`, `SQLITE_NOTADB`) are
//! [`Error::Sqlite`] and count as damage for salvage.

use std::collections::HashMap;
use std::io::Read as _;
use std::path::{Path, PathBuf};

use rusqlite::types::ValueRef;
use rusqlite::{Connection, OpenFlags};
use serde::{Deserialize, Serialize};

use crate::msgs::{CDR, STRING_SCHEMA};
use crate::reader::{DemoReader, RawMessage, ReadOptions, TopicInfo};
use crate::{Error, JSON, Result};

/// rosbag2's storage identifier of `.db3` bags.
pub const STORAGE_SQLITE3: &str = "sqlite3";
/// rosbag2's storage identifier of MCAP bags.
pub const STORAGE_MCAP: &str = "mcap";
/// The file that makes a folder a rosbag2 bag.
pub const METADATA_FILE: &str = "metadata.yaml";
/// Extension of rosbag2's SQLite files.
pub const DB3_EXTENSION: &str = "db3";
/// The `schema_version` [`write_db3_from`] writes: ROS 2 Humble's layout (`topics` without
/// `type_description_hash`, no `message_definitions`), which Humble and every later rosbag2
/// read.
pub const SCHEMA_VERSION: i64 = 3;
/// The `rosbag2_bagfile_information` version [`write_db3_from`] writes (Humble's).
pub const METADATA_VERSION: u32 = 5;
/// The `ros_distro` recorded in the `schema` table.
pub const ROS_DISTRO: &str = "humble";

/// The first 16 bytes of every SQLite 3 database.
const SQLITE_MAGIC: &[u8; 16] = b"SQLite format 3\0";

/// The offered QoS profile recorded for each topic (rosbag2's YAML list form): reliable,
/// volatile, history and durations left to the defaults, as a recording of a default
/// publisher stores them.
const QOS_PROFILE: &str = "- history: 3\n  depth: 0\n  reliability: 1\n  durability: 2\n  \
    deadline:\n    sec: 0\n    nsec: 0\n  lifespan:\n    sec: 0\n    nsec: 0\n  liveliness: 1\n  \
    liveliness_lease_duration:\n    sec: 0\n    nsec: 0\n  avoid_ros_namespace_conventions: false";

/// rosbag2 Humble's tables, statement for statement (`sqlite_storage.cpp`, `initialize()`).
const CREATE_TABLES: [&str; 5] = [
    "CREATE TABLE schema(schema_version INTEGER PRIMARY KEY,ros_distro TEXT NOT NULL);",
    "CREATE TABLE metadata(id INTEGER PRIMARY KEY,metadata_version INTEGER NOT NULL,\
     metadata TEXT NOT NULL);",
    "CREATE TABLE topics(id INTEGER PRIMARY KEY,name TEXT NOT NULL,type TEXT NOT NULL,\
     serialization_format TEXT NOT NULL,offered_qos_profiles TEXT NOT NULL);",
    "CREATE TABLE messages(id INTEGER PRIMARY KEY,topic_id INTEGER NOT NULL,\
     timestamp INTEGER NOT NULL, data BLOB NOT NULL);",
    "CREATE INDEX timestamp_idx ON messages (timestamp ASC);",
];

/// Whether `path` is a folder that holds a rosbag2 bag: a `metadata.yaml`, or `.db3` files
/// (a recording that ended before rosbag2 wrote its metadata).
pub fn is_bag_dir(path: &Path) -> bool {
    path.is_dir() && (path.join(METADATA_FILE).is_file() || !db3_files_in(path).is_empty())
}

/// Whether `path` is a `.db3` file: by its extension, or by SQLite's header.
pub fn is_db3_file(path: &Path) -> bool {
    if !path.is_file() {
        return false;
    }
    if has_db3_extension(path) {
        return true;
    }
    let mut head = [0u8; 16];
    std::fs::File::open(path)
        .and_then(|mut f| f.read_exact(&mut head))
        .is_ok_and(|()| &head == SQLITE_MAGIC)
}

fn has_db3_extension(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case(DB3_EXTENSION))
}

/// The `.db3` files directly inside `dir`, in natural order (`bag_2` before `bag_10`).
fn db3_files_in(dir: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && has_db3_extension(p))
        .collect();
    files.sort_by_cached_key(|p| {
        let stem = p
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let digits = stem.len() - stem.trim_end_matches(|c: char| c.is_ascii_digit()).len();
        let (prefix, number) = stem.split_at(stem.len() - digits);
        (
            prefix.to_string(),
            number.parse::<u128>().unwrap_or(0),
            number.len(),
        )
    });
    files
}

/// What a path given to [`DemoReader::open`] holds.
pub(crate) enum Resolved {
    /// One MCAP file (a file, or a rosbag2 MCAP bag folder of one file).
    Mcap(PathBuf),
    /// The `.db3` files of a bag, in reading order.
    Db3(Vec<PathBuf>),
}

/// The part of `metadata.yaml` this crate reads (other keys are ignored).
#[derive(Debug, Deserialize)]
struct MetadataFile {
    rosbag2_bagfile_information: BagInformation,
}

#[derive(Debug, Deserialize)]
struct BagInformation {
    storage_identifier: String,
    #[serde(default)]
    relative_file_paths: Vec<String>,
    #[serde(default)]
    compression_format: String,
    #[serde(default)]
    compression_mode: String,
}

fn read_metadata(path: &Path) -> Result<BagInformation> {
    let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        action: "reading",
        source,
    })?;
    let mut options = serde_saphyr::Options::default();
    options.with_snippet = false;
    let file: MetadataFile =
        serde_saphyr::from_str_with_options(&text, options).map_err(|e| Error::Yaml {
            path: path.to_path_buf(),
            line: e
                .location()
                .map_or(0, |l| usize::try_from(l.line()).unwrap_or(0)),
            detail: e.to_string(),
        })?;
    Ok(file.rosbag2_bagfile_information)
}

/// Sorts out what `path` is: a bag folder (read through its `metadata.yaml`), a `.db3` file
/// or (anything else) an MCAP file.
pub(crate) fn resolve(path: &Path) -> Result<Resolved> {
    if !path.is_dir() {
        return Ok(if is_db3_file(path) || has_db3_extension(path) {
            Resolved::Db3(vec![path.to_path_buf()])
        } else {
            Resolved::Mcap(path.to_path_buf())
        });
    }
    let metadata = path.join(METADATA_FILE);
    if !metadata.is_file() {
        let files = db3_files_in(path);
        if files.is_empty() {
            return Err(Error::NotABag {
                path: path.to_path_buf(),
                detail: format!("the folder has neither {METADATA_FILE} nor .db3 files"),
            });
        }
        return Ok(Resolved::Db3(files));
    }
    let info = read_metadata(&metadata)?;
    let compressed = |s: &str| !s.is_empty() && !s.eq_ignore_ascii_case("none");
    if compressed(&info.compression_format) || compressed(&info.compression_mode) {
        return Err(Error::UnsupportedBag {
            path: metadata,
            detail: format!(
                "compressed bag (compression_format `{}`, compression_mode `{}`); \
                 `ros2 bag convert` writes an uncompressed copy",
                info.compression_format, info.compression_mode
            ),
        });
    }
    // Older rosbag2 releases wrote the paths with the bag's folder in front.
    let file_of = |relative: &str| -> Result<PathBuf> {
        let direct = path.join(relative);
        if direct.is_file() {
            return Ok(direct);
        }
        let by_name = Path::new(relative).file_name().map(|n| path.join(n));
        match by_name {
            Some(p) if p.is_file() => Ok(p),
            _ => Err(Error::NotABag {
                path: metadata.clone(),
                detail: format!("relative_file_paths names `{relative}`, which is not there"),
            }),
        }
    };
    match info.storage_identifier.as_str() {
        STORAGE_SQLITE3 => {
            if info.relative_file_paths.is_empty() {
                let files = db3_files_in(path);
                if files.is_empty() {
                    return Err(Error::NotABag {
                        path: path.to_path_buf(),
                        detail: format!("{METADATA_FILE} lists no files and there is no .db3"),
                    });
                }
                return Ok(Resolved::Db3(files));
            }
            let files = info
                .relative_file_paths
                .iter()
                .map(|r| file_of(r))
                .collect::<Result<Vec<_>>>()?;
            Ok(Resolved::Db3(files))
        }
        STORAGE_MCAP => match info.relative_file_paths.as_slice() {
            [one] => Ok(Resolved::Mcap(file_of(one)?)),
            many => Err(Error::UnsupportedBag {
                path: metadata,
                detail: format!(
                    "an MCAP bag of {} files; give each .mcap file on its own",
                    many.len()
                ),
            }),
        },
        other => Err(Error::UnsupportedBag {
            path: metadata,
            detail: format!(
                "storage_identifier `{other}` (this crate reads `{STORAGE_SQLITE3}` and \
                 `{STORAGE_MCAP}`)"
            ),
        }),
    }
}

/// Whether SQLite's error says the file's bytes are damaged.
pub(crate) fn is_damage_code(err: &rusqlite::Error) -> bool {
    matches!(
        err.sqlite_error_code(),
        Some(rusqlite::ErrorCode::DatabaseCorrupt | rusqlite::ErrorCode::NotADatabase)
    )
}

/// An [`Error::Sqlite`] for `file`, in words.
fn sqlite<'a>(file: &'a Path, action: &'static str) -> impl FnOnce(rusqlite::Error) -> Error + 'a {
    move |source| {
        let detail = match source.sqlite_error_code() {
            Some(rusqlite::ErrorCode::NotADatabase) => {
                "not an SQLite database (its header is missing or damaged)".to_string()
            }
            Some(rusqlite::ErrorCode::DatabaseCorrupt) => {
                "the database is corrupt (a truncated or damaged file)".to_string()
            }
            _ => source.to_string(),
        };
        Error::Sqlite {
            path: file.to_path_buf(),
            action,
            detail,
            source: Box::new(source),
        }
    }
}

fn open_read_only(file: &Path) -> Result<Connection> {
    let meta = std::fs::metadata(file).map_err(|source| Error::Io {
        path: file.to_path_buf(),
        action: "opening",
        source,
    })?;
    if !meta.is_file() {
        return Err(Error::NotABag {
            path: file.to_path_buf(),
            detail: "not a file".into(),
        });
    }
    let conn = Connection::open_with_flags(
        file,
        OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX,
    )
    .map_err(sqlite(file, "opening"))?;
    // Check every cell's size against its page as it is read: damage shows as
    // SQLITE_CORRUPT at the first bad row instead of later.
    conn.pragma_update(None, "cell_size_check", true)
        .map_err(sqlite(file, "configuring"))?;
    Ok(conn)
}

/// The columns of `table` (empty when there is no such table).
fn columns(conn: &Connection, file: &Path, table: &str) -> Result<Vec<String>> {
    let mut stmt = conn
        .prepare("SELECT name FROM pragma_table_info(?1)")
        .map_err(sqlite(file, "reading the schema"))?;
    let names = stmt
        .query_map([table], |r| r.get::<_, String>(0))
        .map_err(sqlite(file, "reading the schema"))?
        .collect::<rusqlite::Result<Vec<_>>>()
        .map_err(sqlite(file, "reading the schema"))?;
    Ok(names)
}

fn require_columns(conn: &Connection, file: &Path, table: &str, wanted: &[&str]) -> Result<()> {
    let have = columns(conn, file, table)?;
    if have.is_empty() {
        let mut stmt = conn
            .prepare("SELECT name FROM sqlite_master WHERE type = 'table' ORDER BY name")
            .map_err(sqlite(file, "reading the schema"))?;
        let tables = stmt
            .query_map([], |r| r.get::<_, String>(0))
            .map_err(sqlite(file, "reading the schema"))?
            .collect::<rusqlite::Result<Vec<_>>>()
            .map_err(sqlite(file, "reading the schema"))?;
        return Err(Error::NotABag {
            path: file.to_path_buf(),
            detail: format!(
                "no `{table}` table (tables: {})",
                if tables.is_empty() {
                    "none".to_string()
                } else {
                    tables.join(", ")
                }
            ),
        });
    }
    for w in wanted {
        if !have.iter().any(|h| h == w) {
            return Err(Error::NotABag {
                path: file.to_path_buf(),
                detail: format!(
                    "table `{table}` has no column `{w}` (columns: {})",
                    have.join(", ")
                ),
            });
        }
    }
    Ok(())
}

fn type_name(v: ValueRef<'_>) -> &'static str {
    match v {
        ValueRef::Null => "NULL",
        ValueRef::Integer(_) => "an integer",
        ValueRef::Real(_) => "a real",
        ValueRef::Text(_) => "text",
        ValueRef::Blob(_) => "a blob",
    }
}

/// Where a row's value is read from, for [`Error::BadRow`].
struct RowAt<'a> {
    file: &'a Path,
    table: &'static str,
    id: i64,
}

impl RowAt<'_> {
    fn bad(&self, column: &'static str, detail: String) -> Error {
        Error::BadRow {
            path: self.file.to_path_buf(),
            table: self.table,
            id: self.id,
            column,
            detail,
        }
    }

    fn value<'r>(
        &self,
        row: &'r rusqlite::Row<'_>,
        i: usize,
        column: &'static str,
    ) -> Result<ValueRef<'r>> {
        row.get_ref(i)
            .map_err(|e| self.bad(column, format!("cannot be read: {e}")))
    }

    fn integer(&self, row: &rusqlite::Row<'_>, i: usize, column: &'static str) -> Result<i64> {
        match self.value(row, i, column)? {
            ValueRef::Integer(v) => Ok(v),
            other => Err(self.bad(
                column,
                format!("expected an integer, found {}", type_name(other)),
            )),
        }
    }

    fn text(&self, row: &rusqlite::Row<'_>, i: usize, column: &'static str) -> Result<String> {
        match self.value(row, i, column)? {
            ValueRef::Text(t) => String::from_utf8(t.to_vec())
                .map_err(|_| self.bad(column, "text is not valid UTF-8".into())),
            other => Err(self.bad(column, format!("expected text, found {}", type_name(other)))),
        }
    }
}

/// One row of a `topics` table.
#[derive(Debug, Clone)]
struct TopicRow {
    name: String,
    kind: String,
    format: String,
}

fn read_topics(conn: &Connection, file: &Path) -> Result<HashMap<i64, TopicRow>> {
    let action = "reading the topics table";
    let mut stmt = conn
        .prepare("SELECT id, name, type, serialization_format FROM topics ORDER BY id")
        .map_err(sqlite(file, action))?;
    let mut rows = stmt.query([]).map_err(sqlite(file, action))?;
    let mut topics = HashMap::new();
    while let Some(row) = rows.next().map_err(sqlite(file, action))? {
        let mut at = RowAt {
            file,
            table: "topics",
            id: 0,
        };
        at.id = at.integer(row, 0, "id")?;
        let topic = TopicRow {
            name: at.text(row, 1, "name")?,
            kind: at.text(row, 2, "type")?,
            format: at.text(row, 3, "serialization_format")?,
        };
        if topic.name.is_empty() {
            return Err(at.bad("name", "empty topic name".into()));
        }
        topics.insert(at.id, topic);
    }
    Ok(topics)
}

/// A frame's row: where to fetch it, and its time.
#[derive(Debug, Clone, Copy)]
struct FrameRow {
    time: u64,
    file: usize,
    id: i64,
}

/// A file removed on drop: the repaired copy of a truncated `.db3` file (salvage).
#[derive(Debug)]
struct TempFile(PathBuf);

impl Drop for TempFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// The page size and page count a `.db3` file's header claims, and the whole pages it has.
fn header_pages(bytes: &[u8]) -> Option<(usize, u32, u32)> {
    let head = bytes.get(..100)?;
    if head.get(..16)? != SQLITE_MAGIC {
        return None;
    }
    let raw = u16::from_be_bytes([head[16], head[17]]);
    let page = if raw == 1 { 65536 } else { usize::from(raw) };
    if page < 512 || !page.is_power_of_two() {
        return None;
    }
    let claimed = u32::from_be_bytes([head[28], head[29], head[30], head[31]]);
    let whole = u32::try_from(bytes.len() / page).ok()?;
    Some((page, claimed, whole))
}

/// For salvage: a copy of a truncated `.db3` file whose header claims only the whole pages
/// that are left (SQLite refuses a file shorter than its header says as corrupt, before any
/// row is read). Rows on the lost pages then fail where they are read, so the validating
/// pass keeps the rows before the first one lost. `None` when the file is not truncated.
fn repaired_copy(file: &Path) -> Option<TempFile> {
    let mut bytes = std::fs::read(file).ok()?;
    let (page, claimed, whole) = header_pages(&bytes)?;
    if whole == 0 || whole >= claimed {
        return None;
    }
    bytes.truncate(whole as usize * page);
    bytes[28..32].copy_from_slice(&whole.to_be_bytes());
    use std::sync::atomic::{AtomicU32, Ordering};
    static N: AtomicU32 = AtomicU32::new(0);
    let copy = std::env::temp_dir().join(format!(
        "geotask-salvage-{}-{}.db3",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    ));
    std::fs::write(&copy, &bytes).ok()?;
    Some(TempFile(copy))
}

/// The frame rows of a `.db3` bag's image topics, found by the validating pass.
#[derive(Debug)]
pub(crate) struct Db3Index {
    /// The files frames are fetched from (a repaired copy in place of a truncated file).
    files: Vec<PathBuf>,
    /// The bag's files, as errors name them.
    names: Vec<PathBuf>,
    /// Repaired copies, removed with the index.
    _copies: Vec<TempFile>,
    /// Per topic (the reader's topic index): frames in log-time order, ties in file order.
    frames: HashMap<usize, Vec<FrameRow>>,
}

impl Db3Index {
    /// The frames of the reader's topic `topic`, ready to fetch.
    pub(crate) fn frames(&self, topic: usize) -> Db3Frames {
        Db3Frames {
            files: self.files.clone(),
            names: self.names.clone(),
            connections: self.files.iter().map(|_| None).collect(),
            rows: self
                .frames
                .get(&topic)
                .cloned()
                .unwrap_or_default()
                .into_iter(),
        }
    }
}

/// The CDR bytes of one image topic's frames, fetched row by row.
pub(crate) struct Db3Frames {
    files: Vec<PathBuf>,
    names: Vec<PathBuf>,
    connections: Vec<Option<Connection>>,
    rows: std::vec::IntoIter<FrameRow>,
}

impl Db3Frames {
    /// The next frame's time and message bytes.
    pub(crate) fn next(&mut self) -> Option<Result<(u64, Vec<u8>)>> {
        let row = self.rows.next()?;
        Some(self.fetch(row))
    }

    fn fetch(&mut self, row: FrameRow) -> Result<(u64, Vec<u8>)> {
        let open = self.files.get(row.file).cloned().unwrap_or_default();
        let file = self.names.get(row.file).cloned().unwrap_or_default();
        let slot = self
            .connections
            .get_mut(row.file)
            .ok_or_else(|| Error::NotABag {
                path: file.clone(),
                detail: "frame index names a file the bag does not have".into(),
            })?;
        if slot.is_none() {
            *slot = Some(open_read_only(&open).map_err(|e| rename_path(e, &file))?);
        }
        let Some(conn) = slot.as_ref() else {
            return Err(Error::NotABag {
                path: file,
                detail: "connection lost".into(),
            });
        };
        let at = RowAt {
            file: &file,
            table: "messages",
            id: row.id,
        };
        let action = "reading a frame";
        let mut stmt = conn
            .prepare("SELECT data FROM messages WHERE id = ?1")
            .map_err(sqlite(&file, action))?;
        let mut rows = stmt.query([row.id]).map_err(sqlite(&file, action))?;
        let Some(r) = rows.next().map_err(sqlite(&file, action))? else {
            return Err(at.bad(
                "id",
                "the row is gone (the file changed after it was opened)".into(),
            ));
        };
        match at.value(r, 0, "data")? {
            ValueRef::Blob(b) => Ok((row.time, b.to_vec())),
            other => Err(at.bad(
                "data",
                format!("expected a blob, found {}", type_name(other)),
            )),
        }
    }
}

/// `err` naming `file` where it named the file opened (a repaired copy).
fn rename_path(err: Error, file: &Path) -> Error {
    match err {
        Error::Sqlite {
            action,
            detail,
            source,
            ..
        } => Error::Sqlite {
            path: file.to_path_buf(),
            action,
            detail,
            source,
        },
        other => other,
    }
}

/// Reads and validates the `.db3` files of the bag at `path` into a reader.
pub(crate) fn read(path: &Path, files: &[PathBuf], options: ReadOptions) -> Result<DemoReader> {
    let mut reader = DemoReader::empty(path.to_path_buf());
    let mut by_channel = HashMap::new();
    let mut frames: HashMap<usize, Vec<FrameRow>> = HashMap::new();
    let mut sources = files.to_vec();
    let mut copies = Vec::new();
    for (index, file) in files.iter().enumerate() {
        let at = Db3File {
            index,
            file,
            open: file,
        };
        let before = reader.valid_messages();
        let step = read_file(&mut reader, &mut by_channel, &mut frames, &at);
        let damage = match step {
            Ok(()) => continue,
            Err(e) if options.salvage && e.is_damage() => e,
            Err(e) => return Err(e),
        };
        // A truncated file fails before its first row: read a repaired copy instead, up to
        // its first lost row.
        let repaired =
            if reader.valid_messages() == before && matches!(damage, Error::Sqlite { .. }) {
                repaired_copy(file)
            } else {
                None
            };
        if let Some(copy) = repaired {
            let at = Db3File {
                index,
                file,
                open: &copy.0,
            };
            let step = read_file(&mut reader, &mut by_channel, &mut frames, &at);
            sources[index] = copy.0.clone();
            copies.push(copy);
            match step {
                Err(e) if e.is_damage() => reader.set_damage(e),
                Err(e) => return Err(e),
                Ok(()) => reader.set_damage(damage),
            }
        } else {
            reader.set_damage(damage);
        }
        break;
    }
    for rows in frames.values_mut() {
        // Stable: ties keep file order.
        rows.sort_by_key(|r| r.time);
    }
    reader.set_db3(Db3Index {
        files: sources,
        names: files.to_vec(),
        _copies: copies,
        frames,
    });
    reader.finish_open();
    Ok(reader)
}

/// A file of the bag being read: its position, its name (for errors) and what is opened
/// (itself, or its repaired copy).
struct Db3File<'a> {
    index: usize,
    file: &'a Path,
    open: &'a Path,
}

/// One file's validating pass; on an error the reader keeps the messages before it.
fn read_file(
    reader: &mut DemoReader,
    by_channel: &mut HashMap<(usize, i64), usize>,
    frames: &mut HashMap<usize, Vec<FrameRow>>,
    at_file: &Db3File<'_>,
) -> Result<()> {
    let (index, file) = (at_file.index, at_file.file);
    let conn = open_read_only(at_file.open).map_err(|e| rename_path(e, file))?;
    require_columns(
        &conn,
        file,
        "topics",
        &["id", "name", "type", "serialization_format"],
    )?;
    require_columns(
        &conn,
        file,
        "messages",
        &["id", "topic_id", "timestamp", "data"],
    )?;
    let topics = read_topics(&conn, file)?;
    let action = "reading the messages table";
    let mut stmt = conn
        .prepare("SELECT id, topic_id, timestamp, data FROM messages ORDER BY id")
        .map_err(sqlite(file, action))?;
    let mut rows = stmt.query([]).map_err(sqlite(file, action))?;
    while let Some(row) = rows.next().map_err(sqlite(file, action))? {
        let mut at = RowAt {
            file,
            table: "messages",
            id: 0,
        };
        at.id = at.integer(row, 0, "id")?;
        let topic_id = at.integer(row, 1, "topic_id")?;
        let timestamp = at.integer(row, 2, "timestamp")?;
        let topic = topics.get(&topic_id).ok_or_else(|| {
            at.bad(
                "topic_id",
                format!("topic {topic_id} is not in the topics table"),
            )
        })?;
        let log_time = u64::try_from(timestamp)
            .map_err(|_| at.bad("timestamp", format!("negative timestamp {timestamp}")))?;
        let data = match at.value(row, 3, "data")? {
            ValueRef::Blob(b) => b,
            other => {
                return Err(at.bad(
                    "data",
                    format!("expected a blob, found {}", type_name(other)),
                ));
            }
        };
        let raw = RawMessage {
            channel: (index, topic_id),
            topic: &topic.name,
            schema: &topic.kind,
            encoding: &topic.format,
            log_time,
            data,
        };
        let idx = reader.take(by_channel, file, &raw)?;
        reader.count_valid();
        if reader.topic_kind(idx).is_image() {
            frames.entry(idx).or_default().push(FrameRow {
                time: log_time,
                file: index,
                id: at.id,
            });
        }
    }
    Ok(())
}

/// How [`write_db3_from`] writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Db3Options {
    /// Replace an existing bag folder (only a rosbag2 bag folder or an empty folder is ever
    /// replaced).
    pub overwrite: bool,
}

/// What [`write_db3_from`] wrote.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Db3Summary {
    /// The bag folder.
    pub bag: PathBuf,
    /// Its `.db3` file.
    pub db3: PathBuf,
    /// The topics written, in `topics.id` order, with the `type` and `serialization_format`
    /// of the bag and their message counts.
    pub topics: Vec<TopicInfo>,
    /// Topics of the input left out (a message encoding other than `cdr` and `json`).
    pub skipped: Vec<TopicInfo>,
    /// Messages written.
    pub messages: u64,
    /// Size of the `.db3` file in bytes.
    pub bytes: u64,
}

/// How a channel's messages go into the bag.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Carry {
    /// CDR bytes as they are.
    Verbatim,
    /// JSON text inside a `std_msgs/msg/String`.
    JsonAsString,
}

/// Removes a half-written folder unless disarmed.
struct TempDir(Option<PathBuf>);

impl Drop for TempDir {
    fn drop(&mut self) {
        if let Some(p) = self.0.take() {
            let _ = std::fs::remove_dir_all(p);
        }
    }
}

fn io<'a>(path: &'a Path, action: &'static str) -> impl FnOnce(std::io::Error) -> Error + 'a {
    move |source| Error::Io {
        path: path.to_path_buf(),
        action,
        source,
    }
}

/// A string as YAML writes it: plain when that is unambiguous, else double-quoted.
fn yaml_string(s: &str) -> String {
    let plain = !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '/' | '_' | '-' | '.' | '~'))
        && !s.starts_with(['-', '.', '~'])
        && s.parse::<f64>().is_err()
        && !matches!(
            s.to_ascii_lowercase().as_str(),
            "true" | "false" | "null" | "yes" | "no" | "on" | "off"
        );
    if plain {
        s.to_string()
    } else {
        // A JSON string is a valid YAML double-quoted scalar.
        serde_json::to_string(s).unwrap_or_else(|_| format!("\"{}\"", s.escape_default()))
    }
}

/// The bag's `metadata.yaml`, in the layout rosbag2 Humble writes (key order, indentation).
fn metadata_yaml(db3_name: &str, topics: &[TopicInfo], start: u64, end: u64) -> String {
    use std::fmt::Write as _;
    let count: u64 = topics.iter().map(|t| t.count).sum();
    let duration = end.saturating_sub(start);
    let mut y = String::new();
    let _ = writeln!(y, "rosbag2_bagfile_information:");
    let _ = writeln!(y, "  version: {METADATA_VERSION}");
    let _ = writeln!(y, "  storage_identifier: {STORAGE_SQLITE3}");
    let _ = writeln!(y, "  duration:\n    nanoseconds: {duration}");
    let _ = writeln!(y, "  starting_time:\n    nanoseconds_since_epoch: {start}");
    let _ = writeln!(y, "  message_count: {count}");
    let _ = writeln!(y, "  topics_with_message_count:");
    for t in topics {
        let _ = writeln!(y, "    - topic_metadata:");
        let _ = writeln!(y, "        name: {}", yaml_string(&t.name));
        let _ = writeln!(y, "        type: {}", yaml_string(&t.schema));
        let _ = writeln!(
            y,
            "        serialization_format: {}",
            yaml_string(&t.encoding)
        );
        let _ = writeln!(
            y,
            "        offered_qos_profiles: {}",
            yaml_string(QOS_PROFILE)
        );
        let _ = writeln!(y, "      message_count: {}", t.count);
    }
    let _ = writeln!(y, "  compression_format: \"\"");
    let _ = writeln!(y, "  compression_mode: \"\"");
    let _ = writeln!(y, "  relative_file_paths:\n    - {}", yaml_string(db3_name));
    let _ = writeln!(y, "  files:");
    let _ = writeln!(y, "    - path: {}", yaml_string(db3_name));
    let _ = writeln!(
        y,
        "      starting_time:\n        nanoseconds_since_epoch: {start}"
    );
    let _ = writeln!(y, "      duration:\n        nanoseconds: {duration}");
    let _ = writeln!(y, "      message_count: {count}");
    y
}

/// Writes the MCAP demo set `mcap` as a rosbag2 sqlite3 bag folder `bag` (`metadata.yaml`
/// and `<folder name>_0.db3`, ROS 2 Humble's layout: [`SCHEMA_VERSION`],
/// [`METADATA_VERSION`]).
///
/// The input is validated first ([`DemoReader::open`]). Every `cdr` channel becomes a topic
/// with its schema name as `type` and its messages' bytes unchanged; every `json` channel a
/// `std_msgs/msg/String` topic whose strings are the JSON texts, byte for byte; channels of
/// other encodings are left out ([`Db3Summary::skipped`]). Messages keep the file's order, and
/// their log times become `timestamp`. The bag is written in a temporary folder beside
/// `bag` and renamed into place; an existing `bag` is an error unless
/// [`Db3Options::overwrite`] (and then only a bag folder or an empty folder is replaced).
///
/// ```
/// # fn main() -> geotask_dataset::Result<()> {
/// use geotask_dataset::{Db3Options, DemoWriter, Video, VideoOptions, WriterOptions};
/// let dir = std::env::temp_dir().join(format!("geotask-doc-db3-{}", std::process::id()));
/// std::fs::create_dir_all(&dir).unwrap();
/// let mcap = dir.join("demo.mcap");
/// let mut writer = DemoWriter::create(&mcap, WriterOptions::default())?;
/// writer.write_metadata(&serde_json::json!({"task": "sorting"}))?;
/// let frame = image::RgbImage::from_pixel(4, 2, image::Rgb([9, 8, 7]));
/// writer.write_image(5, &image::DynamicImage::ImageRgb8(frame))?;
/// writer.finish()?;
///
/// let bag = dir.join("demo_bag");
/// let summary = geotask_dataset::write_db3_from(&mcap, &bag, &Db3Options::default())?;
/// assert_eq!(summary.db3, bag.join("demo_bag_0.db3"));
/// let video = Video::open(&bag, &VideoOptions::default())?;
/// let frames = video.frames()?.collect::<geotask_dataset::Result<Vec<_>>>()?;
/// assert_eq!((frames[0].time_nanos, frames[0].image.to_rgb8().get_pixel(1, 1).0), (5, [9, 8, 7]));
/// assert_eq!(video.metadata().unwrap()["task"], "sorting");
/// # std::fs::remove_dir_all(&dir).unwrap();
/// # Ok(()) }
/// ```
pub fn write_db3_from(mcap: &Path, bag: &Path, options: &Db3Options) -> Result<Db3Summary> {
    let input = match resolve(mcap)? {
        Resolved::Mcap(file) => file,
        Resolved::Db3(_) => {
            return Err(Error::InvalidParameter {
                field: "input",
                detail: format!("{} is already a sqlite3 bag", mcap.display()),
            });
        }
    };
    // Validates everything (CRCs, every CDR and JSON message) before anything is written.
    DemoReader::open(&input)?;
    let name = bag
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .filter(|n| !n.is_empty() && n != "." && n != "..")
        .ok_or_else(|| Error::InvalidParameter {
            field: "out",
            detail: format!("{} does not end in a folder name", bag.display()),
        })?;
    if bag.exists() {
        let empty_dir = bag.is_dir()
            && std::fs::read_dir(bag)
                .map_err(io(bag, "listing"))?
                .next()
                .is_none();
        if !options.overwrite {
            return Err(Error::InvalidParameter {
                field: "out",
                detail: format!("{} already exists", bag.display()),
            });
        }
        if !(is_bag_dir(bag) || empty_dir) {
            return Err(Error::InvalidParameter {
                field: "out",
                detail: format!(
                    "{} exists and is not a rosbag2 bag folder; refusing to replace it",
                    bag.display()
                ),
            });
        }
    }
    let parent = bag
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).map_err(io(parent, "creating"))?;
    let stamp = format!(
        "{}-{}",
        std::process::id(),
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos())
    );
    let tmp = parent.join(format!(".{name}.tmp-{stamp}"));
    std::fs::create_dir(&tmp).map_err(io(&tmp, "creating"))?;
    let mut guard = TempDir(Some(tmp.clone()));
    let db3_name = format!("{name}_0.{DB3_EXTENSION}");
    let db3_tmp = tmp.join(&db3_name);

    let (topics, skipped, start, end) = write_db3_file(&input, &db3_tmp)?;
    let yaml = metadata_yaml(&db3_name, &topics, start, end);
    let yaml_path = tmp.join(METADATA_FILE);
    std::fs::write(&yaml_path, yaml).map_err(io(&yaml_path, "writing"))?;
    for f in [&db3_tmp, &yaml_path] {
        std::fs::File::open(f)
            .and_then(|h| h.sync_all())
            .map_err(io(f, "syncing"))?;
    }
    let bytes = std::fs::metadata(&db3_tmp)
        .map_err(io(&db3_tmp, "reading the size of"))?
        .len();
    // Into place: an old bag is moved aside first and removed only after the rename.
    let aside = parent.join(format!(".{name}.old-{stamp}"));
    let replaced = bag.exists();
    if replaced {
        std::fs::rename(bag, &aside).map_err(io(bag, "moving the old bag aside"))?;
    }
    if let Err(source) = std::fs::rename(&tmp, bag) {
        if replaced {
            let _ = std::fs::rename(&aside, bag);
        }
        return Err(Error::Io {
            path: bag.to_path_buf(),
            action: "renaming the temporary bag into place",
            source,
        });
    }
    guard.0 = None;
    if replaced {
        std::fs::remove_dir_all(&aside).map_err(io(&aside, "removing the old bag"))?;
    }
    let messages = topics.iter().map(|t| t.count).sum();
    Ok(Db3Summary {
        bag: bag.to_path_buf(),
        db3: bag.join(&db3_name),
        topics,
        skipped,
        messages,
        bytes,
    })
}

/// Topics written (with counts), topics skipped, first and last timestamp.
type Written = (Vec<TopicInfo>, Vec<TopicInfo>, u64, u64);

/// Writes the messages of the MCAP file `input` into a new `.db3` file `db3`.
fn write_db3_file(input: &Path, db3: &Path) -> Result<Written> {
    let mut conn = Connection::open(db3).map_err(sqlite(db3, "creating"))?;
    // rosbag2's write-optimised settings: the file is renamed into place only when complete.
    conn.pragma_update(None, "journal_mode", "MEMORY")
        .map_err(sqlite(db3, "configuring"))?;
    conn.pragma_update(None, "synchronous", "OFF")
        .map_err(sqlite(db3, "configuring"))?;
    let tx = conn.transaction().map_err(sqlite(db3, "writing"))?;
    for statement in CREATE_TABLES {
        tx.execute(statement, [])
            .map_err(sqlite(db3, "creating the tables"))?;
    }
    tx.execute(
        "INSERT INTO schema (schema_version, ros_distro) VALUES (?1, ?2)",
        rusqlite::params![SCHEMA_VERSION, ROS_DISTRO],
    )
    .map_err(sqlite(db3, "writing the schema table"))?;
    let mut topics: Vec<TopicInfo> = Vec::new();
    let mut skipped: Vec<TopicInfo> = Vec::new();
    // MCAP channel id -> (topic index, how) or the skipped topic's index.
    let mut channels: HashMap<u16, std::result::Result<(usize, Carry), usize>> = HashMap::new();
    let (mut start, mut end) = (u64::MAX, 0u64);
    {
        let mut insert_topic = tx
            .prepare(
                "INSERT INTO topics (name, type, serialization_format, offered_qos_profiles) \
                 VALUES (?1, ?2, ?3, ?4)",
            )
            .map_err(sqlite(db3, "writing the topics table"))?;
        let mut insert_message = tx
            .prepare("INSERT INTO messages (timestamp, topic_id, data) VALUES (?1, ?2, ?3)")
            .map_err(sqlite(db3, "writing the messages table"))?;
        for message in crate::reader::open_messages(input)? {
            let m = message?;
            let channel = &m.channel;
            let route = match channels.get(&channel.id) {
                Some(r) => *r,
                None => {
                    let schema = channel
                        .schema
                        .as_ref()
                        .map(|s| s.name.clone())
                        .unwrap_or_default();
                    let carry = match channel.message_encoding.as_str() {
                        CDR => Some((Carry::Verbatim, schema.clone())),
                        JSON => Some((Carry::JsonAsString, STRING_SCHEMA.to_string())),
                        _ => None,
                    };
                    let route = match carry {
                        Some((carry, kind)) => {
                            let found = topics
                                .iter()
                                .position(|t| t.name == channel.topic && t.schema == kind);
                            let i = match found {
                                Some(i) => i,
                                None => {
                                    insert_topic
                                        .execute(rusqlite::params![
                                            channel.topic,
                                            kind,
                                            CDR,
                                            QOS_PROFILE
                                        ])
                                        .map_err(sqlite(db3, "writing the topics table"))?;
                                    topics.push(TopicInfo {
                                        name: channel.topic.clone(),
                                        schema: kind,
                                        encoding: CDR.into(),
                                        count: 0,
                                    });
                                    topics.len() - 1
                                }
                            };
                            Ok((i, carry))
                        }
                        None => {
                            skipped.push(TopicInfo {
                                name: channel.topic.clone(),
                                schema,
                                encoding: channel.message_encoding.clone(),
                                count: 0,
                            });
                            Err(skipped.len() - 1)
                        }
                    };
                    channels.insert(channel.id, route);
                    route
                }
            };
            let (i, carry) = match route {
                Ok(r) => r,
                Err(s) => {
                    if let Some(t) = skipped.get_mut(s) {
                        t.count += 1;
                    }
                    continue;
                }
            };
            let timestamp = i64::try_from(m.log_time).map_err(|_| Error::InvalidMessage {
                path: db3.to_path_buf(),
                topic: channel.topic.clone(),
                detail: format!("log time {} does not fit rosbag2's int64", m.log_time),
            })?;
            let wrapped;
            let data: &[u8] = match carry {
                Carry::Verbatim => &m.data,
                Carry::JsonAsString => {
                    let index = topics.get(i).map_or(0, |t| t.count);
                    let bad = |detail: String| Error::Json {
                        path: input.to_path_buf(),
                        topic: channel.topic.clone(),
                        index: usize::try_from(index).unwrap_or(usize::MAX),
                        detail,
                    };
                    let text =
                        std::str::from_utf8(&m.data).map_err(|_| bad("not valid UTF-8".into()))?;
                    wrapped = crate::msgs::encode_string(text).map_err(|e| bad(e.to_string()))?;
                    &wrapped
                }
            };
            let topic_id = i64::try_from(i + 1).unwrap_or(i64::MAX);
            insert_message
                .execute(rusqlite::params![timestamp, topic_id, data])
                .map_err(sqlite(db3, "writing the messages table"))?;
            if let Some(t) = topics.get_mut(i) {
                t.count += 1;
            }
            start = start.min(m.log_time);
            end = end.max(m.log_time);
        }
    }
    tx.commit().map_err(sqlite(db3, "committing"))?;
    conn.close().map_err(|(_, e)| sqlite(db3, "closing")(e))?;
    if start > end {
        (start, end) = (0, 0);
    }
    Ok((topics, skipped, start, end))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;

    #[test]
    fn yaml_strings_are_plain_or_quoted() {
        assert_eq!(yaml_string("/camera/image_raw"), "/camera/image_raw");
        assert_eq!(
            yaml_string("sensor_msgs/msg/Image"),
            "sensor_msgs/msg/Image"
        );
        assert_eq!(yaml_string(""), "\"\"");
        assert_eq!(yaml_string("true"), "\"true\"");
        assert_eq!(yaml_string("12"), "\"12\"");
        assert_eq!(yaml_string("a b: c"), "\"a b: c\"");
        assert_eq!(yaml_string("- x\n  y"), "\"- x\\n  y\"");
    }

    #[test]
    fn db3_files_are_in_natural_order() {
        let dir =
            std::env::temp_dir().join(format!("geotask-rosbag2-order-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for n in ["bag_10.db3", "bag_2.db3", "bag_0.db3", "notes.txt"] {
            std::fs::write(dir.join(n), b"").unwrap();
        }
        let names: Vec<String> = db3_files_in(&dir)
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, ["bag_0.db3", "bag_2.db3", "bag_10.db3"]);
        assert!(is_bag_dir(&dir));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn metadata_yaml_parses_back() {
        let topics = vec![TopicInfo {
            name: "/camera/image_raw".into(),
            schema: "sensor_msgs/msg/Image".into(),
            encoding: "cdr".into(),
            count: 3,
        }];
        let text = metadata_yaml("bag_0.db3", &topics, 5, 17);
        let file: MetadataFile = serde_saphyr::from_str(&text).unwrap();
        let info = file.rosbag2_bagfile_information;
        assert_eq!(info.storage_identifier, "sqlite3");
        assert_eq!(info.relative_file_paths, ["bag_0.db3"]);
        assert!(info.compression_format.is_empty() && info.compression_mode.is_empty());
        assert!(
            text.contains("  duration:\n    nanoseconds: 12\n"),
            "{text}"
        );
    }
}
