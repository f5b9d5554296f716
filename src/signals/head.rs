//! The laser-head input message `TLDV_HeadDoppler`: its requirements and
//! [`HeadDopplerDecoder`], which also enforces the head's per-beam counter (a repeated
//! counter is a stale or duplicated frame: [`HeadFrameError::RepeatedCounter`]).

use super::table::FLAG;
use super::{check_requirements, msg_index, page_of, sig};
use crate::codec::{Database, DbcError, FrameError, MessagePlan, SignalRequirement};
use embedded_can::{Frame, Id};
use thiserror::Error;

/// Name of the laser-head input message.
pub const HEAD_DOPPLER: &str = "TLDV_HeadDoppler";

/// The laser-head input signals per beam: (frequency, SNR, validity bit).
const HEAD_BEAMS: [(&str, &str, &str); 3] = [
    ("Head1_Freq", "Head1_Snr", "Head1_Valid"),
    ("Head2_Freq", "Head2_Snr", "Head2_Valid"),
    ("Head3_Freq", "Head3_Snr", "Head3_Valid"),
];

/// The laser-head input's per-beam counter.
const HEAD_COUNTER: &str = "HeadCounter";

/// Requirements of the laser-head input message (derived from its signal names).
pub fn head_requirements() -> Vec<SignalRequirement> {
    let req = |signal, (min, max), resolution| SignalRequirement {
        message: HEAD_DOPPLER,
        signal,
        min,
        max,
        resolution,
    };
    let mut out: Vec<_> = HEAD_BEAMS
        .iter()
        .flat_map(|&(freq, snr, valid)| {
            [
                req(freq, (-50e6, 50e6), 1.0),
                req(snr, (0.0, 50.0), 0.5),
                req(valid, FLAG, 1.0),
            ]
        })
        .collect();
    out.push(req(HEAD_COUNTER, (0.0, 15.0), 1.0));
    out
}

/// Why a `TLDV_HeadDoppler` frame was refused.
#[derive(Debug, Error)]
pub enum HeadFrameError {
    /// The frame does not decode (another ID, short, an unknown beam page).
    #[error(transparent)]
    Codec(#[from] FrameError),
    /// The same per-beam counter twice in a row: a stale or duplicated input frame.
    #[error("{message}: beam {beam} counter {counter} repeated (stale or duplicated frame)")]
    RepeatedCounter {
        /// Message name.
        message: String,
        /// Beam index (0-based).
        beam: usize,
        /// The repeated counter value.
        counter: u8,
    },
}

/// One decoded `TLDV_HeadDoppler` frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeadDoppler {
    /// Beam index, 0-based (0..=2).
    pub beam: usize,
    /// Signed Doppler frequency, Hz.
    pub doppler_hz: f64,
    /// SNR in dB (`None`: NA raw).
    pub snr_db: Option<f64>,
    /// The head's validity bit.
    pub valid: bool,
    /// The head's per-beam counter.
    pub counter: u8,
    /// Frames of this beam lost since the previous one (0 on the first frame).
    pub missed: u8,
}

/// Decoder of `TLDV_HeadDoppler` frames for the service's CAN input.
#[derive(Debug, Clone)]
pub struct HeadDopplerDecoder {
    plan: MessagePlan,
    counter: usize,
    beams: [(u64, usize, usize, usize); 3],
    last: [Option<u8>; 3],
}

impl HeadDopplerDecoder {
    /// Resolve the message in `db`, checking [`head_requirements`].
    pub fn new(db: &Database) -> Result<Self, DbcError> {
        check_requirements(db, &head_requirements())?;
        let plan = db.messages()[msg_index(db, HEAD_DOPPLER)?].clone();
        let mut beams = [(0, 0, 0, 0); 3];
        for (slot, (freq, snr, valid)) in beams.iter_mut().zip(HEAD_BEAMS) {
            *slot = (
                page_of(&plan, freq)?.1,
                sig(&plan, freq)?,
                sig(&plan, snr)?,
                sig(&plan, valid)?,
            );
        }
        Ok(Self {
            counter: sig(&plan, HEAD_COUNTER)?,
            plan,
            beams,
            last: [None; 3],
        })
    }

    /// CAN identifier of the input message.
    pub fn id(&self) -> Id {
        self.plan.id
    }

    /// Decode one frame. Errors: another ID, a short frame, a multiplexer value naming no
    /// beam, or a counter equal to the previous one of the same beam (stale/duplicate).
    pub fn decode(&mut self, frame: &impl Frame) -> Result<HeadDoppler, HeadFrameError> {
        if crate::codec::raw_id(frame.id()) != crate::codec::raw_id(self.plan.id) {
            return Err(FrameError::WrongId {
                message: self.plan.name.clone(),
                id: crate::codec::raw_id(frame.id()).0,
            }
            .into());
        }
        let data = frame.data();
        let mux = self.plan.check_payload(data)?;
        let beam = self
            .beams
            .iter()
            .position(|b| Some(b.0) == mux)
            .ok_or_else(|| FrameError::UnknownMux {
                message: self.plan.name.clone(),
                value: mux.unwrap_or(0),
            })?;
        let (_, fi, si, vi) = self.beams[beam];
        let sg = &self.plan.signals;
        let cs = &sg[self.counter];
        let counter = cs.decode_raw(data) as u8;
        let modulo = 1u16 << cs.len.min(8);
        let missed = match self.last[beam] {
            None => 0,
            Some(prev) => {
                let delta = (u16::from(counter) + modulo - u16::from(prev)) % modulo;
                if delta == 0 {
                    return Err(HeadFrameError::RepeatedCounter {
                        message: self.plan.name.clone(),
                        beam,
                        counter,
                    });
                }
                (delta - 1) as u8
            }
        };
        self.last[beam] = Some(counter);
        Ok(HeadDoppler {
            beam,
            doppler_hz: sg[fi].phys_from_raw(sg[fi].decode_raw(data)),
            snr_db: sg[si].decode(data),
            valid: sg[vi].decode_raw(data) != 0,
            counter,
            missed,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::{make_id, CanFrame};
    use crate::signals::DEFAULT_DBC;

    fn hex(f: &CanFrame) -> String {
        f.data().iter().map(|b| format!("{b:02X}")).collect()
    }

    #[test]
    fn head_doppler_decoder() {
        let db = Database::from_dbc_str(DEFAULT_DBC).unwrap();
        let mut dec = HeadDopplerDecoder::new(&db).unwrap();
        let m = db.message_by_name(HEAD_DOPPLER).unwrap();
        let mk = |beam: u64, counter: u64, hz: f64| {
            let mut f = m.new_frame();
            let sg = &m.signals;
            let n = beam + 1;
            let d = f.data_mut();
            sg[m.signal_index("HeadBeam").unwrap()].encode_raw(d, beam);
            sg[m.signal_index("HeadCounter").unwrap()].encode_raw(d, counter);
            sg[m.signal_index(&format!("Head{n}_Freq")).unwrap()]
                .encode(d, hz)
                .unwrap();
            sg[m.signal_index(&format!("Head{n}_Snr")).unwrap()]
                .encode(d, 30.0)
                .unwrap();
            sg[m.signal_index(&format!("Head{n}_Valid")).unwrap()].encode_raw(d, 1);
            f
        };
        let f = mk(1, 5, 7.25e6);
        // The frame shown in the module docs.
        assert_eq!(hex(&f), "5150A06E00A00100");
        let h = dec.decode(&f).unwrap();
        assert_eq!(
            (h.beam, h.doppler_hz, h.snr_db, h.valid, h.counter, h.missed),
            (1, 7.25e6, Some(30.0), true, 5, 0)
        );
        assert!(matches!(
            dec.decode(&f),
            Err(HeadFrameError::RepeatedCounter {
                beam: 1,
                counter: 5,
                ..
            })
        ));
        assert_eq!(dec.decode(&mk(1, 8, -1.0)).unwrap().missed, 2);
        assert_eq!(dec.decode(&mk(1, 0, -1.0)).unwrap().missed, 7);
        let short = CanFrame::new_data(m.id, &[0x01, 0, 0]).unwrap();
        assert!(matches!(
            dec.decode(&short),
            Err(HeadFrameError::Codec(FrameError::ShortFrame {
                len: 3,
                need: 8,
                ..
            }))
        ));
        let bad = CanFrame::new_data(m.id, &[0x07, 0, 0, 0, 0, 0, 0, 0]).unwrap();
        assert!(matches!(
            dec.decode(&bad),
            Err(HeadFrameError::Codec(FrameError::UnknownMux {
                value: 7,
                ..
            }))
        ));
        let other = CanFrame::new_data(make_id(0x300, false).unwrap(), &[0; 8]).unwrap();
        assert!(matches!(
            dec.decode(&other),
            Err(HeadFrameError::Codec(FrameError::WrongId { id: 0x300, .. }))
        ));
    }
}
