//! TD3 (Fujimoto et al. 2018): the `td3` method, and the core every method here builds on.
//!
//! `td3` is SAVO with K = 1 (SPEC section 1): the same agent, so `td3` and `savo` with
//! `list_len = 1` give the same numbers. This file holds what every method shares: the primary
//! twin critic with its target, TD3's critic update (target smoothing, clipped double Q,
//! truncation bootstrapped), the delay and Polyak averaging (`Td3Base`), selection among
//! proposals by Q1 (`Selection`, `best_by_q1`) and the plain copies that act (`ActingCache`).
//! The actor half is each method's own: SAVO's K actors are in `savo/`.

use super::savo::{Savo, Variant};
use super::{AgentContext, AgentEntry, EpsilonSchedule, Stream, stream};
use crate::checkpoint::{CheckpointError, Persist, Snapshot};
use crate::config::TrainConfig;
use crate::metrics::{self, Metric};
use crate::nn::{Actor, Compute, Optim, TwinCritic, matrix, soft_update, values};
use crate::replay::Batch;
use burn::module::Module;
use burn::tensor::{Int, Tensor};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

pub(super) const ENTRY: AgentEntry = AgentEntry {
    name: "td3",
    summary: "TD3: one deterministic actor, twin critics (SAVO with K = 1)",
    discrete: true,
    authors_init: true,
    // On discrete tasks TD3's surrogate critic is fitted where `successive_data` says.
    keys: &[super::savo::SUCCESSIVE_DATA],
    shared_keys: &[],
    validate: |config, _| {
        if config.list_len == 1 {
            Ok(())
        } else {
            Err(super::Refusal::of(
                "list_len",
                format!(
                    "td3 is SAVO with K = 1, so list_len must be 1 (got {}); set list_len under [method.savo]",
                    config.list_len
                ),
            ))
        }
    },
    make: |context| Box::new(Savo::new(context, Variant::Savo)),
};

/// What every method on the TD3 base holds besides its actors: the primary critic, the delay,
/// TD3's generator (exploration and target smoothing noise), the devices and the dimensions.
pub(super) struct Td3Base {
    pub primary: Primary,
    pub delay: Delay,
    pub rng: ChaCha8Rng,
    pub compute: Compute,
    pub obs_dim: usize,
    pub act_dim: usize,
}

impl Td3Base {
    /// The base around `critic`, which the method drew (its place among the method's own
    /// networks fixes the draws of all of them); `smooth` turns target smoothing on.
    pub fn new(context: &AgentContext, critic: TwinCritic, smooth: bool) -> Self {
        Self {
            primary: Primary::new(critic, context.config, smooth),
            delay: Delay::new(context.config),
            rng: stream(context.seed, Stream::Td3),
            compute: context.compute.clone(),
            obs_dim: context.obs_dim,
            act_dim: context.act_dim,
        }
    }

    /// One TD3 critic step (`Primary::update`) with this base's dimensions, devices and draws.
    pub fn update_critic(
        &mut self,
        batch: &Batch,
        propose: impl FnOnce(&Tensor<2>) -> Vec<Tensor<2>>,
    ) {
        let dims = (self.obs_dim, self.act_dim);
        self.primary
            .update(batch, dims, &self.compute, &mut self.rng, propose);
    }

    /// A row-major batch of observations on the plain (no-autodiff) device.
    pub fn plain_obs(&self, obs: &[f32]) -> Tensor<2> {
        let rows = obs.len() / self.obs_dim;
        matrix(obs.to_vec(), rows, self.obs_dim, &self.compute.plain)
    }

    /// A minibatch's observations on the training device.
    pub fn train_obs(&self, batch: &Batch) -> Tensor<2> {
        matrix(
            batch.obs.clone(),
            batch.size,
            self.obs_dim,
            &self.compute.train,
        )
    }
}

impl Persist for Td3Base {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        self.primary.persist(snapshot)?;
        snapshot.value(&mut self.rng)?;
        self.delay.persist(snapshot)
    }
}

/// TD3's delay: the actors and every target network move (at Polyak rate `tau`) once every
/// `every` critic updates.
pub(crate) struct Delay {
    pub tau: f64,
    every: usize,
    updates: usize,
}

impl Delay {
    pub fn new(config: &TrainConfig) -> Self {
        Self {
            tau: config.tau,
            every: config.policy_delay,
            updates: 0,
        }
    }

    /// Counts one critic update; true when the delayed updates are due.
    pub fn tick(&mut self) -> bool {
        self.updates += 1;
        self.updates.is_multiple_of(self.every)
    }
}

impl Persist for Delay {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        snapshot.value(&mut self.updates)
    }
}

/// Plain (no-autodiff) copies of online networks for acting, made again whenever the
/// optimizers that move those networks have stepped since they were made: `version` is the sum
/// of their step counts (`Optim::steps`), so no update can leave a stale copy behind.
pub(super) struct ActingCache<T> {
    copy: Option<(u64, T)>,
}

impl<T> ActingCache<T> {
    pub fn new() -> Self {
        Self { copy: None }
    }

    /// The copies as of `version`, made by `make` when the cached ones are older.
    pub fn get(&mut self, version: u64, make: impl FnOnce() -> T) -> &T {
        if !matches!(&self.copy, Some((made, _)) if *made == version) {
            self.copy = Some((version, make()));
        }
        &self.copy.as_ref().expect("just made").1
    }
}

/// Per row, the proposal with the highest Q1 of `critic`.
pub(super) fn best_by_q1(
    critic: &TwinCritic,
    obs: &Tensor<2>,
    mut proposals: Vec<Tensor<2>>,
) -> Tensor<2> {
    if proposals.len() == 1 {
        return proposals.pop().expect("one proposal");
    }
    let q: Vec<Tensor<2>> = proposals
        .iter()
        .map(|a| critic.q1(obs.clone(), a.clone()))
        .collect();
    let index: Tensor<2, Int> = Tensor::cat(q, 1).argmax(1); // [n, 1]
    let stacked: Tensor<3> = Tensor::stack(proposals, 1); // [n, K, d]
    let [n, _, d] = stacked.dims();
    let index: Tensor<3, Int> = index.reshape([n, 1, 1]).expand([n, 1, d]);
    stacked.gather(1, index).reshape([n, d])
}

/// The primary twin critic with its target and optimizer: TD3's critic half, trained the same
/// way by every SAVO variant.
pub(super) struct Primary {
    pub critic: TwinCritic,
    pub target: TwinCritic,
    opt: Optim,
    gamma: f32,
    policy_noise: f64,
    noise_clip: f64,
    /// Target policy smoothing (off for discrete tasks, whose target action is an item).
    smooth: bool,
    pub last_loss: Option<Tensor<1>>,
}

impl Persist for Primary {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        snapshot.module(&mut self.critic)?;
        snapshot.module(&mut self.target)?;
        self.opt.persist(snapshot)?;
        snapshot.tensor(&mut self.last_loss)
    }
}

impl Primary {
    pub fn new(critic: TwinCritic, config: &TrainConfig, smooth: bool) -> Self {
        Self {
            target: critic.valid(),
            critic,
            opt: Optim::adam(config.critic_lr, config.grad_clip),
            gamma: config.gamma as f32,
            policy_noise: config.policy_noise,
            noise_clip: config.noise_clip,
            smooth,
            last_loss: None,
        }
    }

    /// One TD3 critic step on `batch`: y = r + gamma (1 - terminated) min(Q1', Q2')(s', a'),
    /// a' = clip(best + clip(N(0, policy_noise), +-noise_clip)), `best` the proposal of
    /// `propose(s')` with the highest target Q1 (the only one when K = 1).
    pub fn update(
        &mut self,
        batch: &Batch,
        (obs_dim, act_dim): (usize, usize),
        compute: &Compute,
        rng: &mut ChaCha8Rng,
        propose: impl FnOnce(&Tensor<2>) -> Vec<Tensor<2>>,
    ) {
        let n = batch.size;
        let plain = &compute.plain;
        let next_obs = matrix(batch.next_obs.clone(), n, obs_dim, plain);
        let mut next_act = best_by_q1(&self.target, &next_obs, propose(&next_obs));
        if self.smooth {
            let (sigma, clip) = (self.policy_noise, self.noise_clip);
            let noise = (0..n * act_dim)
                .map(|_| (sigma * rng.sample::<f64, _>(StandardNormal)).clamp(-clip, clip) as f32)
                .collect();
            next_act = (next_act + matrix(noise, n, act_dim, plain)).clamp(-1.0, 1.0);
        }
        let next_q = self.target.min_q(next_obs, next_act);
        let reward = matrix(batch.rewards.clone(), n, 1, plain);
        let not_done = matrix(batch.terminated.clone(), n, 1, plain)
            .neg()
            .add_scalar(1.0);
        let y = (reward + not_done.mul(next_q).mul_scalar(self.gamma)).autodiff();

        let train = &compute.train;
        let obs = matrix(batch.obs.clone(), n, obs_dim, train);
        let act = matrix(batch.actions.clone(), n, act_dim, train);
        let (q1, q2) = self.critic.forward(obs, act);
        let loss = (q1 - y.clone()).square().mean() + (q2 - y).square().mean();
        self.last_loss = Some(loss.clone().inner());
        self.critic = self.opt.step(self.critic.clone(), loss);
    }

    /// Steps the critic's optimizer has taken.
    pub fn steps(&self) -> u64 {
        self.opt.steps()
    }

    pub fn soft_update(&mut self, tau: f64) {
        self.target = soft_update(self.target.clone(), &self.critic, tau);
    }
}

/// One deterministic actor with its target and optimizer: TD3's actor half, as `wolpertinger`,
/// `td3-sampling`, `savo-joint` and `greedy-td3` train it.
pub(super) struct TrainedActor {
    pub actor: Actor,
    pub target: Actor,
    opt: Optim,
    pub last_loss: Option<Tensor<1>>,
}

impl Persist for TrainedActor {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        snapshot.module(&mut self.actor)?;
        snapshot.module(&mut self.target)?;
        self.opt.persist(snapshot)?;
        snapshot.tensor(&mut self.last_loss)
    }
}

impl TrainedActor {
    pub fn new(actor: Actor, config: &TrainConfig) -> Self {
        Self {
            target: actor.valid(),
            actor,
            opt: Optim::adam(config.actor_lr, config.grad_clip),
            last_loss: None,
        }
    }

    /// One step down `loss`, then the target's Polyak step towards the new weights.
    pub fn step(&mut self, loss: Tensor<1>, tau: f64) {
        self.last_loss = Some(loss.clone().inner());
        self.actor = self.opt.step(self.actor.clone(), loss);
        self.target = soft_update(self.target.clone(), &self.actor, tau);
    }

    /// Steps the actor's optimizer has taken.
    pub fn steps(&self) -> u64 {
        self.opt.steps()
    }
}

/// Which proposal acting executed, and by how much it beat a_0 under Q1.
pub(super) struct Selection {
    q_improvement: f64,
    rows: u64,
    chosen: Vec<u64>,
    epsilon: EpsilonSchedule,
    /// Rows chosen while exploring: the epsilon schedule's clock (transitions after warm-up).
    explored: u64,
    rng: ChaCha8Rng,
}

/// The epsilon clock, the choice generator and the metrics gathered since the last drain.
impl Persist for Selection {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        snapshot.value(&mut self.q_improvement)?;
        snapshot.value(&mut self.rows)?;
        snapshot.value(&mut self.chosen)?;
        snapshot.value(&mut self.explored)?;
        snapshot.value(&mut self.rng)
    }
}

impl Selection {
    pub fn new(k: usize, config: &TrainConfig, seed: u64) -> Self {
        Self {
            q_improvement: 0.0,
            rows: 0,
            chosen: vec![0; k],
            epsilon: EpsilonSchedule::selection(config),
            explored: 0,
            rng: stream(seed, Stream::Selection),
        }
    }

    /// Per row of `obs`, the proposal (row-major, like `obs`) with the highest Q1 of `critic`,
    /// recorded. While `exploring`, a row takes a uniformly random proposal instead with
    /// probability epsilon (`selection_epsilon`, on its schedule).
    pub fn choose_by_q1(
        &mut self,
        critic: &TwinCritic,
        obs: &Tensor<2>,
        proposals: &[Vec<f32>],
        exploring: bool,
    ) -> Vec<f32> {
        let chosen = self.choose(critic, obs, proposals, exploring);
        gather_rows(proposals, &chosen)
    }

    /// As `choose_by_q1`, but the index of the chosen proposal of each row. Only rows chosen
    /// while `exploring` (training's) count towards `q_improvement` and `chosen_share_i`.
    pub fn choose(
        &mut self,
        critic: &TwinCritic,
        obs: &Tensor<2>,
        proposals: &[Vec<f32>],
        exploring: bool,
    ) -> Vec<usize> {
        let [rows, _] = obs.dims();
        let act_dim = proposals[0].len() / rows;
        let device = obs.device();
        let q: Vec<Vec<f32>> = proposals
            .iter()
            .map(|a| values(critic.q1(obs.clone(), matrix(a.clone(), rows, act_dim, &device))))
            .collect();
        let mut chosen = Vec::with_capacity(rows);
        #[allow(clippy::needless_range_loop)] // q is proposal-major: r indexes each one's rows
        for r in 0..rows {
            let epsilon = if exploring {
                self.explored += 1;
                self.epsilon.at(self.explored - 1)
            } else {
                0.0
            };
            let random = epsilon > 0.0 && self.rng.random_bool(epsilon);
            let best = if random {
                self.rng.random_range(0..proposals.len())
            } else {
                (0..proposals.len())
                    .max_by(|x, y| q[*x][r].total_cmp(&q[*y][r]))
                    .expect("at least one proposal")
            };
            if exploring {
                self.q_improvement += f64::from(q[best][r] - q[0][r]);
                self.chosen[best] += 1;
            }
            chosen.push(best);
        }
        if exploring {
            self.rows += rows as u64;
        }
        chosen
    }

    /// `q_improvement` and `chosen_share_i` since the last call, then starts over.
    pub fn drain(&mut self, out: &mut Vec<(String, f64)>) {
        if self.rows == 0 {
            return;
        }
        let rows = self.rows as f64;
        out.push(metrics::Q_IMPROVEMENT.value(self.q_improvement / rows));
        let k = self.chosen.len();
        out.push(metrics::Q_EVALUATIONS.value(k as f64));
        // Many candidates (k-NN over a fraction of the items): only how often the first wins.
        let shown = if k <= 16 { k } else { 1 };
        for (i, c) in self.chosen.iter().take(shown).enumerate() {
            out.push(metrics::CHOSEN_SHARE.nth(i, *c as f64 / rows));
        }
        self.q_improvement = 0.0;
        self.rows = 0;
        self.chosen.fill(0);
    }
}

/// Row r of the result is row r of `proposals[chosen[r]]` (each proposal row-major).
pub(super) fn gather_rows(proposals: &[Vec<f32>], chosen: &[usize]) -> Vec<f32> {
    let d = proposals[0].len() / chosen.len();
    chosen
        .iter()
        .enumerate()
        .flat_map(|(r, i)| proposals[*i][r * d..(r + 1) * d].iter().copied())
        .collect()
}

/// The losses that have been computed, read back as numbers.
pub(super) fn losses(named: &[(Metric, &Option<Tensor<1>>)]) -> Vec<(String, f64)> {
    named
        .iter()
        .filter_map(|(metric, t)| {
            t.as_ref()
                .map(|t| metric.value(f64::from(t.clone().into_scalar::<f32>())))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Device;
    use rand::SeedableRng;

    #[test]
    fn the_epsilon_critic_decays_to_q1s_choice() {
        let config = TrainConfig {
            selection_epsilon: 1.0,
            selection_eps_end: 0.0,
            selection_eps_decay_steps: 100,
            ..TrainConfig::default()
        };
        let device = Device::flex();
        let critic = TwinCritic::new(2, 1, &[8], &mut ChaCha8Rng::seed_from_u64(0), &device);
        let obs = matrix(vec![0.3, -0.2], 1, 2, &device);
        let proposals = vec![vec![-0.9], vec![0.1], vec![0.8]];
        let mut selection = Selection::new(3, &config, 0);
        // Not exploring: Q1's choice, without drawing or advancing the schedule.
        let greedy = selection.choose(&critic, &obs, &proposals, false)[0];
        let chosen: Vec<usize> = (0..300)
            .map(|_| selection.choose(&critic, &obs, &proposals, true)[0])
            .collect();
        let random_early = chosen[..50].iter().filter(|c| **c != greedy).count();
        assert!(
            random_early > 5,
            "{random_early} of the first 50 off Q1's choice"
        );
        assert!(
            chosen[100..].iter().all(|c| *c == greedy),
            "epsilon 0 after 100 rows"
        );
    }

    /// The authors' SAVO runs without the epsilon critic: at selection epsilon 0, every
    /// exploring row executes the proposal of highest Q1.
    #[test]
    fn selection_epsilon_0_always_executes_the_argmax() {
        let config = TrainConfig::default();
        assert_eq!(config.selection_epsilon, 0.0);
        let device = Device::flex();
        let critic = TwinCritic::new(3, 2, &[16], &mut ChaCha8Rng::seed_from_u64(2), &device);
        let rows = 200;
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut uniform =
            |n: usize| -> Vec<f32> { (0..n).map(|_| rng.random_range(-1.0f32..=1.0)).collect() };
        let obs_rows = uniform(rows * 3);
        let proposals: Vec<Vec<f32>> = (0..4).map(|_| uniform(rows * 2)).collect();
        let obs = matrix(obs_rows, rows, 3, &device);
        let q: Vec<Vec<f32>> = proposals
            .iter()
            .map(|a| values(critic.q1(obs.clone(), matrix(a.clone(), rows, 2, &device))))
            .collect();
        let argmax: Vec<usize> = (0..rows)
            .map(|r| (0..4).max_by(|x, y| q[*x][r].total_cmp(&q[*y][r])).unwrap())
            .collect();
        assert!(
            argmax.iter().any(|i| *i != 0),
            "the test needs rows won by later proposals"
        );
        let mut selection = Selection::new(4, &config, 0);
        for _ in 0..5 {
            assert_eq!(selection.choose(&critic, &obs, &proposals, true), argmax);
        }
    }

    #[test]
    fn only_training_rows_feed_the_selection_metrics() {
        let device = Device::flex();
        let critic = TwinCritic::new(2, 1, &[8], &mut ChaCha8Rng::seed_from_u64(1), &device);
        let obs = matrix(vec![0.3, -0.2, 0.5, 0.1], 2, 2, &device);
        let proposals = vec![vec![-0.9, 0.4], vec![0.1, -0.6], vec![0.8, 0.0]];
        let config = TrainConfig {
            selection_epsilon: 0.0,
            selection_eps_end: 0.0,
            ..TrainConfig::default()
        };
        let drained = |selection: &mut Selection| {
            let mut out = Vec::new();
            selection.drain(&mut out);
            out
        };
        let mut selection = Selection::new(3, &config, 0);
        selection.choose(&critic, &obs, &proposals, false);
        assert!(drained(&mut selection).is_empty(), "evaluation rows only");
        selection.choose(&critic, &obs, &proposals, true);
        let training = drained(&mut selection);
        selection.choose(&critic, &obs, &proposals, true);
        selection.choose(&critic, &obs, &proposals, false);
        assert_eq!(drained(&mut selection), training, "an evaluation between");
        let share: f64 = training
            .iter()
            .filter(|(name, _)| name.starts_with("chosen_share_"))
            .map(|(_, v)| v)
            .sum();
        assert!(
            (share - 1.0).abs() < 1e-12,
            "shares of training rows: {share}"
        );
    }

    #[test]
    fn acting_copies_follow_every_critic_step() {
        // With K = 1 the first update of each delay trains the critic alone; the copy that
        // probes Q0 must see it (it used to wait for the next actor update).
        let config = TrainConfig {
            actor_hidden: vec![8],
            critic_hidden: vec![8],
            batch_size: 4,
            ..TrainConfig::default()
        }
        .check()
        .unwrap();
        let context = AgentContext {
            config: &config,
            obs_dim: 2,
            act_dim: 1,
            compute: Compute::new(crate::nn::DeviceKind::Flex).unwrap(),
            seed: 0,
            action_set: None,
        };
        let mut agent = crate::agent::make("td3", context).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut replay = crate::replay::ReplayBuffer::new(16, 2, 1, 0);
        for _ in 0..16 {
            let mut draw =
                |n: usize| -> Vec<f32> { (0..n).map(|_| rng.random_range(-1.0..1.0)).collect() };
            let (obs, action, next) = (draw(2), draw(1), draw(2));
            replay.push(&obs, &action, 1.0, &next, false, &[]);
        }
        let obs = [0.3, -0.2];
        let before = agent.q_landscape(&obs, 5);
        let batch = replay.sample(4, &mut rng);
        agent.update(&batch);
        let after = agent.q_landscape(&obs, 5);
        assert_eq!(
            before[0].proposals, after[0].proposals,
            "the actor has not moved"
        );
        assert_ne!(before[0].values, after[0].values, "the critic has");
    }
}
