//! Uniform experience replay: a ring buffer of flat f32 rows.

use crate::env::Step;
use rand::Rng;
use serde::{Deserialize, Serialize};

/// A sampled minibatch, row-major. `terminated` is 1.0 where the episode truly ended; time-limit
/// truncations are stored as 0.0, so targets bootstrap through them.
#[derive(Debug, Clone, Default)]
pub struct Batch {
    pub size: usize,
    pub obs: Vec<f32>,
    pub actions: Vec<f32>,
    pub rewards: Vec<f32>,
    pub next_obs: Vec<f32>,
    pub terminated: Vec<f32>,
    /// What the agent asked to keep with each transition (`Agent::replay_extras` floats per
    /// row; SAVO: its proposals as made while acting); empty when it asked for none.
    pub extras: Vec<f32>,
}

/// Serializes whole (checkpoints): the rows, the ring position and the capacity.
#[derive(Serialize, Deserialize)]
pub struct ReplayBuffer {
    capacity: usize,
    obs_dim: usize,
    act_dim: usize,
    extras_dim: usize,
    len: usize,
    next: usize,
    #[serde(with = "floats_as_bytes")]
    obs: Vec<f32>,
    #[serde(with = "floats_as_bytes")]
    actions: Vec<f32>,
    #[serde(with = "floats_as_bytes")]
    rewards: Vec<f32>,
    #[serde(with = "floats_as_bytes")]
    next_obs: Vec<f32>,
    #[serde(with = "floats_as_bytes")]
    terminated: Vec<f32>,
    #[serde(with = "floats_as_bytes")]
    extras: Vec<f32>,
}

/// A float column as one run of little-endian bytes: encoded float by float, a million-row
/// Humanoid buffer would take several times longer to checkpoint.
mod floats_as_bytes {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(floats: &[f32], s: S) -> Result<S::Ok, S::Error> {
        if cfg!(target_endian = "little") {
            s.serialize_bytes(bytemuck::cast_slice(floats))
        } else {
            let bytes: Vec<u8> = floats.iter().flat_map(|f| f.to_le_bytes()).collect();
            s.serialize_bytes(&bytes)
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f32>, D::Error> {
        let bytes: &[u8] = Deserialize::deserialize(d)?;
        if !bytes.len().is_multiple_of(4) {
            return Err(serde::de::Error::custom(
                "a float column of a partial float",
            ));
        }
        Ok(bytes
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
            .collect())
    }
}

impl ReplayBuffer {
    /// Storage grows with use up to `capacity` rows, so a 1M buffer costs nothing up front.
    /// Each row holds `extras_dim` floats of the agent's own beside the transition.
    pub fn new(capacity: usize, obs_dim: usize, act_dim: usize, extras_dim: usize) -> Self {
        assert!(capacity > 0, "replay capacity must be positive");
        Self {
            capacity,
            obs_dim,
            act_dim,
            extras_dim,
            len: 0,
            next: 0,
            obs: Vec::new(),
            actions: Vec::new(),
            rewards: Vec::new(),
            next_obs: Vec::new(),
            terminated: Vec::new(),
            extras: Vec::new(),
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Whether `other` has this buffer's capacity and row widths (a checkpoint's fits).
    pub fn same_shape(&self, other: &Self) -> bool {
        (self.capacity, self.obs_dim, self.act_dim, self.extras_dim)
            == (
                other.capacity,
                other.obs_dim,
                other.act_dim,
                other.extras_dim,
            )
    }

    /// Every copy's transition of one vectorized step: `obs`, `actions` and `extras` are the
    /// copies' rows (row-major), `out` what the step returned (its true final observations).
    pub fn push_step(&mut self, obs: &[f32], actions: &[f32], out: &Step, extras: &[f32]) {
        let (od, ad, xd) = (self.obs_dim, self.act_dim, self.extras_dim);
        for i in 0..out.reward.len() {
            self.push(
                &obs[i * od..(i + 1) * od],
                &actions[i * ad..(i + 1) * ad],
                out.reward[i] as f32,
                &out.final_obs[i * od..(i + 1) * od],
                out.terminated[i],
                &extras[i * xd..(i + 1) * xd],
            );
        }
    }

    pub fn push(
        &mut self,
        obs: &[f32],
        action: &[f32],
        reward: f32,
        next_obs: &[f32],
        terminated: bool,
        extras: &[f32],
    ) {
        debug_assert_eq!(obs.len(), self.obs_dim);
        debug_assert_eq!(action.len(), self.act_dim);
        assert_eq!(
            extras.len(),
            self.extras_dim,
            "replay extras of the wrong width"
        );
        let term = if terminated { 1.0 } else { 0.0 };
        if self.len < self.capacity {
            self.obs.extend_from_slice(obs);
            self.actions.extend_from_slice(action);
            self.rewards.push(reward);
            self.next_obs.extend_from_slice(next_obs);
            self.terminated.push(term);
            self.extras.extend_from_slice(extras);
            self.len += 1;
        } else {
            let (o, a) = (self.next * self.obs_dim, self.next * self.act_dim);
            let x = self.next * self.extras_dim;
            self.extras[x..x + self.extras_dim].copy_from_slice(extras);
            self.obs[o..o + self.obs_dim].copy_from_slice(obs);
            self.actions[a..a + self.act_dim].copy_from_slice(action);
            self.rewards[self.next] = reward;
            self.next_obs[o..o + self.obs_dim].copy_from_slice(next_obs);
            self.terminated[self.next] = term;
        }
        self.next = (self.next + 1) % self.capacity;
    }

    /// `size` rows drawn uniformly with replacement.
    pub fn sample(&self, size: usize, rng: &mut impl Rng) -> Batch {
        assert!(!self.is_empty(), "sampling an empty replay buffer");
        let mut batch = Batch {
            size,
            obs: Vec::with_capacity(size * self.obs_dim),
            actions: Vec::with_capacity(size * self.act_dim),
            rewards: Vec::with_capacity(size),
            next_obs: Vec::with_capacity(size * self.obs_dim),
            terminated: Vec::with_capacity(size),
            extras: Vec::with_capacity(size * self.extras_dim),
        };
        for _ in 0..size {
            let i = rng.random_range(0..self.len);
            let (o, a) = (i * self.obs_dim, i * self.act_dim);
            batch.obs.extend_from_slice(&self.obs[o..o + self.obs_dim]);
            batch
                .actions
                .extend_from_slice(&self.actions[a..a + self.act_dim]);
            batch.rewards.push(self.rewards[i]);
            batch
                .next_obs
                .extend_from_slice(&self.next_obs[o..o + self.obs_dim]);
            batch.terminated.push(self.terminated[i]);
            let x = i * self.extras_dim;
            batch
                .extras
                .extend_from_slice(&self.extras[x..x + self.extras_dim]);
        }
        batch
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn ring_overwrites_oldest_and_samples_only_stored_rows() {
        let mut buffer = ReplayBuffer::new(3, 1, 1, 2);
        for i in 0..5 {
            let x = i as f32;
            buffer.push(&[x], &[x], x, &[x + 0.5], i % 2 == 0, &[x, -x]);
        }
        assert_eq!(buffer.len(), 3);
        let batch = buffer.sample(200, &mut ChaCha8Rng::seed_from_u64(0));
        assert!(batch.rewards.iter().all(|r| [2.0, 3.0, 4.0].contains(r)));
        for i in 0..batch.size {
            assert_eq!(batch.next_obs[i], batch.obs[i] + 0.5);
            assert_eq!(
                batch.extras[2 * i..2 * i + 2],
                [batch.obs[i], -batch.obs[i]]
            );
            assert_eq!(
                batch.terminated[i],
                if batch.rewards[i] as i32 % 2 == 0 {
                    1.0
                } else {
                    0.0
                }
            );
        }
        assert!([2.0, 3.0, 4.0].iter().all(|v| batch.rewards.contains(v)));
    }
}
