//! Renders every task at the start, middle and end of a human video, annotated, into a folder:
//! `cargo run -p geotask-sim --example stills -- OUT_DIR [kind]`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use geotask_sim::preview::{annotate, save_png};
use geotask_sim::task::TaskName;
use geotask_sim::video::{Video, VideoKind, VideoSpec};
use geotask_sim::world::WorldConfig;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let out = std::path::PathBuf::from(args.next().unwrap_or_else(|| "out/stills".into()));
    let kind_name = args.next().unwrap_or_else(|| "human".into());
    let kind = VideoKind::ALL
        .into_iter()
        .find(|k| k.as_str() == kind_name)
        .ok_or_else(|| format!("unknown video kind {kind_name:?}"))?;
    let only = match args.next() {
        Some(name) => Some(
            TaskName::ALL
                .into_iter()
                .find(|t| t.as_str() == name)
                .ok_or_else(|| format!("unknown task {name:?}"))?,
        ),
        None => None,
    };
    for task in TaskName::ALL
        .into_iter()
        .filter(|t| only.is_none_or(|o| o == *t))
    {
        let Ok(mut video) = Video::new(VideoSpec {
            frames: 60,
            ..VideoSpec::new(WorldConfig::new(task), kind)
        }) else {
            eprintln!("{task}: not available for {}", kind.as_str());
            continue;
        };
        for (name, i) in [("start", 0), ("mid", 25), ("end", 59)] {
            let t = std::time::Instant::now();
            let (frame, truth) = video.frame(i)?;
            let ms = t.elapsed().as_secs_f64() * 1e3;
            save_png(
                &annotate(&frame, &truth),
                &out.join(format!("{task}-{}-{name}.png", kind.as_str())),
            )?;
            println!(
                "{task} {name}: {ms:.1} ms, err {:.1} mm, success {}",
                truth.position_error_m * 1e3,
                truth.success
            );
        }
    }
    Ok(())
}
