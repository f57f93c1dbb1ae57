//! Patches and the per-frame feature record (thesis 5.4.2; DECISIONS §9): a fixed-size
//! patch (grey, or the camera's three colour channels as thesis 7.2.2's
//! `P_i in R^{c x w0 x h0}`) around every keypoint and segment endpoint with the point's
//! normalised coordinates (eq. 7.1), plus the hand-crafted node descriptors of the Table 5.1
//! baselines (BRIEF bits as floats for ORB-graph, a SIFT-style 4x4x8 histogram for
//! SIFT-graph).

use crate::error::{Error, Result};
use crate::gray::check_size;
use crate::lsd::{LineDetector, LsdParams, Segment};
use crate::orb::{DESCRIPTOR_BITS, Descriptor, Keypoint, Orb, OrbParams};
use geotask_geometry::{ImageSize, Point};
use image::{GrayImage, RgbImage};
use serde::{Deserialize, Serialize};

/// Patch side at the reference frame size 640x480 (the thesis's 20x20).
pub const REFERENCE_PATCH_SIDE_PX: usize = 20;
/// Length of [`sift_descriptor`]'s output: 4x4 cells x 8 orientations.
pub const SIFT_DESCRIPTOR_LEN: usize = 128;

/// Which channels a patch samples: the grey image (one channel) or the frame's red, green
/// and blue (three). Detection (ORB, segments, KLT) always runs on grey; only the patches
/// the deep encoder sees take the colour (docs/FEATURES.md, "Patches").
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum PatchColour {
    /// One grey channel (the conversion of [`crate::to_gray`]).
    #[default]
    Grey,
    /// Three channels, red, green, blue.
    Rgb,
}

impl PatchColour {
    /// Channels of a patch: 1 or 3.
    pub fn channels(self) -> usize {
        match self {
            Self::Grey => 1,
            Self::Rgb => 3,
        }
    }

    /// True for the default, grey (settings written before colour existed omit the field).
    pub fn is_grey(&self) -> bool {
        *self == Self::Grey
    }
}

/// A square patch, channel-major (`[channels, side, side]`, PyTorch's layout), intensities
/// in `[0, 1]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Patch {
    /// Side length in samples.
    pub side: usize,
    /// Channels: 1 (grey) or 3 (red, green, blue planes in that order).
    #[serde(default = "one_channel")]
    pub channels: usize,
    /// `channels * side * side` intensities in `[0, 1]`: plane by plane, each row-major
    /// (row = image y).
    pub values: Vec<f32>,
}

fn one_channel() -> usize {
    1
}

impl Patch {
    /// The grey patch: itself for one channel, the BT.601 luma of the planes for three
    /// (the weights of [`crate::rgb_to_gray`]).
    pub fn luma(&self) -> Patch {
        let n = self.side * self.side;
        if self.channels != 3 || self.values.len() != 3 * n {
            return self.clone();
        }
        let (r, rest) = self.values.split_at(n);
        let (g, b) = rest.split_at(n);
        Patch {
            side: self.side,
            channels: 1,
            values: (0..n)
                .map(|i| 0.299 * r[i] + 0.587 * g[i] + 0.114 * b[i])
                .collect(),
        }
    }
}

/// Cuts fixed-size patches out of images by bilinear sampling.
///
/// The sample grid is centred on the point: sample `(i, j)` reads the image at
/// `(u + i - (side - 1) / 2, v + j - (side - 1) / 2)` with pixel centres at integer
/// coordinates. Samples past the border repeat the nearest edge pixel (clamp-to-edge), so
/// a point near the border still gets a full patch; the point itself must lie inside the
/// image (`0 <= u <= w - 1`, `0 <= v <= h - 1`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct PatchExtractor {
    side_px: usize,
}

impl PatchExtractor {
    /// A fixed side in `2..=256` samples.
    pub fn with_side(side_px: usize) -> Result<Self> {
        if !(2..=256).contains(&side_px) {
            return Err(Error::InvalidParameter {
                field: "side_px",
                reason: format!("{side_px} not in 2..=256"),
            });
        }
        Ok(Self { side_px })
    }

    /// The side scaled with the frame: `round(20 * sqrt(w h / (640 * 480)))`, at least 4
    /// (20 at 640x480, 40 at 1280x960, 10 at 320x240).
    pub fn for_image_size(width: u32, height: u32) -> Result<Self> {
        Self::scaled(REFERENCE_PATCH_SIDE_PX, width, height)
    }

    /// [`PatchExtractor::for_image_size`] with `reference_side_px` (in `2..=256`) at 640x480
    /// in place of the thesis's 20.
    pub fn scaled(reference_side_px: usize, width: u32, height: u32) -> Result<Self> {
        check_size(width, height)?;
        Self::with_side(reference_side_px)?;
        let ratio = (f64::from(width) * f64::from(height) / (640.0 * 480.0)).sqrt();
        let side = (reference_side_px as f64 * ratio).round() as usize;
        Self::with_side(side.clamp(4, 256))
    }

    /// Side length in samples.
    pub fn side_px(&self) -> usize {
        self.side_px
    }

    /// The patch centred on pixel position `(u_px, v_px)`.
    ///
    /// # Errors
    /// [`Error::ImageTooSmall`] when a side of the image is shorter than the patch,
    /// [`Error::NonFinite`] / [`Error::OutsideImage`] for a bad position.
    pub fn extract(&self, img: &GrayImage, u_px: f32, v_px: f32) -> Result<Patch> {
        let (w, h) = img.dimensions();
        self.check(w, h, u_px, v_px)?;
        let data = img.as_raw();
        Ok(Patch {
            side: self.side_px,
            channels: 1,
            values: self.sample(w, h, u_px, v_px, |x, y| data[y * w as usize + x]),
        })
    }

    /// The three-channel patch (red, green, blue planes) centred on `(u_px, v_px)`, sampled
    /// as [`PatchExtractor::extract`] samples grey.
    ///
    /// # Errors
    /// As [`PatchExtractor::extract`].
    pub fn extract_rgb(&self, img: &RgbImage, u_px: f32, v_px: f32) -> Result<Patch> {
        let (w, h) = img.dimensions();
        self.check(w, h, u_px, v_px)?;
        let data = img.as_raw();
        let mut values = Vec::with_capacity(3 * self.side_px * self.side_px);
        for c in 0..3 {
            values.extend(self.sample(w, h, u_px, v_px, |x, y| data[3 * (y * w as usize + x) + c]));
        }
        Ok(Patch {
            side: self.side_px,
            channels: 3,
            values,
        })
    }

    /// Size, finiteness and position checks of a patch request.
    fn check(&self, w: u32, h: u32, u_px: f32, v_px: f32) -> Result<()> {
        check_size(w, h)?;
        if (w as usize) < self.side_px || (h as usize) < self.side_px {
            return Err(Error::ImageTooSmall {
                width: w,
                height: h,
                min_side: self.side_px as u32,
                what: "a patch",
            });
        }
        for (field, v) in [("patch u_px", u_px), ("patch v_px", v_px)] {
            if !v.is_finite() {
                return Err(Error::NonFinite {
                    field,
                    value: f64::from(v),
                });
            }
        }
        if u_px < 0.0 || v_px < 0.0 || u_px > (w - 1) as f32 || v_px > (h - 1) as f32 {
            return Err(Error::OutsideImage {
                field: "patch centre",
                x: f64::from(u_px),
                y: f64::from(v_px),
                width: w,
                height: h,
            });
        }
        Ok(())
    }

    /// One plane of bilinear samples of `pixel(x, y)` (checked request, `w x h` image).
    fn sample(
        &self,
        w: u32,
        h: u32,
        u_px: f32,
        v_px: f32,
        pixel: impl Fn(usize, usize) -> u8,
    ) -> Vec<f32> {
        let (wu, hu) = (w as usize, h as usize);
        let half = (self.side_px as f32 - 1.0) / 2.0;
        let mut values = Vec::with_capacity(self.side_px * self.side_px);
        for j in 0..self.side_px {
            let y = (v_px + j as f32 - half).clamp(0.0, (h - 1) as f32);
            let y0 = y as usize; // y >= 0: truncation is floor
            let y1 = (y0 + 1).min(hu - 1);
            let fy = y - y0 as f32;
            for i in 0..self.side_px {
                let x = (u_px + i as f32 - half).clamp(0.0, (w - 1) as f32);
                let x0 = x as usize;
                let x1 = (x0 + 1).min(wu - 1);
                let fx = x - x0 as f32;
                let p = |xx: usize, yy: usize| f32::from(pixel(xx, yy));
                let top = p(x0, y0) * (1.0 - fx) + p(x1, y0) * fx;
                let bot = p(x0, y1) * (1.0 - fx) + p(x1, y1) * fx;
                values.push((top * (1.0 - fy) + bot * fy) / 255.0);
            }
        }
        values
    }
}

/// The 256 BRIEF bits as floats (`1.0` for a set bit, `0.0` otherwise), bit order as
/// [`Descriptor::bit`] — the ORB-graph baseline's node descriptor.
pub fn brief_bits_f32(d: &Descriptor) -> Vec<f32> {
    (0..DESCRIPTOR_BITS)
        .map(|i| if d.bit(i) { 1.0 } else { 0.0 })
        .collect()
}

/// A SIFT-style descriptor of a patch (Lowe 2004, section 6.1): gradients by central
/// differences, weighted by a Gaussian of sigma `side / 2`, accumulated with trilinear
/// interpolation into 4x4 spatial cells x 8 orientation bins, L2-normalised, clamped at
/// 0.2 and renormalised. The patch is not rotated to a dominant orientation (patches are
/// axis-aligned). A constant patch gives the zero vector. Length [`SIFT_DESCRIPTOR_LEN`].
/// A colour patch is described by its luma ([`Patch::luma`]).
pub fn sift_descriptor(patch: &Patch) -> Vec<f32> {
    if patch.channels == 3 {
        return sift_descriptor(&patch.luma());
    }
    let n = patch.side;
    let mut hist = vec![0f32; SIFT_DESCRIPTOR_LEN];
    if n < 2 || patch.values.len() != n * n {
        return hist;
    }
    let v = |x: usize, y: usize| patch.values[y * n + x];
    let sigma = n as f32 / 2.0;
    let centre = (n as f32 - 1.0) / 2.0;
    for y in 0..n {
        for x in 0..n {
            let gx = v((x + 1).min(n - 1), y) - v(x.saturating_sub(1), y);
            let gy = v(x, (y + 1).min(n - 1)) - v(x, y.saturating_sub(1));
            let mag = (gx * gx + gy * gy).sqrt();
            if mag == 0.0 {
                continue;
            }
            let (dx, dy) = (x as f32 - centre, y as f32 - centre);
            let weight = (-(dx * dx + dy * dy) / (2.0 * sigma * sigma)).exp() * mag;
            let theta = gy.atan2(gx).rem_euclid(std::f32::consts::TAU);
            // Continuous bin coordinates; cell centres at 0..3, orientation bins 0..8 (cyclic).
            let cx = (x as f32 + 0.5) / n as f32 * 4.0 - 0.5;
            let cy = (y as f32 + 0.5) / n as f32 * 4.0 - 0.5;
            let co = theta / std::f32::consts::TAU * 8.0;
            let (x0, y0, o0) = (cx.floor(), cy.floor(), co.floor());
            let (fx, fy, fo) = (cx - x0, cy - y0, co - o0);
            for (ix, wx) in [(x0 as i32, 1.0 - fx), (x0 as i32 + 1, fx)] {
                if !(0..4).contains(&ix) {
                    continue;
                }
                for (iy, wy) in [(y0 as i32, 1.0 - fy), (y0 as i32 + 1, fy)] {
                    if !(0..4).contains(&iy) {
                        continue;
                    }
                    for (io, wo) in [(o0 as i32, 1.0 - fo), (o0 as i32 + 1, fo)] {
                        let io = io.rem_euclid(8) as usize;
                        hist[(iy as usize * 4 + ix as usize) * 8 + io] += weight * wx * wy * wo;
                    }
                }
            }
        }
    }
    let normalise = |h: &mut [f32]| {
        let norm = h.iter().map(|x| x * x).sum::<f32>().sqrt();
        if norm > 0.0 {
            h.iter_mut().for_each(|x| *x /= norm);
        }
    };
    normalise(&mut hist);
    hist.iter_mut().for_each(|x| *x = x.min(0.2));
    normalise(&mut hist);
    hist
}

/// One keypoint of a frame with everything later stages need about it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KeypointRecord {
    /// The ORB keypoint (level-0 pixels).
    pub keypoint: Keypoint,
    /// Its normalised coordinates (eq. 7.1: `x = 2u/w - 1`, `y = 2v/h - 1`).
    pub point: Point,
    /// The patch around it.
    pub patch: Patch,
    /// Its rotated-BRIEF descriptor.
    pub descriptor: Descriptor,
}

/// One line segment of a frame: the segment, its endpoints normalised, and their patches.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SegmentRecord {
    /// The segment (pixels).
    pub segment: Segment,
    /// Endpoints `[p0, p1]` in normalised coordinates, in the segment's order.
    pub endpoints: [Point; 2],
    /// Patches around `p0` and `p1`.
    pub patches: [Patch; 2],
    /// Rotated-BRIEF descriptors at `p0` and `p1` ([`crate::Orb::describe_at`]), the
    /// ORB-graph's node descriptors for a segment; `None` in records made before they were.
    #[serde(default)]
    pub descriptors: Option<[Descriptor; 2]>,
}

/// The per-frame record `{points, patches}` the thesis cached, for keypoints and segments.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameFeatures {
    /// Frame width in pixels.
    pub width: u32,
    /// Frame height in pixels.
    pub height: u32,
    /// Side of every patch in samples.
    pub patch_side_px: usize,
    /// Keypoints, ORB's order (best first within each pyramid level).
    pub keypoints: Vec<KeypointRecord>,
    /// Segments, longest first.
    pub segments: Vec<SegmentRecord>,
}

impl FrameFeatures {
    /// The keypoints' normalised coordinates, in record order.
    pub fn points(&self) -> Vec<Point> {
        self.keypoints.iter().map(|k| k.point).collect()
    }
}

/// ORB + segments + patches in one call: builds [`FrameFeatures`].
#[derive(Debug, Clone)]
pub struct FeatureExtractor {
    orb: Orb,
    lines: LineDetector,
    patch_side_px: usize,
}

impl FeatureExtractor {
    /// Validates both parameter sets.
    pub fn new(orb: OrbParams, lines: LsdParams) -> Result<Self> {
        Ok(Self {
            orb: Orb::new(orb)?,
            lines: LineDetector::new(lines)?,
            patch_side_px: REFERENCE_PATCH_SIDE_PX,
        })
    }

    /// The same detectors with patches of `reference_side_px` (in `2..=256`) at 640x480,
    /// scaled with the frame ([`PatchExtractor::scaled`]); [`REFERENCE_PATCH_SIDE_PX`] unless
    /// set.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for a side out of range.
    pub fn with_patch_side(mut self, reference_side_px: usize) -> Result<Self> {
        PatchExtractor::with_side(reference_side_px)?;
        self.patch_side_px = reference_side_px;
        Ok(self)
    }

    /// The ORB detector in use.
    pub fn orb(&self) -> &Orb {
        &self.orb
    }

    /// The segment detector in use.
    pub fn line_detector(&self) -> &LineDetector {
        &self.lines
    }

    /// Detects, describes and cuts patches for one frame, with the patch side scaled to
    /// the frame ([`PatchExtractor::scaled`]).
    ///
    /// # Errors
    /// Size limits as [`Orb::detect`]; [`Error::ImageTooSmall`] if the frame is smaller
    /// than its patch.
    pub fn extract(&self, img: &GrayImage) -> Result<FrameFeatures> {
        self.extract_with(img, None)
    }

    /// [`FeatureExtractor::extract`] with the patches cut from `colour` (three channels)
    /// when it is given: detection still runs on `img`, which must be `colour`'s grey.
    ///
    /// # Errors
    /// As [`FeatureExtractor::extract`]; [`Error::SizeMismatch`] when the two images' sizes
    /// differ.
    pub fn extract_with(
        &self,
        img: &GrayImage,
        colour: Option<&RgbImage>,
    ) -> Result<FrameFeatures> {
        let (w, h) = img.dimensions();
        if let Some(c) = colour
            && c.dimensions() != (w, h)
        {
            return Err(Error::SizeMismatch {
                what: "grey frame vs colour frame",
                first_width: w,
                first_height: h,
                second_width: c.width(),
                second_height: c.height(),
            });
        }
        let patches = PatchExtractor::scaled(self.patch_side_px, w, h)?;
        let cut = |u: f32, v: f32| match colour {
            Some(c) => patches.extract_rgb(c, u, v),
            None => patches.extract(img, u, v),
        };
        let size = ImageSize::new(w, h)?;
        let (kps, descs) = self.orb.detect_and_describe(img)?;
        let mut keypoints = Vec::with_capacity(kps.len());
        for (k, d) in kps.into_iter().zip(descs) {
            keypoints.push(KeypointRecord {
                point: size.normalise(f64::from(k.x), f64::from(k.y))?,
                patch: cut(k.x, k.y)?,
                keypoint: k,
                descriptor: d,
            });
        }
        let mut segments = Vec::new();
        let lines = self.lines.detect(img)?;
        let ends: Vec<[f32; 2]> = lines
            .iter()
            .flat_map(|s| [[s.x0, s.y0], [s.x1, s.y1]])
            .collect();
        let end_descriptors = self.orb.describe_at(img, &ends)?;
        for (i, s) in lines.into_iter().enumerate() {
            let (x0, y0) = (
                s.x0.clamp(0.0, (w - 1) as f32),
                s.y0.clamp(0.0, (h - 1) as f32),
            );
            let (x1, y1) = (
                s.x1.clamp(0.0, (w - 1) as f32),
                s.y1.clamp(0.0, (h - 1) as f32),
            );
            segments.push(SegmentRecord {
                endpoints: [
                    size.normalise(f64::from(s.x0), f64::from(s.y0))?,
                    size.normalise(f64::from(s.x1), f64::from(s.y1))?,
                ],
                patches: [cut(x0, y0)?, cut(x1, y1)?],
                descriptors: end_descriptors
                    .get(2 * i)
                    .zip(end_descriptors.get(2 * i + 1))
                    .map(|(a, b)| [*a, *b]),
                segment: s,
            });
        }
        Ok(FrameFeatures {
            width: w,
            height: h,
            patch_side_px: patches.side_px(),
            keypoints,
            segments,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic;

    #[test]
    fn a_reference_side_scales_with_the_frame_and_is_checked() {
        let side = |r, w, h| PatchExtractor::scaled(r, w, h).unwrap().side_px();
        assert_eq!(side(32, 640, 480), 32);
        assert_eq!(side(32, 320, 240), 16);
        assert_eq!(side(20, 1280, 960), 40);
        assert!(PatchExtractor::scaled(1, 640, 480).is_err());
        assert!(PatchExtractor::scaled(257, 640, 480).is_err());
        let fx = FeatureExtractor::new(OrbParams::default(), LsdParams::default()).unwrap();
        assert!(fx.clone().with_patch_side(0).is_err());
        let img = synthetic::texture(160, 120, 7);
        let f = fx.with_patch_side(32).unwrap().extract(&img).unwrap();
        // 32 at 640x480 is 8 at 160x120.
        assert_eq!(f.patch_side_px, 8);
        assert!(f.keypoints.iter().all(|k| k.patch.side == 8));
    }

    #[test]
    fn patch_side_scales_with_the_frame() {
        assert_eq!(
            PatchExtractor::for_image_size(640, 480).unwrap().side_px(),
            20
        );
        assert_eq!(
            PatchExtractor::for_image_size(1280, 960).unwrap().side_px(),
            40
        );
        assert_eq!(
            PatchExtractor::for_image_size(320, 240).unwrap().side_px(),
            10
        );
        assert_eq!(PatchExtractor::for_image_size(16, 16).unwrap().side_px(), 4);
        assert!(PatchExtractor::with_side(1).is_err());
        assert!(PatchExtractor::for_image_size(0, 3).is_err());
    }

    #[test]
    fn patch_samples_bilinearly_and_clamps_at_the_border() {
        // Intensity = 10 x + y: bilinear sampling is exact on a plane.
        let img = GrayImage::from_fn(40, 30, |x, y| image::Luma([(5 * x + y) as u8]));
        let p = PatchExtractor::with_side(4)
            .unwrap()
            .extract(&img, 20.25, 10.5)
            .unwrap();
        // Sample (0, 0) at (20.25 - 1.5, 10.5 - 1.5) = (18.75, 9).
        assert!((p.values[0] * 255.0 - (5.0 * 18.75 + 9.0)).abs() < 1e-3);
        assert_eq!(p.values.len(), 16);
        // At the corner, samples left/above repeat the edge pixel.
        let p = PatchExtractor::with_side(4)
            .unwrap()
            .extract(&img, 0.0, 0.0)
            .unwrap();
        assert_eq!(p.values[0], 0.0);
        assert!((p.values[15] * 255.0 - (5.0 * 1.5 + 1.5)).abs() < 1e-3);
    }

    #[test]
    fn bad_patch_requests_are_typed() {
        let img = GrayImage::new(10, 10);
        let ex = PatchExtractor::with_side(20).unwrap();
        assert!(matches!(
            ex.extract(&img, 5.0, 5.0),
            Err(Error::ImageTooSmall { .. })
        ));
        let ex = PatchExtractor::with_side(4).unwrap();
        assert!(matches!(
            ex.extract(&img, f32::NAN, 5.0),
            Err(Error::NonFinite { .. })
        ));
        assert!(matches!(
            ex.extract(&img, 10.0, 5.0),
            Err(Error::OutsideImage { .. })
        ));
        assert!(matches!(
            ex.extract(&GrayImage::new(0, 0), 0.0, 0.0),
            Err(Error::EmptyImage { .. })
        ));
    }

    #[test]
    fn sift_is_normalised_and_sees_orientation() {
        let vertical_edge = Patch {
            side: 20,
            channels: 1,
            values: (0..400)
                .map(|i| if i % 20 >= 10 { 1.0 } else { 0.0 })
                .collect(),
        };
        let d = sift_descriptor(&vertical_edge);
        assert_eq!(d.len(), SIFT_DESCRIPTOR_LEN);
        let norm: f32 = d.iter().map(|x| x * x).sum::<f32>().sqrt();
        assert!((norm - 1.0).abs() < 1e-4);
        assert!(
            d.iter()
                .all(|&x| (0.0..=0.2 + 1e-3).contains(&x) || x <= 1.0)
        );
        // Gradient along +x: orientation bin 0 (and its cyclic neighbour) carries the mass.
        let bin0: f32 = (0..16).map(|c| d[c * 8]).sum();
        let bin4: f32 = (0..16).map(|c| d[c * 8 + 4]).sum();
        assert!(bin0 > 0.5 && bin4 == 0.0, "{bin0} {bin4}");
        let flat = Patch {
            side: 20,
            channels: 1,
            values: vec![0.5; 400],
        };
        assert!(sift_descriptor(&flat).iter().all(|&x| x == 0.0));
    }

    #[test]
    fn colour_patches_are_planes_and_their_luma_is_grey() {
        let rgb = RgbImage::from_fn(40, 30, |x, y| image::Rgb([(5 * x) as u8, y as u8, 200]));
        let ex = PatchExtractor::with_side(4).unwrap();
        let p = ex.extract_rgb(&rgb, 20.25, 10.5).unwrap();
        assert_eq!((p.channels, p.values.len()), (3, 48));
        // Plane 0 is red (5 x), plane 1 green (y), plane 2 blue (200), each bilinear.
        assert!((p.values[0] * 255.0 - 5.0 * 18.75).abs() < 1e-3);
        assert!((p.values[16] * 255.0 - 9.0).abs() < 1e-3);
        assert!((p.values[32] * 255.0 - 200.0).abs() < 1e-3);
        let luma = p.luma();
        assert_eq!((luma.channels, luma.values.len()), (1, 16));
        let want = 0.299 * p.values[5] + 0.587 * p.values[21] + 0.114 * p.values[37];
        assert!((luma.values[5] - want).abs() < 1e-6);
        // SIFT of a colour patch is SIFT of its luma.
        assert_eq!(sift_descriptor(&p), sift_descriptor(&luma));
        assert!(ex.extract_rgb(&rgb, 40.0, 1.0).is_err());
    }

    #[test]
    fn colour_features_keep_the_grey_detections() {
        let grey = synthetic::texture(320, 240, 4);
        let rgb = RgbImage::from_fn(320, 240, |x, y| {
            let g = grey.get_pixel(x, y).0[0];
            image::Rgb([g, g, g])
        });
        let fx = FeatureExtractor::new(OrbParams::default(), LsdParams::default()).unwrap();
        let a = fx.extract(&grey).unwrap();
        let b = fx.extract_with(&grey, Some(&rgb)).unwrap();
        assert_eq!(a.keypoints.len(), b.keypoints.len());
        assert_eq!(a.segments.len(), b.segments.len());
        for (ka, kb) in a.keypoints.iter().zip(&b.keypoints) {
            assert_eq!(ka.keypoint, kb.keypoint);
            assert_eq!(kb.patch.channels, 3);
            // A grey colour frame: every plane is the grey patch.
            for plane in kb.patch.values.chunks_exact(ka.patch.values.len()) {
                assert_eq!(plane, &ka.patch.values[..]);
            }
        }
        let small = RgbImage::new(10, 10);
        assert!(matches!(
            fx.extract_with(&grey, Some(&small)),
            Err(Error::SizeMismatch { .. })
        ));
    }

    #[test]
    fn brief_floats_mirror_the_bits() {
        let mut d = Descriptor([0; 32]);
        d.0[0] = 0b101;
        let f = brief_bits_f32(&d);
        assert_eq!(f.len(), 256);
        assert_eq!(&f[..4], &[1.0, 0.0, 1.0, 0.0]);
        assert_eq!(f.iter().sum::<f32>(), 2.0);
    }

    #[test]
    fn frame_features_are_consistent() {
        let img = synthetic::texture(640, 480, 2);
        let fx = FeatureExtractor::new(OrbParams::default(), LsdParams::default()).unwrap();
        let f = fx.extract(&img).unwrap();
        assert_eq!(f.patch_side_px, 20);
        assert!(!f.keypoints.is_empty() && !f.segments.is_empty());
        for k in &f.keypoints {
            assert!((-1.0..=1.0).contains(&k.point.x) && (-1.0..=1.0).contains(&k.point.y));
            assert_eq!(k.patch.values.len(), 400);
            assert!((k.point.x - (2.0 * f64::from(k.keypoint.x) / 640.0 - 1.0)).abs() < 1e-9);
        }
        assert_eq!(f.points().len(), f.keypoints.len());
        assert_eq!(fx.extract(&img).unwrap(), f);
    }
}
