//! The command line never replaces an existing output without being asked (issue 22):
//! `gen`, `train` and `servo` refuse, naming the file and the flag that allows it.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::path::Path;
use std::process::Command;

fn xtask(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_geotask"))
        .args(args)
        .output()
        .unwrap()
}

fn refused(out: &std::process::Output, path: &Path, flag: &str) {
    assert!(!out.status.success(), "{out:?}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(&path.display().to_string()), "{err}");
    assert!(err.contains(flag), "{err}");
}

#[test]
fn gen_refuses_an_existing_video() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let first = xtask(&["gen", "--task", "sorting", "--frames", "2", "--out", out]);
    assert!(first.status.success(), "{first:?}");
    let video = std::fs::read_dir(dir.path())
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    let bytes = std::fs::read(&video).unwrap();
    let again = xtask(&["gen", "--task", "sorting", "--frames", "3", "--out", out]);
    refused(&again, &video, "--force");
    assert_eq!(std::fs::read(&video).unwrap(), bytes);
    let forced = xtask(&[
        "gen", "--task", "sorting", "--frames", "3", "--out", out, "--force",
    ]);
    assert!(forced.status.success(), "{forced:?}");
}

#[test]
fn train_refuses_an_existing_run() {
    let dir = tempfile::tempdir().unwrap();
    let fixture =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../system/fixtures/runs/insertion-pp-deep");
    for f in ["run.json", "config.json", "model.bpk"] {
        std::fs::copy(fixture.join(f), dir.path().join(f)).unwrap();
    }
    let weights = std::fs::read(dir.path().join("model.bpk")).unwrap();
    let out = xtask(&[
        "train",
        "--constraint",
        "pp",
        "--data",
        dir.path().to_str().unwrap(),
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    refused(&out, dir.path(), "--resume");
    assert_eq!(
        std::fs::read(dir.path().join("model.bpk")).unwrap(),
        weights
    );
}

#[test]
fn servo_refuses_an_existing_log_and_plot() {
    let dir = tempfile::tempdir().unwrap();
    for (flag, name) in [("--log", "run.mcap"), ("--plot", "curves.png")] {
        let path = dir.path().join(name);
        std::fs::write(&path, b"keep").unwrap();
        let out = xtask(&[
            "servo",
            "--task",
            "sorting",
            "--trials",
            "1",
            "--max-steps",
            "2",
            flag,
            path.to_str().unwrap(),
        ]);
        refused(&out, &path, "--force");
        assert_eq!(std::fs::read(&path).unwrap(), b"keep");
    }
}

#[test]
fn render_features_and_eval_refuse_existing_pictures() {
    let dir = tempfile::tempdir().unwrap();
    let frame = dir.path().join("frame.png");
    let f = frame.to_str().unwrap();
    assert!(
        xtask(&["render", "--task", "sorting", "--out", f])
            .status
            .success()
    );
    let bytes = std::fs::read(&frame).unwrap();
    refused(
        &xtask(&["render", "--task", "hammering", "--out", f]),
        &frame,
        "--force",
    );
    assert_eq!(std::fs::read(&frame).unwrap(), bytes);
    assert!(
        xtask(&["render", "--task", "hammering", "--out", f, "--force"])
            .status
            .success()
    );
    let overlay = dir.path().join("overlay.png");
    std::fs::write(&overlay, b"keep").unwrap();
    let o = overlay.to_str().unwrap();
    refused(
        &xtask(&["features", "--image", f, "--overlay", o]),
        &overlay,
        "--force",
    );
    assert_eq!(std::fs::read(&overlay).unwrap(), b"keep");
    let used = dir.path().join("frames");
    std::fs::create_dir_all(used.join("video")).unwrap();
    let out = xtask(&[
        "eval",
        "--model",
        "none",
        "--data",
        f,
        "--overlay",
        used.to_str().unwrap(),
    ]);
    refused(&out, &used, "--force");
}

#[test]
fn a_killed_servo_run_leaves_a_log_the_salvage_reader_opens() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("run.mcap");
    let mut child = Command::new(env!("CARGO_BIN_EXE_geotask"))
        .args(["servo", "--task", "hammering", "--trials", "20", "--log"])
        .arg(&log)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let partial = || {
        std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().path())
            .find(|p| p.to_string_lossy().ends_with(".partial"))
    };
    // Killed (no destructor runs) once a few chunks are on disk.
    let start = std::time::Instant::now();
    while partial().is_none_or(|p| std::fs::metadata(p).unwrap().len() < 4 << 20) {
        assert!(start.elapsed().as_secs() < 120, "no partial log appeared");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!log.exists(), "the target appears only when complete");
    let partial = partial().unwrap();
    assert!(
        partial
            .file_name()
            .unwrap()
            .to_string_lossy()
            .starts_with(".run.mcap."),
        "{}",
        partial.display()
    );
    let out = xtask(&["--json", "inspect", partial.to_str().unwrap(), "--salvage"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let text = doc.to_string();
    assert!(text.contains("/camera/image_raw"), "{text:.400}");
}
