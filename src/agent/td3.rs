//! TD3 (Fujimoto et al. 2018) as SPEC section 1 fixes it, every detail in this file:
//! twin critics with clipped double-Q targets, target policy smoothing, delayed actor and target
//! updates, Polyak averaging, truncation bootstrapped (only `terminated` stops the target),
//! Adam with a global gradient-norm clip.

use super::{Agent, AgentContext, AgentEntry, Exploration};
use crate::nn::{Actor, Compute, Optim, TwinCritic, matrix, soft_update, values};
use crate::replay::Batch;
use burn::module::Module;
use burn::tensor::Tensor;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

pub(super) const ENTRY: AgentEntry = AgentEntry {
    name: "td3",
    summary: "TD3: one deterministic actor, twin critics (SAVO with K = 1)",
    validate: |config| {
        if config.list_len == 1 {
            Ok(())
        } else {
            Err(format!(
                "td3 is SAVO with K = 1, so list_len must be 1 (got {}); set list_len under [method.savo]",
                config.list_len
            ))
        }
    },
    make: |context| Box::new(Td3::new(context)),
};

pub struct Td3 {
    actor: Actor,
    actor_target: Actor,
    critic: TwinCritic,
    critic_target: TwinCritic,
    /// No-autodiff copy of the actor for acting, refreshed after each actor step.
    acting: Option<Actor>,
    actor_opt: Optim,
    critic_opt: Optim,
    exploration: Exploration,
    rng: ChaCha8Rng,
    compute: Compute,
    obs_dim: usize,
    act_dim: usize,
    gamma: f32,
    tau: f64,
    policy_delay: usize,
    policy_noise: f64,
    noise_clip: f64,
    updates: usize,
    last_critic_loss: Option<Tensor<1>>,
    last_actor_loss: Option<Tensor<1>>,
}

impl Td3 {
    pub fn new(context: AgentContext) -> Self {
        let AgentContext {
            config,
            obs_dim,
            act_dim,
            compute,
            seed,
        } = context;
        let mut init = ChaCha8Rng::seed_from_u64(seed);
        init.set_stream(1);
        let actor = Actor::new(
            obs_dim,
            act_dim,
            &config.actor_hidden,
            &mut init,
            &compute.train,
        );
        let critic = TwinCritic::new(
            obs_dim,
            act_dim,
            &config.critic_hidden,
            &mut init,
            &compute.train,
        );
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(2);
        Self {
            actor_target: actor.valid(),
            critic_target: critic.valid(),
            acting: None,
            actor,
            critic,
            actor_opt: Optim::adam(config.actor_lr, config.grad_clip),
            critic_opt: Optim::adam(config.critic_lr, config.grad_clip),
            exploration: Exploration::new(config, act_dim),
            rng,
            compute,
            obs_dim,
            act_dim,
            gamma: config.gamma as f32,
            tau: config.tau,
            policy_delay: config.policy_delay,
            policy_noise: config.policy_noise,
            noise_clip: config.noise_clip,
            updates: 0,
            last_critic_loss: None,
            last_actor_loss: None,
        }
    }

    /// clip(N(0, policy_noise), -noise_clip, noise_clip) for a [rows, act_dim] batch.
    fn smoothing_noise(&mut self, rows: usize) -> Tensor<2> {
        let (sigma, clip) = (self.policy_noise, self.noise_clip);
        let noise = (0..rows * self.act_dim)
            .map(|_| {
                let z: f64 = self.rng.sample(StandardNormal);
                (sigma * z).clamp(-clip, clip) as f32
            })
            .collect();
        matrix(noise, rows, self.act_dim, &self.compute.plain)
    }

    /// y = r + gamma (1 - terminated) min(Q1', Q2')(s', clip(pi'(s') + smoothing noise)).
    fn critic_target(&mut self, batch: &Batch) -> Tensor<2> {
        let n = batch.size;
        let noise = self.smoothing_noise(n);
        let plain = &self.compute.plain;
        let next_obs = matrix(batch.next_obs.clone(), n, self.obs_dim, plain);
        let next_act = (self.actor_target.forward(next_obs.clone()) + noise).clamp(-1.0, 1.0);
        let next_q = self.critic_target.min_q(next_obs, next_act);
        let reward = matrix(batch.rewards.clone(), n, 1, plain);
        let not_done = matrix(batch.terminated.clone(), n, 1, plain)
            .neg()
            .add_scalar(1.0);
        reward + not_done.mul(next_q).mul_scalar(self.gamma)
    }
}

impl Agent for Td3 {
    fn act(&mut self, obs: &[f32], noise_scale: f64) -> Vec<f32> {
        let rows = obs.len() / self.obs_dim;
        let actor = self.acting.get_or_insert_with(|| self.actor.valid());
        let obs = matrix(obs.to_vec(), rows, self.obs_dim, &self.compute.plain);
        let mut actions = values(actor.forward(obs));
        self.exploration
            .perturb(&mut actions, noise_scale, &mut self.rng);
        actions
    }

    fn observe(&mut self, done: &[bool]) {
        self.exploration.reset(done);
    }

    fn update(&mut self, batch: &Batch) {
        let n = batch.size;
        let target = self.critic_target(batch).autodiff();
        let train = &self.compute.train;
        let obs = matrix(batch.obs.clone(), n, self.obs_dim, train);
        let act = matrix(batch.actions.clone(), n, self.act_dim, train);

        let (q1, q2) = self.critic.forward(obs.clone(), act);
        let critic_loss = (q1 - target.clone()).square().mean() + (q2 - target).square().mean();
        self.last_critic_loss = Some(critic_loss.clone().inner());
        self.critic = self.critic_opt.step(self.critic.clone(), critic_loss);
        self.updates += 1;

        if self.updates % self.policy_delay == 0 {
            // A no-grad critic passes gradients to the actions only, not to its own weights.
            let frozen = self.critic.clone().no_grad();
            let actor_loss = frozen.q1(obs.clone(), self.actor.forward(obs)).mean().neg();
            self.last_actor_loss = Some(actor_loss.clone().inner());
            self.actor = self.actor_opt.step(self.actor.clone(), actor_loss);
            self.acting = None;
            self.actor_target = soft_update(self.actor_target.clone(), &self.actor, self.tau);
            self.critic_target = soft_update(self.critic_target.clone(), &self.critic, self.tau);
        }
    }

    fn diagnostics(&mut self) -> Vec<(String, f64)> {
        let scalar = |t: &Option<Tensor<1>>| {
            t.as_ref()
                .map(|t| f64::from(t.clone().into_scalar::<f32>()))
        };
        [
            ("critic_loss", scalar(&self.last_critic_loss)),
            ("actor_loss", scalar(&self.last_actor_loss)),
        ]
        .into_iter()
        .filter_map(|(name, v)| v.map(|v| (name.to_string(), v)))
        .collect()
    }

    fn param_count(&self) -> usize {
        self.actor.num_params() + self.critic.num_params()
    }
}
