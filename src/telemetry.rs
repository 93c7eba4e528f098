//! What a ground station sees of the daemon (see docs/telemetry.md).
//!
//! - STATUSTEXT on phase changes, failsafes and the final estimate, with the
//!   MAVLink severity that fits, split into 50-character pieces.
//! - NAMED_VALUE_FLOAT after every observation: the live estimate.

use crate::belief::Hypothesis;
use crate::link::Outbound;

/// MAV_SEVERITY values the daemon uses.
pub mod severity {
    /// A failsafe that stops the survey.
    pub const CRITICAL: u8 = 2;
    /// Something the operator should look at.
    pub const WARNING: u8 = 4;
    /// A phase change or the estimate.
    pub const NOTICE: u8 = 5;
    /// Routine progress.
    pub const INFO: u8 = 6;
}

/// Names of the NAMED_VALUE_FLOAT values (at most 10 characters each).
pub mod names {
    /// Observation step, 0 = the start observation.
    pub const STEP: &str = "PP_STEP";
    /// Hits of the observation.
    pub const HITS: &str = "PP_HITS";
    /// Posterior entropy, nats.
    pub const ENTROPY: &str = "PP_ENTROPY";
    /// Most probable source, metres north of home.
    pub const NORTH: &str = "PP_EST_N";
    /// Most probable source, metres east of home.
    pub const EAST: &str = "PP_EST_E";
    /// Its flux.
    pub const FLUX: &str = "PP_FLUX";
    /// Its posterior probability.
    pub const PROB: &str = "PP_PROB";
    /// At the end: the answer in metres, north of home.
    pub const POS_NORTH: &str = "PP_POS_N";
    /// At the end: the answer in metres, east of home.
    pub const POS_EAST: &str = "PP_POS_E";
    /// At the end: the radius around it holding 95% of the posterior, m.
    pub const RADIUS_95: &str = "PP_R95";
}

/// STATUSTEXT messages for `text`: prefixed `PP: ` and cut into pieces that
/// fit the 50 characters of one frame.
pub fn status(severity: u8, text: &str) -> Vec<Outbound> {
    let full = format!("PP: {text}");
    let chars: Vec<char> = full.chars().collect();
    chars.chunks(50).map(|c| Outbound::StatusText { severity, text: c.iter().collect() }).collect()
}

/// The end of a survey as STATUSTEXTs, in order: the reason, the answer
/// (its cell at `answer_ne_m` north/east of home, its probability, the 90%
/// region's size), the answer in metres with its 95% radius and the flux's
/// 90% interval (also as NAMED_VALUE_FLOATs), and last the estimate (a
/// monitor may stop there).
pub fn survey_end(
    reason: &str,
    e: &crate::mission::flightlog::Estimate,
    answer_ne_m: [f64; 2],
) -> Vec<Outbound> {
    let texts = [
        format!("survey end: {reason}"),
        format!(
            "answer {},{} p={:.2} N{:.0} E{:.0} 90%:{} cells",
            e.cell[0],
            e.cell[1],
            e.cell_p,
            answer_ne_m[0],
            answer_ne_m[1],
            e.region_90.len()
        ),
        e.position.as_ref().map_or(String::new(), |p| {
            format!(
                "position N{:.1} E{:.1} r95 {:.1} m flux {}-{}",
                p.north_m, p.east_m, p.radius_95_m, p.flux_90[0], p.flux_90[1]
            )
        }),
    ];
    let mut out: Vec<Outbound> =
        texts.iter().filter(|t| !t.is_empty()).flat_map(|t| status(severity::NOTICE, t)).collect();
    if let Some(p) = &e.position {
        let values =
            [(names::POS_NORTH, p.north_m), (names::POS_EAST, p.east_m), (names::RADIUS_95, p.radius_95_m)];
        out.extend(values.map(|(name, v)| Outbound::NamedFloat { name: name.to_string(), value: v as f32 }));
    }
    // Last, where a monitor may stop.
    let estimate =
        format!("estimate {},{} flux {} p={:.2} N{:.0} E{:.0}", e.i, e.j, e.flux, e.p, e.north_m, e.east_m);
    out.extend(status(severity::NOTICE, &estimate));
    out
}

/// The live estimate after an observation, as NAMED_VALUE_FLOATs.
pub fn estimate(
    step: usize,
    hits: usize,
    entropy: f64,
    map: &Hypothesis,
    north_m: f64,
    east_m: f64,
) -> Vec<Outbound> {
    [
        (names::STEP, step as f32),
        (names::HITS, hits as f32),
        (names::ENTROPY, entropy as f32),
        (names::NORTH, north_m as f32),
        (names::EAST, east_m as f32),
        (names::FLUX, map.flux as f32),
        (names::PROB, map.p as f32),
    ]
    .into_iter()
    .map(|(name, value)| Outbound::NamedFloat { name: name.to_string(), value })
    .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_fit_and_text_is_chunked() {
        for n in
            [names::STEP, names::HITS, names::ENTROPY, names::NORTH, names::EAST, names::FLUX, names::PROB]
        {
            assert!(n.len() <= 10, "{n}");
        }
        let long = "x".repeat(120);
        let parts = status(severity::INFO, &long);
        assert_eq!(parts.len(), 3);
        for p in parts {
            let Outbound::StatusText { text, .. } = p else { panic!() };
            assert!(text.chars().count() <= 50);
        }
    }
}
