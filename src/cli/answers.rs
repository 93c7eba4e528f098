//! The survey's answer as the terminal prints it: the cell answer and its
//! regions, the position in metres, and the position against the truth.

use plumepilot::Cell;

/// The answer (the most probable cell, marginal over flux) and its credible
/// regions, two lines.
pub fn answer_lines(
    e: &plumepilot::mission::flightlog::Estimate,
    map: &plumepilot::mission::grid_map::GridMap,
) -> String {
    let cells =
        |r: &[[usize; 2]]| r.iter().map(|c| format!("({},{})", c[0], c[1])).collect::<Vec<_>>().join(" ");
    let ne = map.cell_ne_m(Cell::new(e.cell[0], e.cell[1]));
    format!(
        "answer:   cell ({}, {}) p={:.3} at N {:.1} m E {:.1} m\nregions:  50% {}   90% {} ({} cells)",
        e.cell[0],
        e.cell[1],
        e.cell_p,
        ne[0],
        ne[1],
        cells(&e.region_50),
        cells(&e.region_90),
        e.region_90.len()
    ) + &position_line(e)
}

/// The answer in metres, a line (empty for a log written before it).
fn position_line(e: &plumepilot::mission::flightlog::Estimate) -> String {
    let Some(p) = &e.position else { return String::new() };
    let global = match (p.lat_deg, p.lon_deg) {
        (Some(lat), Some(lon)) => format!(" ({lat:.6}, {lon:.6})"),
        _ => String::new(),
    };
    format!(
        "\nposition: N {:.1} m E {:.1} m{global}: the source within {} m at p={:.3}; within {:.1} / {:.1} / {:.1} m at 50/90/95%; flux 90%: {}-{}",
        p.north_m,
        p.east_m,
        p.radius_m,
        p.within_radius_p,
        p.radius_50_m,
        p.radius_90_m,
        p.radius_95_m,
        p.flux_90[0],
        p.flux_90[1]
    )
}

/// Whether the position answer holds the hidden truth, for the demo's last
/// line: "the source N m off the estimate, RIGHT within R m".
pub fn position_verdict(e: &plumepilot::mission::flightlog::Estimate, t: &plumepilot::demo::Truth) -> String {
    let Some(p) = &e.position else { return "no position answer".into() };
    let off_m = (p.north_m - t.north_m).hypot(p.east_m - t.east_m);
    let verdict = if off_m <= p.radius_m { "RIGHT" } else { "WRONG" };
    format!("the source {off_m:.1} m off the estimate, {verdict} within {} m", p.radius_m)
}
