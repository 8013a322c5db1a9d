//! The seven Gymnasium 1.4.0 v5 MuJoCo tasks, through mujoco-rs against MuJoCo 3.17.0.
//!
//! Each task follows Gymnasium's `*_v5.py` line by line: model file, frame skip (with
//! `mj_rnePostConstraint` after the steps), observation layout, reward terms in the same
//! float32/float64 arithmetic NumPy 2 uses, health checks, reset noise and the 1000-step limit.
//! Parity with Gymnasium is checked by `tests/mujoco_parity.rs` on recorded trajectories.
//! Reset noise is drawn from the crate's generator, not NumPy's PCG64.

use super::vectorized::{EnvCopy, Outcome, Vectorized};
use super::{BoxSpace, EnvEntry, EnvError, VecEnv};
use crate::checkpoint::{CheckpointError, Persist, Snapshot};
use mujoco_rs::prelude::*;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

pub const MAX_EPISODE_STEPS: u32 = 1000;

/// A Gymnasium v5 MuJoCo task.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Task {
    Hopper,
    Walker2d,
    HalfCheetah,
    Ant,
    Humanoid,
    InvertedPendulum,
    InvertedDoublePendulum,
}

/// How the initial state is perturbed: uniform for qpos always, uniform or normal for qvel.
enum ResetNoise {
    Uniform(f64),
    UniformNormal(f64),
}

impl Task {
    pub const ALL: [Task; 7] = [
        Task::Hopper,
        Task::Walker2d,
        Task::HalfCheetah,
        Task::Ant,
        Task::Humanoid,
        Task::InvertedPendulum,
        Task::InvertedDoublePendulum,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Task::Hopper => "hopper",
            Task::Walker2d => "walker2d",
            Task::HalfCheetah => "halfcheetah",
            Task::Ant => "ant",
            Task::Humanoid => "humanoid",
            Task::InvertedPendulum => "invertedpendulum",
            Task::InvertedDoublePendulum => "inverteddoublependulum",
        }
    }

    pub fn from_name(name: &str) -> Option<Task> {
        Task::ALL.into_iter().find(|t| t.name() == name)
    }

    fn xml(self) -> &'static str {
        match self {
            Task::Hopper => "hopper.xml",
            Task::Walker2d => "walker2d_v5.xml",
            Task::HalfCheetah => "half_cheetah.xml",
            Task::Ant => "ant.xml",
            Task::Humanoid => "humanoid.xml",
            Task::InvertedPendulum => "inverted_pendulum.xml",
            Task::InvertedDoublePendulum => "inverted_double_pendulum.xml",
        }
    }

    fn frame_skip(self) -> usize {
        match self {
            Task::Hopper | Task::Walker2d => 4,
            Task::InvertedPendulum => 2,
            _ => 5,
        }
    }

    fn reset_noise(self) -> ResetNoise {
        match self {
            Task::Hopper | Task::Walker2d => ResetNoise::Uniform(0.005),
            Task::HalfCheetah | Task::Ant | Task::InvertedDoublePendulum => {
                ResetNoise::UniformNormal(0.1)
            }
            Task::Humanoid | Task::InvertedPendulum => ResetNoise::Uniform(0.01),
        }
    }

    /// Whether the task is one of the two pendulums (their Hard variant lets the first step pass).
    pub fn is_pendulum(self) -> bool {
        matches!(self, Task::InvertedPendulum | Task::InvertedDoublePendulum)
    }
}

/// Where Gymnasium's model files are: `SAVO_MUJOCO_ASSETS`, else what `scripts/provision` made.
pub fn assets_dir() -> PathBuf {
    std::env::var_os("SAVO_MUJOCO_ASSETS")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/vendor/mujoco-from-scripts-provision/assets"
            ))
        })
}

/// Routes MuJoCo's messages (e.g. the humanoid model's deprecation warning) to the `log` crate,
/// and so to the program's log, instead of stdout and a MUJOCO_LOG.TXT in the working folder.
fn route_mujoco_messages() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    // SAFETY: `Once` runs this before any model is loaded through this module, and every
    // MuJoCo call of the crate goes through a model loaded here.
    ONCE.call_once(|| unsafe { install_logging_hook() });
}

fn load_model(task: Task) -> Result<MjModel, EnvError> {
    route_mujoco_messages();
    let path = assets_dir().join(task.xml());
    if !path.exists() {
        return Err(EnvError::Invalid {
            env: task.name().into(),
            message: format!(
                "model file {} is missing: run `scripts/provision` (or set SAVO_MUJOCO_ASSETS to Gymnasium's mujoco/assets folder)",
                path.display()
            ),
        });
    }
    MjModel::from_xml(&path).map_err(|e| EnvError::Invalid {
        env: task.name().into(),
        message: format!("cannot load {}: {e}", path.display()),
    })
}

/// NumPy's pairwise summation (`np.add.reduce` on a contiguous array), for bit-level parity.
fn np_sum<T: Copy + Default + std::ops::Add<Output = T>>(a: &[T]) -> T {
    let n = a.len();
    if n < 8 {
        a.iter().fold(T::default(), |s, x| s + *x)
    } else if n <= 128 {
        let mut r: [T; 8] = std::array::from_fn(|j| a[j]);
        let full = n - n % 8;
        for chunk in a[8..full].chunks_exact(8) {
            for j in 0..8 {
                r[j] = r[j] + chunk[j];
            }
        }
        let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for x in &a[full..] {
            res = res + *x;
        }
        res
    } else {
        let mut half = n / 2;
        half -= half % 8;
        np_sum(&a[..half]) + np_sum(&a[half..])
    }
}

/// `weight * np.sum(np.square(action))` on a float32 action: float32 throughout (NumPy 2).
fn ctrl_cost_f32(weight: f64, action: &[f32]) -> f64 {
    let squares: Vec<f32> = action.iter().map(|a| a * a).collect();
    f64::from(weight as f32 * np_sum(&squares))
}

fn sum_squares(values: impl Iterator<Item = f64>) -> f64 {
    let squares: Vec<f64> = values.map(|v| v * v).collect();
    np_sum(&squares)
}

/// One simulator of a task.
pub struct Mujoco {
    task: Task,
    data: MjData<Box<MjModel>>,
    init_qpos: Vec<f64>,
    /// Steps of the current episode.
    steps: u32,
    dt: f64,
    obs_dim: usize,
    action_space: BoxSpace,
}

impl Mujoco {
    pub fn new(task: Task) -> Result<Self, EnvError> {
        let data = MjData::new(Box::new(load_model(task)?));
        let init_qpos = data.qpos().to_vec();
        let model = data.model();
        let dt = model.ffi().opt.timestep * task.frame_skip() as f64;
        let (low, high): (Vec<f32>, Vec<f32>) = model
            .actuator_ctrlrange()
            .iter()
            .map(|r| (r[0] as f32, r[1] as f32))
            .unzip();
        let mut sim = Self {
            task,
            data,
            init_qpos,
            steps: 0,
            dt,
            obs_dim: 0,
            action_space: BoxSpace::new(low, high),
        };
        sim.obs_dim = sim.observation_f64().len();
        Ok(sim)
    }

    /// `num_envs` simulators of `task` stepped together.
    pub fn vectorized(task: Task, num_envs: usize) -> Result<Vectorized<Self>, EnvError> {
        let sims = (0..num_envs)
            .map(|_| Self::new(task))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Vectorized::new(sims))
    }

    pub fn task(&self) -> Task {
        self.task
    }

    /// Put in state (qpos, qvel) as Gymnasium's `set_state` does.
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) {
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().copy_from_slice(qvel);
        self.data.forward();
        self.steps = 0;
    }

    /// Starts a new episode with reset noise drawn from `rng`.
    pub fn reset_from(&mut self, rng: &mut ChaCha8Rng) {
        self.data.reset();
        let (pos_scale, vel) = match self.task.reset_noise() {
            ResetNoise::Uniform(s) => (s, ResetNoise::Uniform(s)),
            ResetNoise::UniformNormal(s) => (s, ResetNoise::UniformNormal(s)),
        };
        let qpos: Vec<f64> = self
            .init_qpos
            .iter()
            .map(|q| q + rng.random_range(-pos_scale..pos_scale))
            .collect();
        let nv = self.data.qvel().len();
        let qvel: Vec<f64> = (0..nv)
            .map(|_| match vel {
                ResetNoise::Uniform(s) => rng.random_range(-s..s),
                ResetNoise::UniformNormal(s) => s * rng.sample::<f64, _>(StandardNormal),
            })
            .collect();
        self.data.qpos_mut().copy_from_slice(&qpos);
        self.data.qvel_mut().copy_from_slice(&qvel);
        self.data.forward();
        self.steps = 0;
    }

    /// The float64 observation, as Gymnasium's `_get_obs` builds it.
    pub fn observation_f64(&self) -> Vec<f64> {
        let d = &self.data;
        let (qpos, qvel) = (d.qpos(), d.qvel());
        let clip10 = |v: &f64| v.clamp(-10.0, 10.0);
        let mut obs = Vec::with_capacity(self.obs_dim);
        match self.task {
            Task::Hopper | Task::Walker2d => {
                obs.extend_from_slice(&qpos[1..]);
                obs.extend(qvel.iter().map(clip10));
            }
            Task::HalfCheetah => {
                obs.extend_from_slice(&qpos[1..]);
                obs.extend_from_slice(qvel);
            }
            Task::Ant => {
                obs.extend_from_slice(&qpos[2..]);
                obs.extend_from_slice(qvel);
                obs.extend(
                    d.cfrc_ext()[1..]
                        .iter()
                        .flatten()
                        .map(|f| f.clamp(-1.0, 1.0)),
                );
            }
            Task::Humanoid => {
                obs.extend_from_slice(&qpos[2..]);
                obs.extend_from_slice(qvel);
                obs.extend(d.cinert()[1..].iter().flatten());
                obs.extend(d.cvel()[1..].iter().flatten());
                obs.extend_from_slice(&d.qfrc_actuator()[6..]);
                obs.extend(d.cfrc_ext()[1..].iter().flatten());
            }
            Task::InvertedPendulum => {
                obs.extend_from_slice(qpos);
                obs.extend_from_slice(qvel);
            }
            Task::InvertedDoublePendulum => {
                obs.push(qpos[0]);
                obs.extend(qpos[1..].iter().map(|q| q.sin()));
                obs.extend(qpos[1..].iter().map(|q| q.cos()));
                obs.extend(qvel.iter().map(clip10));
                obs.push(d.qfrc_constraint()[0].clamp(-10.0, 10.0));
            }
        }
        obs
    }

    /// Where the task measures forward progress (x of the root, the torso's xy, the centre of mass).
    fn position(&self) -> [f64; 2] {
        let d = &self.data;
        match self.task {
            Task::Ant => {
                let p = d.xpos()[1];
                [p[0], p[1]]
            }
            Task::Humanoid => {
                let mass = d.model().body_mass();
                let xipos = d.xipos();
                let mut num = [0.0; 2];
                for (m, x) in mass.iter().zip(xipos) {
                    num[0] += m * x[0];
                    num[1] += m * x[1];
                }
                let total = np_sum(mass);
                [num[0] / total, num[1] / total]
            }
            _ => [d.qpos()[0], 0.0],
        }
    }

    /// Reward and termination of the step just taken, from Gymnasium's `step` / `_get_rew`.
    fn reward(&self, action: &[f32], before: [f64; 2], obs: &[f64]) -> (f64, bool) {
        let d = &self.data;
        let (qpos, qvel) = (d.qpos(), d.qvel());
        let after = self.position();
        let x_velocity = (after[0] - before[0]) / self.dt;
        match self.task {
            Task::Hopper => {
                let state_ok = qpos
                    .iter()
                    .chain(qvel)
                    .skip(2)
                    .all(|v| -100.0 < *v && *v < 100.0);
                let healthy = state_ok && 0.7 < qpos[1] && -0.2 < qpos[2] && qpos[2] < 0.2;
                let reward =
                    (x_velocity + if healthy { 1.0 } else { 0.0 }) - ctrl_cost_f32(1e-3, action);
                (reward, !healthy)
            }
            Task::Walker2d => {
                let healthy = 0.8 < qpos[1] && qpos[1] < 2.0 && -1.0 < qpos[2] && qpos[2] < 1.0;
                let reward =
                    (x_velocity + if healthy { 1.0 } else { 0.0 }) - ctrl_cost_f32(1e-3, action);
                (reward, !healthy)
            }
            Task::HalfCheetah => (x_velocity - ctrl_cost_f32(0.1, action), false),
            Task::Ant => {
                let finite = qpos.iter().chain(qvel).all(|v| v.is_finite());
                let healthy = finite && (0.2..=1.0).contains(&qpos[2]);
                let contact =
                    5e-4 * sum_squares(d.cfrc_ext().iter().flatten().map(|f| f.clamp(-1.0, 1.0)));
                let costs = ctrl_cost_f32(0.5, action) + contact;
                (
                    (x_velocity + if healthy { 1.0 } else { 0.0 }) - costs,
                    !healthy,
                )
            }
            Task::Humanoid => {
                let healthy = 1.0 < qpos[2] && qpos[2] < 2.0;
                let ctrl = 0.1 * sum_squares(d.ctrl().iter().copied());
                let contact =
                    (5e-7 * sum_squares(d.cfrc_ext().iter().flatten().copied())).min(10.0);
                let reward =
                    (1.25 * x_velocity + if healthy { 5.0 } else { 0.0 }) - (ctrl + contact);
                (reward, !healthy)
            }
            Task::InvertedPendulum => {
                let terminated = !obs.iter().all(|v| v.is_finite()) || obs[1].abs() > 0.2;
                (if terminated { 0.0 } else { 1.0 }, terminated)
            }
            Task::InvertedDoublePendulum => {
                let site = d.site_xpos()[0];
                let (x, y) = (site[0], site[2]);
                let terminated = y <= 1.0;
                let dist_penalty = 0.01 * x * x + (y - 2.0) * (y - 2.0);
                let vel_penalty = 0.001 * qvel[1] * qvel[1] + 0.005 * qvel[2] * qvel[2];
                let alive = if terminated { 0.0 } else { 10.0 };
                (alive - dist_penalty - vel_penalty, terminated)
            }
        }
    }

    /// Steps with `ctrl` (the simulator's control) and returns (obs, reward, terminated,
    /// truncated); `action` is what the reward's control cost sees.
    pub fn step_copy(&mut self, ctrl: &[f32], action: &[f32]) -> (Vec<f64>, f64, bool, bool) {
        let before = self.position();
        self.simulate(ctrl);
        self.steps += 1;
        let truncated = self.steps >= MAX_EPISODE_STEPS;
        let obs = self.observation_f64();
        let (reward, terminated) = self.reward(action, before, &obs);
        (obs, reward, terminated, truncated)
    }

    /// The simulator's part of a step: control in, `frame_skip` mj_steps, then
    /// `mj_rnePostConstraint` (Gymnasium's `do_simulation`). That last call only fills the
    /// contact-force fields (cacc, cfrc_int, cfrc_ext), which feed nothing back into the
    /// dynamics, so it is skipped for the tasks that never read them.
    pub fn simulate(&mut self, ctrl: &[f32]) {
        self.mj_steps(ctrl);
        if matches!(self.task, Task::Ant | Task::Humanoid) {
            self.data.rne_post_constraint();
        }
    }

    /// Control in, then `frame_skip` bare `mj_step` calls: the raw simulator.
    pub fn mj_steps(&mut self, ctrl: &[f32]) {
        let data = &mut self.data;
        for (c, a) in data.ctrl_mut().iter_mut().zip(ctrl) {
            *c = f64::from(*a);
        }
        for _ in 0..self.task.frame_skip() {
            data.step();
        }
    }

    /// Steps taken so far in the current episode.
    pub fn episode_steps(&self) -> u32 {
        self.steps
    }
}

/// One step of a simulator as the adapter sees it: the action is the control, the float64
/// observation is written in f32.
pub(super) fn outcome(step: (Vec<f64>, f64, bool, bool), obs: &mut [f32]) -> Outcome {
    let (observation, reward, terminated, truncated) = step;
    for (o, v) in obs.iter_mut().zip(observation) {
        *o = v as f32;
    }
    Outcome {
        reward,
        terminated,
        truncated,
    }
}

impl EnvCopy for Mujoco {
    fn observation_space(&self) -> BoxSpace {
        BoxSpace::uniform(self.obs_dim, f32::NEG_INFINITY, f32::INFINITY)
    }
    fn action_space(&self) -> BoxSpace {
        self.action_space.clone()
    }
    fn reset(&mut self, rng: &mut ChaCha8Rng, obs: &mut [f32]) {
        self.reset_from(rng);
        for (o, v) in obs.iter_mut().zip(self.observation_f64()) {
            *o = v as f32;
        }
    }
    fn step(
        &mut self,
        action: &[f32],
        _: &mut ChaCha8Rng,
        obs: &mut [f32],
        _: &mut Vec<f64>,
    ) -> Outcome {
        outcome(self.step_copy(action, action), obs)
    }
}

impl Persist for Mujoco {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        snapshot.value(&mut self.steps)?;
        snapshot.part(
            &mut self.data,
            |data| Ok(postcard::to_stdvec(&Physics::of(data))?),
            |data, bytes| postcard::from_bytes::<Physics>(&bytes)?.apply(data),
        )
    }
}

/// What a copy's next steps depend on: MuJoCo's integration state (all that `mj_step` reads),
/// and the body positions the last step left, which the next reward reads as "before"
/// (Gymnasium reads them without a fresh `mj_forward`, so they are not recomputed here either).
#[derive(Serialize, Deserialize)]
struct Physics {
    integration: Vec<f64>,
    xpos: Vec<[f64; 3]>,
    xipos: Vec<[f64; 3]>,
}

impl Physics {
    const SPEC: u32 = MjtState::mjSTATE_INTEGRATION as u32;

    fn of(data: &MjData<Box<MjModel>>) -> Self {
        Self {
            integration: data.state(Self::SPEC).to_vec(),
            xpos: data.xpos().to_vec(),
            xipos: data.xipos().to_vec(),
        }
    }

    fn apply(self, data: &mut MjData<Box<MjModel>>) -> Result<(), CheckpointError> {
        let mismatch = |what: &str| {
            CheckpointError::Invalid(format!("the checkpoint's MuJoCo {what} has another size"))
        };
        if self.xpos.len() != data.xpos().len() || self.xipos.len() != data.xipos().len() {
            return Err(mismatch("model"));
        }
        data.set_state(&self.integration, Self::SPEC)
            .map_err(|_| mismatch("state"))?;
        data.xpos_mut().copy_from_slice(&self.xpos);
        data.xipos_mut().copy_from_slice(&self.xipos);
        Ok(())
    }
}

fn make(name: &str, num_envs: usize) -> Result<Box<dyn VecEnv>, EnvError> {
    let task = Task::from_name(name).expect("registered names are tasks");
    Ok(Box::new(Mujoco::vectorized(task, num_envs)?))
}

/// SPEC defaults of a MuJoCo task (plain or Hard): a 1K warm-up for the pendulums, 10K otherwise.
pub(super) fn defaults_of(name: &str) -> Vec<(&'static str, serde_json::Value)> {
    if name.starts_with("inverted") {
        vec![("warmup_steps", serde_json::json!(1000))]
    } else {
        Vec::new()
    }
}

macro_rules! entries {
    ($($task:literal: $summary:literal),* $(,)?) => {
        pub(super) const ENTRIES: &[EnvEntry] = &[$(
            EnvEntry {
                name: $task,
                discrete: false,
                docs: "environments/mujoco.md",
                summary: $summary,
                defaults: || defaults_of($task),
                episode_limit: |_| MAX_EPISODE_STEPS as usize,
                keys: &[],
                metrics: &[],
                make: |_, n| make($task, n),
            },
        )*];
    };
}

entries! {
    "hopper": "Gymnasium Hopper-v5 (11 obs, 3 actions)",
    "walker2d": "Gymnasium Walker2d-v5 (17 obs, 6 actions)",
    "halfcheetah": "Gymnasium HalfCheetah-v5 (17 obs, 6 actions)",
    "ant": "Gymnasium Ant-v5 with contact forces (105 obs, 8 actions)",
    "humanoid": "Gymnasium Humanoid-v5 (348 obs, 17 actions)",
    "invertedpendulum": "Gymnasium InvertedPendulum-v5 (4 obs, 1 action)",
    "inverteddoublependulum": "Gymnasium InvertedDoublePendulum-v5 (9 obs, 1 action)",
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn np_sum_matches_numpy_blocking() {
        // For n >= 8 NumPy adds in 8 lanes, then ((r0+r1)+(r2+r3))+((r4+r5)+(r6+r7)), then the rest.
        let a: Vec<f32> = (0..11).map(|i| 1.0 + i as f32 * 1e-7).collect();
        let r = &a[..8];
        let lanes = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        assert_eq!(np_sum(&a), lanes + a[8] + a[9] + a[10]);
        assert_eq!(np_sum(&[1.0f64, 2.0, 3.0]), 6.0);
    }
}
