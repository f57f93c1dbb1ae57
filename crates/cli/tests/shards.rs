//! Experiments across machines (issue 23): a table command's cells run as shards into one
//! folder and merged give the table of one run; `--plan` lists one command per cell; cells
//! on several worker threads give the table of one.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::path::Path;
use std::process::Command;

fn geotask(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_geotask"))
        .args(args)
        .output()
        .unwrap()
}

/// A tiny Table 5.1: one row, two columns, a 30-frame demo, one epoch.
fn table51(out: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "--json",
        "table51",
        "--rows",
        "sorting",
        "--encoders",
        "deep,orb",
        "--demo-frames",
        "30",
        "--eval-videos",
        "1",
        "--eval-frames",
        "10",
        "--epochs",
        "1",
        "--max-keypoints",
        "20",
        "--max-segments",
        "20",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    geotask(&args)
}

/// The table's rows (and its hand-tracking baseline) without what differs between two
/// folders or two runs of the clock.
fn rows(out: &std::process::Output, dir: &Path) -> serde_json::Value {
    assert!(out.status.success(), "{out:?}");
    let text = String::from_utf8(out.stdout.clone())
        .unwrap()
        .replace(dir.to_str().unwrap(), "DIR");
    let mut table: serde_json::Value = serde_json::from_str(&text).unwrap();
    let rows = table["rows"].as_array_mut().unwrap();
    for r in rows.iter_mut() {
        r.as_object_mut().unwrap().remove("train_secs");
    }
    serde_json::json!([table["rows"].take(), table["hand_tracking"].take()])
}

#[test]
fn two_table51_shards_merged_give_the_one_run_table() {
    let tmp = tempfile::tempdir().unwrap();
    let (one, shared) = (tmp.path().join("one"), tmp.path().join("shared"));
    let whole = rows(&table51(&one, &["--threads", "1"]), &one);
    // Both cells trained and evaluated at once give the same table.
    let two = tmp.path().join("two");
    assert_eq!(rows(&table51(&two, &["--threads", "2"]), &two), whole);
    // The hand-tracking baseline is in the table, for the row, on its three video sets.
    let hand = &whole[1]["sorting"];
    assert_eq!(hand["pairs"], geotask_eval::DEFAULT_PAIRS);
    for set in ["random", "human", "robot"] {
        assert_eq!(hand[set]["videos"].as_array().unwrap().len(), 1, "{set}");
    }
    // Before the shards, the merge names a cell without a run and trains nothing.
    let early = table51(&shared, &["--merge"]);
    assert!(!early.status.success());
    assert!(String::from_utf8_lossy(&early.stderr).contains("sorting-deep"));
    assert!(!shared.join("sorting-deep").exists());
    let plan = table51(&shared, &["--plan"]);
    assert!(plan.status.success(), "{plan:?}");
    let commands: serde_json::Value = serde_json::from_slice(&plan.stdout).unwrap();
    let commands = commands["commands"].as_array().unwrap();
    assert_eq!(commands.len(), 2);
    assert!(commands[1].as_str().unwrap().ends_with("--shard 1/2"));
    for shard in ["0/2", "1/2"] {
        let out = table51(&shared, &["--shard", shard]);
        assert!(out.status.success(), "{out:?}");
        let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert!(
            json.get("hand_tracking").is_none(),
            "a shard tracks nothing"
        );
        assert!(
            !shared.join("table.json").exists(),
            "a shard writes no table"
        );
    }
    let merged = rows(&table51(&shared, &["--merge"]), &shared);
    assert_eq!(merged, whole);
    assert!(shared.join("table.json").exists());
}
