//! The reference side of `cargo xtask bench`: the scripts of `bench/reference/` (OpenCV,
//! PyTorch) run with a Python the user names, and their JSON lines read back. A Python that
//! is absent or lacks the module is not an error: the row says why its reference was skipped.

use super::table::RefTimes;
use anyhow::Context;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// A reference figure, or why there is none.
pub type Outcome<T> = Result<T, String>;

/// A Python interpreter and the module it was checked for.
#[derive(Debug, Clone)]
pub struct Python {
    /// The interpreter as the user named it.
    pub program: PathBuf,
    /// The module's version when it imports, else why not (`python3 not found`, ...).
    pub module: Outcome<String>,
}

impl Python {
    /// Checks that `program` runs and imports `module` (and `numpy` for OpenCV), keeping the
    /// module's `__version__`.
    pub fn probe(program: &Path, module: &str) -> Self {
        let code = format!("import numpy, {module}; print({module}.__version__)");
        let module_outcome = match Command::new(program)
            .args(["-c", &code])
            .stdin(Stdio::null())
            .output()
        {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                Err(format!("{} not found", program.display()))
            }
            Err(e) => Err(format!("{} does not run: {e}", program.display())),
            Ok(out) if out.status.success() => {
                Ok(String::from_utf8_lossy(&out.stdout).trim().to_owned())
            }
            Ok(out) => Err(format!(
                "{} cannot import {module} ({})",
                program.display(),
                last_line(&String::from_utf8_lossy(&out.stderr))
            )),
        };
        Self {
            program: program.to_path_buf(),
            module: module_outcome,
        }
    }

    /// Whether `module` imports too (checked only where the module above did).
    pub fn also_imports(&self, module: &str) -> Outcome<()> {
        self.module.as_ref().map_err(String::clone)?;
        let out = Command::new(&self.program)
            .args(["-c", &format!("import {module}")])
            .stdin(Stdio::null())
            .output()
            .map_err(|e| format!("{}: {e}", self.program.display()))?;
        if out.status.success() {
            Ok(())
        } else {
            Err(format!(
                "{} cannot import {module} ({})",
                self.program.display(),
                last_line(&String::from_utf8_lossy(&out.stderr))
            ))
        }
    }

    /// Runs `bench/reference/<script> args...` and returns its stdout; a failure to run is
    /// an outcome (why), not an error.
    pub fn run(&self, workspace: &Path, script: &str, args: &[String]) -> Outcome<String> {
        self.module.as_ref().map_err(String::clone)?;
        let path = workspace.join("bench").join("reference").join(script);
        eprintln!(
            "bench: {} {script} {}",
            self.program.display(),
            args.join(" ")
        );
        let out = Command::new(&self.program)
            .arg(&path)
            .args(args)
            .stdin(Stdio::null())
            .stderr(Stdio::inherit())
            .output()
            .map_err(|e| format!("{}: {e}", self.program.display()))?;
        if out.status.success() {
            Ok(String::from_utf8_lossy(&out.stdout).into_owned())
        } else {
            Err(format!("{script} failed ({})", out.status))
        }
    }
}

fn last_line(text: &str) -> String {
    text.lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("no message")
        .trim()
        .to_owned()
}

/// The JSON objects among a script's output lines.
fn objects(stdout: &str) -> Vec<serde_json::Value> {
    stdout
        .lines()
        .filter(|l| l.trim_start().starts_with('{'))
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

fn number(v: &serde_json::Value, key: &str) -> anyhow::Result<f64> {
    v[key]
        .as_f64()
        .filter(|x| x.is_finite() && *x >= 0.0)
        .with_context(|| format!("no number {key} in {v}"))
}

/// `orb_opencv.py`'s one line: the median over the images of each one's median of 30
/// detect+compute calls, in milliseconds, and each image's (`per_image_ms`; empty from an
/// older script without it).
pub fn parse_orb(stdout: &str) -> anyhow::Result<RefTimes> {
    let line = objects(stdout)
        .into_iter()
        .last()
        .context("orb_opencv.py printed no JSON line")?;
    let mut per_image: Vec<(String, f64)> = line["per_image_ms"]
        .as_object()
        .map(|m| {
            m.iter()
                .filter_map(|(k, v)| Some((k.clone(), v.as_f64()?)))
                .collect()
        })
        .unwrap_or_default();
    per_image.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(RefTimes {
        per_image,
        ms: number(&line, "median_ms")?,
    })
}

/// The per-image lines of `klt_opencv.py` and `lsd_opencv.py`: (image, median ms), in order.
pub fn parse_per_image(stdout: &str) -> anyhow::Result<Vec<(String, f64)>> {
    let rows: Vec<(String, f64)> = objects(stdout)
        .iter()
        .map(|v| {
            let image = v["image"]
                .as_str()
                .with_context(|| format!("no image in {v}"))?;
            Ok((image.to_owned(), number(v, "median_ms")?))
        })
        .collect::<anyhow::Result<_>>()?;
    anyhow::ensure!(
        !rows.is_empty(),
        "the script printed no per-image JSON line"
    );
    Ok(rows)
}

/// `torch_taskfn.py`'s one line: the mean milliseconds of a forward + backward pass.
pub fn parse_torch(stdout: &str) -> anyhow::Result<f64> {
    let line = objects(stdout)
        .into_iter()
        .last()
        .context("torch_taskfn.py printed no JSON line")?;
    number(&line, "ms_fwd_bwd")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn orb_output_gives_the_median() {
        let out = r#"{"repeatability": 0.805, "matching_score": 0.426, "median_ms": 23.1, "images": ["brick", "chelsea"]}"#;
        assert_eq!(parse_orb(out).unwrap().ms, 23.1);
        let with_images = r#"{"median_ms": 9.0, "per_image_ms": {"grass": 12.5, "brick": 6.0}}"#;
        assert_eq!(
            parse_orb(with_images).unwrap().per_image,
            vec![("brick".to_owned(), 6.0), ("grass".to_owned(), 12.5)]
        );
        assert!(parse_orb("Traceback ...\n").is_err());
    }

    #[test]
    fn klt_and_lsd_output_give_each_images_median() {
        let klt = concat!(
            r#"{"image": "brick", "points": 100, "kept": 96, "median_error_px": 0.078, "#,
            r#""mean_error_px": 0.084, "within_0_5px": 96, "min_ms": 1.29, "median_ms": 1.84}"#,
            "\n",
            r#"{"image": "chelsea", "points": 100, "kept": 100, "median_error_px": null, "#,
            r#""mean_error_px": null, "within_0_5px": 100, "min_ms": 1.17, "median_ms": 1.65}"#,
            "\n"
        );
        assert_eq!(
            parse_per_image(klt).unwrap(),
            vec![("brick".to_owned(), 1.84), ("chelsea".to_owned(), 1.65)]
        );
        let lsd =
            r#"{"image": "grass", "segments": 812, "long": 4, "min_ms": 39.4, "median_ms": 41.1}"#;
        assert_eq!(
            parse_per_image(lsd).unwrap(),
            vec![("grass".to_owned(), 41.1)]
        );
        assert!(parse_per_image("").is_err());
        assert!(parse_per_image(r#"{"image": "x"}"#).is_err());
    }

    #[test]
    fn torch_output_gives_the_pass_time() {
        let out = r#"{"m": 60, "instances": 1770, "hidden": 64, "K": 5, "threads": 1, "ms_fwd_bwd": 99.2}"#;
        assert_eq!(parse_torch(out).unwrap(), 99.2);
    }

    #[test]
    fn a_missing_python_is_a_reason_to_skip_not_an_error() {
        let py = Python::probe(Path::new("/nonexistent/bin/python3"), "cv2");
        let why = py.module.clone().unwrap_err();
        assert_eq!(why, "/nonexistent/bin/python3 not found");
        assert_eq!(
            py.run(Path::new("."), "orb_opencv.py", &[]).unwrap_err(),
            why
        );
        assert_eq!(py.also_imports("skimage").unwrap_err(), why);
    }

    #[test]
    fn a_python_without_the_module_says_so() {
        // `false` runs and exits 1, as a Python without the module does.
        let py = Python::probe(Path::new("false"), "cv2");
        let why = py.module.unwrap_err();
        assert!(why.starts_with("false cannot import cv2"), "{why}");
    }
}
