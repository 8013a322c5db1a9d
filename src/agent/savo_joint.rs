//! `savo-joint` (SPEC section 1, the paper's section 4.1): one actor emits K * D numbers, split
//! into K actions; a joint critic over (s, a_1..a_K) regresses max_i Qbar(s, a_i) (Qbar = min of
//! the target twin primary critics) and is what the actor ascends. Acting and the primary
//! critic's target pick the best of the K actions by Q1, as in SAVO.

use super::selection::{ListTrace, Selection, SelectionCritic};
use super::td3_base::{ActingCache, Td3Base, TrainedActor, losses};
use super::{Acting, Agent, AgentContext, AgentEntry, Exploration, Stream, stream};
use crate::checkpoint::{CheckpointError, Persist, Snapshot};
use crate::metrics;
use crate::nn::{Actor, Mlp, Optim, TwinCritic, matrix, values};
use crate::replay::Batch;
use burn::module::Module;
use burn::tensor::Tensor;

pub(super) const ENTRY: AgentEntry = AgentEntry {
    name: "savo-joint",
    summary: "SAVO ablation: one joint actor of K actions, a joint critic of the best one's value",
    docs: "methods/savo-joint.md",
    discrete: false,
    authors_init: false,
    keys: &[],
    shared_keys: &[
        "list_len",
        "selection_epsilon",
        "selection_eps_end",
        "selection_eps_decay_steps",
    ],
    metrics: &[
        &[
            metrics::Writes::always(metrics::CRITIC_LOSS),
            metrics::Writes::always(metrics::ACTOR_LOSS),
            metrics::Writes::always(metrics::JOINT_CRITIC_LOSS),
        ],
        Selection::METRICS,
        Selection::EVAL_METRICS,
        Exploration::METRICS,
    ],
    validate: |_, _| Ok(()),
    make: |context| Box::new(SavoJoint::new(context)),
};

pub struct SavoJoint {
    /// s -> K * act_dim numbers in [-1, 1].
    trained: TrainedActor,
    /// Plain copies of the actor and the primary critic, for acting.
    acting: ActingCache<(Actor, TwinCritic)>,
    base: Td3Base,
    /// Q_joint(s, a_1..a_K).
    joint: Mlp,
    joint_opt: Optim,
    exploration: Exploration,
    selection: Selection,
    k: usize,
    last_joint_loss: Option<Tensor<1>>,
}

impl SavoJoint {
    pub fn new(context: AgentContext) -> Self {
        let (config, seed) = (context.config, context.seed);
        let (obs_dim, act_dim) = (context.obs_dim, context.act_dim);
        let k = config.list_len;
        let mut init = stream(seed, Stream::Init);
        let dev = &context.compute.train;
        let actor = Actor::new(obs_dim, k * act_dim, &config.actor_hidden, &mut init, dev);
        let critic = TwinCritic::new(obs_dim, act_dim, &config.critic_hidden, &mut init, dev);
        let joint = Mlp::new(
            obs_dim + k * act_dim,
            &config.critic_hidden,
            1,
            &mut init,
            dev,
        );
        Self {
            trained: TrainedActor::new(actor, config),
            acting: ActingCache::new(),
            base: Td3Base::new(&context, critic, true),
            joint,
            joint_opt: Optim::adam(config.critic_lr, config.grad_clip),
            exploration: Exploration::new(config, k * act_dim),
            selection: Selection::new(k, SelectionCritic::Q1, config, seed),
            k,
            last_joint_loss: None,
        }
    }

    /// The K actions of a [n, K * act_dim] joint output, each [n, act_dim].
    fn split(&self, joint: Tensor<2>) -> Vec<Tensor<2>> {
        (0..self.k)
            .map(|i| {
                joint
                    .clone()
                    .narrow(1, i * self.base.act_dim, self.base.act_dim)
            })
            .collect()
    }
}

impl Persist for SavoJoint {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        self.base.persist(snapshot)?;
        self.trained.persist(snapshot)?;
        snapshot.module(&mut self.joint)?;
        self.joint_opt.persist(snapshot)?;
        self.exploration.persist(snapshot)?;
        self.selection.persist(snapshot)?;
        snapshot.tensor(&mut self.last_joint_loss)
    }
}

impl Agent for SavoJoint {
    fn take_list_trace(&mut self) -> Option<ListTrace> {
        self.selection.take_trace()
    }

    fn act(&mut self, obs: &[f32], acting: Acting) -> Vec<f32> {
        let (ad, k) = (self.base.act_dim, self.k);
        let obs = self.base.plain_obs(obs);
        let version = self.trained.steps() + self.base.primary.steps();
        let Self {
            trained,
            base,
            acting: copies,
            exploration,
            selection,
            ..
        } = self;
        let critic = &base.primary.critic;
        let (actor, critic) = copies.get(version, || (trained.actor.valid(), critic.valid()));
        let mut joint = values(actor.forward(obs.clone()));
        exploration.perturb(&mut joint, acting.noise_scale(), &mut base.rng);
        // Row r of proposal i is columns i*ad..(i+1)*ad of row r of the joint output.
        let proposals: Vec<Vec<f32>> = (0..k)
            .map(|i| {
                joint
                    .chunks(k * ad)
                    .flat_map(|row| row[i * ad..(i + 1) * ad].iter().copied())
                    .collect()
            })
            .collect();
        selection.choose_by_q1(critic, &obs, &proposals, acting.exploring())
    }

    fn observe(&mut self, done: &[bool]) {
        self.exploration.reset(done);
    }

    fn update(&mut self, batch: &Batch) {
        let n = batch.size;
        let target_joint = self.trained.target.forward(matrix(
            batch.next_obs.clone(),
            n,
            self.base.obs_dim,
            &self.base.compute.plain,
        ));
        let next_proposals = self.split(target_joint);
        self.base.update_critic(batch, |_| next_proposals);

        // The joint critic regresses the best proposal's value under the target twin critics.
        let plain = &self.base.compute.plain;
        let obs_plain = matrix(batch.obs.clone(), n, self.base.obs_dim, plain);
        let joint_plain = self.trained.actor.valid().forward(obs_plain.clone());
        let best = self
            .split(joint_plain.clone())
            .into_iter()
            .map(|a| self.base.primary.target.min_q(obs_plain.clone(), a))
            .reduce(|x, y| x.max_pair(y))
            .expect("K >= 1");
        let train = &self.base.compute.train;
        let obs = matrix(batch.obs.clone(), n, self.base.obs_dim, train);
        let q = self
            .joint
            .forward(Tensor::cat(vec![obs.clone(), joint_plain.autodiff()], 1));
        let joint_loss = (q - best.autodiff()).square().mean();
        self.last_joint_loss = Some(joint_loss.clone().inner());
        self.joint = self.joint_opt.step(self.joint.clone(), joint_loss);

        if self.base.delay.tick() {
            let frozen = self.joint.clone().no_grad();
            let actions = self.trained.actor.forward(obs.clone());
            let actor_loss = frozen
                .forward(Tensor::cat(vec![obs, actions], 1))
                .mean()
                .neg();
            self.trained.step(actor_loss, self.base.delay.tau);
            self.base.primary.soft_update(self.base.delay.tau);
        }
    }

    fn diagnostics(&mut self) -> Vec<(String, f64)> {
        let mut out = losses(&[
            (metrics::CRITIC_LOSS, &self.base.primary.last_loss),
            (metrics::ACTOR_LOSS, &self.trained.last_loss),
            (metrics::JOINT_CRITIC_LOSS, &self.last_joint_loss),
        ]);
        self.selection.drain(&mut out);
        Exploration::report([&mut self.exploration], &mut out);
        out
    }

    fn param_count(&self) -> usize {
        self.trained.actor.num_params()
            + self.base.primary.critic.num_params()
            + self.joint.num_params()
    }
}
