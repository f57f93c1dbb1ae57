//! Golden files: a small rendered hammering still (96x72, object A, seed 7, clutter 1, sensor
//! noise on, the tool half-way along a human path) and its ground truth must be reproduced
//! exactly (pixel for pixel, and the truth JSON text byte for byte). Any deliberate change of
//! the renderer, textures, scene or paths changes them; regenerate with
//! `GEOTASK_REGENERATE_GOLDEN=1 cargo test -p geotask-sim --test golden` and review the new
//! PNG before committing it. (Float results are those of x86-64 Linux, as in CI.)
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::path::{Path, PathBuf};

use geotask_sim::camera::Intrinsics;
use geotask_sim::task::TaskName;
use geotask_sim::video::still;
use geotask_sim::world::WorldConfig;

fn golden(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/golden")
        .join(name)
}

#[test]
fn hammering_still_matches_the_golden_frame_and_truth() {
    let mut cfg = WorldConfig::new(TaskName::Hammering);
    cfg.intrinsics = Intrinsics::new(96, 72, 78.75, 78.75, 47.5, 35.5).unwrap();
    cfg.seed = 7;
    let (frame, truth) = still(cfg, 0.5).unwrap();
    let image = frame.to_image();
    let json = serde_json::to_string_pretty(&truth).unwrap() + "\n";
    let (png_path, json_path) = (
        golden("hammering-A-96x72.png"),
        golden("hammering-A-96x72.json"),
    );
    if std::env::var_os("GEOTASK_REGENERATE_GOLDEN").is_some() {
        std::fs::create_dir_all(golden("")).unwrap();
        image.save(&png_path).unwrap();
        std::fs::write(&json_path, &json).unwrap();
    }
    let expected = image::open(&png_path)
        .unwrap_or_else(|e| panic!("{}: {e}", png_path.display()))
        .to_rgb8();
    assert_eq!(expected.dimensions(), image.dimensions());
    let differing = expected
        .pixels()
        .zip(image.pixels())
        .filter(|(a, b)| a != b)
        .count();
    assert_eq!(
        differing,
        0,
        "{differing} pixels differ from {}",
        png_path.display()
    );
    let expected_json = std::fs::read_to_string(&json_path).unwrap();
    assert!(
        json == expected_json,
        "ground truth differs from {}",
        json_path.display()
    );
    // The golden frame is a real scene, not a blank: it has contrast and visible parts.
    let luma: Vec<u8> = (0..72)
        .flat_map(|y| (0..96).map(move |x| (x, y)))
        .map(|(x, y)| frame.luma(x, y))
        .collect();
    let (lo, hi) = (luma.iter().min().unwrap(), luma.iter().max().unwrap());
    assert!(hi - lo > 100, "luma range {lo}..{hi}");
    assert!(truth.points.iter().any(|p| p.visible));
}
