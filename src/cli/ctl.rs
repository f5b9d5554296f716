//! `tldv ctl`: commands to a running gateway through its local control socket
//! (`[control] socket`, `tldv run --control PATH`).
//!
//! ```text
//! $ tldv ctl --socket /run/tldv/ctl reset-distance
//! {"message":"distance reset to 0","result":"done"}
//! $ tldv ctl calibrate start          # … drive straight …
//! $ tldv ctl calibrate stop           # applies yaw and pitch, kept in [control] state_file
//! $ tldv ctl status
//! {"result":"done","state":"ok","distance_m":12.3,"path_length_m":12.4,…}
//! ```
//!
//! Exit status 0 when the gateway answers `done`, 1 otherwise (refused, busy, no gateway).

use anyhow::{bail, Context, Result};
use std::io::{BufRead, Write};
use std::path::PathBuf;
use std::time::Duration;

/// The socket when neither `--socket` nor `TLDV_CONTROL` names one.
const DEFAULT_SOCKET: &str = "/run/tldv/ctl";

/// Flags of `tldv ctl`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The gateway's control socket [default: $TLDV_CONTROL, else /run/tldv/ctl].
    #[arg(long, value_name = "PATH")]
    socket: Option<PathBuf>,
    #[command(subcommand)]
    what: What,
}

#[derive(Debug, clap::Subcommand)]
enum What {
    /// Reset the distance and the path length to 0 (the start line).
    ResetDistance,
    /// Start, stop (apply) or cancel a mounting calibration.
    Calibrate {
        #[arg(value_enum)]
        action: Action,
    },
    /// The gateway's state as one JSON object.
    Status,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum Action {
    /// Start collecting straight driving.
    Start,
    /// Stop and apply the yaw and pitch found.
    Stop,
    /// Stop and keep the mounting.
    Cancel,
}

/// Run the subcommand.
pub fn run(args: Args) -> Result<()> {
    let socket = args
        .socket
        .or_else(|| std::env::var_os("TLDV_CONTROL").map(PathBuf::from))
        .unwrap_or_else(|| PathBuf::from(DEFAULT_SOCKET));
    let command = match args.what {
        What::ResetDistance => "reset-distance",
        What::Calibrate {
            action: Action::Start,
        } => "calibrate-start",
        What::Calibrate {
            action: Action::Stop,
        } => "calibrate-stop",
        What::Calibrate {
            action: Action::Cancel,
        } => "calibrate-cancel",
        What::Status => "status",
    };
    let mut conn = std::os::unix::net::UnixStream::connect(&socket).with_context(|| {
        format!(
            "cannot reach the gateway's control socket {} (is `tldv run` running with \
             [control] socket or --control?)",
            socket.display()
        )
    })?;
    conn.set_read_timeout(Some(Duration::from_secs(5)))?;
    let line = serde_json::json!({ "command": command }).to_string();
    conn.write_all(line.as_bytes())?;
    conn.write_all(b"\n")?;
    let mut reply = String::new();
    std::io::BufReader::new(conn)
        .read_line(&mut reply)
        .with_context(|| format!("no reply from {}", socket.display()))?;
    let reply = reply.trim();
    outln!("{reply}");
    let v: serde_json::Value =
        serde_json::from_str(reply).with_context(|| format!("not a JSON reply: {reply:?}"))?;
    match v.get("result").and_then(|r| r.as_str()) {
        Some("done") => Ok(()),
        Some(other) => bail!(
            "{command}: {other}: {}",
            v.get("message").and_then(|m| m.as_str()).unwrap_or("")
        ),
        None => bail!("{command}: a reply without a result: {reply}"),
    }
}
