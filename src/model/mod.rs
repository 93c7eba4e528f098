//! The observation model: mean hits of the plume (paper Eq. 1) and the
//! capped-Poisson hit kernel derived from it.
//!
//! Pure code: no I/O. Conventions follow `shared/spec/model.md`.

pub mod field;
pub mod kernel;
pub mod plume;

pub use field::Atmosphere;
pub use kernel::HitKernel;
pub use plume::Plume;
