//! Fuzz target: arbitrary bytes as an MCAP demo set (strict and salvage, every frame decoded),
//! as CDR messages of each type, and as camera_info YAML. Nothing may panic, hang or abort.
#![no_main]

use std::io::Write as _;
use std::sync::atomic::{AtomicU64, Ordering};

use geotask_dataset::msgs::{CameraInfo, CompressedImage, Image};
use geotask_dataset::{CameraCalibration, DemoReader, ReadOptions};
use libfuzzer_sys::fuzz_target;

static N: AtomicU64 = AtomicU64::new(0);

fuzz_target!(
    init: {
        // libfuzzer-sys aborts on every panic. The reader contains (and reports as
        // Error::Corrupt) panics raised inside the `mcap` crate; any other panic still aborts.
        let aborting_hook = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            let in_mcap = info
                .location()
                .is_some_and(|l| l.file().contains("/mcap-0.26.0/"));
            if !in_mcap {
                aborting_hook(info);
            }
        }));
    },
    |data: &[u8]| {
    let _ = Image::decode(data);
    let _ = CompressedImage::decode(data);
    let _ = CameraInfo::decode(data);
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = CameraCalibration::parse(text);
    }
    let dir = std::env::temp_dir();
    let path = dir.join(format!(
        "geotask-fuzz-{}-{}.mcap",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed) % 4
    ));
    if let Ok(mut f) = std::fs::File::create(&path) {
        if f.write_all(data).is_ok() {
            drop(f);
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
    }
    let _ = std::fs::remove_file(&path);
});
