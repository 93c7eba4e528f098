//! The paper's figures, drawn with plotters into PNG or SVG (chosen by the
//! output file's extension).
//!
//! - [`hitmap`]: Fig. 1, mean hits on the left half of the plume and one
//!   noisy capped-Poisson sample on the right half.
//! - [`trace_plot`]: Fig. 2, one episode's path over its final posterior
//!   (flux summed out) and the entropy after each step.
//!
//! Axis `i` (downwind) points down the page, axis `j` to the right.

use crate::belief::Belief;
use crate::config::ModelConfig;
use crate::eval::sample_hits;
use crate::grid::Cell;
use crate::model::kernel::capped_poisson;
use crate::model::{HitKernel, Plume};
use crate::trace::Trace;
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::colors::colormaps::ViridisRGB;
use rand::SeedableRng;
use rand_pcg::Pcg64;
use std::path::Path;
use std::sync::Once;

/// A figure could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The output extension is neither `.png` nor `.svg`.
    #[error("unsupported image format {0:?}: use .png or .svg")]
    Format(String),
    /// Drawing or encoding failed (the backend's message).
    #[error("drawing failed: {0}")]
    Draw(String),
    /// The requested episode is not in the trace.
    #[error("episode {0} is not in the trace")]
    NoEpisode(usize),
    /// A bad argument (source outside the grid, unknown flux).
    #[error("{0}")]
    Argument(String),
    /// The model in the file cannot be built.
    #[error(transparent)]
    Kernel(#[from] crate::model::kernel::KernelError),
    /// Replaying the trace's observations failed.
    #[error(transparent)]
    Belief(#[from] crate::belief::BeliefError),
}

fn draw_err(e: impl std::fmt::Display) -> PlotError {
    PlotError::Draw(e.to_string())
}

static FONT: Once = Once::new();

fn ensure_font() {
    FONT.call_once(|| {
        // The embedded DejaVu Sans always parses; failure would only lose labels.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular());
    });
}

/// A figure that can be drawn on any plotters backend.
trait Figure {
    fn draw<DB: DrawingBackend>(&self, root: DrawingArea<DB, Shift>) -> Result<(), PlotError>;
}

/// A chart of the `n` x `n` grid, `i` (downwind) down the page and `j`
/// across, axes labelled, no mesh.
fn grid_chart<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    caption: &str,
    n: f64,
) -> Result<ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>, PlotError> {
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(40)
        .build_cartesian_2d(0f64..n, n..0f64)
        .map_err(draw_err)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("j (crosswind cells)")
        .y_desc("i (downwind cells)")
        .draw()
        .map_err(draw_err)?;
    Ok(chart)
}

/// Renders `fig` into `out`, PNG or SVG by extension, `size` pixels.
fn render(out: &Path, size: (u32, u32), fig: &impl Figure) -> Result<(), PlotError> {
    ensure_font();
    let ext = out.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    match ext.as_str() {
        "png" => {
            let root = BitMapBackend::new(out, size).into_drawing_area();
            root.fill(&WHITE).map_err(draw_err)?;
            fig.draw(root.clone())?;
            root.present().map_err(draw_err)
        }
        "svg" => {
            let root = SVGBackend::new(out, size).into_drawing_area();
            root.fill(&WHITE).map_err(draw_err)?;
            fig.draw(root.clone())?;
            root.present().map_err(draw_err)
        }
        other => Err(PlotError::Format(other.to_string())),
    }
}

/// The hit-map figure's inputs.
#[derive(Debug, Clone)]
pub struct HitmapSpec {
    /// The model.
    pub model: ModelConfig,
    /// Source cell.
    pub source: Cell,
    /// Index of the source's flux in the flux list.
    pub flux_index: usize,
    /// Pixels per cell side.
    pub upsample: usize,
    /// Seed of the noisy half.
    pub seed: u64,
}

/// Draws Fig. 1: mean hits (left of the source's column) and one sample of
/// capped-Poisson hits (right), on a common colour scale up to the flux's cap.
pub fn hitmap(spec: &HitmapSpec, out: &Path) -> Result<(), PlotError> {
    let cfg = &spec.model;
    let n = cfg.grid_size;
    if spec.source.i >= n || spec.source.j >= n {
        return Err(PlotError::Argument(format!(
            "source ({}, {}) is outside the {n}×{n} grid",
            spec.source.i, spec.source.j
        )));
    }
    let phi = *cfg.fluxes.get(spec.flux_index).ok_or_else(|| {
        PlotError::Argument(format!("flux index {} is not in the flux list", spec.flux_index))
    })?;
    let kernel = HitKernel::new(cfg)?;
    let cap = kernel.caps()[spec.flux_index] as usize;
    let plume = Plume::new(cfg);
    let up = spec.upsample.max(1);
    let px = n * up;
    let mut rng = Pcg64::seed_from_u64(spec.seed);
    let mut dist = vec![0.0; cap + 1];
    let split = spec.source.j as f64 + 0.5;
    // Value per pixel: mean hits left of the split, a sample right of it.
    let mut values = vec![0.0; px * px];
    for y in 0..px {
        for x in 0..px {
            let ci = (y as f64 + 0.5) / up as f64;
            let cj = (x as f64 + 0.5) / up as f64;
            let di = ci - (spec.source.i as f64 + 0.5);
            let dj = cj - (spec.source.j as f64 + 0.5);
            let mu = plume.mean_hits_at_offset(phi, di, dj);
            values[y * px + x] = if cj < split {
                mu.min(cap as f64)
            } else {
                capped_poisson(mu, cap, &mut dist);
                sample_hits(&dist, &mut rng) as f64
            };
        }
    }
    let title = format!(
        "Mean hits (left) and one sample (right): source ({}, {}), flux {phi}, V={}, D={}",
        spec.source.i, spec.source.j, cfg.wind_speed, cfg.diffusivity
    );
    render(out, (760, 680), &HitmapFigure { values, px, n, up, cap, split, title })
}

struct HitmapFigure {
    values: Vec<f64>,
    px: usize,
    n: usize,
    up: usize,
    cap: usize,
    split: f64,
    title: String,
}

impl Figure for HitmapFigure {
    fn draw<DB: DrawingBackend>(&self, root: DrawingArea<DB, Shift>) -> Result<(), PlotError> {
        let HitmapFigure { values, px, n, up, cap, split, title } = self;
        let (px, n, up, cap, split) = (*px, *n, *up, *cap, *split);
        let (main, bar) = root.split_horizontally(root.dim_in_pixel().0.saturating_sub(120));
        let mut chart = grid_chart(&main, title, n as f64)?;
        let cell = 1.0 / up as f64;
        chart
            .draw_series(values.iter().enumerate().map(|(k, &v)| {
                let (y, x) = ((k / px) as f64 * cell, (k % px) as f64 * cell);
                let c = ViridisRGB::get_color_normalized(v, 0.0, cap as f64);
                Rectangle::new([(x, y), (x + cell, y + cell)], c.filled())
            }))
            .map_err(draw_err)?;
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(split, 0.0), (split, n as f64)],
                WHITE.stroke_width(2),
            )))
            .map_err(draw_err)?;
        colour_bar(&bar, 0.0, cap as f64, "hits")
    }
}

fn colour_bar<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    lo: f64,
    hi: f64,
    label: &str,
) -> Result<(), PlotError> {
    let hi = hi.max(lo + 1e-12);
    let mut chart = ChartBuilder::on(area)
        .margin_top(40)
        .margin_bottom(45)
        .margin_right(30)
        .y_label_area_size(55)
        .build_cartesian_2d(0f64..1f64, lo..hi)
        .map_err(draw_err)?;
    let steps = 100;
    let dv = (hi - lo) / steps as f64;
    chart
        .draw_series((0..steps).map(|k| {
            let v = lo + k as f64 * dv;
            let c = ViridisRGB::get_color_normalized(v + dv / 2.0, lo, hi);
            Rectangle::new([(0.0, v), (1.0, v + dv)], c.filled())
        }))
        .map_err(draw_err)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_labels(6)
        .y_label_formatter(&|v| format!("{v:.0}"))
        .label_style(("sans-serif", 13))
        .axis_desc_style(("sans-serif", 14))
        .y_desc(label)
        .draw()
        .map_err(draw_err)?;
    Ok(())
}

/// Draws Fig. 2 for one episode of a trace: the path over the final
/// posterior (left) and the entropy per step (right), on the belief the
/// trace names (the paper's for a trace from before beliefs were named).
pub fn trace_plot(trace: &Trace, episode: usize, out: &Path) -> Result<(), PlotError> {
    let kernel = match &trace.belief {
        Some((belief, cell_m)) => HitKernel::for_belief(&trace.model, belief, *cell_m)?,
        None => HitKernel::new(&trace.model)?,
    };
    trace_plot_with(trace, &kernel, episode, crate::config::StopRule::default().radius_m, out)
}

/// [`trace_plot`] with the posterior of `kernel`'s belief (a flight log's
/// own, e.g. the field belief), its 50% and 90% credible regions outlined,
/// and the position estimate for a radius of `radius_m` with the disk
/// that holds 95% of the posterior.
pub fn trace_plot_with(
    trace: &Trace,
    kernel: &HitKernel,
    episode: usize,
    radius_m: f64,
    out: &Path,
) -> Result<(), PlotError> {
    let steps = trace.episode_steps(episode);
    if steps.is_empty() {
        return Err(PlotError::NoEpisode(episode));
    }
    let n = trace.model.grid_size;
    let mut belief = Belief::uniform(kernel);
    // A fleet member's trace holds its peers' observations too: the
    // posterior is their fold in the fleet's order, (step, origin).
    let mut folded = steps.clone();
    if folded.iter().any(|s| s.origin.is_some()) {
        folded.sort_by_key(|s| (s.step, s.origin.unwrap_or(0)));
    }
    for s in &folded {
        belief.update(kernel, Cell::new(s.cell[0], s.cell[1]), s.hits)?;
    }
    let mut peers: Vec<u8> = steps.iter().filter_map(|s| s.origin).collect();
    peers.sort_unstable();
    peers.dedup();
    let peer_paths = peers
        .iter()
        .map(|&p| {
            let track = steps.iter().filter(|s| s.origin == Some(p));
            (p, track.map(|s| (s.cell[1] as f64 + 0.5, s.cell[0] as f64 + 0.5)).collect())
        })
        .collect();
    let steps: Vec<&&crate::eval::StepRecord> = steps.iter().filter(|s| s.origin.is_none()).collect();
    let answer = crate::stop::Answer::of(&belief, kernel, radius_m);
    let radius_95 = crate::locate::PositionMass::of(&belief, kernel).radii(answer.position_ij, &[0.95])[0];
    let position = (answer.position_ij, radius_95, kernel.cell_m());
    let post = belief.marginal_cell();
    let pmax = post.iter().copied().fold(0.0, f64::max);
    let map = belief.map();
    let truth = trace.episode_truth(episode);
    let path: Vec<(f64, f64)> =
        steps.iter().map(|s| (s.cell[1] as f64 + 0.5, s.cell[0] as f64 + 0.5)).collect();
    let entropy: Vec<(f64, f64)> = steps.iter().map(|s| (s.step as f64, s.entropy)).collect();
    let hmax = (kernel.n_hypotheses() as f64).ln();
    let last_step = steps.last().map_or(1, |s| s.step.max(1)) as f64;
    let regions = [answer.region_50, answer.region_90];
    let fig = TraceFigure {
        episode,
        n,
        post,
        pmax,
        map,
        truth,
        path,
        peer_paths,
        entropy,
        hmax,
        last_step,
        regions,
        position,
    };
    render(out, (1200, 560), &fig)
}

struct TraceFigure {
    episode: usize,
    n: usize,
    post: Vec<f64>,
    pmax: f64,
    map: crate::belief::Hypothesis,
    truth: Option<([usize; 2], usize)>,
    path: Vec<(f64, f64)>,
    /// A fleet's other members' paths, by system id.
    peer_paths: Vec<(u8, Vec<(f64, f64)>)>,
    entropy: Vec<(f64, f64)>,
    hmax: f64,
    last_step: f64,
    /// The 50% and 90% credible regions.
    regions: [Vec<[usize; 2]>; 2],
    /// The position estimate `[i, j]` (cells), the radius holding 95%
    /// (cells) and the cell's side (m).
    position: ([f64; 2], f64, f64),
}

impl Figure for TraceFigure {
    fn draw<DB: DrawingBackend>(&self, root: DrawingArea<DB, Shift>) -> Result<(), PlotError> {
        let TraceFigure {
            episode,
            n,
            post,
            pmax,
            map,
            truth,
            path,
            peer_paths,
            entropy,
            hmax,
            last_step,
            regions,
            position,
        } = self;
        let (n, pmax, hmax, last_step) = (*n, *pmax, *hmax, *last_step);
        let (left, right) = root.split_horizontally(root.dim_in_pixel().0 / 2);
        let mut chart =
            grid_chart(&left, &format!("Episode {episode}: path over final posterior"), n as f64)?;
        chart
            .draw_series(post.iter().enumerate().map(|(k, &q)| {
                let (i, j) = ((k / n) as f64, (k % n) as f64);
                let c = ViridisRGB::get_color_normalized(q, 0.0, pmax.max(1e-12));
                Rectangle::new([(j, i), (j + 1.0, i + 1.0)], c.filled())
            }))
            .map_err(draw_err)?;
        for (cells, (width, label)) in regions.iter().zip([(3, "50% region"), (1, "90% region")]) {
            let outline = move |c: &[usize; 2]| {
                let (i, j) = (c[0] as f64, c[1] as f64);
                Rectangle::new([(j + 0.04, i + 0.04), (j + 0.96, i + 0.96)], WHITE.stroke_width(width))
            };
            chart
                .draw_series(cells.iter().map(outline))
                .map_err(draw_err)?
                .label(format!("{label} ({} cells)", cells.len()))
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 14, y + 5)], BLACK.stroke_width(width))
                });
        }
        chart
            .draw_series(LineSeries::new(path.clone(), RED.stroke_width(3)))
            .map_err(draw_err)?
            .label("path")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], RED.stroke_width(3)));
        if let Some(&start) = path.first() {
            chart.draw_series(std::iter::once(Circle::new(start, 6, RED.filled()))).map_err(draw_err)?;
        }
        for (k, (sysid, track)) in peer_paths.iter().enumerate() {
            let colour = [CYAN, YELLOW, GREEN, BLUE][k % 4];
            chart
                .draw_series(LineSeries::new(track.clone(), colour.stroke_width(2)))
                .map_err(draw_err)?
                .label(format!("drone {sysid}"))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], colour.stroke_width(2)));
            if let Some(&start) = track.first() {
                chart
                    .draw_series(std::iter::once(Circle::new(start, 5, colour.filled())))
                    .map_err(draw_err)?;
            }
        }
        if let Some(([ti, tj], _)) = *truth {
            chart
                .draw_series(std::iter::once(Cross::new(
                    (tj as f64 + 0.5, ti as f64 + 0.5),
                    8,
                    WHITE.stroke_width(3),
                )))
                .map_err(draw_err)?
                .label("true source")
                .legend(|(x, y)| Cross::new((x + 7, y), 5, BLACK.stroke_width(2)));
        }
        chart
            .draw_series(std::iter::once(TriangleMarker::new(
                (map.j as f64 + 0.5, map.i as f64 + 0.5),
                8,
                MAGENTA.filled(),
            )))
            .map_err(draw_err)?
            .label(format!("MAP (flux {}, p={:.2})", map.flux, map.p))
            .legend(|(x, y)| TriangleMarker::new((x + 7, y), 5, MAGENTA.filled()));
        let ([pi, pj], r95, cell_m) = *position;
        let disk: Vec<(f64, f64)> = (0..=72)
            .map(|k| {
                let a = k as f64 * std::f64::consts::TAU / 72.0;
                (pj + 0.5 + r95 * a.cos(), pi + 0.5 + r95 * a.sin())
            })
            .collect();
        chart
            .draw_series(LineSeries::new(disk, WHITE.stroke_width(2)))
            .map_err(draw_err)?
            .label(format!("estimate, 95% within {:.1} m", r95 * cell_m))
            .legend(|(x, y)| Circle::new((x + 7, y), 5, BLACK.stroke_width(2)));
        chart
            .draw_series(std::iter::once(Circle::new((pj + 0.5, pi + 0.5), 4, WHITE.filled())))
            .map_err(draw_err)?;
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(draw_err)?;
        let mut ent = ChartBuilder::on(&right)
            .caption("Posterior entropy", ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(45)
            .build_cartesian_2d(0f64..last_step, 0f64..hmax * 1.05)
            .map_err(draw_err)?;
        ent.configure_mesh().x_desc("step").y_desc("entropy (nats)").draw().map_err(draw_err)?;
        ent.draw_series(LineSeries::new(entropy.clone(), BLUE.stroke_width(2))).map_err(draw_err)?;
        ent.draw_series(entropy.iter().map(|&p| Circle::new(p, 3, BLUE.filled()))).map_err(draw_err)?;
        Ok(())
    }
}

/// The turbulent-plume figure's inputs.
#[derive(Debug, Clone)]
pub struct FilamentSpec {
    /// Grid cells per side.
    pub grid_size: usize,
    /// Source cell (the puffs leave its centre).
    pub source: Cell,
    /// The cell whose hits are drawn over time.
    pub sensor: Cell,
    /// The world's plume (flux, V, D, lifetime, radius, the filament's constants).
    pub plume: plumepilot_sitl::plume::PlumeConfig,
    /// Sampling intervals of the time series.
    pub intervals: usize,
    /// Seed of the puffs and the draws.
    pub seed: u64,
}

/// Draws one turbulent plume: the puffs over the grid after a spin-up, and
/// the hits per interval at `spec.sensor` in the filament plume beside the
/// mean plume's Poisson hits at the same cell.
pub fn filament_plot(spec: &FilamentSpec, out: &Path) -> Result<(), PlotError> {
    use plumepilot_sitl::filament::FilamentPlume;
    use plumepilot_sitl::plume::Plume;
    let n = spec.grid_size;
    if [spec.source.i, spec.source.j, spec.sensor.i, spec.sensor.j].iter().any(|&c| c >= n) {
        return Err(PlotError::Argument(format!("source and sensor must lie inside the {n}×{n} grid")));
    }
    // Wind from the west: +i (downwind) is east, +j (right of downwind) south.
    let cfg = plumepilot_sitl::plume::PlumeConfig {
        wind_from_deg: 270.0,
        wind_offset_deg: 0.0,
        source_north_m: 0.0,
        source_east_m: 0.0,
        ..spec.plume.clone()
    };
    let mut plume = FilamentPlume::new(&cfg, cfg.filament, spec.seed);
    let dt = 0.05;
    for _ in 0..(60.0 / dt) as usize {
        plume.step(dt);
    }
    // Grid coordinates of a point (north, east) cells from the source.
    let (si, sj) = (spec.source.i as f64 + 0.5, spec.source.j as f64 + 0.5);
    let puffs: Vec<((f64, f64), f64)> =
        plume.puff_shapes().into_iter().map(|(x, sd)| ((sj - x[0], si + x[1]), sd)).collect();
    let at = [-(spec.sensor.j as f64 - spec.source.j as f64), spec.sensor.i as f64 - spec.source.i as f64];
    let draws = Plume::new(plumepilot_sitl::plume::PlumeConfig { cap: Some(1000), ..cfg.clone() });
    let mean_mu = draws.mean_hits(at[0] * cfg.cell_m, at[1] * cfg.cell_m);
    let mut rng = Pcg64::seed_from_u64(spec.seed ^ 0x5EED);
    let (mut turbulent, mut mean) = (Vec::new(), Vec::new());
    for t in 0..spec.intervals {
        let mut mu = 0.0;
        for _ in 0..(1.0 / dt) as usize {
            plume.step(dt);
            mu += plume.rate(at) * dt;
        }
        turbulent.push((t as f64, f64::from(draws.sample(mu, &mut rng))));
        mean.push((t as f64, f64::from(draws.sample(mean_mu, &mut rng))));
    }
    let fig = FilamentFigure { n, puffs, source: (sj, si), sensor: spec.sensor, turbulent, mean, mean_mu };
    render(out, (1200, 560), &fig)
}

struct FilamentFigure {
    n: usize,
    /// (j, i) grid coordinates and standard deviation (cells) of each puff.
    puffs: Vec<((f64, f64), f64)>,
    source: (f64, f64),
    sensor: Cell,
    turbulent: Vec<(f64, f64)>,
    mean: Vec<(f64, f64)>,
    mean_mu: f64,
}

impl Figure for FilamentFigure {
    fn draw<DB: DrawingBackend>(&self, root: DrawingArea<DB, Shift>) -> Result<(), PlotError> {
        let n = self.n as f64;
        let (left, right) = root.split_horizontally(560);
        let mut chart = grid_chart(&left, &format!("Filament plume: {} puffs", self.puffs.len()), n)?;
        let px_per_cell = f64::from(chart.plotting_area().dim_in_pixel().0) / n;
        chart
            .draw_series(
                self.puffs.iter().filter(|((j, i), _)| (0.0..n).contains(j) && (0.0..n).contains(i)).map(
                    |&(p, sd)| Circle::new(p, (sd * px_per_cell).max(1.5) as i32, BLUE.mix(0.25).filled()),
                ),
            )
            .map_err(draw_err)?;
        let s = self.sensor;
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(s.j as f64, s.i as f64), (s.j as f64 + 1.0, s.i as f64 + 1.0)],
                RED.stroke_width(2),
            )))
            .map_err(draw_err)?;
        chart
            .draw_series(std::iter::once(Cross::new(self.source, 8, BLACK.stroke_width(3))))
            .map_err(draw_err)?;
        let top = self.turbulent.iter().chain(&self.mean).map(|p| p.1).fold(1.0, f64::max);
        let last = self.turbulent.len() as f64;
        let mut series = ChartBuilder::on(&right)
            .caption(
                format!("Hits per interval at cell ({}, {}) (Eq. 1 mean {:.2})", s.i, s.j, self.mean_mu),
                ("sans-serif", 16),
            )
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(40)
            .build_cartesian_2d(0f64..last, 0f64..top * 1.1)
            .map_err(draw_err)?;
        series.configure_mesh().x_desc("sampling interval").y_desc("hits").draw().map_err(draw_err)?;
        series
            .draw_series(LineSeries::new(self.mean.clone(), GREEN.mix(0.8).stroke_width(2)))
            .map_err(draw_err)?
            .label("mean plume (Poisson)")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], GREEN.stroke_width(2)));
        series
            .draw_series(LineSeries::new(self.turbulent.clone(), BLUE.stroke_width(2)))
            .map_err(draw_err)?
            .label("filament plume")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], BLUE.stroke_width(2)));
        series
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(draw_err)?;
        Ok(())
    }
}
