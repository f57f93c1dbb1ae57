//! `cargo xtask convert`: an MCAP demo set becomes a rosbag2 `.db3` bag that `inspect` reads
//! with the same image topic and metadata; an existing bag is replaced only with `--force`.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::process::Command;

fn xtask(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_geotask"))
        .args(args)
        .output()
        .unwrap()
}

fn json(out: &std::process::Output) -> serde_json::Value {
    assert!(out.status.success(), "{out:?}");
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn convert_writes_a_bag_that_inspects_like_the_mcap() {
    let dir = tempfile::tempdir().unwrap();
    let videos = dir.path().join("videos");
    let made = xtask(&[
        "gen",
        "--task",
        "sorting",
        "--frames",
        "3",
        "--out",
        videos.to_str().unwrap(),
    ]);
    assert!(made.status.success(), "{made:?}");
    let mcap = std::fs::read_dir(&videos)
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    let bag = dir.path().join("bag");
    let (mcap_s, bag_s) = (mcap.to_str().unwrap(), bag.to_str().unwrap());
    let summary = json(&xtask(&[
        "convert", "--in", mcap_s, "--out", bag_s, "--json",
    ]));
    assert_eq!(summary["messages"], 8, "{summary}");
    assert!(bag.join("metadata.yaml").is_file());
    assert!(bag.join("bag_0.db3").is_file());
    let a = json(&xtask(&["inspect", mcap_s, "--json"]));
    let b = json(&xtask(&["inspect", bag_s, "--json"]));
    assert_eq!(a["image"], b["image"]);
    assert_eq!(a["metadata"], b["metadata"]);
    // Never over an existing bag without --force.
    let again = xtask(&["convert", "--in", mcap_s, "--out", bag_s]);
    assert!(!again.status.success());
    let err = String::from_utf8_lossy(&again.stderr);
    assert!(err.contains(bag_s) && err.contains("--force"), "{err}");
    json(&xtask(&[
        "convert", "--in", mcap_s, "--out", bag_s, "--force", "--json",
    ]));
}
