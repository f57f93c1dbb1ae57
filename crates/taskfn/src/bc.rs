//! The behaviour-cloning network of thesis 7.3's baseline: a camera image, area-downscaled to
//! 216 x 144 RGB, through four convolutions to the robot's joint values (or velocities): the
//! "four-layer convolutional neural network that regresses the function mapping from image to
//! robot joint values" (docs/LEARNING.md, "Behaviour cloning").
//!
//! - **Input** ([`downscale_rgb`]): the whole frame, area-averaged to `width x height` (the
//!   aspect ratio not kept: a 640 x 480 frame is squeezed to 216 x 144), 8-bit RGB,
//!   channels-last (`[y][x][r, g, b]`), read as `value / 255`.
//! - **Network** ([`BcModel`]): four stride-2 3x3 convolutions (padding 1, leaky ReLU 0.01),
//!   flattened with their positions (where the arm is in the image is the information), a
//!   hidden linear layer with leaky ReLU, a linear output of [`BcConfig::outputs`] values.
//!   Its outputs are *normalised*: the regressed value is `mean + scale * output`, with the
//!   training labels' mean and spread saved beside the weights ([`BcModelFile`]), so every
//!   joint's error weighs alike whatever its range. Weights from a `ChaCha8Rng` seeded by
//!   [`BcConfig::seed`].
//! - **Files**: [`BC_MODEL_FILE`] (the [`BcModelFile`], JSON) and [`BC_WEIGHTS_FILE`]
//!   (burnpack) in the run's directory; other names than the graph's and the pixel model's.

use std::path::Path;

use burn::module::Module;
use burn::nn::{Linear, conv::Conv2d};
use burn::store::ModuleRecord;
use burn::tensor::activation::leaky_relu;
use burn::tensor::{Device, Tensor, TensorData};
use image::RgbImage;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::device::DeviceChoice;
use crate::error::{Error, Result};
use crate::function::{to_vec, write_atomic};
use crate::model::{
    LEAK, NumberParams, PARAM_ID_BASE, conv3x3_s2, conv3x3_s2_channels_last, linear,
    linear_with_gain,
};

/// The model's description (config and output normalisation) in its directory.
pub const BC_MODEL_FILE: &str = "bc.json";
/// The model's weights (burnpack) in its directory.
pub const BC_WEIGHTS_FILE: &str = "bc.bpk";
/// Input channels (RGB).
pub const BC_CHANNELS_IN: usize = 3;

/// Sizes of the behaviour-cloning network. Defaults and why:
/// - `input_width` 216, `input_height` 144: the thesis's resize ("216 * 144").
/// - `channels` [16, 32, 32, 64]: four stride-2 convolutions ("four-layer") take 216 x 144 to
///   14 x 9; 64 channels there give an 8064-long code.
/// - `hidden` 128: 8064 x 128 weights dominate the network (~1.1M parameters).
/// - `outputs` 7: the Gen3's joints.
/// - `seed` 0.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BcConfig {
    /// Width of the downscaled input, pixels (8..=1024).
    pub input_width: usize,
    /// Height of the downscaled input, pixels (8..=1024).
    pub input_height: usize,
    /// Output channels of the four stride-2 3x3 convolutions (each 1..=256).
    pub channels: [usize; 4],
    /// Width of the hidden fully connected layer (1..=4096).
    pub hidden: usize,
    /// Regressed values (1..=16).
    pub outputs: usize,
    /// Seed of the initial weights.
    pub seed: u64,
}

impl Default for BcConfig {
    fn default() -> Self {
        Self {
            input_width: 216,
            input_height: 144,
            channels: [16, 32, 32, 64],
            hidden: 128,
            outputs: 7,
            seed: 0,
        }
    }
}

/// A stride-2 convolution's output length for `n` inputs (padding 1).
fn halve(n: usize) -> usize {
    (n.max(1) - 1) / 2 + 1
}

impl BcConfig {
    /// Checks every field's range.
    pub fn validate(&self) -> Result<()> {
        for (field, v) in [
            ("input_width", self.input_width),
            ("input_height", self.input_height),
        ] {
            if !(8..=1024).contains(&v) {
                return Err(Error::OutOfRange {
                    field,
                    value: v as f64,
                    expected: "8..=1024",
                });
            }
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
        if !(1..=16).contains(&self.outputs) {
            return Err(Error::OutOfRange {
                field: "outputs",
                value: self.outputs as f64,
                expected: "1..=16",
            });
        }
        Ok(())
    }

    /// `(width, height)` of the last convolution's map.
    pub fn code_dims(&self) -> (usize, usize) {
        let mut d = (self.input_width, self.input_height);
        for _ in 0..4 {
            d = (halve(d.0), halve(d.1));
        }
        d
    }

    /// Length of the flattened code fed to the hidden layer.
    pub fn code_len(&self) -> usize {
        let (w, h) = self.code_dims();
        self.channels[3] * w * h
    }

    /// Values of one input: `width * height * 3`.
    pub fn input_len(&self) -> usize {
        self.input_width * self.input_height * BC_CHANNELS_IN
    }
}

/// `img` downscaled to `width x height` by exact area averaging per channel (rounded to
/// nearest), channels-last: `width * height * 3` bytes.
///
/// # Errors
/// [`Error::EmptyImage`] for an image without pixels, [`Error::OutOfRange`] for a size 0 or
/// above 4096.
pub fn downscale_rgb(img: &RgbImage, width: usize, height: usize) -> Result<Vec<u8>> {
    let (w, h) = (img.width() as usize, img.height() as usize);
    if w == 0 || h == 0 {
        return Err(Error::EmptyImage { what: "frame" });
    }
    if let Some(&v) = [width, height].iter().find(|&&v| v == 0 || v > 4096) {
        return Err(Error::OutOfRange {
            field: "downscaled size",
            value: v as f64,
            expected: "1..=4096",
        });
    }
    let cols = crate::pixel::overlaps(w, width);
    let rows = crate::pixel::overlaps(h, height);
    let raw = img.as_raw();
    let mut horizontal = vec![0u64; h * width * 3];
    for y in 0..h {
        let line = &raw[y * w * 3..(y + 1) * w * 3];
        for (x, span) in cols.iter().enumerate() {
            for c in 0..3 {
                horizontal[(y * width + x) * 3 + c] = span
                    .iter()
                    .map(|&(i, o)| o * u64::from(line[i * 3 + c]))
                    .sum::<u64>();
            }
        }
    }
    let total = (w * h) as u64;
    let mut out = vec![0u8; width * height * 3];
    for (oy, span) in rows.iter().enumerate() {
        for ox in 0..width {
            for c in 0..3 {
                let sum: u64 = span
                    .iter()
                    .map(|&(j, o)| o * horizontal[(j * width + ox) * 3 + c])
                    .sum();
                out[(oy * width + ox) * 3 + c] = ((sum + total / 2) / total).min(255) as u8;
            }
        }
    }
    Ok(out)
}

/// The network: `[B, H * W, 3]` channels-last input in `[0, 1]` -> `[B, outputs]` normalised.
#[derive(Module, Debug)]
pub struct BcModel {
    conv1: Conv2d,
    conv2: Conv2d,
    conv3: Conv2d,
    conv4: Conv2d,
    fc: Linear,
    out: Linear,
    width: usize,
    height: usize,
}

impl BcModel {
    /// A freshly initialised network for `config` (validated by the caller): He-uniform
    /// before each leaky ReLU, PyTorch's default bound for the output layer.
    pub fn new(config: &BcConfig, device: &Device) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        let [c1, c2, c3, c4] = config.channels;
        let model = Self {
            conv1: conv3x3_s2(&mut rng, BC_CHANNELS_IN, c1, device),
            conv2: conv3x3_s2(&mut rng, c1, c2, device),
            conv3: conv3x3_s2(&mut rng, c2, c3, device),
            conv4: conv3x3_s2(&mut rng, c3, c4, device),
            fc: linear_with_gain(
                &mut rng,
                config.code_len(),
                config.hidden,
                true,
                6f32.sqrt(),
                device,
            ),
            out: linear(&mut rng, config.hidden, config.outputs, true, device),
            width: config.input_width,
            height: config.input_height,
        };
        model.map(&mut NumberParams(PARAM_ID_BASE))
    }

    /// `[B, H * W, 3]` -> `[B, outputs]` (normalised values).
    pub fn forward(&self, x: Tensor<3>) -> Tensor<2> {
        let [b, _, _] = x.dims();
        let device = x.device();
        let (mut h, mut w) = (self.height, self.width);
        let mut y = x;
        for conv in [&self.conv1, &self.conv2, &self.conv3, &self.conv4] {
            let (z, ho, wo) = conv3x3_s2_channels_last(conv, y, h, w, &device);
            y = leaky_relu(z, LEAK);
            (h, w) = (ho, wo);
        }
        let [_, hw, ch] = y.dims();
        let hidden = leaky_relu(self.fc.forward(y.reshape([b, hw * ch])), LEAK);
        self.out.forward(hidden)
    }
}

/// `count` downscaled images (`count * input_len` bytes) as the network's input.
///
/// # Errors
/// [`Error::LengthMismatch`] when `bytes` is not `count * config.input_len()` long.
pub fn bc_input(
    config: &BcConfig,
    bytes: &[u8],
    count: usize,
    device: &Device,
) -> Result<Tensor<3>> {
    let len = config.input_len();
    if bytes.len() != count * len {
        return Err(Error::LengthMismatch {
            what: "bc input",
            expected: count * len,
            actual: bytes.len(),
        });
    }
    let values: Vec<f32> = bytes.iter().map(|&b| f32::from(b) / 255.0).collect();
    Ok(Tensor::<3>::from_data(
        TensorData::new(
            values,
            [
                count,
                config.input_width * config.input_height,
                BC_CHANNELS_IN,
            ],
        ),
        device,
    ))
}

/// What [`BC_MODEL_FILE`] holds: the network's sizes and how its outputs map to the
/// regressed values (`mean + scale * output`, per value).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BcModelFile {
    /// The network.
    pub config: BcConfig,
    /// Per regressed value: the training labels' mean.
    pub mean: Vec<f64>,
    /// Per regressed value: the training labels' spread (finite, > 0).
    pub scale: Vec<f64>,
}

impl BcModelFile {
    /// Checks the config and that `mean` and `scale` have one finite entry per output, every
    /// scale positive.
    pub fn validate(&self) -> Result<()> {
        self.config.validate()?;
        for (what, v) in [("bc mean", &self.mean), ("bc scale", &self.scale)] {
            if v.len() != self.config.outputs {
                return Err(Error::LengthMismatch {
                    what,
                    expected: self.config.outputs,
                    actual: v.len(),
                });
            }
        }
        if self.mean.iter().any(|m| !m.is_finite())
            || self.scale.iter().any(|s| !(s.is_finite() && *s > 0.0))
        {
            return Err(Error::NonFinite {
                what: "bc normalisation",
            });
        }
        Ok(())
    }
}

fn io_err(path: &Path, e: impl Into<std::io::Error>) -> Error {
    Error::Io {
        path: path.display().to_string(),
        source: e.into(),
    }
}

/// Saves the model's description ([`BC_MODEL_FILE`]) and weights ([`BC_WEIGHTS_FILE`]) into
/// `dir` (created if missing), each atomically.
pub fn save_bc_model(file: &BcModelFile, model: &BcModel, dir: &Path) -> Result<()> {
    file.validate()?;
    std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
    let path = dir.join(BC_MODEL_FILE);
    let json = serde_json::to_vec_pretty(file).map_err(|e| io_err(&path, e))?;
    write_atomic(&path, &json)?;
    save_bc_weights(model, &dir.join(BC_WEIGHTS_FILE))
}

/// Saves the weights (burnpack) atomically.
pub fn save_bc_weights(model: &BcModel, path: &Path) -> Result<()> {
    crate::function::save_module(model, path)
}

/// Loads weights saved by [`save_bc_weights`] into a network shaped by `config`.
pub fn load_bc_weights(config: &BcConfig, path: &Path, device: &Device) -> Result<BcModel> {
    let record =
        ModuleRecord::load(path).map_err(|e| io_err(path, std::io::Error::other(e.to_string())))?;
    BcModel::new(config, device)
        .try_load_record(record)
        .map_err(|e| io_err(path, std::io::Error::other(e.to_string())))
}

/// A trained regressor for inference: an RGB frame -> the regressed values.
#[derive(Debug)]
pub struct BcRegressor {
    file: BcModelFile,
    model: BcModel,
    device: Device,
}

impl BcRegressor {
    /// Wraps a network (the description validated).
    pub fn from_parts(file: BcModelFile, model: BcModel, device: Device) -> Result<Self> {
        file.validate()?;
        Ok(Self {
            file,
            model,
            device,
        })
    }

    /// Loads the model a trainer wrote into `dir` ([`BC_MODEL_FILE`], [`BC_WEIGHTS_FILE`]).
    pub fn load(dir: &Path, device: DeviceChoice) -> Result<Self> {
        let path = dir.join(BC_MODEL_FILE);
        let text = std::fs::read_to_string(&path).map_err(|e| io_err(&path, e))?;
        let file: BcModelFile = serde_json::from_str(&text).map_err(|e| io_err(&path, e))?;
        file.validate()?;
        let device = device.device();
        let model = load_bc_weights(&file.config, &dir.join(BC_WEIGHTS_FILE), &device)?;
        Self::from_parts(file, model, device)
    }

    /// The description (sizes, normalisation).
    pub fn file(&self) -> &BcModelFile {
        &self.file
    }

    /// The regressed values of downscaled images (`count * input_len` bytes), one `Vec` of
    /// `outputs` per image, de-normalised.
    ///
    /// # Errors
    /// As [`bc_input`]; [`Error::NonFinite`] for a non-finite output.
    pub fn predict_downscaled(&self, bytes: &[u8], count: usize) -> Result<Vec<Vec<f64>>> {
        if count == 0 {
            return Ok(Vec::new());
        }
        let x = bc_input(&self.file.config, bytes, count, &self.device)?;
        let y = to_vec(self.model.forward(x))?;
        let (mean, scale) = (&self.file.mean, &self.file.scale);
        Ok(y.chunks_exact(self.file.config.outputs)
            .map(|row| {
                row.iter()
                    .zip(mean.iter().zip(scale))
                    .map(|(&v, (m, s))| m + s * f64::from(v))
                    .collect()
            })
            .collect())
    }

    /// The regressed values of one frame (any size: downscaled first).
    pub fn predict(&self, frame: &RgbImage) -> Result<Vec<f64>> {
        let c = &self.file.config;
        let bytes = downscale_rgb(frame, c.input_width, c.input_height)?;
        self.predict_downscaled(&bytes, 1)?
            .pop()
            .ok_or(Error::NonFinite { what: "bc output" })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn downscale_averages_areas_per_channel() {
        let img = RgbImage::from_fn(4, 2, |x, _| {
            if x < 2 {
                image::Rgb([10, 20, 30])
            } else {
                image::Rgb([30, 40, 50])
            }
        });
        assert_eq!(
            downscale_rgb(&img, 2, 1).unwrap(),
            vec![10, 20, 30, 30, 40, 50]
        );
        assert_eq!(downscale_rgb(&img, 1, 1).unwrap(), vec![20, 30, 40]);
        assert!(downscale_rgb(&img, 0, 1).is_err());
    }

    #[test]
    fn the_network_maps_a_batch_and_saves_and_loads() {
        let config = BcConfig {
            input_width: 24,
            input_height: 16,
            outputs: 2,
            ..BcConfig::default()
        };
        config.validate().unwrap();
        assert_eq!(config.code_dims(), (2, 1));
        let device = DeviceChoice::Flex.device();
        let model = BcModel::new(&config, &device);
        let bytes = vec![128u8; 2 * config.input_len()];
        let y = to_vec(model.forward(bc_input(&config, &bytes, 2, &device).unwrap())).unwrap();
        assert_eq!(y.len(), 4);
        let file = BcModelFile {
            config: config.clone(),
            mean: vec![1.0, -1.0],
            scale: vec![0.5, 2.0],
        };
        let dir = std::env::temp_dir().join(format!("geotask-bc-model-{}", std::process::id()));
        save_bc_model(&file, &model, &dir).unwrap();
        let r = BcRegressor::load(&dir, DeviceChoice::Flex).unwrap();
        let p = r
            .predict_downscaled(&bytes[..config.input_len()], 1)
            .unwrap();
        assert!((p[0][0] - (1.0 + 0.5 * f64::from(y[0]))).abs() < 1e-6);
        assert!((p[0][1] - (-1.0 + 2.0 * f64::from(y[1]))).abs() < 1e-6);
        let bad = BcModelFile {
            scale: vec![0.0, 1.0],
            ..file
        };
        assert!(bad.validate().is_err());
        std::fs::remove_dir_all(dir).unwrap();
    }
}
