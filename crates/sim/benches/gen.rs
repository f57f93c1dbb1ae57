//! Criterion benchmark of `gen`'s per-video work: one 20-frame 640x480 human hammering video
//! rendered with ground truth and written as a zstd-chunked MCAP file through the dataset
//! crate (`generate::write_video`). Divide by 20 for the per-frame cost; 10 videos x 400
//! frames on two worker threads take about `4000 * per_frame / 2` of wall time when both
//! cores are free.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use criterion::{Criterion, criterion_group, criterion_main};
use geotask_sim::generate::write_video;
use geotask_sim::task::TaskName;
use geotask_sim::video::{VideoKind, VideoSpec};
use geotask_sim::world::WorldConfig;

fn bench_gen(c: &mut Criterion) {
    let dir = std::env::temp_dir().join(format!("geotask-sim-bench-gen-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let spec = VideoSpec {
        frames: 20,
        ..VideoSpec::new(WorldConfig::new(TaskName::Hammering), VideoKind::Human)
    };
    let mut group = c.benchmark_group("gen");
    group.sample_size(10);
    group.bench_function("hammering_human_20_frames_640x480_mcap", |b| {
        b.iter(|| {
            let path = dir.join("video.mcap");
            write_video(spec.clone(), &path, &[], &|| {}).unwrap()
        })
    });
    group.finish();
    let bytes = std::fs::metadata(dir.join("video.mcap")).map_or(0, |m| m.len());
    eprintln!("gen: the 20-frame file has {bytes} bytes");
    std::fs::remove_dir_all(&dir).ok();
}

criterion_group!(benches, bench_gen);
criterion_main!(benches);
