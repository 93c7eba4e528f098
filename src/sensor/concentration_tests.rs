use super::*;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;

/// A standard normal draw (Box-Muller).
fn normal(rng: &mut Pcg64) -> f64 {
    let (u, v): (f64, f64) = (rng.random(), rng.random());
    (-2.0 * (1.0 - u).ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

/// 10 Hz samples for `seconds`: background `b0 + drift * t`, Gaussian
/// noise `sd`, and a 30 ppm square pulse 0.3 s long at each of `pulses_s`.
fn stream(seconds: f64, b0: f64, drift_per_s: f64, sd: f64, pulses_s: &[f64], seed: u64) -> Vec<(f64, f64)> {
    let mut rng = Pcg64::seed_from_u64(seed);
    (0..(seconds * 10.0) as usize)
        .map(|k| {
            let t = k as f64 / 10.0;
            let puff = if pulses_s.iter().any(|&p| t >= p && t < p + 0.3) { 30.0 } else { 0.0 };
            (t * 1000.0, b0 + drift_per_s * t + sd * normal(&mut rng) + puff)
        })
        .collect()
}

fn windows(counter: &mut HitCounter, samples: &[(f64, f64)]) -> Vec<Window> {
    samples.iter().filter_map(|&(t, v)| counter.push(t, v)).collect()
}

#[test]
fn clean_air_reads_no_hits_and_the_background_is_learnt() {
    let mut c = HitCounter::new(ConcentrationSection::default(), 1.0);
    let w = windows(&mut c, &stream(300.0, 2.0, 0.0, 0.1, &[], 1));
    assert_eq!(w.len(), 299, "one window a second, the last still open");
    let hits: f64 = w.iter().map(|w| w.reading()).sum();
    assert!(hits <= 2.0, "{hits} false hits in 300 s of clean air at 4 sigma");
    let (b, t) = c.level().unwrap();
    assert!((b - 2.0).abs() < 0.03 && (t - 0.4).abs() < 0.08, "background {b}, threshold {t}");
    assert!(w.iter().all(|w| w.ppm.len() == 10 && w.refused.total() == 0));
    assert_eq!(w[0].end_ms, 1000);
    assert_eq!(w[41].end_ms, 42_000);
}

#[test]
fn a_dense_plume_does_not_lift_the_background_or_the_threshold() {
    let mut c = HitCounter::new(ConcentrationSection::default(), 1.0);
    // 90 s of clean air, then whiffs every 0.5 s for 3 minutes: the window's
    // lower part is all gas after a few seconds.
    let pulses: Vec<f64> = (0..360).map(|k| 90.0 + 0.5 * k as f64).collect();
    let w = windows(&mut c, &stream(270.0, 2.0, 0.0, 0.1, &pulses, 4));
    let (b, t) = c.level().unwrap();
    assert!(b < 2.0 + 3.0 * 3.0 + 0.1 && b > 1.9, "background {b}: at most the allowed drift over 3 minutes");
    assert!((t - 0.4).abs() < 0.1, "threshold {t}: the clean air's noise, not the plume's spread");
    let hits: f64 = w.iter().skip(90).map(|w| w.reading()).sum();
    assert!(hits > 0.9 * 359.0 && hits <= 360.0, "{hits} of 360 whiffs");
}

#[test]
fn overlapping_whiffs_are_counted_by_their_gas() {
    // Twelve isolated whiffs size one (30 ppm for 0.3 s), then twelve
    // arrive 0.05 s apart within a second: their gas adds up on one rise.
    let pulses: Vec<f64> =
        (0..12).map(|k| 30.0 + 5.0 * k as f64).chain((0..12).map(|k| 100.05 + 0.05 * k as f64)).collect();
    let mut rng = Pcg64::seed_from_u64(5);
    let samples: Vec<(f64, f64)> = (0..1200)
        .map(|k| {
            let t = k as f64 / 10.0;
            let gas: f64 = pulses.iter().filter(|&&p| t >= p && t < p + 0.3).count() as f64 * 30.0;
            (t * 1000.0, 2.0 + gas + 0.1 * normal(&mut rng))
        })
        .collect();
    let w = windows(&mut HitCounter::new(ConcentrationSection::default(), 1.0), &samples);
    let burst: Vec<&Window> = w.iter().filter(|w| (100_000..=103_000).contains(&w.end_ms)).collect();
    let (rises, hits): (u32, f64) =
        (burst.iter().map(|w| w.rises).sum(), burst.iter().map(|w| w.reading()).sum());
    assert!(rises <= 2, "{rises} crossings: the burst is one rise");
    assert!((10.0..=13.0).contains(&hits), "{hits} hits for 12 whiffs; {burst:?}");
    let isolated: f64 = w.iter().filter(|w| w.end_ms < 90_000).map(|w| w.reading()).sum();
    assert_eq!(isolated, 12.0, "isolated whiffs count one each");
    let off = HitCounter::new(
        ConcentrationSection { count_by_area: false, ..ConcentrationSection::default() },
        1.0,
    );
    let plain: f64 =
        windows(&mut off.clone(), &samples).iter().filter(|w| w.end_ms > 100_000).map(|w| w.reading()).sum();
    assert!(plain <= 2.0, "without count_by_area only the crossings count: {plain}");
}

#[test]
fn a_configured_whiff_size_counts_every_interval_by_its_gas() {
    // Whiffs of 3 ppm for 0.3 s (0.9 ppm s) at 4 a second for a minute,
    // then one a second: crossings miss most of the dense ones, the gas
    // counts them all, and the sparse ones one each.
    let mut rng = Pcg64::seed_from_u64(8);
    let mut pulses = Vec::new();
    let mut t = 60.0;
    while t < 180.0 {
        pulses.push(t);
        let gap: f64 = if t < 120.0 { 0.25 } else { 1.0 };
        t += -gap * (1.0 - rng.random::<f64>()).ln();
    }
    let samples: Vec<(f64, f64)> = (0..2000)
        .map(|k| {
            let t = k as f64 / 10.0;
            let gas = pulses.iter().filter(|&&p| t >= p && t < p + 0.3).count() as f64 * 3.0;
            (t * 1000.0, 2.0 + gas + 0.05 * normal(&mut rng))
        })
        .collect();
    let cfg = ConcentrationSection { whiff_ppm_s: Some(0.9), ..ConcentrationSection::default() };
    let w = windows(&mut HitCounter::new(cfg, 1.0), &samples);
    let count = |from: u32, to: u32| -> (f64, f64) {
        let sel = w.iter().filter(|w| (from..to).contains(&w.end_ms));
        let truth = pulses
            .iter()
            .filter(|&&p| p * 1000.0 >= f64::from(from - 1000) && p * 1000.0 < f64::from(to - 1000));
        (sel.map(|w| w.reading()).sum(), truth.count() as f64)
    };
    let (dense, dense_true) = count(61_000, 121_000);
    let (sparse, sparse_true) = count(121_000, 181_000);
    let rises: u32 = w.iter().filter(|w| (61_000..121_000).contains(&w.end_ms)).map(|w| w.rises).sum();
    assert!((dense / dense_true - 1.0).abs() < 0.15, "{dense} counted of {dense_true} dense whiffs");
    assert!((sparse / sparse_true - 1.0).abs() < 0.15, "{sparse} counted of {sparse_true} sparse whiffs");
    assert!(
        f64::from(rises) < 0.8 * dense_true,
        "{rises} crossings of {dense_true}: the crossings undercount"
    );
    assert!(w.iter().all(|w| w.whiff_ppm_s == Some(0.9)));
    let bad = ConcentrationSection { whiff_ppm_s: Some(0.0), ..ConcentrationSection::default() };
    assert_eq!(key(bad.validate().unwrap_err()), "sensor.concentration.whiff_ppm_s");
}

#[test]
fn each_whiff_is_one_hit_in_the_interval_it_began() {
    let mut c = HitCounter::new(ConcentrationSection::default(), 1.0);
    // Two whiffs in second 30, one in second 31, one starting at 32.85
    // (it spills into second 33: counted once, in 32).
    let pulses = [30.1, 30.6, 31.2, 32.85];
    let w = windows(&mut c, &stream(60.0, 5.0, 0.0, 0.2, &pulses, 2));
    let by_end: Vec<(u32, f64)> =
        w.iter().filter(|w| w.reading() > 0.0).map(|w| (w.end_ms, w.reading())).collect();
    assert_eq!(by_end, vec![(31_000, 2.0), (32_000, 1.0), (33_000, 1.0)]);
}

#[test]
fn a_drifting_background_is_followed_and_whiffs_still_count() {
    // A drift of 12 ppm a minute, allowed for.
    let cfg = ConcentrationSection {
        background_s: 20.0,
        max_drift_ppm_per_min: 15.0,
        ..ConcentrationSection::default()
    };
    let mut c = HitCounter::new(cfg, 1.0);
    // +0.2 ppm/s for 10 minutes: 120 ppm of drift, 4 times the whiffs' height.
    let pulses: Vec<f64> = (1..60).map(|k| k as f64 * 10.0 + 0.4).collect();
    let w = windows(&mut c, &stream(600.0, 1.0, 0.2, 0.2, &pulses, 3));
    let hits: f64 = w.iter().map(|w| w.reading()).sum();
    let stray: Vec<u32> =
        w.iter().filter(|x| x.reading() > 0.0 && (x.end_ms / 1000) % 10 != 1).map(|x| x.end_ms).collect();
    assert!(stray.is_empty(), "hits where no whiff was: {stray:?}");
    assert!((hits - 59.0).abs() <= 1.0, "{hits} of 59 whiffs");
    let (b, _) = c.level().unwrap();
    assert!((b - 120.0).abs() < 5.0, "background {b} after drifting to 121");
}

#[test]
fn a_fixed_threshold_in_ppm_is_used_as_set() {
    let cfg = ConcentrationSection { threshold_ppm: Some(50.0), ..ConcentrationSection::default() };
    let mut c = HitCounter::new(cfg, 1.0);
    // 30 ppm whiffs stay under a 50 ppm threshold.
    let w = windows(&mut c, &stream(60.0, 5.0, 0.0, 0.2, &[20.1, 30.1, 40.1], 4));
    assert_eq!(w.iter().map(|w| w.reading()).sum::<f64>(), 0.0);
    assert!((c.level().unwrap().1 - 50.0).abs() < 1e-12);
}

#[test]
fn bad_samples_are_refused_and_kept() {
    let cfg = ConcentrationSection { stuck_samples: 5, ..ConcentrationSection::default() };
    let mut c = HitCounter::new(cfg, 1.0);
    let mut s = stream(20.0, 2.0, 0.0, 0.1, &[], 5);
    s[105].1 = f64::NAN;
    s[106].1 = 2.0e7;
    s[107].0 = s[104].0; // a stamp that went back: stale
    let w = windows(&mut c, &s);
    let tenth = &w[10];
    assert_eq!(tenth.ppm.len(), 10, "refused samples are kept with the window");
    assert_eq!(tenth.refused, SampleRefusals { not_finite: 1, out_of_range: 1, stale: 1, stuck: 0 });
    assert!(tenth.hits == Some(0) && tenth.ppm[5].is_nan());
    // The log keeps the NaN as null, and reads it back.
    let json = serde_json::to_string(tenth).unwrap();
    assert!(json.contains("null"), "{json}");
    let back: Window = serde_json::from_str(&json).unwrap();
    assert!(back.ppm[5].is_nan() && back.ppm[6] == 2.0e7 && back.refused == tenth.refused);
    // A frozen sensor: the same value over and over.
    let mut frozen =
        HitCounter::new(ConcentrationSection { stuck_samples: 5, ..ConcentrationSection::default() }, 1.0);
    let w = windows(&mut frozen, &(0..40).map(|k| (k as f64 * 100.0, 3.25)).collect::<Vec<_>>());
    assert_eq!(w[0].refused.stuck, 6, "the 5th to the 10th");
    assert!(w[1].hits.is_none() && w[1].reading().is_nan() && w[1].refused.stuck == 10, "{:?}", w[1]);
}

#[test]
fn a_restarted_sensor_starts_its_intervals_anew() {
    let mut c = HitCounter::new(ConcentrationSection::default(), 1.0);
    let mut s = stream(30.0, 2.0, 0.0, 0.1, &[], 6);
    // Rebooted after 30 s: its clock starts at 0 again.
    s.extend(stream(5.0, 2.0, 0.0, 0.1, &[], 7));
    let w = windows(&mut c, &s);
    let ends: Vec<u32> = w.iter().map(|w| w.end_ms).collect();
    assert_eq!(&ends[28..], &[29_000, 30_000, 1000, 2000, 3000, 4000]);
    assert!(w.iter().all(|w| w.refused.total() == 0), "a restart is not a stale stream");
}

/// The key a validation error names.
fn key(e: ConfigError) -> String {
    match e {
        ConfigError::Invalid { key, .. } => key,
        other => panic!("{other}"),
    }
}

#[test]
fn bad_settings_name_the_key() {
    let bad = ConcentrationSection { rearm: 1.5, ..ConcentrationSection::default() };
    assert_eq!(key(bad.validate().unwrap_err()), "sensor.concentration.rearm");
    let bad = ConcentrationSection { range_ppm: [5.0, 1.0], ..ConcentrationSection::default() };
    assert_eq!(key(bad.validate().unwrap_err()), "sensor.concentration.range_ppm");
    assert!(ConcentrationSection::default().validate().is_ok());
}
