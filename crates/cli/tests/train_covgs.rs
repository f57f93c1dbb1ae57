//! `train --algo covgs-il` end to end on generated videos of two hammers: one JSON document
//! on stdout, the run's files (a graph run `eval` reads), and the refusals of fewer than two
//! objects, an empty object directory and bad CoVGS-IL parameters.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::process::Command;

fn geotask(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_geotask"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn trains_a_category_and_refuses_bad_ones() {
    let dir = tempfile::tempdir().unwrap();
    let path = |p: &str| dir.path().join(p).to_str().unwrap().to_owned();
    let (a, b, empty, run) = (path("a"), path("b"), path("empty"), path("run"));
    std::fs::create_dir_all(&empty).unwrap();
    for (object, out) in [("A", &a), ("B", &b)] {
        let made = geotask(&[
            "gen",
            "--task",
            "hammering",
            "--object",
            object,
            "--kind",
            "human",
            "--frames",
            "6",
            "--out",
            out,
        ]);
        assert!(made.status.success(), "{made:?}");
    }
    let train = |data: &[&str], extra: &[&str]| {
        let mut args = vec![
            "train",
            "--algo",
            "covgs-il",
            "--constraint",
            "pp",
            "--max-keypoints",
            "20",
            "--max-segments",
            "8",
            "--epochs",
            "2",
            "--out",
            &run,
            "--json",
            "--data",
        ];
        args.extend_from_slice(data);
        args.extend_from_slice(extra);
        geotask(&args)
    };
    let one = train(&[&a], &[]);
    assert!(!one.status.success());
    assert!(
        String::from_utf8_lossy(&one.stderr).contains("at least two objects"),
        "{one:?}"
    );
    let hollow = train(&[&a, &empty], &[]);
    assert!(!hollow.status.success());
    assert!(
        String::from_utf8_lossy(&hollow.stderr).contains("no demo videos"),
        "{hollow:?}"
    );
    let bad = train(&[&a, &b], &["--momentum", "1"]);
    assert!(!bad.status.success());
    assert!(
        String::from_utf8_lossy(&bad.stderr).contains("momentum"),
        "{bad:?}"
    );
    let ok = train(&[&a, &b], &["--n1", "2", "--n2", "1"]);
    assert!(ok.status.success(), "{ok:?}");
    let json: serde_json::Value = serde_json::from_slice(&ok.stdout).unwrap();
    assert_eq!(json["algo"], "covgs-il");
    assert_eq!(json["videos"], serde_json::json!([1, 1]));
    assert_eq!(json["report"]["epochs"], 2);
    assert!(json["report"]["sim_steps"].as_u64().unwrap() >= 2);
    let run_json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("run/run.json")).unwrap()).unwrap();
    assert_eq!(run_json["algo"], "covgs-il");
    assert_eq!(run_json["covgs"]["n1"], 2);
    for f in [
        "config.json",
        "model.bpk",
        "curves.csv",
        "curves.png",
        "report.json",
    ] {
        assert!(dir.path().join("run").join(f).exists(), "{f}");
    }
    // A graph run: eval reads it.
    let eval = geotask(&["eval", "--model", &run, "--data", &b, "--json"]);
    assert!(eval.status.success(), "{eval:?}");
}
