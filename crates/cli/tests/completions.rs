//! The installed program's shell completions and man pages come from its command tree.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::process::Command;

fn geotask(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_geotask"))
        .args(args)
        .output()
        .expect("the geotask binary runs")
}

#[test]
fn every_shell_completes_every_subcommand() {
    for shell in ["bash", "zsh", "fish", "elvish", "powershell"] {
        let out = geotask(&["completions", shell]);
        assert!(
            out.status.success(),
            "{shell}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let script = String::from_utf8(out.stdout).expect("UTF-8 script");
        for sub in ["servo", "teach", "train", "eval", "man"] {
            assert!(script.contains(sub), "{shell} completion lacks {sub}");
        }
    }
    let out = geotask(&["--json", "completions", "bash"]);
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON document");
    assert_eq!(doc["program"], "geotask");
    assert!(
        doc["script"]
            .as_str()
            .is_some_and(|s| s.contains("complete -F"))
    );
}

#[test]
fn man_pages_one_per_subcommand_never_overwritten_unasked() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out_dir = dir.path().join("man1");
    let out = out_dir.to_str().expect("UTF-8 path");
    let first = geotask(&["--json", "man", "--out", out]);
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    let doc: serde_json::Value = serde_json::from_slice(&first.stdout).expect("JSON");
    let pages = doc["pages"].as_array().expect("pages");
    assert!(pages.len() > 10, "one page per subcommand: {pages:?}");
    let servo = std::fs::read_to_string(out_dir.join("geotask-servo.1")).expect("servo page");
    assert!(
        servo.starts_with(".ie") || servo.contains(".TH geotask-servo"),
        "roff page"
    );
    assert!(servo.contains("rerank"), "the page lists servo's options");
    let again = geotask(&["man", "--out", out]);
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("--force"));
    assert!(geotask(&["man", "--out", out, "--force"]).status.success());
}
