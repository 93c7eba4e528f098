//! The link's measured frame loss, from MAVLink sequence numbers.
//!
//! Every sender numbers its frames 0..=255 and wraps; a jump of `k + 1`
//! between two frames of one component means `k` frames were lost on the
//! way. The estimate decays per expected frame, so it follows the last few
//! hundred frames (a few seconds of telemetry).

use std::collections::HashMap;

/// Decay per expected frame: the estimate's memory is about 1/(1-d) frames.
const DECAY: f64 = 0.99;

/// Gaps this large are a sender restart or a reordered frame, not loss.
const MAX_GAP: u8 = 127;

/// Loss estimate over the frames of one system's components.
#[derive(Debug, Default)]
pub struct LossMeter {
    last: HashMap<u8, u8>,
    lost_w: f64,
    total_w: f64,
}

impl LossMeter {
    /// Counts a frame from `component_id` with sequence number `seq`.
    pub fn frame(&mut self, component_id: u8, seq: u8) {
        let Some(prev) = self.last.insert(component_id, seq) else { return };
        let gap = seq.wrapping_sub(prev).wrapping_sub(1);
        if gap > MAX_GAP {
            return;
        }
        let expected = i32::from(gap) + 1;
        let keep = DECAY.powi(expected);
        self.lost_w = self.lost_w * keep + f64::from(gap);
        self.total_w = self.total_w * keep + f64::from(expected);
    }

    /// Fraction of frames lost recently, 0 before any evidence.
    pub fn loss_fraction(&self) -> f64 {
        if self.total_w > 0.0 { self.lost_w / self.total_w } else { 0.0 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_pcg::Pcg64;

    #[test]
    fn no_gaps_no_loss() {
        let mut m = LossMeter::default();
        for i in 0..600u32 {
            m.frame(1, (i % 256) as u8);
        }
        assert_eq!(m.loss_fraction(), 0.0);
    }

    #[test]
    fn measures_random_loss_across_components_and_wraps() {
        let mut rng = Pcg64::seed_from_u64(3);
        let mut m = LossMeter::default();
        let mut seq = [0u8; 2];
        for _ in 0..5_000 {
            for (c, s) in seq.iter_mut().enumerate() {
                if rng.random::<f64>() >= 0.4 {
                    m.frame(c as u8 + 1, *s);
                }
                *s = s.wrapping_add(1);
            }
        }
        let q = m.loss_fraction();
        assert!((q - 0.4).abs() < 0.1, "{q}");
    }

    #[test]
    fn a_restart_is_not_loss_and_loss_is_forgotten() {
        let mut m = LossMeter::default();
        m.frame(1, 10);
        m.frame(1, 13);
        assert!((m.loss_fraction() - 2.0 / 3.0).abs() < 1e-12);
        // Back to 0 after a reboot: a jump of 243, ignored.
        m.frame(1, 0);
        for s in 1..=255u8 {
            m.frame(1, s);
        }
        assert!(m.loss_fraction() < 0.2, "{}", m.loss_fraction());
    }
}
