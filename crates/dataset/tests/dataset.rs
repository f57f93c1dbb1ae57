//! Integration tests of the demo-set files: round trips of every message type, a file built by a
//! second, independent path, damage (truncation at every record boundary, bad CRC, size
//! mismatch), salvage exactness, folder videos and camera_info YAML files.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::too_many_arguments
)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use geotask_dataset::msgs::{self, CameraInfo, Header, Image, RegionOfInterest, Time};
use geotask_dataset::{
    CAMERA_INFO_TOPIC, COMPRESSED_IMAGE_TOPIC, CameraCalibration, CompressedFormat, Compression,
    DemoReader, DemoWriter, Error, FOLDER_TOPIC, Frame, GROUND_TRUTH_TOPIC, IMAGE_TOPIC,
    Inspection, METADATA_TOPIC, ReadOptions, Video, VideoOptions, WriterOptions,
};
use image::{DynamicImage, GrayImage, Luma, Rgb, RgbImage, Rgba, RgbaImage};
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
            "geotask-dataset-{tag}-{}-{}",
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
        height: 6,
        width: 8,
        distortion_model: "plumb_bob".into(),
        d: vec![0.01, -0.02, 0.0, 0.0, 0.003],
        k: [5.0, 0.0, 4.0, 0.0, 5.5, 3.0, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [5.0, 0.0, 4.0, 0.0, 0.0, 5.5, 3.0, 0.0, 0.0, 0.0, 1.0, 0.0],
        binning_x: 0,
        binning_y: 0,
        roi: RegionOfInterest {
            x_offset: 1,
            y_offset: 0,
            height: 4,
            width: 5,
            do_rectify: true,
        },
    }
}

fn collect(frames: impl Iterator<Item = geotask_dataset::Result<Frame>>) -> Vec<Frame> {
    frames.collect::<geotask_dataset::Result<Vec<_>>>().unwrap()
}

#[test]
fn round_trip_of_every_message_type() {
    for compression in [Compression::Zstd, Compression::Lz4, Compression::None] {
        let dir = TempDir::new("roundtrip");
        let path = dir.join("all.mcap");
        let options = WriterOptions::new(compression, 64 * 1024, "cam_optical").unwrap();
        let mut w = DemoWriter::create(&path, options).unwrap();
        let meta =
            json!({"task": "sorting", "object": "block-A", "seed": 42, "video_kind": "human"});
        w.write_metadata(&meta).unwrap();
        w.write_camera_info(0, &camera_info()).unwrap();
        let rgb: Vec<RgbImage> = (0..4).map(|i| rgb_frame(i, 8, 6)).collect();
        let grey = GrayImage::from_fn(5, 3, |x, y| Luma([(x * 10 + y) as u8]));
        let rgba = RgbaImage::from_fn(3, 2, |x, y| Rgba([x as u8, y as u8, 7, 200]));
        let deep = image::ImageBuffer::<Luma<u16>, Vec<u16>>::from_fn(4, 2, |x, y| {
            Luma([(x * 1000 + y * 7 + 300) as u16])
        });
        for (i, f) in rgb.iter().enumerate() {
            let t = 1_000_000_000 + i as u64 * 33_333_333;
            w.write_image(t, &DynamicImage::ImageRgb8(f.clone()))
                .unwrap();
            w.write_ground_truth(t, &json!({"frame": i, "pose": [0.1, 0.2, i]}))
                .unwrap();
            w.write_compressed_image(
                t,
                &DynamicImage::ImageRgb8(f.clone()),
                CompressedFormat::Png,
            )
            .unwrap();
        }
        // bgr8 / bgra8 / mono8 / rgba8 / mono16 messages on topics of their own.
        let bgr: Vec<u8> = rgb[0].pixels().flat_map(|p| [p[2], p[1], p[0]]).collect();
        let bgr_msg = Image {
            header: Header::default(),
            height: 6,
            width: 8,
            encoding: "bgr8".into(),
            is_bigendian: 0,
            step: 24,
            data: bgr,
        };
        w.write_image_message("/cam/bgr", 5, &bgr_msg).unwrap();
        let bgra: Vec<u8> = rgba
            .pixels()
            .flat_map(|p| [p[2], p[1], p[0], p[3]])
            .collect();
        let bgra_msg = Image {
            encoding: "bgra8".into(),
            height: 2,
            width: 3,
            step: 12,
            data: bgra,
            ..Image::default()
        };
        w.write_image_message("/cam/bgra", 5, &bgra_msg).unwrap();
        // write_image stores mono8 / rgba8 / mono16 on IMAGE_TOPIC; a second file has those.
        let summary = w.finish().unwrap();
        assert_eq!(summary.messages[IMAGE_TOPIC], 4);
        assert_eq!(summary.messages[GROUND_TRUTH_TOPIC], 4);

        let r = DemoReader::open(&path).unwrap();
        assert_eq!(r.metadata(), Some(&meta));
        let mut expected_info = camera_info();
        expected_info.header.frame_id = "cam_optical".into();
        assert_eq!(r.camera_info(), Some(&expected_info));
        let frames = collect(r.frames(None).unwrap());
        assert_eq!(frames.len(), 4);
        for (i, f) in frames.iter().enumerate() {
            let t = 1_000_000_000 + i as u64 * 33_333_333;
            assert_eq!(f.time_nanos, t);
            assert_eq!(f.stamp.to_nanos(), Some(t));
            assert_eq!(f.encoding, "rgb8");
            assert_eq!(f.image, DynamicImage::ImageRgb8(rgb[i].clone()));
            assert_eq!(r.ground_truth_at(t).unwrap()["frame"], i);
        }
        let png = collect(r.frames(Some(COMPRESSED_IMAGE_TOPIC)).unwrap());
        assert_eq!(png.len(), 4);
        assert_eq!(png[3].image, DynamicImage::ImageRgb8(rgb[3].clone()));
        assert_eq!(png[3].encoding, "png");
        let bgr_back = collect(r.frames(Some("/cam/bgr")).unwrap());
        assert_eq!(bgr_back[0].image, DynamicImage::ImageRgb8(rgb[0].clone()));
        let bgra_back = collect(r.frames(Some("/cam/bgra")).unwrap());
        assert_eq!(bgra_back[0].image, DynamicImage::ImageRgba8(rgba.clone()));

        // The summary has statistics, chunk indexes and the chosen compression.
        let bytes = std::fs::read(&path).unwrap();
        let s = mcap::Summary::read(&bytes).unwrap().unwrap();
        assert!(!s.chunk_indexes.is_empty());
        let want = match compression {
            Compression::Zstd => "zstd",
            Compression::Lz4 => "lz4",
            Compression::None => "",
        };
        assert!(s.chunk_indexes.iter().all(|c| c.compression == want));
        assert!(s.stats.unwrap().message_count > 0);
        let image_schema = s
            .schemas
            .values()
            .find(|sc| sc.name == "sensor_msgs/msg/Image")
            .unwrap();
        assert_eq!(image_schema.encoding, "ros2msg");
        assert_eq!(&image_schema.data[..], msgs::image_schema_text().as_bytes());

        // mono8, rgba8, mono16 through write_image.
        let path2 = dir.join("other.mcap");
        for (k, img) in [
            DynamicImage::ImageLuma8(grey.clone()),
            DynamicImage::ImageRgba8(rgba.clone()),
            DynamicImage::ImageLuma16(deep.clone()),
        ]
        .into_iter()
        .enumerate()
        {
            let mut w = DemoWriter::create(&path2, WriterOptions::default()).unwrap();
            w.write_image(k as u64, &img).unwrap();
            w.finish().unwrap();
            let r = DemoReader::open(&path2).unwrap();
            let f = collect(r.frames(None).unwrap());
            assert_eq!(f[0].image, img);
        }
        // JPEG is lossy: close, not equal.
        let mut w = DemoWriter::create(&path2, WriterOptions::default()).unwrap();
        let smooth = RgbImage::from_fn(16, 16, |x, y| Rgb([(x * 8) as u8, (y * 8) as u8, 100]));
        w.write_compressed_image(
            0,
            &DynamicImage::ImageRgb8(smooth.clone()),
            CompressedFormat::Jpeg { quality: 95 },
        )
        .unwrap();
        w.finish().unwrap();
        let r = DemoReader::open(&path2).unwrap();
        let f = collect(r.frames(None).unwrap());
        assert_eq!(f[0].encoding, "jpeg");
        let back = f[0].image.to_rgb8();
        let max_err = back
            .as_raw()
            .iter()
            .zip(smooth.as_raw())
            .map(|(a, b)| a.abs_diff(*b))
            .max()
            .unwrap();
        assert!(max_err < 16, "jpeg error {max_err}");
    }
}

#[test]
fn writer_is_atomic_and_validates() {
    let dir = TempDir::new("atomic");
    let path = dir.join("demo.mcap");
    std::fs::write(&path, b"old contents").unwrap();
    let mut w = DemoWriter::create(&path, WriterOptions::default()).unwrap();
    w.write_image(10, &DynamicImage::ImageRgb8(rgb_frame(1, 4, 4)))
        .unwrap();
    // Until finish, the old file is untouched.
    assert_eq!(std::fs::read(&path).unwrap(), b"old contents");
    // Out-of-order time on one topic.
    let err = w
        .write_image(9, &DynamicImage::ImageRgb8(rgb_frame(1, 4, 4)))
        .unwrap_err();
    assert!(matches!(err, Error::InvalidMessage { ref topic, .. } if topic == IMAGE_TOPIC));
    assert!(w.write_metadata(&json!([1, 2])).is_err());
    assert!(w.write_ground_truth(10, &json!("text")).is_err());
    let bad = Image {
        encoding: "rgb8".into(),
        width: 4,
        height: 2,
        step: 12,
        data: vec![0; 23],
        ..Image::default()
    };
    assert!(w.write_image_message("/x", 0, &bad).is_err());
    let bad_step = Image {
        step: 11,
        data: vec![0; 22],
        ..bad.clone()
    };
    assert!(w.write_image_message("/x", 0, &bad_step).is_err());
    w.finish().unwrap();
    assert!(DemoReader::open(&path).is_ok());
    // A dropped writer leaves no temporary file and does not touch the target.
    let before = std::fs::read(&path).unwrap();
    let w = DemoWriter::create(&path, WriterOptions::default()).unwrap();
    drop(w);
    assert_eq!(std::fs::read(&path).unwrap(), before);
    let names: Vec<_> = std::fs::read_dir(&dir.0)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names.len(), 1, "{names:?}");
    // Invalid options are rejected at construction.
    assert!(WriterOptions::new(Compression::Zstd, 10, "f").is_err());
    assert!(WriterOptions::new(Compression::Zstd, 4096, "").is_err());
}

/// Hand-built CDR of `sensor_msgs/msg/Image`, byte by byte from the IDL layout (independent of
/// the crate's encoder).
fn hand_cdr_image(
    big_endian: bool,
    sec: i32,
    nsec: u32,
    w: u32,
    h: u32,
    enc: &str,
    step: u32,
    data: &[u8],
) -> Vec<u8> {
    let mut b: Vec<u8> = if big_endian {
        vec![0, 0, 0, 0]
    } else {
        vec![0, 1, 0, 0]
    };
    let u32b = |v: u32| {
        if big_endian {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        }
    };
    let pad4 = |b: &mut Vec<u8>| {
        while !(b.len() - 4).is_multiple_of(4) {
            b.push(0);
        }
    };
    b.extend(if big_endian {
        sec.to_be_bytes()
    } else {
        sec.to_le_bytes()
    });
    b.extend(u32b(nsec));
    let frame = b"camera\0";
    b.extend(u32b(frame.len() as u32));
    b.extend(frame);
    pad4(&mut b);
    b.extend(u32b(h));
    b.extend(u32b(w));
    b.extend(u32b(enc.len() as u32 + 1));
    b.extend(enc.as_bytes());
    b.push(0);
    b.push(if big_endian { 1 } else { 0 }); // is_bigendian
    pad4(&mut b);
    b.extend(u32b(step));
    b.extend(u32b(data.len() as u32));
    b.extend(data);
    b
}

fn raw_file(path: &Path, messages: &[(&str, &str, &str, u64, Vec<u8>)]) {
    // (topic, schema name, message encoding, log time, bytes) through the raw mcap writer.
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = mcap::WriteOptions::new()
        .compression(None)
        .chunk_size(Some(1024))
        .create(file)
        .unwrap();
    let mut channels: BTreeMap<String, u16> = BTreeMap::new();
    for (seq, (topic, schema, encoding, t, data)) in messages.iter().enumerate() {
        let id = match channels.get(*topic) {
            Some(&id) => id,
            None => {
                let (schema_enc, text) = if *encoding == "json" {
                    ("jsonschema", "{\"type\":\"object\"}".to_string())
                } else {
                    ("ros2msg", msgs::image_schema_text())
                };
                let s = w.add_schema(schema, schema_enc, text.as_bytes()).unwrap();
                let id = w.add_channel(s, topic, encoding, &BTreeMap::new()).unwrap();
                channels.insert(topic.to_string(), id);
                id
            }
        };
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: id,
                sequence: seq as u32,
                log_time: *t,
                publish_time: *t,
            },
            data,
        )
        .unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn independently_written_file_reads_correctly() {
    let dir = TempDir::new("independent");
    let path = dir.join("bag.mcap");
    // 3x2 bgr8 frames with 2 bytes of row padding (step 11), little- and big-endian CDR, logged
    // out of order: the reader must return them by log time.
    let frame = |v: u8| -> Vec<u8> {
        let mut d = Vec::new();
        for row in 0..2u8 {
            for col in 0..3u8 {
                d.extend([v, row, col]); // b, g, r
            }
            d.extend([0xEE, 0xEE]);
        }
        d
    };
    // A depth topic (32FC1, not decoded here) and a compressedDepth topic come first: the
    // default topic is the first one this crate decodes.
    let depth_png = msgs::CompressedImage {
        header: Header::default(),
        format: "16UC1; compressedDepth png".into(),
        data: vec![0; 16],
    }
    .encode()
    .unwrap();
    let msgs = vec![
        (
            "/depth",
            "sensor_msgs/msg/Image",
            "cdr",
            2_000,
            hand_cdr_image(false, 0, 2_000, 1, 1, "32FC1", 4, &[0, 0, 128, 63]),
        ),
        (
            "/depth/compressedDepth",
            "sensor_msgs/msg/CompressedImage",
            "cdr",
            2_000,
            depth_png,
        ),
        (
            "/usb_cam/image_raw",
            "sensor_msgs/msg/Image",
            "cdr",
            3_000,
            hand_cdr_image(false, 0, 3_000, 3, 2, "bgr8", 11, &frame(30)),
        ),
        (
            "/usb_cam/image_raw",
            "sensor_msgs/msg/Image",
            "cdr",
            1_000,
            hand_cdr_image(true, 0, 1_000, 3, 2, "bgr8", 11, &frame(10)),
        ),
        (
            "/geotask/metadata",
            "geotask/Metadata",
            "json",
            0,
            br#"{"task":"folding"}"#.to_vec(),
        ),
        (
            "/usb_cam/image_raw",
            "sensor_msgs/msg/Image",
            "cdr",
            2_000,
            hand_cdr_image(false, 0, 2_000, 3, 2, "bgr8", 11, &frame(20)),
        ),
    ];
    raw_file(&path, &msgs);
    let r = DemoReader::open(&path).unwrap();
    assert_eq!(r.metadata().unwrap()["task"], "folding");
    let topics = r.topics();
    assert_eq!(topics.len(), 4);
    assert_eq!(topics[2].name, "/usb_cam/image_raw");
    assert_eq!(topics[2].count, 3);
    assert_eq!(r.image_topic(None).unwrap().topic, "/usb_cam/image_raw");
    let err = r
        .frames(Some("/depth/compressedDepth"))
        .unwrap()
        .next()
        .unwrap()
        .unwrap_err();
    assert!(
        matches!(
            err,
            Error::UnknownEncoding {
                kind: "compressed image format",
                ..
            }
        ),
        "{err}"
    );
    let frames = collect(r.frames(None).unwrap());
    assert_eq!(
        frames.iter().map(|f| f.time_nanos).collect::<Vec<_>>(),
        vec![1_000, 2_000, 3_000]
    );
    for (f, v) in frames.iter().zip([10u8, 20, 30]) {
        assert_eq!(
            f.stamp,
            Time {
                sec: 0,
                nanosec: f.time_nanos as u32
            }
        );
        let rgb = f.image.as_rgb8().unwrap();
        assert_eq!(rgb.dimensions(), (3, 2));
        for (x, y, p) in rgb.enumerate_pixels() {
            assert_eq!(p.0, [x as u8, y as u8, v]);
        }
    }
    // The 32FC1 topic opens (validated sizes) but its pixels are an unknown encoding.
    let err = r
        .frames(Some("/depth"))
        .unwrap()
        .next()
        .unwrap()
        .unwrap_err();
    assert!(
        matches!(err, Error::UnknownEncoding { ref topic, ref encoding, .. } if topic == "/depth" && encoding == "32FC1"),
        "{err}"
    );
    let msg = err.to_string();
    assert!(msg.contains("bag.mcap") && msg.contains("/depth"), "{msg}");
    // A missing topic names the file, the topic and what is there.
    let err = r.frames(Some("/nope")).unwrap_err();
    assert!(matches!(err, Error::MissingTopic { .. }));
    assert!(err.to_string().contains("/usb_cam/image_raw"), "{err}");
    let err = r.frames(Some(METADATA_TOPIC)).unwrap_err();
    assert!(matches!(err, Error::MissingTopic { .. }), "{err}");
}

#[test]
fn size_mismatch_and_unknown_message_encoding() {
    let dir = TempDir::new("mismatch");
    let path = dir.join("bad.mcap");
    let good = hand_cdr_image(false, 0, 1, 2, 2, "rgb8", 6, &[1; 12]);
    let short = hand_cdr_image(false, 0, 2, 2, 2, "rgb8", 6, &[1; 11]);
    raw_file(
        &path,
        &[
            ("/cam", "sensor_msgs/msg/Image", "cdr", 1, good.clone()),
            ("/cam", "sensor_msgs/msg/Image", "cdr", 2, short),
            ("/cam", "sensor_msgs/msg/Image", "cdr", 3, good.clone()),
        ],
    );
    let err = DemoReader::open(&path).unwrap_err();
    match &err {
        Error::SizeMismatch {
            topic,
            index,
            detail,
            ..
        } => {
            assert_eq!(topic, "/cam");
            assert_eq!(*index, 1);
            assert!(detail.contains("11 bytes"), "{detail}");
        }
        other => panic!("{other}"),
    }
    let r = DemoReader::open_with(&path, ReadOptions { salvage: true }).unwrap();
    assert!(matches!(r.damage(), Some(Error::SizeMismatch { .. })));
    assert_eq!(collect(r.frames(None).unwrap()).len(), 1);

    // An image schema with a ROS 1 message encoding cannot be read.
    raw_file(
        &path,
        &[("/cam", "sensor_msgs/msg/Image", "ros1", 1, vec![1, 2, 3])],
    );
    let r = DemoReader::open(&path).unwrap();
    assert!(matches!(r.frames(None), Err(Error::NoImageTopic { .. })));
    assert!(matches!(
        r.frames(Some("/cam")),
        Err(Error::UnknownEncoding {
            kind: "message encoding",
            ..
        })
    ));
    // Garbage CDR.
    raw_file(
        &path,
        &[(
            "/cam",
            "sensor_msgs/msg/Image",
            "cdr",
            1,
            vec![0, 1, 0, 0, 9],
        )],
    );
    assert!(matches!(DemoReader::open(&path), Err(Error::Cdr { .. })));
}

/// Offsets where each top-level record ends (after the leading magic), walking the file.
fn record_ends(bytes: &[u8]) -> Vec<(usize, u8)> {
    let mut pos = 8;
    let mut out = vec![(8, 0)];
    while pos + 9 <= bytes.len() {
        let op = bytes[pos];
        let len = u64::from_le_bytes(bytes[pos + 1..pos + 9].try_into().unwrap()) as usize;
        pos += 9 + len;
        out.push((pos, op));
        if op == mcap::records::op::FOOTER {
            break;
        }
    }
    out
}

/// A small damaged-file fixture: frames big enough that every chunk holds about one frame.
fn small_file(dir: &TempDir, compression: Compression) -> (PathBuf, Vec<RgbImage>) {
    let path = dir.join("small.mcap");
    let options = WriterOptions::new(compression, 1024, "cam").unwrap();
    let mut w = DemoWriter::create(&path, options).unwrap();
    w.write_metadata(&json!({"task": "screwing"})).unwrap();
    let frames: Vec<RgbImage> = (0..5).map(|i| rgb_frame(100 + i, 20, 20)).collect();
    for (i, f) in frames.iter().enumerate() {
        let t = i as u64 * 1_000;
        w.write_ground_truth(t, &json!({"i": i})).unwrap();
        w.write_image(t, &DynamicImage::ImageRgb8(f.clone()))
            .unwrap();
    }
    w.finish().unwrap();
    (path, frames)
}

/// For each chunk of an intact file: (end offset, image frames in it), via the mcap crate's
/// record parser on the intact bytes.
fn chunk_frames(bytes: &[u8]) -> Vec<(usize, usize)> {
    let summary = mcap::Summary::read(bytes).unwrap().unwrap();
    let image_channel = summary
        .channels
        .values()
        .find(|c| c.topic == IMAGE_TOPIC)
        .unwrap()
        .id;
    let mut out = Vec::new();
    let mut pos = 8;
    while pos + 9 <= bytes.len() {
        let op = bytes[pos];
        let len = u64::from_le_bytes(bytes[pos + 1..pos + 9].try_into().unwrap()) as usize;
        let body = &bytes[pos + 9..pos + 9 + len];
        pos += 9 + len;
        if op == mcap::records::op::CHUNK {
            let (header, data) = match mcap::parse_record(op, body).unwrap() {
                mcap::records::Record::Chunk { header, data } => (header, data),
                _ => unreachable!(),
            };
            let n = mcap::read::ChunkReader::new(header, &data)
                .unwrap()
                .filter(|r| matches!(r, Ok(mcap::records::Record::Message { header, .. }) if header.channel_id == image_channel))
                .count();
            out.push((pos, n));
        }
        if op == mcap::records::op::DATA_END {
            break;
        }
    }
    out
}

#[test]
fn truncation_at_every_record_boundary_is_a_typed_error_and_salvage_is_exact() {
    for compression in [Compression::Zstd, Compression::None] {
        let dir = TempDir::new("truncate");
        let (path, frames) = small_file(&dir, compression);
        let bytes = std::fs::read(&path).unwrap();
        let chunks = chunk_frames(&bytes);
        assert!(chunks.len() >= 4, "want several chunks, got {chunks:?}");
        let ends = record_ends(&bytes);
        assert_eq!(ends.last().unwrap().0 + 8, bytes.len());
        let cut_path = dir.join("cut.mcap");
        // Every record boundary, the start, and a byte into every record.
        let mut cuts: Vec<usize> = vec![0, 4];
        for &(end, _) in &ends {
            cuts.push(end);
            cuts.push(end + 5);
        }
        cuts.push(bytes.len() - 3);
        let mut salvaged_counts = std::collections::BTreeSet::new();
        for cut in cuts.into_iter().filter(|&c| c < bytes.len()) {
            std::fs::write(&cut_path, &bytes[..cut]).unwrap();
            match DemoReader::open(&cut_path) {
                Ok(_) => panic!("truncated at {cut} of {} opened", bytes.len()),
                Err(e) => {
                    assert!(
                        matches!(e, Error::Truncated { .. } | Error::Corrupt { .. }),
                        "cut {cut}: {e:?}"
                    );
                    assert!(e.to_string().contains("cut.mcap"), "{e}");
                }
            }
            // Salvage: exactly the frames of the chunks that end before the cut.
            let expected: usize = chunks
                .iter()
                .filter(|(end, _)| *end <= cut)
                .map(|(_, n)| n)
                .sum();
            match DemoReader::open_with(&cut_path, ReadOptions { salvage: true }) {
                Ok(r) => {
                    assert!(r.damage().is_some(), "cut {cut}");
                    let got = match r.frames(None) {
                        Ok(f) => collect(f),
                        Err(Error::NoImageTopic { .. }) => Vec::new(),
                        Err(e) => panic!("cut {cut}: {e}"),
                    };
                    assert_eq!(got.len(), expected, "cut {cut}");
                    salvaged_counts.insert(got.len());
                    for (g, f) in got.iter().zip(&frames) {
                        assert_eq!(g.image.as_rgb8().unwrap(), f);
                    }
                }
                // Too little left to be an MCAP file at all.
                Err(e) => {
                    assert!(cut <= 8, "cut {cut}: {e}");
                    assert!(e.is_damage(), "{e:?}");
                }
            }
        }
        // Every prefix length from no frame to all frames was salvaged at some cut.
        assert_eq!(
            salvaged_counts.into_iter().collect::<Vec<_>>(),
            (0..=frames.len()).collect::<Vec<_>>()
        );
    }
}

#[test]
fn bad_crc_is_reported_and_salvage_stops_before_it() {
    let dir = TempDir::new("crc");
    let (path, frames) = small_file(&dir, Compression::None);
    let mut bytes = std::fs::read(&path).unwrap();
    let chunks = chunk_frames(&bytes);
    // Flip a pixel byte near the end of the third chunk (uncompressed, so only the CRC notices).
    let (end, _) = chunks[2];
    bytes[end - 10] ^= 0x55;
    let bad = dir.join("bad.mcap");
    std::fs::write(&bad, &bytes).unwrap();
    let err = DemoReader::open(&bad).unwrap_err();
    assert!(
        matches!(
            err,
            Error::BadCrc {
                section: "chunk",
                ..
            }
        ),
        "{err:?}"
    );
    assert!(err.to_string().contains("bad.mcap"));
    let r = DemoReader::open_with(&bad, ReadOptions { salvage: true }).unwrap();
    let got = collect(r.frames(None).unwrap());
    let expected: usize = chunks[..2].iter().map(|(_, n)| n).sum();
    assert_eq!(got.len(), expected);
    for (g, f) in got.iter().zip(&frames) {
        assert_eq!(g.image.as_rgb8().unwrap(), f);
    }
    // Ground truth is cut at the same place.
    assert!(r.ground_truth().len() <= expected + 1);
}

#[test]
fn folder_video_in_natural_order() {
    let dir = TempDir::new("folder");
    let frames: Vec<RgbImage> = (0..11).map(|i| rgb_frame(i, 6, 4)).collect();
    for (i, f) in frames.iter().enumerate() {
        f.save(dir.join(&format!("frame{i}.png"))).unwrap();
    }
    std::fs::write(dir.join("notes.txt"), "not a frame").unwrap();
    CameraCalibration::pinhole("folder_cam", 6, 4, 5.0)
        .write(dir.join("camera_info.yaml"))
        .unwrap();
    let v = Video::open(
        &dir.0,
        &VideoOptions {
            fps: 10.0,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(v.len(), 11);
    assert_eq!(v.topic(), FOLDER_TOPIC);
    assert_eq!(v.calibration().unwrap().camera_name, "folder_cam");
    let got = collect(v.frames().unwrap());
    for (i, g) in got.iter().enumerate() {
        assert_eq!(g.time_nanos, i as u64 * 100_000_000);
        assert_eq!(g.image.as_rgb8().unwrap(), &frames[i]);
    }
    let insp = Inspection::of(&dir.0, None, false).unwrap();
    let j = serde_json::to_value(&insp).unwrap();
    assert_eq!(j["image"]["frames"], 11);
    assert_eq!(j["image"]["width"], 6);
    assert_eq!(j["metadata"], json!({}));
    assert!(
        Video::open(
            &dir.0,
            &VideoOptions {
                topic: Some("/x".into()),
                ..Default::default()
            }
        )
        .is_err()
    );
    let empty = TempDir::new("empty");
    assert!(matches!(
        Video::open(&empty.0, &VideoOptions::default()),
        Err(Error::EmptyFolder { .. })
    ));
}

#[test]
fn inspection_json_has_the_documented_shape() {
    let dir = TempDir::new("inspect");
    let (path, _) = small_file(&dir, Compression::Zstd);
    let insp = Inspection::of(&path, None, false).unwrap();
    let j = serde_json::to_value(&insp).unwrap();
    assert_eq!(
        j["image"],
        json!({"topic": IMAGE_TOPIC, "width": 20, "height": 20, "encoding": "rgb8", "frames": 5})
    );
    assert_eq!(j["metadata"], json!({"task": "screwing"}));
    let topics = j["topics"].as_array().unwrap();
    let names: Vec<&str> = topics.iter().map(|t| t["name"].as_str().unwrap()).collect();
    assert_eq!(names, vec![METADATA_TOPIC, GROUND_TRUTH_TOPIC, IMAGE_TOPIC]);
    assert_eq!(
        topics[2],
        json!({"name": IMAGE_TOPIC, "schema": "sensor_msgs/msg/Image", "encoding": "cdr", "count": 5})
    );
    assert!(j.get("damage").is_none());
    let human = insp.human(&path);
    assert!(human.contains("5 frames of 20x20 rgb8"), "{human}");
    assert!(matches!(
        Inspection::of(&path, Some(CAMERA_INFO_TOPIC), false),
        Err(Error::MissingTopic { .. })
    ));
}

#[test]
fn camera_info_yaml_file_round_trip() {
    let dir = TempDir::new("yaml");
    let path = dir.join("cam.yaml");
    let mut c = CameraCalibration::pinhole("head_camera", 640, 480, 615.25);
    c.distortion_coefficients = vec![0.1, -0.25, 0.001, -0.002, 0.03];
    c.write(&path).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.starts_with("image_width: 640\nimage_height: 480\ncamera_name: head_camera\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [615.25, 0.0, 320.0,"), "{text}");
    assert_eq!(CameraCalibration::read(&path).unwrap(), c);
    let err = CameraCalibration::read(dir.join("missing.yaml")).unwrap_err();
    assert!(matches!(err, Error::Io { .. }));
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// The CDR decoders never panic on arbitrary bytes.
    #[test]
    fn cdr_decoders_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..200)) {
        let _ = Image::decode(&bytes);
        let _ = msgs::CompressedImage::decode(&bytes);
        let _ = CameraInfo::decode(&bytes);
        let mut with_header = vec![0, 1, 0, 0];
        with_header.extend(&bytes);
        let _ = Image::decode(&with_header);
        let _ = CameraInfo::decode(&with_header);
    }

    /// Corrupting bytes of a small file gives a result or a typed error, never a panic or hang,
    /// in strict and salvage mode alike.
    #[test]
    fn corrupted_files_never_panic(seed in any::<u64>(), flips in 1usize..6) {
        let dir = TempDir::new("fuzz");
        let (path, _) = small_file(&dir, Compression::None);
        let mut bytes = std::fs::read(&path).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        for _ in 0..flips {
            let i = rng.random_range(0..bytes.len());
            bytes[i] = rng.random();
        }
        std::fs::write(&path, &bytes).unwrap();
        for salvage in [false, true] {
            if let Ok(r) = DemoReader::open_with(&path, ReadOptions { salvage })
                && let Ok(frames) = r.frames(None)
            {
                // Every byte is CRC-protected, so whatever opens (the whole file, or in
                // salvage mode the prefix before the damage) decodes without error.
                let decoded: Vec<_> = frames.collect();
                prop_assert!(decoded.len() <= 5);
                prop_assert!(decoded.iter().all(Result::is_ok), "{decoded:?}");
                if !salvage {
                    prop_assert_eq!(decoded.len(), 5);
                }
            }
        }
    }
}

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures/dataset")
        .join(name)
}

/// The small demo set of `fixtures/dataset/demo_small.mcap`, written deterministically.
fn write_golden(path: &Path) {
    let mut w = DemoWriter::create(path, WriterOptions::default()).unwrap();
    w.write_metadata(&json!({
        "task": "sorting", "object": "block-A", "video_kind": "human",
        "seed": 7, "generator_version": "geotask-dataset golden"
    }))
    .unwrap();
    let calib = CameraCalibration::pinhole("golden_cam", 32, 24, 30.0);
    w.write_camera_info(0, &calib.to_camera_info(Header::default()))
        .unwrap();
    for i in 0..3u64 {
        let t = i * 33_333_333;
        w.write_image(t, &DynamicImage::ImageRgb8(rgb_frame(i, 32, 24)))
            .unwrap();
        w.write_ground_truth(t, &json!({"frame": i, "target_px": [16.0, 12.0]}))
            .unwrap();
    }
    w.finish().unwrap();
}

/// Same input, same bytes: the writer output is compared with the committed golden file.
/// Regenerate (after a deliberate format change or a zstd upgrade) with
/// `GEOTASK_REGENERATE_GOLDEN=1 cargo test -p geotask-dataset --test dataset golden`.
#[test]
fn golden_file_is_reproduced_byte_for_byte() {
    let dir = TempDir::new("golden");
    let path = dir.join("golden.mcap");
    write_golden(&path);
    let bytes = std::fs::read(&path).unwrap();
    let golden = fixture("demo_small.mcap");
    if std::env::var_os("GEOTASK_REGENERATE_GOLDEN").is_some() {
        std::fs::write(&golden, &bytes).unwrap();
    }
    let expected = std::fs::read(&golden).unwrap();
    assert!(
        bytes == expected,
        "writer output differs from {}",
        golden.display()
    );
    let r = DemoReader::open(&golden).unwrap();
    assert_eq!(r.camera_info().unwrap().k[0], 30.0);
    let frames = collect(r.frames(None).unwrap());
    assert_eq!(frames.len(), 3);
    assert_eq!(frames[2].image.as_rgb8().unwrap(), &rgb_frame(2, 32, 24));
}

#[test]
fn ros_camera_calibration_sample_reads() {
    let c = CameraCalibration::read(fixture("camera_info_ros.yaml")).unwrap();
    assert_eq!((c.image_width, c.image_height), (640, 480));
    assert_eq!(c.camera_name, "narrow_stereo");
    assert_eq!(c.projection_matrix[2], 317.72434);
    let info = c.to_camera_info(Header::default());
    assert_eq!(CameraInfo::decode(&info.encode().unwrap()).unwrap(), info);
}

/// Regression (found by the fuzz target): an uncompressed chunk whose inner record overruns
/// the chunk made the `mcap` crate panic; it is a typed error.
#[test]
fn chunk_record_overrun_is_a_typed_error() {
    let dir = TempDir::new("overrun");
    let path = dir.join("overrun.mcap");
    let bytes = include_bytes!("../fuzz/seeds/regression-chunk-overrun.mcap");
    std::fs::write(&path, bytes).unwrap();
    for salvage in [false, true] {
        match DemoReader::open_with(&path, ReadOptions { salvage }) {
            Ok(r) => assert!(r.damage().is_some()),
            Err(e) => assert!(e.is_damage(), "{e:?}"),
        }
    }
}
