//! `savo-bench`: throughput of the hot paths, single-threaded, with the targets beside them. A
//! program of its own over the library, so that the library holds no benchmark.
//!
//! Each measurement is repeated and the median printed (noise between runs here is ~15%).
//! Arithmetic rows (updates, matrix products) are set against the core's own FMA peak,
//! measured in the same run (`roofline`).

mod checkpoint;
mod e2e;
mod knn;
mod mujoco;
mod roofline;
mod subnormals;
mod timing;
mod training;
mod updates;

use anyhow::Result;
use clap::Parser;
use savo::catalog::Catalog;
use savo::env::Task;
use savo::nn::DeviceKind;
use std::cell::OnceCell;
use std::process::ExitCode;
use std::sync::Arc;

// The allocator `savo-sweep` runs its jobs with, so that the rows time what a sweep runs.
#[global_allocator]
static ALLOCATOR: savo::memory::CountingAllocator = savo::memory::CountingAllocator;

/// Measure training throughput (single thread) against the targets.
#[derive(Parser)]
#[command(name = "savo-bench", version)]
struct Args {
    /// Seconds per measurement.
    #[arg(long, default_value_t = 3.0)]
    seconds: f64,
    /// Repeats per measurement (the median is printed).
    #[arg(long, default_value_t = 3)]
    repeats: usize,
    /// Compute backend for the network rows.
    #[arg(long, value_enum, default_value_t = DeviceKind::Flex)]
    device: DeviceKind,
    /// Only these groups of rows (repeatable): roofline, updates, pendulum, mujoco, knn,
    /// methods, discrete, checkpoint, e2e, subnormals.
    #[arg(long, value_parser = clap::builder::PossibleValuesParser::new(GROUPS))]
    only: Vec<String>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let Args {
        seconds,
        repeats,
        device,
        ref only,
    } = args;
    println!("savo bench: single thread, median of {repeats} x {seconds}s, device {device}");
    let options = BenchOptions {
        seconds,
        repeats,
        device,
        only: only.clone(),
        catalog: Catalog::builtin(),
    };
    match run(&options) {
        Ok(_) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

#[derive(Debug, Clone)]
pub struct BenchOptions {
    /// Seconds per measurement.
    pub seconds: f64,
    pub repeats: usize,
    pub device: DeviceKind,
    /// Run only the groups whose name contains one of these (all when empty).
    pub only: Vec<String>,
    /// The methods and tasks the rows run.
    pub catalog: Arc<Catalog>,
}

/// The groups of rows, by name, for `--only`.
pub const GROUPS: &[&str] = &[
    "roofline",
    "updates",
    "pendulum",
    "mujoco",
    "knn",
    "methods",
    "discrete",
    "checkpoint",
    "e2e",
    "subnormals",
];

/// One printed row.
#[derive(Debug, Clone)]
pub struct BenchRow {
    pub name: String,
    pub rate: f64,
    pub unit: &'static str,
    pub target: Option<Target>,
    pub arithmetic: Option<Arithmetic>,
}

/// A row's arithmetic against the core's FMA peak (GFLOP/s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Arithmetic {
    /// A rate of units (updates) of `flop` FLOPs each.
    PerUnit { flop: f64, peak: f64 },
    /// A rate that is itself GFLOP/s.
    Rate { peak: f64 },
}

/// What a row should reach.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Target {
    AtLeast(f64),
    /// For ratios of cost, where less is better.
    AtMost(f64),
}

impl BenchRow {
    pub fn new(name: impl Into<String>, rate: f64, unit: &'static str) -> Self {
        Self {
            name: name.into(),
            rate,
            unit,
            target: None,
            arithmetic: None,
        }
    }

    /// Units of `flop` FLOPs each, against a `peak` of GFLOP/s.
    pub fn of_peak(mut self, flop: f64, peak: f64) -> Self {
        self.arithmetic = Some(Arithmetic::PerUnit { flop, peak });
        self
    }

    /// A GFLOP/s rate against a `peak` of GFLOP/s.
    pub fn share_of(mut self, peak: f64) -> Self {
        self.arithmetic = Some(Arithmetic::Rate { peak });
        self
    }

    pub fn at_least(mut self, target: f64) -> Self {
        self.target = Some(Target::AtLeast(target));
        self
    }

    pub fn at_most(mut self, target: f64) -> Self {
        self.target = Some(Target::AtMost(target));
        self
    }
}

impl std::fmt::Display for BenchRow {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let decimals = match self.unit {
            "recall" | "%" => 3,
            "x" => 2,
            _ => 1,
        };
        write!(
            f,
            "{:<60} {:>10.*} {}",
            self.name, decimals, self.rate, self.unit
        )?;
        match self.arithmetic {
            Some(Arithmetic::PerUnit { flop, peak }) => {
                let gflops = self.rate * flop / 1e9;
                let share = 100.0 * gflops / peak;
                write!(
                    f,
                    "   [{:.3} GFLOP each: {gflops:.1} GFLOP/s, {share:.1}% of peak]",
                    flop / 1e9
                )?;
            }
            Some(Arithmetic::Rate { peak }) => {
                write!(f, "   [{:.1}% of peak]", 100.0 * self.rate / peak)?;
            }
            None => {}
        }
        match self.target {
            Some(Target::AtLeast(t)) => {
                let verdict = if self.rate >= t { "ok" } else { "BELOW TARGET" };
                write!(f, "   (target >= {t}: {verdict})")
            }
            Some(Target::AtMost(t)) => {
                let verdict = if self.rate <= t { "ok" } else { "ABOVE TARGET" };
                write!(f, "   (target <= {t}: {verdict})")
            }
            None => Ok(()),
        }
    }
}

/// Runs every benchmark, printing each row as it completes.
pub fn run(options: &BenchOptions) -> Result<Vec<BenchRow>> {
    let single = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    single.install(|| {
        let mut rows = Vec::new();
        let mut emit = |group: Vec<BenchRow>| {
            for row in group {
                println!("{row}");
                rows.push(row);
            }
        };
        let wanted = |group: &str| {
            options.only.is_empty() || options.only.iter().any(|o| group.contains(o.as_str()))
        };
        // Measured once, when the first row that is set against it runs.
        let peak = OnceCell::new();
        let peak = || *peak.get_or_init(|| roofline::fma_peak(options));
        if wanted("roofline") {
            emit(roofline::rows(options, peak())?);
        }
        if wanted("updates") {
            emit(updates::rows(options, peak())?);
        }
        if wanted("pendulum") {
            emit(training::pendulum_rows(options)?);
        }
        if wanted("mujoco") {
            for task in [Task::Hopper, Task::Humanoid] {
                emit(mujoco::mujoco_rows(task, options)?);
            }
        }
        if wanted("knn") {
            emit(knn::knn_rows(options)?);
            for items in ["recsim-100k", "recsim-500k"] {
                emit(knn::ivf_rows(items, options)?);
            }
        }
        if wanted("methods") {
            for method in options.catalog.methods().names() {
                let k = if method == "td3" { 1 } else { 3 };
                emit(vec![
                    updates::method_row(method, k, options, peak())?,
                    training::end_to_end(method, k, options)?,
                ]);
            }
        }
        if wanted("discrete") {
            emit(training::discrete_rows(options)?);
        }
        if wanted("e2e") {
            emit(e2e::side_by_side(options, peak())?);
        }
        if wanted("subnormals") {
            emit(subnormals::rows(options)?);
        }
        if wanted("checkpoint") {
            emit(checkpoint::checkpoint_rows(options)?);
        }
        Ok(rows)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_arithmetic_row_prints_its_flops_and_its_share_of_the_peak() {
        let update = BenchRow::new("an update", 100.0, "updates/s").of_peak(4e8, 80.0);
        let text = update.to_string();
        assert!(
            text.contains("[0.400 GFLOP each: 40.0 GFLOP/s, 50.0% of peak]"),
            "{text}"
        );
        let product = BenchRow::new("a product", 20.0, "GFLOP/s").share_of(80.0);
        assert!(product.to_string().ends_with("[25.0% of peak]"));
    }
}
