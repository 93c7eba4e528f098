//! Foreign plume worlds: a concentration field sampled in space and time,
//! read from a NumPy `.npz` file that another simulator (a CFD run, a puff
//! model, a wind-tunnel recording) wrote.
//!
//! The file's arrays (docs/sitl.md, "A plume field file"):
//!
//! - `concentration`: float32 `[T, A, B]`, ppm above the clean air;
//!   frame `t` holds the air at time `t / sample_hz` seconds, and
//!   `concentration[t, a, b]` is at `origin_m + (a, b) * spacing_m`.
//! - `sample_hz`: frames a second (a scalar).
//! - `origin_m`: `[2]`, metres; `spacing_m`: a scalar or `[2]`, metres.
//! - `source_m`: `[2]`, metres, the true source (for scoring).
//! - optionally `wind_m_s`: `[T, 2]`, the wind at each frame, m/s.
//! - optionally `rate`: the source's flux in the belief's flux units, if
//!   the simulator knows it (scored only when present).
//!
//! Positions are in the survey grid's frame: metres along the grid's `+i`
//! axis (downwind of the survey's wind direction) and along its `+j` axis
//! (90° clockwise from `+i`), from the centre of grid cell `(0, 0)`.
//! Between samples the field is interpolated linearly in space and time;
//! past the last frame it starts again at the first (the record loops);
//! outside the sampled area it holds its edge value (a survey's area must
//! lie inside: [`PlumeField::check_covers`]).

use ndarray::{Array3, ArrayD};
use ndarray_npy::NpzReader;
use std::path::{Path, PathBuf};

/// Why a field file was refused.
#[derive(Debug, thiserror::Error)]
pub enum FieldError {
    /// The file could not be opened or is not an `.npz` archive.
    #[error("cannot read the plume file {path}: {reason}")]
    Read {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// An array is missing, of the wrong type or shape, or out of range.
    #[error("plume file {path}: `{array}` {reason}")]
    Array {
        /// The file.
        path: PathBuf,
        /// The array's name.
        array: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// The sampled area does not cover the survey.
    #[error(
        "plume file {path} covers {covered} m of the grid frame, the survey needs {needed} m: \
         sample a larger area or move `origin_m`"
    )]
    Coverage {
        /// The file.
        path: PathBuf,
        /// The sampled extent, as text.
        covered: String,
        /// The survey's extent, as text.
        needed: String,
    },
}

/// A loaded, checked plume field.
#[derive(Clone)]
pub struct PlumeField {
    path: PathBuf,
    /// `[T, A, B]`, ppm, negatives clipped to 0.
    concentration: Array3<f32>,
    sample_hz: f64,
    origin_m: [f64; 2],
    spacing_m: [f64; 2],
    wind_m_s: Option<Vec<[f64; 2]>>,
    /// The mean of `wind_m_s`'s speeds, m/s.
    mean_wind_m_s: Option<f64>,
    source_m: [f64; 2],
    rate: Option<f64>,
}

impl std::fmt::Debug for PlumeField {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PlumeField")
            .field("path", &self.path)
            .field("shape", &self.concentration.shape())
            .field("sample_hz", &self.sample_hz)
            .field("origin_m", &self.origin_m)
            .field("spacing_m", &self.spacing_m)
            .field("source_m", &self.source_m)
            .finish_non_exhaustive()
    }
}

impl PartialEq for PlumeField {
    fn eq(&self, other: &Self) -> bool {
        self.path == other.path && self.concentration.shape() == other.concentration.shape()
    }
}

/// An array's shape and its values as f64.
type Floats = (Vec<usize>, Vec<f64>);

/// Reads array `name` as f64 values of any float dtype, with its shape.
fn floats(
    npz: &mut NpzReader<std::fs::File>,
    names: &[String],
    path: &Path,
    name: &'static str,
) -> Result<Option<Floats>, FieldError> {
    if !names.iter().any(|n| n == name) {
        return Ok(None);
    }
    let as_f64: Result<ArrayD<f64>, _> = npz.by_name(name);
    let array = match as_f64 {
        Ok(a) => a,
        Err(_) => {
            let a: ArrayD<f32> = npz.by_name(name).map_err(|e| FieldError::Array {
                path: path.to_path_buf(),
                array: name,
                reason: format!("must be float32 or float64 ({e})"),
            })?;
            a.mapv(f64::from)
        }
    };
    let shape = array.shape().to_vec();
    Ok(Some((shape, array.iter().copied().collect())))
}

fn read_error(path: &Path, e: impl std::fmt::Display) -> FieldError {
    FieldError::Read { path: path.to_path_buf(), reason: e.to_string() }
}

impl PlumeField {
    /// Loads and checks the field file at `path`.
    pub fn load(path: &Path) -> Result<PlumeField, FieldError> {
        let file = std::fs::File::open(path).map_err(|e| read_error(path, e))?;
        let mut npz =
            NpzReader::new(file).map_err(|e| read_error(path, format!("not an .npz archive ({e})")))?;
        let bad = |array: &'static str, reason: String| FieldError::Array {
            path: path.to_path_buf(),
            array,
            reason,
        };
        let names = npz.names().map_err(|e| read_error(path, e))?;
        if !names.iter().any(|n| n == "concentration") {
            return Err(bad("concentration", format!("is missing (the file holds {names:?})")));
        }
        let c: ArrayD<f32> = npz.by_name("concentration").map_err(|e| {
            bad(
                "concentration",
                format!("must be float32 [T, A, B] ({e}); write it with .astype(np.float32)"),
            )
        })?;
        if c.ndim() != 3 {
            return Err(bad("concentration", format!("has shape {:?}, must be [T, A, B]", c.shape())));
        }
        let shape = [c.shape()[0], c.shape()[1], c.shape()[2]];
        if shape[0] < 1 || shape[1] < 2 || shape[2] < 2 {
            return Err(bad(
                "concentration",
                format!("has shape {shape:?}: at least one frame of 2 x 2 points"),
            ));
        }
        if let Some(x) = c.iter().find(|x| !x.is_finite()) {
            return Err(bad("concentration", format!("holds {x}: every value must be finite")));
        }
        let concentration = c
            .into_dimensionality::<ndarray::Ix3>()
            .map_err(|e| bad("concentration", e.to_string()))?
            .mapv(|x| x.max(0.0));
        let mut scalar = |name: &'static str, lengths: &[usize]| -> Result<Option<Vec<f64>>, FieldError> {
            let Some((sh, values)) = floats(&mut npz, &names, path, name)? else { return Ok(None) };
            if !lengths.contains(&values.len()) || sh.len() > 1 {
                return Err(bad(name, format!("has shape {sh:?}, must hold {lengths:?} values")));
            }
            if let Some(x) = values.iter().find(|x| !x.is_finite()) {
                return Err(bad(name, format!("holds {x}: must be finite")));
            }
            Ok(Some(values))
        };
        let required =
            |v: Option<Vec<f64>>, name: &'static str| v.ok_or_else(|| bad(name, "is missing".into()));
        let sample_hz = required(scalar("sample_hz", &[1])?, "sample_hz")?[0];
        let origin = required(scalar("origin_m", &[2])?, "origin_m")?;
        let spacing = required(scalar("spacing_m", &[1, 2])?, "spacing_m")?;
        let source = required(scalar("source_m", &[2])?, "source_m")?;
        let rate = scalar("rate", &[1])?.map(|v| v[0]);
        if sample_hz <= 0.0 {
            return Err(bad("sample_hz", format!("is {sample_hz}: must be above 0")));
        }
        let spacing_m = [spacing[0], *spacing.last().unwrap_or(&spacing[0])];
        if spacing_m.iter().any(|&s| s <= 0.0) {
            return Err(bad("spacing_m", format!("is {spacing:?}: must be above 0")));
        }
        if let Some(r) = rate.filter(|&r| r <= 0.0) {
            return Err(bad("rate", format!("is {r}: must be above 0")));
        }
        let wind_m_s = match floats(&mut npz, &names, path, "wind_m_s")? {
            None => None,
            Some((sh, v)) if sh == [shape[0], 2] && v.iter().all(|x| x.is_finite()) => {
                Some(v.chunks_exact(2).map(|w| [w[0], w[1]]).collect())
            }
            Some((sh, _)) => {
                return Err(bad(
                    "wind_m_s",
                    format!("has shape {sh:?} or a non-finite value, must be [{}, 2]", shape[0]),
                ));
            }
        };
        Ok(PlumeField {
            path: path.to_path_buf(),
            concentration,
            sample_hz,
            origin_m: [origin[0], origin[1]],
            spacing_m,
            mean_wind_m_s: wind_m_s.as_ref().map(|w: &Vec<[f64; 2]>| {
                w.iter().map(|v| v[0].hypot(v[1])).sum::<f64>() / w.len().max(1) as f64
            }),
            wind_m_s,
            source_m: [source[0], source[1]],
            rate,
        })
    }

    /// The file it came from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The true source, metres in the grid frame.
    pub fn source_m(&self) -> [f64; 2] {
        self.source_m
    }

    /// The source's flux in the belief's units, if the file gives it.
    pub fn rate(&self) -> Option<f64> {
        self.rate
    }

    /// Frames, seconds of record (before it loops).
    pub fn duration_s(&self) -> f64 {
        self.concentration.shape()[0] as f64 / self.sample_hz
    }

    /// The sampled extent per axis, metres in the grid frame.
    pub fn extent_m(&self) -> [[f64; 2]; 2] {
        let s = self.concentration.shape();
        [
            [self.origin_m[0], self.origin_m[0] + (s[1] - 1) as f64 * self.spacing_m[0]],
            [self.origin_m[1], self.origin_m[1] + (s[2] - 1) as f64 * self.spacing_m[1]],
        ]
    }

    /// Refuses a field that does not cover the squares of a survey grid of
    /// `grid_size` cells a side, each `cell_m` metres (cell `(0, 0)`'s
    /// centre at the frame's origin).
    pub fn check_covers_grid(&self, grid_size: usize, cell_m: f64) -> Result<(), FieldError> {
        let (near, far) = (-0.5 * cell_m, (grid_size as f64 - 0.5) * cell_m);
        self.check_covers([[near, far], [near, far]])
    }

    /// Refuses a field that does not cover `needed_m` (per axis, metres in
    /// the grid frame).
    pub fn check_covers(&self, needed_m: [[f64; 2]; 2]) -> Result<(), FieldError> {
        let have = self.extent_m();
        let inside =
            (0..2).all(|k| have[k][0] <= needed_m[k][0] + 1e-6 && have[k][1] >= needed_m[k][1] - 1e-6);
        if inside {
            return Ok(());
        }
        let text =
            |e: [[f64; 2]; 2]| format!("a {:.1}..{:.1}, b {:.1}..{:.1}", e[0][0], e[0][1], e[1][0], e[1][1]);
        Err(FieldError::Coverage { path: self.path.clone(), covered: text(have), needed: text(needed_m) })
    }

    /// The frame pair and weight of time `t_s` (the record loops).
    fn frames(&self, t_s: f64) -> (usize, usize, f64) {
        let n = self.concentration.shape()[0];
        let x = (t_s * self.sample_hz).rem_euclid(n as f64);
        let k = (x.floor() as usize).min(n - 1);
        (k, (k + 1) % n, x - k as f64)
    }

    /// The concentration at `(a_m, b_m)` in the grid frame at time `t_s`,
    /// ppm: bilinear in space, linear in time.
    pub fn ppm_at(&self, a_m: f64, b_m: f64, t_s: f64) -> f64 {
        let s = self.concentration.shape();
        let axis = |x: f64, k: usize| {
            let f = ((x - self.origin_m[k]) / self.spacing_m[k]).clamp(0.0, (s[k + 1] - 1) as f64);
            let lo = (f.floor() as usize).min(s[k + 1] - 2);
            (lo, f - lo as f64)
        };
        let ((ia, wa), (ib, wb)) = (axis(a_m, 0), axis(b_m, 1));
        let (k0, k1, wt) = self.frames(t_s);
        let at = |k: usize| {
            let c = |a: usize, b: usize| f64::from(self.concentration[[k, a, b]]);
            (1.0 - wa) * ((1.0 - wb) * c(ia, ib) + wb * c(ia, ib + 1))
                + wa * ((1.0 - wb) * c(ia + 1, ib) + wb * c(ia + 1, ib + 1))
        };
        (1.0 - wt) * at(k0) + wt * at(k1)
    }

    /// The wind at time `t_s`, m/s along the grid's `+i` and `+j` axes, if
    /// the file gives it.
    pub fn wind_at(&self, t_s: f64) -> Option<[f64; 2]> {
        let w = self.wind_m_s.as_ref()?;
        let (k0, k1, wt) = self.frames(t_s);
        Some([(1.0 - wt) * w[k0][0] + wt * w[k1][0], (1.0 - wt) * w[k0][1] + wt * w[k1][1]])
    }

    /// The mean wind speed over the record, m/s (`None` without `wind_m_s`).
    pub fn mean_wind_speed_m_s(&self) -> Option<f64> {
        self.mean_wind_m_s
    }
}

/// Writes a field file (tests and tools): `concentration` `[T, A, B]` and
/// the scalars, in the layout [`PlumeField::load`] reads.
pub fn write_npz(
    path: &Path,
    concentration: &Array3<f32>,
    sample_hz: f64,
    origin_m: [f64; 2],
    spacing_m: f64,
    source_m: [f64; 2],
) -> Result<(), FieldError> {
    let file = std::fs::File::create(path).map_err(|e| read_error(path, e))?;
    let mut npz = ndarray_npy::NpzWriter::new_compressed(file);
    let err = |e: ndarray_npy::WriteNpzError| read_error(path, e);
    npz.add_array("concentration", concentration).map_err(err)?;
    npz.add_array("sample_hz", &ndarray::arr0(sample_hz)).map_err(err)?;
    npz.add_array("origin_m", &ndarray::arr1(&origin_m)).map_err(err)?;
    npz.add_array("spacing_m", &ndarray::arr0(spacing_m)).map_err(err)?;
    npz.add_array("source_m", &ndarray::arr1(&source_m)).map_err(err)?;
    npz.finish().map_err(err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use ndarray::Array3;

    /// Two frames of 3 x 4 points: frame 0 is `a + 10 b`, frame 1 twice that.
    fn field() -> Array3<f32> {
        Array3::from_shape_fn((2, 3, 4), |(t, a, b)| ((a + 10 * b) * (t + 1)) as f32)
    }

    fn written(c: &Array3<f32>) -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.npz");
        write_npz(&path, c, 1.0, [-5.0, 0.0], 5.0, [1.0, 2.0]).unwrap();
        (dir, path)
    }

    #[test]
    fn reads_interpolates_and_loops() {
        let (_dir, path) = written(&field());
        let f = PlumeField::load(&path).unwrap();
        assert_eq!((f.source_m(), f.rate(), f.duration_s()), ([1.0, 2.0], None, 2.0));
        assert_eq!(f.extent_m(), [[-5.0, 5.0], [0.0, 15.0]]);
        // Grid points: a = -5 + 5 ia, b = 5 ib.
        assert_eq!(f.ppm_at(0.0, 5.0, 0.0), 11.0);
        assert!((f.ppm_at(-2.5, 7.5, 0.0) - 15.5).abs() < 1e-9, "bilinear");
        assert!((f.ppm_at(0.0, 5.0, 0.5) - 16.5).abs() < 1e-9, "linear in time");
        assert!((f.ppm_at(0.0, 5.0, 1.5) - 16.5).abs() < 1e-9, "from the last frame back to the first");
        assert_eq!(f.ppm_at(0.0, 5.0, 2.0), 11.0, "the record loops");
        assert_eq!(f.ppm_at(-50.0, 100.0, 0.0), f.ppm_at(-5.0, 15.0, 0.0), "the edge holds outside");
        assert!(f.check_covers([[-5.0, 5.0], [0.0, 15.0]]).is_ok());
        let e = f.check_covers([[-5.0, 105.0], [0.0, 15.0]]).unwrap_err().to_string();
        assert!(e.contains("covers") && e.contains("105.0"), "{e}");
    }

    #[test]
    fn malformed_files_are_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let save =
            |name: &str, arrays: &[(&str, ndarray::ArrayD<f64>)], conc: Option<ndarray::ArrayD<f32>>| {
                let path = dir.path().join(name);
                let mut npz = ndarray_npy::NpzWriter::new(std::fs::File::create(&path).unwrap());
                if let Some(c) = conc {
                    npz.add_array("concentration", &c).unwrap();
                }
                for (n, a) in arrays {
                    npz.add_array(*n, a).unwrap();
                }
                npz.finish().unwrap();
                PlumeField::load(&path).unwrap_err().to_string()
            };
        let scalar = |x: f64| ndarray::arr0(x).into_dyn();
        let pair = |x: f64, y: f64| ndarray::arr1(&[x, y]).into_dyn();
        let good = || {
            vec![
                ("sample_hz", scalar(1.0)),
                ("origin_m", pair(0.0, 0.0)),
                ("spacing_m", scalar(1.0)),
                ("source_m", pair(1.0, 1.0)),
            ]
        };
        let c3 = || Some(field().into_dyn());
        let e = save("missing.npz", &good(), None);
        assert!(e.contains("`concentration` is missing"), "{e}");
        let as_f64 = [("concentration", field().mapv(f64::from).into_dyn())];
        let e = save("f64.npz", &[good(), as_f64.to_vec()].concat(), None);
        assert!(e.contains("`concentration` must be float32"), "{e}");
        let e = save("flat.npz", &good(), Some(ndarray::Array2::<f32>::zeros((3, 4)).into_dyn()));
        assert!(e.contains("must be [T, A, B]"), "{e}");
        let mut nan = field();
        nan[[1, 2, 3]] = f32::NAN;
        let e = save("nan.npz", &good(), Some(nan.into_dyn()));
        assert!(e.contains("must be finite"), "{e}");
        let e = save("hz.npz", &[good()[1..].to_vec(), vec![("sample_hz", scalar(0.0))]].concat(), c3());
        assert!(e.contains("`sample_hz` is 0"), "{e}");
        let e = save("nosource.npz", &good()[..3], c3());
        assert!(e.contains("`source_m` is missing"), "{e}");
        let wind = ("wind_m_s", ndarray::Array2::<f64>::zeros((3, 2)).into_dyn());
        let e = save("wind.npz", &[good(), vec![wind]].concat(), c3());
        assert!(e.contains("`wind_m_s` has shape [3, 2]") && e.contains("[2, 2]"), "{e}");
        std::fs::write(dir.path().join("text.npz"), "not a zip").unwrap();
        let e = PlumeField::load(&dir.path().join("text.npz")).unwrap_err().to_string();
        assert!(e.contains("not an .npz archive"), "{e}");
    }

    #[test]
    fn the_shipped_example_covers_the_default_survey() {
        let path = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/fields/meander.npz"));
        let f = PlumeField::load(path).unwrap();
        // The default grid: 11 cells of 10 m, their squares from -5 to 105 m.
        f.check_covers([[-5.0, 105.0], [-5.0, 105.0]]).unwrap();
        assert_eq!(f.source_m(), [27.0, 63.0]);
        assert!(f.wind_at(0.0).is_some_and(|w| w[0] > 0.0), "the wind blows along +i");
        // Gas downwind of the source, none upwind.
        let mean = |a: f64, b: f64| (0..200).map(|t| f.ppm_at(a, b, f64::from(t))).sum::<f64>() / 200.0;
        assert!(mean(45.0, 63.0) > 0.5 && mean(5.0, 63.0) < 1e-3, "{} {}", mean(45.0, 63.0), mean(5.0, 63.0));
    }
}
