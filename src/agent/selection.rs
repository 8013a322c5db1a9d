//! Choosing among proposals by Q1: SAVO's selection (the executed action is the proposal of
//! highest primary Q1, or of highest min(Q1, Q2) where `selection_critic` says so), the
//! paper's epsilon critic, the metrics of what was chosen, and the trace of an evaluation's
//! choice that the trainer diagnoses (`list_eval`).

use super::{EpsilonSchedule, Stream, stream};
use crate::checkpoint::{CheckpointError, Persist, Snapshot};
use crate::config::{TrainConfig, check, params};
use crate::metrics;
use crate::nn::{TwinCritic, matrix, values};
use burn::tensor::Tensor;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

params! {
    /// The estimate SAVO's selection maximizes over the proposals.
    pub struct SelectionParams {
        selection_critic: SelectionCritic = SelectionCritic::Q1, check::type_only,
            "`savo`, `savo-no-link` and `ensemble`: the estimate whose argmax over the proposals is executed, `\"q1\"` (the paper; the authors' code, whose twin-min branch is dead) or `\"min_twin\"`, min(Q1, Q2) as TD3's target takes (issue 37's remedy: on Hopper-Hard Q1's margins between proposals lie inside its error); `q_improvement` stays measured under Q1";
    }
}

/// The estimate a selection maximizes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SelectionCritic {
    /// The primary critic's first head, Q1.
    Q1,
    /// The smaller of the primary critic's twin heads.
    MinTwin,
}

/// Which proposal acting executed, and by how much it beat a_0 under Q1.
pub(super) struct Selection {
    critic: SelectionCritic,
    q_improvement: f64,
    /// The sum of Q1(s, a_0) over the same rows.
    q_first: f64,
    /// The sum over the same rows of how many distinct actions the list offered (lists of at
    /// most `TRACED_PROPOSALS`).
    distinct: u64,
    rows: u64,
    chosen: Vec<u64>,
    epsilon: EpsilonSchedule,
    /// Rows chosen while exploring: the epsilon schedule's clock (transitions after warm-up).
    explored: u64,
    rng: ChaCha8Rng,
    /// The last noise-free choice's trace, until taken (never saved: it lives for one step).
    trace: Option<ListTrace>,
}

/// Lists longer than this (k-NN candidate sets) are not traced.
const TRACED_PROPOSALS: usize = 16;

/// One noise-free choice among K proposals, per row: what each proposal was, what both twin
/// critics said of it and which one was executed. Vectors are proposal-major, each row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct ListTrace {
    pub proposals: Vec<Vec<f32>>,
    pub q1: Vec<Vec<f32>>,
    pub q2: Vec<Vec<f32>>,
    pub chosen: Vec<usize>,
}

impl ListTrace {
    pub fn len(&self) -> usize {
        self.proposals.len()
    }

    pub fn is_empty(&self) -> bool {
        self.proposals.is_empty()
    }

    /// Row r of proposal `chosen[r]`, for every row: the actions a choice executes.
    pub fn executing(&self, chosen: &[usize]) -> Vec<f32> {
        gather_rows(&self.proposals, chosen)
    }
}

/// The epsilon clock, the choice generator and the metrics gathered since the last drain.
impl Persist for Selection {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        snapshot.value(&mut self.q_improvement)?;
        snapshot.value(&mut self.q_first)?;
        snapshot.value(&mut self.distinct)?;
        snapshot.value(&mut self.rows)?;
        snapshot.value(&mut self.chosen)?;
        snapshot.value(&mut self.explored)?;
        snapshot.value(&mut self.rng)
    }
}

impl Selection {
    /// What picking among proposals writes at each evaluation.
    pub(super) const METRICS: &'static [metrics::Writes] = &[
        metrics::Writes::always(metrics::Q_IMPROVEMENT),
        metrics::Writes::always(metrics::Q_A0),
        metrics::Writes::always(metrics::Q_EVALUATIONS),
        metrics::Writes::always(metrics::CHOSEN_SHARE),
        metrics::Writes::when(metrics::DISTINCT_PROPOSALS, "a list of 2 to 16 proposals"),
    ];

    /// What the trainer diagnoses from the traces of evaluation's choices (`list_eval`).
    pub(super) const EVAL_METRICS: &'static [metrics::Writes] = &[
        metrics::Writes::when(metrics::EVAL_CHOSEN_SHARE, "a list of 2 to 16 proposals"),
        metrics::Writes::when(metrics::Q1_BIAS, "a list of 2 to 16 proposals"),
        metrics::Writes::when(metrics::TWIN_GAP, "a list of 2 to 16 proposals"),
        metrics::Writes::when(
            metrics::RETURN_VARIANT,
            "a list of 2 to 16 proposals: `return_min_twin`, `return_valid_only`",
        ),
        metrics::Writes::when(metrics::LENGTH_VARIANT, "a list of 2 to 16 proposals"),
    ];

    /// A selection among `k` proposals by `critic`'s estimate (the methods that do not declare
    /// `selection_critic` pass Q1, whatever a sweep sets).
    pub fn new(k: usize, critic: SelectionCritic, config: &TrainConfig, seed: u64) -> Self {
        Self {
            critic,
            q_improvement: 0.0,
            q_first: 0.0,
            distinct: 0,
            rows: 0,
            chosen: vec![0; k],
            epsilon: EpsilonSchedule::selection(config),
            explored: 0,
            rng: stream(seed, Stream::Selection),
            trace: None,
        }
    }

    /// Per row of `obs`, the proposal (row-major, like `obs`) with the highest Q1 of `critic`
    /// (min(Q1, Q2) under `selection_critic = "min_twin"`), recorded. While `exploring`, a row
    /// takes a uniformly random proposal instead with probability epsilon
    /// (`selection_epsilon`, on its schedule).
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
    /// while `exploring` (training's) count towards `q_improvement` and `chosen_share_i`; a
    /// noise-free choice (evaluation's) of at most 16 proposals leaves its trace, with Q2
    /// computed beside Q1 (it takes part in the choice only under `"min_twin"`).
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
        let head = |second: bool| -> Vec<Vec<f32>> {
            proposals
                .iter()
                .map(|a| {
                    let a = matrix(a.clone(), rows, act_dim, &device);
                    values(if second {
                        critic.q2(obs.clone(), a)
                    } else {
                        critic.q1(obs.clone(), a)
                    })
                })
                .collect()
        };
        let q = head(false);
        let short = proposals.len() <= TRACED_PROPOSALS;
        let traced = !exploring && short;
        let q2 = (traced || self.critic == SelectionCritic::MinTwin).then(|| head(true));
        // What the argmax reads: Q1 itself, or the twin minimum row by row.
        let twin_min: Option<Vec<Vec<f32>>> = match (self.critic, &q2) {
            (SelectionCritic::MinTwin, Some(q2)) => Some(
                q.iter()
                    .zip(q2)
                    .map(|(a, b)| a.iter().zip(b).map(|(x, y)| x.min(*y)).collect())
                    .collect(),
            ),
            _ => None,
        };
        let score = twin_min.as_ref().unwrap_or(&q);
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
                    .max_by(|x, y| score[*x][r].total_cmp(&score[*y][r]))
                    .expect("at least one proposal")
            };
            if exploring {
                self.q_improvement += f64::from(q[best][r] - q[0][r]);
                self.q_first += f64::from(q[0][r]);
                self.chosen[best] += 1;
                if short {
                    self.distinct += distinct_rows(proposals, r, act_dim) as u64;
                }
            }
            chosen.push(best);
        }
        if exploring {
            self.rows += rows as u64;
        } else if let (true, Some(q2)) = (traced, q2) {
            self.trace = Some(ListTrace {
                proposals: proposals.to_vec(),
                q1: q,
                q2,
                chosen: chosen.clone(),
            });
        }
        chosen
    }

    /// The trace of the last noise-free choice, moved out.
    pub fn take_trace(&mut self) -> Option<ListTrace> {
        self.trace.take()
    }

    /// `q_improvement` and `chosen_share_i` since the last call, then starts over.
    pub fn drain(&mut self, out: &mut Vec<(String, f64)>) {
        if self.rows == 0 {
            return;
        }
        let rows = self.rows as f64;
        out.push(metrics::Q_IMPROVEMENT.value(self.q_improvement / rows));
        out.push(metrics::Q_A0.value(self.q_first / rows));
        let k = self.chosen.len();
        out.push(metrics::Q_EVALUATIONS.value(k as f64));
        // Many candidates (k-NN over a fraction of the items): only how often the first wins.
        let shown = if k <= 16 { k } else { 1 };
        for (i, c) in self.chosen.iter().take(shown).enumerate() {
            out.push(metrics::CHOSEN_SHARE.nth(i, *c as f64 / rows));
        }
        if k <= TRACED_PROPOSALS {
            out.push(metrics::DISTINCT_PROPOSALS.value(self.distinct as f64 / rows));
        }
        self.q_improvement = 0.0;
        self.q_first = 0.0;
        self.distinct = 0;
        self.rows = 0;
        self.chosen.fill(0);
    }
}

/// How many different actions (bit for bit) the proposals hold in row `r`: on a discrete task,
/// after the 1-NN mapping, how many different items the list offers there.
fn distinct_rows(proposals: &[Vec<f32>], r: usize, d: usize) -> usize {
    // Pairwise, without allocating: this runs for every row of every training step.
    let same = |x: &[f32], y: &[f32]| x.iter().zip(y).all(|(a, b)| a.to_bits() == b.to_bits());
    (0..proposals.len())
        .filter(|&i| {
            !(0..i).any(|j| {
                same(
                    &proposals[i][r * d..(r + 1) * d],
                    &proposals[j][r * d..(r + 1) * d],
                )
            })
        })
        .count()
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
        let mut selection = Selection::new(3, SelectionCritic::Q1, &config, 0);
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
        let mut selection = Selection::new(4, SelectionCritic::Q1, &config, 0);
        for _ in 0..5 {
            assert_eq!(selection.choose(&critic, &obs, &proposals, true), argmax);
        }
    }

    /// Under `selection_critic = "min_twin"` acting and evaluation execute the argmax of
    /// min(Q1, Q2), which differs from Q1's on some rows of an untrained critic, and the trace
    /// still records both heads.
    #[test]
    fn min_twin_executes_the_argmax_of_the_smaller_head() {
        let device = Device::flex();
        let critic = TwinCritic::new(3, 2, &[16], &mut ChaCha8Rng::seed_from_u64(4), &device);
        let rows = 300;
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut uniform =
            |n: usize| -> Vec<f32> { (0..n).map(|_| rng.random_range(-1.0f32..=1.0)).collect() };
        let obs = matrix(uniform(rows * 3), rows, 3, &device);
        let proposals: Vec<Vec<f32>> = (0..3).map(|_| uniform(rows * 2)).collect();
        let head = |second: bool| -> Vec<Vec<f32>> {
            proposals
                .iter()
                .map(|a| {
                    let a = matrix(a.clone(), rows, 2, &device);
                    values(if second {
                        critic.q2(obs.clone(), a)
                    } else {
                        critic.q1(obs.clone(), a)
                    })
                })
                .collect()
        };
        let (q1, q2) = (head(false), head(true));
        let argmax = |value: &dyn Fn(usize, usize) -> f32| -> Vec<usize> {
            (0..rows)
                .map(|r| {
                    (0..3)
                        .max_by(|x, y| value(*x, r).total_cmp(&value(*y, r)))
                        .unwrap()
                })
                .collect()
        };
        let by_min = argmax(&|i, r| q1[i][r].min(q2[i][r]));
        let by_q1 = argmax(&|i, r| q1[i][r]);
        assert!(
            by_min != by_q1,
            "the test needs rows where the rules differ"
        );
        let mut config = TrainConfig::default();
        config
            .declared
            .insert("selection_critic".into(), serde_json::json!("min_twin"));
        let chosen = SelectionParams::of(&config).selection_critic;
        assert_eq!(chosen, SelectionCritic::MinTwin);
        let mut selection = Selection::new(3, chosen, &config, 0);
        assert_eq!(selection.choose(&critic, &obs, &proposals, true), by_min);
        assert_eq!(selection.choose(&critic, &obs, &proposals, false), by_min);
        let trace = selection
            .take_trace()
            .expect("a noise-free choice of 3 is traced");
        assert_eq!((&trace.q1, &trace.q2), (&q1, &q2));
        // Q1's improvement of what min(Q1, Q2) executed: below Q1's own choice's.
        let mut out = Vec::new();
        selection.drain(&mut out);
        let improvement = out[0].1;
        let by_q1_improvement = (0..rows)
            .map(|r| f64::from(q1[by_q1[r]][r] - q1[0][r]))
            .sum::<f64>()
            / rows as f64;
        assert!(
            improvement < by_q1_improvement,
            "{improvement} vs {by_q1_improvement}"
        );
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
        let mut selection = Selection::new(3, SelectionCritic::Q1, &config, 0);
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
    fn distinct_proposals_counts_the_different_actions_a_list_offers() {
        let device = Device::flex();
        let critic = TwinCritic::new(2, 2, &[8], &mut ChaCha8Rng::seed_from_u64(2), &device);
        let obs = matrix(vec![0.3, -0.2, 0.5, 0.1], 2, 2, &device);
        // Row 0: all three proposals on one action (as three proposals on one item after the
        // 1-NN mapping); row 1: three different actions, two of them sharing a coordinate.
        let proposals = vec![
            vec![0.5, -0.5, 0.1, 0.2],
            vec![0.5, -0.5, 0.1, 0.3],
            vec![0.5, -0.5, 0.4, 0.2],
        ];
        let config = TrainConfig {
            selection_epsilon: 0.0,
            ..TrainConfig::default()
        };
        let mut selection = Selection::new(3, SelectionCritic::Q1, &config, 0);
        selection.choose(&critic, &obs, &proposals, true);
        selection.choose(&critic, &obs, &proposals, false);
        let mut out = Vec::new();
        selection.drain(&mut out);
        let distinct = out
            .iter()
            .find(|(name, _)| name == "distinct_proposals")
            .map(|(_, v)| *v);
        assert_eq!(distinct, Some(2.0), "(1 + 3) / 2 training rows: {out:?}");
    }
}
