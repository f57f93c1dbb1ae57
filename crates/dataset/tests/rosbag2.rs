//! rosbag2 sqlite3 bags (`.db3`): a bag this test writes itself through rosbag2's own
//! `CREATE TABLE` statements (Humble's and Jazzy's layouts) holds exactly what an MCAP file of
//! `DemoWriter` holds, and reads back the same; `write_db3_from` round trips; damage (missing
//! tables, bad rows, bad topic types, truncation, random bytes) is a typed error, never a panic.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::{Path, PathBuf};

use geotask_dataset::msgs::{CameraInfo, Header, Image, RegionOfInterest};
use geotask_dataset::{
    CAMERA_INFO_TOPIC, CompressedFormat, Compression, Db3Options, DemoReader, DemoWriter, Error,
    Frame, GROUND_TRUTH_TOPIC, IMAGE_TOPIC, Inspection, JointState, METADATA_TOPIC, ReadOptions,
    Video, VideoOptions, WriterOptions, write_db3_from,
};
use image::{DynamicImage, Rgb, RgbImage};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use serde_json::json;

/// A fresh folder under the system temp dir, removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> Self {
        use std::sync::atomic::{AtomicU32, Ordering};
        static N: AtomicU32 = AtomicU32::new(0);
        let p = std::env::temp_dir().join(format!(
            "geotask-rosbag2-{tag}-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        std::fs::create_dir_all(&p).unwrap();
        Self(p)
    }
    fn join(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn rgb_frame(seed: u64, w: u32, h: u32) -> RgbImage {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    RgbImage::from_fn(w, h, |_, _| Rgb([rng.random(), rng.random(), rng.random()]))
}

fn camera_info() -> CameraInfo {
    CameraInfo {
        header: Header::default(),
        height: 12,
        width: 16,
        distortion_model: "plumb_bob".into(),
        d: vec![0.01, -0.02, 0.0, 0.0, 0.003],
        k: [15.0, 0.0, 8.0, 0.0, 15.5, 6.0, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [15.0, 0.0, 8.0, 0.0, 0.0, 15.5, 6.0, 0.0, 0.0, 0.0, 1.0, 0.0],
        binning_x: 0,
        binning_y: 0,
        roi: RegionOfInterest::default(),
    }
}

const FRAMES: usize = 6;

/// An MCAP demo set of `DemoWriter`: metadata, camera info, raw and PNG frames with ground
/// truth, and a joint-state topic.
fn write_mcap(path: &Path) {
    let options = WriterOptions::new(Compression::Zstd, 4096, "cam_optical").unwrap();
    let mut w = DemoWriter::create(path, options).unwrap();
    w.write_metadata(&json!({"task": "insertion", "seed": 7, "video_kind": "robot"}))
        .unwrap();
    w.write_camera_info(0, &camera_info()).unwrap();
    for i in 0..FRAMES {
        let t = 1_000_000_000 + i as u64 * 33_333_333;
        let frame = DynamicImage::ImageRgb8(rgb_frame(i as u64, 16, 12));
        w.write_image(t, &frame).unwrap();
        w.write_compressed_image(t, &frame, CompressedFormat::Png)
            .unwrap();
        w.write_ground_truth(t, &json!({"frame": i, "pose": [0.5, -0.25, i]}))
            .unwrap();
        let joints = JointState {
            header: Header::default(),
            name: vec!["joint_1".into(), "joint_2".into()],
            position: vec![0.1 * i as f64, -0.2],
            velocity: vec![],
            effort: vec![],
        };
        w.write_joint_state("/joint_states", t, &joints).unwrap();
    }
    w.finish().unwrap();
}

/// Which rosbag2 the test bag imitates.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Layout {
    /// ROS 2 Humble: schema version 3.
    Humble,
    /// ROS 2 Jazzy: schema version 4 (`type_description_hash`, `message_definitions`).
    Jazzy,
}

/// rosbag2's `CREATE TABLE` statements (`rosbag2_storage_sqlite3`/`sqlite_storage.cpp`,
/// `initialize()`), as this test's own copy.
fn create_tables(conn: &rusqlite::Connection, layout: Layout) {
    conn.execute_batch(
        "CREATE TABLE schema(schema_version INTEGER PRIMARY KEY,ros_distro TEXT NOT NULL);
         CREATE TABLE metadata(id INTEGER PRIMARY KEY,metadata_version INTEGER NOT NULL,metadata TEXT NOT NULL);",
    )
    .unwrap();
    match layout {
        Layout::Humble => conn
            .execute_batch(
                "CREATE TABLE topics(id INTEGER PRIMARY KEY,name TEXT NOT NULL,type TEXT NOT NULL,serialization_format TEXT NOT NULL,offered_qos_profiles TEXT NOT NULL);
                 INSERT INTO schema (schema_version, ros_distro) VALUES (3, 'humble');",
            )
            .unwrap(),
        Layout::Jazzy => conn
            .execute_batch(
                "CREATE TABLE topics(id INTEGER PRIMARY KEY,name TEXT NOT NULL,type TEXT NOT NULL,serialization_format TEXT NOT NULL,offered_qos_profiles TEXT NOT NULL,type_description_hash TEXT NOT NULL);
                 CREATE TABLE message_definitions(id INTEGER PRIMARY KEY,topic_type TEXT NOT NULL,encoding TEXT NOT NULL,encoded_message_definition TEXT NOT NULL,type_description_hash TEXT NOT NULL);
                 INSERT INTO schema (schema_version, ros_distro) VALUES (4, 'jazzy');",
            )
            .unwrap(),
    }
    conn.execute_batch(
        "CREATE TABLE messages(id INTEGER PRIMARY KEY,topic_id INTEGER NOT NULL,timestamp INTEGER NOT NULL, data BLOB NOT NULL);
         CREATE INDEX timestamp_idx ON messages (timestamp ASC);",
    )
    .unwrap();
}

/// `std_msgs/msg/String` in little-endian CDR, assembled by hand.
fn cdr_string(text: &[u8]) -> Vec<u8> {
    let mut out = vec![0, 1, 0, 0];
    out.extend(u32::try_from(text.len() + 1).unwrap().to_le_bytes());
    out.extend(text);
    out.push(0);
    out
}

/// One message for a test bag: topic, type, timestamp, data.
type Row = (String, String, i64, Vec<u8>);

/// The messages of an MCAP file in file order, as a rosbag2 recording of the same topics
/// would store them (JSON as `std_msgs/msg/String`), read with the `mcap` crate directly.
fn rows_of(mcap_path: &Path) -> Vec<Row> {
    let bytes = std::fs::read(mcap_path).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            let schema = m.channel.schema.as_ref().unwrap().name.clone();
            let (kind, data) = if m.channel.message_encoding == "json" {
                ("std_msgs/msg/String".to_string(), cdr_string(&m.data))
            } else {
                (schema, m.data.to_vec())
            };
            (
                m.channel.topic.clone(),
                kind,
                i64::try_from(m.log_time).unwrap(),
                data,
            )
        })
        .collect()
}

/// Writes `rows` into a new `.db3` file with rosbag2's schema; topics get ids in order of
/// first appearance, starting at `first_id`.
fn write_db3(path: &Path, layout: Layout, rows: &[Row], first_id: i64) {
    let mut conn = rusqlite::Connection::open(path).unwrap();
    create_tables(&conn, layout);
    let tx = conn.transaction().unwrap();
    let mut ids: Vec<(String, String, i64)> = Vec::new();
    for (topic, kind, t, data) in rows {
        let id = match ids.iter().find(|(n, k, _)| n == topic && k == kind) {
            Some((_, _, id)) => *id,
            None => {
                let id = first_id + ids.len() as i64;
                let qos = "- history: 3\n  depth: 0\n  reliability: 1\n  durability: 2";
                match layout {
                    Layout::Humble => tx.execute(
                        "INSERT INTO topics (id, name, type, serialization_format, offered_qos_profiles) VALUES (?1, ?2, ?3, 'cdr', ?4)",
                        rusqlite::params![id, topic, kind, qos],
                    ),
                    Layout::Jazzy => tx.execute(
                        "INSERT INTO topics (id, name, type, serialization_format, offered_qos_profiles, type_description_hash) VALUES (?1, ?2, ?3, 'cdr', ?4, 'RIHS01_00')",
                        rusqlite::params![id, topic, kind, qos],
                    ),
                }
                .unwrap();
                ids.push((topic.clone(), kind.clone(), id));
                id
            }
        };
        tx.execute(
            "INSERT INTO messages (timestamp, topic_id, data) VALUES (?1, ?2, ?3)",
            rusqlite::params![t, id, data],
        )
        .unwrap();
    }
    tx.commit().unwrap();
}

/// `metadata.yaml` as rosbag2 Jazzy writes it (abridged: the keys a reader needs, plus some
/// it must ignore).
fn write_metadata_yaml(dir: &Path, files: &[&str], extra: &str) {
    let mut y = String::from(
        "rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: sqlite3\n  duration:\n    nanoseconds: 166666665\n  starting_time:\n    nanoseconds_since_epoch: 0\n  message_count: 1\n  topics_with_message_count:\n    - topic_metadata:\n        name: /camera/image_raw\n        type: sensor_msgs/msg/Image\n        serialization_format: cdr\n        offered_qos_profiles: \"- history: 3\\n  depth: 0\"\n        type_description_hash: RIHS01_00\n      message_count: 6\n  compression_format: \"\"\n  compression_mode: \"\"\n  relative_file_paths:\n",
    );
    for f in files {
        y.push_str(&format!("    - {f}\n"));
    }
    y.push_str("  custom_data: ~\n  ros_distro: jazzy\n");
    y.push_str(extra);
    std::fs::write(dir.join("metadata.yaml"), y).unwrap();
}

fn collect(frames: impl Iterator<Item = geotask_dataset::Result<Frame>>) -> Vec<Frame> {
    frames.collect::<geotask_dataset::Result<Vec<_>>>().unwrap()
}

/// Everything a video gives: frames (index, time, stamp, encoding, pixel bytes) of one topic,
/// their ground truth, the metadata and the calibration.
fn contents(path: &Path, topic: Option<&str>) -> serde_json::Value {
    let video = Video::open(
        path,
        &VideoOptions {
            topic: topic.map(str::to_string),
            ..Default::default()
        },
    )
    .unwrap();
    let frames = collect(video.frames().unwrap());
    assert_eq!(frames.len(), video.len());
    json!({
        "topic": video.topic(),
        "frames": frames.iter().map(|f| json!({
            "index": f.index,
            "time": f.time_nanos,
            "stamp": [f.stamp.sec, f.stamp.nanosec],
            "encoding": f.encoding,
            "size": [f.image.width(), f.image.height()],
            "bytes": f.image.as_bytes(),
            "truth": video.ground_truth_at(f.time_nanos),
        })).collect::<Vec<_>>(),
        "ground_truth": video.ground_truth(),
        "metadata": video.metadata(),
        "calibration": video.calibration().map(|c| format!("{c:?}")),
    })
}

/// Asserts two [`contents`] are equal, naming the first part that differs (not the pixels).
fn assert_same(got: &serde_json::Value, want: &serde_json::Value, context: &str) {
    if got == want {
        return;
    }
    for key in ["topic", "metadata", "calibration", "ground_truth"] {
        assert_eq!(got[key], want[key], "{context}: {key}");
    }
    let (g, w) = (got["frames"].as_array(), want["frames"].as_array());
    assert_eq!(g.map(Vec::len), w.map(Vec::len), "{context}: frame count");
    for (i, (a, b)) in g.unwrap().iter().zip(w.unwrap()).enumerate() {
        for key in [
            "index", "time", "stamp", "encoding", "size", "truth", "bytes",
        ] {
            assert!(a[key] == b[key], "{context}: frame {i}: {key} differs");
        }
    }
    panic!("{context}: contents differ");
}

#[test]
fn a_bag_written_through_rosbag2s_schema_reads_as_the_mcap_does() {
    for layout in [Layout::Humble, Layout::Jazzy] {
        let dir = TempDir::new("same");
        let mcap = dir.join("demo.mcap");
        write_mcap(&mcap);
        let rows = rows_of(&mcap);
        // A bag folder with metadata.yaml, a lone .db3 file, and a recording that stopped
        // before rosbag2 wrote its metadata (a folder of .db3 files only).
        let bag = dir.join("bag");
        std::fs::create_dir(&bag).unwrap();
        write_db3(&bag.join("bag_0.db3"), layout, &rows, 1);
        write_metadata_yaml(&bag, &["bag_0.db3"], "");
        let lone = dir.join("lone.db3");
        write_db3(&lone, layout, &rows, 1);
        let crashed = dir.join("crashed");
        std::fs::create_dir(&crashed).unwrap();
        write_db3(&crashed.join("crashed_0.db3"), layout, &rows, 1);

        for topic in [None, Some("/camera/image_raw/compressed")] {
            let want = contents(&mcap, topic);
            assert_eq!(want["frames"].as_array().unwrap().len(), FRAMES);
            for path in [&bag, &lone, &crashed] {
                let context = format!("{layout:?} {}", path.display());
                assert_same(&contents(path, topic), &want, &context);
            }
        }
        let r = DemoReader::open(&bag).unwrap();
        assert_eq!(r.storage(), "sqlite3");
        assert_eq!(r.valid_messages(), rows.len() as u64);
        assert_eq!(r.camera_infos().len(), 1);
        let m = DemoReader::open(&mcap).unwrap();
        assert_eq!(r.counts(), m.counts());
        assert_eq!(r.image_topics(), m.image_topics());
        assert_eq!(r.camera_info(), m.camera_info());
        // inspect: the same image topic and metadata; the JSON topics show their bag type.
        let (a, b) = (
            Inspection::of(&mcap, None, false).unwrap(),
            Inspection::of(&bag, None, false).unwrap(),
        );
        assert_eq!(a.image, b.image);
        assert_eq!(a.metadata, b.metadata);
        let meta = b.topics.iter().find(|t| t.name == METADATA_TOPIC).unwrap();
        assert_eq!(
            (meta.schema.as_str(), meta.encoding.as_str()),
            ("std_msgs/msg/String", "cdr")
        );
    }
}

#[test]
fn a_split_bag_reads_its_files_in_order_with_their_own_topic_ids() {
    let dir = TempDir::new("split");
    let mcap = dir.join("demo.mcap");
    write_mcap(&mcap);
    let rows = rows_of(&mcap);
    let half = rows.len() / 2;
    let bag = dir.join("split");
    std::fs::create_dir(&bag).unwrap();
    // Each file has its own topics table; the second numbers its topics differently.
    write_db3(&bag.join("split_0.db3"), Layout::Humble, &rows[..half], 1);
    write_db3(&bag.join("split_1.db3"), Layout::Humble, &rows[half..], 40);
    write_metadata_yaml(&bag, &["split_0.db3", "split_1.db3"], "");
    assert_same(&contents(&bag, None), &contents(&mcap, None), "bag");
    // Older rosbag2 releases put the folder's name in front of each path.
    write_metadata_yaml(&bag, &["split/split_0.db3", "split/split_1.db3"], "");
    assert_same(&contents(&bag, None), &contents(&mcap, None), "bag");
}

#[test]
fn out_of_order_timestamps_come_out_in_time_order() {
    let dir = TempDir::new("order");
    let mcap = dir.join("demo.mcap");
    write_mcap(&mcap);
    let mut rows = rows_of(&mcap);
    rows.reverse();
    let lone = dir.join("reversed.db3");
    write_db3(&lone, Layout::Humble, &rows, 1);
    for topic in [IMAGE_TOPIC, "/camera/image_raw/compressed"] {
        assert_same(
            &contents(&lone, Some(topic)),
            &contents(&mcap, Some(topic)),
            topic,
        );
    }
    // The default is the first image topic in file order, as for MCAP: here the last
    // message, a compressed frame, comes first.
    let video = Video::open(&lone, &VideoOptions::default()).unwrap();
    assert_eq!(video.topic(), "/camera/image_raw/compressed");
}

#[test]
fn write_db3_from_round_trips_and_refuses_to_overwrite() {
    let dir = TempDir::new("convert");
    let mcap = dir.join("demo.mcap");
    write_mcap(&mcap);
    let bag = dir.join("out").join("demo_db3");
    let summary = write_db3_from(&mcap, &bag, &Db3Options::default()).unwrap();
    assert_eq!(summary.db3, bag.join("demo_db3_0.db3"));
    assert!(summary.skipped.is_empty());
    assert_eq!(summary.messages, rows_of(&mcap).len() as u64);
    assert_eq!(
        summary.bytes,
        std::fs::metadata(&summary.db3).unwrap().len()
    );
    for topic in [None, Some("/camera/image_raw/compressed")] {
        assert_same(&contents(&bag, topic), &contents(&mcap, topic), "converted");
    }
    // What rosbag2 Humble finds in it: its tables and schema version, the String topics.
    let conn = rusqlite::Connection::open(&summary.db3).unwrap();
    let version: i64 = conn
        .query_row("SELECT schema_version FROM schema", [], |r| r.get(0))
        .unwrap();
    assert_eq!(version, 3);
    let types: Vec<(String, String, String)> = conn
        .prepare("SELECT name, type, serialization_format FROM topics ORDER BY id")
        .unwrap()
        .query_map([], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))
        .unwrap()
        .collect::<rusqlite::Result<_>>()
        .unwrap();
    assert!(types.contains(&(
        GROUND_TRUTH_TOPIC.into(),
        "std_msgs/msg/String".into(),
        "cdr".into()
    )));
    assert!(types.contains(&(
        IMAGE_TOPIC.into(),
        "sensor_msgs/msg/Image".into(),
        "cdr".into()
    )));
    drop(conn);
    let yaml = std::fs::read_to_string(bag.join("metadata.yaml")).unwrap();
    assert!(
        yaml.starts_with(
            "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: sqlite3\n"
        ),
        "{yaml}"
    );
    assert!(
        yaml.contains("  relative_file_paths:\n    - demo_db3_0.db3\n"),
        "{yaml}"
    );
    assert!(
        yaml.contains(&format!("  message_count: {}\n", summary.messages)),
        "{yaml}"
    );
    // Never over an existing output unless asked; never over something that is not a bag.
    let err = write_db3_from(&mcap, &bag, &Db3Options::default()).unwrap_err();
    assert!(
        matches!(err, Error::InvalidParameter { field: "out", .. }),
        "{err:?}"
    );
    write_db3_from(&mcap, &bag, &Db3Options { overwrite: true }).unwrap();
    assert_same(&contents(&bag, None), &contents(&mcap, None), "bag");
    let other = dir.join("notes");
    std::fs::create_dir(&other).unwrap();
    std::fs::write(other.join("keep.txt"), "mine").unwrap();
    let err = write_db3_from(&mcap, &other, &Db3Options { overwrite: true }).unwrap_err();
    assert!(err.to_string().contains("refusing"), "{err}");
    assert!(other.join("keep.txt").exists());
    // No temporary folder left behind.
    let leftovers: Vec<_> = std::fs::read_dir(dir.join("out"))
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with('.'))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    // A db3 bag is not an input.
    let err = write_db3_from(&bag, &dir.join("again"), &Db3Options::default()).unwrap_err();
    assert!(
        matches!(err, Error::InvalidParameter { field: "input", .. }),
        "{err:?}"
    );
}

fn raw_db3(path: &Path, sql: &str) {
    let conn = rusqlite::Connection::open(path).unwrap();
    conn.execute_batch(sql).unwrap();
}

#[test]
fn a_missing_table_or_column_is_not_a_bag() {
    let dir = TempDir::new("missing");
    let path = dir.join("no_messages.db3");
    raw_db3(
        &path,
        "CREATE TABLE topics(id INTEGER PRIMARY KEY,name TEXT NOT NULL,type TEXT NOT NULL,serialization_format TEXT NOT NULL,offered_qos_profiles TEXT NOT NULL);",
    );
    let err = DemoReader::open(&path).unwrap_err();
    assert!(matches!(err, Error::NotABag { .. }), "{err:?}");
    let text = err.to_string();
    assert!(
        text.contains("no_messages.db3") && text.contains("`messages`") && text.contains("topics"),
        "{text}"
    );
    // Not damage: salvage does not turn it into an empty video.
    assert!(DemoReader::open_with(&path, ReadOptions { salvage: true }).is_err());

    let path = dir.join("no_timestamp.db3");
    raw_db3(
        &path,
        "CREATE TABLE topics(id INTEGER PRIMARY KEY,name TEXT NOT NULL,type TEXT NOT NULL,serialization_format TEXT NOT NULL);
         CREATE TABLE messages(id INTEGER PRIMARY KEY,topic_id INTEGER NOT NULL,data BLOB NOT NULL);",
    );
    let err = DemoReader::open(&path).unwrap_err();
    assert!(err.to_string().contains("no column `timestamp`"), "{err}");

    // An empty file is an empty SQLite database: no tables.
    let path = dir.join("empty.db3");
    std::fs::write(&path, b"").unwrap();
    let err = DemoReader::open(&path).unwrap_err();
    assert!(matches!(err, Error::NotABag { .. }), "{err:?}");
    assert!(err.to_string().contains("tables: none"), "{err}");

    // A folder that is neither a bag nor frames.
    let err = DemoReader::open(&dir.0).unwrap_err();
    assert!(
        matches!(err, Error::NotABag { .. } | Error::Sqlite { .. }),
        "{err:?}"
    );
}

#[test]
fn an_empty_bag_opens_with_no_topics_and_is_no_video() {
    let dir = TempDir::new("empty");
    let path = dir.join("empty.db3");
    write_db3(&path, Layout::Humble, &[], 1);
    let insp = Inspection::of(&path, None, false).unwrap();
    assert!(insp.topics.is_empty() && insp.image.is_none());
    assert_eq!(insp.metadata, json!({}));
    let err = Video::open(&path, &VideoOptions::default()).unwrap_err();
    assert!(matches!(err, Error::NoImageTopic { .. }), "{err:?}");
}

#[test]
fn bad_topic_types_are_typed_errors() {
    let dir = TempDir::new("types");
    let mcap = dir.join("demo.mcap");
    write_mcap(&mcap);
    let rows = rows_of(&mcap);
    // ROS 1's type names are not ROS 2 image topics: no image topic, and the error lists
    // what is there.
    let ros1: Vec<Row> = rows
        .iter()
        .map(|(n, k, t, d)| (n.clone(), k.replace("/msg/", "/"), *t, d.clone()))
        .collect();
    let path = dir.join("ros1.db3");
    write_db3(&path, Layout::Humble, &ros1, 1);
    let err = Video::open(&path, &VideoOptions::default()).unwrap_err();
    assert!(matches!(err, Error::NoImageTopic { .. }), "{err:?}");
    assert!(
        err.to_string()
            .contains("/camera/image_raw [sensor_msgs/Image]"),
        "{err}"
    );
    // An image topic that is not CDR.
    let path = dir.join("json_image.db3");
    write_db3(&path, Layout::Humble, &rows, 1);
    raw_db3(
        &path,
        "UPDATE topics SET serialization_format = 'json' WHERE name = '/camera/image_raw';",
    );
    let err = Video::open(
        &path,
        &VideoOptions {
            topic: Some(IMAGE_TOPIC.into()),
            ..Default::default()
        },
    )
    .unwrap_err();
    assert!(
        matches!(&err, Error::UnknownEncoding { kind: "message encoding", encoding, .. } if encoding == "json"),
        "{err:?}"
    );
    // A type that is not text: the table, the row and the column.
    let path = dir.join("blob_type.db3");
    write_db3(&path, Layout::Humble, &rows, 1);
    // (A TEXT column turns an integer into text; a blob stays a blob.)
    raw_db3(&path, "UPDATE topics SET type = x'2a00' WHERE id = 2;");
    let err = DemoReader::open(&path).unwrap_err();
    assert!(
        matches!(
            err,
            Error::BadRow {
                table: "topics",
                id: 2,
                column: "type",
                ..
            }
        ),
        "{err:?}"
    );
    let text = err.to_string();
    assert!(
        text.contains("blob_type.db3") && text.contains("expected text, found a blob"),
        "{text}"
    );
}

#[test]
fn bad_rows_and_bad_cdr_end_the_file_under_salvage() {
    let dir = TempDir::new("rows");
    let mcap = dir.join("demo.mcap");
    write_mcap(&mcap);
    let rows = rows_of(&mcap);
    let frames_before = |cut: usize| {
        rows[..cut]
            .iter()
            .filter(|(n, ..)| n == IMAGE_TOPIC)
            .count()
    };
    // The row id of the 4th raw frame.
    let fourth = rows
        .iter()
        .enumerate()
        .filter(|(_, (n, ..))| n == IMAGE_TOPIC)
        .nth(3)
        .unwrap()
        .0;
    let id = fourth as i64 + 1;
    let want = contents(&mcap, None);
    for (name, sql, check) in [
        (
            "negative",
            format!("UPDATE messages SET timestamp = -5 WHERE id = {id};"),
            "timestamp",
        ),
        (
            "topic",
            format!("UPDATE messages SET topic_id = 99 WHERE id = {id};"),
            "topic_id",
        ),
        (
            "cdr",
            format!("UPDATE messages SET data = x'00010000ffffff' WHERE id = {id};"),
            "bad CDR",
        ),
        (
            "short",
            format!(
                "UPDATE messages SET data = substr(data, 1, length(data) - 3) WHERE id = {id};"
            ),
            "bad CDR",
        ),
        (
            "text",
            format!("UPDATE messages SET data = 'abc' WHERE id = {id};"),
            "expected a blob, found text",
        ),
    ] {
        let path = dir.join(&format!("{name}.db3"));
        write_db3(&path, Layout::Humble, &rows, 1);
        raw_db3(&path, &sql);
        let err = DemoReader::open(&path).unwrap_err();
        let text = err.to_string();
        assert!(
            text.contains(&format!("{name}.db3")) && text.contains(check),
            "{text}"
        );
        assert!(err.is_damage(), "{err:?}");
        // Salvage keeps exactly the messages before the bad row.
        let r = DemoReader::open_with(&path, ReadOptions { salvage: true }).unwrap();
        assert!(r.damage().is_some());
        assert_eq!(r.valid_messages(), fourth as u64);
        let got = collect(r.frames(None).unwrap());
        assert_eq!(got.len(), frames_before(fourth));
        assert_eq!(got.len(), 3);
        let video = Video::open(
            &path,
            &VideoOptions {
                salvage: true,
                ..Default::default()
            },
        )
        .unwrap();
        let partial = collect(video.frames().unwrap());
        for (g, w) in partial.iter().zip(want["frames"].as_array().unwrap()) {
            assert_eq!(json!(g.image.as_bytes()), w["bytes"]);
        }
    }
    // Bad JSON inside a String message.
    let path = dir.join("json.db3");
    write_db3(&path, Layout::Humble, &rows, 1);
    let gt = rows
        .iter()
        .position(|(n, ..)| n == GROUND_TRUTH_TOPIC)
        .unwrap() as i64
        + 1;
    let bad = cdr_string(b"{not json");
    let conn = rusqlite::Connection::open(&path).unwrap();
    conn.execute(
        "UPDATE messages SET data = ?1 WHERE id = ?2",
        rusqlite::params![bad, gt],
    )
    .unwrap();
    drop(conn);
    let err = DemoReader::open(&path).unwrap_err();
    assert!(
        matches!(&err, Error::Json { topic, index: 0, .. } if topic == GROUND_TRUTH_TOPIC),
        "{err:?}"
    );
}

#[test]
fn truncated_db3_files_are_typed_errors_and_salvage_keeps_a_prefix() {
    let dir = TempDir::new("truncate");
    let mcap = dir.join("demo.mcap");
    write_mcap(&mcap);
    let lone = dir.join("whole.db3");
    write_db3(&lone, Layout::Humble, &rows_of(&mcap), 1);
    let bytes = std::fs::read(&lone).unwrap();
    let want = contents(&mcap, None);
    let want_frames = want["frames"].as_array().unwrap();
    let cut_path = dir.join("cut.db3");
    let page = 4096;
    let mut cuts: Vec<usize> = vec![10, 99, 100, 512];
    cuts.extend((1..bytes.len() / page).map(|p| p * page));
    cuts.extend((1..bytes.len() / page).map(|p| p * page + 700));
    let mut salvaged = std::collections::BTreeSet::new();
    for cut in cuts.into_iter().filter(|&c| c < bytes.len()) {
        std::fs::write(&cut_path, &bytes[..cut]).unwrap();
        match DemoReader::open(&cut_path) {
            Ok(r) => {
                // SQLite reads what the pages it still has hold; whatever opens is exact.
                let got = collect(r.frames(None).unwrap());
                assert!(got.len() <= FRAMES, "cut {cut}");
            }
            Err(e) => {
                assert!(e.to_string().contains("cut.db3"), "cut {cut}: {e}");
                assert!(
                    matches!(
                        e,
                        Error::Sqlite { .. } | Error::NotABag { .. } | Error::BadRow { .. }
                    ),
                    "cut {cut}: {e:?}"
                );
            }
        }
        if let Ok(r) = DemoReader::open_with(&cut_path, ReadOptions { salvage: true }) {
            assert!(r.damage().is_some(), "cut {cut}");
            let got = match r.frames(None) {
                Ok(f) => f.collect::<Vec<_>>(),
                Err(Error::NoImageTopic { .. }) => Vec::new(),
                Err(e) => panic!("cut {cut}: {e}"),
            };
            salvaged.insert(got.len());
            // The frames kept are the first ones, exactly: a frame whose pages were cut
            // ended the validating pass, so every frame kept decodes.
            for (g, w) in got.iter().zip(want_frames) {
                let g = g.as_ref().unwrap();
                assert_eq!(json!(g.image.as_bytes()), w["bytes"], "cut {cut}");
                assert_eq!(json!(g.time_nanos), w["time"], "cut {cut}");
            }
        }
    }
    // The repaired copy gives back more and more of the frames as less is cut.
    assert!(salvaged.len() >= 3, "{salvaged:?}");
    assert!(salvaged.contains(&0), "{salvaged:?}");
}

#[test]
fn metadata_yaml_is_checked() {
    let dir = TempDir::new("yaml");
    let mcap = dir.join("demo.mcap");
    write_mcap(&mcap);
    let bag = dir.join("bag");
    std::fs::create_dir(&bag).unwrap();
    write_db3(&bag.join("bag_0.db3"), Layout::Jazzy, &rows_of(&mcap), 1);
    write_metadata_yaml(&bag, &["bag_1.db3"], "");
    let err = DemoReader::open(&bag).unwrap_err();
    assert!(
        matches!(err, Error::NotABag { .. }) && err.to_string().contains("bag_1.db3"),
        "{err}"
    );
    std::fs::write(
        bag.join("metadata.yaml"),
        "rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: sqlite3\n  compression_format: zstd\n  compression_mode: FILE\n  relative_file_paths:\n    - bag_0.db3.zstd\n",
    )
    .unwrap();
    let err = DemoReader::open(&bag).unwrap_err();
    assert!(matches!(err, Error::UnsupportedBag { .. }), "{err:?}");
    std::fs::write(
        bag.join("metadata.yaml"),
        "rosbag2_bagfile_information:\n  version: [\n",
    )
    .unwrap();
    let err = DemoReader::open(&bag).unwrap_err();
    assert!(matches!(err, Error::Yaml { .. }), "{err:?}");
    // A rosbag2 MCAP bag of one file reads as that file.
    let mcap_bag = dir.join("mcap_bag");
    std::fs::create_dir(&mcap_bag).unwrap();
    std::fs::copy(&mcap, mcap_bag.join("mcap_bag_0.mcap")).unwrap();
    std::fs::write(
        mcap_bag.join("metadata.yaml"),
        "rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: mcap\n  relative_file_paths:\n    - mcap_bag_0.mcap\n",
    )
    .unwrap();
    assert_same(
        &contents(&mcap_bag, None),
        &contents(&mcap, None),
        "mcap bag",
    );
    assert_eq!(DemoReader::open(&mcap_bag).unwrap().storage(), "mcap");
}

#[test]
fn camera_info_of_the_bag_is_the_calibration() {
    let dir = TempDir::new("calib");
    let mcap = dir.join("demo.mcap");
    write_mcap(&mcap);
    let bag = dir.join("bag");
    write_db3_from(&mcap, &bag, &Db3Options::default()).unwrap();
    let video = Video::open(&bag, &VideoOptions::default()).unwrap();
    let c = video.calibration().unwrap();
    assert_eq!(c.camera_name, "cam_optical");
    assert_eq!(c.camera_matrix, camera_info().k);
    assert_eq!(
        video
            .reader()
            .unwrap()
            .camera_info()
            .unwrap()
            .header
            .frame_id,
        "cam_optical"
    );
    let _ = CAMERA_INFO_TOPIC;
}

/// A small valid bag's bytes, for the fuzz-like tests.
fn small_db3() -> Vec<u8> {
    let dir = TempDir::new("small");
    let mcap = dir.join("demo.mcap");
    write_mcap(&mcap);
    let path = dir.join("small.db3");
    write_db3(&path, Layout::Humble, &rows_of(&mcap), 1);
    std::fs::read(&path).unwrap()
}

fn exercise(path: &Path) {
    for salvage in [false, true] {
        if let Ok(r) = DemoReader::open_with(path, ReadOptions { salvage }) {
            let _ = Inspection::of(path, None, salvage);
            for t in r.image_topics() {
                if let Ok(frames) = r.frames(Some(&t.topic)) {
                    for f in frames.take(FRAMES + 1) {
                        let _ = f;
                    }
                }
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// Random bytes as a `.db3` file (with and without SQLite's header in front) are an
    /// error or a result, never a panic.
    #[test]
    fn random_bytes_as_a_db3_never_panic(
        bytes in proptest::collection::vec(any::<u8>(), 0..9000),
        header in any::<bool>(),
    ) {
        let dir = TempDir::new("random");
        let path = dir.join("random.db3");
        let mut data = Vec::new();
        if header {
            data.extend_from_slice(b"SQLite format 3\0");
        }
        data.extend(&bytes);
        std::fs::write(&path, &data).unwrap();
        match DemoReader::open(&path) {
            Ok(_) => prop_assert!(data.is_empty() || header),
            Err(e) => prop_assert!(e.to_string().contains("random.db3"), "{}", e),
        }
        exercise(&path);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// A valid bag with random bytes overwritten: a typed error or a result, never a panic.
    #[test]
    fn corrupted_db3_files_never_panic(seed in any::<u64>(), flips in 1usize..40) {
        static BYTES: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
        let mut bytes = BYTES.get_or_init(small_db3).clone();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        for _ in 0..flips {
            let i = rng.random_range(0..bytes.len());
            bytes[i] = rng.random();
        }
        let dir = TempDir::new("flip");
        let path = dir.join("flipped.db3");
        std::fs::write(&path, &bytes).unwrap();
        exercise(&path);
    }
}

#[test]
fn image_messages_written_by_hand_decode_like_the_writers() {
    // A bgr8 frame with row padding, encoded through the crate's codec, in a bag.
    let dir = TempDir::new("bgr");
    let img = rgb_frame(3, 5, 4);
    let mut data = Vec::new();
    for row in img.rows() {
        for p in row {
            data.extend([p[2], p[1], p[0]]);
        }
        data.extend([0, 0]);
    }
    let msg = Image {
        header: Header::default(),
        height: 4,
        width: 5,
        encoding: "bgr8".into(),
        is_bigendian: 0,
        step: 17,
        data,
    };
    let path = dir.join("bgr.db3");
    write_db3(
        &path,
        Layout::Jazzy,
        &[(
            "/cam".into(),
            "sensor_msgs/msg/Image".into(),
            5,
            msg.encode().unwrap(),
        )],
        1,
    );
    let video = Video::open(&path, &VideoOptions::default()).unwrap();
    let frames = collect(video.frames().unwrap());
    assert_eq!(frames[0].image.as_rgb8().unwrap(), &img);
    assert_eq!(frames[0].time_nanos, 5);
}
