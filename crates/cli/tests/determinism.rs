//! Same seed, same bytes (issue 22): `gen` files, a training's run directory and `servo
//! --json` documents of two identical seeded commands are identical.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::process::Command;

fn xtask(args: &[&str]) -> std::process::Output {
    let out = Command::new(env!("CARGO_BIN_EXE_geotask"))
        .args(args)
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");
    out
}

#[test]
fn gen_writes_the_same_bytes_twice() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    for d in [&a, &b] {
        xtask(&[
            "gen",
            "--task",
            "hammering",
            "--kind",
            "robot-random",
            "--frames",
            "3",
            "--seed",
            "5",
            "--out",
            d.to_str().unwrap(),
        ]);
    }
    let files = |d: &std::path::Path| {
        let mut v: Vec<_> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        v.sort();
        v.iter()
            .map(|p| (p.file_name().unwrap().to_owned(), std::fs::read(p).unwrap()))
            .collect::<Vec<_>>()
    };
    let (fa, fb) = (files(&a), files(&b));
    assert!(!fa.is_empty());
    assert_eq!(fa, fb);
}

/// Every file below `d` (relative path, bytes), sorted.
fn tree(d: &std::path::Path) -> Vec<(std::path::PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![d.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((
                    p.strip_prefix(d).unwrap().to_path_buf(),
                    std::fs::read(&p).unwrap(),
                ));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn two_trainings_write_the_same_run_bytes() {
    // In two processes: burn's optimizer state was written in the order of a hash map
    // seeded per process, so `optim.bpk` differed (bytes and size) between two runs.
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    xtask(&[
        "gen",
        "--task",
        "insertion",
        "--kind",
        "kinesthetic",
        "--videos",
        "2",
        "--frames",
        "6",
        "--out",
        data.to_str().unwrap(),
    ]);
    let runs = [dir.path().join("a"), dir.path().join("b")];
    for r in &runs {
        xtask(&[
            "train",
            "--algo",
            "bc",
            "--data",
            data.to_str().unwrap(),
            "--epochs",
            "2",
            "--out",
            r.to_str().unwrap(),
        ]);
    }
    // The report holds the wall time; everything else must agree.
    let files = |d: &std::path::Path| {
        let mut t = tree(d);
        t.retain(|(p, _)| p != std::path::Path::new("report.json"));
        t
    };
    let (a, b) = (files(&runs[0]), files(&runs[1]));
    assert!(
        a.iter().any(|(p, _)| p.ends_with("optim.bpk")),
        "{:?}",
        a.iter().map(|f| &f.0).collect::<Vec<_>>()
    );
    assert_eq!(a.len(), b.len());
    for ((pa, ba), (pb, bb)) in a.iter().zip(&b) {
        assert_eq!(pa, pb);
        assert!(ba == bb, "{} differs", pa.display());
    }
}

#[test]
fn servo_json_is_the_same_twice() {
    let args = [
        "servo",
        "--task",
        "sorting",
        "--trials",
        "2",
        "--max-steps",
        "40",
        "--seed",
        "3",
        "--image-width",
        "160",
        "--json",
    ];
    let (a, b) = (xtask(&args), xtask(&args));
    assert!(!a.stdout.is_empty());
    assert_eq!(a.stdout, b.stdout);
}
