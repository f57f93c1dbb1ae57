//! `reproduce` (issue 23): every table command in one run that writes the results page; two
//! shards merged give the page of one run, and a run resumed after a partial one gives it too.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::path::Path;
use std::process::Command;

/// A tiny configuration of four tables: Table 5.1 (one row, one graph, a 30-frame demo, one
/// epoch), Table 3.3 on the oracle relevance, Table 7.4's oracle on hammer A and two fault
/// cells, one trial a cell.
fn reproduce(out: &Path, extra: &[&str]) -> std::process::Output {
    let page = out.join("RESULTS.md");
    let mut args = vec![
        "--json",
        "reproduce",
        "--quick",
        "--tables",
        "51,3,7,faults",
        "--table-args",
        "51=--rows sorting --encoders orb --demo-frames 30 --eval-videos 1 --eval-frames 10 \
         --epochs 1 --max-keypoints 20 --max-segments 20",
        "--table-args",
        "3=--tables 3.3 --providers pixel-oracle --trials 1",
        "--table-args",
        "7=--rows oracle --objects A --no-skill --trials 1 --demos 1 --demo-frames 30",
        "--table-args",
        "faults=--tasks sorting --faults none,noise-1 --trials 1",
        "--out",
        out.to_str().unwrap(),
        "--page",
        page.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    Command::new(env!("CARGO_BIN_EXE_geotask"))
        .args(&args)
        .output()
        .unwrap()
}

fn ok(out: &std::process::Output) {
    assert!(out.status.success(), "{out:?}");
}

/// The page without its date and with its folder named `DIR`.
fn page(dir: &Path) -> String {
    std::fs::read_to_string(dir.join("RESULTS.md"))
        .unwrap()
        .replace(dir.to_str().unwrap(), "DIR")
        .lines()
        .filter(|l| !l.starts_with("| date |"))
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn shards_merged_and_a_resumed_run_give_the_one_run_page() {
    let tmp = tempfile::tempdir().unwrap();
    let (one, shared, resumed) = (
        tmp.path().join("one"),
        tmp.path().join("shared"),
        tmp.path().join("resumed"),
    );
    ok(&reproduce(&one, &[]));
    let whole = page(&one);
    // One section per table, each with its command and the thesis's figures beside ours.
    for needle in [
        "## Table 5.1",
        "## Tables 3.1-3.3",
        "## Table 7.4",
        "## The fault campaign",
        "Command: `geotask table51 ",
        "**This page is the quick protocol**",
        "| 3.3 | plug-in | - | 11 | pixel-oracle | ",
        "| 6/10 |",
        "| oracle | 1/1 100% [-] |",
        "| sorting | oracle | noise-1 |",
        "| sorting | orb |",
    ] {
        assert!(whole.contains(needle), "{needle:?} not in\n{whole}");
    }
    // Before any shard the merge refuses, naming the first cell without a result.
    let early = reproduce(&shared, &["--merge"]);
    assert!(!early.status.success());
    assert!(String::from_utf8_lossy(&early.stderr).contains("sorting-orb"));
    // The plan: one command per cell of every table (1 + 3 + 1 + 2).
    let plan = reproduce(&shared, &["--plan"]);
    ok(&plan);
    let plan: serde_json::Value = serde_json::from_slice(&plan.stdout).unwrap();
    let commands = plan["commands"].as_array().unwrap();
    assert_eq!(commands.len(), 7);
    assert!(commands[6].as_str().unwrap().ends_with("--shard 6/7"));
    ok(&reproduce(&shared, &["--shard", "0/2"]));
    assert!(
        !shared.join("RESULTS.md").exists(),
        "a shard writes no page"
    );
    // A partial run, then the whole command: it resumes from what the shard left.
    copy_dir(&shared, &resumed);
    ok(&reproduce(&shared, &["--shard", "1/2"]));
    ok(&reproduce(&shared, &["--merge"]));
    assert_eq!(page(&shared), whole);
    ok(&reproduce(&resumed, &[]));
    assert_eq!(page(&resumed), whole);
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let target = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &target);
        } else {
            std::fs::copy(e.path(), target).unwrap();
        }
    }
}
