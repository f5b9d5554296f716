//! What the command channels hand the service loop: a request of `tldv ctl` in flight
//! ([`Pending`]). Shared by the control socket ([`super::control`]) and the input events
//! ([`super::input::InputEvent::Control`]), which do not know each other.

use serde::{Deserialize, Serialize};
use tokio::sync::oneshot;

/// A request from `tldv ctl`.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct Request {
    /// `reset-distance`, `calibrate-start`, `calibrate-stop`, `calibrate-cancel`, `status`.
    pub command: String,
}

/// One request and where its reply goes.
#[derive(Debug)]
pub struct Pending {
    /// The request line, parsed (or why it did not parse).
    pub request: Result<Request, String>,
    /// The reply line.
    pub reply: oneshot::Sender<String>,
}
