//! `export` writes a run's weights and an example frame, reads every input before writing,
//! and never replaces a file unasked.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::path::Path;
use std::process::Command;

fn geotask(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_geotask"))
        .args(args)
        .output()
        .expect("the geotask binary runs")
}

fn fixture_run() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../system/fixtures/runs/insertion-pp-deep")
        .display()
        .to_string()
}

#[test]
fn exports_weights_and_an_example_and_refuses_to_overwrite() {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).display().to_string();
    let (model, example, frame) = (p("m.safetensors"), p("e.safetensors"), p("f.png"));
    let run = fixture_run();
    let missing = geotask(&[
        "export",
        "--model",
        &run,
        "--out",
        &model,
        "--frame",
        &p("none.png"),
        "--example",
        &example,
    ]);
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("none.png"));
    assert!(
        !Path::new(&model).exists(),
        "nothing written when an input is missing"
    );
    let render = geotask(&[
        "render",
        "--task",
        "insertion",
        "--seed",
        "3",
        "--out",
        &frame,
    ]);
    assert!(
        render.status.success(),
        "{}",
        String::from_utf8_lossy(&render.stderr)
    );
    let args = [
        "--json",
        "export",
        "--model",
        &run,
        "--out",
        &model,
        "--frame",
        &frame,
        "--example",
        &example,
    ];
    let out = geotask(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(doc["constraint"], "pp");
    assert!(doc["example"]["instances"].as_u64().unwrap() > 10);
    let header = std::fs::read(&model).unwrap();
    let len = u64::from_le_bytes(header[..8].try_into().unwrap()) as usize;
    let json: serde_json::Value = serde_json::from_slice(&header[8..8 + len]).unwrap();
    assert_eq!(
        json["encoder.conv1.weight"]["shape"],
        serde_json::json!([16, 1, 3, 3])
    );
    assert_eq!(json["gru.weight_ih"]["shape"], serde_json::json!([96, 32]));
    let again = geotask(&args);
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("--force"));
}
