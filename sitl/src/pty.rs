//! The sensor's text-line output on a pseudo-terminal: one integer hit count
//! per line, as a serial gas sensor would print it.

use std::io::Write;
use std::path::PathBuf;
use std::sync::mpsc;

/// Opens a pseudo-terminal and starts its writer thread; returns the path a
/// reader opens (the slave side) and the sender of readings. The thread ends
/// when the sender is dropped.
pub fn open() -> std::io::Result<(PathBuf, mpsc::Sender<u32>)> {
    let pair = nix::pty::openpty(None, None).map_err(std::io::Error::from)?;
    let path = nix::unistd::ttyname(&pair.slave).map_err(std::io::Error::from)?;
    let (tx, rx) = mpsc::channel::<u32>();
    let mut master = std::fs::File::from(pair.master);
    // Holding the slave open keeps the terminal alive while no reader has it.
    let slave = pair.slave;
    std::thread::Builder::new().name("sensor-pty".into()).spawn(move || {
        let _keep = slave;
        for hits in rx {
            if writeln!(master, "{hits}").and_then(|()| master.flush()).is_err() {
                break;
            }
        }
    })?;
    Ok((path, tx))
}
