//! plumepilot: guide a drone by information gain to estimate where a gas
//! source is and how strongly it emits (source term estimation).
//!
//! The science is "Guiding drones by information gain" (van Hove, Aalstad
//! and Pirk, NLDL 2024) with every open convention pinned down in
//! `shared/spec/model.md`.
//!
//! # Layout
//! - [`config`]: the model constants, strict TOML parsing and validation.
//! - [`model`]: the plume's mean hits (paper Eq. 1) and the capped-Poisson
//!   hit kernel over agent-source offsets.
//! - [`belief`]: Bayes update, entropy, marginals, MAP, DRPS, the
//!   agent-centred tensor.
//! - [`policy`]: the [`policy::Policy`] trait; infotaxis, n-step infotaxis,
//!   space-aware infotaxis, random walk, lawnmower, stay.
//! - [`eval`]: the episode simulator and the parallel evaluator.
//! - [`plot`]: the paper's figures (hit map, episode trace).
//! - [`stop`]: the survey's answer (MAP cell, credible regions) and the
//!   stop rule that says when it is sure.
//! - [`locate`]: the belief's mass over source positions finer than a
//!   cell, the estimate and the mass within a radius of it.
//! - [`inputs`]: every inbound path as a function of bytes, for the fuzzers.
//!
//! The core (`model`, `belief`, `policy`, `eval`) has no I/O and no async
//! runtime: the evaluator, the trainer's parity tests and the flying daemon
//! run the same code.
//!
//! # Errors
//! Each module has its own error enum ([`config::ConfigError`],
//! [`model::kernel::KernelError`], [`belief::BeliefError`],
//! [`policy::PolicyError`], [`eval::EpisodeError`], [`plot::PlotError`]).
//! Nothing in the library panics on bad input; refused operations leave
//! their state unchanged.

pub mod belief;
pub mod config;
pub mod demo;
pub mod eval;
pub mod flights;
pub mod grid;
pub mod inputs;
pub mod link;
pub mod livemap;
pub mod locate;
pub mod mission;
pub mod model;
pub mod plot;
pub mod policy;
pub mod sensor;
pub mod stop;
pub mod telemetry;
pub mod trace;
pub mod valuenet;
pub mod vehicle;

pub use belief::Belief;
pub use config::ModelConfig;
pub use grid::{Action, Cell};
pub use model::HitKernel;
