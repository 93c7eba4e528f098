//! The live map: after each update the position posterior goes to the
//! ground station as a few MAVLink TUNNEL (385) frames with the private
//! `payload_type` [`PAYLOAD_TYPE`], which routers forward like any
//! broadcast message (docs/telemetry.md, "The live map").
//!
//! One update is the marginal over the grid's cells, quantised to a byte
//! per cell on a log scale, with the position estimate, its 95% radius and
//! the drone's cell; it is cut into chunks of [`CELLS_PER_CHUNK`] cells,
//! each chunk a frame that carries the whole header, so a monitor can
//! draw an update once every chunk of its sequence number arrived. A
//! budget in bytes a second (`link.map_bytes_per_s`) thins the updates of
//! a large grid; the last one of a survey always goes.
//!
//! Payload layout (little-endian):
//!
//! | bytes | field |
//! |---|---|
//! | 0 | version, 1 |
//! | 1 | update sequence number (wraps) |
//! | 2, 3 | chunk index, chunk count |
//! | 4 | grid cells a side `n` |
//! | 5 | flags: bit 0 the survey ended |
//! | 6-7 | observation step, u16 |
//! | 8, 9 | the drone's cell `i`, `j` |
//! | 10 | the observation's hits |
//! | 11 | reserved, 0 |
//! | 12-13, 14-15 | the estimate `i`, `j`, cells × 100, u16 |
//! | 16-17 | the 95% radius around it, cells × 100, u16 |
//! | 18-19 | the cell side, centimetres, u16 |
//! | 20-23 | the largest cell probability `pmax`, f32 |
//! | 24.. | cells `k = chunk × 104 ..`, row-major (`k = i n + j`), a byte each |
//!
//! A cell byte `q` is `p = 0` for `q = 0`, else
//! `p = pmax · 10^(4 (q - 1) / 254 - 4)` (four decades below `pmax`).

/// TUNNEL `payload_type` of the live map (private range; the fleet's is 0x8050).
pub const PAYLOAD_TYPE: u16 = 0x8051;
/// The layout's version.
pub const VERSION: u8 = 1;
/// Header bytes of every chunk.
pub const HEADER_BYTES: usize = 24;
/// Cells a chunk carries (128-byte TUNNEL payload less the header).
pub const CELLS_PER_CHUNK: usize = 104;
/// Decades below the largest cell the bytes resolve.
const DECADES: f64 = 4.0;
/// MAVLink 2 framing around a TUNNEL payload: header, TUNNEL's fixed
/// fields, CRC (unsigned).
const FRAME_OVERHEAD: usize = 10 + 5 + 2;

/// What one update shows.
#[derive(Debug, Clone, PartialEq)]
pub struct MapUpdate {
    /// Observation step.
    pub step: u32,
    /// Cells a side.
    pub n: usize,
    /// Probability of each cell, row-major `[i * n + j]`.
    pub cells: Vec<f64>,
    /// The drone's cell `[i, j]`.
    pub drone: [usize; 2],
    /// The observation's hits.
    pub hits: u32,
    /// The position estimate `[i, j]`, cells.
    pub estimate_ij: [f64; 2],
    /// The radius around it holding 95% of the posterior, cells.
    pub radius_95_cells: f64,
    /// Cell side, metres.
    pub cell_m: f64,
    /// The survey ended with this update.
    pub ended: bool,
}

/// A cell's byte (see the module's table).
pub fn quantise(p: f64, pmax: f64) -> u8 {
    if !(p > 0.0 && pmax > 0.0) {
        return 0;
    }
    let x = (p / pmax).log10() + DECADES;
    if x < 0.0 { 0 } else { (1.0 + 254.0 * (x / DECADES).min(1.0)).round() as u8 }
}

/// A byte's probability (see the module's table).
pub fn dequantise(q: u8, pmax: f64) -> f64 {
    if q == 0 { 0.0 } else { pmax * 10f64.powf(DECADES * (f64::from(q) - 1.0) / 254.0 - DECADES) }
}

/// The radius around `at` (cells) holding 95% of `cells`' mass, each cell's
/// mass spread over a 4 × 4 lattice of its square; cells, to 0.05. A
/// binned, sort-free cousin of [`crate::locate::PositionMass::radii`] (the
/// end answer's exact radius): cheap enough for a 41 x 41 map at every
/// update.
pub fn radius_95_cells(cells: &[f64], n: usize, at: [f64; 2]) -> f64 {
    const PER_SIDE: usize = 4;
    const BIN: f64 = 0.05;
    let bins = ((n as f64 * std::f64::consts::SQRT_2 + 1.0) / BIN).ceil() as usize + 1;
    let mut mass = vec![0.0; bins];
    let share = 1.0 / (PER_SIDE * PER_SIDE) as f64;
    for (k, &p) in cells.iter().enumerate() {
        if p <= 0.0 {
            continue;
        }
        let (ci, cj) = ((k / n) as f64, (k % n) as f64);
        for a in 0..PER_SIDE {
            for b in 0..PER_SIDE {
                let di = ci - 0.5 + (a as f64 + 0.5) / PER_SIDE as f64 - at[0];
                let dj = cj - 0.5 + (b as f64 + 0.5) / PER_SIDE as f64 - at[1];
                let bin = ((di.hypot(dj) / BIN).ceil() as usize).min(bins - 1);
                mass[bin] += p * share;
            }
        }
    }
    let total: f64 = mass.iter().sum();
    let mut acc = 0.0;
    for (b, m) in mass.iter().enumerate() {
        acc += m;
        if acc >= 0.95 * total {
            return b as f64 * BIN;
        }
    }
    (bins - 1) as f64 * BIN
}

/// Cuts `u` into its chunks' payloads, update number `seq`.
pub fn encode(u: &MapUpdate, seq: u8) -> Vec<Vec<u8>> {
    let pmax = u.cells.iter().copied().fold(0.0, f64::max);
    let bytes: Vec<u8> = u.cells.iter().map(|&p| quantise(p, pmax)).collect();
    let chunks = bytes.len().div_ceil(CELLS_PER_CHUNK).max(1);
    let centi = |x: f64| (x * 100.0).round().clamp(0.0, f64::from(u16::MAX)) as u16;
    let small = |x: usize| x.min(255) as u8;
    (0..chunks)
        .map(|c| {
            let mut p = Vec::with_capacity(HEADER_BYTES + CELLS_PER_CHUNK);
            p.extend_from_slice(&[VERSION, seq, small(c), small(chunks), small(u.n), u8::from(u.ended)]);
            p.extend_from_slice(&(u.step.min(u32::from(u16::MAX)) as u16).to_le_bytes());
            p.extend_from_slice(&[small(u.drone[0]), small(u.drone[1]), u.hits.min(255) as u8, 0]);
            for x in [u.estimate_ij[0], u.estimate_ij[1], u.radius_95_cells, u.cell_m] {
                p.extend_from_slice(&centi(x).to_le_bytes());
            }
            p.extend_from_slice(&(pmax as f32).to_le_bytes());
            let lo = c * CELLS_PER_CHUNK;
            p.extend_from_slice(&bytes[lo..(lo + CELLS_PER_CHUNK).min(bytes.len())]);
            p
        })
        .collect()
}

/// One decoded chunk (tests, tools).
#[derive(Debug, Clone, PartialEq)]
pub struct MapChunk {
    /// Update sequence number.
    pub seq: u8,
    /// Chunk index and count.
    pub chunk: [u8; 2],
    /// The update's fields; `cells` holds only this chunk's, from
    /// `chunk[0] * CELLS_PER_CHUNK`.
    pub update: MapUpdate,
}

/// Decodes one chunk's payload; `None` for another version or a short one.
pub fn decode(p: &[u8]) -> Option<MapChunk> {
    if p.len() < HEADER_BYTES || p[0] != VERSION {
        return None;
    }
    let u16_at = |k: usize| f64::from(u16::from_le_bytes([p[k], p[k + 1]]));
    let pmax = f64::from(f32::from_le_bytes([p[20], p[21], p[22], p[23]]));
    Some(MapChunk {
        seq: p[1],
        chunk: [p[2], p[3]],
        update: MapUpdate {
            step: u16_at(6) as u32,
            n: usize::from(p[4]),
            cells: p[HEADER_BYTES..].iter().map(|&q| dequantise(q, pmax)).collect(),
            drone: [usize::from(p[8]), usize::from(p[9])],
            hits: u32::from(p[10]),
            estimate_ij: [u16_at(12) / 100.0, u16_at(14) / 100.0],
            radius_95_cells: u16_at(16) / 100.0,
            cell_m: u16_at(18) / 100.0,
            ended: p[5] & 1 == 1,
        },
    })
}

/// The sender's state: the sequence number and the byte budget.
#[derive(Debug, Clone)]
pub struct LiveMap {
    budget_bytes_per_s: f64,
    seq: u8,
    first_t_s: Option<f64>,
    sent_bytes: usize,
    /// The last update's drone cell, hits and step.
    last: Option<([usize; 2], u32, u32)>,
}

impl LiveMap {
    /// A sender allowed `budget_bytes_per_s` on average (0: no map).
    pub fn new(budget_bytes_per_s: f64) -> Self {
        LiveMap { budget_bytes_per_s, seq: 0, first_t_s: None, sent_bytes: 0, last: None }
    }

    /// Bytes on the wire of the payloads, framed (unsigned).
    pub fn wire_bytes(payloads: &[Vec<u8>]) -> usize {
        payloads.iter().map(|p| p.len() + FRAME_OVERHEAD).sum()
    }

    /// Bytes sent so far and seconds since the first update: the average
    /// rate is their ratio.
    pub fn sent(&self, t_s: f64) -> (usize, f64) {
        (self.sent_bytes, self.first_t_s.map_or(0.0, |t0| t_s - t0))
    }

    /// The drone's cell, hits and step of the last update offered.
    pub fn last(&self) -> Option<([usize; 2], u32, u32)> {
        self.last
    }

    /// The payloads of update `u` at `t_s` seconds, or none when they would
    /// take the average above the budget (the survey's end always goes).
    pub fn update(&mut self, t_s: f64, u: &MapUpdate) -> Vec<Vec<u8>> {
        self.last = Some((u.drone, u.hits, u.step));
        if self.budget_bytes_per_s <= 0.0 {
            return Vec::new();
        }
        let payloads = encode(u, self.seq);
        let size = Self::wire_bytes(&payloads);
        let t0 = *self.first_t_s.get_or_insert(t_s);
        // One update's worth of burst, then the average.
        let allowed = self.budget_bytes_per_s * (t_s - t0).max(0.0) + size as f64;
        if !u.ended && (self.sent_bytes + size) as f64 > allowed {
            return Vec::new();
        }
        self.seq = self.seq.wrapping_add(1);
        self.sent_bytes += size;
        payloads
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn update(n: usize) -> MapUpdate {
        let mut cells: Vec<f64> = (0..n * n).map(|k| 1.0 + (k % 7) as f64).collect();
        cells[3] = 0.0;
        cells[5] = 1e-9;
        let total: f64 = cells.iter().sum();
        cells.iter_mut().for_each(|c| *c /= total);
        MapUpdate {
            step: 17,
            n,
            cells,
            drone: [5, 4],
            hits: 2,
            estimate_ij: [3.25, 7.5],
            radius_95_cells: 2.35,
            cell_m: 10.0,
            ended: false,
        }
    }

    #[test]
    fn an_update_round_trips_within_the_quantisation() {
        let u = update(11);
        let chunks = encode(&u, 9);
        assert_eq!(chunks.len(), 2);
        assert!(chunks.iter().all(|c| c.len() <= 128));
        let mut cells = Vec::new();
        for c in &chunks {
            let d = decode(c).unwrap();
            assert_eq!(
                (d.seq, d.chunk[1], d.update.step, d.update.drone, d.update.hits),
                (9, 2, 17, [5, 4], 2)
            );
            assert_eq!(
                (d.update.estimate_ij, d.update.radius_95_cells, d.update.cell_m),
                ([3.25, 7.5], 2.35, 10.0)
            );
            cells.extend(d.update.cells);
        }
        assert_eq!(cells.len(), 121);
        assert_eq!((cells[3], cells[5]), (0.0, 0.0), "zero and far below pmax read zero");
        for (a, b) in u.cells.iter().zip(&cells).filter(|(a, _)| **a > 1e-6) {
            assert!((a / b - 1.0).abs() < 0.02, "{a} read as {b}");
        }
    }

    #[test]
    fn the_radius_holds_95_percent() {
        // All mass in one cell: its square's farthest lattice points from
        // its centre are (3/8) sqrt(2) = 0.53 cells off.
        let mut cells = vec![0.0; 121];
        cells[5 * 11 + 5] = 1.0;
        let r = radius_95_cells(&cells, 11, [5.0, 5.0]);
        assert!((r - 0.55).abs() < 0.051, "{r}");
        // Uniform: about the radius of a disk of 95% of the area, from the centre.
        let r = radius_95_cells(&[1.0 / 121.0; 121], 11, [5.0, 5.0]);
        assert!(r > 6.0 && r < 7.5, "{r}");
    }

    #[test]
    fn the_budget_thins_a_large_grid_and_always_sends_the_end() {
        let mut m = LiveMap::new(150.0);
        let u = update(41);
        let per = LiveMap::wire_bytes(&encode(&u, 0));
        assert!(per > 2000, "{per}");
        let sent: usize = (0..120).map(|k| m.update(5.0 * k as f64, &u).len()).filter(|&c| c > 0).count();
        let (bytes, s) = m.sent(595.0);
        assert!(bytes as f64 / s <= 150.0 + per as f64 / s, "{bytes} B in {s} s");
        assert!(sent > 10 && sent < 60, "{sent} of 120 updates");
        let end = MapUpdate { ended: true, ..u.clone() };
        assert!(!m.update(600.0, &end).is_empty());
        let mut small = LiveMap::new(150.0);
        let every = (0..120).filter(|&k| !small.update(5.0 * k as f64, &update(11)).is_empty()).count();
        assert_eq!(every, 120, "an 11 x 11 map goes every update");
        assert!(LiveMap::new(0.0).update(0.0, &update(11)).is_empty());
    }
}
