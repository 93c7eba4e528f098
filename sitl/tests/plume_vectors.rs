//! The world's own plume against the shared reference vectors, and its
//! sensor's hit distribution against the reference kernel.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use plumepilot_sitl::plume::{Plume, PlumeConfig};
use rand::SeedableRng;
use serde_json::Value;
use std::path::PathBuf;

fn vectors(name: &str) -> Value {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/data/spec").join(name);
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

/// A plume with wind blowing north (from 180°), so the model's `+i` axis is
/// north, one metre per cell, source at the origin.
fn plume(v: &Value, flux: f64) -> Plume {
    let p = &v["params"];
    Plume::new(PlumeConfig {
        source_north_m: 0.0,
        source_east_m: 0.0,
        flux,
        wind_from_deg: 180.0,
        cell_m: 1.0,
        wind_speed: p["V"].as_f64().unwrap(),
        diffusivity: p["D"].as_f64().unwrap(),
        lifetime: p["tau"].as_f64().unwrap(),
        agent_radius: p["r"].as_f64().unwrap(),
        ..PlumeConfig::default()
    })
}

#[test]
fn mean_hits_match_every_reference_value() {
    for file in ["kernel_V2_D2.json", "kernel_V0_D1.json", "kernel_V1_D0.5.json"] {
        let v = vectors(file);
        let n = v["params"]["N"].as_i64().unwrap();
        let fluxes: Vec<f64> =
            v["params"]["fluxes"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        let caps: Vec<u64> =
            v["hmax_per_flux"].as_array().unwrap().iter().map(|x| x.as_u64().unwrap()).collect();
        for (f, plane) in v["mu"].as_array().unwrap().iter().enumerate() {
            let p = plume(&v, fluxes[f]);
            assert_eq!(u64::from(p.cap()), caps[f], "{file} cap of flux {}", fluxes[f]);
            assert!((p.lambda() - v["lambda"].as_f64().unwrap()).abs() < 1e-12);
            for (a, row) in plane.as_array().unwrap().iter().enumerate() {
                for (b, x) in row.as_array().unwrap().iter().enumerate() {
                    // di = i_agent - i_source: the agent is di cells north.
                    let (di, dj) = ((a as i64 - (n - 1)) as f64, (b as i64 - (n - 1)) as f64);
                    let got = p.mean_hits(di, dj);
                    match x.as_f64() {
                        Some(want) if want.abs() < 1e-3 => {
                            assert!((got - want).abs() < 1e-12, "{file} {f} {a} {b}")
                        }
                        Some(want) => {
                            assert!(((got - want) / want).abs() < 1e-9, "{file} {f} {a} {b}: {got} {want}")
                        }
                        None => assert!(got.is_infinite()),
                    }
                }
            }
        }
    }
}

#[test]
fn sampled_hits_follow_the_reference_kernel() {
    let v = vectors("kernel_V2_D2.json");
    let n = 11i64;
    let mut rng = rand_pcg::Pcg64::seed_from_u64(5);
    let draws = 40_000;
    // Flux index 3 (phi = 4), agent one cell downwind and one across.
    for (f, di, dj) in [(3usize, 1i64, 1i64), (0, 2, 0), (4, 0, 0), (2, -1, 2)] {
        let p = plume(&v, (f + 1) as f64);
        let mu = p.mean_hits(di as f64, dj as f64);
        let mut counts = [0usize; 9];
        for _ in 0..draws {
            counts[p.sample(mu, &mut rng) as usize] += 1;
        }
        let (a, b) = ((di + n - 1) as usize, (dj + n - 1) as usize);
        for (h, &c) in counts.iter().enumerate() {
            let want = v["kernel"][h][f][a][b].as_f64().unwrap();
            let got = c as f64 / draws as f64;
            // Five standard errors of a binomial proportion.
            let tol = 5.0 * (want * (1.0 - want) / draws as f64).sqrt() + 1e-9;
            assert!((got - want).abs() <= tol, "flux {f} offset ({di},{dj}) h={h}: {got} vs {want}");
        }
    }
}
