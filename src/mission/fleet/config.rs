//! `[fleet]`: this vehicle's place in a fleet that shares one belief.

use crate::config::ConfigError;
use crate::link::Endpoint;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

fn invalid(key: &str, value: impl std::fmt::Debug, reason: &str) -> ConfigError {
    ConfigError::Invalid { key: key.to_string(), value: format!("{value:?}"), reason: reason.to_string() }
}

/// `[fleet]`; absent: a single drone, exactly as without a fleet.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FleetSection {
    /// This vehicle's MAVLink system id, as its autopilot has it
    /// (ArduPilot `SYSID_THISMAV`, PX4 `MAV_SYS_ID`); the link keeps to
    /// that autopilot only.
    pub system_id: u8,
    /// The other members' system ids.
    pub peers: Vec<u8>,
    /// Where fleet messages go: absent, the autopilot link (ArduPilot
    /// routes them between its ports, PX4 with `MAV_X_FORWARD`); or a
    /// MAVLink endpoint of their own, such as a mavlink-router UDP port.
    #[serde(default)]
    pub endpoint: Option<Endpoint>,
    /// The fleet's MAVLink 2 signing key: 64 hex digits or 32 raw bytes,
    /// in a file only its owner can read (mode 0600).
    pub key_file: PathBuf,
    /// A peer not heard for this long is dropped from the plan (its claims
    /// expire) until it is heard again, vehicle seconds.
    #[serde(default = "default_peer_timeout_s")]
    pub peer_timeout_s: f64,
    /// Each member flies this much higher than the one before it in system
    /// id order, metres (a second barrier besides the cell claims).
    #[serde(default = "default_altitude_step_m")]
    pub altitude_step_m: f64,
    /// Cells between neighbouring members' start slots, crosswind.
    #[serde(default = "default_slot_spacing_cells")]
    pub slot_spacing_cells: usize,
    /// Before deciding, wait up to this long for every member with a lower
    /// system id to decide its move of the same step, vehicle seconds.
    #[serde(default = "default_turn_wait_s")]
    pub turn_wait_s: f64,
    /// At the end, wait up to this long for the other members to end their
    /// surveys and for every belief to hold the same observations, vehicle
    /// seconds (a member mid-move when another becomes sure needs the rest
    /// of its move).
    #[serde(default = "default_sync_s")]
    pub sync_s: f64,
}

fn default_peer_timeout_s() -> f64 {
    10.0
}
fn default_altitude_step_m() -> f64 {
    3.0
}
fn default_slot_spacing_cells() -> usize {
    1
}
fn default_turn_wait_s() -> f64 {
    1.0
}
fn default_sync_s() -> f64 {
    30.0
}

impl FleetSection {
    /// A fleet section with the defaults.
    pub fn new(system_id: u8, peers: Vec<u8>, key_file: PathBuf) -> Self {
        FleetSection {
            system_id,
            peers,
            endpoint: None,
            key_file,
            peer_timeout_s: default_peer_timeout_s(),
            altitude_step_m: default_altitude_step_m(),
            slot_spacing_cells: default_slot_spacing_cells(),
            turn_wait_s: default_turn_wait_s(),
            sync_s: default_sync_s(),
        }
    }

    /// Every member's system id, ascending.
    pub fn members(&self) -> Vec<u8> {
        let mut m: Vec<u8> = self.peers.iter().copied().chain([self.system_id]).collect();
        m.sort_unstable();
        m.dedup();
        m
    }

    /// This vehicle's place in system id order (0 = lowest).
    pub fn rank(&self) -> usize {
        self.members().iter().position(|&s| s == self.system_id).unwrap_or(0)
    }

    /// This member's start cell on a grid whose start is `start`.
    pub fn slot(&self, start: [usize; 2], grid_size: usize) -> [usize; 2] {
        Self::start_slot(start, grid_size, self.rank(), self.slot_spacing_cells)
    }

    /// The start cell of member `rank` of a grid whose start is `start`:
    /// crosswind offsets 0, +1, -1, +2, -2, ... times `spacing` cells, kept
    /// on the grid.
    pub fn start_slot(start: [usize; 2], grid_size: usize, rank: usize, spacing: usize) -> [usize; 2] {
        let step = (rank.div_ceil(2) * spacing) as i64;
        let off = if rank % 2 == 1 { step } else { -step };
        let j = (start[1] as i64 + off).clamp(0, grid_size.saturating_sub(1) as i64) as usize;
        [start[0], j]
    }

    /// Checks the section.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.system_id == 0 || self.system_id == 255 {
            return Err(invalid("fleet.system_id", self.system_id, "must be 1 to 254"));
        }
        if self.peers.is_empty() || self.peers.len() > 15 {
            return Err(invalid("fleet.peers", &self.peers, "1 to 15 peers"));
        }
        let members = self.members();
        if members.len() != self.peers.len() + 1 || members.iter().any(|&s| s == 0 || s == 255) {
            return Err(invalid(
                "fleet.peers",
                &self.peers,
                "distinct system ids 1 to 254, none equal to fleet.system_id",
            ));
        }
        let positive = |key: &str, x: f64| {
            if x.is_finite() && x > 0.0 { Ok(()) } else { Err(invalid(key, x, "must be finite and > 0")) }
        };
        positive("fleet.peer_timeout_s", self.peer_timeout_s)?;
        positive("fleet.sync_s", self.sync_s)?;
        if !(self.altitude_step_m.is_finite() && self.altitude_step_m >= 0.0) {
            return Err(invalid("fleet.altitude_step_m", self.altitude_step_m, "must be finite and >= 0"));
        }
        if self.slot_spacing_cells == 0 {
            return Err(invalid("fleet.slot_spacing_cells", self.slot_spacing_cells, "must be at least 1"));
        }
        if !(self.turn_wait_s.is_finite() && self.turn_wait_s >= 0.0) {
            return Err(invalid("fleet.turn_wait_s", self.turn_wait_s, "must be finite and >= 0"));
        }
        Ok(())
    }

    /// Reads the key, refusing a file that others can read.
    pub fn key(&self) -> Result<[u8; 32], ConfigError> {
        let path = &self.key_file;
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let meta = std::fs::metadata(path)
                .map_err(|source| ConfigError::Read { path: path.display().to_string(), source })?;
            let mode = meta.permissions().mode() & 0o777;
            if mode & 0o077 != 0 {
                return Err(invalid(
                    "fleet.key_file",
                    path,
                    &format!("mode {mode:03o}: the fleet key must be readable by its owner only (chmod 600)"),
                ));
            }
        }
        read_key(path, "fleet.key_file")
    }
}

/// Reads a 32-byte MAVLink signing key: 64 hex digits, or 32 raw bytes.
pub fn read_key(path: &Path, key_name: &str) -> Result<[u8; 32], ConfigError> {
    let bytes = std::fs::read(path)
        .map_err(|source| ConfigError::Read { path: path.display().to_string(), source })?;
    let text = String::from_utf8_lossy(&bytes);
    let hex = text.trim();
    let mut key = [0u8; 32];
    if hex.len() == 64 && hex.chars().all(|c| c.is_ascii_hexdigit()) {
        for (k, chunk) in key.iter_mut().zip(hex.as_bytes().chunks(2)) {
            let s = std::str::from_utf8(chunk).unwrap_or("00");
            *k = u8::from_str_radix(s, 16).unwrap_or(0);
        }
    } else if bytes.len() == 32 {
        key.copy_from_slice(&bytes);
    } else {
        return Err(invalid(key_name, path, "must hold 64 hex digits or 32 raw bytes"));
    }
    Ok(key)
}

/// Writes `key` as 64 hex digits to a new file only its owner can read.
pub fn write_key(path: &Path, key: &[u8; 32]) -> std::io::Result<()> {
    let hex: String = key.iter().map(|b| format!("{b:02x}")).collect();
    let mut opts = std::fs::OpenOptions::new();
    opts.write(true).create(true).truncate(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        opts.mode(0o600);
    }
    use std::io::Write;
    let mut f = opts.open(path)?;
    f.write_all(hex.as_bytes())?;
    f.write_all(b"\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slots_and_ranks() {
        assert_eq!(FleetSection::start_slot([5, 5], 11, 0, 1), [5, 5]);
        assert_eq!(FleetSection::start_slot([5, 5], 11, 1, 1), [5, 6]);
        assert_eq!(FleetSection::start_slot([5, 5], 11, 2, 1), [5, 4]);
        assert_eq!(FleetSection::start_slot([5, 5], 11, 3, 1), [5, 7]);
        assert_eq!(FleetSection::start_slot([5, 10], 11, 1, 1), [5, 10]);
        assert_eq!(FleetSection::start_slot([5, 5], 11, 2, 3), [5, 2]);
        let f = FleetSection::new(3, vec![1, 2], "k".into());
        assert_eq!((f.members(), f.rank()), (vec![1, 2, 3], 2));
        assert!(f.validate().is_ok());
        for bad in [FleetSection::new(3, vec![3], "k".into()), FleetSection::new(0, vec![1], "k".into())] {
            assert!(bad.validate().is_err());
        }
    }

    #[test]
    fn keys_others_can_read_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("fleet.key");
        write_key(&path, &[0xA5; 32]).unwrap();
        let f = FleetSection::new(1, vec![2], path.clone());
        assert_eq!(f.key().unwrap(), [0xA5; 32]);
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
            let e = f.key().unwrap_err().to_string();
            assert!(e.contains("fleet.key_file") && e.contains("chmod 600"), "{e}");
        }
    }
}
