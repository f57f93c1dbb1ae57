//! The burn device as a runtime choice: `ndarray` (the design card's CPU backend, the default)
//! or `flex` (burn 0.22's pure-Rust CPU backend). burn 0.22 deprecates ndarray; this is the one
//! place in the project that names it, so the deprecation is confined here.

use burn::tensor::Device;

/// Which CPU backend runs the task function.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum DeviceChoice {
    /// burn-ndarray (deprecated in burn 0.22, still the design card's backend). Default.
    #[cfg_attr(feature = "clap", value(name = "ndarray"))]
    #[default]
    Ndarray,
    /// burn-flex, pure Rust.
    #[cfg_attr(feature = "clap", value(name = "flex"))]
    Flex,
}

impl DeviceChoice {
    /// Both choices, for benchmarks.
    pub const ALL: [DeviceChoice; 2] = [Self::Ndarray, Self::Flex];

    /// The plain (inference) device.
    pub fn device(self) -> Device {
        match self {
            // The deprecation is accepted here, and only here: DECISIONS §11 keeps ndarray selectable.
            #[allow(deprecated)]
            Self::Ndarray => Device::ndarray(),
            Self::Flex => Device::flex(),
        }
    }

    /// The same device with autodiff enabled (training).
    pub fn autodiff(self) -> Device {
        self.device().autodiff()
    }

    /// The choice's name as on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Ndarray => "ndarray",
            Self::Flex => "flex",
        }
    }
}
