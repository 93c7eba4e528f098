//! Why a mission could not run.

use super::flightlog::LogError;
use crate::link::LinkError;
use crate::sensor::SensorError;

/// The mission could not run.
#[derive(Debug, thiserror::Error)]
pub enum MissionError {
    /// The configuration's model cannot be built.
    #[error(transparent)]
    Kernel(#[from] crate::model::kernel::KernelError),
    /// The link could not be opened.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// The sensor could not be opened.
    #[error(transparent)]
    Sensor(#[from] SensorError),
    /// The flight log failed.
    #[error(transparent)]
    Log(#[from] LogError),
    /// No autopilot heartbeat in time.
    #[error("no autopilot heartbeat on {0} within {1} s")]
    NoAutopilot(String, f64),
    /// A configuration file referenced by the config cannot be used.
    #[error(transparent)]
    Config(crate::config::ConfigError),
    /// The log to resume from does not fit this mission.
    #[error("cannot resume: {0}")]
    Resume(String),
    /// The value net cannot be used with this configuration.
    #[error(transparent)]
    ValueNet(#[from] crate::valuenet::ValueNetError),
    /// The autopilot is neither PX4 nor ArduPilot.
    #[error("the autopilot is neither PX4 nor ArduPilot; refusing to fly")]
    UnknownAutopilot,
}
