//! AUTOSAR E2E Profile 11 (variant 11A, Data ID mode BOTH): CRC-8 and the 4-bit alive counter.
//!
//! Coverage of the CRC, as written into the DBC comments: CRC-8 with the SAE-J1850 polynomial
//! 0x1D, start value 0x00 and no final XOR (AUTOSAR's `Crc_CalculateCRC8` chained with
//! `IsFirstCall = FALSE` and start value 0xFF, as Profile 11 uses it, reduces to exactly this;
//! the catalogue name of that parameter set is CRC-8/GSM-A), fed with the Data ID low byte, the
//! Data ID high byte, then every payload byte except the CRC byte itself, in order. The counter
//! runs 0..=14 and wraps to 0 (15 is not used by Profile 11).
//!
//! The `autosar-e2e` 1.0 crate was evaluated first and not used: its receiver starts from an
//! expected counter of 0, so a receiver joining a running bus (every `tldv dump` of a log)
//! reports a wrong sequence on its first frame; its protect/check take a fixed data length
//! of at most 30 bytes and return `String` errors. Its known-answer vectors (the AUTOSAR PRS
//! examples) are reproduced in the tests below, and `tests/bus/dbc_cantools.rs` has every frame
//! the gateway encodes checked by the Python `autosar-e2e` package (a C implementation).

use crc::{Crc, CRC_8_GSM_A};

/// The Profile 11 CRC engine (poly 0x1D, init 0x00, no reflection, xorout 0x00).
static P11: Crc<u8> = Crc::<u8>::new(&CRC_8_GSM_A);

/// Largest alive-counter value; the counter wraps from here to 0.
pub(crate) const COUNTER_MAX: u8 = 14;

/// Profile 11 CRC of `data` with Data ID `data_id`, skipping the byte at `crc_byte`.
pub fn crc(data_id: u16, data: &[u8], crc_byte: usize) -> u8 {
    let mut d = P11.digest();
    d.update(&data_id.to_le_bytes());
    let crc_byte = crc_byte.min(data.len());
    d.update(&data[..crc_byte]);
    if crc_byte < data.len() {
        d.update(&data[crc_byte + 1..]);
    }
    d.finalize()
}

/// Sender side: the alive counter of one CAN ID.
#[derive(Debug, Clone, Default)]
pub struct AliveCounter {
    next: u8,
}

impl AliveCounter {
    /// A counter whose first value is 0.
    pub fn new() -> Self {
        Self::default()
    }

    /// The value for the next frame; advances 0, 1, ... 14, 0, ...
    pub fn advance(&mut self) -> u8 {
        let v = self.next;
        self.next = if v >= COUNTER_MAX { 0 } else { v + 1 };
        v
    }
}

/// Receiver verdict on one frame's alive counter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CounterStatus {
    /// First frame seen on this ID: nothing to compare with.
    First,
    /// Exactly one more than the previous counter (modulo 15).
    Ok,
    /// Same counter as the previous frame (stale or duplicated frame).
    Repeated,
    /// The counter skipped: `lost` frames are missing.
    Jump {
        /// Frames missing between the previous frame and this one.
        lost: u8,
    },
    /// A counter value Profile 11 never sends (15).
    Invalid,
}

/// Receiver side: remembers the last counter of one CAN ID.
#[derive(Debug, Clone, Default)]
pub struct CounterMonitor {
    last: Option<u8>,
}

impl CounterMonitor {
    /// A monitor that has seen nothing yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Judge `counter` against the previous one and remember it (an invalid value is not
    /// remembered).
    pub fn observe(&mut self, counter: u8) -> CounterStatus {
        if counter > COUNTER_MAX {
            return CounterStatus::Invalid;
        }
        let status = match self.last {
            None => CounterStatus::First,
            Some(prev) => {
                let delta = (counter + COUNTER_MAX + 1 - prev) % (COUNTER_MAX + 1);
                match delta {
                    0 => CounterStatus::Repeated,
                    1 => CounterStatus::Ok,
                    d => CounterStatus::Jump { lost: d - 1 },
                }
            }
        };
        self.last = Some(counter);
        status
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Bitwise reference CRC (poly 0x1D, init 0, MSB first), independent of the `crc` crate.
    fn reference(bytes: &[u8]) -> u8 {
        let mut c = 0u8;
        for &b in bytes {
            c ^= b;
            for _ in 0..8 {
                c = if c & 0x80 != 0 {
                    (c << 1) ^ 0x1D
                } else {
                    c << 1
                };
            }
        }
        c
    }

    #[test]
    fn catalogue_check_value() {
        // CRC-8/GSM-A check value of "123456789" is 0x37 (reveng catalogue).
        assert_eq!(P11.checksum(b"123456789"), 0x37);
        assert_eq!(reference(b"123456789"), 0x37);
    }

    #[test]
    fn autosar_prs_profile11_vectors() {
        // AUTOSAR PRS E2E Protocol, Profile 11 examples (DataIDMode BOTH, Data ID 0x123,
        // CRC in byte 0, counter in the low nibble of byte 1, 8 bytes, otherwise zero).
        let mut data = [0u8; 8];
        data[0] = crc(0x123, &data, 0);
        assert_eq!(data[0], 0xCC);
        data[1] = 0x01;
        data[0] = crc(0x123, &data, 0);
        assert_eq!(data[0], 0x91);
        // CRC at byte 8 of a 16-byte payload.
        let mut data = [0u8; 16];
        // Nibble mode puts DataID high nibble 0x1 in byte 9's high nibble and feeds
        // (low byte, 0x00): emulate with Data ID 0x0023.
        data[9] = 0x10;
        assert_eq!(crc(0x0023, &data, 8), 0x7D);
    }

    #[test]
    fn matches_reference_on_random_payloads() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for _ in 0..200 {
            let len = rng.random_range(1..=64);
            let mut data = vec![0u8; len];
            rng.fill(&mut data[..]);
            let id: u16 = rng.random();
            let at = rng.random_range(0..len);
            let mut feed = id.to_le_bytes().to_vec();
            feed.extend(
                data.iter()
                    .enumerate()
                    .filter(|(i, _)| *i != at)
                    .map(|(_, b)| *b),
            );
            assert_eq!(crc(id, &data, at), reference(&feed));
        }
    }

    #[test]
    fn counter_wraps_and_monitor_classifies() {
        let mut c = AliveCounter::new();
        let seq: Vec<u8> = (0..17).map(|_| c.advance()).collect();
        assert_eq!(&seq[13..], &[13, 14, 0, 1]);
        let mut m = CounterMonitor::new();
        assert_eq!(m.observe(14), CounterStatus::First);
        assert_eq!(m.observe(0), CounterStatus::Ok);
        assert_eq!(m.observe(0), CounterStatus::Repeated);
        assert_eq!(m.observe(3), CounterStatus::Jump { lost: 2 });
        assert_eq!(m.observe(15), CounterStatus::Invalid);
        assert_eq!(m.observe(4), CounterStatus::Ok);
    }
}
