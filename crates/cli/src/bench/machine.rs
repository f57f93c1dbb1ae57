//! The machine and its load for `cargo xtask bench`: the CPU model and core count from
//! `/proc/cpuinfo`, the load averages from `/proc/loadavg`, and the UTC time of day.

use serde::Serialize;
use std::time::{SystemTime, UNIX_EPOCH};

/// The CPU the benches ran on.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Machine {
    /// `model name` of the first processor (`unknown` when absent).
    pub cpu_model: String,
    /// Processors listed (logical cores).
    pub cores: usize,
}

/// The 1-, 5- and 15-minute load averages, and when they were read.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Load {
    /// UTC, `YYYY-MM-DD HH:MM:SS`.
    pub at_utc: String,
    /// The three averages, `None` where `/proc/loadavg` could not be read.
    pub averages: Option<[f64; 3]>,
}

/// The machine from `/proc/cpuinfo` (`unknown`, 0 cores off Linux).
pub fn machine() -> Machine {
    let text = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    parse_cpuinfo(&text)
}

/// The load now.
pub fn load() -> Load {
    Load {
        at_utc: utc_now(),
        averages: std::fs::read_to_string("/proc/loadavg")
            .ok()
            .and_then(|t| parse_loadavg(&t)),
    }
}

/// The model name of the first processor and the number of processors.
pub fn parse_cpuinfo(text: &str) -> Machine {
    let field = |line: &str, key: &str| {
        let (k, v) = line.split_once(':')?;
        (k.trim() == key).then(|| v.trim().to_owned())
    };
    let cores = text
        .lines()
        .filter(|l| field(l, "processor").is_some())
        .count();
    let cpu_model = text
        .lines()
        .find_map(|l| field(l, "model name"))
        .unwrap_or_else(|| "unknown".to_owned());
    Machine { cpu_model, cores }
}

/// The three load averages of a `/proc/loadavg` line.
pub fn parse_loadavg(text: &str) -> Option<[f64; 3]> {
    let mut it = text.split_whitespace().map(str::parse::<f64>);
    Some([it.next()?.ok()?, it.next()?.ok()?, it.next()?.ok()?])
}

/// The load averages as people write them (`0.33 0.92 1.47`, or `unknown`).
pub fn load_text(load: &Load) -> String {
    load.averages.map_or_else(
        || "unknown".to_owned(),
        |[a, b, c]| format!("{a:.2} {b:.2} {c:.2}"),
    )
}

/// The current time, UTC, `YYYY-MM-DD HH:MM:SS`.
pub fn utc_now() -> String {
    let secs = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    utc_text(secs)
}

/// Seconds since the Unix epoch as `YYYY-MM-DD HH:MM:SS` (UTC; the proleptic Gregorian
/// calendar, Howard Hinnant's days-from-civil inverse).
pub fn utc_text(secs: u64) -> String {
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02} {:02}:{:02}:{:02}",
        rem / 3600,
        rem / 60 % 60,
        rem % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpuinfo_gives_the_first_model_and_the_processor_count() {
        let text = "processor\t: 0\nvendor_id\t: GenuineIntel\nmodel name\t: Intel(R) Xeon(R) \
                    CPU @ 2.20GHz\nflags\t\t: fpu sse2\n\nprocessor\t: 1\nmodel name\t: \
                    Intel(R) Xeon(R) CPU @ 2.20GHz\n";
        let m = parse_cpuinfo(text);
        assert_eq!(m.cpu_model, "Intel(R) Xeon(R) CPU @ 2.20GHz");
        assert_eq!(m.cores, 2);
        assert_eq!(parse_cpuinfo("").cpu_model, "unknown");
    }

    #[test]
    fn loadavg_gives_three_averages() {
        assert_eq!(
            parse_loadavg("0.33 0.92 1.47 1/120 2114\n"),
            Some([0.33, 0.92, 1.47])
        );
        assert_eq!(parse_loadavg("0.33 x"), None);
    }

    #[test]
    fn utc_text_is_the_calendar_date() {
        assert_eq!(utc_text(0), "1970-01-01 00:00:00");
        assert_eq!(utc_text(1_700_000_000), "2023-11-14 22:13:20");
        assert_eq!(utc_text(951_782_400), "2000-02-29 00:00:00");
    }
}
