//! What each transition keeps of SAVO's (and TD3's) acting, packed into the replay buffer's
//! extras: the K proposals as proposed, their items, the executed index; and the key that
//! switches it on (`successive_data`).

use crate::config::{TrainConfig, check, params};
use crate::env::ActionSet;
use crate::nn::matrix;
use burn::tensor::{Device, Int, Tensor, TensorData};
use serde::{Deserialize, Serialize};

params! {
    /// What the successive critics and the discrete surrogate are fitted at: read by `td3`
    /// too, whose surrogate Q_0 on discrete tasks is fitted where this says.
    pub struct StoredParams {
        successive_data: SuccessiveData = SuccessiveData::Stored, check::type_only,
            "SAVO: what the successive critics Q_i (and the discrete surrogate Q_0) are fitted at: the proposals as made while acting, noise included and before any 1-NN mapping, stored with each transition (Algorithm 1 line 16, the authors' `mu_list_eps`), given the stored a_<i; or `\"current\"`, the current noise-free pi_j(s) recomputed at update time (before release 2)";
    }
}

/// What SAVO's successive critics (and the discrete surrogate Q_0) are fitted at.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SuccessiveData {
    /// The proposals as made while acting, noise included, stored with each transition
    /// (Algorithm 1, line 16; the authors' code).
    Stored,
    /// The current noise-free proposals pi_j(s), recomputed at update time.
    Current,
}

/// SAVO's replay extras per transition: the K proposals as proposed (K x d; noise included,
/// before any 1-NN mapping), on discrete tasks the index of each one's nearest item (so that
/// updates need no search), and the index of the executed proposal (the executed action is
/// that proposal, or its item: updates take its Qbar from the proposals'). In f32, which holds
/// item indices exactly up to 2^24.
#[derive(Debug, Clone, Copy)]
pub(in crate::agent) struct StoredLayout {
    pub(in crate::agent) k: usize,
    pub(in crate::agent) d: usize,
    pub(in crate::agent) discrete: bool,
}

/// Stored proposals of a minibatch, proposal by proposal, each [n, d] (plain device).
pub(in crate::agent) struct StoredBatch {
    pub(in crate::agent) proposals: Vec<Tensor<2>>,
    /// Discrete tasks: the proposals' items, which the primary critic scores instead.
    pub(in crate::agent) items: Option<Vec<Tensor<2>>>,
    /// Per row, the index of the executed proposal [n, 1]: the executed action is that
    /// proposal (its item on discrete tasks), so its Qbar is one of theirs.
    pub(in crate::agent) chosen: Tensor<2, Int>,
}

impl StoredLayout {
    /// The layout of K proposals of d coordinates (and, `discrete`, their items) when
    /// `successive_data` is `"stored"` and the method `fits_proposals` (successive critics or a
    /// surrogate Q_0 to train); `None` when nothing is stored.
    pub(in crate::agent) fn of(
        config: &TrainConfig,
        (k, d): (usize, usize),
        discrete: bool,
        fits_proposals: bool,
    ) -> Option<Self> {
        let data = StoredParams::of(config).successive_data;
        (data == SuccessiveData::Stored && fits_proposals).then_some(Self { k, d, discrete })
    }

    pub(in crate::agent) fn width(&self) -> usize {
        self.k * self.d + if self.discrete { self.k } else { 0 } + 1
    }

    /// Rows of `proposals` (each row-major over the same rows), their nearest `items`
    /// (proposal-major, discrete tasks only) and the `chosen` proposal of each row.
    pub(in crate::agent) fn pack(
        &self,
        proposals: &[Vec<f32>],
        items: Option<&[usize]>,
        chosen: &[usize],
    ) -> Vec<f32> {
        let (k, d, rows) = (self.k, self.d, chosen.len());
        let mut out = Vec::with_capacity(rows * self.width());
        for (r, executed) in chosen.iter().enumerate() {
            for a in proposals {
                out.extend_from_slice(&a[r * d..(r + 1) * d]);
            }
            if let Some(items) = items {
                out.extend((0..k).map(|i| items[i * rows + r] as f32));
            }
            out.push(*executed as f32);
        }
        out
    }

    pub(in crate::agent) fn unpack(
        &self,
        extras: &[f32],
        n: usize,
        set: Option<&ActionSet>,
        plain: &Device,
    ) -> StoredBatch {
        let (k, d, w) = (self.k, self.d, self.width());
        debug_assert_eq!(extras.len(), n * w, "a batch of stored proposals");
        let column = |i: usize| -> Vec<f32> {
            extras
                .chunks(w)
                .flat_map(|row| row[i * d..(i + 1) * d].iter().copied())
                .collect()
        };
        let tensors = |rows: Vec<Vec<f32>>| -> Vec<Tensor<2>> {
            rows.into_iter().map(|a| matrix(a, n, d, plain)).collect()
        };
        let items = set.map(|set| {
            tensors(
                (0..k)
                    .map(|i| {
                        extras
                            .chunks(w)
                            .flat_map(|row| set.rep(row[k * d + i] as usize).iter().copied())
                            .collect()
                    })
                    .collect(),
            )
        });
        let chosen = extras.chunks(w).map(|row| row[w - 1] as i64).collect();
        StoredBatch {
            proposals: tensors((0..k).map(column).collect()),
            items,
            chosen: Tensor::from_data(TensorData::new(chosen, [n, 1]), plain),
        }
    }
}
