//! Criterion benchmarks of the renderer: a 640x480 hammering frame (2x2 supersampled, noise,
//! hand, clutter, ground truth) and a sorting frame; target < 10 ms per frame on one core.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use criterion::{Criterion, criterion_group, criterion_main};
use geotask_sim::task::TaskName;
use geotask_sim::video::{Video, VideoKind, VideoSpec};
use geotask_sim::world::WorldConfig;

fn bench_frames(c: &mut Criterion) {
    for task in [TaskName::Hammering, TaskName::Sorting] {
        let spec = VideoSpec {
            frames: 60,
            ..VideoSpec::new(WorldConfig::new(task), VideoKind::Human)
        };
        let mut video = Video::new(spec).unwrap();
        c.bench_function(&format!("{task}_human_frame_640x480"), |b| {
            b.iter(|| video.frame(30).unwrap())
        });
    }
}

criterion_group!(benches, bench_frames);
criterion_main!(benches);
