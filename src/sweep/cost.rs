//! What a sweep will cost on this machine, before running it: each distinct job shape
//! (method, env, networks, K, batch, copies) is timed for a moment on one thread (acting and
//! stepping, gradient updates, single-copy evaluation steps), and each job's budget is priced
//! at those rates. Evaluation is priced at full-length episodes, an upper bound.

use crate::agent::{Acting, AgentContext};
use crate::list_eval::Reselect;
use crate::nn::{Compute, DeviceKind};
use crate::replay::ReplayBuffer;
use crate::train::JobSpec;
use anyhow::Result;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

// The rates are stored (`cost_rates`), so their row type lives with the store.
pub use crate::store::Rates;

/// A job's work: transitions, updates and (upper-bound) evaluation steps per acting rule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Work {
    pub transitions: u64,
    pub updates: u64,
    pub eval_steps: u64,
}

impl Work {
    pub fn of(job: &JobSpec) -> Result<Self> {
        let c = &job.config;
        let learning = c.total_steps.saturating_sub(c.warmup_steps);
        let evaluations = c.total_steps / c.eval_every + 2;
        let limit = (job.catalog.task(&job.env)?.episode_limit)(c) as u64;
        Ok(Self {
            transitions: c.total_steps,
            updates: learning / c.update_every * c.updates_per_phase as u64,
            eval_steps: evaluations * c.eval_episodes as u64 * limit,
        })
    }

    pub fn seconds(&self, rates: &Rates) -> f64 {
        self.transitions as f64 * rates.transition
            + self.updates as f64 * rates.update
            + (self.eval_steps * rates.eval_rules as u64) as f64 * rates.eval_step
    }
}

/// The keys that set a job's cost per unit of work: everything but budgets, schedules, seeds
/// and the replay capacity. Stored with its rates (`cost_rates`), so that `list` prices a
/// sweep without timing it again.
pub fn shape(job: &JobSpec) -> String {
    let mut map = job.config.to_map();
    for budget in [
        "total_steps",
        "eval_every",
        "eval_episodes",
        "warmup_steps",
        "update_every",
        "updates_per_phase",
        "buffer_size",
        "probe_steps",
        "eps_start",
        "eps_end",
        "eps_decay_steps",
        "selection_epsilon",
        "selection_eps_end",
        "selection_eps_decay_steps",
        "task_seed",
    ] {
        map.remove(budget);
    }
    format!(
        "{} {} {}",
        job.method,
        job.env,
        serde_json::Value::Object(map)
    )
}

/// Times `job`'s shape for about `seconds` in all.
pub fn measure(job: &JobSpec, seconds: f64) -> Result<Rates> {
    // A small replay: the timing needs a few batches, not a full buffer.
    let config = job
        .config
        .clone()
        .with(|c| c.buffer_size = 4 * c.batch_size.max(1024))?;
    let compute = Compute::new(DeviceKind::Flex)?;
    let mut env = job.catalog.env(&job.env, &config, config.num_envs)?;
    let (obs_dim, act_dim) = (env.observation_space().dim(), env.action_space().dim());
    let context = |compute: Compute| AgentContext {
        config: &config,
        obs_dim,
        act_dim,
        compute,
        seed: 0,
        action_set: env.action_set(),
    };
    let mut agent = job.catalog.agent(&job.method, context(compute))?;
    let extras = agent.replay_extras();
    let mut replay = ReplayBuffer::new(config.buffer_size, obs_dim, act_dim, extras);
    let n = config.num_envs;
    let budget = Duration::from_secs_f64(seconds / 3.0);

    let mut obs = env.reset(0);
    let mut env_actions = vec![0.0f32; n * act_dim];
    let (started, mut transitions) = (Instant::now(), 0usize);
    while transitions < config.batch_size || started.elapsed() < budget {
        let actions = agent.act(&obs, Acting::Explore(1.0));
        let taken = agent.take_extras();
        env.env_actions(&actions, &mut env_actions);
        let out = env.step(&env_actions);
        replay.push_step(&obs, &actions, &out, &taken);
        let done: Vec<bool> = (0..n).map(|i| out.done(i)).collect();
        agent.observe(&done);
        obs = out.obs;
        transitions += n;
    }
    let transition = started.elapsed().as_secs_f64() / transitions as f64;

    let mut rng = ChaCha8Rng::seed_from_u64(0);
    agent.update(&replay.sample(config.batch_size, &mut rng));
    let (started, mut updates) = (Instant::now(), 0usize);
    while updates < 2 || started.elapsed() < budget {
        agent.update(&replay.sample(config.batch_size, &mut rng));
        updates += 1;
    }
    let update = started.elapsed().as_secs_f64() / updates as f64;

    let mut single = job.catalog.env(&job.env, &config, 1)?;
    let mut obs = single.reset(1);
    let mut one_action = vec![0.0f32; act_dim];
    let (started, mut steps) = (Instant::now(), 0usize);
    let mut traced = false;
    while steps < 10 || started.elapsed() < budget {
        let action = agent.act(&obs, Acting::Greedy);
        traced = agent.take_list_trace().is_some() && !agent.greedy_acting_draws();
        single.env_actions(&action, &mut one_action);
        obs = single.step(&one_action).obs;
        steps += 1;
    }
    // The agent's rule, the other selection rules for a traced list, the agent's variants.
    let regions = single.valid_actions(&one_action).is_some();
    Ok(Rates {
        transition,
        update,
        eval_step: started.elapsed().as_secs_f64() / steps as f64,
        eval_rules: 1 + Reselect::applicable(traced, regions).count() + agent.eval_variants().len(),
    })
}

/// A sweep's estimated cost.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimate {
    /// Seconds per job, in the sweep's order.
    pub job_seconds: Vec<f64>,
    /// Distinct job shapes.
    pub shapes: usize,
}

impl Estimate {
    pub fn core_hours(&self) -> f64 {
        self.job_seconds.iter().sum::<f64>() / 3600.0
    }
}

/// The distinct shapes among `jobs`, each with its first job.
fn shapes_of(jobs: &[JobSpec]) -> BTreeMap<String, &JobSpec> {
    let mut shapes = BTreeMap::new();
    for job in jobs {
        shapes.entry(shape(job)).or_insert(job);
    }
    shapes
}

/// Times every distinct shape among `jobs` (on `threads` threads, one shape each): the rates
/// by shape.
pub fn measure_all(
    jobs: &[JobSpec],
    seconds_per_shape: f64,
    threads: usize,
) -> Result<BTreeMap<String, Rates>> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.max(1))
        .build()?;
    let shapes: Vec<(String, &JobSpec)> = shapes_of(jobs).into_iter().collect();
    pool.install(|| {
        shapes
            .par_iter()
            .with_max_len(1)
            .map(|(key, job)| Ok((key.clone(), measure(job, seconds_per_shape)?)))
            .collect()
    })
}

/// Prices every job at `rates`, or names how many shapes have none.
pub fn estimate(jobs: &[JobSpec], rates: &BTreeMap<String, Rates>) -> Result<Estimate, usize> {
    let shapes = shapes_of(jobs);
    let missing = shapes.keys().filter(|s| !rates.contains_key(*s)).count();
    if missing > 0 {
        return Err(missing);
    }
    let job_seconds = jobs
        .iter()
        .map(|job| {
            let work = Work::of(job).expect("a resolved job's env is registered");
            work.seconds(&rates[&shape(job)])
        })
        .collect();
    Ok(Estimate {
        job_seconds,
        shapes: shapes.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::{Map, json};

    #[test]
    fn prices_work_at_measured_rates() {
        let mut overrides = Map::new();
        for (k, v) in [
            ("total_steps", json!(2000)),
            ("warmup_steps", json!(1000)),
            ("eval_every", json!(1000)),
            ("eval_episodes", json!(2)),
            ("update_every", json!(10)),
            ("updates_per_phase", json!(5)),
            ("actor_hidden", json!([16])),
            ("critic_hidden", json!([16])),
            ("batch_size", json!(16)),
            ("list_len", json!(2)),
        ] {
            overrides.insert(k.into(), v);
        }
        let job = JobSpec::resolve(
            &crate::catalog::Catalog::builtin(),
            "savo",
            "pendulum",
            0,
            &overrides,
        )
        .unwrap();
        let work = Work::of(&job).unwrap();
        // 1000 learning transitions, a phase of 5 every 10; evaluations at 0, 1000, 2000 (+1
        // slack), 2 episodes of 200 steps, each of the list and of actor 0 alone.
        assert_eq!(work.updates, 500);
        assert_eq!(work.eval_steps, 4 * 2 * 200);
        let rates = measure(&job, 0.15).unwrap();
        assert!(rates.transition > 0.0 && rates.update > rates.transition);
        // The list, min(Q1, Q2)'s pick from it, actor 0 alone and the two link ablations.
        assert_eq!(rates.eval_rules, 5);
        let other_seed = JobSpec::resolve(
            &crate::catalog::Catalog::builtin(),
            "savo",
            "pendulum",
            7,
            &overrides,
        )
        .unwrap();
        let jobs = [job, other_seed];
        assert_eq!(
            estimate(&jobs, &BTreeMap::new()),
            Err(1),
            "one shape untimed"
        );
        let rates = measure_all(&jobs, 0.15, 1).unwrap();
        assert_eq!(rates.len(), 1, "seeds share a shape");
        let estimate = estimate(&jobs, &rates).unwrap();
        assert_eq!(estimate.shapes, 1);
        assert_eq!(estimate.job_seconds[0], estimate.job_seconds[1]);
        assert!(estimate.core_hours() > 0.0);
    }
}
