//! Every metric a job stores in `eval_metrics`, declared once: its name, unit and meaning. The
//! trainer, the tasks and the agents write through these declarations ([`Metric::value`],
//! [`Metric::nth`]), the report reads through them, `savo-sweep metrics` lists them, and the
//! book's reference page is `savo-sweep metrics --markdown` (a test keeps the two equal).
//!
//! Who writes a metric is not written here: each method's and task's registry entry lists the
//! metrics it writes ([`Writes`]), and the catalog derives the "written by" column from the
//! entries (a test checks every job against its entries). Only the trainer's own metrics,
//! which every job stores, say so here ([`Writers::EveryJob`]). A built-in metric is one
//! constant here and one line of [`REGISTRY`]; a method or task added from outside the crate
//! declares its own in its entry.

use std::fmt::Display;

/// One stored metric, or a family of them (`chosen_share_0`, `chosen_share_1`, ...).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Metric {
    /// The stored name, or a family's common prefix.
    pub name: &'static str,
    /// A family's suffix as documented (`i`, `variant`); `None` for a single metric.
    pub suffix: Option<&'static str>,
    pub unit: &'static str,
    pub meaning: &'static str,
    pub writers: Writers,
}

/// Which jobs write a metric.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Writers {
    /// The trainer, for every job.
    EveryJob,
    /// The methods and tasks whose registry entries list it ([`Writes`]).
    Entries,
}

/// A metric a method or a task writes, and when, where not always (`"K > 1"`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Writes {
    pub metric: Metric,
    /// The condition, or empty for every job of the entry.
    pub when: &'static str,
}

impl Writes {
    pub const fn always(metric: Metric) -> Self {
        Self { metric, when: "" }
    }

    pub const fn when(metric: Metric, when: &'static str) -> Self {
        Self { metric, when }
    }
}

impl Metric {
    /// A single metric's row of an evaluation.
    pub fn value(self, value: f64) -> (String, f64) {
        debug_assert!(self.suffix.is_none(), "{} is a family", self.name);
        (self.name.to_string(), value)
    }

    /// The stored name of member `suffix` of a family.
    pub fn named(self, suffix: impl Display) -> String {
        debug_assert!(self.suffix.is_some(), "{} is not a family", self.name);
        format!("{}{suffix}", self.name)
    }

    /// Member `suffix` of a family's row of an evaluation.
    pub fn nth(self, suffix: impl Display, value: f64) -> (String, f64) {
        (self.named(suffix), value)
    }

    /// The name as documented: a family's with its suffix in angle brackets.
    pub fn display_name(&self) -> String {
        match self.suffix {
            Some(suffix) => format!("{}<{suffix}>", self.name),
            None => self.name.to_string(),
        }
    }

    /// Whether `stored` is this metric, or a member of this family.
    pub fn matches(&self, stored: &str) -> bool {
        match self.suffix {
            None => stored == self.name,
            Some(_) => stored
                .strip_prefix(self.name)
                .is_some_and(|rest| !rest.is_empty()),
        }
    }
}

impl Metric {
    /// A single metric that the entries listing it write.
    pub const fn single(name: &'static str, unit: &'static str, meaning: &'static str) -> Self {
        Self {
            name,
            suffix: None,
            unit,
            meaning,
            writers: Writers::Entries,
        }
    }

    /// A family of metrics (`name` + suffix) that the entries listing it write.
    pub const fn family(
        name: &'static str,
        suffix: &'static str,
        unit: &'static str,
        meaning: &'static str,
    ) -> Self {
        Self {
            suffix: Some(suffix),
            ..Self::single(name, unit, meaning)
        }
    }

    /// This metric, written by the trainer for every job.
    const fn every_job(self) -> Self {
        Self {
            writers: Writers::EveryJob,
            ..self
        }
    }
}

pub const UPDATES: Metric =
    Metric::single("updates", "count", "gradient updates so far").every_job();
pub const TRAIN_RETURN: Metric = Metric::single(
    "train_return",
    "return",
    "mean return of the training episodes finished since the previous evaluation (absent when none finished)",
).every_job();
pub const RETURN_VARIANT: Metric = Metric::family(
    "return_",
    "variant",
    "return",
    "the evaluation return of another noise-free acting rule of the agent: `return_actor0` is actor 0 alone (the paper's Fig. 4b); SAVO's `return_zeroed_link` and `return_shuffled_link` are its list with actors 1..K-1 reading a zero summary of the earlier proposals, or the summary of another evaluation state's list; every list of 2 to 16 proposals whose noise-free acting draws nothing (not the sampling methods' Gaussian candidates) also stores `return_min_twin` (its proposals picked by min(Q1, Q2)) and, on tasks with invalid regions, `return_valid_only` (Q1's pick among the valid proposals only: an oracle)",
);
pub const EPISODE_LENGTH: Metric = Metric::single(
    "episode_length",
    "steps",
    "mean length of the evaluation's episodes (shorter than the time limit where they ended in a terminal state, as a fall)",
).every_job();
pub const LENGTH_VARIANT: Metric = Metric::family(
    "length_",
    "variant",
    "steps",
    "the mean evaluation episode length of another noise-free acting rule (`length_actor0`: actor 0 alone), beside `return_<variant>`",
);
pub const REGRET: Metric = Metric::single(
    "regret",
    "fraction",
    "normalized regret (best - reached) / best of the evaluation's actions, averaged over its steps",
);
pub const VALID_ACTION: Metric = Metric::single(
    "valid_action",
    "fraction",
    "evaluation steps whose action fell inside the valid regions",
);
pub const SUCCESS: Metric = Metric::single(
    "success",
    "fraction",
    "evaluation episodes that reached the goal",
);
pub const CLICK_PROBABILITY: Metric = Metric::single(
    "click_probability",
    "probability",
    "mean probability that the user clicks the recommended item, over evaluation steps",
);
pub const CRITIC_LOSS: Metric = Metric::single(
    "critic_loss",
    "squared return",
    "the primary twin critic's TD loss, (Q1 - y)^2 + (Q2 - y)^2, at the last update",
);
pub const ACTOR_LOSS: Metric = Metric::single(
    "actor_loss",
    "Q value",
    "the actors' loss at the last actor update (minus the Q they ascend; the greedy methods': their regression or likelihood loss)",
);
pub const EXPLORATION_NOISE: Metric = Metric::single(
    "exploration_noise",
    "action units",
    "mean |change| the exploration noise made to an action coordinate (in [-1, 1], after clipping; every proposal of a list), over the training steps since the previous evaluation: it shows when exploration dies out (absent when no step was perturbed)",
);
pub const SUCCESSIVE_CRITIC_LOSS: Metric = Metric::single(
    "successive_critic_loss",
    "squared return",
    "the successive critics' (and the discrete surrogate Q_0's) regression loss to the pruned targets, summed, at the last update",
);
pub const JOINT_CRITIC_LOSS: Metric = Metric::single(
    "joint_critic_loss",
    "squared return",
    "the joint critic's regression loss to max_i Qbar(s, a_i)",
);
pub const IMITATION_CRITIC_LOSS: Metric = Metric::single(
    "imitation_critic_loss",
    "squared return",
    "the imitation twin critic's loss to the best candidate's Qbar",
);
pub const PROPOSAL_LOSS: Metric = Metric::single(
    "proposal_loss",
    "log-likelihood",
    "the proposal policy's loss: minus the log-likelihood of the top samples, minus its entropy bonus",
);
pub const PROPOSAL_Q_GAIN: Metric = Metric::single(
    "proposal_q_gain",
    "Q value",
    "mean Q1 of the best proposal sample over Q1 of the actor's action, at the last actor update (stored as `q_improvement` before it was renamed)",
);
pub const PROPOSAL_SAMPLES: Metric = Metric::single(
    "proposal_samples",
    "count",
    "proposal samples scored by Q1 per state in an update (stored as `q_evaluations` before it was renamed)",
);
pub const Q_IMPROVEMENT: Metric = Metric::single(
    "q_improvement",
    "Q value",
    "mean Q1(s, executed) - Q1(s, a_0) over the training actions chosen since the previous evaluation (the paper's Fig. 4a)",
);
pub const Q_A0: Metric = Metric::single(
    "q_a0",
    "Q value",
    "mean Q1(s, a_0) over the training actions chosen since the previous evaluation: the scale of `q_improvement` in this method's own critic (the authors' `max_Q_improvement_percent` divides by it row by row, `large_rl/policy/wolp.py`)",
);
pub const Q_EVALUATIONS: Metric = Metric::single(
    "q_evaluations",
    "count",
    "actions scored by Q1 per acting step (K, the candidates, or CEM's population x iterations)",
);
pub const CHOSEN_SHARE: Metric = Metric::family(
    "chosen_share_",
    "i",
    "fraction",
    "how often proposal i was executed, over the training actions chosen since the previous evaluation (only i = 0 beyond 16 candidates)",
);
pub const SATURATED_SHARE: Metric = Metric::family(
    "saturated_share_",
    "i",
    "fraction",
    "the share of proposal i's coordinates at the edge of the actor's tanh (abs(a) >= 1 - 1e-6, where 1 - a^2 < 2e-6 passes back almost none of its gradient), before exploration noise, over the training actions since the previous evaluation",
);
pub const DISTINCT_PROPOSALS: Metric = Metric::single(
    "distinct_proposals",
    "count",
    "how many different actions the list offered, on average over the training actions chosen since the previous evaluation (lists of 2 to 16; on discrete tasks counted after the 1-NN mapping, so proposals that fall on one item count once): K when every proposal differs, 1 when the list collapses onto one action",
);
pub const EVAL_CHOSEN_SHARE: Metric = Metric::family(
    "eval_chosen_share_",
    "i",
    "fraction",
    "how often proposal i was executed over the evaluation's steps (noise-free; `chosen_share_<i>` is training's)",
);
pub const Q1_BIAS: Metric = Metric::family(
    "q1_bias_",
    "i",
    "return",
    "over the evaluation steps that executed proposal i: Q1(s, a_i) minus the discounted return that followed (steps of a time-truncated episode count only with at least ln 0.01 / ln gamma steps after them, 459 at gamma 0.99); absent when no such step executed i",
);
pub const TWIN_GAP: Metric = Metric::family(
    "twin_gap_",
    "i",
    "Q value",
    "mean Q1(s, a_i) - Q2(s, a_i) over the evaluation's steps, every proposal i whether executed or not (the default selection reads Q1 alone, `selection_critic = \"min_twin\"` their minimum; TD3's target takes min(Q1, Q2))",
);
pub const SUMMARY_GRAD_NORM_ACTORS: Metric = Metric::single(
    "summary_grad_norm_actors",
    "norm",
    "SAVO: the mean global gradient norm (before clipping) of the actors' summarizers' steps since the previous evaluation, averaged over the summarizers with an optimizer of their own (the shared one, or each actor's under `summary_lr`)",
);
pub const SUMMARY_GRAD_NORM_CRITICS: Metric = Metric::single(
    "summary_grad_norm_critics",
    "norm",
    "SAVO: as `summary_grad_norm_actors`, for the successive critics' summarizers",
);
pub const INVALID_SHARE: Metric = Metric::family(
    "invalid_share_",
    "i",
    "fraction",
    "tasks with invalid regions: the share of proposal i's actions over the evaluation's steps that fell outside every valid region, whether executed or not",
);

/// Every metric, in the order of the reference page's table.
pub const REGISTRY: &[Metric] = &[
    UPDATES,
    TRAIN_RETURN,
    RETURN_VARIANT,
    EPISODE_LENGTH,
    LENGTH_VARIANT,
    REGRET,
    VALID_ACTION,
    SUCCESS,
    CLICK_PROBABILITY,
    CRITIC_LOSS,
    ACTOR_LOSS,
    EXPLORATION_NOISE,
    SUCCESSIVE_CRITIC_LOSS,
    JOINT_CRITIC_LOSS,
    IMITATION_CRITIC_LOSS,
    PROPOSAL_LOSS,
    PROPOSAL_Q_GAIN,
    PROPOSAL_SAMPLES,
    Q_IMPROVEMENT,
    Q_A0,
    Q_EVALUATIONS,
    CHOSEN_SHARE,
    DISTINCT_PROPOSALS,
    SATURATED_SHARE,
    EVAL_CHOSEN_SHARE,
    Q1_BIAS,
    TWIN_GAP,
    INVALID_SHARE,
    SUMMARY_GRAD_NORM_ACTORS,
    SUMMARY_GRAD_NORM_CRITICS,
];

/// The reference page's table of `metrics`, each with who writes it (`Catalog::metrics`).
pub fn markdown(metrics: &[(Metric, String)]) -> String {
    let mut out = String::from("| metric | unit | meaning | written by |\n|---|---|---|---|\n");
    for (m, writers) in metrics {
        out.push_str(&format!(
            "| `{}` | {} | {} | {} |\n",
            m.display_name(),
            m.unit,
            m.meaning,
            writers
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The declaration of a stored name.
    fn lookup(stored: &str) -> Option<&'static Metric> {
        REGISTRY.iter().find(|m| m.matches(stored))
    }

    #[test]
    fn names_and_families_are_found_and_unambiguous() {
        assert_eq!(lookup("critic_loss"), Some(&CRITIC_LOSS));
        assert_eq!(lookup("chosen_share_2"), Some(&CHOSEN_SHARE));
        assert_eq!(lookup("return_actor0"), Some(&RETURN_VARIANT));
        assert_eq!(lookup("chosen_share_"), None, "a family needs its suffix");
        assert_eq!(lookup("loss"), None);
        for m in REGISTRY {
            let example = match m.suffix {
                Some(_) => m.named("x"),
                None => m.name.to_string(),
            };
            let owners = REGISTRY.iter().filter(|o| o.matches(&example)).count();
            assert_eq!(owners, 1, "{example} belongs to one declaration");
        }
    }
}
