//! Adam with PyTorch's epsilon and a global gradient-norm clip.
//!
//! burn's own `GradientClipping::Norm` clips each parameter tensor on its own; the SPEC (like
//! `torch.nn.utils.clip_grad_norm_`) clips the norm of all of a module's gradients together.

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Bytes, Gradients, Tensor};

use crate::checkpoint::{CheckpointError, Persist, Snapshot, record};

pub struct Optim {
    inner: ModuleOptimizer,
    lr: f64,
    max_grad_norm: f64,
}

impl Optim {
    /// Adam (betas 0.9 / 0.999, epsilon 1e-8 as PyTorch); `max_grad_norm` 0 disables clipping.
    pub fn adam(lr: f64, max_grad_norm: f64) -> Self {
        Self {
            inner: AdamConfig::new().with_epsilon(1e-8).init(),
            lr,
            max_grad_norm,
        }
    }

    /// One step of `module` down the gradient of `loss`, which must depend on it.
    pub fn step<M: Module>(&mut self, module: M, loss: Tensor<1>) -> M {
        self.apply(module, &mut loss.backward())
    }

    /// One step of `module` with its share of `grads` (one backward pass, several modules).
    pub fn apply<M: Module>(&mut self, module: M, grads: &mut Gradients) -> M {
        let mut grads = GradientsParams::from_module(grads, &module);
        if self.max_grad_norm > 0.0 {
            clip_global_norm(&mut grads, &module, self.max_grad_norm);
        }
        self.inner.step(self.lr, module, grads)
    }
}

/// Adam's moments and step counts, keyed by the ids of the parameters they belong to (which
/// module records keep).
impl Persist for Optim {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        snapshot.part(
            &mut self.inner,
            |inner| Ok(inner.into_bytes().map_err(record)?.to_vec()),
            |inner, bytes| {
                *inner = inner
                    .clone()
                    .from_bytes(Bytes::from_bytes_vec(bytes))
                    .map_err(record)?;
                Ok(())
            },
        )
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
