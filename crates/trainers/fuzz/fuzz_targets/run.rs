//! Fuzz target: a trained run whose files are the fixture run's but one: the first byte picks
//! `run.json`, the model's `config.json` or `model.bpk`, the rest is its content. The run is
//! loaded as the closed loop and `eval` load it (config, then the task function). Nothing may
//! panic, hang or abort.
#![no_main]

use std::sync::atomic::{AtomicU64, Ordering};

use geotask_taskfn::DeviceChoice;
use geotask_trainers::run::RunDir;
use libfuzzer_sys::fuzz_target;

const RUN: &[u8] = include_bytes!("../../../system/fixtures/runs/insertion-pp-deep/run.json");
const CONFIG: &[u8] =
    include_bytes!("../../../system/fixtures/runs/insertion-pp-deep/config.json");
const WEIGHTS: &[u8] = include_bytes!("../../../system/fixtures/runs/insertion-pp-deep/model.bpk");

static N: AtomicU64 = AtomicU64::new(0);

fuzz_target!(|data: &[u8]| {
    let Some((&which, content)) = data.split_first() else {
        return;
    };
    let dir = std::env::temp_dir().join(format!(
        "geotask-fuzz-run-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed) % 4
    ));
    let _ = std::fs::create_dir_all(&dir);
    let files = [("run.json", RUN), ("config.json", CONFIG), ("model.bpk", WEIGHTS)];
    let fuzzed = usize::from(which) % files.len();
    for (k, (name, bytes)) in files.iter().enumerate() {
        let bytes = if k == fuzzed { content } else { bytes };
        let _ = std::fs::write(dir.join(name), bytes);
    }
    let run = RunDir::new(&dir);
    let _ = run.load_config();
    let _ = run.load_function(DeviceChoice::Ndarray);
    let _ = std::fs::remove_dir_all(&dir);
});
