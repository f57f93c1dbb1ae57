//! Fuzz target: arbitrary bytes as a features cache file (`trainers::cache::load_frames`).
//! Nothing may panic, hang, abort or allocate without bound.
#![no_main]

use std::sync::atomic::{AtomicU64, Ordering};

use libfuzzer_sys::fuzz_target;

static N: AtomicU64 = AtomicU64::new(0);

fuzz_target!(|data: &[u8]| {
    let path = std::env::temp_dir().join(format!(
        "geotask-fuzz-cache-{}-{}.bin",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed) % 4
    ));
    if std::fs::write(&path, data).is_ok() {
        let _ = geotask_trainers::cache::load_frames(&path);
    }
    let _ = std::fs::remove_file(&path);
});
