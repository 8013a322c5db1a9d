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
//!
//! One difference, for speed: a gradient or moment below f32's smallest normal
//! (`f32::MIN_POSITIVE`, 1.2e-38) is set to zero. A coordinate whose gradient stays exactly
//! zero (a dead ReLU unit) decays its first moment by 0.9 a step, into the subnormals after
//! about 830 steps from 1 (fewer from smaller values), and its second by 0.999, after about
//! 87K steps from 1. The smallest subnormals then stick (`m * 0.9` rounds back to the same
//! value for m of at most 4 ulps, `v * 0.999` for at most about 500), so every later step did
//! subnormal arithmetic, which x86 cores run on a slow path (several times slower per element
//! on this machine's Zen 5). On the step where a value is subnormal it cannot move a weight:
//! `sqrt(v) < 1.1e-19` is under half an ulp of epsilon (3.2e-10 at the first step, 1e-8
//! later), and `m` adds at most 1.2e-29 x lr to it. A flushed value can differ later in its
//! low bits where the coordinate comes back with a gradient whose square is itself nearly
//! subnormal, or where a weight is within 1e-22 of zero; those cases are not excluded by
//! arithmetic, so bit-identity with burn rests on measurement: a test against burn's `Adam`
//! here, and `sweeps/check.toml`'s jobs before and after.

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param, ParamId};
use burn::optim::GradientsParams;
use burn::tensor::{Gradients, Tensor, TensorData};
use serde::{Deserialize, Serialize};
use std::cell::Cell;
use std::collections::HashMap;

use crate::checkpoint::{CheckpointError, Persist, Snapshot};

const BETA_1: f32 = 0.9;
const BETA_2: f32 = 0.999;
const EPSILON: f32 = 1e-8;

thread_local! {
    /// Whether this thread's Adam steps count their moments (`count_moments`), and the counts.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static MOMENTS: Cell<MomentCensus> = const { Cell::new(MomentCensus::ZERO) };
}

/// What Adam's steps did to its moment values on one thread (for `bench`: how many of them
/// plain arithmetic would have left subnormal).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MomentCensus {
    /// Moment values (first and second) updated.
    pub updated: u64,
    /// Of those, values that came out subnormal and were set to zero.
    pub flushed: u64,
    /// First moments found at zero while their second moment is not: a value flushed before
    /// and held there by a zero gradient, where plain arithmetic would have kept it subnormal
    /// (counted on every step it stays so).
    pub held: u64,
}

impl MomentCensus {
    const ZERO: Self = Self {
        updated: 0,
        flushed: 0,
        held: 0,
    };

    /// The counts since `earlier`.
    pub fn since(self, earlier: Self) -> Self {
        Self {
            updated: self.updated - earlier.updated,
            flushed: self.flushed - earlier.flushed,
            held: self.held - earlier.held,
        }
    }
}

/// Starts or stops counting moments in this thread's Adam steps (off by default: the count
/// runs in the update's loop, a few percent of a small net's update, so only `bench` asks).
pub fn count_moments(on: bool) {
    COUNTING.with(|c| c.set(on));
}

/// The census of this thread's Adam steps taken while counting.
pub fn moment_census() -> MomentCensus {
    MOMENTS.with(Cell::get)
}

/// `x`, or zero when it is subnormal (see the module's doc).
#[inline]
fn normal_or_zero(x: f32) -> f32 {
    if x.abs() < f32::MIN_POSITIVE { 0.0 } else { x }
}

/// Whether `x` is subnormal (nonzero and below the smallest normal).
#[inline]
fn subnormal(x: f32) -> u64 {
    u64::from(x != 0.0 && x.abs() < f32::MIN_POSITIVE)
}

pub struct Optim {
    lr: f64,
    max_grad_norm: f64,
    /// Each parameter's moments and step count, by parameter id.
    moments: HashMap<ParamId, Moments>,
    /// Steps taken: copies of the module know by it whether they are stale.
    steps: u64,
    /// Where asked for (`tracking_norm`): the gradient norms of the steps since the last
    /// `take_mean_norm`, before clipping.
    norms: Option<NormLog>,
}

/// A sum of gradient norms and how many steps it holds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
struct NormLog {
    sum: f64,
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
            norms: None,
        }
    }

    /// This optimizer also records the global norm of the gradients each step takes, before
    /// clipping (a diagnostic: the steps themselves are unchanged; a non-finite norm is left
    /// out).
    pub fn tracking_norm(mut self) -> Self {
        self.norms = Some(NormLog::default());
        self
    }

    /// The mean gradient norm of the steps since the last call (`None` when not tracking or
    /// no step was taken), then starts over.
    pub fn take_mean_norm(&mut self) -> Option<f64> {
        let log = self.norms.as_mut()?;
        let mean = (log.steps > 0).then(|| log.sum / log.steps as f64);
        *log = NormLog::default();
        mean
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
        let clip = self.max_grad_norm > 0.0;
        let squared = if clip || self.norms.is_some() {
            squared_norm(&grads, &module)
        } else {
            None
        };
        if let (Some(log), Some(squared)) = (&mut self.norms, &squared) {
            // An overflowing norm is the clip's to handle, not a diagnostic's to carry.
            let norm = f64::from(squared.clone().sqrt().into_scalar::<f32>());
            if norm.is_finite() {
                log.sum += norm;
                log.steps += 1;
            }
        }
        if let (true, Some(squared)) = (clip, squared) {
            clip_global_norm(&mut grads, &module, squared, self.max_grad_norm);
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
        let first_step = moments.time == 0;
        if first_step {
            moments.first = vec![0.0; grad.len()];
            moments.second = vec![0.0; grad.len()];
        }
        if COUNTING.with(Cell::get) {
            let (flushed, held) = update_moments::<true>(moments, &grad, first_step);
            MOMENTS.with(|c| {
                let census = c.get();
                c.set(MomentCensus {
                    updated: census.updated + 2 * grad.len() as u64,
                    flushed: census.flushed + flushed,
                    held: census.held + held,
                });
            });
        } else {
            update_moments::<false>(moments, &grad, first_step);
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

/// Moves `moments` one step with `grad`, as burn's `AdaptiveMomentum::transform` (the first
/// step sets them, later ones decay them), with subnormals set to zero. `COUNT` (a constant, so
/// that the plain loop carries no counting) returns the values flushed and the first moments
/// held at zero (see [`MomentCensus`]); otherwise (0, 0).
fn update_moments<const COUNT: bool>(
    moments: &mut Moments,
    grad: &[f32],
    first_step: bool,
) -> (u64, u64) {
    let (f1, f2) = (1.0 - BETA_1, 1.0 - BETA_2);
    let (mut flushed, mut held) = (0, 0);
    for ((m, v), g) in moments.first.iter_mut().zip(&mut moments.second).zip(grad) {
        let g = normal_or_zero(*g);
        let (m_next, v_next) = if first_step {
            (g * f1, (g * g) * f2)
        } else {
            (*m * BETA_1 + g * f1, *v * BETA_2 + (g * g) * f2)
        };
        if COUNT {
            flushed += subnormal(m_next) + subnormal(v_next);
        }
        (*m, *v) = (normal_or_zero(m_next), normal_or_zero(v_next));
        if COUNT {
            held += u64::from(*m == 0.0 && *v != 0.0);
        }
    }
    (flushed, held)
}

/// Adam's moments and step counts, keyed by the ids of the parameters they belong to (which
/// module records keep), in id order, and the steps taken.
impl Persist for Optim {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        snapshot.value(&mut self.steps)?;
        snapshot.value(&mut self.norms)?;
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

/// The sum of the squares of every gradient of `module` (`None` when none has one).
fn squared_norm<M: Module>(grads: &GradientsParams, module: &M) -> Option<Tensor<1>> {
    let mut norm = SquaredNorm { grads, total: None };
    module.visit(&mut norm);
    norm.total
}

/// Scales all gradients of `module` by min(1, max_norm / (norm + 1e-6)), norm over all of them
/// (`squared`: its square, from `squared_norm`).
fn clip_global_norm<M: Module>(
    grads: &mut GradientsParams,
    module: &M,
    squared: Tensor<1>,
    max_norm: f64,
) {
    let coef = squared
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::{Actor, values};
    use burn::tensor::Device;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// Step for step as burn's Adam (at PyTorch's epsilon, no clip), every parameter bit for
    /// bit, counted or not, also where first moments fall into the subnormals and are flushed
    /// here: the third input is on for 20 steps, off until step 900 (its weights' gradients
    /// exactly zero, their first moments subnormal after about 800 steps), then on again, so
    /// that the flushed moments take gradients again. Steps taken while not counting leave the
    /// census as it was.
    #[test]
    fn steps_are_burns_bit_for_bit_also_where_moments_go_subnormal() {
        let device = Device::flex().autodiff();
        let actor = Actor::new(3, 2, &[8], &mut ChaCha8Rng::seed_from_u64(5), &device);
        let (mut counted, mut uncounted) = (Optim::adam(1e-3, 0.0), Optim::adam(1e-3, 0.0));
        let mut burns = burn::optim::AdamConfig::new().with_epsilon(1e-8).init();
        let (mut a, mut u, mut b) = (actor.clone(), actor.clone(), actor);
        let start = moment_census();
        let mut held_while_off = 0;
        for step in 0..1_000 {
            let third = if (20..900).contains(&step) { 0.0 } else { 1.0 };
            let obs = Tensor::<2>::from_data(
                TensorData::new(vec![0.5, -0.3, third, -0.8, 0.1, third], [2, 3]),
                &device,
            );
            let loss = |actor: &Actor| (actor.forward(obs.clone()) - 0.25).powi_scalar(2).sum();
            let before = moment_census();
            let loss_u = loss(&u);
            u = uncounted.step(u, loss_u);
            assert_eq!(moment_census(), before, "counted while off, step {step}");
            count_moments(true);
            let loss_a = loss(&a);
            a = counted.step(a, loss_a);
            count_moments(false);
            let mut grads = loss(&b).backward();
            let params = GradientsParams::from_module(&mut grads, &b);
            b = burns.step(1e-3, b, params);
            if step == 899 {
                held_while_off = moment_census().since(start).held;
            }
        }
        let census = moment_census().since(start);
        assert!(census.flushed > 0, "no moment went subnormal: {census:?}");
        assert!(
            held_while_off > 0,
            "no first moment held at zero: {census:?}"
        );
        assert_eq!(parameter_bits(&a), parameter_bits(&b), "counted");
        assert_eq!(parameter_bits(&u), parameter_bits(&b), "not counted");
    }

    /// Every float parameter of `module`, as bits, in visiting order.
    fn parameter_bits<M: Module>(module: &M) -> Vec<u32> {
        struct Bits(Vec<u32>);
        impl ModuleVisitor for Bits {
            fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
                self.0
                    .extend(values(param.val()).iter().map(|x| x.to_bits()));
            }
        }
        let mut bits = Bits(Vec::new());
        module.visit(&mut bits);
        bits.0
    }

    /// Tracking the gradient norm leaves every step as it was, and records the norm before
    /// clipping (a loss large enough that the clip acts).
    #[test]
    fn tracking_the_norm_records_it_before_clipping_and_changes_no_step() {
        let device = Device::flex().autodiff();
        let actor = Actor::new(3, 2, &[8], &mut ChaCha8Rng::seed_from_u64(3), &device);
        let obs = Tensor::<2>::ones([4, 3], &device);
        let loss = |actor: &Actor| actor.forward(obs.clone()).mul_scalar(100.0).sum();
        let mut plain = Optim::adam(1e-3, 1.0);
        let mut tracked = Optim::adam(1e-3, 1.0).tracking_norm();
        assert_eq!(tracked.take_mean_norm(), None, "no step yet");
        let (mut a, mut b) = (actor.clone(), actor);
        let mut norms = Vec::new();
        for _ in 0..3 {
            let mut grads = loss(&b).backward();
            let params = GradientsParams::from_module(&mut grads, &b);
            let squared = squared_norm(&params, &b).expect("gradients");
            norms.push(f64::from(squared.sqrt().into_scalar::<f32>()));
            let (loss_a, loss_b) = (loss(&a), loss(&b));
            a = plain.step(a, loss_a);
            b = tracked.step(b, loss_b);
        }
        let input = Tensor::<2>::ones([1, 3], &device);
        assert_eq!(values(a.forward(input.clone())), values(b.forward(input)));
        let mean = tracked.take_mean_norm().expect("three steps");
        assert!(norms.iter().all(|n| *n > 1.0), "the clip acts: {norms:?}");
        assert!(
            (mean - norms.iter().sum::<f64>() / 3.0).abs() < 1e-9,
            "{mean} {norms:?}"
        );
        assert_eq!(tracked.take_mean_norm(), None, "taken");
        assert_eq!(plain.take_mean_norm(), None, "not tracking");
    }
}
