//! The core's own f32 ceiling, measured on the machine rather than taken from a spec sheet: a
//! pure FMA loop on the widest vector unit the CPU reports, with enough independent chains to
//! hide the FMA's latency, and burn's matrix product at an update's own shapes as a share of it.

use super::timing::rate_of;
use super::{BenchOptions, BenchRow};
use anyhow::Result;
use burn::tensor::{Tensor, TensorData};
use savo::nn::Compute;
use std::hint::black_box;

/// FMA steps per chain in one timed call: a few ms at 100 GFLOP/s.
const STEPS: u64 = 1 << 20;
/// Independent chains per kernel: at least the FMA's latency (4 cycles) times its ports (2) on
/// current cores, and no more than leaves two registers for `a` and `b` (16 of AVX-512's 32
/// zmm, 12 of AVX2's 16 ymm, 16 of NEON's 32 four-lane registers for the portable loop).
#[cfg(target_arch = "x86_64")]
const AVX512_CHAINS: usize = 16;
#[cfg(target_arch = "x86_64")]
const AVX2_CHAINS: usize = 12;
const PORTABLE_CHAINS: usize = 16;
const PORTABLE_LANES: usize = 4;

/// The vector unit an FMA loop runs on.
#[derive(Debug, Clone, Copy, PartialEq)]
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
    /// Every vector unit this CPU runs, widest first (the portable loop only where there is
    /// no other).
    fn available() -> Vec<Self> {
        let mut found = Vec::new();
        #[cfg(target_arch = "x86_64")]
        {
            if is_x86_feature_detected!("avx512f") {
                found.push(Self::Avx512);
            }
            if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
                found.push(Self::Avx2);
            }
        }
        if found.is_empty() {
            found.push(Self::Portable);
        }
        found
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

    /// Lanes times chains: the FMAs of one step.
    fn width(self) -> usize {
        match self {
            #[cfg(target_arch = "x86_64")]
            Self::Avx512 => 16 * AVX512_CHAINS,
            #[cfg(target_arch = "x86_64")]
            Self::Avx2 => 8 * AVX2_CHAINS,
            Self::Portable => PORTABLE_LANES * PORTABLE_CHAINS,
        }
    }

    /// FLOPs of one [`Isa::run`]: a multiply and an add per lane, chain and step.
    fn flop_per_run(self) -> f64 {
        2.0 * self.width() as f64 * STEPS as f64
    }

    /// `x <- x * a + b` on every lane of every chain for `STEPS` steps; the sum, so that
    /// nothing is elided.
    fn run(self, a: f32, b: f32) -> f32 {
        match self {
            // SAFETY: `available` lists these only where the CPU reports their features.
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
    // Opaque starting values, so that the compiler cannot fold identical chains into one.
    let mut chains = black_box([_mm512_setzero_ps(); AVX512_CHAINS]);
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
    let mut chains = black_box([_mm256_setzero_ps(); AVX2_CHAINS]);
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
    let mut chains = black_box([[0f32; PORTABLE_LANES]; PORTABLE_CHAINS]);
    for _ in 0..STEPS {
        for chain in &mut chains {
            for x in chain.iter_mut() {
                *x = x.mul_add(a, b);
            }
        }
    }
    chains.iter().flatten().sum()
}

/// One core's FMA rate on `isa`, in GFLOP/s.
fn fma_rate(isa: Isa, options: &BenchOptions) -> f64 {
    let runs = rate_of(options, 1, || {
        // x converges to b / (1 - a) = 1: no overflow, no subnormal; opaque, so that each
        // call runs.
        black_box(isa.run(black_box(0.999_999), black_box(1e-6)));
    });
    runs * isa.flop_per_run() / 1e9
}

/// The FMA peak of one core in GFLOP/s: the fastest of its vector units.
pub(super) fn fma_peak(options: &BenchOptions) -> f64 {
    fma_rate(Isa::available()[0], options)
}

/// Products per read-back in the matrix-product rows: the read-back (which waits for an
/// asynchronous device) would otherwise weigh as much as a small product.
const PRODUCTS_PER_SYNC: usize = 16;

/// The `roofline` group: the FMA rate of every vector unit (the first is the peak the other
/// rows are set against), then burn's matrix product (no autodiff) at the shapes of a TD3
/// update's critic at HalfCheetah's dimensions (batch 256, 17 + 6 inputs, 256-256 nets) and
/// at 1024 square, each as a share of `peak`.
pub(super) fn rows(options: &BenchOptions, peak: f64) -> Result<Vec<BenchRow>> {
    let mut rows = Vec::new();
    for (i, isa) in Isa::available().into_iter().enumerate() {
        let gflops = if i == 0 { peak } else { fma_rate(isa, options) };
        let role = match (i, isa) {
            (0, _) => "the peak",
            #[cfg(target_arch = "x86_64")]
            (_, Isa::Avx2) => "the widest burn's gemm uses without the `avx512` feature",
            _ => "narrower",
        };
        let name = format!("f32 FMA, one core, {} ({role})", isa.name());
        let row = BenchRow::new(name, gflops, "GFLOP/s");
        rows.push(if i == 0 { row } else { row.share_of(peak) });
    }
    let device = Compute::new(options.device)?.plain;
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
        let products = rate_of(options, PRODUCTS_PER_SYNC, || {
            let mut last = None;
            for _ in 0..PRODUCTS_PER_SYNC {
                last = Some(lhs.clone().matmul(rhs.clone()));
            }
            let last = last.expect("at least one product");
            black_box(last.slice([0..1, 0..1]).into_data());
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
        let mut kernels = Isa::available();
        kernels.push(Isa::Portable);
        for isa in kernels {
            let width = isa.width() as f32;
            assert_eq!(isa.run(0.5, 0.5), width, "{}", isa.name());
            assert_eq!(isa.flop_per_run(), 2.0 * f64::from(width) * STEPS as f64);
        }
    }
}
