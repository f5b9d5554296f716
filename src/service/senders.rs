//! Sender control for the network inputs: which peer's records reach the pipeline.
//!
//! Two rules, applied in this order to every UDP datagram and every TCP connection:
//! 1. `input.allowed_senders` (addresses or CIDR ranges, IPv4 and IPv6): when the list is
//!    not empty, a peer outside it is rejected outright.
//! 2. One head at a time: the first peer (address and port) that delivers a *valid* record
//!    becomes the head; records from any other peer are rejected until the head has been
//!    silent for the staleness timeout (`gating.input_timeout_ms`), after which the next
//!    peer with a valid record takes over. A peer's malformed records never make it the
//!    head (they are counted as malformed, not as rejected).
//!
//! Rejections are counted (`TLDV_Quality.RejectedSenders`, page 3, next to
//! `MalformedInputs`) and logged at a limited rate by the caller. Pure: peers and times
//! come in as arguments.
//!
//! ```toml
//! [input]
//! allowed_senders = ["192.168.10.20", "10.1.0.0/16", "fd00::/8"]
//! ```

use crate::app::ip_range::IpRange;
use std::net::SocketAddr;
use std::time::{Duration, Instant};

/// Why a peer was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejection {
    /// Outside `input.allowed_senders`.
    NotAllowed,
    /// Another peer is the head and has not been silent for the staleness timeout.
    NotTheHead {
        /// The current head.
        head: SocketAddr,
    },
}

impl std::fmt::Display for Rejection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Rejection::NotAllowed => write!(f, "not in input.allowed_senders"),
            Rejection::NotTheHead { head } => write!(f, "{head} is the head"),
        }
    }
}

/// The sender gate: allowed ranges plus the current head.
#[derive(Debug, Clone)]
pub struct SenderGate {
    allowed: Vec<IpRange>,
    stale_after: Duration,
    head: Option<(SocketAddr, Instant)>,
    /// Datagrams and connections rejected so far.
    pub rejected: u64,
}

impl SenderGate {
    /// A gate admitting `allowed` (empty: any address), with the head released after
    /// `stale_after` of silence.
    pub fn new(allowed: Vec<IpRange>, stale_after: Duration) -> Self {
        SenderGate {
            allowed,
            stale_after,
            head: None,
            rejected: 0,
        }
    }

    /// The current head, if one delivered a valid record within the staleness timeout.
    pub fn head(&self, now: Instant) -> Option<SocketAddr> {
        self.head
            .filter(|(_, t)| now.saturating_duration_since(*t) <= self.stale_after)
            .map(|(p, _)| p)
    }

    /// May `peer`'s record at `now` be decoded? A rejection is counted.
    pub fn check(&mut self, peer: SocketAddr, now: Instant) -> Result<(), Rejection> {
        let r = self.check_quietly(peer, now);
        if r.is_err() {
            self.rejected += 1;
        }
        r
    }

    fn check_quietly(&self, peer: SocketAddr, now: Instant) -> Result<(), Rejection> {
        if !self.allowed.is_empty() && !self.allowed.iter().any(|r| r.contains(peer.ip())) {
            return Err(Rejection::NotAllowed);
        }
        match self.head(now) {
            Some(head) if head != peer => Err(Rejection::NotTheHead { head }),
            _ => Ok(()),
        }
    }

    /// `peer` delivered a valid record at `now`: it is (or stays) the head. Returns `true`
    /// when the head changed (a new head, or a takeover after the old one went silent).
    pub(crate) fn on_valid(&mut self, peer: SocketAddr, now: Instant) -> bool {
        let changed = self.head(now) != Some(peer);
        self.head = Some((peer, now));
        changed
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::app::ip_range::parse_allowed;

    fn sa(s: &str) -> SocketAddr {
        s.parse().unwrap()
    }

    #[test]
    fn first_valid_sender_is_the_head_until_it_goes_silent() {
        let t0 = Instant::now();
        let ms = Duration::from_millis;
        let (head, other) = (sa("127.0.0.1:4000"), sa("127.0.0.2:4000"));
        let mut g = SenderGate::new(Vec::new(), ms(50));
        // Before any valid record everyone may try.
        assert_eq!(g.check(other, t0), Ok(()));
        assert_eq!(g.check(head, t0), Ok(()));
        assert!(g.on_valid(head, t0));
        assert_eq!(
            g.check(other, t0 + ms(10)),
            Err(Rejection::NotTheHead { head })
        );
        assert_eq!(g.check(head, t0 + ms(10)), Ok(()));
        assert!(!g.on_valid(head, t0 + ms(10)));
        assert_eq!(g.rejected, 1);
        // 50 ms after the head's last valid record it is still the head; after that it is not.
        assert!(g.check(other, t0 + ms(60)).is_err());
        assert_eq!(g.check(other, t0 + ms(61)), Ok(()));
        assert!(g.on_valid(other, t0 + ms(61)));
        assert!(g.check(head, t0 + ms(70)).is_err());
        assert_eq!(g.rejected, 3);
    }

    #[test]
    fn the_allowed_list_is_checked_first() {
        let t0 = Instant::now();
        let allowed = parse_allowed(&["127.0.0.1".into(), "10.0.0.0/8".into()]).unwrap();
        let mut g = SenderGate::new(allowed, Duration::from_millis(50));
        assert_eq!(g.check(sa("127.0.0.2:1"), t0), Err(Rejection::NotAllowed));
        assert_eq!(g.check(sa("10.9.8.7:1"), t0), Ok(()));
        assert_eq!(g.check(sa("127.0.0.1:9"), t0), Ok(()));
        assert_eq!(g.rejected, 1);
        let e = parse_allowed(&["10.0.0.0/8".into(), "nope".into()]).unwrap_err();
        assert!(e.contains("nope"), "{e}");
    }
}
