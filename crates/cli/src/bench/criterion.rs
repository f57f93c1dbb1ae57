//! Our side of `cargo xtask bench`: builds the criterion benches once (`cargo bench --no-run`,
//! the `test` profile, the whole workspace's feature resolution so nothing else rebuilds),
//! runs one benchmark id at a time with short settings, and reads criterion's
//! `<criterion home>/<id>/new/estimates.json`.

use anyhow::{Context, bail};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::SystemTime;

/// The environment variables the benches read; a child gets only the ones a row sets.
const BENCH_ENV: [&str; 5] = [
    "GEOTASK_BENCH_IMAGE",
    "GEOTASK_KLT_PAIRS",
    "GEOTASK_LSD_IMAGES",
    "TASKFN_BENCH_K",
    "TASKFN_BENCH_HIDDEN",
];

/// Criterion's estimates of one benchmark, per iteration, in milliseconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Estimates {
    /// The median's point estimate.
    pub median_ms: f64,
    /// The mean's point estimate.
    pub mean_ms: f64,
}

/// Criterion's settings for every run: short, so the command takes minutes.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Settings {
    /// `--warm-up-time`, seconds.
    pub warm_up_s: f64,
    /// `--measurement-time`, seconds.
    pub measurement_s: f64,
}

/// One built bench binary.
#[derive(Debug, Clone)]
pub struct BenchExe {
    /// The executable.
    pub path: PathBuf,
    /// Its package's folder (cargo runs benches there).
    pub package_dir: PathBuf,
}

/// The criterion results folder the benches write to: `CRITERION_HOME`, else
/// `$CARGO_TARGET_DIR/criterion`, else `<workspace>/target/criterion` (criterion's order).
pub fn criterion_home(workspace: &Path) -> PathBuf {
    if let Some(home) = std::env::var_os("CRITERION_HOME") {
        return absolute(PathBuf::from(home));
    }
    match std::env::var_os("CARGO_TARGET_DIR") {
        Some(dir) => absolute(PathBuf::from(dir)).join("criterion"),
        None => workspace.join("target").join("criterion"),
    }
}

fn absolute(p: PathBuf) -> PathBuf {
    std::path::absolute(&p).unwrap_or(p)
}

/// Builds the named benches (`cargo bench --profile test --workspace --no-run --bench ...`)
/// and returns each one's executable, by bench name.
pub fn build(workspace: &Path, benches: &[&str]) -> anyhow::Result<BTreeMap<String, BenchExe>> {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut cmd = Command::new(&cargo);
    cmd.current_dir(workspace).args([
        "bench",
        "--profile",
        "test",
        "--workspace",
        "--no-run",
        "--message-format",
        "json-render-diagnostics",
    ]);
    for b in benches {
        cmd.args(["--bench", b]);
    }
    eprintln!(
        "bench: building {} (cargo bench --no-run)",
        benches.join(", ")
    );
    let out = cmd
        .stderr(Stdio::inherit())
        .output()
        .with_context(|| format!("running {}", cargo.to_string_lossy()))?;
    if !out.status.success() {
        bail!("cargo bench --no-run failed ({})", out.status);
    }
    let exes = parse_build_messages(&String::from_utf8_lossy(&out.stdout));
    for b in benches {
        anyhow::ensure!(exes.contains_key(*b), "cargo built no bench named {b}");
    }
    Ok(exes)
}

/// The bench executables in cargo's JSON messages (`compiler-artifact` of kind `bench`).
pub fn parse_build_messages(stdout: &str) -> BTreeMap<String, BenchExe> {
    let mut out = BTreeMap::new();
    for line in stdout.lines() {
        let Ok(v) = serde_json::from_str::<serde_json::Value>(line) else {
            continue;
        };
        let is_bench = v["target"]["kind"]
            .as_array()
            .is_some_and(|k| k.iter().any(|x| x == "bench"));
        let (Some(name), Some(exe), Some(manifest)) = (
            v["target"]["name"].as_str(),
            v["executable"].as_str(),
            v["manifest_path"].as_str(),
        ) else {
            continue;
        };
        if v["reason"] == "compiler-artifact" && is_bench {
            let package_dir = Path::new(manifest)
                .parent()
                .map_or_else(PathBuf::new, Path::to_path_buf);
            out.insert(
                name.to_owned(),
                BenchExe {
                    path: PathBuf::from(exe),
                    package_dir,
                },
            );
        }
    }
    out
}

/// Runs exactly the benchmark `id` of `exe` with `env` and the extra criterion `args` (one
/// thread for burn-flex's GEMM: `RAYON_NUM_THREADS=1`), its output on stderr, and reads the
/// estimates it wrote.
pub fn run_one(
    exe: &BenchExe,
    id: &str,
    label: &str,
    env: &[(String, String)],
    args: &[String],
    settings: Settings,
    home: &Path,
) -> anyhow::Result<Estimates> {
    if label.is_empty() {
        eprintln!("bench: {id}");
    } else {
        eprintln!("bench: {id} ({label})");
    }
    let mut cmd = Command::new(&exe.path);
    for k in BENCH_ENV {
        cmd.env_remove(k);
    }
    cmd.envs(env.iter().map(|(k, v)| (k, v)))
        .env("RAYON_NUM_THREADS", "1")
        .env("CRITERION_HOME", home)
        .current_dir(&exe.package_dir)
        .args(["--bench", "--exact", id, "--noplot"])
        .args(["--warm-up-time", &settings.warm_up_s.to_string()])
        .args(["--measurement-time", &settings.measurement_s.to_string()])
        .args(args)
        .stdout(std::io::stderr())
        .stderr(Stdio::inherit());
    let started = SystemTime::now();
    let status = cmd
        .status()
        .with_context(|| format!("running {}", exe.path.display()))?;
    anyhow::ensure!(
        status.success(),
        "{} {id} failed ({status})",
        exe.path.display()
    );
    let file = estimates_path(home, id);
    let fresh = std::fs::metadata(&file)
        .and_then(|m| m.modified())
        .is_ok_and(|t| t >= started);
    anyhow::ensure!(
        fresh,
        "{} {id} wrote no fresh {}",
        exe.path.display(),
        file.display()
    );
    let text =
        std::fs::read_to_string(&file).with_context(|| format!("reading {}", file.display()))?;
    parse_estimates(&text).with_context(|| format!("parsing {}", file.display()))
}

/// Where criterion writes a `bench_function` id's latest estimates (its file-name-safe form
/// of the id: `flex/infer...` -> `flex_infer...`).
pub fn estimates_path(home: &Path, id: &str) -> PathBuf {
    let safe: String = id
        .chars()
        .map(|c| if "?\"/\\*<>:|^".contains(c) { '_' } else { c })
        .collect();
    home.join(safe).join("new").join("estimates.json")
}

/// The median and mean of criterion's `estimates.json` (nanoseconds there).
pub fn parse_estimates(text: &str) -> anyhow::Result<Estimates> {
    let v: serde_json::Value = serde_json::from_str(text)?;
    let ns = |key: &str| {
        v[key]["point_estimate"]
            .as_f64()
            .filter(|x| x.is_finite() && *x >= 0.0)
            .with_context(|| format!("no {key}.point_estimate"))
    };
    Ok(Estimates {
        median_ms: ns("median")? * 1e-6,
        mean_ms: ns("mean")? * 1e-6,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const ESTIMATES: &str = r#"{"mean":{"confidence_interval":{"confidence_level":0.95,
        "lower_bound":13125739.6,"upper_bound":13942598.9},"point_estimate":13523320.51,
        "standard_error":208663.3},"median":{"confidence_interval":{"confidence_level":0.95,
        "lower_bound":12193254.0,"upper_bound":12538550.0},"point_estimate":12353273.0,
        "standard_error":79165.5},"median_abs_dev":{"confidence_interval":{
        "confidence_level":0.95,"lower_bound":361687.3,"upper_bound":905044.6},
        "point_estimate":596293.6,"standard_error":129659.4},"slope":null,"std_dev":{
        "confidence_interval":{"confidence_level":0.95,"lower_bound":1814244.3,
        "upper_bound":2292773.8},"point_estimate":2093183.5,"standard_error":122485.2}}"#;

    #[test]
    fn estimates_are_read_in_milliseconds() {
        let e = parse_estimates(ESTIMATES).unwrap();
        assert!((e.median_ms - 12.353273).abs() < 1e-9);
        assert!((e.mean_ms - 13.52332051).abs() < 1e-9);
    }

    #[test]
    fn estimates_without_a_median_are_an_error() {
        let err = parse_estimates(r#"{"mean":{"point_estimate":1.0}}"#).unwrap_err();
        assert!(err.to_string().contains("median"), "{err}");
        assert!(parse_estimates("not json").is_err());
    }

    #[test]
    fn ids_map_to_criterion_folders() {
        let home = Path::new("/t/criterion");
        assert_eq!(
            estimates_path(home, "flex/infer_pp_m60_h64_k3"),
            Path::new("/t/criterion/flex_infer_pp_m60_h64_k3/new/estimates.json")
        );
    }

    #[test]
    fn build_messages_give_the_bench_executables() {
        let stdout = concat!(
            r#"{"reason":"compiler-artifact","manifest_path":"/w/crates/uvs/Cargo.toml","#,
            r#""target":{"kind":["lib"],"name":"geotask_uvs"},"executable":null}"#,
            "\n",
            r#"{"reason":"compiler-artifact","manifest_path":"/w/crates/uvs/Cargo.toml","#,
            r#""target":{"kind":["bench"],"name":"controller"},"#,
            r#""executable":"/t/debug/deps/controller-0c40"}"#,
            "\n",
            r#"{"reason":"build-finished","success":true}"#,
        );
        let exes = parse_build_messages(stdout);
        assert_eq!(exes.len(), 1);
        let c = &exes["controller"];
        assert_eq!(c.path, Path::new("/t/debug/deps/controller-0c40"));
        assert_eq!(c.package_dir, Path::new("/w/crates/uvs"));
    }
}
