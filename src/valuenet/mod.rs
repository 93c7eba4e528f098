//! Value networks: loading and checking a trained net ([`net`]), running
//! its batches through tract ([`plans`]), the stop-rule net of any grid
//! size ([`stopnet`]) and its input's layout ([`layout`]), and the configuration signature
//! shared with the trainer ([`signature`]).

pub mod layout;
pub mod net;
pub mod plans;
pub mod signature;
pub mod stopnet;

pub use net::{CheckPoint, ModelMeta, Objective, ValueNet, ValueNetError, read_meta};
pub use plans::{Batching, DEFAULT_MAX_BATCH, DEFAULT_MAX_EXACT, NodeTime, Session};
pub use signature::{Signature, kernel_array, kernel_sha256, matching_belief, world_array};
pub use stopnet::{
    STOP_ARCHS, STOP_CHANNELS, StopCheck, StopMeta, StopNet, StopObjective, is_stop_net, read_stop_meta,
};
