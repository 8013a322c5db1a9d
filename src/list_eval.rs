//! Why a list's choice helps or hurts, measured on the evaluation's own episodes: per list
//! index, how often it was executed, how far Q1 at the executed proposal was from the
//! discounted return that followed, how far Q1 and Q2 disagree on it, and (tasks with invalid
//! regions) how often it fell outside them. The selection executes argmax_i Q1(s, a_i) (or
//! of min(Q1, Q2) under `selection_critic = "min_twin"`), so a list can lose to its own a_0
//! only where that estimate ranks a worse later proposal first: these say where.

use crate::agent::ListTrace;
use crate::env::VecEnv;
use crate::metrics;

/// Another rule for picking among a traced list's proposals at evaluation, in place of the
/// agent's own (issue 37's selection diagnoses; nothing in the agent changes). Under
/// `selection_critic = "min_twin"`, `MinTwin` is the agent's own rule run again: a check that
/// `return_min_twin` equals `return`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reselect {
    /// The proposal of highest min(Q1, Q2), the estimate TD3's target takes.
    MinTwin,
    /// Q1's choice among the proposals inside the valid regions (a_0 where none is): an
    /// oracle the agent does not have, on tasks with invalid regions only.
    ValidOnly,
}

impl Reselect {
    pub const ALL: [Self; 2] = [Self::MinTwin, Self::ValidOnly];

    /// The rules an evaluation also runs: every one for a list that left a trace, but
    /// `ValidOnly` only on a task with invalid regions.
    pub fn applicable(traced: bool, regions: bool) -> impl Iterator<Item = Self> {
        Self::ALL
            .into_iter()
            .filter(move |rule| traced && (*rule != Self::ValidOnly || regions))
    }

    /// The variant's name in `return_<variant>` and `length_<variant>`.
    pub fn name(self) -> &'static str {
        match self {
            Self::MinTwin => "min_twin",
            Self::ValidOnly => "valid_only",
        }
    }

    /// The actions (row-major, in [-1, 1]) this rule executes from `trace`; `None` where it
    /// does not apply (validity on a task without invalid regions).
    pub fn actions(self, trace: &ListTrace, env: &dyn VecEnv) -> Option<Vec<f32>> {
        let rows = trace.chosen.len();
        let k = trace.len();
        let chosen: Vec<usize> = match self {
            Self::MinTwin => (0..rows)
                .map(|r| {
                    let value = |i: usize| trace.q1[i][r].min(trace.q2[i][r]);
                    (0..k)
                        .max_by(|x, y| value(*x).total_cmp(&value(*y)))
                        .expect("a proposal")
                })
                .collect(),
            Self::ValidOnly => {
                let validity: Vec<Vec<bool>> =
                    validity(trace, env).into_iter().collect::<Option<_>>()?;
                (0..rows)
                    .map(|r| {
                        (0..k)
                            .filter(|i| validity[*i][r])
                            .max_by(|x, y| trace.q1[*x][r].total_cmp(&trace.q1[*y][r]))
                            .unwrap_or(0)
                    })
                    .collect()
            }
        };
        Some(trace.executing(&chosen))
    }
}

/// Per proposal of `trace`, whether each row's action would be executed in `env` as it stands
/// (`None` for a task without invalid regions).
fn validity(trace: &ListTrace, env: &dyn VecEnv) -> Vec<Option<Vec<bool>>> {
    trace
        .proposals
        .iter()
        .map(|proposal| {
            let mut bounded = vec![0.0f32; proposal.len()];
            env.env_actions(proposal, &mut bounded);
            env.valid_actions(&bounded)
        })
        .collect()
}

/// A time-truncated episode's step counts towards Q1's bias only with at least this many
/// steps after it, so that the cut tail weighs under 1% of the discounted return.
pub fn horizon(gamma: f64) -> usize {
    if gamma <= 0.0 {
        1
    } else if gamma >= 1.0 {
        usize::MAX
    } else {
        (0.01f64.ln() / gamma.ln()).ceil() as usize
    }
}

/// One step of an episode: its reward and, where traced, the executed index and its Q1.
type Traced = (f64, Option<(usize, f64)>);

/// One evaluation's per-index sums, over the traced steps of its copies' episodes.
pub struct ListEval {
    gamma: f64,
    /// Steps traced (rows of running copies).
    rows: u64,
    executed: Vec<u64>,
    twin_gap: Vec<f64>,
    /// Proposals outside every valid region, where the task has regions.
    invalid: Option<Vec<u64>>,
    bias_sum: Vec<f64>,
    bias_steps: Vec<u64>,
    /// Per copy, its episode so far.
    episodes: Vec<Vec<Traced>>,
    /// Per copy, the traced choice of the step in flight.
    pending: Vec<Option<(usize, f64)>>,
}

impl ListEval {
    pub fn new(k: usize, copies: usize, gamma: f64) -> Self {
        Self {
            gamma,
            rows: 0,
            executed: vec![0; k],
            twin_gap: vec![0.0; k],
            invalid: None,
            bias_sum: vec![0.0; k],
            bias_steps: vec![0; k],
            episodes: vec![Vec::new(); copies],
            pending: vec![None; copies],
        }
    }

    /// The choice made for the copies still `running`, before the step: each proposal's
    /// validity is asked of `env` as it stands.
    pub fn choose(&mut self, trace: &ListTrace, running: &[bool], env: &dyn VecEnv) {
        let k = self.executed.len();
        let validity = validity(trace, env);
        for (r, run) in running.iter().enumerate() {
            if !run {
                continue;
            }
            self.rows += 1;
            let c = trace.chosen[r];
            self.executed[c] += 1;
            self.pending[r] = Some((c, f64::from(trace.q1[c][r])));
            for i in 0..k {
                self.twin_gap[i] += f64::from(trace.q1[i][r] - trace.q2[i][r]);
                if let Some(valid) = &validity[i] {
                    let invalid = self.invalid.get_or_insert_with(|| vec![0; k]);
                    invalid[i] += u64::from(!valid[r]);
                }
            }
        }
    }

    /// Copy `copy`'s reward of the step, and whether its episode ended (`terminated`: in a
    /// terminal state, else cut by the time limit).
    pub fn reward(&mut self, copy: usize, reward: f64, ended: Option<bool>) {
        let traced = self.pending[copy].take();
        self.episodes[copy].push((reward, traced));
        if let Some(terminated) = ended {
            let episode = std::mem::take(&mut self.episodes[copy]);
            self.close(&episode, terminated);
        }
    }

    /// Adds an ended episode's steps to the biases: Q1 at the executed proposal minus the
    /// discounted return from that step on.
    fn close(&mut self, episode: &[Traced], terminated: bool) {
        let enough = horizon(self.gamma);
        let mut to_go = 0.0;
        for (t, (reward, traced)) in episode.iter().enumerate().rev() {
            to_go = reward + self.gamma * to_go;
            let after = episode.len() - t;
            if let Some((i, q1)) = traced
                && (terminated || after >= enough)
            {
                self.bias_sum[*i] += q1 - to_go;
                self.bias_steps[*i] += 1;
            }
        }
    }

    /// The evaluation's metrics, per index; nothing when no step was traced.
    pub fn metrics(&self) -> Vec<(String, f64)> {
        let mut out = Vec::new();
        if self.rows == 0 {
            return out;
        }
        let rows = self.rows as f64;
        for i in 0..self.executed.len() {
            out.push(metrics::EVAL_CHOSEN_SHARE.nth(i, self.executed[i] as f64 / rows));
            if self.bias_steps[i] > 0 {
                out.push(metrics::Q1_BIAS.nth(i, self.bias_sum[i] / self.bias_steps[i] as f64));
            }
            out.push(metrics::TWIN_GAP.nth(i, self.twin_gap[i] / rows));
            if let Some(invalid) = &self.invalid {
                out.push(metrics::INVALID_SHARE.nth(i, invalid[i] as f64 / rows));
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn value(metrics: &[(String, f64)], name: &str) -> Option<f64> {
        metrics.iter().find(|(n, _)| n == name).map(|(_, v)| *v)
    }

    /// Two rows, two proposals of one coordinate: min(Q1, Q2) picks what Q1 alone would not.
    #[test]
    fn min_twin_picks_the_proposal_of_highest_min_of_both_critics() {
        let trace = ListTrace {
            proposals: vec![vec![0.1, 0.2], vec![0.7, 0.8]],
            q1: vec![vec![1.0, 5.0], vec![2.0, 3.0]],
            q2: vec![vec![1.5, 5.0], vec![0.5, 3.5]],
            chosen: vec![1, 0],
        };
        let env = crate::catalog::Catalog::builtin()
            .env("landscape", &crate::config::Checked::default(), 2)
            .unwrap();
        // Row 0: min 1.0 against 0.5, so a_0; row 1: 5.0 against 3.0, a_0 again.
        assert_eq!(
            Reselect::MinTwin.actions(&trace, env.as_ref()),
            Some(vec![0.1, 0.2])
        );
        assert_eq!(Reselect::ValidOnly.actions(&trace, env.as_ref()), None);
    }

    #[test]
    fn the_horizon_leaves_under_one_percent_of_the_return() {
        let h = horizon(0.99);
        assert_eq!(h, 459);
        assert!(0.99f64.powi(h as i32) <= 0.01 && 0.99f64.powi(h as i32 - 1) > 0.01);
    }

    /// Two steps, index 1 executed then index 0, in a terminated episode: the biases are Q1
    /// minus the discounted return from each step.
    #[test]
    fn biases_subtract_the_discounted_return_that_followed() {
        let mut eval = ListEval::new(2, 1, 0.5);
        eval.pending[0] = Some((1, 10.0));
        eval.rows += 1;
        eval.executed[1] += 1;
        eval.reward(0, 2.0, None);
        eval.pending[0] = Some((0, 3.0));
        eval.rows += 1;
        eval.executed[0] += 1;
        eval.reward(0, 4.0, Some(true));
        let m = eval.metrics();
        // Step 0: 2 + 0.5 * 4 = 4, bias 10 - 4; step 1: 4, bias 3 - 4.
        assert_eq!(value(&m, "q1_bias_1"), Some(6.0));
        assert_eq!(value(&m, "q1_bias_0"), Some(-1.0));
        assert_eq!(value(&m, "eval_chosen_share_1"), Some(0.5));
        assert_eq!(value(&m, "invalid_share_0"), None, "no regions");
    }

    /// A truncated episode's late steps have too short a tail to count.
    #[test]
    fn truncated_episodes_count_only_steps_with_a_long_tail() {
        let gamma = 0.5; // horizon 7
        let mut eval = ListEval::new(1, 1, gamma);
        for t in 0..10 {
            eval.pending[0] = Some((0, 0.0));
            eval.reward(0, 1.0, (t == 9).then_some(false));
        }
        assert_eq!(
            eval.bias_steps[0], 4,
            "steps 0-3 have 7 or more steps after them"
        );
    }
}
