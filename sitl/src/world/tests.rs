//! The world's sensor in the filament plume, over a long hover.

use super::World;
use crate::Mode;
use crate::config::SitlConfig;
use crate::filament::PlumeKind;
use crate::mavlink::dialects::ardupilotmega::MavMessage;
use crate::plume::{Plume, PlumeConfig};

/// Hovers 30 m (3 cells) downwind of the source for `intervals` sampling
/// intervals; returns the readings.
fn hover_readings(kind: PlumeKind, intervals: usize) -> (Vec<f64>, f64) {
    let plume = PlumeConfig {
        source_north_m: 0.0,
        source_east_m: -30.0,
        kind,
        // No cap: the counts as the plume makes them.
        cap: Some(1000),
        ..PlumeConfig::default()
    };
    let cfg = SitlConfig { plume: plume.clone(), ekf_ready_s: 0.0, ..SitlConfig::default() };
    let mut w = World::new(cfg);
    w.vehicle.set_armed(true);
    w.vehicle.pos_m = [0.0, 0.0, -10.0];
    w.vehicle.set_mode(Mode::Hold);
    let mut readings = Vec::new();
    let dt = 0.02;
    while readings.len() < intervals {
        w.step(dt);
        for (_, _, msg) in w.out.drain(..) {
            if let MavMessage::NAMED_VALUE_INT(v) = msg {
                readings.push(f64::from(v.value));
            }
        }
    }
    // Eq. 1 at the hover point (wind from the west: the point is downwind).
    (readings, Plume::new(plume).mean_hits(0.0, 0.0))
}

fn mean_var(x: &[f64]) -> (f64, f64) {
    let m = x.iter().sum::<f64>() / x.len() as f64;
    (m, x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (x.len() - 1) as f64)
}

#[test]
fn a_hover_in_the_filament_plume_reads_bursts_around_eq1() {
    let (filament, eq1) = hover_readings(PlumeKind::Filament, 1500);
    let (m, v) = mean_var(&filament);
    assert!((m / eq1 - 1.0).abs() < 0.2, "long-run mean {m:.3} against Eq. 1's {eq1:.3}");
    assert!(v >= 2.0 * m, "variance {v:.2} against mean {m:.2}: no bursts");
    // The mean plume's counts are Poisson: variance about the mean.
    let (mean_plume, _) = hover_readings(PlumeKind::Mean, 1500);
    let (m0, v0) = mean_var(&mean_plume);
    println!("Eq. 1 {eq1:.3}; filament mean {m:.3} var {v:.3}; mean plume mean {m0:.3} var {v0:.3}");
    assert!((m0 / eq1 - 1.0).abs() < 0.1 && v0 < 1.3 * m0, "mean plume: mean {m0:.2} var {v0:.2}");
}
