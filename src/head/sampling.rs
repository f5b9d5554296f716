//! The head's sampling mode — how the sign of the Doppler shift is recovered
//! ([`SamplingMode`]) and, for real unsigned samples, the sign assumed per beam — as a value
//! that travels with the data: what a simulated scenario samples with, what a recording
//! carries in its header (`sampling` text, see [`crate::head::protocol::recording`]), and how it
//! takes the place of the config's `dsp.direction` / `input.sign_pattern`.
//!
//! A recording made by `tldv simulate --out` of a real-sample scenario therefore replays
//! with the default config; a config that sets a real-sample `dsp.direction` keeps it (the
//! installation knows best), and a recording without the text (a capture of a live head, a
//! version-1 file) leaves the config as it is.

use crate::head::protocol::recording::RecordingReader;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::Path;
use thiserror::Error;

/// How the head samples the beat signal, and so how the sign of the Doppler shift is
/// recovered (DESIGN §1): the one sampling-mode type of the DSP, the ambiguity resolver
/// (its aliasing maths is in `crate::ambiguity`), the design check, the simulator and
/// recordings.
///
/// In TOML (`dsp.direction`, a recording's `sampling` text): `"iq"`, `"real-unsigned"`,
/// `{ real-shift = { shift_hz = 2.5e6 } }`; the long form `{ real-unsigned = { assumed_sign =
/// "positive" } }` is read too (the sign per beam is the config's `input.sign_pattern`, see
/// [`crate::dsp::EstimatorConfig::assumed_sign`]). Scenarios spell it `mode = "iq" | "real" |
/// "real_unsigned"` with `shift_hz` beside it (see `crate::sim::Scenario`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum SamplingMode {
    /// Complex I/Q samples: signed over ±fs/2, known modulo fs.
    Iq,
    /// Real samples with a known optical (Bragg) shift: Doppler = f_peak − shift_hz; folded at
    /// 0 and fs/2 around the shift.
    RealShift {
        /// Optical frequency shift in Hz (zero speed sits here), 0 < shift < fs/2.
        shift_hz: f64,
    },
    /// Real samples, no shift: |Doppler| only, folded at 0 and fs/2; the sign is assumed
    /// (and flagged).
    RealUnsigned,
}

/// The table forms of [`SamplingMode`], as serde derives them (their errors name the fields).
#[derive(Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
enum ModeTable {
    Iq,
    RealShift {
        shift_hz: f64,
    },
    RealUnsigned {
        /// Read so that a bad sign is an error; the sign per beam is
        /// `EstimatorConfig::assumed_sign`'s, from `input.sign_pattern`.
        #[allow(dead_code)]
        assumed_sign: Sign,
    },
}

impl<'de> Deserialize<'de> for SamplingMode {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = SamplingMode;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str(
                    "\"iq\", \"real-unsigned\", { real-shift = { shift_hz = … } } or \
                     { real-unsigned = { assumed_sign = \"positive\" | \"negative\" } }",
                )
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<SamplingMode, E> {
                match v {
                    "iq" => Ok(SamplingMode::Iq),
                    "real-unsigned" => Ok(SamplingMode::RealUnsigned),
                    "real-shift" => Err(E::custom(
                        "real-shift needs its shift: { real-shift = { shift_hz = … } }",
                    )),
                    other => Err(E::unknown_variant(
                        other,
                        &["iq", "real-shift", "real-unsigned"],
                    )),
                }
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                m: A,
            ) -> Result<SamplingMode, A::Error> {
                let t = ModeTable::deserialize(serde::de::value::MapAccessDeserializer::new(m))?;
                Ok(match t {
                    ModeTable::Iq => SamplingMode::Iq,
                    ModeTable::RealShift { shift_hz } => SamplingMode::RealShift { shift_hz },
                    ModeTable::RealUnsigned { .. } => SamplingMode::RealUnsigned,
                })
            }
        }
        d.deserialize_any(V)
    }
}

impl Default for SamplingMode {
    /// I/Q, the default `dsp.direction` (as `config/default.toml` documents it; a config
    /// that leaves the key out got real unsigned before).
    fn default() -> Self {
        SamplingMode::Iq
    }
}

impl SamplingMode {
    /// True for the real-sample modes.
    pub fn is_real(self) -> bool {
        !matches!(self, SamplingMode::Iq)
    }
}

/// For people: `iq`, `real with a 2.5 MHz shift`, `real-unsigned`.
impl fmt::Display for SamplingMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            SamplingMode::Iq => f.write_str("iq"),
            SamplingMode::RealShift { shift_hz } => {
                write!(f, "real with a {} MHz shift", shift_hz / 1e6)
            }
            SamplingMode::RealUnsigned => f.write_str("real-unsigned"),
        }
    }
}

/// The sampling of a recorded or simulated head as a recording's header carries it: the
/// mode and, for real unsigned samples, the sign assumed per beam.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SamplingHeader {
    /// How the head sampled (the header's key is `direction`).
    pub direction: SamplingMode,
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

impl SamplingHeader {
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
    pub fn apply(&self, direction: &mut SamplingMode, signs: &mut Vec<Sign>) -> bool {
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

/// Sign of a Doppler shift.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Sign {
    /// Positive Doppler shift.
    Positive,
    /// Negative Doppler shift.
    Negative,
}

/// For people: `+` or `−`.
impl fmt::Display for Sign {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Sign::Positive => "+",
            Sign::Negative => "−",
        })
    }
}

impl Sign {
    /// +1.0 or −1.0.
    pub fn factor(self) -> f64 {
        match self {
            Sign::Positive => 1.0,
            Sign::Negative => -1.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_text_round_trips_and_names_mistakes() {
        let s = SamplingHeader {
            direction: SamplingMode::RealShift { shift_hz: 2.5e6 },
            sign_pattern: None,
        };
        let text = s.to_header_text();
        assert_eq!(SamplingHeader::from_header_text(&text).unwrap(), Some(s));
        assert_eq!(SamplingHeader::from_header_text("").unwrap(), None);
        // What earlier versions wrote for real unsigned samples still reads.
        let old = "direction = { real-unsigned = { assumed_sign = \"positive\" } }\n\
                   sign_pattern = [\"negative\", \"positive\", \"positive\"]";
        let h = SamplingHeader::from_header_text(old).unwrap().unwrap();
        assert_eq!(h.direction, SamplingMode::RealUnsigned);
        assert_eq!(h.sign_pattern.map(|p| p.len()), Some(3));
        let e = SamplingHeader::from_header_text("direction = \"sideways\"").unwrap_err();
        assert!(e.to_string().contains("sideways"), "{e}");
        assert!(SamplingHeader::from_header_text("directoin = \"iq\"").is_err());
    }

    #[test]
    fn a_real_config_mode_wins_and_iq_gives_way() {
        let rec = SamplingHeader {
            direction: SamplingMode::RealUnsigned,
            sign_pattern: Some(vec![Sign::Positive, Sign::Negative, Sign::Positive]),
        };
        let mut d = SamplingMode::Iq;
        let mut signs = vec![Sign::Negative, Sign::Positive, Sign::Positive];
        assert!(rec.apply(&mut d, &mut signs));
        assert_eq!(d, rec.direction);
        assert_eq!(Some(&signs), rec.sign_pattern.as_ref());
        let mut d = SamplingMode::RealShift { shift_hz: 1e6 };
        let mut signs = vec![Sign::Negative; 3];
        assert!(!rec.apply(&mut d, &mut signs));
        assert_eq!(d, SamplingMode::RealShift { shift_hz: 1e6 });
        assert_eq!(signs, vec![Sign::Negative; 3]);
    }

    #[test]
    fn built_in_scenarios_sample_as_they_say() {
        for (name, want) in [
            ("straight", SamplingMode::Iq),
            ("cornering", SamplingMode::RealShift { shift_hz: 12.5e6 }),
            ("standstill", SamplingMode::RealShift { shift_hz: 2.5e6 }),
        ] {
            let sc = crate::app::assemble::load_scenario(name).unwrap();
            let s = sc.sampling_header();
            assert_eq!((s.direction, s.sign_pattern), (want, None), "{name}");
        }
        // Real unsigned: the forward signs of the Janus head (beam 1 looks back), which is
        // what config/default.toml's input.sign_pattern says.
        let s = crate::app::assemble::load_scenario("bumpy")
            .unwrap()
            .sampling_header();
        assert!(s.direction == SamplingMode::RealUnsigned);
        let default = crate::app::config::Config::default().input.sign_pattern;
        assert_eq!(s.sign_pattern, Some(default));
    }
}
