//! Fitting the successive critics Q_1..Q_{K-1} (and the discrete surrogate Q_0) on the
//! pruned targets, the part of SAVO's update that TD3 does not have.

use super::Savo;
use crate::agent::candidates::items_of_each;
use crate::nn::matrix;
use crate::replay::Batch;
use burn::tensor::Tensor;

impl Savo {
    /// Trains Q_1..Q_{K-1} (and the discrete surrogate Q_0) on the pruned targets, at the
    /// stored proposals or (`successive_data = "current"`) at the current ones, which it then
    /// returns (detached) for the actors' update.
    pub(super) fn update_successive_critics(&mut self, batch: &Batch) -> Option<Vec<Tensor<2>>> {
        let n = batch.size;
        let plain = &self.base.compute.plain.clone();
        let obs_plain = matrix(batch.obs.clone(), n, self.base.obs_dim, plain);
        let set = self.discrete.as_ref().map(|d| d.set.clone());
        let (proposals, scored, chosen) = match self.stored {
            Some(layout) => {
                let stored = layout.unpack(&batch.extras, n, set.as_deref(), plain);
                let scored = stored.items.unwrap_or_else(|| stored.proposals.clone());
                (stored.proposals, scored, Some(stored.chosen))
            }
            None => {
                let proposals = self.acting_copies().actors.propose(&obs_plain);
                let scored = items_of_each(set.as_deref(), proposals.clone());
                (proposals, scored, None)
            }
        };
        let current = chosen.is_none();
        let qbar: Vec<Tensor<2>> = scored
            .into_iter()
            .map(|a| self.base.primary.target.min_q(obs_plain.clone(), a))
            .collect();
        let qbar_taken = match chosen {
            Some(chosen) => Tensor::cat(qbar.clone(), 1).gather(1, chosen),
            None => {
                let taken = matrix(batch.actions.clone(), n, self.base.act_dim, plain);
                self.base.primary.target.min_q(obs_plain, taken)
            }
        };

        let train = &self.base.compute.train;
        let obs = matrix(batch.obs.clone(), n, self.base.obs_dim, train);
        let taken = matrix(batch.actions.clone(), n, self.base.act_dim, train);
        let previous: Vec<Tensor<2>> = proposals.iter().map(|a| a.clone().autodiff()).collect();
        let mut best_before = qbar[0].clone();
        let mut total: Option<Tensor<1>> = self.discrete.as_ref().map(|d| {
            let at = [previous[0].clone(), taken.clone()];
            d.loss(obs.clone(), at, [qbar[0].clone(), qbar_taken.clone()])
        });
        for i in 1..self.critics.successive.len() + 1 {
            let best = best_before.clone().max_pair(qbar[i].clone());
            let taken_target = qbar_taken.clone().max_pair(best_before.clone());
            let prev = &previous[..i];
            let [on_proposal, on_taken] =
                self.critics
                    .q_each(i, obs.clone(), prev, [previous[i].clone(), taken.clone()]);
            let loss = (on_proposal - best.clone().autodiff()).square().mean()
                + (on_taken - taken_target.autodiff()).square().mean();
            // Q_i's loss reaches only Q_i (and a shared summarizer): one backward serves all.
            total = Some(match total {
                Some(t) => t + loss,
                None => loss,
            });
            best_before = best;
        }
        let total = total.expect("successive critics or a surrogate to train");
        self.last_successive_loss = Some(total.clone().inner());
        let mut grads = total.backward();
        if let Some(d) = &mut self.discrete {
            d.step(&mut grads);
        }
        let opts = &mut self.critic_opts;
        for (i, critic) in self.critics.successive.iter_mut().enumerate() {
            opts.apply(i, critic, &mut grads);
        }
        opts.apply_summary(&mut self.critics.summary, &mut grads);
        current.then_some(proposals)
    }
}
