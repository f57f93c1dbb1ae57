//! Fuzz target: a trained run of one of the three kinds `RunDir` loads — a graph task
//! function (the fixture run: `run.json`, the model's `config.json`, `model.bpk`), a Chapter 3
//! pixel run (`run.json`, `pixel.json`, `pixel.bpk`) and a behaviour-cloning run (`run.json`,
//! `bc.json`, `bc.bpk`) — whose files are valid but one: the first byte picks the kind and the
//! file, the rest is that file's content. The pixel and bc files are written once by the
//! library itself (a freshly initialised network with the default settings). The run is
//! loaded as the closed loop, `eval` and `servo` load it (config, then the network). Nothing
//! may panic, hang or abort.
#![no_main]

use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU64, Ordering};

use geotask_taskfn::bc::{BC_MODEL_FILE, BC_WEIGHTS_FILE, BcModelFile, save_bc_model};
use geotask_taskfn::pixel::{PIXEL_CONFIG_FILE, PIXEL_WEIGHTS_FILE, save_pixel_model};
use geotask_taskfn::{BcModel, DeviceChoice, PixelModel};
use geotask_trainers::bc::BcRunConfig;
use geotask_trainers::pixel::PixelRunConfig;
use geotask_trainers::run::RunDir;
use libfuzzer_sys::fuzz_target;

const RUN: &[u8] = include_bytes!("../../../system/fixtures/runs/insertion-pp-deep/run.json");
const CONFIG: &[u8] = include_bytes!("../../../system/fixtures/runs/insertion-pp-deep/config.json");
const WEIGHTS: &[u8] = include_bytes!("../../../system/fixtures/runs/insertion-pp-deep/model.bpk");

static N: AtomicU64 = AtomicU64::new(0);

/// One run kind's three files, as (name, bytes).
type Files = Vec<(&'static str, Vec<u8>)>;

fn read(dir: &Path, names: [&'static str; 3]) -> Files {
    names
        .iter()
        .map(|&n| (n, std::fs::read(dir.join(n)).expect("template file")))
        .collect()
}

/// The valid files of the three kinds; the pixel and bc ones written by the library.
fn templates() -> &'static [Files; 3] {
    static T: OnceLock<[Files; 3]> = OnceLock::new();
    T.get_or_init(|| {
        let base =
            std::env::temp_dir().join(format!("geotask-fuzz-run-tmpl-{}", std::process::id()));
        let device = DeviceChoice::Flex.device();
        let pixel_dir = base.join("pixel");
        let pixel = PixelRunConfig::default();
        std::fs::create_dir_all(&pixel_dir).expect("pixel dir");
        RunDir::new(&pixel_dir)
            .save_pixel_config(&pixel)
            .expect("pixel run.json");
        save_pixel_model(
            &pixel.model,
            &PixelModel::new(&pixel.model, &device),
            &pixel_dir,
        )
        .expect("pixel model");
        let bc_dir = base.join("bc");
        let bc = BcRunConfig::default();
        std::fs::create_dir_all(&bc_dir).expect("bc dir");
        RunDir::new(&bc_dir)
            .save_bc_config(&bc)
            .expect("bc run.json");
        let file = BcModelFile {
            config: bc.model.clone(),
            mean: vec![0.0; bc.model.outputs],
            scale: vec![1.0; bc.model.outputs],
        };
        save_bc_model(&file, &BcModel::new(&bc.model, &device), &bc_dir).expect("bc model");
        let t = [
            vec![
                ("run.json", RUN.to_vec()),
                ("config.json", CONFIG.to_vec()),
                ("model.bpk", WEIGHTS.to_vec()),
            ],
            read(
                &pixel_dir,
                ["run.json", PIXEL_CONFIG_FILE, PIXEL_WEIGHTS_FILE],
            ),
            read(&bc_dir, ["run.json", BC_MODEL_FILE, BC_WEIGHTS_FILE]),
        ];
        let _ = std::fs::remove_dir_all(&base);
        // GEOTASK_FUZZ_WRITE_SEEDS=DIR: write one seed per kind and file (the selector byte,
        // then the valid content) for the corpus (docs/LEARNING.md, "Fuzzing").
        if let Ok(out) = std::env::var("GEOTASK_FUZZ_WRITE_SEEDS") {
            let out = PathBuf::from(out);
            let _ = std::fs::create_dir_all(&out);
            for (kind, files) in t.iter().enumerate() {
                for (k, (name, bytes)) in files.iter().enumerate() {
                    let mut seed = vec![u8::try_from(3 * kind + k).unwrap_or(0)];
                    seed.extend_from_slice(bytes);
                    let _ = std::fs::write(out.join(format!("kind{kind}-{name}")), seed);
                }
            }
        }
        t
    })
}

fn scratch() -> PathBuf {
    std::env::temp_dir().join(format!(
        "geotask-fuzz-run-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed) % 4
    ))
}

fuzz_target!(|data: &[u8]| {
    let Some((&which, content)) = data.split_first() else {
        return;
    };
    let (kind, fuzzed) = (usize::from(which) / 3 % 3, usize::from(which) % 3);
    let dir = scratch();
    let _ = std::fs::create_dir_all(&dir);
    for (k, (name, bytes)) in templates()[kind].iter().enumerate() {
        let bytes = if k == fuzzed { content } else { &bytes[..] };
        let _ = std::fs::write(dir.join(name), bytes);
    }
    let run = RunDir::new(&dir);
    // GEOTASK_FUZZ_DEBUG=1 prints what each load gave (to check the seeds load whole).
    let debug = std::env::var_os("GEOTASK_FUZZ_DEBUG").is_some();
    let (config_ok, network_ok) = match kind {
        0 => (
            run.load_config().map(|_| ()).map_err(|e| e.to_string()),
            run.load_function(DeviceChoice::Ndarray)
                .map(|_| ())
                .map_err(|e| e.to_string()),
        ),
        1 => (
            run.load_pixel_config()
                .map(|_| ())
                .map_err(|e| e.to_string()),
            run.load_pixel_function()
                .map(|_| ())
                .map_err(|e| e.to_string()),
        ),
        _ => (
            run.load_bc_config().map(|_| ()).map_err(|e| e.to_string()),
            run.load_bc_regressor(DeviceChoice::Flex)
                .map(|_| ())
                .map_err(|e| e.to_string()),
        ),
    };
    if debug {
        eprintln!("kind {kind} file {fuzzed}: config {config_ok:?}, network {network_ok:?}");
    }
    let _ = std::fs::remove_dir_all(&dir);
});
