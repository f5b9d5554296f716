//! The head's sampling mode — how the sign of the Doppler shift is recovered
//! ([`Direction`]) and, for real unsigned samples, the sign assumed per beam — as a value
//! that travels with the data: what a simulated scenario samples with, what a recording
//! carries in its header (`sampling` text, see [`crate::protocol::recording`]), and how it
//! takes the place of the config's `dsp.direction` / `input.sign_pattern`.
//!
//! A recording made by `tldv simulate --out` of a real-sample scenario therefore replays
//! with the default config; a config that sets a real-sample `dsp.direction` keeps it (the
//! installation knows best), and a recording without the text (a capture of a live head, a
//! version-1 file) leaves the config as it is.

use crate::dsp::{Direction, Sign};
use crate::protocol::recording::RecordingReader;
use serde::{Deserialize, Serialize};
use std::path::Path;
use thiserror::Error;

/// A sampling mode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sampling {
    /// How the sign of the shift is recovered.
    pub direction: Direction,
    /// Real unsigned only: the sign each beam's Doppler has when driving forward (the
    /// config's `input.sign_pattern`); `None` keeps the config's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sign_pattern: Option<Vec<Sign>>,
}

/// A recording's sampling text that does not parse.
#[derive(Debug, Error)]
#[error("recording {path}: its header's sampling text is not a sampling mode")]
pub struct SamplingError {
    /// The recording.
    pub path: String,
    /// The TOML error.
    #[source]
    pub source: toml::de::Error,
}

impl Sampling {
    /// The mode of a scenario's simulated head; the signs are those of each beam's Doppler
    /// when its geometry drives forward.
    pub fn of_scenario(sc: &crate::sim::Scenario) -> Self {
        use crate::sim::Mode;
        let direction = match sc.mode {
            Mode::Iq => Direction::Iq,
            Mode::Real => Direction::RealShift {
                shift_hz: sc.shift_hz,
            },
            Mode::RealUnsigned => Direction::RealUnsigned {
                assumed_sign: Sign::Positive,
            },
        };
        let sign_pattern = match (direction, sc.geometry.build()) {
            (Direction::RealUnsigned { .. }, Ok(g)) => Some(
                g.forward(
                    &nalgebra::Vector3::new(1.0, 0.0, 0.0),
                    &crate::geometry::Attitude::default(),
                )
                .iter()
                .map(|&f| {
                    if f < 0.0 {
                        Sign::Negative
                    } else {
                        Sign::Positive
                    }
                })
                .collect(),
            ),
            _ => None,
        };
        Sampling {
            direction,
            sign_pattern,
        }
    }

    /// The header text of a recording (a TOML table).
    pub fn to_header_text(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// Parse a header text; an empty text is `None` (not recorded).
    pub(crate) fn from_header_text(text: &str) -> Result<Option<Self>, toml::de::Error> {
        if text.trim().is_empty() {
            return Ok(None);
        }
        toml::from_str(text).map(Some)
    }

    /// The sampling mode recorded in the header of the recording at `path`. A file that
    /// cannot be opened or whose header does not read gives `Ok(None)`: the input reports
    /// that when it opens the file. A sampling text that does not parse is an error.
    pub(crate) fn of_recording(path: &Path) -> Result<Option<Self>, SamplingError> {
        let Ok(file) = std::fs::File::open(path) else {
            return Ok(None);
        };
        let Ok(reader) = RecordingReader::new(std::io::BufReader::new(file)) else {
            return Ok(None);
        };
        Self::from_header_text(&reader.info().sampling).map_err(|source| SamplingError {
            path: path.display().to_string(),
            source,
        })
    }

    /// Apply to a configured mode: `dsp.direction` (`direction`) and `input.sign_pattern`
    /// (`signs`). The config's `"iq"` (the default) gives way to a real-sample mode — real
    /// samples cannot be read as I/Q anyway — and a real-sample mode set in the config wins.
    /// Returns whether this mode was taken.
    pub fn apply(&self, direction: &mut Direction, signs: &mut Vec<Sign>) -> bool {
        if direction.is_real() {
            return false;
        }
        *direction = self.direction;
        if let Some(p) = &self.sign_pattern {
            signs.clone_from(p);
        }
        true
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn header_text_round_trips_and_names_mistakes() {
        let s = Sampling {
            direction: Direction::RealShift { shift_hz: 2.5e6 },
            sign_pattern: None,
        };
        let text = s.to_header_text();
        assert_eq!(Sampling::from_header_text(&text).unwrap(), Some(s));
        assert_eq!(Sampling::from_header_text("").unwrap(), None);
        let e = Sampling::from_header_text("direction = \"sideways\"").unwrap_err();
        assert!(e.to_string().contains("sideways"), "{e}");
        assert!(Sampling::from_header_text("directoin = \"iq\"").is_err());
    }

    #[test]
    fn a_real_config_mode_wins_and_iq_gives_way() {
        let rec = Sampling {
            direction: Direction::RealUnsigned {
                assumed_sign: Sign::Positive,
            },
            sign_pattern: Some(vec![Sign::Positive, Sign::Negative, Sign::Positive]),
        };
        let mut d = Direction::Iq;
        let mut signs = vec![Sign::Negative, Sign::Positive, Sign::Positive];
        assert!(rec.apply(&mut d, &mut signs));
        assert_eq!(d, rec.direction);
        assert_eq!(Some(&signs), rec.sign_pattern.as_ref());
        let mut d = Direction::RealShift { shift_hz: 1e6 };
        let mut signs = vec![Sign::Negative; 3];
        assert!(!rec.apply(&mut d, &mut signs));
        assert_eq!(d, Direction::RealShift { shift_hz: 1e6 });
        assert_eq!(signs, vec![Sign::Negative; 3]);
    }

    #[test]
    fn built_in_scenarios_sample_as_they_say() {
        for (name, want) in [
            ("straight", Direction::Iq),
            ("cornering", Direction::RealShift { shift_hz: 12.5e6 }),
            ("standstill", Direction::RealShift { shift_hz: 2.5e6 }),
        ] {
            let sc = crate::assemble::load_scenario(name).unwrap();
            let s = Sampling::of_scenario(&sc);
            assert_eq!((s.direction, s.sign_pattern), (want, None), "{name}");
        }
        // Real unsigned: the forward signs of the Janus head (beam 1 looks back), which is
        // what config/default.toml's input.sign_pattern says.
        let s = Sampling::of_scenario(&crate::assemble::load_scenario("bumpy").unwrap());
        assert!(matches!(s.direction, Direction::RealUnsigned { .. }));
        let default = crate::config::Config::default().input.sign_pattern;
        assert_eq!(s.sign_pattern, Some(default));
    }
}
