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

impl DeviceKind {
    /// The numeric path a job runs on, as `jobs.device` records it: the device; on `flex`
    /// whether its matrix products take gemm's AVX-512 kernels (the `avx512` feature on a CPU
    /// with avx512f), whose sums round differently from the default's AVX2 kernels; and the CPU.
    /// The same binary has given different curves on two CPUs (docs/performance.md), so a
    /// curve is reproducible on the CPU it names.
    pub fn numeric_path(self) -> String {
        let device = self.device_path();
        match cpu_identity() {
            Some(cpu) => format!("{device} on {cpu}"),
            None => device,
        }
    }

    fn device_path(self) -> String {
        let avx512_gemm = cfg!(all(feature = "avx512", target_arch = "x86_64")) && {
            #[cfg(target_arch = "x86_64")]
            {
                is_x86_feature_detected!("avx512f")
            }
            #[cfg(not(target_arch = "x86_64"))]
            {
                false
            }
        };
        match (self, avx512_gemm) {
            (Self::Flex, true) => "flex+avx512-gemm".to_string(),
            _ => self.to_string(),
        }
    }
}

/// The CPU's vendor, family and model as CPUID reports them (x86-64 only).
fn cpu_identity() -> Option<String> {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::__cpuid;
        let (vendor, signature) = (__cpuid(0), __cpuid(1).eax);
        let name: Vec<u8> = [vendor.ebx, vendor.edx, vendor.ecx]
            .iter()
            .flat_map(|r| r.to_le_bytes())
            .collect();
        let (base_family, base_model) = ((signature >> 8) & 0xf, (signature >> 4) & 0xf);
        let family = base_family
            + if base_family == 0xf {
                (signature >> 20) & 0xff
            } else {
                0
            };
        let model = base_model
            + if base_family == 0x6 || base_family == 0xf {
                ((signature >> 16) & 0xf) << 4
            } else {
                0
            };
        Some(format!(
            "{} family {family} model {model}",
            String::from_utf8_lossy(&name)
        ))
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        None
    }
}

/// Flush-to-zero and denormals-are-zero on this thread while alive (`flush_denormals`): on
/// x86-64 an operation on a subnormal float takes a slow microcode path. Adam flushes its own
/// subnormal moments (`nn::optim`, bit for bit); this flushes everything else (products,
/// activations) and changes curves. Dropping it puts the thread's previous mode back (pool
/// threads run other jobs next).
///
/// **Outside Rust's guarantees.** std documents changing MXCSR's FTZ/DAZ bits
/// (`_mm_setcsr`) as undefined behaviour: the compiler assumes the default float environment
/// and may fold float operations at compile time under it, so code can see two modes at once.
/// What it can break here is the value of float arithmetic that meets subnormals, which is why
/// the option is off by default, documented as changing curves, and off in every committed
/// sweep; its gain is measured in `savo-bench`.
pub struct FlushDenormals {
    #[cfg(target_arch = "x86_64")]
    previous: u32,
}

/// MXCSR's flush-to-zero (bit 15) and denormals-are-zero (bit 6).
#[cfg(target_arch = "x86_64")]
const FTZ_DAZ: u32 = 0x8040;

impl FlushDenormals {
    /// Flushes when `flush` and makes sure the thread does not when not (a job a rayon
    /// thread takes up while it waits inside another runs in its own mode). Configs ask for
    /// flushing on x86-64 only.
    pub fn set(flush: bool) -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            #[allow(deprecated)] // no stable replacement reaches MXCSR
            // SAFETY (not a proof): MXCSR is this thread's, so no other thread is touched; but Rust
            // does not model the float mode (std calls changing it undefined behaviour), so
            // results may mix the two modes where the compiler folded constants. The type's doc
            // says what that means for a job.
            let previous = unsafe {
                let previous = std::arch::x86_64::_mm_getcsr();
                let mode = if flush {
                    previous | FTZ_DAZ
                } else {
                    previous & !FTZ_DAZ
                };
                std::arch::x86_64::_mm_setcsr(mode);
                previous
            };
            Self { previous }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            assert!(!flush, "flush_denormals is validated for x86-64 only");
            Self {}
        }
    }
}

impl Drop for FlushDenormals {
    fn drop(&mut self) {
        #[cfg(target_arch = "x86_64")]
        #[allow(deprecated)]
        // SAFETY: restores this thread's float mode as it was.
        unsafe {
            std::arch::x86_64::_mm_setcsr(self.previous)
        };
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

/// Why a device cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum DeviceError {
    #[error("device `{0}` is not compiled in: rebuild with `cargo build --release --features {0}`")]
    NotCompiledIn(&'static str),
}

impl Compute {
    pub fn new(kind: DeviceKind) -> Result<Self, DeviceError> {
        let plain = match kind {
            DeviceKind::Flex => Device::flex(),
            #[cfg(feature = "wgpu")]
            DeviceKind::Wgpu => Device::wgpu(burn::tensor::DeviceKind::DefaultDevice),
            #[cfg(not(feature = "wgpu"))]
            DeviceKind::Wgpu => return Err(DeviceError::NotCompiledIn("wgpu")),
        };
        Ok(Self {
            train: plain.clone().autodiff(),
            plain,
        })
    }
}

#[cfg(test)]
mod path_tests {
    use super::*;

    #[test]
    #[cfg(not(feature = "avx512"))]
    fn the_default_build_records_the_device_and_the_cpu() {
        let flex = DeviceKind::Flex.numeric_path();
        let wgpu = DeviceKind::Wgpu.numeric_path();
        match cpu_identity() {
            Some(cpu) => {
                assert!(cpu.contains(" family ") && cpu.contains(" model "), "{cpu}");
                assert_eq!(flex, format!("flex on {cpu}"));
                assert_eq!(wgpu, format!("wgpu on {cpu}"));
            }
            None => assert_eq!((flex.as_str(), wgpu.as_str()), ("flex", "wgpu")),
        }
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;

    #[test]
    #[allow(deprecated)]
    fn flushing_denormals_holds_while_alive_and_restores_the_mode() {
        // SAFETY: reading this thread's MXCSR; its low 6 bits are sticky exception flags.
        let mode = || unsafe { std::arch::x86_64::_mm_getcsr() } & !0x3f;
        let before = mode();
        let tiny = std::hint::black_box(f32::MIN_POSITIVE);
        {
            let _flush = FlushDenormals::set(true);
            assert_eq!(mode() & FTZ_DAZ, FTZ_DAZ);
            assert_eq!(
                std::hint::black_box(tiny) / 4.0,
                0.0,
                "a subnormal result is flushed"
            );
        }
        assert_eq!(mode(), before);
        assert!(std::hint::black_box(tiny) / 4.0 > 0.0);
        // A job that does not flush, taken up inside one that does, runs unflushed.
        let _outer = FlushDenormals::set(true);
        {
            let _inner = FlushDenormals::set(false);
            assert_eq!(mode() & FTZ_DAZ, 0);
        }
        assert_eq!(mode() & FTZ_DAZ, FTZ_DAZ);
    }
}
