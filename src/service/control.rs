//! The command channels of the live service and the state kept over a restart.
//!
//! - `[control] socket` (`tldv run --control PATH`): a Unix stream socket, mode
//!   `control.socket_mode` (0660 by default), one JSON request line per connection and one
//!   JSON reply line (what `tldv ctl` sends and prints):
//!   ```text
//!   → {"command":"reset-distance"}
//!   ← {"result":"done","message":"distance reset to 0"}
//!   → {"command":"status"}
//!   ← {"result":"done","state":"ok","distance_m":12.345,"path_length_m":12.5,…}
//!   ```
//! - `TLDV_Command` frames on every CAN output interface, E2E-checked by the service loop
//!   ([`crate::gateway::commands`]), answered with `TLDV_CommandAck` on the bus.
//! - `[control] state_file`: the applied calibration and the trip distance, as JSON,
//!   written atomically (a temporary file in the same directory, fsync, rename), read at
//!   start-up:
//!   ```text
//!   {"version":1,"mounting":{"yaw_deg":1.003,"pitch_deg":0.598},"distance_m":1234.5,"path_length_m":1301.2}
//!   ```

use super::input::InputEvent;
use crate::bus::socketcan::SocketCanSource;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::sync::{mpsc, oneshot};

/// The longest request line accepted on the socket.
const MAX_REQUEST: usize = 4096;

/// What the state file keeps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub(crate) struct State {
    /// Format version (1).
    pub(crate) version: u32,
    /// The calibration applied last.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(crate) mounting: Option<KeptMounting>,
    /// The trip distance along X, m.
    #[serde(default)]
    pub(crate) distance_m: f64,
    /// The path length since the last reset, m.
    #[serde(default)]
    pub(crate) path_length_m: f64,
}

/// A calibrated yaw and pitch.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub(crate) struct KeptMounting {
    /// Head yaw on the vehicle, degrees.
    pub(crate) yaw_deg: f64,
    /// Head pitch on the vehicle, degrees.
    pub(crate) pitch_deg: f64,
}

/// Why the state file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum StateError {
    /// It cannot be read or written.
    #[error("state file {}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// It is not the state file's JSON.
    #[error("state file {}: not a tldv state file ({message}); remove it to start afresh", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// serde_json's message.
        message: String,
    },
}

impl State {
    /// The state in `path`; a missing file is the empty state.
    pub(crate) fn load(path: &Path) -> Result<State, StateError> {
        let text = match crate::limits::read_text_file(path, crate::limits::MAX_CONFIG_BYTES) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(State::default()),
            Err(source) => {
                return Err(StateError::Io {
                    path: path.to_owned(),
                    source,
                })
            }
        };
        let s: State = serde_json::from_str(&text).map_err(|e| StateError::Parse {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
        let finite = s.distance_m.is_finite()
            && s.path_length_m.is_finite()
            && s.mounting
                .is_none_or(|m| m.yaw_deg.is_finite() && m.pitch_deg.is_finite());
        if !finite {
            return Err(StateError::Parse {
                path: path.to_owned(),
                message: "a value is not a finite number".into(),
            });
        }
        Ok(s)
    }

    /// Write to `path` atomically: a reader (or a crash) sees the old file or the new one.
    pub(crate) fn save(&self, path: &Path) -> Result<(), StateError> {
        use std::io::Write;
        let io = |source| StateError::Io {
            path: path.to_owned(),
            source,
        };
        let dir = path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        let mut tmp = tempfile::NamedTempFile::new_in(dir).map_err(io)?;
        let mut s = State {
            version: 1,
            ..self.clone()
        };
        s.version = 1;
        let text = serde_json::to_string(&s).map_err(|e| io(std::io::Error::other(e)))?;
        tmp.write_all(text.as_bytes())
            .and_then(|()| tmp.write_all(b"\n"))
            .and_then(|()| tmp.as_file().sync_all())
            .map_err(io)?;
        tmp.persist(path).map_err(|e| io(e.error))?;
        Ok(())
    }
}

pub use super::command::{Pending, Request};

/// Serve the control socket: each connection sends one request line, gets one reply line.
pub(crate) async fn serve(listener: tokio::net::UnixListener, tx: mpsc::Sender<InputEvent>) {
    loop {
        let Ok((conn, _)) = listener.accept().await else {
            continue;
        };
        let tx = tx.clone();
        tokio::spawn(async move {
            let (r, mut w) = conn.into_split();
            let mut line = String::new();
            let mut r = BufReader::new(tokio::io::AsyncReadExt::take(r, MAX_REQUEST as u64));
            let got = r.read_line(&mut line).await;
            let request = match got {
                Ok(0) => Err("empty request".to_string()),
                Ok(_) => serde_json::from_str::<Request>(line.trim())
                    .map_err(|e| format!("not a request line ({e}): {:?}", line.trim())),
                Err(e) => Err(format!("reading the request: {e}")),
            };
            let (reply, answer) = oneshot::channel();
            if tx
                .send(InputEvent::Control(Pending { request, reply }))
                .await
                .is_err()
            {
                return;
            }
            if let Ok(text) = answer.await {
                let _ = w.write_all(text.as_bytes()).await;
                let _ = w.write_all(b"\n").await;
            }
        });
    }
}

/// Read `TLDV_Command` (any frame; the loop picks the commands) from the CAN interface
/// `iface`, reopened when it goes down.
pub(crate) async fn read_can_commands(
    iface: String,
    id: embedded_can::Id,
    tx: mpsc::Sender<InputEvent>,
) {
    loop {
        let mut src = loop {
            match SocketCanSource::open(&iface) {
                Ok(s) => break s,
                Err(_) => tokio::time::sleep(std::time::Duration::from_millis(500)).await,
            }
        };
        while let Ok((f, _)) = src.recv().await {
            if embedded_can::Frame::id(&f) == id
                && tx.send(InputEvent::CanCommand(f)).await.is_err()
            {
                return;
            }
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn state_round_trips_atomically_and_bad_files_are_named() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("state.json");
        assert_eq!(State::load(&p).unwrap(), State::default());
        let s = State {
            version: 1,
            mounting: Some(KeptMounting {
                yaw_deg: 1.0,
                pitch_deg: 0.5,
            }),
            distance_m: 12.5,
            path_length_m: 13.0,
        };
        s.save(&p).unwrap();
        assert_eq!(State::load(&p).unwrap(), s);
        // Only the state file is left in the directory (no temporary file).
        assert_eq!(std::fs::read_dir(d.path()).unwrap().count(), 1);
        std::fs::write(&p, "{not json").unwrap();
        let e = State::load(&p).unwrap_err().to_string();
        assert!(
            e.contains("state.json") && e.contains("not a tldv state file"),
            "{e}"
        );
    }
}
