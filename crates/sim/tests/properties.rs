//! Property tests of the simulator's invariants: projections agree with the pinhole (plus
//! plumb-bob) camera model for random cameras and points, rays invert projections, rendering
//! is deterministic for random seeds and poses, and ground truth agrees with the camera for
//! random tasks and worlds. Case counts are small: the whole file runs in about a second.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use geotask_sim::camera::{Camera, Intrinsics, PlumbBob};
use geotask_sim::mesh::Mesh;
use geotask_sim::raster::{DrawItem, Lighting, RenderSettings, Renderer};
use geotask_sim::task::{Body, TaskName};
use geotask_sim::texture::{Texture, TextureKind};
use geotask_sim::world::{FrameState, Holder, World, WorldConfig};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;

fn vec3(r: f64) -> impl Strategy<Value = Vector3<f64>> {
    (-r..r, -r..r, -r..r).prop_map(|(x, y, z)| Vector3::new(x, y, z))
}

/// Random intrinsics (size, focal lengths, principal point near the centre, mild distortion).
fn intrinsics() -> impl Strategy<Value = Intrinsics> {
    (
        (32u32..800, 24u32..600),
        (100.0..900.0f64, 0.8..1.2f64),
        (-0.1..0.1f64, -0.1..0.1f64),
        prop_oneof![
            Just(None),
            (-0.2..0.2f64, -0.05..0.05f64, -0.002..0.002f64).prop_map(Some)
        ],
    )
        .prop_map(|((w, h), (f, aspect), (ox, oy), d)| {
            let mut k = Intrinsics::new(
                w,
                h,
                f,
                f * aspect,
                (f64::from(w) - 1.0) / 2.0 + ox * f64::from(w),
                (f64::from(h) - 1.0) / 2.0 + oy * f64::from(h),
            )
            .unwrap();
            if let Some((k1, k2, p)) = d {
                k.distortion = PlumbBob {
                    k1,
                    k2,
                    p1: p,
                    p2: -p,
                    k3: 0.0,
                };
            }
            k
        })
}

/// A camera at a random eye looking at a random target (never straight up or down).
fn camera() -> impl Strategy<Value = Camera> {
    (intrinsics(), vec3(1.0), vec3(0.3)).prop_filter_map("degenerate view", |(k, eye, look)| {
        let eye = Point3::from(eye + Vector3::new(0.0, -0.8, 0.5));
        let target = Point3::from(look);
        let dir = (target - eye).normalize();
        (dir.z.abs() < 0.95).then(|| Camera::look_at(k, eye, target, Vector3::z()).ok())?
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// `Camera::project` is `K * distort(X/Z, Y/Z)` of the point in the camera frame, with the
    /// depth along the optical axis; `Camera::ray` through the projection passes through the
    /// point; the look-at target projects to the principal point.
    #[test]
    fn projection_agrees_with_the_camera_model(
        cam in camera(),
        (nx, ny, depth) in (-0.4..0.4f64, -0.3..0.3f64, 0.05..3.0f64),
    ) {
        let k = cam.intrinsics;
        let p_cam = Point3::new(nx * depth, ny * depth, depth);
        let p_world = cam.world_from_camera * p_cam;
        let pr = cam.project(&p_world).unwrap();
        let (xd, yd) = k.distortion.distort(p_cam.x / p_cam.z, p_cam.y / p_cam.z);
        prop_assert!((pr.u_px - (k.fx * xd + k.cx)).abs() < 1e-7);
        prop_assert!((pr.v_px - (k.fy * yd + k.cy)).abs() < 1e-7);
        prop_assert!((pr.depth_m - depth).abs() < 1e-9);
        let (origin, dir) = cam.ray(pr.u_px, pr.v_px);
        let to_point = p_world - origin;
        let off_ray = (to_point - dir * to_point.dot(&dir)).norm();
        prop_assert!(off_ray < 1e-6 * depth.max(1.0), "ray misses the point by {off_ray} m");
        // Behind the camera (or inside the near plane) nothing projects.
        prop_assert!(cam.project(&(cam.world_from_camera * Point3::new(nx, ny, -depth))).is_none());
    }

    /// The optical axis goes through the look-at target.
    #[test]
    fn look_at_target_is_on_the_optical_axis(k in intrinsics(), eye in vec3(1.0), look in vec3(0.3)) {
        let eye = Point3::from(eye + Vector3::new(0.0, -0.8, 0.5));
        let target = Point3::from(look);
        prop_assume!(((target - eye).normalize().z).abs() < 0.95);
        let cam = Camera::look_at(k, eye, target, Vector3::z()).unwrap();
        let pr = cam.project(&target).unwrap();
        prop_assert!((pr.u_px - k.cx).abs() < 1e-6 && (pr.v_px - k.cy).abs() < 1e-6);
        prop_assert!((pr.depth_m - (target - eye).norm()).abs() < 1e-9);
    }
}

fn small_camera() -> Camera {
    let k = Intrinsics::new(64, 48, 52.5, 52.5, 31.5, 23.5).unwrap();
    Camera::look_at(
        k,
        Point3::new(0.0, -0.6, 0.6),
        Point3::origin(),
        Vector3::z(),
    )
    .unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 12, ..ProptestConfig::default() })]

    /// Same scene and seed, same bytes; another noise seed, other bytes; and without noise
    /// the bytes do not depend on the seed at all.
    #[test]
    fn rendering_is_deterministic_for_random_seeds_and_poses(
        noise_seed in any::<u64>(),
        texture_seed in any::<u64>(),
        offset in vec3(0.15),
        axis in vec3(1.0),
        double_sided in any::<bool>(),
    ) {
        let cam = small_camera();
        let mesh = Mesh::cuboid([0.2, 0.15, 0.1], 0.1);
        let tex = Texture::generate(TextureKind::Cardboard, texture_seed);
        let item = DrawItem {
            mesh: &mesh,
            texture: &tex,
            world_from_object: Isometry3::from_parts(
                Translation3::from(offset),
                UnitQuaternion::from_scaled_axis(axis),
            ),
            double_sided,
        };
        let lighting = Lighting::default();
        let mut a = Renderer::new(cam.intrinsics, RenderSettings::default()).unwrap();
        let mut b = Renderer::new(cam.intrinsics, RenderSettings::default()).unwrap();
        let fa = a.render(&cam, &lighting, &[item], noise_seed).unwrap();
        prop_assert_eq!(&fa, &b.render(&cam, &lighting, &[item], noise_seed).unwrap());
        // A renderer reused for another frame gives the same bytes as a fresh one.
        a.render(&cam, &lighting, &[], noise_seed ^ 1).unwrap();
        prop_assert_eq!(&fa, &a.render(&cam, &lighting, &[item], noise_seed).unwrap());
        prop_assert_ne!(&fa, &b.render(&cam, &lighting, &[item], noise_seed.wrapping_add(1)).unwrap());
        let quiet = RenderSettings { noise_sigma_dn: 0.0, ..Default::default() };
        let mut q = Renderer::new(cam.intrinsics, quiet).unwrap();
        let f1 = q.render(&cam, &lighting, &[item], noise_seed).unwrap();
        prop_assert_eq!(&f1, &q.render(&cam, &lighting, &[item], noise_seed ^ 0xFFFF).unwrap());
        // The box's centre is in front of the camera and inside the image: drawn, visible.
        let centre = Point3::from(offset);
        let pr = cam.project(&centre).unwrap();
        prop_assume!(cam.in_image(pr.u_px, pr.v_px));
        prop_assert!(!q.is_visible(&cam, &centre, 0.005), "the box centre is inside the box");
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 4, ..ProptestConfig::default() })]

    /// For random tasks and world seeds, every ground-truth point is the camera's projection
    /// of the part's 3D point, and a point reported visible is inside the image.
    #[test]
    fn ground_truth_agrees_with_the_camera_for_random_worlds(
        task in prop::sample::select(TaskName::ALL.to_vec()),
        seed in 0u64..1_000_000,
        lift in 0.0..0.15f64,
    ) {
        let mut cfg = WorldConfig::new(task);
        cfg.intrinsics = Intrinsics::new(80, 60, 65.625, 65.625, 39.5, 29.5).unwrap();
        cfg.seed = seed;
        let mut w = World::new(cfg).unwrap();
        let goal = Isometry3::translation(0.0, 0.0, lift) * w.task.goal_pose(&w.world_from_target);
        let state = FrameState {
            frame_index: 0,
            time_secs: 0.0,
            world_from_tool: goal,
            holder: Holder::Hand,
            world_from_occluder: None,
            spotlight_on: false,
        };
        let (_, truth) = w.render(&state).unwrap();
        prop_assert!(!truth.points.is_empty());
        for p in &truth.points {
            let part = w.task.point_part(&p.part).unwrap();
            let body = if p.body == Body::Tool { goal } else { w.world_from_target };
            let world = body * Point3::from(part.points_m[p.index]);
            match w.camera.project(&world) {
                Some(pr) => {
                    prop_assert!((p.u_px - pr.u_px).abs() < 1e-9 && (p.v_px - pr.v_px).abs() < 1e-9);
                    prop_assert!(!p.visible || w.camera.in_image(pr.u_px, pr.v_px));
                }
                None => prop_assert!(!p.visible),
            }
        }
    }
}
