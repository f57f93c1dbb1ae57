//! Golden test: ORB keypoints and descriptors and LSD segments of a seeded synthetic image
//! must not change unnoticed. Regenerate `fixtures/features/golden.json` with
//! `GEOTASK_UPDATE_GOLDEN=1 cargo test -p geotask-features --test golden` after an
//! intended change (and say why in the commit).
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use geotask_features::{LineDetector, LsdParams, Orb, OrbParams, synthetic};
use std::path::PathBuf;

/// FNV-1a over bytes: a stable fingerprint of every bit of the output.
fn fnv(bytes: impl IntoIterator<Item = u8>) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

fn summary() -> serde_json::Value {
    let img = synthetic::texture(320, 240, 7);
    let (kps, descs) = Orb::new(OrbParams::default())
        .unwrap()
        .detect_and_describe(&img)
        .unwrap();
    let segs = LineDetector::new(LsdParams::default())
        .unwrap()
        .detect(&img)
        .unwrap();
    let kp_bytes = kps.iter().flat_map(|k| {
        [k.x, k.y, (k.angle_rad * 1e3).round(), k.octave as f32]
            .into_iter()
            .flat_map(f32::to_le_bytes)
    });
    let seg_bytes = segs.iter().flat_map(|s| {
        [s.x0, s.y0, s.x1, s.y1]
            .into_iter()
            .flat_map(|v| ((v * 100.0).round() as i32).to_le_bytes())
    });
    serde_json::json!({
        "keypoints": kps.len(),
        "keypoint_hash": format!("{:016x}", fnv(kp_bytes)),
        "descriptor_hash": format!("{:016x}", fnv(descs.iter().flat_map(|d| d.0))),
        "first_descriptor": descs.first().map(|d| d.to_hex()),
        "segments": segs.len(),
        "segment_hash": format!("{:016x}", fnv(seg_bytes)),
    })
}

#[test]
fn orb_and_lsd_match_the_golden_file() {
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/features/golden.json");
    let got = summary();
    if std::env::var_os("GEOTASK_UPDATE_GOLDEN").is_some() {
        std::fs::write(&path, serde_json::to_string_pretty(&got).unwrap() + "\n").unwrap();
        return;
    }
    let text = std::fs::read_to_string(&path)
        .expect("fixtures/features/golden.json missing: run with GEOTASK_UPDATE_GOLDEN=1");
    let want: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(
        got, want,
        "ORB/LSD output changed; if intended, regenerate (see file header)"
    );
}
