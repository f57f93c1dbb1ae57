//! Criterion benchmarks of `gen`'s work: one 20-frame 640x480 human hammering video rendered
//! with ground truth and written as a zstd-chunked MCAP file through the dataset crate
//! (`generate::write_video`, one thread), and `generate` of 2 such videos on 2 worker
//! threads, and a video's fixed cost (`Video::new`: world, textures, path). `gen` of 10
//! videos x 400 frames on 2 threads then takes about `5 * new + 100 * (t_2x20 - new)`
//! (5 rounds of two videos in parallel, each 20x the frames of the 2x20 bench); see
//! docs/SIM.md.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use criterion::{Criterion, criterion_group, criterion_main};
use geotask_sim::generate::{GenRequest, generate, write_video};
use geotask_sim::task::{ObjectVariant, TaskName};
use geotask_sim::video::{Video, VideoKind, VideoSpec};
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
            write_video(spec.clone(), &path, None, &[], &|| {}).unwrap()
        })
    });
    // A video's fixed cost: its world (textures, meshes) and planned path.
    let long = VideoSpec {
        frames: 400,
        ..spec.clone()
    };
    group.bench_function("video_new_400_frames", |b| {
        b.iter(|| Video::new(long.clone()).unwrap().len())
    });
    // The request `gen` runs, scaled down: 2 videos x 20 frames on 2 worker threads.
    let request = GenRequest {
        task: TaskName::Hammering,
        variant: ObjectVariant::A,
        kind: VideoKind::Human,
        videos: 2,
        frames: 20,
        variation: None,
        clutter: 1,
        seed: 1,
        out_dir: dir.join("set"),
        threads: 2,
        image_format: Default::default(),
        jpeg_quality: None,
    };
    group.bench_function("generate_2x20_frames_640x480_2_threads", |b| {
        b.iter(|| generate(&request, None, &|| {}).unwrap())
    });
    group.finish();
    let bytes = std::fs::metadata(dir.join("video.mcap")).map_or(0, |m| m.len());
    eprintln!("gen: the 20-frame file has {bytes} bytes");
    std::fs::remove_dir_all(&dir).ok();
}

criterion_group!(benches, bench_gen);
criterion_main!(benches);
