//! A pseudo-terminal pair for the device emulators: the emulator owns the master side, a
//! driver (or any serial client such as mtdevice.py) opens the slave path like a serial port.
//!
//! The emulator keeps its own slave descriptor open, so the master never sees EIO while no
//! client is connected; the line is set to raw mode (no echo, no line editing). Writes never
//! block the emulator: when the client does not read, frames are dropped and counted, as a
//! real device keeps transmitting into a line nobody listens to.

use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::time::Duration;

use tokio::io::unix::AsyncFd;

/// The emulator's end of a pseudo-terminal pair.
#[derive(Debug)]
pub struct Pty {
    master: AsyncFd<OwnedFd>,
    _slave: OwnedFd,
    slave_path: PathBuf,
    link: Option<PathBuf>,
}

fn check(rc: libc::c_int) -> io::Result<libc::c_int> {
    if rc < 0 {
        Err(io::Error::last_os_error())
    } else {
        Ok(rc)
    }
}

impl Pty {
    /// Opens a pty pair in raw mode. With `link`, a symlink at that path is (atomically)
    /// pointed at the slave, so clients can use a stable name across emulator restarts.
    pub fn open(link: Option<&Path>) -> io::Result<Self> {
        let mut master: libc::c_int = -1;
        let mut slave: libc::c_int = -1;
        // SAFETY: openpty writes two descriptors into the provided ints; the name, termios and
        // winsize pointers may be null.
        check(unsafe {
            libc::openpty(
                &mut master,
                &mut slave,
                std::ptr::null_mut(),
                std::ptr::null(),
                std::ptr::null(),
            )
        })?;
        // SAFETY: both descriptors were just returned by openpty and are owned by nobody else.
        let (master, slave) =
            unsafe { (OwnedFd::from_raw_fd(master), OwnedFd::from_raw_fd(slave)) };
        // Raw mode on the line.
        let mut tio = std::mem::MaybeUninit::<libc::termios>::uninit();
        // SAFETY: tcgetattr fills the termios struct for a valid descriptor.
        check(unsafe { libc::tcgetattr(slave.as_raw_fd(), tio.as_mut_ptr()) })?;
        // SAFETY: initialised by the successful tcgetattr above.
        let mut tio = unsafe { tio.assume_init() };
        // SAFETY: cfmakeraw only modifies the struct it is given.
        unsafe { libc::cfmakeraw(&mut tio) };
        // SAFETY: valid descriptor and fully initialised termios.
        check(unsafe { libc::tcsetattr(slave.as_raw_fd(), libc::TCSANOW, &tio) })?;
        // Non-blocking master for tokio.
        // SAFETY: fcntl on a valid descriptor.
        let flags = check(unsafe { libc::fcntl(master.as_raw_fd(), libc::F_GETFL) })?;
        // SAFETY: as above.
        check(unsafe { libc::fcntl(master.as_raw_fd(), libc::F_SETFL, flags | libc::O_NONBLOCK) })?;
        let mut name = [0 as libc::c_char; 128];
        // SAFETY: ttyname_r writes at most name.len() bytes including the NUL.
        let rc = unsafe { libc::ttyname_r(slave.as_raw_fd(), name.as_mut_ptr(), name.len()) };
        if rc != 0 {
            return Err(io::Error::from_raw_os_error(rc));
        }
        // SAFETY: ttyname_r succeeded, so `name` holds a NUL-terminated string.
        let cstr = unsafe { std::ffi::CStr::from_ptr(name.as_ptr()) };
        let slave_path = PathBuf::from(cstr.to_string_lossy().into_owned());
        let link = match link {
            Some(l) => {
                let tmp = l.with_extension("tmp-link");
                let _ = std::fs::remove_file(&tmp);
                std::os::unix::fs::symlink(&slave_path, &tmp)?;
                std::fs::rename(&tmp, l)?;
                Some(l.to_path_buf())
            }
            None => None,
        };
        // SAFETY: `master` is an OwnedFd moved into the AsyncFd, so it stays open and keeps
        // its descriptor number for the AsyncFd's whole lifetime.
        let master =
            unsafe { AsyncFd::register(master) }.map_err(|e| io::Error::other(e.to_string()))?;
        Ok(Self {
            master,
            _slave: slave,
            slave_path,
            link,
        })
    }

    /// The slave device path (e.g. `/dev/pts/7`).
    pub fn slave_path(&self) -> &Path {
        &self.slave_path
    }

    /// The symlink pointing at the slave, if one was requested.
    pub fn link(&self) -> Option<&Path> {
        self.link.as_deref()
    }

    /// Reads what the client wrote (waits until at least one byte is available).
    pub async fn read(&self, buf: &mut [u8]) -> io::Result<usize> {
        loop {
            let mut guard = self.master.readable().await?;
            match guard.try_io(|fd| {
                // SAFETY: reading into a valid, writable buffer of buf.len() bytes.
                let n = unsafe { libc::read(fd.as_raw_fd(), buf.as_mut_ptr().cast(), buf.len()) };
                if n < 0 {
                    Err(io::Error::last_os_error())
                } else {
                    Ok(n as usize)
                }
            }) {
                Ok(r) => return r,
                Err(_would_block) => continue,
            }
        }
    }

    fn try_write(&self, buf: &[u8]) -> io::Result<usize> {
        // SAFETY: writing from a valid buffer of buf.len() bytes.
        let n = unsafe { libc::write(self.master.as_raw_fd(), buf.as_ptr().cast(), buf.len()) };
        if n < 0 {
            Err(io::Error::last_os_error())
        } else {
            Ok(n as usize)
        }
    }

    /// Writes `bytes`, waiting at most `patience` for room. Returns whether everything was
    /// written; on `false` a tail was dropped (the client is not reading).
    pub async fn write_within(&self, bytes: &[u8], patience: Duration) -> io::Result<bool> {
        let deadline = tokio::time::Instant::now() + patience;
        let mut rest = bytes;
        while !rest.is_empty() {
            match self.try_write(rest) {
                Ok(n) => rest = rest.get(n..).unwrap_or_default(),
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                    match tokio::time::timeout_at(deadline, self.master.writable()).await {
                        Ok(Ok(mut g)) => g.clear_ready(),
                        Ok(Err(e)) => return Err(e),
                        Err(_) => return Ok(false),
                    }
                }
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(e),
            }
        }
        Ok(true)
    }
}

impl Drop for Pty {
    fn drop(&mut self) {
        if let Some(l) = &self.link
            && std::fs::read_link(l).ok().as_deref() == Some(self.slave_path.as_path())
        {
            let _ = std::fs::remove_file(l);
        }
    }
}
