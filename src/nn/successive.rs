//! Building blocks of SAVO's successive modules: a deep-set summary of the previous actions and
//! networks conditioned on it (FiLM after each hidden ReLU, or plain concatenation).

use super::{
    Mlp, Orthogonal, final_norm, flops, layer_stack, linear, orthogonal_linear, orthogonal_stack,
    perturb_weight, redraw_uniform,
};
use burn::module::Module;
use burn::nn::attention::{MhaInput, MultiHeadAttention, MultiHeadAttentionConfig};
use burn::nn::{BiLstm, BiLstmConfig, LayerNorm, Linear};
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

/// Bidirectional LSTM over the sequence concat(s, a_0) .. concat(s, a_{i-1}), its outputs
/// averaged over the sequence, then an output MLP.
#[derive(Module, Debug)]
pub struct LstmSummary {
    lstm: BiLstm,
    output: Mlp,
}

impl LstmSummary {
    pub fn new(
        input: usize,
        hidden: usize,
        summary: usize,
        rng: &mut impl Rng,
        device: &Device,
    ) -> Self {
        // PyTorch's LSTM init, U(-1/sqrt(hidden), 1/sqrt(hidden)), from the job's generator.
        let lstm = BiLstmConfig::new(input, hidden, true).init(device);
        Self {
            lstm: redraw_uniform(lstm, 1.0 / (hidden as f32).sqrt(), rng),
            output: Mlp::new(2 * hidden, &[hidden], summary, rng, device),
        }
    }

    pub fn forward(&self, obs: &Tensor<2>, previous: &[Tensor<2>]) -> Tensor<2> {
        let (out, _) = self.lstm.forward(sequence(obs, previous), None);
        let [batch, _, width] = out.dims();
        self.output.forward(out.mean_dim(1).reshape([batch, width]))
    }
}

/// Self-attention over the elements concat(s, a_j): embedding, one multi-head attention layer
/// with a residual connection, mean over elements, output MLP.
#[derive(Module, Debug)]
pub struct AttentionSummary {
    embed: Linear,
    attention: MultiHeadAttention,
    output: Mlp,
}

impl AttentionSummary {
    pub fn new(
        input: usize,
        hidden: usize,
        summary: usize,
        rng: &mut impl Rng,
        device: &Device,
    ) -> Self {
        let heads = if hidden.is_multiple_of(4) { 4 } else { 1 };
        let attention = MultiHeadAttentionConfig::new(hidden, heads)
            .with_dropout(0.0)
            .init(device);
        Self {
            embed: linear(input, hidden, rng, device),
            attention: redraw_uniform(attention, 1.0 / (hidden as f32).sqrt(), rng),
            output: Mlp::new(hidden, &[hidden], summary, rng, device),
        }
    }

    pub fn forward(&self, obs: &Tensor<2>, previous: &[Tensor<2>]) -> Tensor<2> {
        let tokens = relu(flops::forward(&self.embed, sequence(obs, previous)));
        let context = self
            .attention
            .forward(MhaInput::self_attn(tokens.clone()))
            .context;
        let pooled = (tokens + context).mean_dim(1);
        let [batch, _, width] = pooled.dims();
        self.output.forward(pooled.reshape([batch, width]))
    }
}

/// [batch, i, obs_dim + act_dim]: the previous actions, each beside the state.
fn sequence(obs: &Tensor<2>, previous: &[Tensor<2>]) -> Tensor<3> {
    let elements = previous
        .iter()
        .map(|a| Tensor::cat(vec![obs.clone(), a.clone()], 1))
        .collect();
    Tensor::stack(elements, 1)
}

/// The summary of previous actions a successive module is conditioned on.
#[derive(Module, Debug)]
#[allow(clippy::large_enum_variant)] // built once per module; its size does not matter
pub enum Summary {
    DeepSet(DeepSet),
    Lstm(LstmSummary),
    Attention(AttentionSummary),
}

impl Summary {
    pub fn forward(&self, obs: &Tensor<2>, previous: &[Tensor<2>]) -> Tensor<2> {
        match self {
            Summary::DeepSet(s) => s.forward(obs, previous),
            Summary::Lstm(s) => s.forward(obs, previous),
            Summary::Attention(s) => s.forward(obs, previous),
        }
    }
}

/// An MLP conditioned on a summary z: FiLM (h <- h * gamma(z) + beta(z) after each hidden ReLU)
/// or, with `film = false`, z concatenated to the input; optionally a LayerNorm before the output
/// layer.
#[derive(Module, Debug)]
pub struct ConditionedMlp {
    layers: Vec<Linear>,
    films: Vec<Linear>,
    film: bool,
    norm: Option<LayerNorm>,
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
            norm: None,
        }
    }

    /// The FiLM layers count as hidden layers (the authors' `init_layer` on `film_gamma`,
    /// `film_beta`).
    fn orthogonal(mut self, rng: &mut impl Rng) -> Self {
        self.layers = orthogonal_stack(self.layers, rng);
        self.films = self
            .films
            .into_iter()
            .map(|l| orthogonal_linear(l, std::f32::consts::SQRT_2, true, rng))
            .collect();
        self
    }

    /// N(0, scale^2) added to every weight, biases left (the authors' `init_layer_add_noise`).
    fn perturb_weights(mut self, scale: f32, rng: &mut impl Rng) -> Self {
        let perturb = |layers: Vec<Linear>, rng: &mut _| -> Vec<Linear> {
            layers
                .into_iter()
                .map(|l| perturb_weight(l, scale, rng))
                .collect()
        };
        self.layers = perturb(self.layers, rng);
        self.films = perturb(self.films, rng);
        self
    }

    /// `z` is the summary of the previous actions; `None` for a module that sees the state only.
    pub fn forward(&self, x: Tensor<2>, z: Option<Tensor<2>>) -> Tensor<2> {
        self.forward_conditioned(x, &self.condition(z))
    }

    /// What `z` sets in the net: its FiLM (gamma, beta) per hidden layer, or itself to concatenate.
    fn condition(&self, z: Option<Tensor<2>>) -> Condition {
        match z {
            Some(z) if self.film => Condition::Film(
                self.films
                    .iter()
                    .map(|film| {
                        let mut gamma_beta = flops::forward(film, z.clone()).chunk(2, 1);
                        let beta = gamma_beta.pop().expect("two chunks");
                        let gamma = gamma_beta.pop().expect("two chunks");
                        (gamma, beta)
                    })
                    .collect(),
            ),
            Some(z) => Condition::Concat(z),
            None => Condition::None,
        }
    }

    fn forward_conditioned(&self, x: Tensor<2>, condition: &Condition) -> Tensor<2> {
        let last = self.layers.len() - 1;
        let mut h = match condition {
            Condition::Concat(z) => Tensor::cat(vec![x, z.clone()], 1),
            _ => x,
        };
        for (i, layer) in self.layers.iter().enumerate() {
            if let (Some(norm), true) = (&self.norm, i == last) {
                h = norm.forward(h);
            }
            h = flops::forward(layer, h);
            if i < last {
                h = relu(h);
                if let Condition::Film(film) = condition {
                    let (gamma, beta) = film[i].clone();
                    h = h * gamma + beta;
                }
            }
        }
        h
    }
}

/// A summary's effect on a `ConditionedMlp`, computed once for any number of inputs.
#[allow(clippy::large_enum_variant)] // one per forward pass; its size does not matter
enum Condition {
    None,
    Concat(Tensor<2>),
    Film(Vec<(Tensor<2>, Tensor<2>)>),
}

/// Actor i >= 1: a_i = tanh(f(s | summary of a_0..a_{i-1})).
///
/// The summary is the module's own, or (`Conditioning::shared`) one that the caller passes in.
#[derive(Module, Debug)]
pub struct SuccessiveActor {
    summary: Option<Summary>,
    net: ConditionedMlp,
}

/// Critic i >= 1: Q_i(s, a_<i, a) = f(concat(s, a) | summary of a_<i).
#[derive(Module, Debug)]
pub struct SuccessiveCritic {
    summary: Option<Summary>,
    net: ConditionedMlp,
}

/// How successive modules see the previous actions.
#[derive(Debug, Clone, Copy)]
pub struct Conditioning {
    /// Summarizer, its width and summary size; `None` for `savo-no-link` (the state alone).
    pub summary: Option<(SummaryKind, usize, usize)>,
    pub max_pool: bool,
    pub film: bool,
    /// One summarizer shared by all modules of a kind (held by the caller), not one each.
    pub shared: bool,
}

/// Which summarizer a linked module uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SummaryKind {
    DeepSet,
    Lstm,
    Transformer,
}

impl Conditioning {
    /// No summary: the module sees the state (and the action) alone, an MLP drawn as SAVO's
    /// unlinked modules are.
    pub const NONE: Self = Self {
        summary: None,
        max_pool: false,
        film: false,
        shared: false,
    };

    /// A summarizer of previous actions (`None` when not linked).
    pub fn summarizer(
        self,
        obs_dim: usize,
        act_dim: usize,
        rng: &mut impl Rng,
        device: &Device,
    ) -> Option<Summary> {
        let elements = obs_dim + act_dim;
        self.summary.map(|(kind, width, size)| match kind {
            SummaryKind::DeepSet => Summary::DeepSet(DeepSet::new(
                elements,
                width,
                size,
                self.max_pool,
                rng,
                device,
            )),
            SummaryKind::Lstm => {
                Summary::Lstm(LstmSummary::new(elements, width, size, rng, device))
            }
            SummaryKind::Transformer => {
                Summary::Attention(AttentionSummary::new(elements, width, size, rng, device))
            }
        })
    }

    /// The module's own summary (if linked and not shared) and its conditioned net reading
    /// `input` values.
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
    ) -> (Option<Summary>, ConditionedMlp) {
        let summary = if self.shared {
            None
        } else {
            self.summarizer(obs_dim, act_dim, rng, device)
        };
        let size = self.summary.map_or(0, |(_, _, size)| size);
        let film = self.film && self.summary.is_some();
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

    /// See `Actor::with_final_norm`.
    pub fn with_final_norm(mut self, device: &Device) -> Self {
        self.net.norm = Some(final_norm(&self.net.layers, device));
        self
    }

    /// `init_add`: the conditioned net's weights perturbed, its summary left as drawn.
    pub fn perturb_weights(mut self, scale: f32, rng: &mut impl Rng) -> Self {
        self.net = self.net.perturb_weights(scale, rng);
        self
    }

    /// The module's own summarizer (`None` when shared or unlinked), which `summary_lr`
    /// steps apart.
    pub fn summary_mut(&mut self) -> Option<&mut Summary> {
        self.summary.as_mut()
    }

    pub fn has_own_summary(&self) -> bool {
        self.summary.is_some()
    }

    /// `shared` is the summarizer of a module built with `Conditioning::shared`.
    pub fn forward(
        &self,
        obs: Tensor<2>,
        previous: &[Tensor<2>],
        shared: Option<&Summary>,
    ) -> Tensor<2> {
        let z = summarize(&self.summary, shared, &obs, previous);
        self.net.forward(obs, z).tanh()
    }

    /// As `forward` with the summary replaced by zeros of its shape: the evaluation's ablation
    /// of the link (what the module proposes without the earlier proposals' information).
    pub fn forward_zeroed_summary(
        &self,
        obs: Tensor<2>,
        previous: &[Tensor<2>],
        shared: Option<&Summary>,
    ) -> Tensor<2> {
        let z = summarize(&self.summary, shared, &obs, previous).map(|z| z.zeros_like());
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

    /// See `SuccessiveActor::perturb_weights`.
    pub fn perturb_weights(mut self, scale: f32, rng: &mut impl Rng) -> Self {
        self.net = self.net.perturb_weights(scale, rng);
        self
    }

    /// See `SuccessiveActor::summary_mut`.
    pub fn summary_mut(&mut self) -> Option<&mut Summary> {
        self.summary.as_mut()
    }

    pub fn has_own_summary(&self) -> bool {
        self.summary.is_some()
    }

    pub fn forward(
        &self,
        obs: Tensor<2>,
        previous: &[Tensor<2>],
        act: Tensor<2>,
        shared: Option<&Summary>,
    ) -> Tensor<2> {
        let z = summarize(&self.summary, shared, &obs, previous);
        self.net.forward(Tensor::cat(vec![obs, act], 1), z)
    }

    /// Q(s, a_<i, a) at each of `acts`, with the summary of a_<i (and its FiLM parameters)
    /// computed once for all of them.
    pub fn forward_each<const N: usize>(
        &self,
        obs: Tensor<2>,
        previous: &[Tensor<2>],
        acts: [Tensor<2>; N],
        shared: Option<&Summary>,
    ) -> [Tensor<2>; N] {
        let z = summarize(&self.summary, shared, &obs, previous);
        let condition = self.net.condition(z);
        acts.map(|a| {
            self.net
                .forward_conditioned(Tensor::cat(vec![obs.clone(), a], 1), &condition)
        })
    }
}

/// The conditioned net is redrawn; the summary keeps PyTorch's init, as the authors' list
/// encoders do.
impl Orthogonal for SuccessiveActor {
    fn orthogonal(mut self, rng: &mut impl Rng) -> Self {
        self.net = self.net.orthogonal(rng);
        self
    }
}

impl Orthogonal for SuccessiveCritic {
    fn orthogonal(mut self, rng: &mut impl Rng) -> Self {
        self.net = self.net.orthogonal(rng);
        self
    }
}

fn summarize(
    own: &Option<Summary>,
    shared: Option<&Summary>,
    obs: &Tensor<2>,
    previous: &[Tensor<2>],
) -> Option<Tensor<2>> {
    own.as_ref().or(shared).map(|s| s.forward(obs, previous))
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::optim::GradientsParams;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// Every parameter of every summarizer gets a gradient (redrawn weights stay trainable).
    #[test]
    fn summarizers_are_trainable_and_reproducible() {
        let device = Device::flex().autodiff();
        let obs = Tensor::<2>::ones([5, 3], &device);
        let previous = vec![Tensor::<2>::ones([5, 2], &device).mul_scalar(0.5); 2];
        for kind in [
            SummaryKind::DeepSet,
            SummaryKind::Lstm,
            SummaryKind::Transformer,
        ] {
            let conditioning = Conditioning {
                summary: Some((kind, 8, 4)),
                max_pool: false,
                film: true,
                shared: false,
            };
            let build = || {
                let mut rng = ChaCha8Rng::seed_from_u64(9);
                let (summary, _) = conditioning.build(3, 2, 3, 2, &[8], &mut rng, &device);
                summary.unwrap()
            };
            let summary = build();
            let z = summary.forward(&obs, &previous);
            assert_eq!(z.dims(), [5, 4]);
            assert_eq!(
                super::super::values(z.clone()),
                super::super::values(build().forward(&obs, &previous)),
                "{kind:?}: same seed, same weights"
            );
            let mut params = 0;
            struct Count<'a>(&'a mut usize);
            impl burn::module::ModuleVisitor for Count<'_> {
                fn visit_float<const D: usize>(&mut self, _: &burn::module::Param<Tensor<D>>) {
                    *self.0 += 1;
                }
            }
            summary.visit(&mut Count(&mut params));
            let grads = GradientsParams::from_grads(z.sum().backward(), &summary);
            assert_eq!(
                grads.len(),
                params,
                "{kind:?}: every parameter has a gradient"
            );
        }
    }
}
