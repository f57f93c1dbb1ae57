//! Same seed, same bytes (issue 22): `gen` files and `servo --json` documents of two
//! identical seeded commands are identical.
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
