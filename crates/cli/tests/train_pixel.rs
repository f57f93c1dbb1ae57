//! `train --algo inmaxent-pixel` end to end on a generated video: one JSON document on
//! stdout, the run's files, the overwrite rules, `--resume`, `eval` of the pixel run, and
//! the graph trainer refusing to resume a pixel run.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::process::Command;

fn geotask(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_geotask"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn trains_resumes_and_refuses_a_pixel_run() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("demo");
    let run = dir.path().join("run");
    let (d, r) = (data.to_str().unwrap(), run.to_str().unwrap());
    let made = geotask(&[
        "gen",
        "--task",
        "stack-blocks",
        "--kind",
        "human",
        "--frames",
        "6",
        "--out",
        d,
    ]);
    assert!(made.status.success(), "{made:?}");
    let train = |extra: &[&str]| {
        let mut args = vec![
            "train",
            "--algo",
            "inmaxent-pixel",
            "--data",
            d,
            "--out",
            r,
            "--input-side",
            "16",
            "--json",
        ];
        args.extend_from_slice(extra);
        geotask(&args)
    };
    let first = train(&["--epochs", "1"]);
    assert!(first.status.success(), "{first:?}");
    let json: serde_json::Value = serde_json::from_slice(&first.stdout).unwrap();
    assert_eq!(json["algo"], "inmaxent-pixel");
    assert_eq!(json["report"]["epochs"], 1);
    assert_eq!(json["report"]["transitions"], 5);
    for f in [
        "run.json",
        "pixel.json",
        "pixel.bpk",
        "curves.csv",
        "curves.png",
        "report.json",
    ] {
        assert!(run.join(f).exists(), "{f}");
    }
    let run_json = std::fs::read_to_string(run.join("run.json")).unwrap();
    assert!(
        run_json.contains("\"algo\": \"inmaxent-pixel\""),
        "{run_json}"
    );
    // A trained run is not replaced without --resume or --force.
    let again = train(&["--epochs", "1"]);
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("--resume"));
    let resumed = train(&["--epochs", "2", "--resume"]);
    assert!(resumed.status.success(), "{resumed:?}");
    let json: serde_json::Value = serde_json::from_slice(&resumed.stdout).unwrap();
    assert_eq!(
        (
            json["report"]["epochs"].as_u64(),
            json["report"]["resumed_after"].as_u64()
        ),
        (Some(2), Some(1))
    );
    // `eval` scores a pixel run's transitions against the video's ground truth.
    let eval = geotask(&["eval", "--model", r, "--data", d, "--json"]);
    assert!(eval.status.success(), "{eval:?}");
    let json: serde_json::Value = serde_json::from_slice(&eval.stdout).unwrap();
    let video = &json["videos"][0];
    assert_eq!(video["transitions"], 5);
    let positive = video["positive_share"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&positive), "{json}");
    assert!(
        video["agreement"]
            .as_f64()
            .is_none_or(|a| (0.0..=1.0).contains(&a)),
        "{json}"
    );
    // The graph trainer refuses to continue a pixel run, naming both algorithms.
    let graph = geotask(&[
        "train",
        "--constraint",
        "pp",
        "--data",
        d,
        "--out",
        r,
        "--resume",
    ]);
    assert!(!graph.status.success());
    let err = String::from_utf8_lossy(&graph.stderr);
    assert!(
        err.contains("inmaxent-pixel") && err.contains("vgs-il"),
        "{err}"
    );
    // vgs-il still needs its constraint.
    let bare = geotask(&[
        "train",
        "--data",
        d,
        "--out",
        dir.path().join("g").to_str().unwrap(),
    ]);
    assert!(!bare.status.success());
    assert!(String::from_utf8_lossy(&bare.stderr).contains("--constraint"));
}
