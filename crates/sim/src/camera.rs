//! The pinhole camera (eye-to-hand, OpenCV axes: x right, y down, z forward) with optional
//! plumb-bob distortion, and its intrinsics read from a ROS `camera_info` YAML document.
//!
//! Pixel convention: integer pixel coordinates are pixel *centres* (OpenCV / ROS), so pixel
//! `(0, 0)` covers `[-0.5, 0.5]^2` and the default principal point of a 640x480 image is
//! `(319.5, 239.5)`.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result, invalid};

/// Plumb-bob (Brown–Conrady) distortion coefficients `k1 k2 p1 p2 k3`, as in ROS.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct PlumbBob {
    /// Radial r^2 coefficient.
    pub k1: f64,
    /// Radial r^4 coefficient.
    pub k2: f64,
    /// Tangential coefficient p1.
    pub p1: f64,
    /// Tangential coefficient p2.
    pub p2: f64,
    /// Radial r^6 coefficient.
    pub k3: f64,
}

impl PlumbBob {
    /// Whether every coefficient is zero (no distortion).
    pub fn is_identity(&self) -> bool {
        self.k1 == 0.0 && self.k2 == 0.0 && self.p1 == 0.0 && self.p2 == 0.0 && self.k3 == 0.0
    }

    /// Distorts ideal normalised coordinates `(x, y) = (X/Z, Y/Z)`.
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        let xd = x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y;
        (xd, yd)
    }

    /// Inverts [`PlumbBob::distort`] by fixed-point iteration (20 steps, as OpenCV's
    /// `undistortPoints`); precondition: moderate distortion (|k1| r^2 well below 1).
    pub fn undistort(&self, xd: f64, yd: f64) -> (f64, f64) {
        let (mut x, mut y) = (xd, yd);
        for _ in 0..20 {
            let r2 = x * x + y * y;
            let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
            let dx = 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x);
            let dy = self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y;
            x = (xd - dx) / radial;
            y = (yd - dy) / radial;
        }
        (x, y)
    }
}

/// Camera intrinsics: image size, focal lengths and principal point in pixels, distortion.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels (pixel-centre convention).
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Plumb-bob distortion; all zero for an ideal pinhole.
    pub distortion: PlumbBob,
}

impl Default for Intrinsics {
    /// The thesis's Asus Xtion: 640x480, fx = fy = 525, centred principal point, no distortion.
    fn default() -> Self {
        Self {
            width: 640,
            height: 480,
            fx: 525.0,
            fy: 525.0,
            cx: 319.5,
            cy: 239.5,
            distortion: PlumbBob::default(),
        }
    }
}

impl Intrinsics {
    /// Validated intrinsics without distortion.
    pub fn new(width: u32, height: u32, fx: f64, fy: f64, cx: f64, cy: f64) -> Result<Self> {
        let k = Self {
            width,
            height,
            fx,
            fy,
            cx,
            cy,
            distortion: PlumbBob::default(),
        };
        k.validate()?;
        Ok(k)
    }

    /// The same intrinsics with plumb-bob distortion.
    pub fn with_distortion(mut self, distortion: PlumbBob) -> Result<Self> {
        self.distortion = distortion;
        self.validate()?;
        Ok(self)
    }

    /// Checks sizes, focal lengths and coefficients.
    pub fn validate(&self) -> Result<()> {
        if self.width < 8 || self.height < 8 || self.width > 8192 || self.height > 8192 {
            return Err(invalid(
                "camera.width/height",
                format!("{}x{} not within 8..=8192", self.width, self.height),
            ));
        }
        for (name, v) in [("camera.fx", self.fx), ("camera.fy", self.fy)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(invalid(name, format!("{v} is not a positive focal length")));
            }
        }
        for (name, v) in [("camera.cx", self.cx), ("camera.cy", self.cy)] {
            if !v.is_finite() {
                return Err(invalid(name, "not finite"));
            }
        }
        let d = self.distortion;
        if ![d.k1, d.k2, d.p1, d.p2, d.k3]
            .iter()
            .all(|c| c.is_finite() && c.abs() < 10.0)
        {
            return Err(invalid(
                "camera.distortion",
                "coefficients must be finite, |c| < 10",
            ));
        }
        Ok(())
    }

    /// Parses a ROS `camera_info` YAML document (as written by `camera_calibration`);
    /// `source_name` names it in errors. Only the `plumb_bob` (or empty) distortion model
    /// is accepted; 5 coefficients (`k1 k2 p1 p2 k3`), or 4 with `k3 = 0`.
    pub fn from_camera_info_yaml(text: &str, source_name: &str) -> Result<Self> {
        let err = |reason: String| Error::CameraInfo {
            source_name: source_name.to_owned(),
            reason,
        };
        // The file format is the dataset crate's (one parser for the project).
        let doc =
            geotask_dataset::CameraCalibration::parse(text).map_err(|e| err(e.to_string()))?;
        let m = doc.camera_matrix;
        let mut distortion = PlumbBob::default();
        {
            let model = if doc.distortion_model.is_empty() {
                "plumb_bob"
            } else {
                doc.distortion_model.as_str()
            };
            let nonzero = doc.distortion_coefficients.iter().any(|c| *c != 0.0);
            if nonzero && model != "plumb_bob" {
                return Err(err(format!(
                    "distortion_model `{model}` is not supported (plumb_bob only)"
                )));
            }
            match doc.distortion_coefficients.as_slice() {
                [] => {}
                [k1, k2, p1, p2] => {
                    distortion = PlumbBob {
                        k1: *k1,
                        k2: *k2,
                        p1: *p1,
                        p2: *p2,
                        k3: 0.0,
                    }
                }
                [k1, k2, p1, p2, k3, rest @ ..] if rest.iter().all(|c| *c == 0.0) => {
                    distortion = PlumbBob {
                        k1: *k1,
                        k2: *k2,
                        p1: *p1,
                        p2: *p2,
                        k3: *k3,
                    }
                }
                other => {
                    return Err(err(format!(
                        "distortion_coefficients: expected 4 or 5 plumb_bob values, got {}",
                        other.len()
                    )));
                }
            }
        }
        let k = Self {
            width: doc.image_width,
            height: doc.image_height,
            fx: m[0],
            fy: m[4],
            cx: m[2],
            cy: m[5],
            distortion,
        };
        k.validate().map_err(|e| err(e.to_string()))?;
        Ok(k)
    }

    /// Writes the intrinsics as a ROS `camera_info` YAML document (round-trips through
    /// [`Intrinsics::from_camera_info_yaml`]).
    pub fn to_camera_info_yaml(&self, camera_name: &str) -> String {
        let d = self.distortion;
        let (fx, fy, cx, cy) = (self.fx, self.fy, self.cx, self.cy);
        geotask_dataset::CameraCalibration {
            image_width: self.width,
            image_height: self.height,
            camera_name: camera_name.to_owned(),
            camera_matrix: [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
            distortion_model: "plumb_bob".into(),
            distortion_coefficients: vec![d.k1, d.k2, d.p1, d.p2, d.k3],
            rectification_matrix: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            projection_matrix: [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        }
        .to_yaml()
    }

    /// Image diagonal scale relative to 640x480 (used to scale pixel tolerances).
    pub fn scale_from_vga(&self) -> f64 {
        f64::from(self.width) / 640.0
    }
}

/// A pixel projection of a 3D point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Projection {
    /// Column, pixels (pixel-centre convention; distortion applied).
    pub u_px: f64,
    /// Row, pixels.
    pub v_px: f64,
    /// Depth along the optical axis, metres (positive in front of the camera).
    pub depth_m: f64,
}

/// A posed camera: intrinsics plus `world_from_camera` (OpenCV camera axes).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    /// Intrinsics.
    pub intrinsics: Intrinsics,
    /// Pose of the camera frame in the world frame.
    pub world_from_camera: Isometry3<f64>,
}

/// Points closer than this to the camera plane are not projected (metres).
pub const NEAR_PLANE_M: f64 = 0.02;

impl Camera {
    /// A camera at `eye_world` looking at `target_world`, image "up" towards `up_world`.
    pub fn look_at(
        intrinsics: Intrinsics,
        eye_world: Point3<f64>,
        target_world: Point3<f64>,
        up_world: Vector3<f64>,
    ) -> Result<Self> {
        intrinsics.validate()?;
        let forward = target_world - eye_world;
        let norm = forward.norm();
        if !(norm.is_finite() && norm > 1e-9) {
            return Err(invalid("camera.target", "target coincides with the eye"));
        }
        let z = forward / norm;
        let x = z.cross(&up_world);
        if x.norm() < 1e-9 {
            return Err(invalid(
                "camera.up",
                "up is parallel to the viewing direction",
            ));
        }
        // OpenCV axes: x = forward x up (image right), y = z x x (image down).
        let x = x.normalize();
        let y = z.cross(&x);
        let rot = nalgebra::Rotation3::from_basis_unchecked(&[x, y, z]);
        Ok(Self {
            intrinsics,
            world_from_camera: Isometry3::from_parts(
                Translation3::from(eye_world.coords),
                UnitQuaternion::from_rotation_matrix(&rot),
            ),
        })
    }

    /// Projects a world point; `None` behind the near plane. Points outside the image are
    /// still projected (check with [`Camera::in_image`]).
    pub fn project(&self, p_world: &Point3<f64>) -> Option<Projection> {
        let p = self.world_from_camera.inverse_transform_point(p_world);
        if p.z.is_nan() || p.z <= NEAR_PLANE_M {
            return None;
        }
        let (mut x, mut y) = (p.x / p.z, p.y / p.z);
        let k = &self.intrinsics;
        if !k.distortion.is_identity() {
            (x, y) = k.distortion.distort(x, y);
        }
        Some(Projection {
            u_px: k.fx * x + k.cx,
            v_px: k.fy * y + k.cy,
            depth_m: p.z,
        })
    }

    /// Whether a pixel position lies inside the image.
    pub fn in_image(&self, u_px: f64, v_px: f64) -> bool {
        let k = &self.intrinsics;
        u_px >= -0.5
            && v_px >= -0.5
            && u_px < f64::from(k.width) - 0.5
            && v_px < f64::from(k.height) - 0.5
    }

    /// The viewing ray through an (undistorted) pixel, in the world frame: origin and unit direction.
    pub fn ray(&self, u_px: f64, v_px: f64) -> (Point3<f64>, Vector3<f64>) {
        let k = &self.intrinsics;
        let (mut x, mut y) = ((u_px - k.cx) / k.fx, (v_px - k.cy) / k.fy);
        if !k.distortion.is_identity() {
            (x, y) = k.distortion.undistort(x, y);
        }
        let dir = self.world_from_camera.rotation * Vector3::new(x, y, 1.0).normalize();
        (Point3::from(self.world_from_camera.translation.vector), dir)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_info_round_trip() {
        let k = Intrinsics::default()
            .with_distortion(PlumbBob {
                k1: -0.1,
                k2: 0.02,
                p1: 0.001,
                p2: -0.002,
                k3: 0.0,
            })
            .unwrap();
        let yaml = k.to_camera_info_yaml("xtion");
        let back = Intrinsics::from_camera_info_yaml(&yaml, "<test>").unwrap();
        assert_eq!(k, back);
    }

    #[test]
    fn camera_info_rejects_bad_matrix() {
        let yaml = "image_width: 640\nimage_height: 480\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [1, 2]\n";
        let e = Intrinsics::from_camera_info_yaml(yaml, "bad.yaml").unwrap_err();
        assert!(e.to_string().contains("bad.yaml"), "{e}");
        let yaml = "image_width: 640\nimage_height: 480\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [-5, 0, 320, 0, 525, 240, 0, 0, 1]\n";
        assert!(Intrinsics::from_camera_info_yaml(yaml, "neg.yaml").is_err());
    }

    #[test]
    fn look_at_centre_projects_to_principal_point() {
        let cam = Camera::look_at(
            Intrinsics::default(),
            Point3::new(0.0, -1.0, 1.0),
            Point3::new(0.0, 0.0, 0.0),
            Vector3::z(),
        )
        .unwrap();
        let p = cam.project(&Point3::origin()).unwrap();
        assert!((p.u_px - 319.5).abs() < 1e-9 && (p.v_px - 239.5).abs() < 1e-9);
        assert!((p.depth_m - 2f64.sqrt()).abs() < 1e-9);
        // A point higher in the world appears higher (smaller v) in the image, +x to the right.
        let up = cam.project(&Point3::new(0.0, 0.0, 0.1)).unwrap();
        assert!(up.v_px < p.v_px);
        let right = cam.project(&Point3::new(0.1, 0.0, 0.0)).unwrap();
        assert!(right.u_px > p.u_px);
    }

    #[test]
    fn distortion_inverts() {
        let d = PlumbBob {
            k1: -0.2,
            k2: 0.05,
            p1: 0.001,
            p2: 0.002,
            k3: 0.0,
        };
        for &(x, y) in &[(0.3, -0.2), (-0.5, 0.4), (0.0, 0.0)] {
            let (xd, yd) = d.distort(x, y);
            let (xu, yu) = d.undistort(xd, yd);
            assert!((xu - x).abs() < 1e-6 && (yu - y).abs() < 1e-6);
        }
    }

    #[test]
    fn ray_hits_projected_point() {
        let cam = Camera::look_at(
            Intrinsics::default(),
            Point3::new(0.3, -0.8, 0.9),
            Point3::new(0.0, 0.1, 0.0),
            Vector3::z(),
        )
        .unwrap();
        let p = Point3::new(0.1, 0.05, 0.02);
        let pr = cam.project(&p).unwrap();
        let (o, d) = cam.ray(pr.u_px, pr.v_px);
        let t = (p - o).dot(&d);
        assert!(((o + d * t) - p).norm() < 1e-9);
    }
}
