//! The task function's sizes and feature contract, a burn `#[derive(Config)]` saved as
//! `config.json` beside the weights (DECISIONS §33: a model carries its constraint type, sizes and
//! feature settings, and refuses features of other settings).

use crate::error::Error;
use burn::config::Config;
use geotask_geometry::ConstraintKind;

/// The node encoder `phi` (thesis 5.4.2, Table 5.1; DECISIONS §10).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum EncoderKind {
    /// The deep-feature graph: a small CNN over the grey patch.
    #[cfg_attr(feature = "clap", value(name = "deep"))]
    Deep,
    /// ORB-graph: a linear map of the 256 BRIEF bits (as floats in {0, 1}).
    #[cfg_attr(feature = "clap", value(name = "orb"))]
    Orb,
    /// SIFT-graph: a linear map of the 128-long SIFT-style descriptor.
    #[cfg_attr(feature = "clap", value(name = "sift"))]
    Sift,
}

impl EncoderKind {
    /// All encoders.
    pub const ALL: [EncoderKind; 3] = [Self::Deep, Self::Orb, Self::Sift];

    /// Name as on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Deep => "deep",
            Self::Orb => "orb",
            Self::Sift => "sift",
        }
    }
}

/// How the deep encoder's patches are normalised before the first convolution.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum PatchNorm {
    /// Each patch to zero mean and unit deviation (descriptor networks' practice): the
    /// encoder sees contrast, not brightness (docs/LEARNING.md, "Defaults").
    #[default]
    Standardise,
    /// Intensities shifted to zero at mid-grey and scaled by 4 (`4 (v - 0.5)`): a patch's
    /// brightness, contrast and colour reach the encoder (issue 18's lead "Colour").
    Absolute,
}

/// Sizes of the task function. Defaults are a CPU-sized network (hidden 32, K = 3: a
/// 60-keypoint PP frame ranks in ~9 ms on one core, docs/LEARNING.md); the
/// thesis's sizes (K = 5, hidden 512) are `.with_layers(5).with_hidden(512)`.
///
/// `input_dim` is the length of one node's input row: `patch_channels x patch_side^2` for
/// [`EncoderKind::Deep`], the descriptor length (256 BRIEF bits, 128 SIFT-style) for the
/// others.
#[derive(Config, Debug, PartialEq)]
pub struct TaskFnConfig {
    /// The constraint type whose graph prior the encoder runs on.
    pub constraint: ConstraintKind,
    /// The node encoder.
    pub encoder: EncoderKind,
    /// Length of one node input row.
    pub input_dim: usize,
    /// Hash of the feature-extraction settings the model is trained on (see
    /// [`TaskFnConfig::check_features`]).
    pub feature_settings: u64,
    /// Hidden size of node states and of the embedding `z` (d = hidden).
    #[config(default = 32)]
    pub hidden: usize,
    /// Message-passing layers K.
    #[config(default = 3)]
    pub layers: usize,
    /// Side of the square patch (deep encoder), in samples.
    #[config(default = 20)]
    pub patch_side: usize,
    /// Channels of a patch (deep encoder; [`TaskFnConfig::channels`]): `None` or 1 grey, 3
    /// colour (thesis 7.2.2's `c`); a row is the patch's planes one after the other.
    /// Optional so a `config.json` written before colour existed still reads (as grey).
    pub patch_channels: Option<usize>,
    /// How patches are normalised (deep encoder; [`TaskFnConfig::norm`]); `None` is
    /// [`PatchNorm::Standardise`], what every earlier model was trained with.
    pub patch_norm: Option<PatchNorm>,
    /// Channels of the three stride-2 3x3 convolutions of the deep encoder.
    #[config(default = "[16, 32, 64]")]
    pub cnn_channels: [usize; 3],
    /// Number of top instances that count as "selected" (top-p).
    #[config(default = 1)]
    pub top_p: usize,
    /// Keypoint cap of the admissible space.
    #[config(default = 60)]
    pub max_keypoints: usize,
    /// Segment cap of the admissible space.
    #[config(default = 64)]
    pub max_segments: usize,
    /// The selector's output is `b = B tanh((raw - mean raw) / B)` over the frame's instances,
    /// with `B` = this bound (0: unbounded, `b = raw`). Unbounded, VGS-IL's logits grew without
    /// limit once the softmax sharpened (GCR terms in the thousands, docs/LEARNING.md); the
    /// centring keeps a common offset (to which the softmax is blind) from drifting every
    /// instance into the flat tails. `B = 10` still lets one instance take all but
    /// `~N e^-20` of the weight.
    #[config(default = 10.0)]
    pub logit_bound: f64,
}

impl TaskFnConfig {
    /// Channels of a patch: [`TaskFnConfig::patch_channels`], 1 when unset.
    pub fn channels(&self) -> usize {
        self.patch_channels.unwrap_or(1)
    }

    /// The patch normalisation: [`TaskFnConfig::patch_norm`], standardised when unset.
    pub fn norm(&self) -> PatchNorm {
        self.patch_norm.unwrap_or_default()
    }

    /// Checks every size: hidden and channels in `1..=4096`, layers in `1..=16`, top_p >= 1,
    /// caps valid for the admissible space, patch channels in `1..=16` and `input_dim ==
    /// patch_channels x patch_side^2` for the deep encoder.
    pub fn validate(&self) -> crate::Result<()> {
        let range = |field: &'static str, v: usize, lo: usize, hi: usize| {
            if v < lo || v > hi {
                Err(Error::OutOfRange {
                    field,
                    value: v as f64,
                    expected: "see TaskFnConfig::validate",
                })
            } else {
                Ok(())
            }
        };
        range("hidden", self.hidden, 1, 4096)?;
        range("layers", self.layers, 1, 16)?;
        range("top_p", self.top_p, 1, 65535)?;
        range("input_dim", self.input_dim, 1, 1 << 16)?;
        if !(self.logit_bound.is_finite() && self.logit_bound >= 0.0) {
            return Err(Error::OutOfRange {
                field: "logit_bound",
                value: self.logit_bound,
                expected: "finite and >= 0",
            });
        }
        for c in self.cnn_channels {
            range("cnn_channels", c, 1, 4096)?;
        }
        geotask_geometry::AdmissibleParams::new(self.max_keypoints, self.max_segments)?;
        if self.encoder == EncoderKind::Deep {
            range("patch_side", self.patch_side, 4, 256)?;
            range("patch_channels", self.channels(), 1, 16)?;
            let expected = self.channels() * self.patch_side * self.patch_side;
            if self.input_dim != expected {
                return Err(Error::LengthMismatch {
                    what: "input_dim vs patch_channels x patch_side^2 (deep encoder)",
                    expected,
                    actual: self.input_dim,
                });
            }
        }
        Ok(())
    }

    /// The admissible-space caps.
    pub fn admissible(&self) -> crate::Result<geotask_geometry::AdmissibleParams> {
        Ok(geotask_geometry::AdmissibleParams::new(
            self.max_keypoints,
            self.max_segments,
        )?)
    }

    /// Refuses features computed with other settings (typed [`Error::FeatureSettings`]).
    pub fn check_features(&self, found: u64) -> crate::Result<()> {
        if found == self.feature_settings {
            Ok(())
        } else {
            Err(Error::FeatureSettings {
                expected: self.feature_settings,
                found,
                detail: "re-extract the features with the model's settings".to_owned(),
            })
        }
    }
}
