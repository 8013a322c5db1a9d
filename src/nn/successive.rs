//! Building blocks of SAVO's successive modules: a deep-set summary of the previous actions and
//! networks conditioned on it (FiLM after each hidden ReLU, or plain concatenation).

use super::{Mlp, layer_stack, linear};
use burn::module::Module;
use burn::nn::Linear;
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor};
use rand::Rng;

/// Deep set over {concat(s, a_j)}: per-element MLP, mean (or max) pool, output MLP.
#[derive(Module, Debug)]
pub struct DeepSet {
    element: Mlp,
    output: Mlp,
    max_pool: bool,
}

impl DeepSet {
    pub fn new(
        input: usize,
        hidden: usize,
        summary: usize,
        max_pool: bool,
        rng: &mut impl Rng,
        device: &Device,
    ) -> Self {
        Self {
            element: Mlp::new(input, &[hidden], hidden, rng, device),
            output: Mlp::new(hidden, &[hidden], summary, rng, device),
            max_pool,
        }
    }

    /// Summary [batch, summary] of the previous actions (each [batch, act_dim]) in state `obs`.
    pub fn forward(&self, obs: &Tensor<2>, previous: &[Tensor<2>]) -> Tensor<2> {
        let elements: Vec<Tensor<2>> = previous
            .iter()
            .map(|a| {
                relu(
                    self.element
                        .forward(Tensor::cat(vec![obs.clone(), a.clone()], 1)),
                )
            })
            .collect();
        let stacked: Tensor<3> = Tensor::stack(elements, 1);
        let pooled = if self.max_pool {
            stacked.max_dim(1)
        } else {
            stacked.mean_dim(1)
        };
        let [batch, _, width] = pooled.dims();
        self.output.forward(pooled.reshape([batch, width]))
    }
}

/// An MLP conditioned on a summary z: FiLM (h <- h * gamma(z) + beta(z) after each hidden ReLU)
/// or, with `film = false`, z concatenated to the input.
#[derive(Module, Debug)]
pub struct ConditionedMlp {
    layers: Vec<Linear>,
    films: Vec<Linear>,
    film: bool,
}

impl ConditionedMlp {
    pub fn new(
        input: usize,
        summary: usize,
        hidden: &[usize],
        output: usize,
        film: bool,
        rng: &mut impl Rng,
        device: &Device,
    ) -> Self {
        let first = if film { input } else { input + summary };
        let layers = layer_stack(first, hidden, output, rng, device);
        let films = if film {
            hidden
                .iter()
                .map(|h| linear(summary, 2 * h, rng, device))
                .collect()
        } else {
            Vec::new()
        };
        Self {
            layers,
            films,
            film,
        }
    }

    /// `z` is the summary of the previous actions; `None` for a module that sees the state only.
    pub fn forward(&self, x: Tensor<2>, z: Option<Tensor<2>>) -> Tensor<2> {
        let last = self.layers.len() - 1;
        let mut h = match (&z, self.film) {
            (Some(z), false) => Tensor::cat(vec![x, z.clone()], 1),
            _ => x,
        };
        for (i, layer) in self.layers.iter().enumerate() {
            h = layer.forward(h);
            if i < last {
                h = relu(h);
                if let (true, Some(z)) = (self.film, &z) {
                    let mut gamma_beta = self.films[i].forward(z.clone()).chunk(2, 1);
                    let beta = gamma_beta.pop().expect("two chunks");
                    let gamma = gamma_beta.pop().expect("two chunks");
                    h = h * gamma + beta;
                }
            }
        }
        h
    }
}

/// Actor i >= 1: a_i = tanh(f(s | summary of a_0..a_{i-1})).
#[derive(Module, Debug)]
pub struct SuccessiveActor {
    summary: Option<DeepSet>,
    net: ConditionedMlp,
}

/// Critic i >= 1: Q_i(s, a_<i, a) = f(concat(s, a) | summary of a_<i).
#[derive(Module, Debug)]
pub struct SuccessiveCritic {
    summary: Option<DeepSet>,
    net: ConditionedMlp,
}

/// How successive modules see the previous actions.
#[derive(Debug, Clone, Copy)]
pub struct Conditioning {
    /// Deep-set width and summary size; `None` for `savo-no-link` (the state alone).
    pub summary: Option<(usize, usize)>,
    pub max_pool: bool,
    pub film: bool,
}

impl Conditioning {
    /// The summary (if linked) and the conditioned net of a module reading `input` values.
    #[allow(clippy::too_many_arguments)]
    fn build(
        self,
        obs_dim: usize,
        act_dim: usize,
        input: usize,
        output: usize,
        hidden: &[usize],
        rng: &mut impl Rng,
        device: &Device,
    ) -> (Option<DeepSet>, ConditionedMlp) {
        let summary = self.summary.map(|(width, size)| {
            DeepSet::new(obs_dim + act_dim, width, size, self.max_pool, rng, device)
        });
        let size = self.summary.map_or(0, |(_, size)| size);
        let film = self.film && summary.is_some();
        let net = ConditionedMlp::new(input, size, hidden, output, film, rng, device);
        (summary, net)
    }
}

impl SuccessiveActor {
    pub fn new(
        obs_dim: usize,
        act_dim: usize,
        hidden: &[usize],
        conditioning: Conditioning,
        rng: &mut impl Rng,
        device: &Device,
    ) -> Self {
        let (summary, net) =
            conditioning.build(obs_dim, act_dim, obs_dim, act_dim, hidden, rng, device);
        Self { summary, net }
    }

    pub fn forward(&self, obs: Tensor<2>, previous: &[Tensor<2>]) -> Tensor<2> {
        let z = self.summary.as_ref().map(|s| s.forward(&obs, previous));
        self.net.forward(obs, z).tanh()
    }
}

impl SuccessiveCritic {
    pub fn new(
        obs_dim: usize,
        act_dim: usize,
        hidden: &[usize],
        conditioning: Conditioning,
        rng: &mut impl Rng,
        device: &Device,
    ) -> Self {
        let input = obs_dim + act_dim;
        let (summary, net) = conditioning.build(obs_dim, act_dim, input, 1, hidden, rng, device);
        Self { summary, net }
    }

    pub fn forward(&self, obs: Tensor<2>, previous: &[Tensor<2>], act: Tensor<2>) -> Tensor<2> {
        let z = self.summary.as_ref().map(|s| s.forward(&obs, previous));
        self.net.forward(Tensor::cat(vec![obs, act], 1), z)
    }
}
