//! Discrete tasks on the TD3 base (`td3`, `savo` and its ablations): the items, and the
//! surrogate Q_0 that actor 0 ascends there.
//!
//! Proposals live in the representation space; the primary critic only ever scores items, so
//! it is never trained between them and its gradient in a says little. Q_0(s, a), a critic of
//! its own, is regressed to Qbar(s, 1-NN(a)) at the proposal and to Qbar(s, a_taken) at the
//! executed item (Qbar = min of the target twin critics): the i = 0 case of SAVO's successive
//! critics.

use crate::checkpoint::{CheckpointError, Persist, Snapshot};
use crate::config::TrainConfig;
use crate::env::ActionSet;
use crate::nn::{Optim, SuccessiveCritic};
use burn::tensor::{Gradients, Tensor};
use std::sync::Arc;

pub(in crate::agent) struct Discrete {
    pub(in crate::agent) set: Arc<ActionSet>,
    /// Q_0, unlinked: it sees the state and the action only.
    pub(in crate::agent) surrogate: SuccessiveCritic,
    opt: Optim,
}

impl Discrete {
    /// The items of `set` with the surrogate `surrogate`, which the method drew.
    pub(in crate::agent) fn new(
        set: Arc<ActionSet>,
        surrogate: SuccessiveCritic,
        config: &TrainConfig,
    ) -> Self {
        Self {
            set,
            surrogate,
            opt: Optim::adam(config.critic_lr, config.grad_clip),
        }
    }

    /// Q_0's regression loss: at `proposal` to `qbar` (Qbar at its item) and at the executed
    /// item `taken` to `qbar_taken`. The targets are plain tensors (no gradient).
    pub(in crate::agent) fn loss(
        &self,
        obs: Tensor<2>,
        [proposal, taken]: [Tensor<2>; 2],
        [qbar, qbar_taken]: [Tensor<2>; 2],
    ) -> Tensor<1> {
        let [on_proposal, on_taken] =
            self.surrogate
                .forward_each(obs, &[], [proposal, taken], None);
        (on_proposal - qbar.autodiff()).square().mean()
            + (on_taken - qbar_taken.autodiff()).square().mean()
    }

    /// Steps Q_0 with its share of `grads`.
    pub(in crate::agent) fn step(&mut self, grads: &mut Gradients) {
        self.surrogate = self.opt.apply(self.surrogate.clone(), grads);
    }
}

impl Persist for Discrete {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        snapshot.module(&mut self.surrogate)?;
        self.opt.persist(snapshot)
    }
}
