//! The sensor's text-line output on a pseudo-terminal: one reading per
//! line (an integer hit count, or a concentration sample), as a serial gas
//! sensor would print it.

use std::io::Write;
use std::path::PathBuf;
use std::sync::mpsc;

/// Opens a pseudo-terminal and starts its writer thread; returns the path a
/// reader opens (the slave side) and the sender of readings. The thread ends
/// when the sender is dropped.
pub fn open() -> std::io::Result<(PathBuf, mpsc::Sender<f64>)> {
    let pair = nix::pty::openpty(None, None).map_err(std::io::Error::from)?;
    let path = nix::unistd::ttyname(&pair.slave).map_err(std::io::Error::from)?;
    let (tx, rx) = mpsc::channel::<f64>();
    let mut master = std::fs::File::from(pair.master);
    // Holding the slave open keeps the terminal alive while no reader has it.
    let slave = pair.slave;
    std::thread::Builder::new().name("sensor-pty".into()).spawn(move || {
        let _keep = slave;
        // A whole count prints as an integer ("3"), a sample with 4 decimals.
        for value in rx {
            let line = if value.fract() == 0.0 { format!("{value}") } else { format!("{value:.4}") };
            if writeln!(master, "{line}").and_then(|()| master.flush()).is_err() {
                break;
            }
        }
    })?;
    Ok((path, tx))
}
