//! SAVO's networks grouped as it trains them: the actors, the successive critics, their
//! optimizers (one per module, one for a shared summarizer) and the plain copies that act.

use super::keys::SummaryParams;
use crate::checkpoint::{CheckpointError, Persist, Snapshot};
use crate::config::TrainConfig;
use crate::nn::{Actor, Optim, SuccessiveActor, SuccessiveCritic, Summary, TwinCritic};
use burn::module::Module;
use burn::tensor::{Gradients, Tensor};

/// What actors i >= 1 read of the earlier proposals when acting: their summary as trained, or
/// (evaluation's link ablations, issue 37) a zero summary, or another state's list.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Link {
    Intact,
    Zeroed,
    Shuffled,
}

/// Actor 0, actors 1..K-1 and, with `shared_summarizer`, the one summarizer they all read.
#[derive(Module, Debug)]
pub(super) struct Actors {
    pub(super) first: Actor,
    pub(super) successive: Vec<SuccessiveActor>,
    pub(super) summary: Option<Summary>,
}

impl Actors {
    /// Per actor 0..K-1, whether it has a summarizer of its own.
    pub(super) fn owners(&self) -> Vec<bool> {
        let successive = self.successive.iter().map(|a| a.has_own_summary());
        std::iter::once(false).chain(successive).collect()
    }

    /// Actor i >= 1 given the previous proposals a_0..a_{i-1}.
    pub(super) fn nth(&self, i: usize, obs: Tensor<2>, previous: &[Tensor<2>]) -> Tensor<2> {
        self.successive[i - 1].forward(obs, previous, self.summary.as_ref())
    }

    /// Actor i >= 1 with its link to a_0..a_{i-1} as `link` says.
    pub(super) fn nth_linked(
        &self,
        i: usize,
        obs: Tensor<2>,
        previous: &[Tensor<2>],
        link: Link,
    ) -> Tensor<2> {
        match link {
            Link::Intact => self.nth(i, obs, previous),
            Link::Zeroed => {
                self.successive[i - 1].forward_zeroed_summary(obs, previous, self.summary.as_ref())
            }
            Link::Shuffled => {
                // Each row's earlier proposals are the next row's (the last takes the first's):
                // a summary of another state's list, with no random draw.
                // One row has no other state: its own list stands (narrowing to 0 rows panics).
                let rows = obs.dims()[0];
                if rows < 2 {
                    return self.nth(i, obs, previous);
                }
                let rotated: Vec<Tensor<2>> = previous
                    .iter()
                    .map(|p| {
                        Tensor::cat(
                            vec![p.clone().narrow(0, 1, rows - 1), p.clone().narrow(0, 0, 1)],
                            0,
                        )
                    })
                    .collect();
                self.nth(i, obs, &rotated)
            }
        }
    }

    /// The K successive proposals (noise-free) at `obs`.
    pub(super) fn propose(&self, obs: &Tensor<2>) -> Vec<Tensor<2>> {
        let mut list = vec![self.first.forward(obs.clone())];
        for i in 1..=self.successive.len() {
            let next = self.nth(i, obs.clone(), &list);
            list.push(next);
        }
        list
    }
}

/// Successive critics Q_1..Q_{K-1} and, with `shared_summarizer`, their one summarizer.
#[derive(Module, Debug)]
pub(super) struct Critics {
    pub(super) successive: Vec<SuccessiveCritic>,
    pub(super) summary: Option<Summary>,
}

impl Critics {
    /// Per successive critic, whether it has a summarizer of its own.
    pub(super) fn owners(&self) -> Vec<bool> {
        self.successive
            .iter()
            .map(|c| c.has_own_summary())
            .collect()
    }

    /// Q_i(s, a_<i, act), i >= 1.
    pub(super) fn q(
        &self,
        i: usize,
        obs: Tensor<2>,
        previous: &[Tensor<2>],
        act: Tensor<2>,
    ) -> Tensor<2> {
        self.successive[i - 1].forward(obs, previous, act, self.summary.as_ref())
    }

    /// Q_i at each of `acts`, summarizing a_<i once.
    pub(super) fn q_each<const N: usize>(
        &self,
        i: usize,
        obs: Tensor<2>,
        previous: &[Tensor<2>],
        acts: [Tensor<2>; N],
    ) -> [Tensor<2>; N] {
        self.successive[i - 1].forward_each(obs, previous, acts, self.summary.as_ref())
    }
}

/// One optimizer per module (each clips its own gradient norm) and one for a shared summarizer;
/// with `summary_lr`, one per module's own summarizer too (module i's entry, `None` without).
pub(super) struct Optims {
    pub(super) modules: Vec<Optim>,
    pub(super) summary: Option<Optim>,
    pub(super) own_summaries: Vec<Option<Optim>>,
}

/// A module's own summarizer, which `summary_lr` steps apart from the rest of the module.
pub(super) trait OwnSummary {
    fn own_summary(&mut self) -> Option<&mut Summary>;
}

impl OwnSummary for Actor {
    fn own_summary(&mut self) -> Option<&mut Summary> {
        None
    }
}

impl OwnSummary for SuccessiveActor {
    fn own_summary(&mut self) -> Option<&mut Summary> {
        self.summary_mut()
    }
}

impl OwnSummary for SuccessiveCritic {
    fn own_summary(&mut self) -> Option<&mut Summary> {
        self.summary_mut()
    }
}

impl Optims {
    /// Steps taken by all of them.
    pub(super) fn steps(&self) -> u64 {
        self.modules
            .iter()
            .chain(&self.summary)
            .chain(self.own_summaries.iter().flatten())
            .map(Optim::steps)
            .sum()
    }

    /// `owners[i]`: whether module i has a summarizer of its own.
    pub(super) fn new(owners: &[bool], shared: bool, lr: f64, config: &TrainConfig) -> Self {
        let adam = |lr| Optim::adam(lr, config.grad_clip);
        let summary_lr = SummaryParams::of(config).summary_lr;
        let (own_lr, apart) = if summary_lr > 0.0 {
            (summary_lr, true)
        } else {
            (lr, false)
        };
        Self {
            modules: owners.iter().map(|_| adam(lr)).collect(),
            summary: shared.then(|| adam(own_lr).tracking_norm()),
            own_summaries: owners
                .iter()
                .map(|owns| (*owns && apart).then(|| adam(own_lr).tracking_norm()))
                .collect(),
        }
    }

    /// Steps module `i` with its share of `grads`: its own summarizer first when it has an
    /// optimizer of its own (which takes the summarizer's gradients), then the rest.
    pub(super) fn apply<M: Module + OwnSummary>(
        &mut self,
        i: usize,
        module: &mut M,
        grads: &mut Gradients,
    ) {
        if let (Some(opt), Some(summary)) = (&mut self.own_summaries[i], module.own_summary()) {
            *summary = opt.apply(summary.clone(), grads);
        }
        *module = self.modules[i].apply(module.clone(), grads);
    }

    /// The mean gradient norm (before clipping) of the summarizers' steps since the last
    /// call, over the summarizers with an optimizer of their own (the shared one, or each
    /// module's under `summary_lr`); `None` where none has one or none stepped.
    pub(super) fn take_summary_norm(&mut self) -> Option<f64> {
        let norms: Vec<f64> = self
            .summary
            .iter_mut()
            .chain(self.own_summaries.iter_mut().flatten())
            .filter_map(Optim::take_mean_norm)
            .collect();
        (!norms.is_empty()).then(|| norms.iter().sum::<f64>() / norms.len() as f64)
    }

    /// Steps the shared summarizer, if there is one, with its share of `grads`.
    pub(super) fn apply_summary(&mut self, summary: &mut Option<Summary>, grads: &mut Gradients) {
        if let (Some(summary), Some(opt)) = (summary, &mut self.summary) {
            *summary = opt.apply(summary.clone(), grads);
        }
    }
}

impl Persist for Optims {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        self.modules.persist(snapshot)?;
        self.summary.persist(snapshot)?;
        self.own_summaries.persist(snapshot)
    }
}

/// The plain (no-autodiff) copies used to act: actors and the primary critic that selects.
pub(super) struct ActingCopies {
    pub(super) actors: Actors,
    pub(super) critic: TwinCritic,
}

impl ActingCopies {
    pub(super) fn of(actors: &Actors, critic: &TwinCritic) -> Self {
        Self {
            actors: actors.valid(),
            critic: critic.valid(),
        }
    }
}
