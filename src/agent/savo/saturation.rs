//! How often each actor's tanh output sits at the edge of [-1, 1] while acting. There its
//! gradient factor 1 - a^2 vanishes, so the actor stops learning and, for actors i >= 1, so does
//! the summarizer that feeds it (issue 37: on Mine World the actors' summarizer gradient of the
//! SAVO seeds that never reach the goal falls to zero).

use crate::checkpoint::{CheckpointError, Persist, Snapshot};
use crate::metrics;

/// |a| at or above this: 1 - a^2 < 2e-6.
const EDGE: f32 = 1.0 - 1e-6;

/// Saturated coordinates per proposal index over the training actions since the last drain.
pub(super) struct Saturation {
    saturated: Vec<u64>,
    /// Coordinates of one proposal index counted (the same for every index).
    coordinates: u64,
}

impl Saturation {
    /// A list of one is TD3 and writes only what TD3 writes.
    pub(super) const METRICS: &'static [metrics::Writes] =
        &[metrics::Writes::when(metrics::SATURATED_SHARE, "K > 1")];

    pub(super) fn new(k: usize) -> Self {
        Self {
            saturated: vec![0; k],
            coordinates: 0,
        }
    }

    /// Counts proposal `i`'s coordinates (every row, before exploration noise) of a list of
    /// two or more.
    pub(super) fn count(&mut self, i: usize, proposal: &[f32]) {
        if self.saturated.len() < 2 {
            return;
        }
        self.saturated[i] += proposal.iter().filter(|a| a.abs() >= EDGE).count() as u64;
        if i == 0 {
            self.coordinates += proposal.len() as u64;
        }
    }

    /// `saturated_share_i` since the last call, then starts over.
    pub(super) fn drain(&mut self, out: &mut Vec<(String, f64)>) {
        if self.coordinates == 0 {
            return;
        }
        let n = self.coordinates as f64;
        for (i, s) in self.saturated.iter().enumerate() {
            out.push(metrics::SATURATED_SHARE.nth(i, *s as f64 / n));
        }
        self.saturated.fill(0);
        self.coordinates = 0;
    }
}

impl Persist for Saturation {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        snapshot.value(&mut self.saturated)?;
        snapshot.value(&mut self.coordinates)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_the_coordinates_at_the_edge_per_proposal() {
        let mut saturation = Saturation::new(2);
        saturation.count(0, &[1.0, 0.5, -1.0, 0.999_999_9]);
        saturation.count(1, &[0.99, -0.2, 0.0, 0.3]);
        let mut out = Vec::new();
        saturation.drain(&mut out);
        assert_eq!(
            out,
            [
                ("saturated_share_0".to_string(), 0.75),
                ("saturated_share_1".to_string(), 0.0)
            ]
        );
        saturation.drain(&mut out);
        assert_eq!(out.len(), 2, "nothing counted since");
        let mut one = Saturation::new(1);
        one.count(0, &[1.0]);
        one.drain(&mut out);
        assert_eq!(out.len(), 2, "a list of one writes nothing");
    }
}
