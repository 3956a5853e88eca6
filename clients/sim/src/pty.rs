//! A simulated serial device: a pseudo-terminal whose slave the daemon opens through a stable
//! link, as it would open `/dev/serial/by-id/...`. Unplugging closes the pair and removes the
//! link (the daemon's read fails and the path vanishes, as with a USB receiver pulled out);
//! plugging in again makes a new pair behind the same link.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use umbrad::sim_api::pty::Pty;

/// One pty pair, opened for a device: not inherited by the daemon this process starts (a
/// daemon holding a copy of the master would keep its port alive when the device is pulled
/// out, and see the unplug only when it next looked at the path), and never waiting for the
/// daemon (what does not fit is lost, as on a serial line nobody reads). Its slave stays open
/// here, so that it keeps its raw settings between the daemon's opens, and to see how much the
/// daemon has not read yet.
fn open_pair() -> Result<Pty> {
    let pty = Pty::open()?;
    pty.close_on_exec()?;
    pty.nonblocking()?;
    Ok(pty)
}

/// A serial device behind a link.
pub struct SerialDevice {
    link: PathBuf,
    pair: Option<Pty>,
    written: u64,
    dropped: u64,
}

impl SerialDevice {
    /// A device plugged in behind `link` (created, or replaced when it exists).
    pub fn new(link: &Path) -> Result<Self> {
        let mut device = Self {
            link: link.to_path_buf(),
            pair: None,
            written: 0,
            dropped: 0,
        };
        device.plug()?;
        Ok(device)
    }

    /// The path the daemon opens.
    pub fn link(&self) -> &Path {
        &self.link
    }

    /// Whether the device is plugged in.
    pub fn plugged(&self) -> bool {
        self.pair.is_some()
    }

    /// Plugs the device in: a new pty behind the link.
    pub fn plug(&mut self) -> Result<()> {
        if self.pair.is_some() {
            return Ok(());
        }
        let pair = open_pair()?;
        let path = pair.path();
        let _ = std::fs::remove_file(&self.link);
        std::os::unix::fs::symlink(path, &self.link)
            .with_context(|| format!("linking {} to {}", self.link.display(), path.display()))?;
        self.pair = Some(pair);
        Ok(())
    }

    /// Pulls the device out: the pty closes and the link goes, with what the daemon had not
    /// read yet.
    pub fn unplug(&mut self) {
        let unread = self.unread();
        self.written -= unread;
        self.dropped += unread;
        self.pair = None;
        let _ = std::fs::remove_file(&self.link);
    }

    /// Writes `bytes` as the device sends them; while unplugged, or when the daemon does not
    /// read, they are lost (and counted).
    pub fn send(&mut self, bytes: &[u8]) {
        let Some(pair) = &self.pair else {
            self.dropped += bytes.len() as u64;
            return;
        };
        match pair.master().write(bytes) {
            Ok(n) => {
                self.written += n as u64;
                self.dropped += (bytes.len() - n) as u64;
            }
            Err(_) => self.dropped += bytes.len() as u64,
        }
    }

    /// Bytes written that the daemon has not read yet (0 while unplugged).
    pub fn unread(&self) -> u64 {
        self.pair.as_ref().map_or(0, Pty::unread)
    }

    /// The device sent `bytes` to no one (nothing has its port open): they are lost, and
    /// counted.
    pub fn discard(&mut self, bytes: &[u8]) {
        self.dropped += bytes.len() as u64;
    }

    /// Bytes written and bytes lost so far.
    pub fn counts(&self) -> (u64, u64) {
        (self.written, self.dropped)
    }
}

impl Drop for SerialDevice {
    fn drop(&mut self) {
        self.unplug();
    }
}

#[cfg(test)]
mod tests {
    use std::fs::File;
    use std::io::Read;

    use super::*;

    #[test]
    fn bytes_reach_the_slave_through_the_link_and_unplugging_removes_it() {
        let dir = std::env::temp_dir().join(format!("umbra-sim-pty-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let link = dir.join("gps.tty");
        let mut device = SerialDevice::new(&link).unwrap();
        let mut port = File::open(&link).unwrap();
        device.send(b"$GPGGA\r\n");
        let mut buf = [0u8; 16];
        let n = port.read(&mut buf).unwrap();
        assert_eq!(&buf[..n], b"$GPGGA\r\n");
        assert_eq!(device.counts(), (8, 0));
        device.unplug();
        assert!(!link.exists() && std::fs::symlink_metadata(&link).is_err());
        // The daemon's open port reads the end of the device.
        let mut rest = Vec::new();
        assert!(port.read_to_end(&mut rest).is_err() || rest.is_empty());
        device.send(b"lost");
        assert_eq!(device.counts(), (8, 4));
        device.plug().unwrap();
        assert!(std::fs::read_link(&link).is_ok());
        drop(device);
        assert!(std::fs::symlink_metadata(&link).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
