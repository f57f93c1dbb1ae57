//! Write and read throughput of a demo set: 30 frames of 640x480 (one second at the thesis's
//! 30 fps) with per-frame ground truth: raw rgb8 in zstd chunks, and PNG / JPEG (quality 90)
//! `CompressedImage` (`gen --image-format`, docs/DATASET.md "Image formats").
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use geotask_dataset::{CompressedFormat, DemoReader, DemoWriter, WriterOptions};
use image::{DynamicImage, Rgb, RgbImage};
use rand::{Rng, SeedableRng};

/// A rendered-looking frame: smooth shading plus a little seeded noise.
fn frame(i: u32) -> DynamicImage {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(u64::from(i));
    DynamicImage::ImageRgb8(RgbImage::from_fn(640, 480, |x, y| {
        let n: u8 = rng.random_range(0..4);
        Rgb([
            ((x + i) / 3) as u8 + n,
            (y / 2) as u8 + n,
            ((x + y) / 5) as u8,
        ])
    }))
}

fn write(path: &Path, frames: &[DynamicImage]) {
    write_as(path, frames, None);
}

fn write_as(path: &Path, frames: &[DynamicImage], format: Option<CompressedFormat>) {
    let mut w = DemoWriter::create(path, WriterOptions::default()).unwrap();
    w.write_metadata(&serde_json::json!({"task": "bench"}))
        .unwrap();
    for (i, f) in frames.iter().enumerate() {
        let t = i as u64 * 33_333_333;
        match format {
            None => w.write_image(t, f).unwrap(),
            Some(c) => w.write_compressed_image(t, f, c).unwrap(),
        }
        w.write_ground_truth(t, &serde_json::json!({"i": i}))
            .unwrap();
    }
    w.finish().unwrap();
}

fn bench(c: &mut Criterion) {
    let dir = std::env::temp_dir().join(format!("geotask-dataset-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("bench.mcap");
    let frames: Vec<DynamicImage> = (0..30).map(frame).collect();
    let mut group = c.benchmark_group("demo_set_30x640x480_rgb8");
    group.sample_size(10);
    group.bench_function("write_zstd", |b| b.iter(|| write(&path, &frames)));
    write(&path, &frames);
    group.bench_function("open_validate", |b| {
        b.iter(|| DemoReader::open(&path).unwrap())
    });
    group.bench_function("open_and_decode_all_frames", |b| {
        b.iter(|| {
            let r = DemoReader::open(&path).unwrap();
            r.frames(None)
                .unwrap()
                .map(|f| f.unwrap().image.width())
                .sum::<u32>()
        })
    });
    for (name, format) in [
        ("png", CompressedFormat::Png),
        ("jpeg90", CompressedFormat::Jpeg { quality: 90 }),
    ] {
        let p = dir.join(format!("bench-{name}.mcap"));
        group.bench_function(format!("write_{name}"), |b| {
            b.iter(|| write_as(&p, &frames, Some(format)))
        });
        write_as(&p, &frames, Some(format));
        eprintln!(
            "{name}: {} bytes for 30 frames",
            std::fs::metadata(&p).unwrap().len()
        );
        group.bench_function(format!("open_and_decode_all_frames_{name}"), |b| {
            b.iter(|| {
                let r = DemoReader::open(&p).unwrap();
                r.frames(None)
                    .unwrap()
                    .map(|f| f.unwrap().image.width())
                    .sum::<u32>()
            })
        });
    }
    group.finish();
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group!(benches, bench);
criterion_main!(benches);
