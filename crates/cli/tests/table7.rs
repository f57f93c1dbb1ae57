//! `table7` (the Table 7.4 analogue): the table's structure on one hammer with one trial of
//! the fast rows, its resume (a second run reads every trial back), and two shards merged
//! giving the one run's cells.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::path::Path;
use std::process::Command;

fn table7(out: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "--json",
        "table7",
        "--rows",
        "oracle,replay",
        "--objects",
        "A",
        "--trials",
        "1",
        "--demos",
        "1",
        "--demo-frames",
        "90",
        "--threads",
        "1",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    Command::new(env!("CARGO_BIN_EXE_geotask"))
        .args(&args)
        .output()
        .unwrap()
}

fn json(out: &std::process::Output) -> serde_json::Value {
    assert!(out.status.success(), "{out:?}");
    serde_json::from_slice(&out.stdout).unwrap()
}

/// The cells without what differs between two folders or a first and a resumed run.
fn cells(doc: &serde_json::Value, dir: &Path) -> Vec<serde_json::Value> {
    let text = doc["cells"]
        .to_string()
        .replace(dir.to_str().unwrap(), "DIR");
    let mut cells: Vec<serde_json::Value> = serde_json::from_str(&text).unwrap();
    for c in &mut cells {
        c.as_object_mut().unwrap().remove("reused_trials");
    }
    cells
}

#[test]
fn table7_tabulates_resumes_and_merges_its_shards() {
    let tmp = tempfile::tempdir().unwrap();
    let (one, shared) = (tmp.path().join("one"), tmp.path().join("shared"));
    let first = json(&table7(&one, &[]));
    assert_eq!(first["columns"], serde_json::json!(["skill", "A"]));
    let got = first["cells"].as_array().unwrap();
    assert_eq!(got.len(), 4, "two rows x two columns");
    for c in got {
        assert_eq!(c["status"], "measured", "{c}");
        assert_eq!(c["trials"], 1, "{c}");
        assert_eq!(c["speed_violations"], 0, "{c}");
        assert_eq!(c["limit_violations"], 0, "{c}");
    }
    // The thesis's figure beside each baseline cell; none for the reference.
    assert_eq!(got[2]["row"], "replay");
    assert_eq!(got[2]["thesis"], "10%");
    assert!(got[0]["thesis"].is_null());
    assert!(got[2]["demo"].as_str().unwrap().ends_with(".mcap"));
    // The skill column of a row that trains nothing is object 1's trials, run once.
    assert_eq!(first["reused_trials"], 2);
    assert_eq!(got[0]["success_rate"], got[1]["success_rate"]);
    let md = std::fs::read_to_string(one.join("table7.md")).unwrap();
    assert!(md.contains("| replay |") && md.contains("[10%]"), "{md}");
    assert!(one.join("table7.json").exists());
    // Resumed: every trial read back, the same cells.
    let again = json(&table7(&one, &[]));
    assert_eq!(again["reused_trials"], 4);
    assert_eq!(cells(&again, &one), cells(&first, &one));

    // Before any shard ran, the merge names a missing cell and makes nothing.
    let early = table7(&shared, &["--no-skill", "--merge"]);
    assert!(!early.status.success());
    assert!(String::from_utf8_lossy(&early.stderr).contains("oracle"));
    assert!(!shared.join("demos").exists());
    for shard in ["0/2", "1/2"] {
        let doc = json(&table7(&shared, &["--no-skill", "--shard", shard]));
        assert_eq!(doc["cells"].as_array().unwrap().len(), 1);
        assert!(
            !shared.join("table7.json").exists(),
            "a shard writes no table"
        );
    }
    let merged = json(&table7(&shared, &["--no-skill", "--merge"]));
    assert_eq!(merged["reused_trials"], 2);
    let whole = cells(&first, &one);
    assert_eq!(
        cells(&merged, &shared),
        vec![whole[1].clone(), whole[3].clone()]
    );
}
