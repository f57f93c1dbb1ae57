//! The pixel-level task function of thesis Chapter 3 (3.4.1, Fig. 3.2): two consecutive
//! frames -> their "modular subtraction" `Delta o_t` -> a small CNN -> `Delta z_t in [-1, 1]^d`,
//! and the scalar relevance `r_t = v . Delta z_t` with `v = 1/d [1, ..., 1]` (the mean).
//!
//! - **Input**: each frame is converted to grey (by the caller, `geotask_features::to_gray`
//!   for the trainer) and downscaled by exact area averaging to `side x side` ([`downscale`]):
//!   the whole frame, its aspect ratio *not* kept (a 640 x 480 frame is squeezed 10 x 7.5), so
//!   every frame of any size gives the network the same view of the same scene.
//! - **Modular difference** ([`modular_difference`]): thesis 3.4.1's "simple modular
//!   subtraction" read as 8-bit wrapping subtraction `(next - prev) mod 256` of the two
//!   downscaled frames — NumPy `uint8` arithmetic, what the thesis's Python code computes for
//!   `next - prev` on 8-bit images — mapped to `[0, 1]` by `/ 255`. A pixel that did not change
//!   is 0; one that brightened by `k` is `k / 255`; one that darkened by `k` is
//!   `(256 - k) / 255`, so the order of the two frames is visible in the input (the reversed
//!   pair's difference is the complement of every changed pixel).
//! - **Network** ([`PixelModel`]): three stride-2 3x3 convolutions (padding 1, leaky ReLU
//!   0.01) on `[B, 1, side, side]`, flattened *with* their positions (no global pooling: whether
//!   a motion approaches the target depends on where it happens), `Linear -> leaky ReLU ->
//!   Linear(d) -> tanh`. Weights from a `ChaCha8Rng` seeded by [`PixelConfig::seed`], not burn's
//!   global RNG, as the graph model's (`crate::model`).
//! - **Files**: [`PIXEL_CONFIG_FILE`] (the [`PixelConfig`], JSON) and [`PIXEL_WEIGHTS_FILE`]
//!   (burnpack) in the model's directory; other names than the graph model's `config.json` +
//!   `model.bpk`, so neither loader can read the other's model as its own
//!   ([`Error::ModelKind`]).

use std::path::Path;

use burn::module::Module;
use burn::nn::{Linear, conv::Conv2d};
use burn::store::ModuleRecord;
use burn::tensor::activation::leaky_relu;
use burn::tensor::{Device, Tensor, TensorData};
use image::GrayImage;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::device::DeviceChoice;
use crate::error::{Error, Result};
use crate::function::{CONFIG_FILE, to_vec, write_atomic};
use crate::model::{
    LEAK, NumberParams, PARAM_ID_BASE, conv3x3_s2, conv3x3_s2_channels_last, linear,
    linear_with_gain,
};

/// The pixel model's configuration file in its directory.
pub const PIXEL_CONFIG_FILE: &str = "pixel.json";
/// The pixel model's weights (burnpack) in its directory.
pub const PIXEL_WEIGHTS_FILE: &str = "pixel.bpk";

/// Sizes of the pixel task function, saved as [`PIXEL_CONFIG_FILE`] beside its weights.
///
/// Defaults and why:
/// - `input_side` 64: the largest side whose network still runs in a few ms on one core
///   (the closed loop's 30 Hz budget); a 20-px block in a 580-px frame is still ~2 px wide.
/// - `dof` 3: the thesis's stack-blocks and plug-in tasks are 3-DOF (Table 3.1).
/// - `channels` [16, 32, 32]: three stride-2 convolutions take 64 -> 8 (8 x 8 positions, each
///   one 8 x 8 block of the input), 32 channels there give a 2048-long flattened code; the
///   graph encoder's [16, 32, 64] would double the first linear layer for no measured gain.
/// - `hidden` 64: the FC layer; 2048 x 64 weights dominate the network (~145k parameters).
/// - `antisymmetric` true: with the thesis's plain network every InMaxEnt variant measured
///   drifted to one constant score for every motion (docs/LEARNING.md, "The pixel task
///   function"); the antisymmetric one cannot give a transition and its reversal the same
///   score, so it must tell them apart.
/// - `seed` 0.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PixelConfig {
    /// Side of the downscaled square input, pixels (8..=256, a multiple of 8).
    pub input_side: usize,
    /// The task's controlled DOF `d`: the length of `Delta z_t` (1..=16).
    pub dof: usize,
    /// Output channels of the three stride-2 3x3 convolutions (each 1..=256).
    pub channels: [usize; 3],
    /// Width of the hidden fully connected layer (1..=4096).
    pub hidden: usize,
    /// Antisymmetric score: `Delta z = (nn(Delta o) - nn(Delta o')) / 2` with `Delta o'` the
    /// reversed transition's difference, so reversing a transition negates its score and a
    /// still pair scores exactly 0 (see [`PixelModel::forward`]); `false` is the thesis's
    /// `Delta z = nn(Delta o)`.
    pub antisymmetric: bool,
    /// Seed of the initial weights.
    pub seed: u64,
}

impl Default for PixelConfig {
    fn default() -> Self {
        Self {
            input_side: 64,
            dof: 3,
            channels: [16, 32, 32],
            hidden: 64,
            antisymmetric: true,
            seed: 0,
        }
    }
}

impl PixelConfig {
    /// Checks every field's range.
    pub fn validate(&self) -> Result<()> {
        let side = self.input_side;
        if !(8..=256).contains(&side) || !side.is_multiple_of(8) {
            return Err(Error::OutOfRange {
                field: "input_side",
                value: side as f64,
                expected: "8..=256, a multiple of 8",
            });
        }
        if !(1..=16).contains(&self.dof) {
            return Err(Error::OutOfRange {
                field: "dof",
                value: self.dof as f64,
                expected: "1..=16",
            });
        }
        if let Some(&c) = self.channels.iter().find(|&&c| !(1..=256).contains(&c)) {
            return Err(Error::OutOfRange {
                field: "channels",
                value: c as f64,
                expected: "each 1..=256",
            });
        }
        if !(1..=4096).contains(&self.hidden) {
            return Err(Error::OutOfRange {
                field: "hidden",
                value: self.hidden as f64,
                expected: "1..=4096",
            });
        }
        Ok(())
    }

    /// Side of the last convolution's map: `input_side / 8`.
    pub fn code_side(&self) -> usize {
        self.input_side / 8
    }

    /// Length of the flattened code fed to the FC layer: `channels[2] * (side / 8)^2`.
    pub fn code_len(&self) -> usize {
        self.channels[2] * self.code_side() * self.code_side()
    }
}

/// The grey frame `img` downscaled to `side x side` by exact area averaging: every output
/// pixel is the mean of the input area it covers (fractional pixels weighted by their
/// covered share, integer arithmetic, rounded to nearest). The whole frame is used and its
/// aspect ratio is not kept. Row-major, `side * side` bytes.
///
/// # Errors
/// [`Error::EmptyImage`] for an image without pixels, [`Error::OutOfRange`] for `side` 0 or
/// above 4096.
pub fn downscale(img: &GrayImage, side: usize) -> Result<Vec<u8>> {
    let (w, h) = (img.width() as usize, img.height() as usize);
    if w == 0 || h == 0 {
        return Err(Error::EmptyImage { what: "frame" });
    }
    if side == 0 || side > 4096 {
        return Err(Error::OutOfRange {
            field: "side",
            value: side as f64,
            expected: "1..=4096",
        });
    }
    let cols = overlaps(w, side);
    let rows = overlaps(h, side);
    let raw = img.as_raw();
    // Horizontal pass: per input row, each output column's sum of overlap x value (in units
    // of 1/side of an input pixel): at most 255 w.
    let mut horizontal = vec![0u64; h * side];
    for y in 0..h {
        let line = &raw[y * w..(y + 1) * w];
        for (x, span) in cols.iter().enumerate() {
            horizontal[y * side + x] = span
                .iter()
                .map(|&(i, o)| o * u64::from(line[i]))
                .sum::<u64>();
        }
    }
    let total = (w * h) as u64;
    let mut out = vec![0u8; side * side];
    for (oy, span) in rows.iter().enumerate() {
        for ox in 0..side {
            let sum: u64 = span
                .iter()
                .map(|&(j, o)| o * horizontal[j * side + ox])
                .sum();
            // The overlaps of one output pixel sum to w (columns) and h (rows): divide by w h.
            out[oy * side + ox] = ((sum + total / 2) / total).min(255) as u8;
        }
    }
    Ok(out)
}

/// For each of `dst` output cells over `src` input pixels, the input pixels it covers with
/// their overlap in units of `1/dst` pixel (cell `i` spans `[i src, (i + 1) src)`, pixel `j`
/// spans `[j dst, (j + 1) dst)`); a cell's overlaps sum to `src`.
pub(crate) fn overlaps(src: usize, dst: usize) -> Vec<Vec<(usize, u64)>> {
    (0..dst)
        .map(|i| {
            let (lo, hi) = (i * src, (i + 1) * src);
            (lo / dst..hi.div_ceil(dst).min(src))
                .filter_map(|j| {
                    let o = hi.min((j + 1) * dst).saturating_sub(lo.max(j * dst));
                    (o > 0).then_some((j, o as u64))
                })
                .collect()
        })
        .collect()
}

/// The modular difference of two downscaled frames of the same length:
/// `((next - prev) mod 256) / 255` per pixel, in `[0, 1]`.
///
/// # Errors
/// [`Error::LengthMismatch`] when the lengths differ, [`Error::EmptyImage`] when empty.
pub fn modular_difference_of(prev: &[u8], next: &[u8]) -> Result<Vec<f32>> {
    if prev.len() != next.len() {
        return Err(Error::LengthMismatch {
            what: "downscaled frames",
            expected: prev.len(),
            actual: next.len(),
        });
    }
    if prev.is_empty() {
        return Err(Error::EmptyImage {
            what: "downscaled frame",
        });
    }
    Ok(prev
        .iter()
        .zip(next)
        .map(|(&p, &n)| f32::from(n.wrapping_sub(p)) / 255.0)
        .collect())
}

/// Thesis 3.4.1's `Delta o_t` of `o_t = prev`, `o_{t+1} = next`: both downscaled to
/// `side x side` ([`downscale`]), then `((next - prev) mod 256) / 255` per pixel (8-bit
/// wrapping subtraction: `3 - 5 = 254`). Row-major, `side * side` values in `[0, 1]`.
///
/// # Errors
/// [`Error::ImageMismatch`] when the frames' sizes differ, [`Error::EmptyImage`] for a frame
/// without pixels, [`Error::OutOfRange`] for a bad `side`.
pub fn modular_difference(prev: &GrayImage, next: &GrayImage, side: usize) -> Result<Vec<f32>> {
    if prev.dimensions() != next.dimensions() {
        return Err(Error::ImageMismatch {
            prev: prev.dimensions(),
            next: next.dimensions(),
        });
    }
    modular_difference_of(&downscale(prev, side)?, &downscale(next, side)?)
}

/// The network of Fig. 3.2: `Delta o_t` `[B, 1, S, S]` -> `Delta z_t` `[B, d]` in `[-1, 1]`.
#[derive(Module, Debug)]
pub struct PixelModel {
    conv1: Conv2d,
    conv2: Conv2d,
    conv3: Conv2d,
    fc: Linear,
    out: Linear,
    antisymmetric: bool,
}

impl PixelModel {
    /// A freshly initialised network for `config` (validated by the caller), weights drawn
    /// from `ChaCha8Rng::seed_from_u64(config.seed)`: He-uniform before each leaky ReLU,
    /// PyTorch's default bound `1/sqrt(fan_in)` for the output layer.
    pub fn new(config: &PixelConfig, device: &Device) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        let [c1, c2, c3] = config.channels;
        let model = Self {
            conv1: conv3x3_s2(&mut rng, 1, c1, device),
            conv2: conv3x3_s2(&mut rng, c1, c2, device),
            conv3: conv3x3_s2(&mut rng, c2, c3, device),
            fc: linear_with_gain(
                &mut rng,
                config.code_len(),
                config.hidden,
                true,
                6f32.sqrt(),
                device,
            ),
            out: linear(&mut rng, config.hidden, config.dof, true, device),
            antisymmetric: config.antisymmetric,
        };
        model.map(&mut NumberParams(PARAM_ID_BASE))
    }

    /// `Delta z_t` of a batch of differences: `[B, 1, S, S]` -> `[B, d]`, each in `[-1, 1]`.
    ///
    /// Plain: `nn(Delta o)`. Antisymmetric: `(nn(Delta o) - nn(Delta o')) / 2`, where
    /// `Delta o'`, the difference of the reversed pair `(o_{t+1}, o_t)`, is computed from
    /// `Delta o` itself: `(prev - next) mod 256` is `256 - k` where `next - prev` is `k != 0`,
    /// so `Delta o' = 256/255 - Delta o` where `Delta o > 0` and 0 elsewhere (both halves in
    /// one batch of `2B`).
    pub fn forward(&self, x: Tensor<4>) -> Tensor<2> {
        if !self.antisymmetric {
            return self.plain(x);
        }
        let [b, _, _, _] = x.dims();
        let changed = x.clone().greater_elem(0.0).float();
        let reversed = (x.clone().neg() + 256.0 / 255.0) * changed;
        let both = self.plain(Tensor::cat(vec![x, reversed], 0));
        let [_, d] = both.dims();
        let forward = both.clone().slice([0..b, 0..d]);
        let backward = both.slice([b..2 * b, 0..d]);
        (forward - backward) * 0.5
    }

    /// `nn(Delta o)`: `[B, 1, S, S]` -> `[B, d]`. The convolutions run as gathers and one
    /// GEMM each (the graph encoder's channels-last path); the flattened code keeps every
    /// position, ordered position-major, channel-minor.
    fn plain(&self, x: Tensor<4>) -> Tensor<2> {
        let [b, c, h, w] = x.dims();
        let device = x.device();
        // [B, 1, S, S] -> channels-last [B, S * S, 1] (one channel: a reshape).
        let mut y = x.reshape([b, c, h * w]).swap_dims(1, 2);
        let (mut h, mut w) = (h, w);
        for conv in [&self.conv1, &self.conv2, &self.conv3] {
            let (z, ho, wo) = conv3x3_s2_channels_last(conv, y, h, w, &device);
            y = leaky_relu(z, LEAK);
            (h, w) = (ho, wo);
        }
        let [_, hw, ch] = y.dims();
        let code = y.reshape([b, hw * ch]);
        let hidden = leaky_relu(self.fc.forward(code), LEAK);
        self.out.forward(hidden).tanh()
    }

    /// `r_t = v . Delta z_t`, `v = 1/d [1, ..., 1]`: `[B, d]` -> `[B]`.
    pub fn score(dz: Tensor<2>) -> Tensor<1> {
        let [b, _] = dz.dims();
        dz.mean_dim(1).reshape([b])
    }
}

/// `count` differences of `side * side` values as the network's input `[count, 1, side, side]`.
///
/// # Errors
/// [`Error::LengthMismatch`] when `values` is not `count * side * side` long.
pub fn input_tensor(
    values: Vec<f32>,
    count: usize,
    side: usize,
    device: &Device,
) -> Result<Tensor<4>> {
    if values.len() != count * side * side {
        return Err(Error::LengthMismatch {
            what: "pixel input",
            expected: count * side * side,
            actual: values.len(),
        });
    }
    Ok(Tensor::<4>::from_data(
        TensorData::new(values, [count, 1, side, side]),
        device,
    ))
}

fn io_err(path: &Path, e: impl Into<std::io::Error>) -> Error {
    Error::Io {
        path: path.display().to_string(),
        source: e.into(),
    }
}

/// Saves a pixel model's config ([`PIXEL_CONFIG_FILE`]) and weights ([`PIXEL_WEIGHTS_FILE`])
/// into `dir` (created if missing), each atomically.
pub fn save_pixel_model(config: &PixelConfig, model: &PixelModel, dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
    let path = dir.join(PIXEL_CONFIG_FILE);
    let json = serde_json::to_vec_pretty(config).map_err(|e| io_err(&path, e))?;
    write_atomic(&path, &json)?;
    save_pixel_weights(model, &dir.join(PIXEL_WEIGHTS_FILE))
}

/// Saves a pixel model's weights (burnpack) atomically.
pub fn save_pixel_weights(model: &PixelModel, path: &Path) -> Result<()> {
    crate::function::save_module(model, path)
}

/// Reads and validates `dir/pixel.json`. A directory holding a graph task function
/// (`config.json`) and no pixel config is [`Error::ModelKind`].
pub fn load_pixel_config(dir: &Path) -> Result<PixelConfig> {
    let path = dir.join(PIXEL_CONFIG_FILE);
    if !path.exists() && dir.join(CONFIG_FILE).exists() {
        return Err(Error::ModelKind {
            path: dir.display().to_string(),
            expected: "the pixel task function (pixel.json)",
            found: "a graph task function (config.json)",
        });
    }
    let text = std::fs::read_to_string(&path).map_err(|e| io_err(&path, e))?;
    let config: PixelConfig = serde_json::from_str(&text).map_err(|e| io_err(&path, e))?;
    config.validate()?;
    Ok(config)
}

/// Loads weights saved by [`save_pixel_weights`] into a network shaped by `config`.
pub fn load_pixel_weights(
    config: &PixelConfig,
    path: &Path,
    device: &Device,
) -> Result<PixelModel> {
    let record =
        ModuleRecord::load(path).map_err(|e| io_err(path, std::io::Error::other(e.to_string())))?;
    PixelModel::new(config, device)
        .try_load_record(record)
        .map_err(|e| io_err(path, std::io::Error::other(e.to_string())))
}

/// The trained pixel task function for inference (the closed loop's relevance mode, thesis
/// eq. 3.10): `Delta z_t` of two consecutive camera frames.
#[derive(Debug)]
pub struct PixelTaskFunction {
    config: PixelConfig,
    model: PixelModel,
    device: Device,
}

impl PixelTaskFunction {
    /// Wraps a network (the config validated) on `device`.
    pub fn from_parts(config: PixelConfig, model: PixelModel, device: Device) -> Result<Self> {
        config.validate()?;
        Ok(Self {
            config,
            model,
            device,
        })
    }

    /// Loads the model a trainer wrote into `dir` (a run directory: [`PIXEL_CONFIG_FILE`] and
    /// [`PIXEL_WEIGHTS_FILE`]) on burn's flex CPU backend. A graph model's directory is
    /// [`Error::ModelKind`].
    pub fn load(dir: &Path) -> Result<Self> {
        Self::load_on(dir, DeviceChoice::Flex)
    }

    /// [`PixelTaskFunction::load`] on a chosen backend.
    pub fn load_on(dir: &Path, device: DeviceChoice) -> Result<Self> {
        let config = load_pixel_config(dir)?;
        let device = device.device();
        let model = load_pixel_weights(&config, &dir.join(PIXEL_WEIGHTS_FILE), &device)?;
        Self::from_parts(config, model, device)
    }

    /// The task's controlled DOF `d` (the length of [`PixelTaskFunction::relevance`]).
    pub fn dof(&self) -> usize {
        self.config.dof
    }

    /// Side of the downscaled input, pixels.
    pub fn input_side(&self) -> usize {
        self.config.input_side
    }

    /// The config.
    pub fn config(&self) -> &PixelConfig {
        &self.config
    }

    /// The network.
    pub fn model(&self) -> &PixelModel {
        &self.model
    }

    /// `Delta z_t` of the transition `prev -> next` (grey frames of one size): `d` finite
    /// values in `[-1, 1]`; their mean is the relevance score `r_t`.
    ///
    /// # Errors
    /// As [`modular_difference`]; [`Error::NonFinite`] if the network's output is not finite.
    pub fn relevance(&mut self, prev: &GrayImage, next: &GrayImage) -> Result<Vec<f64>> {
        let mut all = self.relevance_batch(&[(prev, next)])?;
        all.pop().ok_or(Error::NonFinite {
            what: "pixel network output",
        })
    }

    /// [`PixelTaskFunction::relevance`] of several transitions in one batch.
    pub fn relevance_batch(&mut self, pairs: &[(&GrayImage, &GrayImage)]) -> Result<Vec<Vec<f64>>> {
        let side = self.config.input_side;
        let mut values = Vec::with_capacity(pairs.len() * side * side);
        for (prev, next) in pairs {
            values.extend(modular_difference(prev, next, side)?);
        }
        self.relevance_of_differences(values, pairs.len())
    }

    /// `Delta z` of `count` differences already computed ([`modular_difference_of`] of
    /// downscaled frames), `count * side * side` values: one `Vec` of `d` per difference.
    pub fn relevance_of_differences(
        &self,
        values: Vec<f32>,
        count: usize,
    ) -> Result<Vec<Vec<f64>>> {
        if count == 0 {
            return Ok(Vec::new());
        }
        let side = self.config.input_side;
        let x = input_tensor(values, count, side, &self.device)?;
        let dz = to_vec(self.model.forward(x))?;
        Ok(dz
            .chunks_exact(self.config.dof)
            .map(|row| row.iter().map(|&v| f64::from(v).clamp(-1.0, 1.0)).collect())
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(w: u32, h: u32, f: impl Fn(u32, u32) -> u8) -> GrayImage {
        GrayImage::from_fn(w, h, |x, y| image::Luma([f(x, y)]))
    }

    #[test]
    fn modular_difference_wraps_like_uint8() {
        let prev = frame(16, 16, |_, _| 5);
        let next = frame(16, 16, |_, _| 3);
        let d = modular_difference(&prev, &next, 8).unwrap();
        assert_eq!(d.len(), 64);
        // 3 - 5 = 254 (mod 256).
        assert!(d.iter().all(|&v| (v - 254.0 / 255.0).abs() < 1e-7));
        let back = modular_difference(&next, &prev, 8).unwrap();
        assert!(back.iter().all(|&v| (v - 2.0 / 255.0).abs() < 1e-7));
        let still = modular_difference(&prev, &prev, 8).unwrap();
        assert!(still.iter().all(|&v| v == 0.0));
    }

    #[test]
    fn downscale_is_the_area_mean_of_the_whole_frame() {
        // 4 x 2 blocks of a 32 x 16 frame -> 8 x 8: each output pixel averages a 4 x 2 area.
        let img = frame(32, 16, |x, y| ((x / 4) * 10 + (y / 2)) as u8);
        let d = downscale(&img, 8).unwrap();
        for oy in 0..8 {
            for ox in 0..8 {
                assert_eq!(d[oy * 8 + ox], (ox * 10 + oy) as u8);
            }
        }
        // Fractional cover: 3 pixels into 2 cells, [0, 255, 0] -> each cell 1/3 of 255 + ...
        let img = frame(3, 1, |x, _| if x == 1 { 255 } else { 0 });
        let d = downscale(&img, 2).unwrap();
        // Cell 0 covers pixel 0 fully and half of pixel 1: (0 + 0.5 * 255) / 1.5 = 85.
        assert_eq!(d, [85, 85, 85, 85]);
        // Constant frames stay constant at any size.
        let img = frame(37, 23, |_, _| 200);
        assert!(downscale(&img, 16).unwrap().iter().all(|&v| v == 200));
    }

    #[test]
    fn mismatched_and_empty_frames_are_typed_errors() {
        let a = frame(16, 16, |_, _| 0);
        let b = frame(16, 12, |_, _| 0);
        assert!(matches!(
            modular_difference(&a, &b, 8),
            Err(Error::ImageMismatch { .. })
        ));
        let empty = GrayImage::new(0, 0);
        assert!(matches!(
            modular_difference(&empty, &empty, 8),
            Err(Error::EmptyImage { .. })
        ));
        assert!(matches!(
            modular_difference_of(&[1, 2], &[1]),
            Err(Error::LengthMismatch { .. })
        ));
    }

    #[test]
    fn config_validation() {
        assert!(PixelConfig::default().validate().is_ok());
        assert_eq!(PixelConfig::default().code_len(), 32 * 8 * 8);
        for bad in [
            PixelConfig {
                input_side: 60,
                ..PixelConfig::default()
            },
            PixelConfig {
                input_side: 0,
                ..PixelConfig::default()
            },
            PixelConfig {
                dof: 0,
                ..PixelConfig::default()
            },
            PixelConfig {
                channels: [16, 0, 32],
                ..PixelConfig::default()
            },
            PixelConfig {
                hidden: 0,
                ..PixelConfig::default()
            },
        ] {
            assert!(
                matches!(bad.validate(), Err(Error::OutOfRange { .. })),
                "{bad:?}"
            );
        }
    }

    fn tmp(name: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("geotask-pixel-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    #[test]
    fn saves_loads_and_scores_in_range() {
        let config = PixelConfig {
            input_side: 32,
            ..PixelConfig::default()
        };
        let device = DeviceChoice::Flex.device();
        let model = PixelModel::new(&config, &device);
        let dir = tmp("roundtrip");
        save_pixel_model(&config, &model, &dir).unwrap();
        let mut f = PixelTaskFunction::load(&dir).unwrap();
        assert_eq!((f.dof(), f.input_side()), (3, 32));
        let prev = frame(64, 48, |x, y| ((x * 7 + y * 3) % 256) as u8);
        let next = frame(64, 48, |x, y| ((x * 7 + y * 3 + 40) % 256) as u8);
        let dz = f.relevance(&prev, &next).unwrap();
        assert_eq!(dz.len(), 3);
        assert!(dz.iter().all(|v| v.is_finite() && (-1.0..=1.0).contains(v)));
        // The same seed gives the same bytes; the loaded model gives the same output.
        let direct = PixelTaskFunction::from_parts(config.clone(), model, device)
            .unwrap()
            .relevance(&prev, &next)
            .unwrap();
        assert_eq!(dz, direct);
        let bytes = std::fs::read(dir.join(PIXEL_WEIGHTS_FILE)).unwrap();
        let again = tmp("roundtrip2");
        save_pixel_model(
            &config,
            &PixelModel::new(&config, &DeviceChoice::Flex.device()),
            &again,
        )
        .unwrap();
        assert_eq!(
            std::fs::read(again.join(PIXEL_WEIGHTS_FILE)).unwrap(),
            bytes
        );
        let batch = f
            .relevance_batch(&[(&prev, &next), (&next, &prev), (&prev, &prev)])
            .unwrap();
        assert_eq!(batch[0], dz);
        // Antisymmetric (the default): the reversed pair negates, the still pair is 0.
        for (a, b) in batch[0].iter().zip(&batch[1]) {
            assert!((a + b).abs() < 1e-5, "{a} {b}");
        }
        assert!(batch[2].iter().all(|v| v.abs() < 1e-6));
        std::fs::remove_dir_all(&dir).unwrap();
        std::fs::remove_dir_all(&again).unwrap();
    }

    #[test]
    fn load_refuses_a_graph_model_with_a_typed_error() {
        let fixture =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../system/fixtures/runs/insertion-pp-deep");
        assert!(matches!(
            PixelTaskFunction::load(&fixture),
            Err(Error::ModelKind { .. })
        ));
    }

    #[test]
    fn inference_is_fast_on_one_core() {
        // A guard, not a benchmark: the default 64 x 64 network in well under the 30 Hz
        // budget (measured figures: docs/LEARNING.md).
        let config = PixelConfig::default();
        let device = DeviceChoice::Flex.device();
        let mut f = PixelTaskFunction::from_parts(
            config.clone(),
            PixelModel::new(&config, &device),
            device,
        )
        .unwrap();
        let prev = frame(640, 480, |x, y| ((x ^ y) % 256) as u8);
        let next = frame(640, 480, |x, y| ((x ^ (y + 1)) % 256) as u8);
        f.relevance(&prev, &next).unwrap();
        let start = std::time::Instant::now();
        for _ in 0..10 {
            f.relevance(&prev, &next).unwrap();
        }
        let ms = start.elapsed().as_secs_f64() * 100.0;
        eprintln!("pixel relevance 640x480 -> 64: {ms:.2} ms per call");
        assert!(ms < 200.0, "{ms} ms");
    }
}
