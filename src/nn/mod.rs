//! Neural-network building blocks on burn 0.22 shared by every agent.
//!
//! Weights are drawn from the job's own seeded generator (PyTorch's default `nn.Linear` init),
//! never from burn's global one, so parallel jobs in one process stay reproducible.

mod actor_critic;
mod device;
pub mod flops;
mod optim;
mod successive;
mod target;

pub use actor_critic::{Actor, GaussianPolicy, TwinCritic};
pub use device::{Compute, DeviceError, DeviceKind, FlushDenormals};
pub use optim::{MomentCensus, Optim, count_moments, moment_census};
pub use successive::{
    ConditionedMlp, Conditioning, DeepSet, SuccessiveActor, SuccessiveCritic, Summary, SummaryKind,
};
pub use target::soft_update;

use burn::module::{Module, ModuleMapper, Param};
use burn::nn::{LayerNorm, LayerNormConfig, Linear};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};
use rand::Rng;

/// A fully connected net: Linear layers with ReLU between them, none after the last; with
/// `with_final_norm`, a LayerNorm on the last hidden layer's output.
#[derive(Module, Debug)]
pub struct Mlp {
    layers: Vec<Linear>,
    norm: Option<LayerNorm>,
}

impl Mlp {
    /// `input -> hidden[0] -> ... -> output`, initialized as PyTorch's `nn.Linear`.
    pub fn new(
        input: usize,
        hidden: &[usize],
        output: usize,
        rng: &mut impl Rng,
        device: &Device,
    ) -> Self {
        Self {
            layers: layer_stack(input, hidden, output, rng, device),
            norm: None,
        }
    }

    /// The net with a LayerNorm (gain 1, bias 0) before its output layer, as the authors'
    /// actors (`WOLP_if_actor_norm_final`).
    pub fn with_final_norm(mut self, device: &Device) -> Self {
        self.norm = Some(final_norm(&self.layers, device));
        self
    }

    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        self.forward_any(x)
    }

    /// The same layers on a [batch, set, features] input.
    pub fn forward3(&self, x: Tensor<3>) -> Tensor<3> {
        self.forward_any(x)
    }

    fn forward_any<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        let last = self.layers.len() - 1;
        self.layers.iter().enumerate().fold(x, |h, (i, layer)| {
            let h = match (&self.norm, i == last) {
                (Some(norm), true) => norm.forward(h),
                _ => h,
            };
            let h = flops::forward(layer, h);
            if i < last { relu(h) } else { h }
        })
    }
}

impl Mlp {
    /// N(0, scale^2) added to every weight, biases left (the authors' `init_layer_add_noise`).
    pub fn perturb_weights(mut self, scale: f32, rng: &mut impl Rng) -> Self {
        self.layers = self
            .layers
            .into_iter()
            .map(|l| perturb_weight(l, scale, rng))
            .collect();
        self
    }
}

impl Orthogonal for Mlp {
    fn orthogonal(mut self, rng: &mut impl Rng) -> Self {
        self.layers = orthogonal_stack(self.layers, rng);
        self
    }
}

/// `module` with every float parameter redrawn from U(-bound, bound) by `rng`: deterministic
/// initialization for burn modules that would otherwise draw from burn's global generator.
pub fn redraw_uniform<M: Module>(module: M, bound: f32, rng: &mut impl Rng) -> M {
    remap_params(module, false, || rng.random_range(-bound..bound))
}

/// `layer` with N(0, scale^2) noise added to its weight (not its bias), drawn from `rng`.
fn perturb_weight(layer: Linear, scale: f32, rng: &mut impl Rng) -> Linear {
    let weight_only = Linear {
        weight: layer.weight,
        bias: None,
    };
    let perturbed = remap_params(weight_only, true, || {
        scale * rng.sample::<f32, _>(rand_distr::StandardNormal)
    });
    Linear {
        bias: layer.bias,
        ..perturbed
    }
}

/// Networks whose weights can be redrawn as the authors' code does (`init = "orthogonal"`).
pub trait Orthogonal: Sized {
    fn orthogonal(self, rng: &mut impl Rng) -> Self;
}

/// Every float parameter replaced by (`add`: shifted by) values from `draw`, as fresh leaves
/// that stay trainable where they were (not autodiff nodes of the old values).
fn remap_params<M: Module>(module: M, add: bool, draw: impl FnMut() -> f32) -> M {
    struct Remap<F> {
        add: bool,
        draw: F,
    }
    impl<F: FnMut() -> f32> ModuleMapper for Remap<F> {
        fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
            param.map(|t| {
                let (shape, tracked) = (t.shape(), t.is_require_grad());
                let values: Vec<f32> = (0..shape.num_elements()).map(|_| (self.draw)()).collect();
                let plain = t.inner();
                let drawn = Tensor::from_data(TensorData::new(values, shape), &plain.device());
                let fresh = Tensor::from_inner(if self.add { plain + drawn } else { drawn });
                if tracked { fresh.require_grad() } else { fresh }
            })
        }
    }
    module.map(&mut Remap { add, draw })
}

/// A LayerNorm over the input of the last of `layers`.
fn final_norm(layers: &[Linear], device: &Device) -> LayerNorm {
    let width = layers.last().expect("a layer").weight.dims()[0];
    LayerNormConfig::new(width).init(device)
}

/// The authors' initialization of a layer stack (`large_rl/commons/init_layer.py`,
/// `policy/arch/mlp.py`): orthogonal hidden weights with the ReLU gain sqrt(2) and zero biases;
/// the output layer orthogonal with gain 0.001, its bias left at PyTorch's default.
fn orthogonal_stack(layers: Vec<Linear>, rng: &mut impl Rng) -> Vec<Linear> {
    let last = layers.len() - 1;
    layers
        .into_iter()
        .enumerate()
        .map(|(i, layer)| {
            if i < last {
                orthogonal_linear(layer, std::f32::consts::SQRT_2, true, rng)
            } else {
                orthogonal_linear(layer, 0.001, false, rng)
            }
        })
        .collect()
}

/// `layer` with an orthogonal weight of gain `gain` (PyTorch's `orthogonal_`), and a zero bias
/// if `zero_bias`.
fn orthogonal_linear(layer: Linear, gain: f32, zero_bias: bool, rng: &mut impl Rng) -> Linear {
    let [fan_in, fan_out] = layer.weight.dims();
    let device = layer.weight.val().device();
    // PyTorch's weight is [out, in]: orthonormal rows when out <= in, else orthonormal columns.
    let (rows, cols) = (fan_out.max(fan_in), fan_out.min(fan_in));
    let normal = nalgebra::DMatrix::<f64>::from_fn(rows, cols, |_, _| {
        rng.sample::<f64, _>(rand_distr::StandardNormal)
    });
    let qr = normal.qr();
    let (mut q, r) = (qr.q(), qr.r());
    for (j, mut column) in q.column_iter_mut().enumerate() {
        if r[(j, j)] < 0.0 {
            column.neg_mut();
        }
    }
    // q is rows x cols; burn's weight is [in, out].
    let weight: Vec<f32> = (0..fan_in)
        .flat_map(|i| (0..fan_out).map(move |o| (i, o)))
        .map(|(i, o)| {
            let v = if fan_out >= fan_in {
                q[(o, i)]
            } else {
                q[(i, o)]
            };
            gain * v as f32
        })
        .collect();
    let bias = if zero_bias {
        Some(Param::from_data(
            TensorData::new(vec![0.0f32; fan_out], [fan_out]),
            &device,
        ))
    } else {
        layer.bias
    };
    Linear {
        weight: Param::from_data(TensorData::new(weight, [fan_in, fan_out]), &device),
        bias,
    }
}

/// Linear layers `input -> hidden[0] -> ... -> output`.
fn layer_stack(
    input: usize,
    hidden: &[usize],
    output: usize,
    rng: &mut impl Rng,
    device: &Device,
) -> Vec<Linear> {
    let sizes: Vec<usize> = std::iter::once(input)
        .chain(hidden.iter().copied())
        .chain(std::iter::once(output))
        .collect();
    sizes
        .windows(2)
        .map(|w| linear(w[0], w[1], rng, device))
        .collect()
}

/// U(-1/sqrt(fan_in), 1/sqrt(fan_in)) for weight and bias, as PyTorch's default.
fn linear(fan_in: usize, fan_out: usize, rng: &mut impl Rng, device: &Device) -> Linear {
    let bound = 1.0 / (fan_in as f32).sqrt();
    let mut draw =
        |n: usize| -> Vec<f32> { (0..n).map(|_| rng.random_range(-bound..bound)).collect() };
    let weight = draw(fan_in * fan_out);
    let bias = draw(fan_out);
    Linear {
        weight: Param::from_data(TensorData::new(weight, [fan_in, fan_out]), device),
        bias: Some(Param::from_data(TensorData::new(bias, [fan_out]), device)),
    }
}

/// A row-major batch of `rows` vectors as a [rows, cols] tensor.
pub fn matrix(values: Vec<f32>, rows: usize, cols: usize, device: &Device) -> Tensor<2> {
    debug_assert_eq!(values.len(), rows * cols);
    Tensor::from_data(TensorData::new(values, [rows, cols]), device)
}

/// The values of a tensor, row-major.
pub fn values<const D: usize>(tensor: Tensor<D>) -> Vec<f32> {
    tensor
        .into_data()
        .try_into_vec::<f32>()
        .expect("float tensors hold f32")
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// burn's [in, out] weight of an orthogonal layer: W^T W = gain^2 I when out <= in (the
    /// PyTorch weight's rows orthonormal), W W^T = gain^2 I when out > in.
    #[test]
    fn orthogonal_layers_are_orthogonal_with_their_gain() {
        let device = Device::flex();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for (fan_in, fan_out, gain) in [(6, 4, 2f32.sqrt()), (3, 7, 1.0), (5, 5, 0.001)] {
            let layer = linear(fan_in, fan_out, &mut rng, &device);
            let layer = orthogonal_linear(layer, gain, true, &mut rng);
            let w = values(layer.weight.val());
            let at = |i: usize, o: usize| f64::from(w[i * fan_out + o]);
            let (n, dot): (usize, Box<dyn Fn(usize, usize) -> f64>) = if fan_out <= fan_in {
                (
                    fan_out,
                    Box::new(|a, b| (0..fan_in).map(|i| at(i, a) * at(i, b)).sum()),
                )
            } else {
                (
                    fan_in,
                    Box::new(|a, b| (0..fan_out).map(|o| at(a, o) * at(b, o)).sum()),
                )
            };
            let g2 = f64::from(gain).powi(2);
            for a in 0..n {
                for b in 0..n {
                    let expected = if a == b { g2 } else { 0.0 };
                    assert!(
                        (dot(a, b) - expected).abs() < 1e-5 * g2.max(1e-6) + 1e-9,
                        "{fan_in}x{fan_out} ({a}, {b}): {}",
                        dot(a, b)
                    );
                }
            }
            let bias = values(layer.bias.unwrap().val());
            assert!(bias.iter().all(|b| *b == 0.0));
        }
    }
}
