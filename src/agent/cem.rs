//! CEM actor: no actor network; the action is found by the cross-entropy method over the
//! primary critic's Q1 (SPEC section 1: population 64, elites 6, 2 iterations, starting from
//! N(0, 1) clipped to [-1, 1]), for acting and for the target action. Discrete tasks: every
//! sample is mapped to its nearest item before it is scored.

use super::candidates::nearest_item_reps;
use super::td3_base::{ActingCache, Td3Base, losses};
use super::{Acting, Agent, AgentContext, AgentEntry, Exploration, Refusal, Stream, stream};
use crate::checkpoint::{CheckpointError, Persist, Snapshot};
use crate::config::{check, params};
use crate::env::ActionSet;
use crate::metrics;
use crate::nn::{TwinCritic, matrix, values};
use crate::replay::Batch;
use burn::module::Module;
use burn::tensor::Tensor;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use std::sync::Arc;

pub(super) const ENTRY: AgentEntry = AgentEntry {
    name: "cem",
    summary: "CEM actor: cross-entropy maximization of Q1 (64 samples, 6 elites, 2 rounds)",
    docs: "methods/cem.md",
    discrete: true,
    authors_init: false,
    keys: &[CemParams::KEYS],
    shared_keys: &[],
    metrics: &[
        &[
            metrics::Writes::always(metrics::CRITIC_LOSS),
            metrics::Writes::always(metrics::Q_EVALUATIONS),
        ],
        Exploration::METRICS,
    ],
    validate: |config, _| {
        let search = CemParams::of(config);
        if search.cem_elites <= search.cem_population {
            Ok(())
        } else {
            Err(Refusal::of("cem_elites", "must be at most cem_population"))
        }
    },
    make: |context| Box::new(Cem::new(context)),
};

params! {
    /// The cross-entropy method's settings.
    #[derive(Copy)]
    pub struct CemParams {
        cem_population: usize = 64, check::positive_count,
            "`cem`: samples per round of the cross-entropy method";
        cem_elites: usize = 6, check::positive_count,
            "`cem`: the best samples each round refits the mean and std to (at most `cem_population`)";
        cem_iterations: usize = 2, check::positive_count, "`cem`: rounds of the search per action";
    }
}

pub struct Cem {
    base: Td3Base,
    /// The plain copy of the primary critic that acting searches over.
    acting: ActingCache<TwinCritic>,
    set: Option<Arc<ActionSet>>,
    search: CemParams,
    exploration: Exploration,
    /// The search's own draws.
    sampling: ChaCha8Rng,
}

impl Cem {
    pub fn new(context: AgentContext) -> Self {
        let (config, seed) = (context.config, context.seed);
        let (obs_dim, act_dim) = (context.obs_dim, context.act_dim);
        let mut init = stream(seed, Stream::Init);
        let dev = &context.compute.train;
        let critic = TwinCritic::new(obs_dim, act_dim, &config.critic_hidden, &mut init, dev);
        let smooth = context.action_set.is_none();
        Self {
            base: Td3Base::new(&context, critic, smooth),
            acting: ActingCache::new(),
            set: context.action_set,
            search: CemParams::of(config),
            exploration: Exploration::new(config, act_dim),
            sampling: stream(seed, Stream::Sampling),
        }
    }
}

/// The best action found for each row of `obs` ([n, obs_dim]) by the cross-entropy method
/// over `q`: sample around the mean (clipped to [-1, 1]; nearest items on discrete tasks),
/// refit mean and std to the elites, and keep the best sample seen.
fn maximize(
    q: impl Fn(Tensor<2>, Tensor<2>) -> Tensor<2>,
    obs: &Tensor<2>,
    act_dim: usize,
    search: CemParams,
    set: Option<&ActionSet>,
    rng: &mut ChaCha8Rng,
) -> Vec<f32> {
    let [n, obs_dim] = obs.dims();
    let (p, d) = (search.cem_population, act_dim);
    let device = obs.device();
    let obs_rows = obs
        .clone()
        .unsqueeze_dim::<3>(1)
        .expand([n, p, obs_dim])
        .reshape([n * p, obs_dim]);
    let mut mean = vec![0.0f32; n * d];
    let mut std = vec![1.0f32; n * d];
    let mut best = vec![0.0f32; n * d];
    let mut best_q = vec![f32::NEG_INFINITY; n];
    for _ in 0..search.cem_iterations {
        let mut samples = Vec::with_capacity(n * p * d);
        for r in 0..n {
            for _ in 0..p {
                for j in 0..d {
                    let z: f32 = rng.sample(StandardNormal);
                    samples.push((mean[r * d + j] + std[r * d + j] * z).clamp(-1.0, 1.0));
                }
            }
        }
        if let Some(set) = set {
            samples = nearest_item_reps(set, &samples);
        }
        let scores = values(q(
            obs_rows.clone(),
            matrix(samples.clone(), n * p, d, &device),
        ));
        for r in 0..n {
            let mut order: Vec<usize> = (0..p).collect();
            order.sort_by(|a, b| scores[r * p + b].total_cmp(&scores[r * p + a]));
            let top = order[0];
            if scores[r * p + top] > best_q[r] {
                best_q[r] = scores[r * p + top];
                best[r * d..(r + 1) * d]
                    .copy_from_slice(&samples[(r * p + top) * d..(r * p + top + 1) * d]);
            }
            let elites = &order[..search.cem_elites];
            for j in 0..d {
                let of = |e: &usize| samples[(r * p + e) * d + j];
                let m = elites.iter().map(of).sum::<f32>() / elites.len() as f32;
                let v =
                    elites.iter().map(|e| (of(e) - m).powi(2)).sum::<f32>() / elites.len() as f32;
                mean[r * d + j] = m;
                std[r * d + j] = v.sqrt();
            }
        }
    }
    best
}

impl Persist for Cem {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        self.base.persist(snapshot)?;
        self.exploration.persist(snapshot)?;
        snapshot.value(&mut self.sampling)
    }
}

impl Agent for Cem {
    fn act(&mut self, obs: &[f32], acting: Acting) -> Vec<f32> {
        let noise_scale = acting.noise_scale();
        let obs = self.base.plain_obs(obs);
        let critic = &self.base.primary.critic;
        let critic = self
            .acting
            .get(self.base.primary.steps(), || critic.valid());
        let mut action = maximize(
            |s, a| critic.q1(s, a),
            &obs,
            self.base.act_dim,
            self.search,
            self.set.as_deref(),
            &mut self.sampling,
        );
        self.exploration
            .perturb(&mut action, noise_scale, &mut self.base.rng);
        match &self.set {
            // Exploration moved the item's representation: back to the nearest item.
            Some(set) if noise_scale > 0.0 => nearest_item_reps(set, &action),
            _ => action,
        }
    }

    fn observe(&mut self, done: &[bool]) {
        self.exploration.reset(done);
    }

    fn update(&mut self, batch: &Batch) {
        let n = batch.size;
        let (search, act_dim) = (self.search, self.base.act_dim);
        let (set, sampling) = (self.set.clone(), &mut self.sampling);
        let target = self.base.primary.target.clone();
        self.base.update_critic(batch, |next_obs| {
            let best = maximize(
                |s, a| target.q1(s, a),
                next_obs,
                act_dim,
                search,
                set.as_deref(),
                sampling,
            );
            vec![matrix(best, n, act_dim, &next_obs.device())]
        });
        if self.base.delay.tick() {
            self.base.primary.soft_update(self.base.delay.tau);
        }
    }

    fn diagnostics(&mut self) -> Vec<(String, f64)> {
        let mut out = losses(&[(metrics::CRITIC_LOSS, &self.base.primary.last_loss)]);
        let per_step = self.search.cem_population * self.search.cem_iterations;
        out.push(metrics::Q_EVALUATIONS.value(per_step as f64));
        Exploration::report([&mut self.exploration], &mut out);
        out
    }

    fn param_count(&self) -> usize {
        self.base.primary.critic.num_params()
    }
}
