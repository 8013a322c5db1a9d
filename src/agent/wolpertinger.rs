//! Wolpertinger (Dulac-Arnold et al. 2015) and TD3+Sampling on the TD3 base (SPEC section 1).
//!
//! One actor proposes an action; its k candidates are the k nearest items (discrete) or the
//! action itself and k - 1 Gaussian samples around it (continuous, std `sample_sigma`). The
//! primary critic's Q1 picks among them, when acting and for the target action. Wolpertinger's
//! actor ascends the primary critic at its own action; TD3+Sampling's ascends an extra twin
//! critic trained to imitate max over the candidates of Qbar, so that the actor learns where
//! the selection will lead, not the critic's local slope.

use super::candidates::{around, count, nearest_reps};
use super::selection::{ListTrace, Selection, SelectionCritic};
use super::td3_base::{ActingCache, Td3Base, TrainedActor, losses};
use super::{Acting, Agent, AgentContext, AgentEntry, Exploration, Stream, stream};
use crate::checkpoint::{CheckpointError, Persist, Snapshot};
use crate::config::{check, params};
use crate::env::ActionSet;
use crate::metrics;
use crate::nn::{Actor, Optim, TwinCritic, matrix, values};
use crate::replay::Batch;
use burn::module::Module;
use burn::tensor::Tensor;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use std::sync::Arc;

/// The keys of both candidate methods: how many candidates, and how they are chosen.
pub(super) const CANDIDATE_KEYS: &[&str] = &[
    "list_len",
    "selection_epsilon",
    "selection_eps_end",
    "selection_eps_decay_steps",
];

params! {
    /// How both candidate methods draw their candidates.
    pub struct CandidateParams {
        k_frac: f64 = 0.0, check::unit,
            "`wolpertinger`, `td3-sampling` on discrete tasks: candidates as a fraction of the items (0: `list_len` candidates, as many Q evaluations as SAVO's)";
        sample_sigma: f64 = 0.1, check::non_negative,
            "`wolpertinger`, `td3-sampling` on continuous tasks: the std of the Gaussian candidates around the actor's action";
    }
}

pub(super) const ENTRY: AgentEntry = AgentEntry {
    name: "wolpertinger",
    summary: "Wolpertinger: k nearest items (or k Gaussian samples) of one actor, best by Q1",
    docs: "methods/wolpertinger.md",
    discrete: true,
    authors_init: false,
    keys: &[CandidateParams::KEYS],
    shared_keys: CANDIDATE_KEYS,
    metrics: &[
        &[
            metrics::Writes::always(metrics::CRITIC_LOSS),
            metrics::Writes::always(metrics::ACTOR_LOSS),
        ],
        Selection::METRICS,
        Selection::EVAL_METRICS,
        super::candidates::VARIANT_METRICS,
        Exploration::METRICS,
    ],
    validate: validate_k,
    make: |context| Box::new(Wolpertinger::new(context, false)),
};

/// `k_frac` counts items, so it needs a discrete task.
pub(super) fn validate_k(
    config: &crate::config::TrainConfig,
    discrete: bool,
) -> Result<(), super::Refusal> {
    if CandidateParams::of(config).k_frac > 0.0 && !discrete {
        return Err(super::Refusal::of(
            "k_frac",
            "k_frac is a fraction of the items: it needs a discrete task (continuous tasks \
             take list_len candidates)",
        ));
    }
    Ok(())
}

pub struct Wolpertinger {
    trained: TrainedActor,
    base: Td3Base,
    /// TD3+Sampling: the twin critic imitating the best candidate's value, and its optimizer.
    imitation: Option<(TwinCritic, Optim)>,
    /// Plain copies used to act.
    acting: ActingCache<(Actor, TwinCritic)>,
    set: Option<Arc<ActionSet>>,
    k: usize,
    sigma: f64,
    /// TD3's Gaussian exploration std, for the imitation critic's perturbed actions.
    expl_noise: f64,
    exploration: Exploration,
    selection: Selection,
    /// Gaussian candidates' draws.
    sampling: ChaCha8Rng,
    last_imitation_loss: Option<Tensor<1>>,
}

impl Wolpertinger {
    pub fn new(context: AgentContext, imitate: bool) -> Self {
        let (config, seed) = (context.config, context.seed);
        let (obs_dim, act_dim) = (context.obs_dim, context.act_dim);
        let mut init = stream(seed, Stream::Init);
        let dev = &context.compute.train;
        let actor = Actor::new(obs_dim, act_dim, &config.actor_hidden, &mut init, dev);
        let critic = TwinCritic::new(obs_dim, act_dim, &config.critic_hidden, &mut init, dev);
        let imitation = imitate.then(|| {
            (
                TwinCritic::new(obs_dim, act_dim, &config.critic_hidden, &mut init, dev),
                Optim::adam(config.critic_lr, config.grad_clip),
            )
        });
        let draws = CandidateParams::of(config);
        let k = count(config.list_len, draws.k_frac, context.action_set.as_deref());
        let smooth = context.action_set.is_none();
        Self {
            trained: TrainedActor::new(actor, config),
            base: Td3Base::new(&context, critic, smooth),
            imitation,
            acting: ActingCache::new(),
            set: context.action_set,
            k,
            sigma: draws.sample_sigma,
            expl_noise: config.expl_noise,
            exploration: Exploration::new(config, act_dim),
            selection: Selection::new(k, SelectionCritic::Q1, config, seed),
            sampling: stream(seed, Stream::Sampling),
            last_imitation_loss: None,
        }
    }

    /// The k candidates around each row of `actions` (a [n, d] tensor), as [n, d] tensors.
    fn candidates(&mut self, actions: Tensor<2>) -> Vec<Tensor<2>> {
        let [n, d] = actions.dims();
        let device = actions.device();
        around(
            self.set.as_deref(),
            &values(actions),
            self.k,
            self.sigma,
            &mut self.sampling,
        )
        .into_iter()
        .map(|c| matrix(c, n, d, &device))
        .collect()
    }
}

impl Persist for Wolpertinger {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        self.base.persist(snapshot)?;
        self.trained.persist(snapshot)?;
        if let Some((critic, opt)) = &mut self.imitation {
            snapshot.module(critic)?;
            opt.persist(snapshot)?;
        }
        self.exploration.persist(snapshot)?;
        self.selection.persist(snapshot)?;
        snapshot.value(&mut self.sampling)?;
        snapshot.tensor(&mut self.last_imitation_loss)
    }
}

impl Agent for Wolpertinger {
    fn take_list_trace(&mut self) -> Option<ListTrace> {
        self.selection.take_trace()
    }

    /// Continuous tasks draw Gaussian candidates at every act; the k nearest items do not.
    fn greedy_acting_draws(&self) -> bool {
        self.set.is_none()
    }

    /// Candidate 0 alone (the paper's Fig. 4b for a sampling method): what choosing among the
    /// candidates adds to the actor's own action (on a discrete task, its nearest item).
    fn eval_variants(&self) -> Vec<&'static str> {
        if self.k > 1 {
            vec!["actor0"]
        } else {
            Vec::new()
        }
    }

    /// Candidate 0 of the noise-free act: the proto-action, or its nearest item; nothing is
    /// drawn.
    fn act_variant(&mut self, obs: &[f32], name: &str) -> Vec<f32> {
        assert_eq!(
            name, "actor0",
            "unknown candidate-method evaluation variant"
        );
        let obs = self.base.plain_obs(obs);
        let version = self.trained.steps() + self.base.primary.steps();
        let (actor, critic) = (&self.trained.actor, &self.base.primary.critic);
        let (actor, _) = self.acting.get(version, || (actor.valid(), critic.valid()));
        let proto = values(actor.forward(obs));
        match self.set.as_deref() {
            // The same search as the candidates' (an approximate index may rank otherwise
            // for k = 1).
            Some(set) => nearest_reps(set, &proto, self.k).swap_remove(0),
            None => proto,
        }
    }

    fn act(&mut self, obs: &[f32], acting: Acting) -> Vec<f32> {
        let obs = self.base.plain_obs(obs);
        let version = self.trained.steps() + self.base.primary.steps();
        let (actor, critic) = (&self.trained.actor, &self.base.primary.critic);
        let (actor, critic) = self.acting.get(version, || (actor.valid(), critic.valid()));
        let mut proto = values(actor.forward(obs.clone()));
        self.exploration
            .perturb(&mut proto, acting.noise_scale(), &mut self.base.rng);
        let candidates = around(
            self.set.as_deref(),
            &proto,
            self.k,
            self.sigma,
            &mut self.sampling,
        );
        self.selection
            .choose_by_q1(critic, &obs, &candidates, acting.exploring())
    }

    fn observe(&mut self, done: &[bool]) {
        self.exploration.reset(done);
    }

    fn update(&mut self, batch: &Batch) {
        let n = batch.size;
        let plain = self.base.compute.plain.clone();
        let next_obs = matrix(batch.next_obs.clone(), n, self.base.obs_dim, &plain);
        let next = self.candidates(self.trained.target.forward(next_obs));
        self.base.update_critic(batch, |_| next);
        let obs = self.base.train_obs(batch);

        if self.imitation.is_some() {
            // Q_s(s, a) -> max over the candidates around a of Qbar(s, c), at the actor's
            // actions perturbed as exploration does (so that Q_s has a slope there) and at the
            // replay's actions (so that it covers the action space).
            let obs_plain = matrix(batch.obs.clone(), n, self.base.obs_dim, &plain);
            // Gaussian, as TD3's exploration by default, but never the acting noise process
            // itself (an OU state belongs to the env copies, not to a batch).
            let own: Vec<f32> = values(self.trained.actor.valid().forward(obs_plain.clone()))
                .into_iter()
                .map(|a| {
                    let z: f64 = self.sampling.sample(StandardNormal);
                    (f64::from(a) + self.expl_noise * z).clamp(-1.0, 1.0) as f32
                })
                .collect();
            let points = Tensor::cat(
                vec![
                    matrix(own, n, self.base.act_dim, &plain),
                    matrix(batch.actions.clone(), n, self.base.act_dim, &plain),
                ],
                0,
            );
            let states = Tensor::cat(vec![obs_plain.clone(), obs_plain], 0);
            let best = self
                .candidates(points.clone())
                .into_iter()
                .map(|a| self.base.primary.target.min_q(states.clone(), a))
                .reduce(|x, y| x.max_pair(y))
                .expect("k >= 1")
                .autodiff();
            let (critic, opt) = self.imitation.as_mut().expect("checked above");
            let (q1, q2) = critic.forward(
                Tensor::cat(vec![obs.clone(), obs.clone()], 0),
                points.autodiff(),
            );
            let loss = (q1 - best.clone()).square().mean() + (q2 - best).square().mean();
            self.last_imitation_loss = Some(loss.clone().inner());
            *critic = opt.step(critic.clone(), loss);
        }

        if self.base.delay.tick() {
            let teacher = match &self.imitation {
                Some((critic, _)) => critic.clone().no_grad(),
                None => self.base.primary.critic.clone().no_grad(),
            };
            let loss = teacher
                .q1(obs.clone(), self.trained.actor.forward(obs))
                .mean()
                .neg();
            self.trained.step(loss, self.base.delay.tau);
            self.base.primary.soft_update(self.base.delay.tau);
        }
    }

    fn diagnostics(&mut self) -> Vec<(String, f64)> {
        let mut out = losses(&[
            (metrics::CRITIC_LOSS, &self.base.primary.last_loss),
            (metrics::ACTOR_LOSS, &self.trained.last_loss),
            (metrics::IMITATION_CRITIC_LOSS, &self.last_imitation_loss),
        ]);
        self.selection.drain(&mut out);
        Exploration::report([&mut self.exploration], &mut out);
        out
    }

    fn param_count(&self) -> usize {
        self.trained.actor.num_params()
            + self.base.primary.critic.num_params()
            + self.imitation.as_ref().map_or(0, |(c, _)| c.num_params())
    }
}
