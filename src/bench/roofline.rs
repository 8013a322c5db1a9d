//! The core's own f32 ceiling, measured on the machine rather than taken from a spec sheet: a
//! pure FMA loop on the widest vector unit the CPU reports, with enough independent chains to
//! hide the FMA's latency, and burn's matrix product at an update's own shapes as a share of it.

use super::timing::rate_of;
use super::{BenchOptions, BenchRow};
use crate::nn::Compute;
use anyhow::Result;
use burn::tensor::{Tensor, TensorData};
use std::hint::black_box;

/// Independent FMA chains per vector register set: twice the 4-cycle latency times the two FMA
/// ports of current x86 cores, with registers to spare.
const CHAINS: usize = 16;
/// FMA steps per chain in one timed call: about 5 ms at 100 GFLOP/s with 16-lane vectors.
const STEPS: u64 = 1 << 20;

/// The vector unit the FMA loop runs on.
#[derive(Debug, Clone, Copy)]
enum Isa {
    #[cfg(target_arch = "x86_64")]
    Avx512,
    #[cfg(target_arch = "x86_64")]
    Avx2,
    /// `f32::mul_add` on plain arrays, which the compiler vectorizes where FMA is baseline
    /// (aarch64) and calls out for where it is not.
    Portable,
}

impl Isa {
    fn best() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            if is_x86_feature_detected!("avx512f") {
                return Self::Avx512;
            }
            if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
                return Self::Avx2;
            }
        }
        Self::Portable
    }

    fn name(self) -> &'static str {
        match self {
            #[cfg(target_arch = "x86_64")]
            Self::Avx512 => "avx512f",
            #[cfg(target_arch = "x86_64")]
            Self::Avx2 => "avx2+fma",
            Self::Portable => "portable mul_add",
        }
    }

    fn lanes(self) -> usize {
        match self {
            #[cfg(target_arch = "x86_64")]
            Self::Avx512 => 16,
            #[cfg(target_arch = "x86_64")]
            Self::Avx2 => 8,
            Self::Portable => 8,
        }
    }

    /// FLOPs of one [`Isa::run`]: a multiply and an add per lane, chain and step.
    fn flop_per_run(self) -> f64 {
        (2 * self.lanes() * CHAINS) as f64 * STEPS as f64
    }

    /// `x <- x * a + b` on every chain for `STEPS` steps; the sum, so that nothing is elided.
    fn run(self, a: f32, b: f32) -> f32 {
        match self {
            // SAFETY: `best` picked these only where the CPU reports the features.
            #[cfg(target_arch = "x86_64")]
            Self::Avx512 => unsafe { fma_avx512(a, b) },
            #[cfg(target_arch = "x86_64")]
            Self::Avx2 => unsafe { fma_avx2(a, b) },
            Self::Portable => fma_portable(a, b),
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn fma_avx512(a: f32, b: f32) -> f32 {
    use std::arch::x86_64::*;
    let (a, b) = (_mm512_set1_ps(a), _mm512_set1_ps(b));
    let mut chains = [_mm512_setzero_ps(); CHAINS];
    for _ in 0..STEPS {
        for x in &mut chains {
            *x = _mm512_fmadd_ps(*x, a, b);
        }
    }
    let total = chains
        .into_iter()
        .fold(_mm512_setzero_ps(), |s, x| _mm512_add_ps(s, x));
    _mm512_reduce_add_ps(total)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn fma_avx2(a: f32, b: f32) -> f32 {
    use std::arch::x86_64::*;
    let (a, b) = (_mm256_set1_ps(a), _mm256_set1_ps(b));
    // 16 chains fill the 16 ymm registers; two more hold a and b, so the loop spills a little.
    let mut chains = [_mm256_setzero_ps(); CHAINS];
    for _ in 0..STEPS {
        for x in &mut chains {
            *x = _mm256_fmadd_ps(*x, a, b);
        }
    }
    let mut lanes = [0f32; 8];
    let total = chains
        .into_iter()
        .fold(_mm256_setzero_ps(), |s, x| _mm256_add_ps(s, x));
    // SAFETY: `lanes` holds the 8 floats the store writes.
    unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), total) };
    lanes.iter().sum()
}

fn fma_portable(a: f32, b: f32) -> f32 {
    let mut chains = [[0f32; 8]; CHAINS];
    for _ in 0..STEPS {
        for chain in &mut chains {
            for x in chain.iter_mut() {
                *x = x.mul_add(a, b);
            }
        }
    }
    chains.iter().flatten().sum()
}

/// The FMA peak of one core in GFLOP/s, and the vector unit it was measured on.
pub(super) fn fma_peak(options: &BenchOptions) -> (f64, &'static str) {
    let isa = Isa::best();
    // x converges to b / (1 - a) = 1: no overflow, no subnormal.
    let (a, b) = (black_box(0.999_999_f32), black_box(1e-6_f32));
    let runs = rate_of(options, 1, || {
        black_box(isa.run(a, b));
    });
    (runs * isa.flop_per_run() / 1e9, isa.name())
}

/// The `roofline` group: the FMA peak, then burn's matrix product (no autodiff) at the shapes of
/// a TD3 update's critic at HalfCheetah's dimensions (batch 256, 17 + 6 inputs, 256-256 nets)
/// and at 1024 square, each as a share of that peak.
pub(super) fn rows(options: &BenchOptions, peak: f64, isa: &str) -> Result<Vec<BenchRow>> {
    let device = Compute::new(options.device)?.plain;
    let mut rows = vec![BenchRow::new(
        format!("f32 FMA peak, one core ({isa}, {CHAINS} chains)"),
        peak,
        "GFLOP/s",
    )];
    let shapes = [
        (256, 23, 256, "the critic's first layer"),
        (256, 256, 256, "a hidden layer"),
        (256, 256, 1, "the critic's output"),
        (1024, 1024, 1024, "square"),
    ];
    for (m, k, n, what) in shapes {
        let matrix = |rows: usize, cols: usize| {
            let values: Vec<f32> = (0..rows * cols).map(|i| (i % 7) as f32 * 0.1).collect();
            Tensor::<2>::from_data(TensorData::new(values, [rows, cols]), &device)
        };
        let (lhs, rhs) = (matrix(m, k), matrix(k, n));
        let products = rate_of(options, 1, || {
            // Reading one value back waits for the product on asynchronous devices.
            let product = lhs.clone().matmul(rhs.clone());
            black_box(product.slice([0..1, 0..1]).into_data());
        });
        let gflops = products * (2 * m * k * n) as f64 / 1e9;
        rows.push(
            BenchRow::new(
                format!("burn matmul {m}x{k} * {k}x{n} ({what})"),
                gflops,
                "GFLOP/s",
            )
            .share_of(peak),
        );
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_fma_kernel_runs_every_lane_of_every_chain() {
        // x <- x / 2 + 1/2 from 0 reaches 1 exactly, so the sum counts the lanes that ran.
        for isa in [Isa::best(), Isa::Portable] {
            let lanes = (isa.lanes() * CHAINS) as f32;
            assert_eq!(isa.run(0.5, 0.5), lanes, "{}", isa.name());
            assert_eq!(isa.flop_per_run(), 2.0 * f64::from(lanes) * STEPS as f64);
        }
    }
}
