//! The software rasteriser: textured triangles into a 2x2-supersampled colour + inverse-depth
//! buffer, per-vertex Lambert lighting (ambient + directional + optional spotlight),
//! perspective-correct texture coordinates and light, a box-filter resolve with exposure,
//! tint, plumb-bob distortion (by a precomputed remap) and Gaussian sensor noise.
//!
//! Design for speed (target: a 640x480 hammering frame in < 10 ms on one core): triangles
//! are transformed, lit, culled, clipped and set up once per frame; the frame is drawn in
//! bands of 16 supersample rows that are cleared, drawn and (without distortion)
//! resolved while in cache; with [`Renderer::render_probed`] (what the world uses) the depth
//! buffer is one band too, and the ground truth's visibility questions are answered band by
//! band; scanline half-space rasterisation (per row, the span covered by a
//! triangle is solved from its three edge functions, so the inner loop tests nothing but
//! depth); `1/z` as the depth value (linear in screen space); texture coordinates and light
//! exact at the ends of 32-sample sub-spans and stepped in 16.16 fixed point in
//! between (each sub-span's set-up issued before the previous one's shading, which runs
//! out of line with its values in registers); textures precomputed and sampled nearest with
//! power-of-two wrap; shading in 8-bit fixed point; a resolve whose box filter, gain and
//! clamp are vectorised around the scalar noise stream; no allocation per pixel or triangle
//! (buffers are reused across frames).

use nalgebra::{Isometry3, Matrix3, Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::camera::{Camera, Intrinsics};
use crate::error::{Result, invalid};
use crate::mesh::Mesh;
use crate::texture::Texture;

/// A spotlight (the thesis's illumination-change variation, 5.5).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Spotlight {
    /// Position, world frame, metres.
    pub position_world: [f64; 3],
    /// Unit direction the light points in, world frame.
    pub direction_world: [f64; 3],
    /// Half-angle of full intensity, radians.
    pub inner_rad: f64,
    /// Half-angle beyond which there is no light, radians (> `inner_rad`).
    pub outer_rad: f64,
    /// Intensity at 1 m on a surface facing the light.
    pub intensity: f64,
}

/// Scene lighting. Light values are clamped to `[0, 1]` per vertex; `exposure` and `tint`
/// are applied in the resolve.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Lighting {
    /// Ambient term.
    pub ambient: f64,
    /// Direction the sunlight travels, world frame (need not be unit).
    pub sun_direction_world: [f64; 3],
    /// Directional intensity.
    pub sun_intensity: f64,
    /// Optional spotlight.
    pub spotlight: Option<Spotlight>,
    /// Per-channel gain (white balance), each in `(0, 4]`.
    pub tint: [f64; 3],
    /// Overall gain in `(0, 4]`.
    pub exposure: f64,
}

impl Default for Lighting {
    /// Ambient 0.35, sun from above-left-front at 0.65, neutral white, exposure 1.15.
    fn default() -> Self {
        Self {
            ambient: 0.35,
            sun_direction_world: [0.35, 0.45, -1.0],
            sun_intensity: 0.65,
            spotlight: None,
            tint: [1.0, 1.0, 1.0],
            exposure: 1.15,
        }
    }
}

impl Lighting {
    /// Checks every term is finite and in range.
    pub fn validate(&self) -> Result<()> {
        let ok = |v: f64, lo: f64, hi: f64| v.is_finite() && v >= lo && v <= hi;
        if !ok(self.ambient, 0.0, 2.0) || !ok(self.sun_intensity, 0.0, 4.0) {
            return Err(invalid(
                "lighting.ambient/sun_intensity",
                "must be finite, within [0, 2] / [0, 4]",
            ));
        }
        if !self.sun_direction_world.iter().all(|v| v.is_finite())
            || Vector3::from(self.sun_direction_world).norm() < 1e-9
        {
            return Err(invalid(
                "lighting.sun_direction_world",
                "must be a finite non-zero vector",
            ));
        }
        if !self.tint.iter().all(|&t| ok(t, 1e-3, 4.0)) || !ok(self.exposure, 1e-3, 4.0) {
            return Err(invalid(
                "lighting.tint/exposure",
                "gains must be within (0, 4]",
            ));
        }
        if let Some(s) = &self.spotlight
            && (!(ok(s.inner_rad, 0.0, 1.5)
                && ok(s.outer_rad, s.inner_rad + 1e-6, 1.56)
                && ok(s.intensity, 0.0, 100.0))
                || Vector3::from(s.direction_world).norm() < 1e-9
                || !s.position_world.iter().all(|v| v.is_finite()))
        {
            return Err(invalid(
                "lighting.spotlight",
                "angles 0 <= inner < outer < pi/2, intensity in [0, 100]",
            ));
        }
        Ok(())
    }
}

/// Sensor noise and supersampling settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RenderSettings {
    /// Standard deviation of the additive Gaussian sensor noise, in 8-bit digital numbers
    /// (default 2.0; 0 disables it).
    pub noise_sigma_dn: f64,
    /// Background colour where nothing is drawn.
    pub background: [u8; 3],
}

impl Default for RenderSettings {
    fn default() -> Self {
        Self {
            noise_sigma_dn: 2.0,
            background: [40, 40, 44],
        }
    }
}

/// One mesh to draw, with its texture and pose.
#[derive(Debug, Clone, Copy)]
pub struct DrawItem<'a> {
    /// The mesh (object frame).
    pub mesh: &'a Mesh,
    /// Its texture.
    pub texture: &'a Texture,
    /// Pose of the object frame in the world.
    pub world_from_object: Isometry3<f64>,
    /// Draw back faces too (thin sheets such as cloth), lit on both sides.
    pub double_sided: bool,
}

/// An 8-bit RGB image, row-major, no padding.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RgbFrame {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width * height * 3` bytes.
    pub rgb: Vec<u8>,
}

impl RgbFrame {
    /// The frame as an `image` crate buffer.
    pub fn to_image(&self) -> image::RgbImage {
        image::RgbImage::from_raw(self.width, self.height, self.rgb.clone())
            .unwrap_or_else(|| image::RgbImage::new(self.width, self.height))
    }

    /// Grey value (mean of the channels) at a pixel; 0 outside.
    pub fn luma(&self, x: u32, y: u32) -> u8 {
        if x >= self.width || y >= self.height {
            return 0;
        }
        let i = ((y * self.width + x) * 3) as usize;
        ((u16::from(self.rgb[i]) + u16::from(self.rgb[i + 1]) + u16::from(self.rgb[i + 2])) / 3)
            as u8
    }
}

/// Supersampling factor per axis (2x2).
pub const SUPERSAMPLE: u32 = 2;

#[derive(Clone, Copy, Default)]
struct ClipVertex {
    p: [f32; 3],
    uv: [f32; 2],
    light: f32,
}

/// The rasteriser and its buffers (reused from frame to frame).
#[derive(Debug, Clone)]
pub struct Renderer {
    intrinsics: Intrinsics,
    settings: RenderSettings,
    width_ss: usize,
    height_ss: usize,
    color: Vec<u32>,
    /// `1/z` (0 where nothing is drawn): the whole frame's after [`Renderer::render`] (for
    /// [`Renderer::is_visible`]), one band's after [`Renderer::render_probed`].
    inv_depth: Vec<f32>,
    /// Whether `inv_depth` holds the whole last frame.
    full_depth: bool,
    /// Gaussian noise, 1/16 DN (all zero without noise).
    noise_table: Box<[i16; NOISE_TABLE]>,
    /// For each output pixel with distortion, the supersampled base index (or `u32::MAX`).
    distortion_map: Option<Vec<u32>>,
    scratch: Vec<ClipVertex>,
    resolve: ResolveScratch,
    tris: Vec<TriSetup>,
    /// Per band of `BAND_ROWS` supersample rows, the indices of the triangles it overlaps.
    bins: Vec<Vec<u32>>,
}

impl std::fmt::Debug for ClipVertex {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "ClipVertex({:?})", self.p)
    }
}

impl Renderer {
    /// A renderer for images of the given intrinsics.
    pub fn new(intrinsics: Intrinsics, settings: RenderSettings) -> Result<Self> {
        intrinsics.validate()?;
        if !(settings.noise_sigma_dn.is_finite() && (0.0..=64.0).contains(&settings.noise_sigma_dn))
        {
            return Err(invalid("render.noise_sigma_dn", "must be within [0, 64]"));
        }
        let width_ss = (intrinsics.width * SUPERSAMPLE) as usize;
        let height_ss = (intrinsics.height * SUPERSAMPLE) as usize;
        // Gaussian table from a fixed seed (Box–Muller); frames index it by their own seed.
        let mut rng = ChaCha8Rng::seed_from_u64(0x006e_6f69_7365);
        let mut noise_table = Box::new([0i16; NOISE_TABLE]);
        for n in noise_table.iter_mut() {
            *n = {
                let u1: f64 = rng.random_range(1e-12..1.0);
                let u2: f64 = rng.random();
                let g = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
                // Fixed point, 1/16 DN.
                (g * settings.noise_sigma_dn * 16.0)
                    .round()
                    .clamp(-32000.0, 32000.0) as i16
            };
        }
        let distortion_map = (!intrinsics.distortion.is_identity()).then(|| {
            let k = &intrinsics;
            let mut map = Vec::with_capacity((k.width * k.height) as usize);
            for v in 0..k.height {
                for u in 0..k.width {
                    let xd = (f64::from(u) - k.cx) / k.fx;
                    let yd = (f64::from(v) - k.cy) / k.fy;
                    let (x, y) = k.distortion.undistort(xd, yd);
                    // Undistorted pixel, then the top-left sample of its 2x2 block.
                    let (uu, vv) = (k.fx * x + k.cx, k.fy * y + k.cy);
                    let (bx, by) = ((uu + 0.25) * 2.0, (vv + 0.25) * 2.0);
                    let (bx, by) = (bx.round(), by.round());
                    if bx >= 0.0
                        && by >= 0.0
                        && (bx as usize) + 1 < width_ss
                        && (by as usize) + 1 < height_ss
                    {
                        map.push((by as usize * width_ss + bx as usize) as u32);
                    } else {
                        map.push(u32::MAX);
                    }
                }
            }
            map
        });
        Ok(Self {
            intrinsics,
            settings,
            width_ss,
            height_ss,
            color: vec![
                0;
                width_ss
                    * if distortion_map.is_some() {
                        height_ss
                    } else {
                        BAND_ROWS.min(height_ss)
                    }
            ],
            // (Zeroed pages cost nothing until a full-depth `render` touches them.)
            inv_depth: vec![0.0; width_ss * height_ss],
            full_depth: true,
            noise_table,
            distortion_map,
            scratch: Vec::new(),
            resolve: ResolveScratch::default(),
            tris: Vec::new(),
            bins: Vec::new(),
        })
    }

    /// The intrinsics this renderer draws for.
    pub fn intrinsics(&self) -> &Intrinsics {
        &self.intrinsics
    }

    /// Draws the items seen by `camera` under `lighting`, resolves and adds noise drawn from
    /// `noise_seed` (same inputs, same bytes), and keeps the frame's depth for
    /// [`Renderer::is_visible`].
    pub fn render(
        &mut self,
        camera: &Camera,
        lighting: &Lighting,
        items: &[DrawItem<'_>],
        noise_seed: u64,
    ) -> Result<RgbFrame> {
        self.draw(camera, lighting, items, noise_seed, None)
            .map(|(frame, _)| frame)
    }

    /// [`Renderer::render`] (the same bytes) that also answers, for each of `probes`, what
    /// [`Renderer::is_visible`] with `tolerance_m` would answer after it, but keeps only one
    /// band of the depth buffer: each band's depth is cleared, drawn and read in cache,
    /// instead of a whole-frame buffer (5 MB at 640x480) being written out to memory and read
    /// back (about 5% of a 640x480 frame). Afterwards `is_visible` answers `false` until the
    /// next `render`.
    pub fn render_probed(
        &mut self,
        camera: &Camera,
        lighting: &Lighting,
        items: &[DrawItem<'_>],
        noise_seed: u64,
        probes: &[Point3<f64>],
        tolerance_m: f64,
    ) -> Result<(RgbFrame, Vec<bool>)> {
        self.draw(
            camera,
            lighting,
            items,
            noise_seed,
            Some((probes, tolerance_m)),
        )
    }

    /// `render` (`probes` `None`: whole-frame depth) or `render_probed`.
    fn draw(
        &mut self,
        camera: &Camera,
        lighting: &Lighting,
        items: &[DrawItem<'_>],
        noise_seed: u64,
        probes: Option<(&[Point3<f64>], f64)>,
    ) -> Result<(RgbFrame, Vec<bool>)> {
        lighting.validate()?;
        if camera.intrinsics != self.intrinsics {
            return Err(invalid(
                "camera.intrinsics",
                "differ from the renderer's; make a renderer for them",
            ));
        }
        let camera_from_world = camera.world_from_camera.inverse();
        let mut tris = std::mem::take(&mut self.tris);
        tris.clear();
        for (index, item) in items.iter().enumerate() {
            self.set_up(&camera_from_world, lighting, item, index as u32, &mut tris);
        }
        let views: Vec<TextureView<'_>> =
            items.iter().map(|i| TextureView::of(i.texture)).collect();
        let bg = self.settings.background;
        let bg = (u32::from(bg[0]) << 16) | (u32::from(bg[1]) << 8) | u32::from(bg[2]);
        let (w, h) = (
            self.intrinsics.width as usize,
            self.intrinsics.height as usize,
        );
        let mut rgb = vec![0u8; w * h * 3];
        let mut noise = Noise {
            state: noise_seed ^ 0x9E37_79B9_7F4A_7C15,
            table: &self.noise_table,
        };
        let gain = gains(lighting);
        // Band by band (BAND_ROWS supersample rows): clear, draw every triangle's rows in the
        // band, and (without distortion) resolve it while it is still in cache.
        let ws = self.width_ss;
        let banded = self.distortion_map.is_none();
        // Each band's triangles, in draw order (so the same bytes as testing every triangle
        // against every band, without the bands x triangles tests).
        let bands = self.height_ss.div_ceil(BAND_ROWS);
        let mut bins = std::mem::take(&mut self.bins);
        bins.resize_with(bands, Vec::new);
        for bin in &mut bins {
            bin.clear();
        }
        for (i, t) in tris.iter().enumerate() {
            let first = t.y0 as usize / BAND_ROWS;
            let last = (t.y1 as usize / BAND_ROWS).min(bands.saturating_sub(1));
            for bin in bins.iter_mut().take(last + 1).skip(first) {
                bin.push(i as u32);
            }
        }
        let hs = self.height_ss;
        self.full_depth = probes.is_none();
        self.inv_depth.resize(
            if self.full_depth {
                ws * hs
            } else {
                BAND_ROWS.min(hs) * ws
            },
            0.0,
        );
        let (probes, tolerance_m) = probes.unwrap_or((&[], 0.0));
        let sites: Vec<Option<ProbeSite>> =
            probes.iter().map(|p| self.probe_site(camera, p)).collect();
        let mut seen = vec![false; probes.len()];
        let mut lo = 0;
        while lo < self.height_ss {
            let hi = (lo + BAND_ROWS).min(self.height_ss);
            // Without distortion the colour buffer is one band, reused (so always cached).
            let band = if banded {
                0..(hi - lo) * ws
            } else {
                lo * ws..hi * ws
            };
            let color = &mut self.color[band];
            color.fill(bg);
            let depth = if self.full_depth {
                &mut self.inv_depth[lo * ws..hi * ws]
            } else {
                &mut self.inv_depth[..(hi - lo) * ws]
            };
            depth.fill(0.0);
            for t in bins[lo / BAND_ROWS].iter().map(|&i| &tris[i as usize]) {
                if t.y1 as usize >= lo && (t.y0 as usize) < hi {
                    Self::raster_rows(color, depth, ws, t, &views[t.item as usize], lo, hi);
                }
            }
            // The band's depth is final: answer the probes whose neighbourhood reaches into it.
            for (site, seen) in sites.iter().zip(&mut seen) {
                if let Some(site) = site
                    && !*seen
                {
                    *seen = site.seen_in(depth, lo, hi, ws, hs, tolerance_m);
                }
            }
            if banded {
                let out = &mut rgb[lo / 2 * w * 3..hi / 2 * w * 3];
                resolve_rows(color, ws, out, &mut noise, gain, &mut self.resolve);
            }
            lo = hi;
        }
        if let Some(map) = &self.distortion_map {
            resolve_remapped(&self.color, ws, map, bg, &mut rgb, &mut noise, gain);
        }
        self.tris = tris;
        self.bins = bins;
        Ok((
            RgbFrame {
                width: w as u32,
                height: h as u32,
                rgb,
            },
            seen,
        ))
    }

    /// Transforms, lights, culls and clips an item's triangles and appends their set-ups.
    fn set_up(
        &mut self,
        camera_from_world: &Isometry3<f64>,
        lighting: &Lighting,
        item: &DrawItem<'_>,
        index: u32,
        tris: &mut Vec<TriSetup>,
    ) {
        let camera_from_object = camera_from_world * item.world_from_object;
        let rot: Matrix3<f32> = camera_from_object
            .rotation
            .to_rotation_matrix()
            .matrix()
            .cast::<f32>();
        let tr: Vector3<f32> = camera_from_object.translation.vector.cast::<f32>();
        // Lights in the object frame, so per-vertex lighting needs no normal transform.
        let object_from_world = item.world_from_object.inverse();
        let sun = -(object_from_world.rotation
            * Vector3::from(lighting.sun_direction_world).normalize())
        .cast::<f32>();
        let spot = lighting.spotlight.map(|s| {
            let pos = (object_from_world * Point3::from(s.position_world))
                .coords
                .cast::<f32>();
            let dir = (object_from_world.rotation * Vector3::from(s.direction_world).normalize())
                .cast::<f32>();
            (
                pos,
                dir,
                s.inner_rad.cos() as f32,
                s.outer_rad.cos() as f32,
                s.intensity as f32,
            )
        });
        let ambient = lighting.ambient as f32;
        let sun_i = lighting.sun_intensity as f32;
        let two_sided = item.double_sided;
        let mesh = item.mesh;
        let mut verts = std::mem::take(&mut self.scratch);
        verts.clear();
        verts.extend(mesh.positions.iter().zip(&mesh.normals).zip(&mesh.uvs).map(
            |((p, n), uv)| {
                let po = Vector3::new(p[0], p[1], p[2]);
                let no = Vector3::new(n[0], n[1], n[2]);
                let pc = rot * po + tr;
                let lam = |d: f32| if two_sided { d.abs() } else { d.max(0.0) };
                let mut l = ambient + sun_i * lam(no.dot(&sun));
                if let Some((sp, sd, cin, cout, si)) = spot {
                    let to_light = sp - po;
                    let d2 = to_light.norm_squared().max(1e-6);
                    let dl = to_light / d2.sqrt();
                    let c = -dl.dot(&sd);
                    if c > cout {
                        let t = ((c - cout) / (cin - cout).max(1e-6)).clamp(0.0, 1.0);
                        l += si * t * t * (3.0 - 2.0 * t) * lam(no.dot(&dl)) / d2.max(0.25);
                    }
                }
                ClipVertex {
                    p: [pc.x, pc.y, pc.z],
                    uv: *uv,
                    light: l.min(1.0),
                }
            },
        ));
        let k = self.intrinsics;
        let proj = Projector {
            fx: (k.fx * f64::from(SUPERSAMPLE)) as f32,
            fy: (k.fy * f64::from(SUPERSAMPLE)) as f32,
            cx: ((k.cx + 0.5) * f64::from(SUPERSAMPLE)) as f32,
            cy: ((k.cy + 0.5) * f64::from(SUPERSAMPLE)) as f32,
        };
        let (w, h) = (self.width_ss as f32, self.height_ss as f32);
        let near = crate::camera::NEAR_PLANE_M as f32;
        for t in &mesh.triangles {
            let tri = [
                verts[t[0] as usize],
                verts[t[1] as usize],
                verts[t[2] as usize],
            ];
            let (a, b, c) = (tri[0].p, tri[1].p, tri[2].p);
            if !two_sided {
                // Camera-space back-face test: outward normal must point towards the camera.
                let e1 = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
                let e2 = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
                let n = [
                    e1[1] * e2[2] - e1[2] * e2[1],
                    e1[2] * e2[0] - e1[0] * e2[2],
                    e1[0] * e2[1] - e1[1] * e2[0],
                ];
                if n[0] * a[0] + n[1] * a[1] + n[2] * a[2] >= 0.0 {
                    continue;
                }
            }
            let behind = tri.iter().filter(|v| v.p[2] <= near).count();
            match behind {
                0 => tris.extend(TriSetup::new(&proj, w, h, index, &tri)),
                3 => {}
                _ => {
                    // Clip against the near plane (Sutherland–Hodgman, one plane), fan out.
                    let mut poly = [ClipVertex::default(); 4];
                    let mut n = 0;
                    for i in 0..3 {
                        let (p, q) = (tri[i], tri[(i + 1) % 3]);
                        let (pin, qin) = (p.p[2] > near, q.p[2] > near);
                        if pin {
                            poly[n] = p;
                            n += 1;
                        }
                        if pin != qin {
                            let s = (near - p.p[2]) / (q.p[2] - p.p[2]);
                            let lerp = |x: f32, y: f32| x + (y - x) * s;
                            poly[n] = ClipVertex {
                                p: [lerp(p.p[0], q.p[0]), lerp(p.p[1], q.p[1]), near],
                                uv: [lerp(p.uv[0], q.uv[0]), lerp(p.uv[1], q.uv[1])],
                                light: lerp(p.light, q.light),
                            };
                            n += 1;
                        }
                    }
                    for i in 1..n.saturating_sub(1) {
                        tris.extend(TriSetup::new(
                            &proj,
                            w,
                            h,
                            index,
                            &[poly[0], poly[i], poly[i + 1]],
                        ));
                    }
                }
            }
        }
        self.scratch = verts;
    }

    /// Draws the rows `lo..hi` (supersample rows) of a set-up triangle into `color` and
    /// `depth` (the band's rows, from row `lo`, `ws` samples wide).
    fn raster_rows(
        color: &mut [u32],
        depth: &mut [f32],
        ws: usize,
        t: &TriSetup,
        tex: &TextureView<'_>,
        lo: usize,
        hi: usize,
    ) {
        let w = ws as f32;
        let y_start = (t.y0 as usize).max(lo);
        let y_end = (t.y1 as usize).min(hi - 1);
        for y in y_start..=y_end {
            let yc = y as f32 + 0.5;
            let (mut lo_x, mut hi_x) = (t.min_x.max(0.0), t.max_x.min(w));
            let mut empty = false;
            for &[xa, ya, dxe, dye] in &t.edges {
                // E(x) = dxe * (yc - ya) - dye * (x - xa) >= 0.
                let b = dxe * (yc - ya);
                if dye.abs() < 1e-12 {
                    if b < 0.0 {
                        empty = true;
                    }
                } else {
                    let xz = xa + b / dye;
                    if dye > 0.0 {
                        hi_x = hi_x.min(xz)
                    } else {
                        lo_x = lo_x.max(xz)
                    }
                }
            }
            if empty {
                continue;
            }
            let xs = (lo_x - 0.5).ceil().max(0.0) as usize;
            let xe_f = (hi_x - 0.5).floor().min(w - 1.0);
            if xe_f < xs as f32 {
                continue;
            }
            let xe = xe_f as usize;
            let (fx, fy) = (xs as f32 + 0.5 - t.x_ref, yc - t.y_ref);
            let at = |k: usize| t.attrs[k][0] + t.attrs[k][1] * fx + t.attrs[k][2] * fy;
            let span = Span {
                x0: xs,
                x1: xe,
                at: [at(0), at(1), at(2), at(3)],
                d: [t.attrs[0][1], t.attrs[1][1], t.attrs[2][1], t.attrs[3][1]],
            };
            let row = (y - lo) * ws;
            span.fill(
                tex,
                &mut color[row + xs..=row + xe],
                &mut depth[row + xs..=row + xe],
            );
        }
    }

    /// Whether a world point is unoccluded in the last rendered frame: it projects into the
    /// image (undistorted) and no drawn surface in its 3x3 supersample neighbourhood is all
    /// more than `tolerance_m` in front of it. `false` after [`Renderer::render_probed`]
    /// (which answers its probes itself and keeps no whole-frame depth).
    pub fn is_visible(&self, camera: &Camera, p_world: &Point3<f64>, tolerance_m: f64) -> bool {
        self.full_depth
            && self.probe_site(camera, p_world).is_some_and(|site| {
                site.seen_in(
                    &self.inv_depth,
                    0,
                    self.height_ss,
                    self.width_ss,
                    self.height_ss,
                    tolerance_m,
                )
            })
    }

    /// The supersample a world point falls on and its depth; `None` behind the near plane or
    /// outside the image (not visible).
    fn probe_site(&self, camera: &Camera, p_world: &Point3<f64>) -> Option<ProbeSite> {
        let p = camera.world_from_camera.inverse_transform_point(p_world);
        if p.z <= crate::camera::NEAR_PLANE_M {
            return None;
        }
        let k = &self.intrinsics;
        let ss = f64::from(SUPERSAMPLE);
        let xs = (k.fx * p.x / p.z + k.cx + 0.5) * ss;
        let ys = (k.fy * p.y / p.z + k.cy + 0.5) * ss;
        if !(xs >= 0.0 && ys >= 0.0 && xs < self.width_ss as f64 && ys < self.height_ss as f64) {
            return None;
        }
        Some(ProbeSite {
            x: xs as isize,
            y: ys as isize,
            z: p.z,
        })
    }
}

/// A point asked about by [`Renderer::is_visible`]: its supersample and depth (metres).
#[derive(Debug, Clone, Copy)]
struct ProbeSite {
    x: isize,
    y: isize,
    z: f64,
}

impl ProbeSite {
    /// Whether a sample of its 3x3 neighbourhood in rows `lo..hi` of a `ws x hs` raster is
    /// empty or not more than `tolerance_m` in front of it; `depth` holds those rows.
    fn seen_in(
        &self,
        depth: &[f32],
        lo: usize,
        hi: usize,
        ws: usize,
        hs: usize,
        tolerance_m: f64,
    ) -> bool {
        for dy in -1..=1isize {
            for dx in -1..=1isize {
                let (x, y) = (self.x + dx, self.y + dy);
                if x < 0 || y < 0 || x as usize >= ws || y as usize >= hs {
                    continue;
                }
                let y = y as usize;
                if y < lo || y >= hi {
                    continue;
                }
                let Some(&iz) = depth.get((y - lo) * ws + x as usize) else {
                    continue;
                };
                if iz <= 0.0 || 1.0 / f64::from(iz) >= self.z - tolerance_m {
                    return true;
                }
            }
        }
        false
    }
}

struct Projector {
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
}

/// Supersample rows per band: a band's colour and depth (16 x 1280 x 8 bytes at 640x480)
/// stay in the L2 cache while it is drawn and resolved.
const BAND_ROWS: usize = 16;

/// A triangle ready to rasterise: its rows, x bounds, edge functions and attribute planes.
#[derive(Debug, Clone, Copy)]
struct TriSetup {
    /// Index of its draw item (texture).
    item: u32,
    /// First and last covered supersample row.
    y0: u32,
    y1: u32,
    min_x: f32,
    max_x: f32,
    x_ref: f32,
    y_ref: f32,
    /// `1/z`, `u/z`, `v/z`, `light/z`: value at `(x_ref, y_ref)`, d/dx, d/dy.
    attrs: [[f32; 3]; 4],
    /// Per edge `[xa, ya, dx, dy]`, oriented so that the inside is `>= 0`.
    edges: [[f32; 4]; 3],
}

impl TriSetup {
    /// Projects a camera-space triangle in front of the near plane into the `w x h`
    /// supersampled raster; `None` when degenerate or off-screen.
    fn new(proj: &Projector, w: f32, h: f32, item: u32, tri: &[ClipVertex; 3]) -> Option<Self> {
        // Screen positions (supersampled raster space: sample (i, j) centred at (i+0.5, j+0.5)).
        let s = tri.map(|v| {
            let iz = 1.0 / v.p[2];
            [
                proj.fx * v.p[0] * iz + proj.cx,
                proj.fy * v.p[1] * iz + proj.cy,
                iz,
            ]
        });
        let area =
            (s[1][0] - s[0][0]) * (s[2][1] - s[0][1]) - (s[2][0] - s[0][0]) * (s[1][1] - s[0][1]);
        if area.is_nan() || area.abs() <= 1e-6 {
            return None;
        }
        let min_y = s[0][1].min(s[1][1]).min(s[2][1]);
        let max_y = s[0][1].max(s[1][1]).max(s[2][1]);
        let min_x = s[0][0].min(s[1][0]).min(s[2][0]);
        let max_x = s[0][0].max(s[1][0]).max(s[2][0]);
        if max_x < 0.0 || max_y < 0.0 || min_x > w || min_y > h {
            return None;
        }
        // Attribute planes: value = a0 + dx * (x - x0) + dy * (y - y0), for 1/z, u/z, v/z, l/z.
        let attrs = [0usize, 1, 2, 3].map(|k| {
            let val = |i: usize| match k {
                0 => s[i][2],
                1 => tri[i].uv[0] * s[i][2],
                2 => tri[i].uv[1] * s[i][2],
                _ => tri[i].light * s[i][2],
            };
            let (a0, a1, a2) = (val(0), val(1), val(2));
            let dx = ((a1 - a0) * (s[2][1] - s[0][1]) - (a2 - a0) * (s[1][1] - s[0][1])) / area;
            let dy = ((a2 - a0) * (s[1][0] - s[0][0]) - (a1 - a0) * (s[2][0] - s[0][0])) / area;
            [a0, dx, dy]
        });
        let sign = area.signum();
        let edges = [(0usize, 1usize), (1, 2), (2, 0)].map(|(a, b)| {
            // E(x, y) = (xb - xa)(y - ya) - (yb - ya)(x - xa), times sign(area) so inside >= 0.
            [
                s[a][0],
                s[a][1],
                (s[b][0] - s[a][0]) * sign,
                (s[b][1] - s[a][1]) * sign,
            ]
        });
        let y0 = (min_y - 0.5).ceil().max(0.0);
        let y1 = (max_y - 0.5).floor().min(h - 1.0);
        if y1 < y0 {
            return None;
        }
        Some(Self {
            item,
            y0: y0 as u32,
            y1: y1 as u32,
            min_x,
            max_x,
            x_ref: s[0][0],
            y_ref: s[0][1],
            attrs,
            edges,
        })
    }
}

/// Fixed-point gains of the resolve: 4-sample channel sum * gain >> 6 = mean * gain in
/// 1/16 DN (gain in 1/256).
fn gains(lighting: &Lighting) -> [u32; 3] {
    lighting
        .tint
        .map(|t| ((t * lighting.exposure * 256.0).round() as u32).min(4096))
}

/// Reused row buffers of [`resolve_rows`].
#[derive(Debug, Clone, Default)]
struct ResolveScratch {
    /// Per output pixel of a row and channel (`[r, g, b]`): mean * gain in 1/16 DN, plus the
    /// 8 that rounds the final `>> 4`.
    value: [Vec<i32>; 3],
    /// The row's channel values in output order with noise added, `>> 4`, not yet clamped.
    noisy: Vec<i16>,
}

/// Box-filters supersample rows (`color`, an even number of rows of width `ws`) into output
/// rows `out`, with gain and noise: the same arithmetic as [`Noise::write`] per pixel, split
/// into passes so that only the noise stream (a chain from pixel to pixel) and its table
/// look-ups stay scalar; the box filter and gain, and the final clamp, are vectorised.
fn resolve_rows(
    color: &[u32],
    ws: usize,
    out: &mut [u8],
    noise: &mut Noise<'_>,
    gain: [u32; 3],
    scratch: &mut ResolveScratch,
) {
    let w = ws / 2;
    for v in &mut scratch.value {
        v.resize(w, 0);
    }
    scratch.noisy.resize(3 * w, 0);
    let [vr, vg, vb] = &mut scratch.value;
    let (vr, vg, vb) = (&mut vr[..w], &mut vg[..w], &mut vb[..w]);
    let noisy = &mut scratch.noisy[..3 * w];
    let scaled = |sum: u32, gain: u32| ((sum.wrapping_mul(gain) >> 6) as i32).wrapping_add(8);
    for (pair, out_row) in color.chunks_exact(2 * ws).zip(out.chunks_exact_mut(w * 3)) {
        let (top, bottom) = pair.split_at(ws);
        let (top, bottom) = (&top[..2 * w], &bottom[..2 * w]);
        for x in 0..w {
            let [r, g, b] = box_sum([top[2 * x], top[2 * x + 1], bottom[2 * x], bottom[2 * x + 1]]);
            vr[x] = scaled(r, gain[0]);
            vg[x] = scaled(g, gain[1]);
            vb[x] = scaled(b, gain[2]);
        }
        for (o, ((&r, &g), &b)) in noisy
            .chunks_exact_mut(3)
            .zip(vr.iter().zip(vg.iter()).zip(vb.iter()))
        {
            let n = noise.next();
            // (At most 2^16 + 2^15 + 8 before the shift: no overflow, and it fits an i16 after.)
            o[0] = (r.wrapping_add(noise.value(n, 0)) >> 4) as i16;
            o[1] = (g.wrapping_add(noise.value(n, 1)) >> 4) as i16;
            o[2] = (b.wrapping_add(noise.value(n, 2)) >> 4) as i16;
        }
        for (o, &v) in out_row.iter_mut().zip(noisy.iter()) {
            *o = v.clamp(0, 255) as u8;
        }
    }
}

/// The resolve through the distortion remap (`map`: per output pixel the supersampled index
/// of its 2x2 block, or `u32::MAX` for background).
fn resolve_remapped(
    color: &[u32],
    ws: usize,
    map: &[u32],
    bg: u32,
    out: &mut [u8],
    noise: &mut Noise<'_>,
    gain: [u32; 3],
) {
    let at = |i: usize| color.get(i).copied().unwrap_or(bg);
    for (o, &base) in out.chunks_exact_mut(3).zip(map) {
        let px = if base == u32::MAX {
            [bg; 4]
        } else {
            let b = base as usize;
            [at(b), at(b + 1), at(b + ws), at(b + ws + 1)]
        };
        noise.write(o, box_sum(px), gain);
    }
}

/// Per-channel sums `[r, g, b]` of four packed `0x00RRGGBB` samples.
fn box_sum(px: [u32; 4]) -> [u32; 3] {
    // Each channel sum is at most 4 * 255, so red and blue add in one word without carries.
    let rb = px.iter().fold(0u32, |s, p| s.wrapping_add(p & 0x00ff_00ff));
    let g = px.iter().fold(0u32, |s, p| s.wrapping_add((p >> 8) & 0xff));
    [rb >> 16, g, rb & 0xffff]
}

/// Entries of the Gaussian noise table (12-bit indices).
const NOISE_TABLE: usize = 4096;

/// The per-frame sensor-noise stream: xorshift64*, one draw gives three 12-bit indices into
/// the Gaussian table (1/16 DN; all zero without noise).
struct Noise<'a> {
    state: u64,
    table: &'a [i16; NOISE_TABLE],
}

impl Noise<'_> {
    /// The next draw of the stream (one per output pixel).
    #[inline]
    fn next(&mut self) -> u64 {
        let mut s = self.state;
        s ^= s >> 12;
        s ^= s << 25;
        s ^= s >> 27;
        self.state = s;
        s.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// Channel `c`'s noise of draw `r`, 1/16 DN.
    #[inline]
    fn value(&self, r: u64, c: usize) -> i32 {
        i32::from(self.table[((r >> (12 * c)) as usize) & (NOISE_TABLE - 1)])
    }

    /// Writes one output pixel: `sums` (4-sample channel sums) times `gain`, plus noise.
    #[inline]
    fn write(&mut self, out: &mut [u8], sums: [u32; 3], gain: [u32; 3]) {
        let r = self.next();
        for (c, o) in out.iter_mut().enumerate().take(3) {
            let v = (sums[c].wrapping_mul(gain[c]) >> 6) as i32; // 1/16 DN
            let n = self.value(r, c);
            // (Wrapping: no overflow checks in the dev profile `cargo xtask` runs in; the sum is
            // at most 2^18 + 2^15 anyway.)
            *o = (v.wrapping_add(n).wrapping_add(8) >> 4).clamp(0, 255) as u8;
        }
    }
}

struct TextureView<'a> {
    /// Exactly `mask + 1` texels, so that `texels[index & mask]` needs no bounds check.
    texels: &'a [u32],
    w: f32,
    h: f32,
    /// Texel index of 16.16 coordinates `(u, v)`:
    /// `((v >> v_shift) & v_mask) | ((u >> 16) & w_mask)` (at most `mask`).
    w_mask: i32,
    v_shift: u32,
    v_mask: i32,
    mask: usize,
}

impl<'a> TextureView<'a> {
    fn of(t: &'a Texture) -> Self {
        // Generated textures are at most 2^9 texels a side.
        let (w_log2, h_log2) = t.log2_sizes();
        let (w_log2, h_log2) = (w_log2.min(12), h_log2.min(12));
        let mask = (1usize << (w_log2 + h_log2)) - 1;
        // A texture always has its `width * height` texels; were it short, it draws black
        // (as an out-of-range texel did) rather than panic.
        let (texels, mask, w_log2, h_log2) = match t.texels().get(..=mask) {
            Some(texels) => (texels, mask, w_log2, h_log2),
            None => (&[0u32][..], 0, 0, 0),
        };
        Self {
            texels,
            w: (1u32 << w_log2) as f32,
            h: (1u32 << h_log2) as f32,
            w_mask: (1i32 << w_log2) - 1,
            v_shift: 16 - w_log2,
            v_mask: ((1i32 << h_log2) - 1) << w_log2,
            mask,
        }
    }
}

/// Samples per sub-span: texture coordinates and light are exact (perspective-correct) at
/// sub-span ends and affine in between (one division per 32 supersamples, 16 output pixels).
const SUB_SPAN: usize = 32;
const _: () = assert!(SUB_SPAN.is_power_of_two(), "1/SUB_SPAN must be exact");

/// 16.16 fixed point, wrapping (texture coordinates wrap at power-of-two sizes anyway, so
/// only the low bits matter); NaN becomes 0.
fn fixed(v: f32) -> i32 {
    (f64::from(v) * 65536.0) as i64 as i32
}

/// One row's run of covered samples of a triangle, with its attributes (`1/z`, `u/z`, `v/z`,
/// `light/z`) at the first sample and their steps per sample.
struct Span {
    x0: usize,
    x1: usize,
    at: [f32; 4],
    d: [f32; 4],
}

impl Span {
    /// Shades the samples that pass the depth test (`color` and `depth` cover `x0..=x1`).
    /// Out of line: inlined into `render`, its loop kept several values on the stack.
    #[inline(never)]
    fn fill(&self, tex: &TextureView<'_>, color: &mut [u32], depth: &mut [f32]) {
        let n = self.x1 - self.x0;
        // Perspective-correct texture coordinates (texels) and light (1/256) at sample `i`;
        // the light is clamped so that the affine steps between two ends stay in [0, 256].
        let exact = |i: usize| {
            let f = i as f32;
            let iz = self.at[0] + self.d[0] * f;
            let z = 1.0 / iz.max(1e-12);
            [
                (self.at[1] + self.d[1] * f) * z * tex.w,
                (self.at[2] + self.d[2] * f) * z * tex.h,
                ((self.at[3] + self.d[3] * f) * z * 256.0).clamp(0.01, 256.5),
            ]
        };
        // The 16.16 start and steps of sub-span `i0..i1` from its exact ends `a` and `b`
        // (dividing by a full sub-span's power-of-two length as a multiplication: the same
        // correctly rounded quotient, without the division's latency).
        let params = |a: [f32; 3], b: [f32; 3], i0: usize, i1: usize| {
            let step = |d: f32| {
                if i1 - i0 == SUB_SPAN {
                    fixed(d * (1.0 / SUB_SPAN as f32))
                } else {
                    fixed(d / (i1 - i0).max(1) as f32)
                }
            };
            [
                fixed(a[0]),
                step(b[0] - a[0]),
                fixed(a[1]),
                step(b[1] - a[1]),
                fixed(a[2]),
                step(b[2] - a[2]),
            ]
        };
        let mut iz = self.at[0];
        let diz = self.d[0];
        let (mut i0, mut i1) = (0, SUB_SPAN.min(n));
        let a = exact(0);
        let mut b = if i1 > i0 { exact(i1) } else { a };
        let mut p = params(a, b, i0, i1);
        let (mut color, mut depth) = (color, depth);
        loop {
            let last = i1 == n;
            // The next sub-span's set-up before this one's shading: it does not depend on
            // the shading, so the CPU runs its divisions and conversions alongside the loop
            // instead of the loop waiting for them.
            let next = (!last).then(|| {
                let i2 = (i1 + SUB_SPAN).min(n);
                let c = exact(i2);
                (i2, c, params(b, c, i1, i2))
            });
            // Samples i0..i1, and i1 itself on the last sub-span.
            let count = (i1 - i0 + usize::from(last))
                .min(color.len())
                .min(depth.len());
            let (c_now, c_rest) = std::mem::take(&mut color).split_at_mut(count);
            let (d_now, d_rest) = std::mem::take(&mut depth).split_at_mut(count);
            (color, depth) = (c_rest, d_rest);
            iz = shade(c_now, d_now, tex, [iz, diz], p);
            match next {
                Some((i2, c, q)) if !color.is_empty() => (i0, i1, b, p) = (i1, i2, c, q),
                _ => break,
            }
        }
    }
}

/// Shades the samples of one sub-span that pass the depth test: `iz` (`1/z`) and its step,
/// `[u, du, v, dv, l, dl]` the 16.16 texel coordinates and light (1/256) and their steps.
/// Returns `1/z` after the last sample.
#[inline(always)]
fn shade(
    color: &mut [u32],
    depth: &mut [f32],
    tex: &TextureView<'_>,
    [mut iz, diz]: [f32; 2],
    [mut u, du, mut v, dv, mut l, dl]: [i32; 6],
) -> f32 {
    // Sliced to its known length so that the masked index needs no bounds check.
    let mask = tex.mask;
    let texels = &tex.texels[..=mask];
    let (v_shift, v_mask, w_mask) = (tex.v_shift, tex.v_mask as u32, tex.w_mask as u32);
    for (c, d) in color.iter_mut().zip(depth.iter_mut()) {
        if iz > *d {
            // (Logical shifts: the masks keep no bit that an arithmetic shift would set.)
            let (uu, vv) = (u as u32, v as u32);
            let index = ((vv >> v_shift) & v_mask) | ((uu >> 16) & w_mask);
            let texel = texels[index as usize & mask];
            let li = (l >> 16) as u32;
            let rb = (texel & 0x00ff_00ff).wrapping_mul(li) >> 8 & 0x00ff_00ff;
            let g = (texel & 0x0000_ff00).wrapping_mul(li) >> 8 & 0x0000_ff00;
            *c = rb | g;
            *d = iz;
        }
        iz += diz;
        u = u.wrapping_add(du);
        v = v.wrapping_add(dv);
        l = l.wrapping_add(dl);
    }
    iz
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::texture::TextureKind;
    use nalgebra::{Translation3, UnitQuaternion};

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

    #[test]
    fn cube_covers_its_projection_and_is_shaded() {
        let cam = small_camera();
        let mut r = Renderer::new(
            cam.intrinsics,
            RenderSettings {
                noise_sigma_dn: 0.0,
                ..Default::default()
            },
        )
        .unwrap();
        let mesh = Mesh::cuboid([0.2, 0.2, 0.2], 0.2);
        let tex = Texture::solid([200, 200, 200]);
        let item = DrawItem {
            mesh: &mesh,
            texture: &tex,
            world_from_object: Isometry3::identity(),
            double_sided: false,
        };
        let f = r.render(&cam, &Lighting::default(), &[item], 0).unwrap();
        let centre = cam.project(&Point3::origin()).unwrap();
        let (u, v) = (centre.u_px.round() as u32, centre.v_px.round() as u32);
        assert!(f.luma(u, v) > 60, "centre pixel should be the lit cube");
        assert_eq!(f.luma(1, 1), 47, "corner pixel should be background"); // (40+40+44)/3 * 1.15
        assert!(
            r.is_visible(&cam, &Point3::new(0.0, -0.1, 0.0), 0.005),
            "front face centre"
        );
        assert!(
            !r.is_visible(&cam, &Point3::new(0.0, 0.1, 0.0), 0.005),
            "back face centre"
        );
    }

    #[test]
    fn probed_render_answers_as_is_visible_does() {
        // Two cubes, one partly hiding the other, and probes on a grid through both (many
        // neighbourhoods straddle a band boundary, some leave the image).
        let cam = small_camera();
        let mut full = Renderer::new(cam.intrinsics, RenderSettings::default()).unwrap();
        let mut probed = full.clone();
        let mesh = Mesh::cuboid([0.2, 0.2, 0.2], 0.2);
        let tex = Texture::generate(TextureKind::Cardboard, 3);
        let item = |x: f64, y: f64| DrawItem {
            mesh: &mesh,
            texture: &tex,
            world_from_object: Isometry3::translation(x, y, 0.0),
            double_sided: false,
        };
        let items = [item(0.05, -0.15), item(-0.1, 0.1)];
        let probes: Vec<Point3<f64>> = (0..=40)
            .flat_map(|i| (0..=40).map(move |j| (i, j)))
            .map(|(i, j)| {
                let (x, y) = (f64::from(i) / 40.0 - 0.5, f64::from(j) / 40.0 - 0.5);
                Point3::new(x * 0.9, y * 0.9, 0.1 - 0.2 * x * y)
            })
            .collect();
        let lighting = Lighting::default();
        let f = full.render(&cam, &lighting, &items, 3).unwrap();
        let want: Vec<bool> = probes
            .iter()
            .map(|p| full.is_visible(&cam, p, 0.006))
            .collect();
        let (g, seen) = probed
            .render_probed(&cam, &lighting, &items, 3, &probes, 0.006)
            .unwrap();
        assert_eq!(f, g);
        assert_eq!(seen, want);
        assert!(want.iter().any(|&v| v) && want.iter().any(|&v| !v));
        // No whole-frame depth after a probed render; a plain render brings it back.
        assert!(!probed.is_visible(&cam, &Point3::new(0.05, -0.3, 0.0), 0.006));
        assert_eq!(probed.render(&cam, &lighting, &items, 3).unwrap(), f);
        let again: Vec<bool> = probes
            .iter()
            .map(|p| probed.is_visible(&cam, p, 0.006))
            .collect();
        assert_eq!(again, want);
    }

    #[test]
    fn same_seed_same_noise_other_seed_other() {
        let cam = small_camera();
        let mut r = Renderer::new(cam.intrinsics, RenderSettings::default()).unwrap();
        let mesh = Mesh::grid(2.0, 2.0, 4, 4, 0.5);
        let tex = Texture::generate(TextureKind::Wall, 1);
        let pose =
            Isometry3::from_parts(Translation3::new(0.0, 0.0, 0.0), UnitQuaternion::identity());
        let item = DrawItem {
            mesh: &mesh,
            texture: &tex,
            world_from_object: pose,
            double_sided: false,
        };
        let a = r.render(&cam, &Lighting::default(), &[item], 7).unwrap();
        let b = r.render(&cam, &Lighting::default(), &[item], 7).unwrap();
        let c = r.render(&cam, &Lighting::default(), &[item], 8).unwrap();
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn near_plane_clipping_keeps_the_visible_part() {
        // A floor that extends far behind the camera must still fill the lower image.
        let cam = small_camera();
        let mut r = Renderer::new(
            cam.intrinsics,
            RenderSettings {
                noise_sigma_dn: 0.0,
                ..Default::default()
            },
        )
        .unwrap();
        let mesh = Mesh::grid(20.0, 20.0, 1, 1, 1.0);
        let tex = Texture::solid([250, 250, 250]);
        let item = DrawItem {
            mesh: &mesh,
            texture: &tex,
            world_from_object: Isometry3::identity(),
            double_sided: false,
        };
        let f = r.render(&cam, &Lighting::default(), &[item], 0).unwrap();
        assert!(f.luma(32, 46) > 100 && f.luma(2, 46) > 100);
    }

    #[test]
    fn distortion_moves_objects_where_the_camera_model_projects_them() {
        // Wide angle (about 90 degrees across) so that the distortion moves things by pixels.
        let k = Intrinsics::new(160, 120, 80.0, 80.0, 79.5, 59.5)
            .unwrap()
            .with_distortion(crate::camera::PlumbBob {
                k1: -0.15,
                ..Default::default()
            })
            .unwrap();
        let cam = Camera::look_at(
            k,
            Point3::new(0.0, -0.6, 0.6),
            Point3::origin(),
            Vector3::z(),
        )
        .unwrap();
        let quiet = RenderSettings {
            noise_sigma_dn: 0.0,
            ..Default::default()
        };
        let mut r = Renderer::new(cam.intrinsics, quiet).unwrap();
        let mesh = Mesh::cuboid([0.025, 0.025, 0.025], 0.2);
        let tex = Texture::solid([250, 250, 250]);
        // A small cube towards the image corner, where barrel distortion pulls it inwards.
        let centre = cam.world_from_camera * Point3::new(0.6 * 0.6, 0.35 * 0.6, 0.6);
        let item = DrawItem {
            mesh: &mesh,
            texture: &tex,
            world_from_object: Isometry3::translation(centre.x, centre.y, centre.z),
            double_sided: false,
        };
        let f = r.render(&cam, &Lighting::default(), &[item], 0).unwrap();
        let d = cam.project(&centre).unwrap();
        let mut ideal = cam;
        ideal.intrinsics.distortion = crate::camera::PlumbBob::default();
        let u = ideal.project(&centre).unwrap();
        assert!(
            (d.u_px - u.u_px).hypot(d.v_px - u.v_px) > 3.0,
            "{d:?} vs {u:?}"
        );
        let lit = |x: f64, y: f64| f.luma(x.round() as u32, y.round() as u32);
        assert!(lit(d.u_px, d.v_px) > 150, "distorted position not drawn");
        assert!(lit(u.u_px, u.v_px) < 100, "undistorted position drawn");
        let mut again = Renderer::new(cam.intrinsics, RenderSettings::default()).unwrap();
        let a = again
            .render(&cam, &Lighting::default(), &[item], 5)
            .unwrap();
        let b = again
            .render(&cam, &Lighting::default(), &[item], 5)
            .unwrap();
        assert_eq!(a, b);
    }

    #[test]
    fn bad_lighting_rejected() {
        let l = Lighting {
            exposure: f64::NAN,
            ..Default::default()
        };
        assert!(l.validate().is_err());
    }
}
