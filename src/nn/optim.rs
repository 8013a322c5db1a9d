//! Adam with PyTorch's epsilon and a global gradient-norm clip, fused into one pass per
//! parameter.
//!
//! burn's own `GradientClipping::Norm` clips each parameter tensor on its own; the SPEC (like
//! `torch.nn.utils.clip_grad_norm_`) clips the norm of all of a module's gradients together.
//!
//! burn's `Adam` updates a parameter in about a dozen tensor operations, each a pass over the
//! parameter with an allocation (10% of a Hopper TD3 job's time in the profile). This does the
//! same arithmetic in one loop, operation for operation in f32 as burn does it, so results are
//! bit-identical to `AdamConfig::new().with_epsilon(1e-8)`.

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param, ParamId};
use burn::optim::GradientsParams;
use burn::tensor::{Gradients, Tensor, TensorData};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

use crate::checkpoint::{CheckpointError, Persist, Snapshot};

const BETA_1: f32 = 0.9;
const BETA_2: f32 = 0.999;
const EPSILON: f32 = 1e-8;

pub struct Optim {
    lr: f64,
    max_grad_norm: f64,
    /// Each parameter's moments and step count, by parameter id.
    moments: HashMap<ParamId, Moments>,
    /// Steps taken: copies of the module know by it whether they are stale.
    steps: u64,
}

/// Adam's state of one parameter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Moments {
    first: Vec<f32>,
    second: Vec<f32>,
    time: i32,
}

impl Optim {
    /// Adam (betas 0.9 / 0.999, epsilon 1e-8 as PyTorch); `max_grad_norm` 0 disables clipping.
    pub fn adam(lr: f64, max_grad_norm: f64) -> Self {
        Self {
            lr,
            max_grad_norm,
            moments: HashMap::new(),
            steps: 0,
        }
    }

    /// Steps taken so far.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// One step of `module` down the gradient of `loss`, which must depend on it.
    pub fn step<M: Module>(&mut self, module: M, loss: Tensor<1>) -> M {
        self.apply(module, &mut loss.backward())
    }

    /// One step of `module` with its share of `grads` (one backward pass, several modules).
    pub fn apply<M: Module>(&mut self, module: M, grads: &mut Gradients) -> M {
        self.steps += 1;
        let mut grads = GradientsParams::from_module(grads, &module);
        if self.max_grad_norm > 0.0 {
            clip_global_norm(&mut grads, &module, self.max_grad_norm);
        }
        module.map(&mut AdamStep {
            grads: &mut grads,
            moments: &mut self.moments,
            lr: self.lr as f32,
        })
    }
}

/// Moves every parameter that has a gradient one Adam step.
struct AdamStep<'a> {
    grads: &'a mut GradientsParams,
    moments: &'a mut HashMap<ParamId, Moments>,
    lr: f32,
}

impl ModuleMapper for AdamStep<'_> {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let (id, tensor, mapper) = param.consume();
        let Some(grad) = self.grads.remove::<D>(id) else {
            return Param::from_mapped_value(id, tensor, mapper);
        };
        let require_grad = tensor.is_require_grad();
        let inner = tensor.inner();
        let (device, shape) = (inner.device(), inner.shape());
        let mut values: Vec<f32> = inner.into_data().try_into_vec().expect("f32 parameters");
        let grad: Vec<f32> = grad.into_data().try_into_vec().expect("f32 gradients");
        let moments = self.moments.entry(id).or_insert_with(|| Moments {
            first: Vec::new(),
            second: Vec::new(),
            time: 0,
        });
        // As burn's `AdaptiveMomentum::transform`: the first step sets the moments, later ones
        // decay them.
        let (f1, f2) = (1.0 - BETA_1, 1.0 - BETA_2);
        if moments.time == 0 {
            moments.first = grad.iter().map(|g| g * f1).collect();
            moments.second = grad.iter().map(|g| (g * g) * f2).collect();
        } else {
            for ((m, v), g) in moments.first.iter_mut().zip(&mut moments.second).zip(&grad) {
                *m = *m * BETA_1 + *g * f1;
                *v = *v * BETA_2 + (*g * *g) * f2;
            }
        }
        moments.time += 1;
        let bias_correction2_sqrt = (1.0 - BETA_2.powi(moments.time)).sqrt();
        let combined = bias_correction2_sqrt / (1.0 - BETA_1.powi(moments.time));
        let epsilon = EPSILON * bias_correction2_sqrt;
        for ((x, m), v) in values.iter_mut().zip(&moments.first).zip(&moments.second) {
            *x -= ((*m * combined) / (v.sqrt() + epsilon)) * self.lr;
        }
        let updated = Tensor::<D>::from_data(TensorData::new(values, shape), &device);
        let mut tensor = Tensor::from_inner(updated);
        if require_grad {
            tensor = tensor.require_grad();
        }
        Param::from_mapped_value(id, tensor, mapper)
    }
}

/// Adam's moments and step counts, keyed by the ids of the parameters they belong to (which
/// module records keep), in id order, and the steps taken.
impl Persist for Optim {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        snapshot.value(&mut self.steps)?;
        let mut saved: Vec<(u64, Moments)> = self
            .moments
            .iter()
            .map(|(id, m)| (id.val(), m.clone()))
            .collect();
        saved.sort_unstable_by_key(|(id, _)| *id);
        snapshot.value(&mut saved)?;
        self.moments = saved
            .into_iter()
            .map(|(id, m)| (ParamId::from(id), m))
            .collect();
        Ok(())
    }
}

/// Scales all gradients of `module` by min(1, max_norm / (norm + 1e-6)), norm over all of them.
fn clip_global_norm<M: Module>(grads: &mut GradientsParams, module: &M, max_norm: f64) {
    let mut norm = SquaredNorm { grads, total: None };
    module.visit(&mut norm);
    let Some(total) = norm.total else { return };
    let coef = total
        .sqrt()
        .add_scalar(1e-6)
        .recip()
        .mul_scalar(max_norm)
        .clamp_max(1.0);
    module.visit(&mut Rescale { grads, coef });
}

struct SquaredNorm<'a> {
    grads: &'a GradientsParams,
    total: Option<Tensor<1>>,
}

impl ModuleVisitor for SquaredNorm<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(grad) = self.grads.get::<D>(param.id) {
            let sq = grad.square().sum();
            self.total = Some(match self.total.take() {
                Some(t) => t + sq,
                None => sq,
            });
        }
    }
}

struct Rescale<'a> {
    grads: &'a mut GradientsParams,
    coef: Tensor<1>,
}

impl ModuleVisitor for Rescale<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(grad) = self.grads.remove::<D>(param.id) {
            let coef: Tensor<D> = self.coef.clone().reshape([1; D]);
            self.grads.register(param.id, grad * coef);
        }
    }
}
