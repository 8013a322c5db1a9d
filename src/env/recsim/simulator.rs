//! The simulated users: how they click, how their interests move, the authors' budget.

use super::catalog::centre;
use super::{ClickModel, ITEM_SPREAD, ItemCatalog};
use crate::checkpoint::{CheckpointError, Persist, Snapshot};
use crate::config::{TrainConfig, check, params};
use crate::env::discrete::DiscreteTask;
use crate::env::vectorized::Outcome;
use crate::metrics;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// The authors' user: budget 20, 0.5 per skipped item, at most 4 per click.
pub(super) const BUDGET: f64 = 20.0;
pub(super) const SKIP_COST: f64 = 0.5;
pub(super) const CLICK_COST: f64 = 4.0;

params! {
    /// The simulated users' keys: how they click and how their interests move.
    pub struct UserParams {
        click_model: ClickModel = ClickModel::Softmax, check::type_only,
            "RecSim: softmax over [<e_u, e_i>, score_skip], or `\"proportional\"` (softplus(s) / (softplus(s) + 2), the authors' code)";
        score_skip: f64 = 0.0, check::finite,
            "RecSim: the skip option's score in the softmax click model";
        interest_step: f64 = 0.3, check::unit, "RecSim: the interest dynamics' step y";
        episode_len: usize = 20, check::positive_count, "RecSim: steps per episode";
    }
}

/// How a user responds to a recommendation.
#[derive(Debug, Clone, Copy)]
pub struct UserModel {
    pub click_model: ClickModel,
    pub score_skip: f64,
    pub interest_step: f32,
    pub episode_len: usize,
}

impl UserModel {
    pub(super) fn of(config: &TrainConfig) -> Self {
        let users = UserParams::of(config);
        Self {
            click_model: users.click_model,
            score_skip: users.score_skip,
            interest_step: users.interest_step as f32,
            episode_len: users.episode_len,
        }
    }

    /// Probability of a click on an item of score <e_u, e_i>.
    pub fn click_probability(&self, score: f64) -> f64 {
        match self.click_model {
            ClickModel::Softmax => 1.0 / (1.0 + (self.score_skip - score).exp()),
            ClickModel::Proportional => {
                let s = softplus(score);
                s / (s + 2.0)
            }
        }
    }
}

/// One user session.
pub struct RecSim {
    pub(super) catalog: Arc<ItemCatalog>,
    pub(super) model: UserModel,
    pub interest: Vec<f32>,
    pub(super) t: usize,
    /// The authors' variant: this copy's user.
    pub budgeted: Option<BudgetedUser>,
}

/// The authors' user: one initial interest per copy, an update rate drawn at each reset, and a
/// time budget that ends the session.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BudgetedUser {
    pub initial: Vec<f32>,
    pub alpha: f64,
    pub budget: f64,
}

impl RecSim {
    pub fn new(catalog: Arc<ItemCatalog>, model: UserModel) -> Self {
        Self {
            interest: vec![0.0; catalog.dim],
            catalog,
            model,
            t: 0,
            budgeted: None,
        }
    }

    /// The authors' user for this copy, its initial interest clip(c_0 + 0.35 z) drawn from
    /// `seed`.
    pub fn with_budgeted_user(mut self, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(4);
        let initial = (0..self.catalog.dim)
            .map(|axis| {
                let z: f32 = rng.sample(StandardNormal);
                (centre(0, axis) + ITEM_SPREAD * z).clamp(-1.0, 1.0)
            })
            .collect();
        self.budgeted = Some(BudgetedUser {
            initial,
            alpha: 0.0,
            budget: BUDGET,
        });
        self
    }

    pub fn score(&self, item: usize) -> f64 {
        dot(&self.interest, self.catalog.embedding(item))
    }
}

pub(super) fn dot(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| f64::from(*x) * f64::from(*y))
        .sum()
}

/// The catalog is shared and fixed; the session is the user's interest, the time and the
/// authors' budgeted user.
impl Persist for RecSim {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        snapshot.value(&mut self.interest)?;
        snapshot.value(&mut self.t)?;
        snapshot.value(&mut self.budgeted)
    }
}

impl DiscreteTask for RecSim {
    const METRICS: &'static [&'static str] = &[metrics::CLICK_PROBABILITY.name];

    fn obs_dim(&self) -> usize {
        self.catalog.dim
    }

    fn reset(&mut self, rng: &mut ChaCha8Rng, obs: &mut [f32]) {
        let d = self.catalog.dim;
        let users = &self.catalog.users;
        if let Some(user) = &mut self.budgeted {
            self.interest.copy_from_slice(&user.initial);
            user.alpha = rng.random_range(0.0..1.0);
            user.budget = BUDGET;
        } else if users.is_empty() {
            for v in &mut self.interest {
                *v = rng.random_range(-1.0..=1.0);
            }
        } else {
            let u = rng.random_range(0..users.len() / d);
            self.interest.copy_from_slice(&users[u * d..(u + 1) * d]);
        }
        self.t = 0;
        obs.copy_from_slice(&self.interest);
    }

    fn step(
        &mut self,
        item: usize,
        rng: &mut ChaCha8Rng,
        obs: &mut [f32],
        metrics: &mut Vec<f64>,
    ) -> Outcome {
        if self.budgeted.is_some() {
            return self.budgeted_step(item, rng, obs, metrics);
        }
        let score = self.score(item);
        let p = self.model.click_probability(score);
        let clicked = rng.random_bool(p.clamp(0.0, 1.0));
        if clicked {
            let e = self.catalog.embedding(item);
            let norms = dot(&self.interest, &self.interest).sqrt() * dot(e, e).sqrt();
            let cos = if norms > 0.0 { score / norms } else { 0.0 };
            let sign = if rng.random_bool(((1.0 + cos) / 2.0).clamp(0.0, 1.0)) {
                1.0
            } else {
                -1.0
            };
            let y = self.model.interest_step;
            for (u, x) in self.interest.iter_mut().zip(e) {
                *u = (*u + sign * y * (1.0 - u.abs()) * (x - *u)).clamp(-1.0, 1.0);
            }
        }
        self.t += 1;
        metrics.push(p);
        obs.copy_from_slice(&self.interest);
        Outcome {
            reward: f64::from(u8::from(clicked)),
            terminated: false,
            truncated: self.t >= self.model.episode_len,
        }
    }
}

impl RecSim {
    /// A step of the authors' user (see the module's documentation).
    pub(super) fn budgeted_step(
        &mut self,
        item: usize,
        rng: &mut ChaCha8Rng,
        obs: &mut [f32],
        metrics: &mut Vec<f64>,
    ) -> Outcome {
        let d = self.score(item);
        let s = softplus(if d < 0.0 { d - 1.5 } else { d });
        let p = s / (s + 2.0);
        let clicked = rng.random_bool(p.clamp(0.0, 1.0));
        let user = self.budgeted.as_mut().expect("a budgeted user");
        if clicked {
            let e = self.catalog.embedding(item);
            let (lo, hi) = self
                .interest
                .iter()
                .fold((f32::INFINITY, 0.0f32), |(l, h), u| {
                    (l.min(u.abs()), h.max(u.abs()))
                });
            let towards = rng.random_bool(1.0 / (1.0 + (-d).exp()));
            let sign = if towards { 1.0 } else { -1.0 };
            for (u, x) in self.interest.iter_mut().zip(e) {
                let alpha = if hi > lo {
                    (u.abs() - lo) / (hi - lo)
                } else {
                    0.0
                };
                *u = (*u + sign * alpha * (x - *u)).clamp(-1.0, 1.0);
            }
            let spent = user.budget.min(CLICK_COST);
            user.budget += -spent + user.alpha * spent * f64::from(self.catalog.quality[item]);
        } else {
            user.budget -= SKIP_COST;
        }
        let terminated = user.budget <= 0.0;
        self.t += 1;
        metrics.push(p);
        obs.copy_from_slice(&self.interest);
        Outcome {
            reward: f64::from(u8::from(clicked)),
            terminated,
            truncated: !terminated && self.t >= self.model.episode_len,
        }
    }
}

pub(super) fn softplus(x: f64) -> f64 {
    x.max(0.0) + (-x.abs()).exp().ln_1p()
}
