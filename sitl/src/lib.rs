//! plumepilot-sitl: the simulated world (mock autopilot and plume).
//!
//! Reserved as a workspace member; the mock autopilot lands with its own issue.
