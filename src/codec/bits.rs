//! Bit-field insertion and extraction in DBC numbering, Intel (`@1`) and Motorola (`@0`).
//!
//! DBC numbers bit `b` of byte `i` as `8*i + b` (bit 0 = LSB). An Intel signal's start bit is
//! its LSB and it grows to higher bit numbers. A Motorola signal's start bit is its MSB; it
//! runs down to bit 0 of that byte, then continues at bit 7 of the next byte. Both work on any
//! payload length (CAN FD up to 64 bytes), chunk by chunk, without allocation.

/// Byte order of a signal.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ByteOrder {
    /// Intel, little endian (`@1`).
    Intel,
    /// Motorola, big endian (`@0`).
    Motorola,
}

/// Bits `[0, len)` set.
pub fn mask(len: u32) -> u64 {
    if len >= 64 {
        u64::MAX
    } else {
        (1u64 << len) - 1
    }
}

/// Position of the signal's least significant bit as `(byte, bit in byte)`. For Motorola the
/// walk from the LSB upwards goes to higher bits in the byte and then to the *previous* byte.
fn lsb_position(order: ByteOrder, start: u32, len: u32) -> (usize, u32) {
    match order {
        ByteOrder::Intel => ((start / 8) as usize, start % 8),
        ByteOrder::Motorola => {
            let ql = motorola_seq(start) + len.max(1) - 1;
            ((ql / 8) as usize, 7 - ql % 8)
        }
    }
}

/// Sequential big-endian index of a Motorola start bit: 0 = byte 0 bit 7, rising to the LSB.
fn motorola_seq(start: u32) -> u32 {
    (start / 8) * 8 + (7 - start % 8)
}

/// Whether a field of `len` (1..=64) bits fits in a payload of `bytes` bytes.
pub fn fits(order: ByteOrder, start: u32, len: u32, bytes: usize) -> bool {
    let total = u64::try_from(bytes).unwrap_or(u64::MAX).saturating_mul(8);
    let end = match order {
        ByteOrder::Intel => u64::from(start) + u64::from(len),
        ByteOrder::Motorola => u64::from(motorola_seq(start)) + u64::from(len),
    };
    (1..=64).contains(&len) && end <= total
}

/// Walk the field from its LSB: `f(byte index, shift in byte, number of bits)`.
fn walk(order: ByteOrder, start: u32, len: u32, mut f: impl FnMut(usize, u32, u32)) {
    // Callers check `fits` at plan-compile time; bytes outside the payload are skipped.
    let (mut byte, mut shift) = lsb_position(order, start, len);
    let mut left = len;
    while left > 0 {
        let n = (8 - shift).min(left);
        f(byte, shift, n);
        left -= n;
        match order {
            ByteOrder::Intel => byte += 1,
            ByteOrder::Motorola => byte = byte.wrapping_sub(1),
        }
        shift = 0;
    }
}

/// Write the low `len` bits of `raw` into `data`. The field must fit (see [`fits`]).
pub fn insert(data: &mut [u8], order: ByteOrder, start: u32, len: u32, raw: u64) {
    let mut v = raw & mask(len);
    walk(order, start, len, |byte, shift, n| {
        if let Some(b) = data.get_mut(byte) {
            let m = (mask(n) as u8) << shift;
            *b = (*b & !m) | (((v as u8) << shift) & m);
        }
        v = v.checked_shr(n).unwrap_or(0);
    });
}

/// Read `len` bits as an unsigned number. Bytes beyond `data` read as 0.
pub fn extract(data: &[u8], order: ByteOrder, start: u32, len: u32) -> u64 {
    let mut v = 0u64;
    let mut got = 0u32;
    walk(order, start, len, |byte, shift, n| {
        let b = data.get(byte).copied().unwrap_or(0);
        let part = u64::from(b >> shift) & mask(n);
        v |= part << got;
        got += n;
    });
    v
}

/// Sign-extend the low `len` bits of `raw`.
pub(crate) fn sign_extend(raw: u64, len: u32) -> i64 {
    if len >= 64 {
        raw as i64
    } else {
        let shift = 64 - len;
        ((raw << shift) as i64) >> shift
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn intel_crosses_bytes() {
        let mut d = [0u8; 8];
        insert(&mut d, ByteOrder::Intel, 12, 12, 0xABC);
        assert_eq!(d[1], 0xC0);
        assert_eq!(d[2], 0xAB);
        assert_eq!(extract(&d, ByteOrder::Intel, 12, 12), 0xABC);
    }

    #[test]
    fn motorola_matches_dbc_convention() {
        // 16-bit Motorola signal with start (MSB) bit 7: byte 0 holds the high byte.
        let mut d = [0u8; 8];
        insert(&mut d, ByteOrder::Motorola, 7, 16, 0x1234);
        assert_eq!(&d[..2], &[0x12, 0x34]);
        // 12 bits starting at bit 3 of byte 0: bits 3..0 of byte 0, then byte 1.
        let mut d = [0u8; 8];
        insert(&mut d, ByteOrder::Motorola, 3, 12, 0xABC);
        assert_eq!(&d[..2], &[0x0A, 0xBC]);
        assert_eq!(extract(&d, ByteOrder::Motorola, 3, 12), 0xABC);
    }

    #[test]
    fn full_width_and_fit() {
        let mut d = [0u8; 8];
        insert(&mut d, ByteOrder::Intel, 0, 64, u64::MAX - 1);
        assert_eq!(extract(&d, ByteOrder::Intel, 0, 64), u64::MAX - 1);
        insert(&mut d, ByteOrder::Motorola, 7, 64, 0x0102_0304_0506_0708);
        assert_eq!(d, [1, 2, 3, 4, 5, 6, 7, 8]);
        assert!(fits(ByteOrder::Intel, 56, 8, 8));
        assert!(!fits(ByteOrder::Intel, 57, 8, 8));
        assert!(fits(ByteOrder::Motorola, 63, 8, 8));
        assert!(!fits(ByteOrder::Motorola, 56, 8, 8));
        assert!(!fits(ByteOrder::Motorola, 7, 65, 8));
        assert!(!fits(ByteOrder::Motorola, 0, 2, 1));
    }

    #[test]
    fn neighbours_untouched() {
        let mut d = [0xFFu8; 4];
        insert(&mut d, ByteOrder::Intel, 4, 8, 0);
        assert_eq!(d, [0x0F, 0xF0, 0xFF, 0xFF]);
        assert_eq!(sign_extend(0xFFF, 12), -1);
        assert_eq!(sign_extend(0x7FF, 12), 2047);
    }
}

/// For a field that fits in 8 bytes: its shift inside the payload read as one `u64` (little
/// endian for Intel, big endian for Motorola), where it is a contiguous run of bits. `None`
/// if the field does not fit in 8 bytes.
pub fn word_shift(order: ByteOrder, start: u32, len: u32) -> Option<u32> {
    if !fits(order, start, len, 8) {
        return None;
    }
    Some(match order {
        ByteOrder::Intel => start,
        ByteOrder::Motorola => {
            let (byte, shift) = lsb_position(order, start, len);
            8 * (7 - byte as u32) + shift
        }
    })
}

fn load(order: ByteOrder, data: &[u8; 8]) -> u64 {
    match order {
        ByteOrder::Intel => u64::from_le_bytes(*data),
        ByteOrder::Motorola => u64::from_be_bytes(*data),
    }
}

/// [`insert`] on exactly 8 bytes with a precomputed [`word_shift`]: one load, one store.
pub fn insert_word(data: &mut [u8; 8], order: ByteOrder, shift: u32, len: u32, raw: u64) {
    let m = mask(len) << shift;
    let w = (load(order, data) & !m) | ((raw << shift) & m);
    *data = match order {
        ByteOrder::Intel => w.to_le_bytes(),
        ByteOrder::Motorola => w.to_be_bytes(),
    };
}

/// [`extract`] on exactly 8 bytes with a precomputed [`word_shift`].
pub fn extract_word(data: &[u8; 8], order: ByteOrder, shift: u32, len: u32) -> u64 {
    (load(order, data) >> shift) & mask(len)
}

#[cfg(test)]
mod word_tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The one-word fast path agrees with the byte walk on every field that fits 8 bytes.
    #[test]
    fn word_path_matches_byte_walk() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for order in [ByteOrder::Intel, ByteOrder::Motorola] {
            for start in 0..64 {
                for len in 1..=64 {
                    let Some(shift) = word_shift(order, start, len) else {
                        assert!(!fits(order, start, len, 8));
                        continue;
                    };
                    let mut a: [u8; 8] = rng.random();
                    let mut b = a;
                    let raw: u64 = rng.random();
                    insert(&mut a, order, start, len, raw);
                    insert_word(&mut b, order, shift, len, raw);
                    assert_eq!(a, b, "{order:?} start {start} len {len}");
                    assert_eq!(
                        extract_word(&b, order, shift, len),
                        extract(&a, order, start, len)
                    );
                }
            }
        }
    }
}
