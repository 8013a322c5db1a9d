//! Neural-network building blocks on burn 0.22 shared by every agent.
//!
//! Weights are drawn from the job's own seeded generator (PyTorch's default `nn.Linear` init),
//! never from burn's global one, so parallel jobs in one process stay reproducible.

mod actor_critic;
mod device;
mod optim;
mod successive;
mod target;

pub use actor_critic::{Actor, GaussianPolicy, TwinCritic};
pub use device::{Compute, DeviceKind};
pub use optim::Optim;
pub use successive::{
    ConditionedMlp, Conditioning, DeepSet, SuccessiveActor, SuccessiveCritic, Summary, SummaryKind,
};
pub use target::soft_update;

use burn::module::{Module, ModuleMapper, Param};
use burn::nn::Linear;
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};
use rand::Rng;

/// A fully connected net: Linear layers with ReLU between them, none after the last.
#[derive(Module, Debug)]
pub struct Mlp {
    layers: Vec<Linear>,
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
        }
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
            let h = layer.forward(h);
            if i < last { relu(h) } else { h }
        })
    }
}

/// `module` with every float parameter redrawn from U(-bound, bound) by `rng`: deterministic
/// initialization for burn modules that would otherwise draw from burn's global generator.
pub fn redraw_uniform<M: Module>(module: M, bound: f32, rng: &mut impl Rng) -> M {
    remap_params(module, false, || rng.random_range(-bound..bound))
}

/// `module` with N(0, scale^2) noise added to every float parameter, drawn from `rng`.
pub fn perturb_normal<M: Module>(module: M, scale: f32, rng: &mut impl Rng) -> M {
    remap_params(module, true, || {
        scale * rng.sample::<f32, _>(rand_distr::StandardNormal)
    })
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
