//! Fuzz target: arbitrary bytes as a rosbag2 sqlite3 (`.db3`) bag, opened strictly and with
//! salvage and every frame of every image topic decoded. Nothing may panic, hang or abort.
#![no_main]

use std::sync::atomic::{AtomicU64, Ordering};

use geotask_dataset::{DemoReader, ReadOptions};
use libfuzzer_sys::fuzz_target;

static N: AtomicU64 = AtomicU64::new(0);

fuzz_target!(|data: &[u8]| {
    let path = std::env::temp_dir().join(format!(
        "geotask-fuzz-{}-{}.db3",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed) % 4
    ));
    if std::fs::write(&path, data).is_ok() {
        for salvage in [false, true] {
            if let Ok(r) = DemoReader::open_with(&path, ReadOptions { salvage }) {
                for topic in r.image_topics() {
                    if let Ok(frames) = r.frames(Some(&topic.topic)) {
                        for f in frames {
                            let _ = f;
                        }
                    }
                }
            }
        }
    }
    let _ = std::fs::remove_file(&path);
});
