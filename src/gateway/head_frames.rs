//! `TLDV_HeadDoppler` frames (one per beam, from a laser head on a sensor bus) → measurements.

use super::tracker::Measurement;
use crate::codec::{CanFrame, Database, DbcError};
use crate::head::protocol::record::{encode_doppler, DopplerBeam, Meta};
use crate::head::protocol::{ProtocolError, MAX_BEAMS};
use crate::signals::{HeadDopplerDecoder, HeadFrameError};

/// Assembles `TLDV_HeadDoppler` frames (one per beam) into measurements.
#[derive(Debug)]
pub struct HeadAssembler {
    decoder: HeadDopplerDecoder,
    current: Measurement,
    seen: [bool; 3],
    sequence: u64,
}

impl HeadAssembler {
    /// An assembler for the DBC's `TLDV_HeadDoppler` (3 beams).
    pub fn new(db: &Database) -> Result<Self, DbcError> {
        Ok(HeadAssembler {
            decoder: HeadDopplerDecoder::new(db)?,
            current: Measurement::empty(3, 0, 0),
            seen: [false; 3],
            sequence: 0,
        })
    }

    /// Identifier of `TLDV_HeadDoppler`: the only frames of a shared bus that are the head's.
    pub fn id(&self) -> embedded_can::Id {
        self.decoder.id()
    }

    /// Feed one frame received at `t_ns`. A measurement is complete when every beam has
    /// reported; a beam reporting twice before that closes the set early, with the missing
    /// beams invalid. Lost frames (counter jumps) advance the sequence number, so the tracker
    /// counts them as gaps.
    pub fn push(
        &mut self,
        frame: &CanFrame,
        t_ns: u64,
    ) -> Result<Option<Measurement>, HeadFrameError> {
        let hd = self.decoder.decode(frame)?;
        let mut done = None;
        if self.seen[hd.beam] {
            done = Some(self.current);
            self.seen = [false; 3];
        }
        if !self.seen.iter().any(|s| *s) {
            self.sequence += 1 + u64::from(hd.missed);
            self.current = Measurement::empty(3, t_ns, self.sequence);
        }
        let b = hd.beam;
        self.current.doppler_hz[b] = hd.doppler_hz;
        self.current.valid[b] = hd.valid && hd.doppler_hz.is_finite();
        self.current.snr_db[b] = hd.snr_db;
        self.seen[b] = true;
        if self.seen.iter().all(|s| *s) {
            self.seen = [false; 3];
            return Ok(Some(self.current));
        }
        Ok(done)
    }
}

/// `m`, a measurement a CAN head's frames assembled, as the Doppler record a laser head
/// would have sent for it (what `tldv run --record` writes for a `can:` head, and what
/// `tldv-replay offline` turns back into the same measurement): sequence and head time as
/// assembled, no sample rate (none is known: no alias is considered, as live), an invalid
/// beam at 0 Hz by the protocol's convention, and an SNR the frame had as NA as "no SNR"
/// (Doppler flag bit 2: NA again on the bus when replayed, not 0 dB).
pub fn doppler_record(m: &Measurement, out: &mut Vec<u8>) -> Result<usize, ProtocolError> {
    // On the stack: this runs for every measurement of a recorded CAN head.
    let beams: [DopplerBeam; MAX_BEAMS] = std::array::from_fn(|b| DopplerBeam {
        frequency_hz: if m.valid[b] { m.doppler_hz[b] } else { 0.0 },
        snr_db: m.snr_db[b].map_or(f32::NAN, |s| s as f32),
        valid: m.valid[b],
        sign_assumed: false,
    });
    let meta = Meta {
        sequence: m.sequence,
        timestamp_ns: m.head_time_ns,
        sample_rate_hz: 0.0,
        n: 1,
    };
    encode_doppler(&meta, &beams[..m.beams.min(MAX_BEAMS)], out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::signals::DEFAULT_DBC;

    fn head_frame(db: &Database, beam: usize, counter: u8, hz: f64, valid: bool) -> CanFrame {
        let plan = db.message_by_name("TLDV_HeadDoppler").unwrap();
        let mut data = [0u8; 8];
        let n = beam + 1;
        let set = |data: &mut [u8; 8], name: &str, v: f64| {
            let s = &plan.signals[plan.signal_index(name).unwrap()];
            s.encode(data, v).unwrap();
        };
        set(&mut data, "HeadBeam", beam as f64);
        set(&mut data, "HeadCounter", f64::from(counter));
        set(&mut data, &format!("Head{n}_Freq"), hz);
        set(&mut data, &format!("Head{n}_Snr"), 30.0);
        set(
            &mut data,
            &format!("Head{n}_Valid"),
            if valid { 1.0 } else { 0.0 },
        );
        CanFrame::new_data(plan.id, &data).unwrap()
    }

    #[test]
    fn head_frames_assemble_into_measurements() {
        let db = Database::from_dbc_str(DEFAULT_DBC).unwrap();
        let mut asm = HeadAssembler::new(&db).unwrap();
        let f = [-7.0e6, 7.2e6, 7.1e6];
        // Beam `beam`'s frame (counter, valid) at head time `t`: the measurement it completes.
        let mut push = |beam: usize, counter: u8, valid: bool, t: u64| {
            asm.push(&head_frame(&db, beam, counter, f[beam], valid), t)
                .unwrap()
        };
        // A complete set of three beams → one measurement, exact to the 1 Hz DBC step.
        assert!(push(0, 1, true, 10).is_none());
        assert!(push(1, 1, true, 11).is_none());
        let m = push(2, 1, true, 12).unwrap();
        assert_eq!(m.head_time_ns, 10);
        assert_eq!(&m.valid[..3], &[true; 3]);
        for (got, want) in m.doppler_hz.iter().zip(f) {
            assert!((got - want).abs() <= 0.5);
        }
        // Beam 3 lost: beam 1 reporting again closes the set early with beam 3 invalid.
        assert!(push(0, 2, true, 20).is_none());
        assert!(push(1, 2, false, 21).is_none());
        let early = push(0, 3, true, 30).unwrap();
        assert_eq!(&early.valid[..3], &[true, false, false]);
        assert_eq!(early.sequence, m.sequence + 1);
        // A counter jump of beam 1 (3 → 6: two frames lost) advances the sequence by 3, so
        // the tracker counts the gap.
        push(1, 3, true, 31);
        push(2, 3, true, 32);
        push(0, 6, true, 40);
        push(1, 6, true, 41);
        let after_gap = push(2, 6, true, 42).unwrap();
        assert_eq!(after_gap.sequence, early.sequence + 1 + 3);
    }

    #[test]
    fn bad_head_frames_are_errors_not_panics() {
        let db = Database::from_dbc_str(DEFAULT_DBC).unwrap();
        let mut asm = HeadAssembler::new(&db).unwrap();
        let other =
            CanFrame::new_data(crate::codec::make_id(0x123, false).unwrap(), &[0; 8]).unwrap();
        assert!(asm.push(&other, 0).is_err(), "unknown ID");
        let short = CanFrame::new_data(db.message_by_name("TLDV_HeadDoppler").unwrap().id, &[0; 3])
            .unwrap();
        assert!(asm.push(&short, 0).is_err(), "short frame");
        let ok = head_frame(&db, 0, 4, 1.0e6, true);
        asm.push(&ok, 0).unwrap();
        assert!(asm.push(&ok, 1).is_err(), "repeated counter");
    }

    /// A measurement assembled from CAN frames, recorded and decoded again, is the same
    /// measurement: sequence, head time, beams, frequencies and validity exact; an invalid
    /// beam at 0 Hz.
    #[test]
    fn a_can_measurement_is_recorded_as_its_doppler_record() {
        let db = Database::from_dbc_str(DEFAULT_DBC).unwrap();
        let mut asm = HeadAssembler::new(&db).unwrap();
        asm.push(&head_frame(&db, 0, 1, 1.25e6, true), 10).unwrap();
        asm.push(&head_frame(&db, 1, 1, -2.5e5, false), 11).unwrap();
        let m = asm
            .push(&head_frame(&db, 2, 1, 7.5e5, true), 12)
            .unwrap()
            .unwrap();
        let mut out = Vec::new();
        doppler_record(&m, &mut out).unwrap();
        let r = crate::head::protocol::decode(&out).unwrap();
        assert_eq!(r.header.sequence, m.sequence);
        assert_eq!(r.header.timestamp_ns, m.head_time_ns);
        let beams: Vec<_> = r.doppler_beams().collect();
        assert_eq!(beams.len(), 3);
        for (b, d) in beams.iter().enumerate() {
            assert_eq!(d.valid, m.valid[b], "beam {b}");
            let want = if m.valid[b] { m.doppler_hz[b] } else { 0.0 };
            assert_eq!(d.frequency_hz, want, "beam {b}");
        }
    }
}
