//! `table6` (Tables 6.2-6.5): the tables' structure on hammers A and D with tiny videos and
//! one epoch (every table, every column, the thesis's figure beside each cell of the
//! thesis), the Fig. 6.6 analogue, its plan of trainings, its resume (a second run
//! reads every cell back and gives the same tables), and the same cells on two workers.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::path::Path;
use std::process::Command;

fn table6(out: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "--json",
        "table6",
        "--rows",
        "pp",
        "--objects",
        "A,D",
        "--demos",
        "1",
        "--demo-frames",
        "16",
        "--eval-videos",
        "2",
        "--eval-frames",
        "8",
        "--epochs",
        "1",
        "--overlay-every",
        "4",
        "--out",
        out.to_str().unwrap(),
    ];
    if !extra.contains(&"--threads") {
        args.extend(["--threads", "1"]);
    }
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

/// The cells without what differs between a first and a resumed run.
fn cells(doc: &serde_json::Value) -> Vec<serde_json::Value> {
    let mut cells: Vec<serde_json::Value> = doc["cells"].as_array().unwrap().clone();
    for c in &mut cells {
        c.as_object_mut().unwrap().remove("reused");
    }
    cells
}

#[test]
fn table6_tabulates_every_table_draws_fig66_and_resumes() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("t6");
    // The plan: the per-hammer VGS-IL runs of 6.2/6.3, the pooled VGS-IL and CoVGS-IL.
    let plan = json(&table6(&out, &["--plan"]));
    assert_eq!(plan["commands"].as_array().unwrap().len(), 4, "{plan}");
    assert!(!out.exists(), "--plan runs nothing");

    let first = json(&table6(&out, &["--fig66"]));
    let got = cells(&first);
    // 6.2 and 6.3: A and D; 6.4: A; 6.5: D; three methods each.
    assert_eq!(got.len(), (2 + 2 + 1 + 1) * 3);
    for c in &got {
        let n = c["videos"].as_array().unwrap().len();
        assert_eq!(n, 2, "{c}");
        let acc = &c["acc"];
        assert_eq!(acc["n"], 2, "{c}");
        let mean = acc["mean"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&mean), "{c}");
        // The thesis's figure beside CoVGS-IL and hand-tracking, none beside VGS-IL.
        assert_eq!(c["thesis"].is_null(), c["method"] == "vgs-il", "{c}");
        // Learned cells draw their first video's overlays.
        if c["method"] != "hand-tracking" {
            let dir = c["overlay"].as_str().expect("an overlay");
            assert!(std::fs::read_dir(dir).unwrap().count() >= 2, "{dir}");
        }
    }
    let d65 = got.iter().find(|c| c["id"] == "6.5-pp-D-covgs-il").unwrap();
    assert_eq!(d65["thesis"]["acc"], 91.1);
    let md = std::fs::read_to_string(out.join("table6.md")).unwrap();
    for table in ["6.2", "6.3", "6.4", "6.5"] {
        assert!(md.contains(&format!("## Table {table}")), "{md}");
    }
    assert!(
        md.contains("| PP D |") && md.contains("[91.1±4.7% 0.87±0.08]"),
        "{md}"
    );
    // Fig. 6.6: both selectors, four hammers, 8 frames each (the videos' length), a PNG.
    let fig = &first["fig66"][0];
    assert_eq!(fig["learned"].as_array().unwrap().len(), 4);
    assert_eq!(fig["random"][3]["z1"].as_array().unwrap().len(), 8);
    let png = std::fs::read(fig["png"].as_str().unwrap()).unwrap();
    assert_eq!(&png[1..4], b"PNG");

    // Resumed: every cell read back, the same tables.
    let again = json(&table6(&out, &[]));
    assert_eq!(again["reused_cells"], got.len());
    assert_eq!(cells(&again), got);
    assert!(
        again["runs"]
            .as_array()
            .unwrap()
            .iter()
            .all(|r| r["reused"] == true)
    );
    // On two workers (the runs, then the cells, at once): the same cells.
    let two = tmp.path().join("t6-two");
    let par = cells(&json(&table6(&two, &["--threads", "2"])));
    let mine = |cells: &[serde_json::Value], dir: &Path| -> serde_json::Value {
        let text = serde_json::to_string(cells).unwrap();
        serde_json::from_str(&text.replace(dir.to_str().unwrap(), "DIR")).unwrap()
    };
    assert_eq!(mine(&par, &two), mine(&got, &out));
}
