//! Several heads on one body: the scenario's `[[heads]]` tables ([`HeadSpec`]), their
//! validation, and the single-head scenario each head runs ([`Scenario::for_head`]), with its
//! link ([`HeadLink`]: cable cuts and clock offset) that the simulator honours.
//!
//! A child of the scenario module (the `heads` field of [`Scenario`] is of its type, and it
//! builds scenarios), so that the two do not form a cycle between the files of `sim/`.
//!
//! ```toml
//! [[heads]]
//! name = "front"                  # [A-Za-z0-9_-]+, unique
//! mounting = { position_m = [1.4, 0.0, 0.45], yaw_deg = 0.5, pitch_deg = 0.3 }
//! seed = 7                        # default: the scenario's seed + 1000 · (index + 1)
//! snr_db = [0.0, 0.0, 0.0]        # overrides of the scenario's snr_db, [speckle], [dropouts]
//! speckle = { line_broadening = 0.007, amplitude_fading = 0.3 }
//! dropouts = { rate_hz = 0.5, mean_duration_s = 0.005 }
//! cuts = [{ from_s = 5.0, to_s = 7.0 }]   # silent in [from_s, to_s) of body time
//! clock_offset_s = 0.25           # this head's clock reads body time + 0.25 s
//! ```
//!
//! An override replaces the whole table: keys it leaves out take their defaults, not the
//! scenario's values.

use super::{Dropouts, Scenario, Speckle};
use crate::sim::SimError;
use crate::vehicle::MountingConfig;
use serde::{Deserialize, Serialize};

/// Most heads a scenario may carry.
pub const MAX_HEADS: usize = 16;

/// Longest head name, characters.
const MAX_NAME_LEN: usize = 32;

/// Largest clock offset of a head, seconds (about 116 days, like the longest scenario).
pub const MAX_CLOCK_OFFSET_S: f64 = 1e7;

/// One `[[heads]]` table: a head on the scenario's body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HeadSpec {
    /// The head's name (`[A-Za-z0-9_-]+`, unique): it names its files and its `--udp NAME=…`.
    pub name: String,
    /// Its true mounting (like the scenario's `[mounting]`); required (a missing key is a
    /// parse error naming `mounting`; keys missing inside it are 0).
    pub mounting: MountingConfig,
    /// Its RNG seed; default: the scenario's `seed` + 1000 · (index + 1), index 0-based.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// Its per-sample SNR per beam, dB; default: the scenario's `snr_db`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub snr_db: Option<Vec<f64>>,
    /// Its speckle; default: the scenario's `[speckle]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speckle: Option<Speckle>,
    /// Its dropouts; default: the scenario's `[dropouts]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dropouts: Option<Dropouts>,
    /// Cable cuts: the head is silent in each `[from_s, to_s)` of body time.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub cuts: Vec<Cut>,
    /// Its clock reads body time + this, seconds (`0 ≤ offset ≤` [`MAX_CLOCK_OFFSET_S`]).
    #[serde(default)]
    pub clock_offset_s: f64,
}

/// A cable cut: no record leaves the head in `[from_s, to_s)` of body time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Cut {
    /// Start of the silence, seconds of body time (inclusive).
    pub from_s: f64,
    /// End of the silence, seconds of body time (exclusive).
    pub to_s: f64,
}

/// How a head's records reach the receiver, set by [`Scenario::for_head`] (the default, for
/// a scenario without `[[heads]]`: no name, no cuts, no offset).
///
/// The simulator still synthesises the blocks inside a cut (the head keeps measuring, its
/// tone phase, speckle and RNG run on) but emits none of them, so the records after a cut
/// are those of an uncut run and the sequence numbers jump across it. The clock offset
/// shifts the records' timestamps only: the truth's `t_s` stays body time.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct HeadLink {
    /// The head's name (`None`: the scenario's only head).
    pub name: Option<String>,
    /// Its cable cuts, in order, not overlapping, within the scenario's duration.
    pub cuts: Vec<Cut>,
    /// Its clock offset, seconds (timestamp = body time + offset).
    pub clock_offset_s: f64,
}

impl HeadLink {
    /// Whether body time `t_s` falls in a cut.
    pub fn in_cut(&self, t_s: f64) -> bool {
        self.cuts.iter().any(|c| t_s >= c.from_s && t_s < c.to_s)
    }

    /// The head clock's reading at body time `t_s`, ns.
    pub fn timestamp_ns(&self, t_s: f64) -> u64 {
        ((t_s + self.clock_offset_s) * 1e9).round() as u64
    }

    /// Check the cuts and the offset against a scenario of `duration_s`.
    pub(super) fn check(&self, s: &Scenario, duration_s: f64) -> Result<(), SimError> {
        let o = self.clock_offset_s;
        if !(o.is_finite() && (0.0..=MAX_CLOCK_OFFSET_S).contains(&o)) {
            return Err(s.invalid(
                "clock_offset_s",
                format!(
                    "= {o} must be a finite number of seconds in [0, {MAX_CLOCK_OFFSET_S:e}] \
                     (a head clock cannot read before 0; offset the other heads instead)"
                ),
            ));
        }
        let mut prev_to = 0.0;
        for (j, c) in self.cuts.iter().enumerate() {
            let key = |k: &str| format!("cuts[{j}].{k}");
            if !(c.from_s.is_finite() && c.from_s >= 0.0) {
                return Err(s.invalid(key("from_s"), format!("= {} must be ≥ 0", c.from_s)));
            }
            if !(c.to_s.is_finite() && c.to_s > c.from_s) {
                return Err(s.invalid(
                    key("to_s"),
                    format!("= {} must be later than from_s = {}", c.to_s, c.from_s),
                ));
            }
            if c.to_s > duration_s {
                return Err(s.invalid(
                    key("to_s"),
                    format!("= {} lies beyond duration_s = {duration_s}", c.to_s),
                ));
            }
            if c.from_s < prev_to {
                return Err(s.invalid(
                    key("from_s"),
                    format!(
                        "= {} starts before the previous cut ends ({prev_to}): cuts must be \
                         in time order and not overlap",
                        c.from_s
                    ),
                ));
            }
            prev_to = c.to_s;
        }
        Ok(())
    }
}

/// Whether `name` is a plain head name: `[A-Za-z0-9_-]+`, at most [`MAX_NAME_LEN`] long.
fn plain_name(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= MAX_NAME_LEN
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
}

impl Scenario {
    /// The names of the `[[heads]]`, in file order (empty for a single-head scenario).
    pub fn head_names(&self) -> Vec<String> {
        self.heads.iter().map(|h| h.name.clone()).collect()
    }

    /// The single-head scenario head `name` runs: no `[[heads]]`, the head's mounting and
    /// seed, its overrides of `snr_db`, `[speckle]` and `[dropouts]` applied, and its cuts
    /// and clock offset in [`Scenario::link`]; validated (errors name the head, e.g.
    /// `scenario two_heads.toml [[heads]] rear: …`). An unknown name is an error listing
    /// the heads.
    pub fn for_head(&self, name: &str) -> Result<Scenario, SimError> {
        self.check_head_list()?;
        let Some(i) = self.heads.iter().position(|h| h.name == name) else {
            return Err(SimError::UnknownHead {
                file: self.origin(),
                name: name.to_string(),
                heads: if self.heads.is_empty() {
                    "none: the scenario has no [[heads]]".to_string()
                } else {
                    self.head_names().join(", ")
                },
            });
        };
        let h = &self.heads[i];
        let mut s = self.clone();
        s.heads.clear();
        s.origin = format!("{} [[heads]] {}", self.origin(), h.name);
        s.mounting = Some(h.mounting);
        s.seed = h
            .seed
            .unwrap_or_else(|| self.seed.wrapping_add(1000 * (i as u64 + 1)));
        if let Some(v) = &h.snr_db {
            s.snr_db.clone_from(v);
        }
        if let Some(v) = h.speckle {
            s.speckle = v;
        }
        if let Some(v) = h.dropouts {
            s.dropouts = v;
        }
        s.link = HeadLink {
            name: Some(h.name.clone()),
            cuts: h.cuts.clone(),
            clock_offset_s: h.clock_offset_s,
        };
        s.validate()?;
        Ok(s)
    }

    /// The `[[heads]]` list itself: at most [`MAX_HEADS`], plain unique names, and no
    /// top-level `[mounting]` (each head has its own).
    pub(super) fn check_head_list(&self) -> Result<(), SimError> {
        if self.heads.is_empty() {
            return Ok(());
        }
        if self.heads.len() > MAX_HEADS {
            return Err(self.invalid(
                "heads",
                format!("has {} heads; at most {MAX_HEADS}", self.heads.len()),
            ));
        }
        if self.mounting.is_some() {
            return Err(self.invalid(
                "mounting",
                "cannot be given with [[heads]]: give each head its own `mounting`",
            ));
        }
        for (i, h) in self.heads.iter().enumerate() {
            if !plain_name(&h.name) {
                return Err(self.invalid(
                    format!("heads[{i}].name"),
                    format!(
                        "= {:?} must be 1 to {MAX_NAME_LEN} of A-Z a-z 0-9 _ - (it names the \
                         head's files)",
                        h.name
                    ),
                ));
            }
            if let Some(j) = self.heads[..i].iter().position(|o| o.name == h.name) {
                return Err(self.invalid(
                    format!("heads[{i}].name"),
                    format!("= {:?} is already the name of heads[{j}]", h.name),
                ));
            }
        }
        Ok(())
    }

    /// Every head's scenario is valid (run by [`Scenario::validate`] when there are heads).
    pub(super) fn check_heads(&self) -> Result<(), SimError> {
        self.check_head_list()?;
        for h in &self.heads {
            self.for_head(&h.name)?;
        }
        Ok(())
    }
}
