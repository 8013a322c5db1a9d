//! Every random draw of a job, by purpose: each purpose has a ChaCha stream of its own of the
//! run seed, so that a change in one purpose's draws (a method drawing one more number, say)
//! leaves every other purpose's draws, and so the curves of other settings, as they were. The
//! tasks' own generators (Mine World's layouts, RecSim's items) derive from `task_seed`
//! instead, which is independent of the run seed (`env/mine.rs`, `env/recsim/`).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The purposes, each with its stream number.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    /// Network weights.
    Init = 1,
    /// TD3's draws: exploration and target smoothing noise.
    Td3 = 2,
    /// The trainer's: the warm-up's random actions and replay minibatches.
    Trainer = 3,
    /// `init_add`'s perturbations.
    InitAdd = 4,
    /// Candidate, search and policy samples of the baselines.
    Sampling = 5,
    /// Random choices among proposals (`selection_epsilon`).
    Selection = 6,
    /// SAVO's stored proposals of the random warm-up steps.
    Warmup = 7,
    /// Orthogonal initialization (`init = "orthogonal"`).
    InitOrthogonal = 8,
    /// `init_add_scope = "all"`'s perturbations of actor 0 and the discrete surrogate Q_0.
    InitAddFirst = 9,
}

/// The generator of `purpose` for a job seeded `seed`.
pub fn stream(seed: u64, purpose: Stream) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(purpose as u64);
    rng
}

/// Which env a copy's generator belongs to: the same seed gives the two envs different
/// ChaCha streams, so that no evaluation episode is a training episode of any run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EnvStream {
    /// The training env (ChaCha's default stream: the draws of every release so far).
    Training = 0,
    /// The evaluation env.
    Evaluation = 1,
}

/// The generator of copy `index` of an env reset with `seed` on `stream`.
pub fn env_copy(seed: u64, index: usize, stream: EnvStream) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(copy_seed(seed, index));
    rng.set_stream(stream as u64);
    rng
}

/// What the training env is reset with (on `EnvStream::Training`).
pub fn training_env_seed(seed: u64) -> u64 {
    seed
}

/// What the evaluation env is reset with (on `EnvStream::Evaluation`): SPEC section 4's
/// "separately seeded env (seed + 100)". Its own stream keeps its episodes apart from the
/// training episodes of run seed + 100, which release 2 shared with them.
pub fn evaluation_env_seed(seed: u64) -> u64 {
    seed + 100
}

/// Seed of copy `index` of a vector seeded with `seed`: distinct streams, reproducible.
pub fn copy_seed(seed: u64, index: usize) -> u64 {
    seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(index as u64)
        .rotate_left(17)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngCore;

    #[test]
    fn purposes_draw_apart() {
        let purposes = [
            Stream::Init,
            Stream::Td3,
            Stream::Trainer,
            Stream::InitAdd,
            Stream::Sampling,
            Stream::Selection,
            Stream::Warmup,
            Stream::InitOrthogonal,
            Stream::InitAddFirst,
        ];
        let firsts: Vec<u64> = purposes.iter().map(|p| stream(7, *p).next_u64()).collect();
        for (i, a) in firsts.iter().enumerate() {
            assert!(firsts[i + 1..].iter().all(|b| a != b), "{:?}", purposes[i]);
        }
        assert_ne!(training_env_seed(7), evaluation_env_seed(7));
    }

    #[test]
    fn the_evaluation_env_never_replays_a_training_env() {
        // Run seed 0's evaluation env and run seed 100's training env reset with one seed.
        let seed = evaluation_env_seed(0);
        assert_eq!(seed, training_env_seed(100));
        for index in 0..4 {
            let training = env_copy(seed, index, EnvStream::Training).next_u64();
            let evaluation = env_copy(seed, index, EnvStream::Evaluation).next_u64();
            assert_ne!(training, evaluation, "copy {index}");
        }
        // The training stream is what every release so far drew.
        assert_eq!(
            env_copy(3, 1, EnvStream::Training),
            ChaCha8Rng::seed_from_u64(copy_seed(3, 1))
        );
    }
}
