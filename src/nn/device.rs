//! Where the networks run: burn's `flex` CPU backend by default, `wgpu` behind a cargo feature.

use burn::tensor::Device;
use serde::{Deserialize, Serialize};
use std::fmt;

/// The compute backend, chosen at run time (`--device`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum DeviceKind {
    /// burn-flex on the CPU: fastest here for the small nets of RL.
    #[default]
    Flex,
    /// burn-wgpu on the default GPU adapter (build with `--features wgpu`).
    Wgpu,
}

impl fmt::Display for DeviceKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Flex => "flex",
            Self::Wgpu => "wgpu",
        })
    }
}

/// The pair of devices an agent uses: one recording gradients, one for targets and acting.
#[derive(Debug, Clone)]
pub struct Compute {
    /// Autodiff device: online networks and their losses.
    pub train: Device,
    /// The same device without autodiff: target networks, acting, evaluation.
    pub plain: Device,
}

impl Compute {
    pub fn new(kind: DeviceKind) -> Result<Self, String> {
        let plain = match kind {
            DeviceKind::Flex => Device::flex(),
            #[cfg(feature = "wgpu")]
            DeviceKind::Wgpu => Device::wgpu(burn::tensor::DeviceKind::DefaultDevice),
            #[cfg(not(feature = "wgpu"))]
            DeviceKind::Wgpu => {
                return Err(
                    "device `wgpu` is not compiled in: rebuild with `cargo build --release --features wgpu`"
                        .into(),
                );
            }
        };
        Ok(Self {
            train: plain.clone().autodiff(),
            plain,
        })
    }
}
