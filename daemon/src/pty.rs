//! A pseudo-terminal pair that stands in for a serial device: whoever plays the device writes
//! to the master, the daemon opens the slave's path as its serial port. For the simulator, the
//! end-to-end tests and the daemon's own tests; the daemon itself never opens one.
//!
//! The slave is put in raw mode (no echo, no line editing, 8 bits through) and held open, so
//! that it keeps its settings between the daemon's opens of its path and so that what the
//! daemon has not read yet can be counted ([`Pty::unread`]).

use std::ffi::CStr;
use std::fs::File;
use std::io;
use std::os::fd::{AsFd, AsRawFd, BorrowedFd, FromRawFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// One pty pair: its master, its slave and the slave's path (`/dev/pts/N`).
#[derive(Debug)]
pub struct Pty {
    master: File,
    slave: OwnedFd,
    path: PathBuf,
}

impl Pty {
    /// Opens a new pair with the slave in raw mode.
    pub fn open() -> io::Result<Pty> {
        let mut master: libc::c_int = -1;
        let mut slave: libc::c_int = -1;
        let mut name = [0 as libc::c_char; 128];
        // SAFETY: openpty writes two fds and a NUL-terminated name into buffers we own; the
        // name buffer is larger than any pts path.
        let rc = unsafe {
            libc::openpty(
                &mut master,
                &mut slave,
                name.as_mut_ptr(),
                std::ptr::null(),
                std::ptr::null(),
            )
        };
        if rc != 0 {
            return Err(os_error("openpty"));
        }
        // SAFETY: both fds were just returned by openpty and are owned by nobody else.
        let (master, slave) = unsafe { (File::from_raw_fd(master), OwnedFd::from_raw_fd(slave)) };
        // SAFETY: termios is plain data; tcgetattr fills it from a valid fd, and cfmakeraw and
        // tcsetattr only read and write it.
        unsafe {
            let mut t: libc::termios = std::mem::zeroed();
            if libc::tcgetattr(slave.as_raw_fd(), &mut t) != 0 {
                return Err(os_error("tcgetattr"));
            }
            libc::cfmakeraw(&mut t);
            if libc::tcsetattr(slave.as_raw_fd(), libc::TCSANOW, &t) != 0 {
                return Err(os_error("tcsetattr"));
            }
        }
        // SAFETY: openpty NUL-terminated the name.
        let path = unsafe { CStr::from_ptr(name.as_ptr()) }
            .to_string_lossy()
            .into_owned();
        Ok(Pty {
            master,
            slave,
            path: PathBuf::from(path),
        })
    }

    /// The slave's path, the "serial port" the daemon opens.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The master: what is written to it, the daemon reads from the slave, and what the daemon
    /// writes to the slave is read from it.
    pub fn master(&self) -> &File {
        &self.master
    }

    /// The slave, as this process holds it open.
    pub fn slave(&self) -> BorrowedFd<'_> {
        self.slave.as_fd()
    }

    /// Keeps both fds from being inherited by the processes this one starts: a daemon holding a
    /// copy of the master would keep its port alive when the device is pulled out (the pair
    /// closed), and see that only when it next looked at the path.
    pub fn close_on_exec(&self) -> io::Result<()> {
        for fd in [self.master.as_raw_fd(), self.slave.as_raw_fd()] {
            // SAFETY: fcntl on a fd we own; only FD_CLOEXEC changes.
            if unsafe { libc::fcntl(fd, libc::F_SETFD, libc::FD_CLOEXEC) } != 0 {
                return Err(os_error("fcntl FD_CLOEXEC"));
            }
        }
        Ok(())
    }

    /// Makes writes to the master take only what fits instead of waiting for the reader: what
    /// does not fit is for the writer to count as lost, as on a serial line nobody reads.
    pub fn nonblocking(&self) -> io::Result<()> {
        let fd = self.master.as_raw_fd();
        // SAFETY: fcntl on a fd we own; only O_NONBLOCK changes.
        unsafe {
            let flags = libc::fcntl(fd, libc::F_GETFL);
            if flags < 0 || libc::fcntl(fd, libc::F_SETFL, flags | libc::O_NONBLOCK) != 0 {
                return Err(os_error("fcntl O_NONBLOCK"));
            }
        }
        Ok(())
    }

    /// Bytes written to the master that the slave's reader has not read yet, as FIONREAD says
    /// (bytes still in the pty's flip buffer are not counted yet); 0 when it cannot tell.
    pub fn unread(&self) -> u64 {
        let mut n: libc::c_int = 0;
        // SAFETY: FIONREAD writes one int into `n`, on a fd we own.
        let rc = unsafe { libc::ioctl(self.slave.as_raw_fd(), libc::FIONREAD, &mut n) };
        if rc == 0 {
            n.max(0) as u64
        } else {
            0
        }
    }

    /// Waits up to `timeout` until the master has bytes to read (what the slave's user wrote);
    /// whether it has.
    pub fn readable_within(&self, timeout: Duration) -> bool {
        let mut poll = libc::pollfd {
            fd: self.master.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        let ms = libc::c_int::try_from(timeout.as_millis()).unwrap_or(libc::c_int::MAX);
        // SAFETY: poll on one pollfd we own, for a bounded time.
        let ready = unsafe { libc::poll(&mut poll, 1, ms) };
        ready > 0 && poll.revents & libc::POLLIN != 0
    }
}

/// The last OS error, saying what failed.
fn os_error(what: &str) -> io::Error {
    let e = io::Error::last_os_error();
    io::Error::new(e.kind(), format!("{what}: {e}"))
}

#[cfg(test)]
mod tests {
    use std::io::{Read, Write};

    use super::*;

    #[test]
    fn bytes_go_both_ways_through_the_slave_path_unchanged() {
        let pty = Pty::open().unwrap();
        let mut port = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open(pty.path())
            .unwrap();
        // Raw: a CR is not turned into a LF, nothing is echoed back.
        pty.master().write_all(b"$GPGGA\r\n").unwrap();
        let mut buf = [0u8; 16];
        let n = port.read(&mut buf).unwrap();
        assert_eq!(&buf[..n], b"$GPGGA\r\n");
        assert!(!pty.readable_within(Duration::from_millis(20)));
        port.write_all(b"\x01").unwrap();
        assert!(pty.readable_within(Duration::from_secs(5)));
        let n = pty.master().read(&mut buf).unwrap();
        assert_eq!(&buf[..n], b"\x01");
    }

    #[test]
    fn unread_bytes_are_counted_and_a_full_nonblocking_master_takes_what_fits() {
        let pty = Pty::open().unwrap();
        pty.close_on_exec().unwrap();
        pty.nonblocking().unwrap();
        assert_eq!(pty.unread(), 0);
        let block = [b'x'; 4096];
        let mut taken = 0usize;
        loop {
            match pty.master().write(&block) {
                Ok(0) => break,
                Ok(n) => taken += n,
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => break,
                Err(e) => panic!("write: {e}"),
            }
            assert!(taken < 1 << 24, "the master never filled up");
        }
        assert!(taken > 0);
        // What the flip buffer still holds is not counted yet: the count is at most the bytes
        // written, and some once the line discipline has them.
        let until = std::time::Instant::now() + Duration::from_secs(5);
        while pty.unread() == 0 && std::time::Instant::now() < until {
            std::thread::sleep(Duration::from_millis(5));
        }
        let unread = pty.unread();
        assert!(unread > 0 && unread <= taken as u64, "{unread} of {taken}");
    }
}
