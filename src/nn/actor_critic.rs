//! The two networks of every TD3-family method: a deterministic actor and twin critics.

use super::{Mlp, Orthogonal};
use burn::module::Module;
use burn::tensor::{Device, Tensor};
use rand::Rng;

/// a = tanh(MLP(s)), in [-1, 1]^act_dim.
#[derive(Module, Debug)]
pub struct Actor {
    net: Mlp,
}

impl Actor {
    pub fn new(
        obs_dim: usize,
        act_dim: usize,
        hidden: &[usize],
        rng: &mut impl Rng,
        device: &Device,
    ) -> Self {
        Self {
            net: Mlp::new(obs_dim, hidden, act_dim, rng, device),
        }
    }

    /// A LayerNorm before the output layer (the authors' actors, `actor_final_norm`).
    pub fn with_final_norm(mut self, device: &Device) -> Self {
        self.net = self.net.with_final_norm(device);
        self
    }

    /// `init_add_scope = "all"`: every weight perturbed, biases left.
    pub fn perturb_weights(mut self, scale: f32, rng: &mut impl Rng) -> Self {
        self.net = self.net.perturb_weights(scale, rng);
        self
    }

    pub fn forward(&self, obs: Tensor<2>) -> Tensor<2> {
        self.net.forward(obs).tanh()
    }
}

impl Orthogonal for Actor {
    fn orthogonal(mut self, rng: &mut impl Rng) -> Self {
        self.net = self.net.orthogonal(rng);
        self
    }
}

impl Orthogonal for TwinCritic {
    fn orthogonal(mut self, rng: &mut impl Rng) -> Self {
        self.q1 = self.q1.orthogonal(rng);
        self.q2 = self.q2.orthogonal(rng);
        self
    }
}

/// Q1, Q2 over concat(s, a), each [batch, 1].
#[derive(Module, Debug)]
pub struct TwinCritic {
    q1: Mlp,
    q2: Mlp,
}

impl TwinCritic {
    pub fn new(
        obs_dim: usize,
        act_dim: usize,
        hidden: &[usize],
        rng: &mut impl Rng,
        device: &Device,
    ) -> Self {
        Self {
            q1: Mlp::new(obs_dim + act_dim, hidden, 1, rng, device),
            q2: Mlp::new(obs_dim + act_dim, hidden, 1, rng, device),
        }
    }

    pub fn forward(&self, obs: Tensor<2>, act: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let x = Tensor::cat(vec![obs, act], 1);
        (self.q1.forward(x.clone()), self.q2.forward(x))
    }

    pub fn q1(&self, obs: Tensor<2>, act: Tensor<2>) -> Tensor<2> {
        self.q1.forward(Tensor::cat(vec![obs, act], 1))
    }

    pub fn q2(&self, obs: Tensor<2>, act: Tensor<2>) -> Tensor<2> {
        self.q2.forward(Tensor::cat(vec![obs, act], 1))
    }

    /// min(Q1, Q2): the clipped double-Q estimate.
    pub fn min_q(&self, obs: Tensor<2>, act: Tensor<2>) -> Tensor<2> {
        let (q1, q2) = self.forward(obs, act);
        q1.min_pair(q2)
    }
}

/// A diagonal Gaussian policy: mean tanh(MLP(s)), log std from the same MLP clamped to
/// [-5, 1] (Greedy Actor-Critic's actor and proposal policy).
#[derive(Module, Debug)]
pub struct GaussianPolicy {
    net: Mlp,
    act_dim: usize,
}

impl GaussianPolicy {
    pub fn new(
        obs_dim: usize,
        act_dim: usize,
        hidden: &[usize],
        rng: &mut impl Rng,
        device: &Device,
    ) -> Self {
        Self {
            net: Mlp::new(obs_dim, hidden, 2 * act_dim, rng, device),
            act_dim,
        }
    }

    /// Mean and log standard deviation, each [batch, act_dim].
    pub fn forward(&self, obs: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let out = self.net.forward(obs);
        let d = self.act_dim;
        let mean = out.clone().narrow(1, 0, d).tanh();
        let log_std = out.narrow(1, d, d).clamp(-5.0, 1.0);
        (mean, log_std)
    }

    /// log pi(a | s) of `act` [batch, act_dim] given the policy's (mean, log std) at s.
    pub fn log_prob(mean: Tensor<2>, log_std: Tensor<2>, act: Tensor<2>) -> Tensor<2> {
        let z = (act - mean) / log_std.clone().exp();
        let half_log_tau = 0.5 * std::f32::consts::TAU.ln();
        (z.square().mul_scalar(-0.5) - log_std)
            .sub_scalar(half_log_tau)
            .sum_dim(1)
    }
}
