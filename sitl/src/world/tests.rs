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

/// The mock's wind estimate is an estimate: right on average, never the
/// true wind exactly, its error wandering over tens of seconds.
#[test]
fn the_wind_estimate_wanders_about_the_true_wind() {
    use crate::Autopilot;
    use crate::messages::{WIND_COV_ID, WIND_ID};
    let plume = PlumeConfig { wind_from_deg: 270.0, ..PlumeConfig::default() };
    for (autopilot, id) in [(Autopilot::Px4, WIND_COV_ID), (Autopilot::Ardupilot, WIND_ID)] {
        let mut w = World::new(SitlConfig { autopilot, plume: plume.clone(), ..SitlConfig::default() });
        let (mut north, mut east, mut exact, mut n) = (Vec::new(), Vec::new(), 0, 0);
        // One estimate a second for an hour.
        for _ in 0..3600 {
            for _ in 0..50 {
                w.step(0.02);
            }
            let (wn, we) = match w.build(id) {
                Some(MavMessage::WIND_COV(m)) => (f64::from(m.wind_x), f64::from(m.wind_y)),
                Some(MavMessage::WIND(m)) => {
                    let to = (f64::from(m.direction) + 180.0).to_radians();
                    (f64::from(m.speed) * to.cos(), f64::from(m.speed) * to.sin())
                }
                other => panic!("{other:?}"),
            };
            // From the west at 3 m/s: towards the east.
            exact += usize::from((wn.abs() + (we - 3.0).abs()) < 1e-3);
            north.push(wn);
            east.push(we);
            n += 1;
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        let sd = |v: &[f64]| (v.iter().map(|x| (x - mean(v)).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
        assert_eq!(exact, 0, "{autopilot:?}: the true wind, exactly");
        assert!(mean(&north).abs() < 0.15 && (mean(&east) - 3.0).abs() < 0.15, "{autopilot:?}");
        assert!((0.15..0.45).contains(&sd(&north)) && (0.15..0.45).contains(&sd(&east)), "{autopilot:?}");
        // Successive estimates a second apart move together.
        let lag: f64 = north.windows(2).map(|p| (p[0] - mean(&north)) * (p[1] - mean(&north))).sum::<f64>()
            / (n - 1) as f64
            / sd(&north).powi(2);
        assert!(lag > 0.9, "{autopilot:?}: lag-1 correlation {lag}");
    }
}

/// A field file's world: the sensor hovering in the file's plume reads its
/// ppm over the clean background; upwind of the source, only the
/// background; a hit-count sensor is refused.
#[test]
fn a_field_files_plume_reaches_the_concentration_sensor() {
    use crate::concentration::ConcentrationConfig;
    use crate::field::PlumeField;
    use crate::plume::FieldPlacement;
    use std::sync::Arc;
    let path = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/fields/meander.npz"));
    let field = Arc::new(PlumeField::load(path).unwrap());
    // The default grid: 11 cells of 10 m, the middle one at home, wind from the west.
    let placement = FieldPlacement::for_grid(field, 11, 10.0, [5, 5], [0.0, 0.0], 270.0).unwrap();
    // The source, (27, 63) m in the grid frame: 2.3 cells west, 1.3 south of home.
    let src = placement.to_ne([27.0, 63.0]);
    assert!((src[0] + 13.0).abs() < 1e-9 && (src[1] + 23.0).abs() < 1e-9, "{src:?}");
    let mean_ppm = |north_m: f64, east_m: f64| {
        let plume = PlumeConfig { field: Some(placement.clone()), ..PlumeConfig::default() };
        let mut cfg = SitlConfig { plume, ekf_ready_s: 0.0, ..SitlConfig::default() };
        cfg.sensor.concentration = Some(ConcentrationConfig::default());
        let mut w = World::new(cfg);
        w.vehicle.set_armed(true);
        w.vehicle.pos_m = [north_m, east_m, -10.0];
        w.vehicle.set_mode(Mode::Hold);
        let mut ppm = Vec::new();
        while ppm.len() < 1500 {
            w.step(0.02);
            for (_, _, msg) in w.out.drain(..) {
                if let MavMessage::NAMED_VALUE_FLOAT(v) = msg {
                    ppm.push(f64::from(v.value));
                }
            }
            w.vehicle.pos_m = [north_m, east_m, -10.0];
        }
        ppm.iter().sum::<f64>() / ppm.len() as f64
    };
    // 15 m downwind of the source, on its line; and 20 m upwind of it.
    let (downwind, upwind) = (mean_ppm(src[0], src[1] + 15.0), mean_ppm(src[0], src[1] - 20.0));
    assert!(downwind > 2.5, "{downwind} ppm downwind");
    assert!((upwind - 2.0).abs() < 0.05, "{upwind} ppm upwind: the clean background");
    let plume = PlumeConfig { field: Some(placement), ..PlumeConfig::default() };
    let hits = SitlConfig { plume, ..SitlConfig::default() };
    let e = crate::check_field_sensor(&hits.plume, &hits.sensor).unwrap_err().to_string();
    assert!(e.contains("--concentration"), "{e}");
}
