//! The fleet's one belief: every observation, local or a peer's, folded
//! into the belief in one canonical order, `(seq, origin)`, whatever the
//! order of arrival, and each exactly once. Two drones holding the same
//! observations then hold bit-identical beliefs.
//!
//! An observation that sorts last is one more Bayes update; a late one is
//! folded in by replaying from the nearest checkpoint before its place.

use crate::belief::{Belief, BeliefError};
use crate::grid::Cell;
use crate::model::HitKernel;

/// A checkpoint every this many observations...
const CHECKPOINT_EVERY: usize = 4;
/// ... keeping this many (older ones replay from the prior).
const CHECKPOINTS_KEPT: usize = 8;

/// Whether an insertion changed the belief.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Merge {
    /// A new observation, now in the belief.
    New,
    /// Already in the belief; nothing changed.
    Duplicate,
}

/// The observations in a shared belief, in canonical order.
#[derive(Debug, Clone, Default)]
pub struct ObservationSet {
    /// `(seq, origin)`, sorted.
    keys: Vec<(u32, u8)>,
    /// The cell and hit count of each key.
    obs: Vec<(Cell, usize)>,
    /// `(observations folded, belief after them)`, ascending.
    checkpoints: Vec<(usize, Belief)>,
}

impl ObservationSet {
    /// Observations held.
    pub fn len(&self) -> usize {
        self.keys.len()
    }

    /// Whether none is held.
    pub fn is_empty(&self) -> bool {
        self.keys.is_empty()
    }

    /// Whether observation `seq` of `origin` is held.
    pub fn contains(&self, origin: u8, seq: u32) -> bool {
        self.keys.binary_search(&(seq, origin)).is_ok()
    }

    /// Folds observation `seq` of `origin` (`hits` from `cell`) into
    /// `belief`, which must be the fold of this set over `kernel`'s prior.
    /// A refused update leaves both unchanged.
    pub fn insert(
        &mut self,
        kernel: &HitKernel,
        belief: &mut Belief,
        origin: u8,
        seq: u32,
        cell: Cell,
        hits: usize,
    ) -> Result<Merge, BeliefError> {
        let key = (seq, origin);
        let at = match self.keys.binary_search(&key) {
            Ok(_) => return Ok(Merge::Duplicate),
            Err(at) => at,
        };
        if at == self.keys.len() {
            belief.update(kernel, cell, hits)?;
            self.keys.push(key);
            self.obs.push((cell, hits));
            self.checkpoint(belief);
            return Ok(Merge::New);
        }
        self.keys.insert(at, key);
        self.obs.insert(at, (cell, hits));
        let (from, mut b) = self
            .checkpoints
            .iter()
            .rev()
            .find(|(n, _)| *n <= at)
            .map_or_else(|| (0, Belief::uniform(kernel)), |(n, b)| (*n, b.clone()));
        let mut fresh = Vec::new();
        for k in from..self.obs.len() {
            let (c, h) = self.obs[k];
            if let Err(e) = b.update(kernel, c, h) {
                self.keys.remove(at);
                self.obs.remove(at);
                return Err(e);
            }
            if (k + 1).is_multiple_of(CHECKPOINT_EVERY) && k + 1 > at {
                fresh.push((k + 1, b.clone()));
            }
        }
        self.checkpoints.retain(|(n, _)| *n <= at);
        self.checkpoints.extend(fresh);
        let extra = self.checkpoints.len().saturating_sub(CHECKPOINTS_KEPT);
        self.checkpoints.drain(..extra);
        *belief = b;
        Ok(Merge::New)
    }

    fn checkpoint(&mut self, belief: &Belief) {
        if self.keys.len().is_multiple_of(CHECKPOINT_EVERY) {
            self.checkpoints.push((self.keys.len(), belief.clone()));
            if self.checkpoints.len() > CHECKPOINTS_KEPT {
                self.checkpoints.remove(0);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ModelConfig;
    use rand::{RngExt, SeedableRng};

    #[test]
    fn any_arrival_order_gives_the_same_belief_exactly() {
        let kernel = HitKernel::new(&ModelConfig::default()).unwrap();
        let n = kernel.grid_size();
        let mut rng = rand_pcg::Pcg64::seed_from_u64(5);
        // Three origins, 30 observations each.
        let all: Vec<(u8, u32, Cell, usize)> = (0..90u32)
            .map(|k| {
                let cell = Cell::new(rng.random_range(0..n), rng.random_range(0..n));
                ((k % 3) as u8 + 1, k / 3, cell, rng.random_range(0..2))
            })
            .collect();
        let fold = |order: &[(u8, u32, Cell, usize)]| {
            let mut set = ObservationSet::default();
            let mut b = Belief::uniform(&kernel);
            for &(o, s, c, h) in order {
                set.insert(&kernel, &mut b, o, s, c, h).unwrap();
                // Every observation twice: idempotent.
                assert_eq!(set.insert(&kernel, &mut b, o, s, c, h).unwrap(), Merge::Duplicate);
            }
            (set.len(), b)
        };
        let reference = fold(&all);
        for trial in 0..5 {
            let mut shuffled = all.clone();
            for k in (1..shuffled.len()).rev() {
                shuffled.swap(k, rng.random_range(0..=k));
            }
            let got = fold(&shuffled);
            assert_eq!(got.0, 90);
            assert!(got.1 == reference.1, "order {trial} gave another belief");
        }
        // And the fold equals the plain sequence of updates in canonical order.
        let mut sorted = all.clone();
        sorted.sort_by_key(|&(o, s, _, _)| (s, o));
        let mut plain = Belief::uniform(&kernel);
        for &(_, _, c, h) in &sorted {
            plain.update(&kernel, c, h).unwrap();
        }
        assert!(plain == reference.1);
    }
}
