//! Criterion benchmarks of the rasteriser: one 640x480 frame (2x2 supersampled, noise on).
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use criterion::{Criterion, criterion_group, criterion_main};
use geotask_sim::camera::{Camera, Intrinsics};
use geotask_sim::mesh::Mesh;
use geotask_sim::raster::{DrawItem, Lighting, RenderSettings, Renderer};
use geotask_sim::texture::{Texture, TextureKind};
use nalgebra::{Isometry3, Point3, Vector3};

fn bench_frame(c: &mut Criterion) {
    let cam = Camera::look_at(Intrinsics::default(), Point3::new(0.0, -0.8, 0.7), Point3::origin(), Vector3::z()).unwrap();
    let mut r = Renderer::new(cam.intrinsics, RenderSettings::default()).unwrap();
    let floor = Mesh::grid(3.0, 3.0, 16, 16, 0.4);
    let wood = Texture::generate(TextureKind::Wood { light: [200, 160, 110], dark: [120, 80, 50] }, 1);
    let items = [DrawItem { mesh: &floor, texture: &wood, world_from_object: Isometry3::identity(), double_sided: false }];
    let light = Lighting::default();
    c.bench_function("render_floor_640x480", |b| b.iter(|| r.render(&cam, &light, &items, 1).unwrap()));
}

criterion_group!(benches, bench_frame);
criterion_main!(benches);
