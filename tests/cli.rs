//! The `plumepilot` binary as a user runs it.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use serde_json::Value;
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_plumepilot"))
}

#[test]
fn eval_writes_the_documented_json() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("r.json");
    let trace = dir.path().join("t.jsonl");
    let out = bin()
        .args(["eval", "--episodes", "60", "--seed", "3", "--quiet", "--json"])
        .arg(&json)
        .arg("--trace")
        .arg(&trace)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let r: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    for key in [
        "policy",
        "episodes",
        "seed",
        "success",
        "success_ci95",
        "success_per_flux",
        "cumulative_entropy_mean",
        "final_entropy_mean",
        "drps_rel",
        "wall_s",
        "episodes_per_s",
    ] {
        assert!(r.get(key).is_some(), "missing {key}");
    }
    assert_eq!(r["policy"], "infotaxis");
    assert_eq!(r["episodes"], 60);
    assert_eq!(r["success_per_flux"].as_array().unwrap().len(), 5);
    for axis in ["i", "j", "flux"] {
        assert!(r["drps_rel"][axis]["median"].is_number() && r["drps_rel"][axis]["p75"].is_number());
    }
    // 60 episodes x 21 observations, plus a header and 60 summaries.
    let lines = std::fs::read_to_string(&trace).unwrap().lines().count();
    assert_eq!(lines, 1 + 60 * 21 + 60);

    let png = dir.path().join("trace.png");
    let out = bin()
        .args(["plot", "trace", "--episode", "4", "--trace"])
        .arg(&trace)
        .arg("--out")
        .arg(&png)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(&std::fs::read(&png).unwrap()[1..4], b"PNG");
    let out = bin()
        .args(["plot", "trace", "--episode", "60", "--trace"])
        .arg(&trace)
        .arg("--out")
        .arg(&png)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("episode 60 is not in the trace"));
    // A field-belief trace names its belief, and is drawn on it.
    let field = dir.path().join("field.jsonl");
    let out = bin()
        .args(["eval", "--belief", "field", "--episodes", "2", "--quiet", "--trace"])
        .arg(&field)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let t = plumepilot::trace::Trace::read(std::io::BufReader::new(std::fs::File::open(&field).unwrap()))
        .unwrap();
    let (belief, cell_m) = t.belief.expect("the trace names its belief");
    assert_eq!((belief.kind, cell_m), (plumepilot::config::BeliefKind::Field, 10.0));
    let out = bin().args(["plot", "trace", "--trace"]).arg(&field).arg("--out").arg(&png).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn hitmap_png_and_svg() {
    let dir = tempfile::tempdir().unwrap();
    for name in ["h.png", "h.svg"] {
        let path = dir.path().join(name);
        let out = bin().args(["plot", "hitmap", "--out"]).arg(&path).output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        assert!(std::fs::metadata(&path).unwrap().len() > 1000);
    }
    let svg = std::fs::read_to_string(dir.path().join("h.svg")).unwrap();
    assert!(svg.contains("<svg") && svg.contains("Mean hits"));
    let out = bin().args(["plot", "hitmap", "--out"]).arg(dir.path().join("h.bmpx")).output().unwrap();
    assert!(!out.status.success());
}

#[test]
fn overrides_and_bad_input_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("c.toml");
    std::fs::write(&cfg, "[model]\ngrid_size = 7\nfluxes = [1.0, 3.0]\n").unwrap();
    let json = dir.path().join("r.json");
    let out = bin()
        .args(["eval", "--episodes", "10", "--quiet", "--V", "1", "--policy", "random", "--config"])
        .arg(&cfg)
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let r: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(r["model"]["grid_size"], 7);
    assert_eq!(r["model"]["wind_speed"], 1.0);
    assert_eq!(r["success_per_flux"].as_array().unwrap().len(), 2);

    std::fs::write(&cfg, "[model]\ndiffusivity = -2.0\n").unwrap();
    let out = bin().args(["eval", "--episodes", "1", "--config"]).arg(&cfg).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("model.diffusivity") && err.contains("-2.0"), "{err}");

    std::fs::write(&cfg, "[model]\nwind = 2.0\n").unwrap();
    let out = bin().args(["eval", "--episodes", "1", "--config"]).arg(&cfg).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("wind"), "{err}");

    let out = bin().args(["eval", "--episodes", "1", "--policy", "teleport"]).output().unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown policy \"teleport\""));
    let out = bin().args(["eval", "--episodes", "1", "--hit-caps", "3,x"]).output().unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("--hit-caps"));
    for args in [["--grid-size", "0"], ["--steps", "-1"]] {
        let out = bin().arg("eval").args(args).output().unwrap();
        assert!(!out.status.success());
        assert!(!String::from_utf8_lossy(&out.stderr).contains("panicked"));
    }
}

#[test]
fn eval_reads_the_world_and_belief_tables_and_flags_override_them() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("c.toml");
    std::fs::write(
        &cfg,
        "[world]\nsource = \"continuous\"\nposition_sd_m = 0.5\n\n[belief]\nwind_factors = [1.0]\nzero_p = [0.0, 0.3]\nsource_hypotheses = 1\n",
    )
    .unwrap();
    let run = |extra: &[&str]| -> Value {
        let out = bin()
            .args(["eval", "--episodes", "20", "--quiet", "--json", "-", "--config"])
            .arg(&cfg)
            .args(extra)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let text = String::from_utf8_lossy(&out.stdout);
        serde_json::from_str(&text[text.find('{').unwrap()..]).unwrap()
    };
    let r = run(&["--belief", "field"]);
    assert_eq!(r["world_label"], "continuous source, position sd 0.5 m");
    assert_eq!(r["belief"], "field");
    assert_eq!(r["atmospheres"].as_array().unwrap().len(), 2);
    let r = run(&["--world-position-sd-m", "0"]);
    assert_eq!(r["world_label"], "continuous source");
    assert_eq!(r["belief"], "paper", "eval's default belief is the paper's");
    // A bad value in either table names its key and value.
    for (text, key) in
        [("[belief]\nfloor = 0.7\n", "belief.floor"), ("[world]\nzero_p = 1.5\n", "world.zero_p")]
    {
        std::fs::write(&cfg, text).unwrap();
        let out = bin().args(["eval", "--episodes", "1", "--config"]).arg(&cfg).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && err.contains(key) && err.contains(&text[text.len() - 4..text.len() - 1]),
            "{err}"
        );
    }
}

#[test]
fn plot_filament_draws_a_turbulent_plume() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("f.svg");
    let run = bin().args(["plot", "filament", "--intervals", "10", "--out"]).arg(&out).output().unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let svg = std::fs::read_to_string(&out).unwrap();
    assert!(svg.contains("<svg") && svg.contains("filament plume"), "{}", &svg[..svg.len().min(300)]);
    let bad = bin().args(["plot", "filament", "--sensor", "11,0", "--out"]).arg(&out).output().unwrap();
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("inside the 11×11 grid"));
}

/// The large area end to end: `demo` on 41 x 41 cells of 10 m (a
/// 400 m square) flies the mock to an answer whose 90% region holds the
/// truth; the world follows the grid (the source anywhere in the 400 m).
/// The planner decides on cells while the sub-cells do not matter, which
/// keeps a decision near a tenth of a second here.
#[test]
fn demo_flies_a_400_m_survey_to_an_answer() {
    let dir = tempfile::tempdir().unwrap();
    let out = bin()
        .args(["demo", "--json", "--virtual-clock", "--seed", "1", "--config"])
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/results/large/grid-41.toml"))
        .arg("--log")
        .arg(dir.path().join("d.jsonl"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["completed"], true, "{v}");
    assert!(v["steps"].as_u64().is_some_and(|s| s >= 50), "{v}");
    let truth = &v["truth"];
    let (i, j) = (truth["i"].as_u64().unwrap(), truth["j"].as_u64().unwrap());
    assert!(i < 41 && j < 41, "{truth}");
    let (north, east) = (truth["north_m"].as_f64().unwrap(), truth["east_m"].as_f64().unwrap());
    assert!(north.abs() <= 205.0 && east.abs() <= 205.0 && north.hypot(east) > 100.0, "{truth}");
    let region = v["answer"]["region_90"].as_array().unwrap();
    assert!(
        region.iter().any(|c| c[0] == i && c[1] == j),
        "the 90% region {region:?} misses the truth {truth}"
    );
}
