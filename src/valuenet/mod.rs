//! Value networks: the configuration signature shared with the trainer.

pub mod net;
pub mod signature;

pub use net::{CheckPoint, ModelMeta, Objective, Session, ValueNet, ValueNetError};
pub use signature::{Signature, kernel_array, kernel_sha256};
