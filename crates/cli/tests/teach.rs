//! `teach` end to end on a tiny insertion (12-frame demo, one epoch, one trial): the demos it
//! generates take `--image-format` and `--jpeg-quality` (JPEG frames as
//! `sensor_msgs/msg/CompressedImage`, the quality in the folder's stamp), and
//! the run writes its report.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::process::Command;

#[test]
fn teach_generates_its_demos_in_the_format_asked() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("teach");
    let run = Command::new(env!("CARGO_BIN_EXE_geotask"))
        .args([
            "--json",
            "teach",
            "--task",
            "insertion",
            "--demos",
            "1",
            "--demo-frames",
            "12",
            "--epochs",
            "1",
            "--trials",
            "1",
            "--image-format",
            "jpeg",
            "--jpeg-quality",
            "95",
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(run.status.success(), "{run:?}");
    let demos = out.join("demos-1x12-seed0");
    let stamp: serde_json::Value =
        serde_json::from_slice(&std::fs::read(demos.join(".request.json")).unwrap()).unwrap();
    assert_eq!(stamp["image_format"], "jpeg");
    assert_eq!(stamp["jpeg_quality"], 95);
    let video = std::fs::read(demos.join("insertion-A-human-000.mcap")).unwrap();
    let has = |needle: &[u8]| video.windows(needle.len()).any(|w| w == needle);
    // A raw video's only image schema is `sensor_msgs/msg/Image`.
    assert!(has(b"sensor_msgs/msg/CompressedImage") && has(b"image_raw/compressed"));
    assert!(out.join("report.json").exists());
}
