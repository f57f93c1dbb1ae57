//! Fuzz target: arbitrary bytes as the PNG or JPEG payload of a `sensor_msgs/CompressedImage`
//! frame inside a valid MCAP bag (the first byte picks the format), read and decoded by the
//! demo reader. Nothing may panic, hang, abort or allocate without bound.
#![no_main]

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};

use geotask_dataset::msgs::{CompressedImage, Header, compressed_image_schema_text};
use geotask_dataset::{COMPRESSED_IMAGE_TOPIC, DemoReader, ReadOptions};
use libfuzzer_sys::fuzz_target;

static N: AtomicU64 = AtomicU64::new(0);

fn bag(format: &str, data: &[u8]) -> Option<Vec<u8>> {
    let msg = CompressedImage {
        header: Header::default(),
        format: format.to_owned(),
        data: data.to_vec(),
    }
    .encode()
    .ok()?;
    let mut w = mcap::Writer::new(std::io::Cursor::new(Vec::new())).ok()?;
    let schema = compressed_image_schema_text();
    let sid = w
        .add_schema("sensor_msgs/msg/CompressedImage", "ros2msg", schema.as_bytes())
        .ok()?;
    let cid = w
        .add_channel(sid, COMPRESSED_IMAGE_TOPIC, "cdr", &BTreeMap::new())
        .ok()?;
    let header = mcap::records::MessageHeader {
        channel_id: cid,
        sequence: 0,
        log_time: 0,
        publish_time: 0,
    };
    w.write_to_known_channel(&header, &msg).ok()?;
    w.finish().ok()?;
    Some(w.into_inner().into_inner())
}

fuzz_target!(|data: &[u8]| {
    let Some((&first, payload)) = data.split_first() else {
        return;
    };
    let format = match first % 3 {
        0 => "png",
        1 => "jpeg",
        _ => "rgb8; jpeg compressed bgr8",
    };
    let Some(bytes) = bag(format, payload) else {
        return;
    };
    let path = std::env::temp_dir().join(format!(
        "geotask-fuzz-img-{}-{}.mcap",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed) % 4
    ));
    if std::fs::write(&path, &bytes).is_ok() {
        if let Ok(r) = DemoReader::open_with(&path, ReadOptions { salvage: false }) {
            if let Ok(frames) = r.frames(Some(COMPRESSED_IMAGE_TOPIC)) {
                for f in frames {
                    let _ = f;
                }
            }
        }
    }
    let _ = std::fs::remove_file(&path);
});
