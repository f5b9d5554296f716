//! systemd service notifications (the `sd_notify` protocol) without libsystemd.
//!
//! With `Type=notify` systemd passes `NOTIFY_SOCKET`, the address of a Unix datagram socket:
//! a path, or `@name` for the abstract namespace. Each notification is one datagram of
//! newline-separated `KEY=VALUE` assignments:
//!
//! ```text
//! READY=1            the service is up (input and output open)
//! WATCHDOG=1         still making progress; must come every WatchdogSec
//! STOPPING=1         shutting down
//! STATUS=free text   shown by `systemctl status`
//! ```
//!
//! With `WatchdogSec=` systemd also sets `WATCHDOG_USEC` (the timeout, µs) and
//! `WATCHDOG_PID` (the process meant; another PID's watchdog is not ours):
//! [`watchdog_timeout`] parses them. A service sends `WATCHDOG=1` at half that interval.
//! Without `NOTIFY_SOCKET` (run by hand, in tests) [`Notifier::from_env`] gives `None` and
//! nothing is sent.

use std::ffi::OsStr;
use std::os::linux::net::SocketAddrExt;
use std::os::unix::ffi::OsStrExt;
use std::os::unix::net::{SocketAddr, UnixDatagram};
use std::time::Duration;
use thiserror::Error;

/// Errors of this module.
#[derive(Debug, Error)]
pub enum NotifyError {
    /// `NOTIFY_SOCKET` is neither an absolute path nor `@name`.
    #[error("NOTIFY_SOCKET {value:?} is neither an absolute path nor @abstract-name")]
    BadAddress {
        /// The variable's value.
        value: String,
    },
    /// The address could not be built (e.g. a path longer than `sun_path`).
    #[error("NOTIFY_SOCKET {value:?}")]
    Address {
        /// The variable's value.
        value: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The datagram socket could not be created.
    #[error("cannot create a Unix datagram socket for sd_notify")]
    Socket(#[source] std::io::Error),
    /// A notification could not be sent.
    #[error("sending {state:?} to NOTIFY_SOCKET")]
    Send {
        /// What was sent.
        state: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// `WATCHDOG_USEC` is not a positive integer.
    #[error("WATCHDOG_USEC {value:?} is not a positive number of microseconds")]
    BadWatchdogUsec {
        /// The variable's value.
        value: String,
    },
}

/// A connection to the service manager's notification socket.
#[derive(Debug)]
pub struct Notifier {
    sock: UnixDatagram,
    addr: SocketAddr,
}

impl Notifier {
    /// From `NOTIFY_SOCKET`; `Ok(None)` when it is unset or empty (not run by systemd).
    pub fn from_env() -> Result<Option<Self>, NotifyError> {
        Self::from_value(std::env::var_os("NOTIFY_SOCKET").as_deref())
    }

    /// From a `NOTIFY_SOCKET` value (`None`/empty: no notifier).
    pub(crate) fn from_value(value: Option<&OsStr>) -> Result<Option<Self>, NotifyError> {
        match value {
            None => Ok(None),
            Some(v) if v.is_empty() => Ok(None),
            Some(v) => Self::new(v).map(Some),
        }
    }

    /// For the socket at `addr`: an absolute path or `@name` (abstract namespace).
    pub fn new(addr: &OsStr) -> Result<Self, NotifyError> {
        let text = || addr.to_string_lossy().into_owned();
        let bytes = addr.as_bytes();
        let addr = match bytes.first() {
            Some(b'@') => SocketAddr::from_abstract_name(&bytes[1..]),
            Some(b'/') => SocketAddr::from_pathname(addr),
            _ => return Err(NotifyError::BadAddress { value: text() }),
        }
        .map_err(|source| NotifyError::Address {
            value: text(),
            source,
        })?;
        let sock = UnixDatagram::unbound().map_err(NotifyError::Socket)?;
        Ok(Notifier { sock, addr })
    }

    /// Send one notification (`KEY=VALUE` lines).
    pub fn notify(&self, state: &str) -> Result<(), NotifyError> {
        self.sock
            .send_to_addr(state.as_bytes(), &self.addr)
            .map(|_| ())
            .map_err(|source| NotifyError::Send {
                state: state.to_string(),
                source,
            })
    }

    /// `READY=1`.
    pub fn ready(&self) -> Result<(), NotifyError> {
        self.notify("READY=1")
    }

    /// `WATCHDOG=1`.
    pub fn watchdog(&self) -> Result<(), NotifyError> {
        self.notify("WATCHDOG=1")
    }

    /// `STOPPING=1`.
    pub fn stopping(&self) -> Result<(), NotifyError> {
        self.notify("STOPPING=1")
    }

    /// `STATUS=text` (newlines replaced: one status line).
    pub fn status(&self, text: &str) -> Result<(), NotifyError> {
        self.notify(&format!("STATUS={}", text.replace('\n', " ")))
    }
}

/// The watchdog timeout systemd expects `WATCHDOG=1` within, from the environment of this
/// process (see [`watchdog_timeout_from`]).
pub fn watchdog_timeout() -> Result<Option<Duration>, NotifyError> {
    let usec = std::env::var("WATCHDOG_USEC").ok();
    let pid = std::env::var("WATCHDOG_PID").ok();
    watchdog_timeout_from(usec.as_deref(), pid.as_deref(), std::process::id())
}

/// The watchdog timeout from `WATCHDOG_USEC` and `WATCHDOG_PID` values: `None` without
/// `WATCHDOG_USEC`, or when `WATCHDOG_PID` names another process than `own_pid` (the
/// variables were inherited from a parent); an error when `WATCHDOG_USEC` is not a positive
/// integer. A `WATCHDOG_PID` that is not a number is taken as not ours.
pub fn watchdog_timeout_from(
    usec: Option<&str>,
    pid: Option<&str>,
    own_pid: u32,
) -> Result<Option<Duration>, NotifyError> {
    let Some(usec) = usec.filter(|u| !u.is_empty()) else {
        return Ok(None);
    };
    if let Some(pid) = pid.filter(|p| !p.is_empty()) {
        if pid.trim().parse::<u32>().ok() != Some(own_pid) {
            return Ok(None);
        }
    }
    match usec.trim().parse::<u64>() {
        Ok(n) if n > 0 => Ok(Some(Duration::from_micros(n))),
        _ => Err(NotifyError::BadWatchdogUsec {
            value: usec.to_string(),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::ffi::OsString;

    fn recv(sock: &UnixDatagram) -> String {
        sock.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let mut buf = [0u8; 256];
        let n = sock.recv(&mut buf).unwrap();
        String::from_utf8(buf[..n].to_vec()).unwrap()
    }

    #[test]
    fn notifications_reach_a_path_socket() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("notify.sock");
        let listener = UnixDatagram::bind(&path).unwrap();
        let n = Notifier::from_value(Some(path.as_os_str()))
            .unwrap()
            .unwrap();
        n.ready().unwrap();
        n.watchdog().unwrap();
        n.status("running\nfine").unwrap();
        n.stopping().unwrap();
        assert_eq!(recv(&listener), "READY=1");
        assert_eq!(recv(&listener), "WATCHDOG=1");
        assert_eq!(recv(&listener), "STATUS=running fine");
        assert_eq!(recv(&listener), "STOPPING=1");
    }

    #[test]
    fn notifications_reach_an_abstract_socket() {
        let name = format!("tldv-notify-test-{}", std::process::id());
        let addr = SocketAddr::from_abstract_name(name.as_bytes()).unwrap();
        let listener = UnixDatagram::bind_addr(&addr).unwrap();
        let n = Notifier::new(&OsString::from(format!("@{name}"))).unwrap();
        n.ready().unwrap();
        assert_eq!(recv(&listener), "READY=1");
    }

    #[test]
    fn no_socket_means_no_notifier_and_bad_addresses_are_errors() {
        assert!(Notifier::from_value(None).unwrap().is_none());
        assert!(Notifier::from_value(Some(OsStr::new("")))
            .unwrap()
            .is_none());
        let e = Notifier::new(OsStr::new("relative/path")).unwrap_err();
        assert!(matches!(e, NotifyError::BadAddress { .. }), "{e}");
        let long = format!("/{}", "x".repeat(200));
        let e = Notifier::new(OsStr::new(&long)).unwrap_err();
        assert!(matches!(e, NotifyError::Address { .. }), "{e}");
        // Nobody listens: sending fails with an error naming what was sent.
        let dir = tempfile::tempdir().unwrap();
        let n = Notifier::new(dir.path().join("none.sock").as_os_str()).unwrap();
        let e = n.ready().unwrap_err().to_string();
        assert!(e.contains("READY=1"), "{e}");
    }

    #[test]
    fn watchdog_usec_and_pid_are_parsed() {
        let me = 4242;
        assert_eq!(watchdog_timeout_from(None, None, me).unwrap(), None);
        assert_eq!(
            watchdog_timeout_from(Some("3000000"), None, me).unwrap(),
            Some(Duration::from_secs(3))
        );
        assert_eq!(
            watchdog_timeout_from(Some("500000"), Some("4242"), me).unwrap(),
            Some(Duration::from_millis(500))
        );
        // Inherited from a parent: not ours.
        assert_eq!(
            watchdog_timeout_from(Some("500000"), Some("1"), me).unwrap(),
            None
        );
        for bad in ["0", "-5", "3s", "1e6"] {
            let e = watchdog_timeout_from(Some(bad), None, me).unwrap_err();
            assert!(e.to_string().contains(bad), "{e}");
        }
    }
}
