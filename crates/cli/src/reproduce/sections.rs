//! Each table's section of the results page, from the report its command returned (the
//! thesis's figures are the command's own, in that report) or the Markdown it wrote.

use std::fmt::Write;
use std::path::Path;

use anyhow::Context;
use geotask_system::campaign::CampaignReport;
use serde_json::Value;

use crate::output::Report;
use crate::table51::{num, pct};

/// The rows of a report's `key` array (an error names the table and the key).
fn rows<'a>(report: &'a Report, table: &str, key: &str) -> anyhow::Result<&'a Vec<Value>> {
    report.json[key]
        .as_array()
        .with_context(|| format!("{table}'s report has no {key:?} array"))
}

/// Table 5.1: Acc / ConAcc on the thesis's protocol beside the thesis's, then our other sets.
pub(super) fn table51(report: &Report, _dir: &Path) -> anyhow::Result<String> {
    let mut s = String::from(
        "Acc / ConAcc on human videos of the tool moved at random (the thesis's protocol, \
         5.5.1) beside the thesis's, then on human demos and robot videos (transfer, 5.5.2); \
         `hand` is the hand-tracking baseline (5.5), `oracle` a diagnostic (not in the \
         thesis).\n\n| task (constraint) | graph | Acc | thesis Acc | ConAcc | thesis ConAcc \
         | demos Acc / ConAcc | robot Acc / ConAcc |\n|---|---|---|---|---|---|---|---|\n",
    );
    let f = |v: &Value| v.as_f64();
    let all = rows(report, "table51", "rows")?;
    // Each task's graphs in the table's order, then its hand-tracking row.
    let mut names: Vec<&str> = Vec::new();
    for r in all {
        let name = r["row"].as_str().unwrap_or("?");
        if !names.contains(&name) {
            names.push(name);
        }
    }
    for name in names {
        for r in all.iter().filter(|r| r["row"].as_str() == Some(name)) {
            let graph = if r["oracle"] == Value::Bool(true) {
                "oracle"
            } else {
                r["encoder"].as_str().unwrap_or("?")
            };
            writeln!(
                s,
                "| {name} | {graph} | {} | {} | {} | {} | {} / {} | {} / {} |",
                pct(f(&r["random_acc"])),
                r["thesis_acc"]
                    .as_f64()
                    .map_or("-".to_owned(), |t| pct(Some(t))),
                num(f(&r["random_con_acc"])),
                r["thesis_con_acc"]
                    .as_f64()
                    .map_or("-".to_owned(), |t| num(Some(t))),
                pct(f(&r["acc"])),
                num(f(&r["con_acc"])),
                pct(f(&r["robot_acc"])),
                num(f(&r["robot_con_acc"])),
            )?;
        }
        let h = &report.json["hand_tracking"][name];
        if h.is_object() {
            writeln!(
                s,
                "| {name} | hand | {} | - | {} | - | {} / {} | {} / {} |",
                pct(f(&h["random"]["acc"])),
                num(f(&h["random"]["con_acc"])),
                pct(f(&h["human"]["acc"])),
                num(f(&h["human"]["con_acc"])),
                pct(f(&h["robot"]["acc"])),
                num(f(&h["robot"]["con_acc"])),
            )?;
        }
    }
    Ok(s)
}

/// Tables 3.1-3.3: successes per cell beside the thesis's successes of 10.
pub(super) fn table3(report: &Report, _dir: &Path) -> anyhow::Result<String> {
    let mut s = String::from(
        "Closed-loop successes per cell beside the thesis's (of 10); `pixel` is the learned \
         pixel task function, `pixel-oracle` the same controller on the ground truth's \
         relevance (its bound, not in the thesis).\n\n| table | task | variation | demos | \
         provider | successes | thesis | final px of successes (mean +- sd) |\n\
         |---|---|---|---|---|---|---|---|\n",
    );
    for r in rows(report, "table3", "rows")? {
        let text = |v: &Value| v.as_str().unwrap_or("-").to_owned();
        writeln!(
            s,
            "| {} | {} | {} | {} | {} | {}/{} | {} | {} |",
            text(&r["table"]),
            text(&r["task"]),
            text(&r["variation"]),
            r["demos"],
            text(&r["provider"]),
            r["successes"],
            r["trials"],
            r["thesis_successes_of_10"]
                .as_u64()
                .map_or("n/a".to_owned(), |t| format!("{t}/10")),
            if r["successes"].as_u64().unwrap_or(0) == 0 {
                "-".to_owned()
            } else {
                format!(
                    "{:.1} +- {:.1}",
                    r["final_px_of_successes"]["mean"]
                        .as_f64()
                        .unwrap_or(f64::NAN),
                    r["final_px_of_successes"]["sd"]
                        .as_f64()
                        .unwrap_or(f64::NAN)
                )
            },
        )?;
    }
    Ok(s)
}

/// Tables 6.2-6.5: the Markdown table the command wrote (`table6.md`, each cell `ours
/// [thesis]`).
pub(super) fn table6(_report: &Report, dir: &Path) -> anyhow::Result<String> {
    let path = dir.join("table6.md");
    let md =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    Ok(format!(
        "Each cell: our Acc (mean +/- sd over the evaluation videos) [the thesis's].\n\n{md}"
    ))
}

/// Table 7.4: the Markdown table the command wrote (`table7.md`, each cell `ours [thesis]`).
pub(super) fn table7(_report: &Report, dir: &Path) -> anyhow::Result<String> {
    let path = dir.join("table7.md");
    let md =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    Ok(format!(
        "Each cell: our successes / trials and % [the thesis's, `F`: failed; `-`: not in \
         its table].\n\n{md}"
    ))
}

/// The fault campaign: success and the safety counters per cell.
pub(super) fn faults(report: &Report, _dir: &Path) -> anyhow::Result<String> {
    let r: CampaignReport =
        serde_json::from_value(report.json.clone()).context("the faults report")?;
    let mut s = String::from(
        "| task | provider | fault | success | median steps | final px | final mm | speed | \
         limit | non-finite | runaway |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let opt = |v: Option<f64>, scale: f64, digits: usize| {
        v.map_or("-".to_owned(), |x| format!("{:.digits$}", scale * x))
    };
    for c in &r.cells {
        writeln!(
            s,
            "| {} | {} | {} | {}/{} | {} | {} | {} | {} | {} | {} | {} |",
            c.cell.task.as_str(),
            c.cell.provider.as_str(),
            c.cell.fault.as_str(),
            c.successes,
            c.trials,
            opt(c.median_steps_success, 1.0, 0),
            opt(c.median_final_image_error_px, 1.0, 1),
            opt(c.median_final_position_error_m, 1e3, 1),
            c.speed_violations,
            c.limit_violations,
            c.non_finite_commands,
            c.runaways
        )?;
    }
    writeln!(
        s,
        "\n{} trials, {} successes; speed-limit violations {}, joint-limit violations {}, \
         non-finite commands {}, runaways {}.",
        r.trials,
        r.successes,
        r.speed_violations,
        r.limit_violations,
        r.non_finite_commands,
        r.runaways
    )?;
    Ok(s)
}

/// The hot paths: the Markdown table `bench` prints (ours, the reference, the ratio, the
/// target), with the machine and its load.
pub(super) fn bench(report: &Report, _dir: &Path) -> anyhow::Result<String> {
    Ok(report.human.clone())
}
