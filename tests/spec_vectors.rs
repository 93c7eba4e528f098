//! The engine against the independently computed reference values of
//! `shared/spec/vectors/` (copied to `tests/data/spec/`).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use plumepilot::policy::expected_entropies;
use plumepilot::{Belief, Cell, HitKernel, ModelConfig};
use serde_json::Value;
use std::path::PathBuf;

fn data(name: &str) -> Value {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/spec").join(name);
    serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap()
}

/// Relative 1e-9, or absolute 1e-12 for values below 1e-3.
fn close(got: f64, want: f64, what: &str) {
    let ok =
        if want.abs() < 1e-3 { (got - want).abs() <= 1e-12 } else { ((got - want) / want).abs() <= 1e-9 };
    assert!(ok, "{what}: got {got:e}, want {want:e}");
}

/// Tolerance of values printed with 10 significant digits.
fn close10(got: f64, want: f64, what: &str) {
    let tol = 1e-9 * want.abs().max(1e-300);
    assert!((got - want).abs() <= tol.max(1e-13), "{what}: got {got:.12e}, want {want:.12e}");
}

fn check_kernel(file: &str) {
    let v = data(file);
    let p = &v["params"];
    let cfg = ModelConfig {
        grid_size: p["N"].as_u64().unwrap() as usize,
        fluxes: p["fluxes"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect(),
        wind_speed: p["V"].as_f64().unwrap(),
        diffusivity: p["D"].as_f64().unwrap(),
        lifetime: p["tau"].as_f64().unwrap(),
        agent_radius: p["r"].as_f64().unwrap(),
        ..Default::default()
    };
    cfg.validate().unwrap();
    close(cfg.lambda(), v["lambda"].as_f64().unwrap(), "lambda");
    let k = HitKernel::new(&cfg).unwrap();
    let caps: Vec<u32> =
        v["hmax_per_flux"].as_array().unwrap().iter().map(|x| x.as_u64().unwrap() as u32).collect();
    assert_eq!(k.caps(), caps.as_slice(), "{file}: caps");
    assert_eq!(k.n_hits(), v["nhits"].as_u64().unwrap() as usize, "{file}: nhits");
    let n = cfg.grid_size as isize;
    let mut checked = 0;
    for (f, plane) in v["mu"].as_array().unwrap().iter().enumerate() {
        for (a, row) in plane.as_array().unwrap().iter().enumerate() {
            for (b, x) in row.as_array().unwrap().iter().enumerate() {
                let (di, dj) = (a as isize - (n - 1), b as isize - (n - 1));
                let got = k.mean_hits(f, di, dj);
                match x.as_f64() {
                    Some(want) => close(got, want, &format!("{file} mu[{f}][{a}][{b}]")),
                    None => assert!(got.is_infinite(), "{file} mu[{f}][{a}][{b}] should be infinite"),
                }
                checked += 1;
            }
        }
    }
    for (h, hp) in v["kernel"].as_array().unwrap().iter().enumerate() {
        for (f, plane) in hp.as_array().unwrap().iter().enumerate() {
            for (a, row) in plane.as_array().unwrap().iter().enumerate() {
                for (b, x) in row.as_array().unwrap().iter().enumerate() {
                    let (di, dj) = (a as isize - (n - 1), b as isize - (n - 1));
                    let got = k.prob(h, f, di, dj);
                    close(got, x.as_f64().unwrap(), &format!("{file} kernel[{h}][{f}][{a}][{b}]"));
                    checked += 1;
                }
            }
        }
    }
    let m = (2 * n - 1) as usize;
    assert_eq!(checked, cfg.fluxes.len() * m * m * (1 + k.n_hits()));
}

#[test]
fn kernel_paper_setting() {
    check_kernel("kernel_V2_D2.json");
}

#[test]
fn kernel_no_wind() {
    check_kernel("kernel_V0_D1.json");
}

#[test]
fn kernel_narrow_plume() {
    check_kernel("kernel_V1_D0.5.json");
}

#[test]
fn trajectory_replay() {
    let v = data("trajectory_V2_D2.json");
    let cfg = ModelConfig::default();
    let k = HitKernel::new(&cfg).unwrap();
    let mut b = Belief::uniform(&k);
    let mut prev: Option<Cell> = None;
    let steps = v["steps"].as_array().unwrap();
    assert!(steps.len() >= 9);
    for (s, step) in steps.iter().enumerate() {
        let agent = step["agent"].as_array().unwrap();
        let cell = Cell::new(agent[0].as_u64().unwrap() as usize, agent[1].as_u64().unwrap() as usize);
        if let Some(p) = prev {
            let a = plumepilot::Action::from_index(step["action"].as_u64().unwrap() as usize).unwrap();
            assert_eq!(p.step(a, 11), Some(cell), "step {s}: action moves to the recorded cell");
        }
        let hits = step["hits"].as_u64().unwrap() as usize;
        let z = b.update(&k, cell, hits).unwrap();
        close10(z, step["predictive_prob_of_hits"].as_f64().unwrap(), &format!("step {s} predictive"));
        close10(b.entropy(), step["posterior_entropy"].as_f64().unwrap(), &format!("step {s} entropy"));
        let map = b.map();
        let want = &step["map"];
        assert_eq!(
            (map.i, map.j, map.flux),
            (
                want["i"].as_u64().unwrap() as usize,
                want["j"].as_u64().unwrap() as usize,
                want["flux"].as_f64().unwrap()
            ),
            "step {s} map"
        );
        close10(map.p, want["p"].as_f64().unwrap(), &format!("step {s} map p"));
        let ee = expected_entropies(&k, &b, cell);
        for (a, want) in step["next_expected_entropy_per_action"].as_array().unwrap().iter().enumerate() {
            match want.as_f64() {
                Some(w) => close10(ee[a].unwrap(), w, &format!("step {s} action {a} expected entropy")),
                None => assert!(ee[a].is_none(), "step {s} action {a} should be off the grid"),
            }
        }
        prev = Some(cell);
    }
}
