//! The subset of ASAM MDF 4.10 that `tldv export` writes: a sorted file (one channel group per
//! data group), fixed-length records, integer and float channels with linear conversions,
//! invalidation bits, byte-array channels, structure (composition) channels and bus-logging
//! source information. Everything is written into memory, then to the output at once.
//!
//! File layout written (addresses are byte offsets; every block starts 8-byte aligned):
//!
//! ```text
//! 0    ID   "MDF     4.10    tldv    " version 410
//! 64   HD   start time (ns since the Unix epoch, UTC) → first DG, FH
//!      FH   file history (one entry: tldv export) → MD comment
//!      DG   one per group → CG → CN list, DT (the records)
//!      CG   acquisition name (TX), source (SI, for bus logging), record size, cycle count
//!      CN   name (TX), unit (TX), linear conversion (CC), optional composition (CN list)
//! ```
//!
//! Records are `data bytes` then `invalidation bytes`; a set invalidation bit means the value
//! of that record is not valid (MDF 4.1 §5.21.4.2). The crates.io `mdf4-rs` writer was checked
//! first: its CAN logger writes `CAN_DataFrame` as one opaque byte array, not the ASAM bus
//! logging structure (`CAN_DataFrame.ID`, `.DataBytes`, …) that asammdf's
//! `extract_bus_logging` reads, it has no invalidation bits, and it needs Rust 1.90; so the
//! few blocks needed are written here and checked against asammdf in `tests/see_export.rs`.

use std::io::Write;

/// Channel data types used here (MDF 4.1 `cn_data_type`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DataType {
    /// Unsigned integer, little endian.
    UintLe = 0,
    /// Two's complement signed integer, little endian.
    IntLe = 2,
    /// IEEE 754 float, little endian.
    FloatLe = 4,
    /// Byte array.
    ByteArray = 10,
}

/// One channel of a group.
#[derive(Debug, Clone)]
pub struct Channel {
    /// Channel name.
    pub name: String,
    /// Physical unit (empty: none).
    pub unit: String,
    /// Data type of the stored value.
    pub data_type: DataType,
    /// Byte offset in the record.
    pub byte_offset: u32,
    /// Bits of the stored value (a whole number of bytes here).
    pub bit_count: u32,
    /// Linear conversion `phys = factor · raw + offset`, `None` for identity.
    pub linear: Option<(f64, f64)>,
    /// Invalidation bit position (in the record's invalidation bytes), `None`: always valid.
    pub inval_bit: Option<u32>,
    /// The master (time) channel of the group.
    pub master: bool,
    /// A bus-event channel (MDF 4.1 `cn_flags` bit 10).
    pub bus_event: bool,
    /// Members of a structure channel (byte offsets relative to the record, like the parent's).
    pub members: Vec<Channel>,
}

impl Channel {
    /// A plain channel of `data_type` with `bytes` bytes at `byte_offset`.
    pub fn new(name: &str, data_type: DataType, byte_offset: u32, bytes: u32) -> Self {
        Self {
            name: name.to_string(),
            unit: String::new(),
            data_type,
            byte_offset,
            bit_count: 8 * bytes,
            linear: None,
            inval_bit: None,
            master: false,
            bus_event: false,
            members: Vec::new(),
        }
    }
}

/// Bus type of a group's acquisition source.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// Decoded signals computed by a tool (`si_type` TOOL).
    Tool,
    /// Raw CAN bus logging (`si_type` BUS, `si_bus_type` CAN).
    CanBus,
}

/// One channel group with its records.
#[derive(Debug, Clone)]
pub struct Group {
    /// Acquisition name (the message name, or the bus name for bus logging).
    pub name: String,
    /// Acquisition source.
    pub source: Source,
    /// A bus-event group (`cg_flags` bit 1): what bus logging readers look for.
    pub bus_event: bool,
    /// Channels (the master first by convention).
    pub channels: Vec<Channel>,
    /// Bytes of data per record.
    pub data_bytes: u32,
    /// Invalidation bytes per record.
    pub inval_bytes: u32,
    /// The records, concatenated (`(data_bytes + inval_bytes) × cycle count` bytes).
    pub records: Vec<u8>,
}

impl Group {
    /// Number of records.
    pub fn cycles(&self) -> u64 {
        let size = (self.data_bytes + self.inval_bytes) as usize;
        self.records.len().checked_div(size).unwrap_or(0) as u64
    }
}

const HEADER_LEN: usize = 24;

/// An MDF4 file being assembled in memory.
struct Buf {
    bytes: Vec<u8>,
}

impl Buf {
    /// Append a block; returns its address. Links are patched later with [`Buf::link`].
    fn block(&mut self, id: &[u8; 2], links: usize, data: &[u8]) -> u64 {
        while !self.bytes.len().is_multiple_of(8) {
            self.bytes.push(0);
        }
        let at = self.bytes.len() as u64;
        // The length is exact (a DT's length tells readers where its records end); the fill
        // to the next 8-byte boundary is outside the block.
        let len = HEADER_LEN + 8 * links + data.len();
        self.bytes.extend_from_slice(b"##");
        self.bytes.extend_from_slice(id);
        self.bytes.extend_from_slice(&[0; 4]);
        self.bytes.extend_from_slice(&(len as u64).to_le_bytes());
        self.bytes.extend_from_slice(&(links as u64).to_le_bytes());
        self.bytes.resize(self.bytes.len() + 8 * links, 0);
        self.bytes.extend_from_slice(data);
        at
    }

    /// Set link `index` of the block at `block` to `target`.
    fn link(&mut self, block: u64, index: usize, target: u64) {
        let at = block as usize + HEADER_LEN + 8 * index;
        self.bytes[at..at + 8].copy_from_slice(&target.to_le_bytes());
    }

    /// A TX block holding `text` (0 for empty text: no block).
    fn text(&mut self, text: &str) -> u64 {
        if text.is_empty() {
            return 0;
        }
        let mut data = text.as_bytes().to_vec();
        data.push(0);
        self.block(b"TX", 0, &data)
    }

    fn md(&mut self, xml: &str) -> u64 {
        let mut data = xml.as_bytes().to_vec();
        data.push(0);
        self.block(b"MD", 0, &data)
    }
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// Write the channels of a list, chained by `cn_cn_next`; returns the first's address.
fn write_channels(buf: &mut Buf, channels: &[Channel]) -> u64 {
    let mut first = 0;
    let mut prev: Option<u64> = None;
    for ch in channels {
        let mut data = Vec::with_capacity(72);
        let cn_type: u8 = if ch.master { 2 } else { 0 };
        let sync: u8 = if ch.master { 1 } else { 0 };
        data.extend_from_slice(&[cn_type, sync, ch.data_type as u8, 0]);
        data.extend_from_slice(&ch.byte_offset.to_le_bytes());
        data.extend_from_slice(&ch.bit_count.to_le_bytes());
        let mut flags = 0u32;
        if ch.inval_bit.is_some() {
            flags |= 1 << 1;
        }
        if ch.bus_event {
            flags |= 1 << 10;
        }
        data.extend_from_slice(&flags.to_le_bytes());
        data.extend_from_slice(&ch.inval_bit.unwrap_or(0).to_le_bytes());
        data.extend_from_slice(&[0, 0, 0, 0]); // precision, reserved, attachment count
        data.resize(72, 0); // value range and limits: not valid (flags), zero
        let cn = buf.block(b"CN", 8, &data);
        if let Some(p) = prev {
            buf.link(p, 0, cn);
        } else {
            first = cn;
        }
        prev = Some(cn);
        let name = buf.text(&ch.name);
        buf.link(cn, 2, name);
        if let Some((factor, offset)) = ch.linear {
            let mut cc = vec![1u8, 0, 0, 0, 0, 0, 2, 0];
            cc.extend_from_slice(&[0; 16]); // physical range: not valid
            cc.extend_from_slice(&offset.to_le_bytes());
            cc.extend_from_slice(&factor.to_le_bytes());
            let cc_at = buf.block(b"CC", 4, &cc);
            buf.link(cn, 4, cc_at);
        }
        let unit = buf.text(&ch.unit);
        buf.link(cn, 6, unit);
        if !ch.members.is_empty() {
            let m = write_channels(buf, &ch.members);
            buf.link(cn, 1, m);
        }
    }
    first
}

/// Serialise a whole file: `start_ns` (ns since the Unix epoch, UTC) is the time the master
/// channels count from.
pub(crate) fn to_bytes(start_ns: u64, groups: &[Group]) -> Vec<u8> {
    let mut buf = Buf {
        bytes: Vec::with_capacity(4096 + groups.iter().map(|g| g.records.len()).sum::<usize>()),
    };
    // ID block: file id, version, program, reserved, version number, reserved, unfinalised flags.
    buf.bytes.extend_from_slice(b"MDF     4.10    tldv    ");
    buf.bytes.extend_from_slice(&[0; 4]);
    buf.bytes.extend_from_slice(&410u16.to_le_bytes());
    buf.bytes.resize(64, 0);
    let mut hd_data = Vec::with_capacity(32);
    hd_data.extend_from_slice(&start_ns.to_le_bytes());
    hd_data.resize(32, 0); // UTC, no time class, no angle/distance
    let hd = buf.block(b"HD", 6, &hd_data);
    let mut fh_data = start_ns.to_le_bytes().to_vec();
    fh_data.resize(16, 0);
    let fh = buf.block(b"FH", 2, &fh_data);
    buf.link(hd, 1, fh);
    let comment = buf.md(&format!(
        "<FHcomment><TX>{}</TX><tool_id>tldv</tool_id><tool_vendor>TLDV</tool_vendor>\
         <tool_version>{}</tool_version></FHcomment>",
        xml_escape("written by tldv export"),
        env!("CARGO_PKG_VERSION")
    ));
    buf.link(fh, 1, comment);
    let mut prev_dg: Option<u64> = None;
    for g in groups {
        let dg = buf.block(b"DG", 4, &[0; 8]);
        match prev_dg {
            Some(p) => buf.link(p, 0, dg),
            None => buf.link(hd, 0, dg),
        }
        prev_dg = Some(dg);
        let mut cg_data = Vec::with_capacity(32);
        cg_data.extend_from_slice(&0u64.to_le_bytes()); // record id
        cg_data.extend_from_slice(&g.cycles().to_le_bytes());
        let flags: u16 = if g.bus_event { 1 << 1 } else { 0 };
        cg_data.extend_from_slice(&flags.to_le_bytes());
        cg_data.extend_from_slice(&u16::from(b'.').to_le_bytes()); // path separator
        cg_data.extend_from_slice(&[0; 4]);
        cg_data.extend_from_slice(&g.data_bytes.to_le_bytes());
        cg_data.extend_from_slice(&g.inval_bytes.to_le_bytes());
        let cg = buf.block(b"CG", 6, &cg_data);
        buf.link(dg, 1, cg);
        let acq = buf.text(&g.name);
        buf.link(cg, 2, acq);
        let (si_type, bus_type) = match g.source {
            Source::Tool => (4u8, 0u8),
            Source::CanBus => (2, 2),
        };
        let si = buf.block(b"SI", 3, &[si_type, bus_type, 0, 0, 0, 0, 0, 0]);
        let si_name = buf.text(&g.name);
        buf.link(si, 0, si_name);
        buf.link(cg, 3, si);
        let cn = write_channels(&mut buf, &g.channels);
        buf.link(cg, 1, cn);
        if !g.records.is_empty() {
            let dt = buf.block(b"DT", 0, &g.records);
            buf.link(dg, 2, dt);
        }
    }
    buf.bytes
}

/// Serialise and write a whole file.
pub fn write(out: &mut impl Write, start_ns: u64, groups: &[Group]) -> std::io::Result<()> {
    out.write_all(&to_bytes(start_ns, groups))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn u64_at(b: &[u8], at: usize) -> u64 {
        u64::from_le_bytes(b[at..at + 8].try_into().unwrap())
    }

    #[test]
    fn blocks_are_aligned_and_linked() {
        let mut t = Channel::new("t", DataType::FloatLe, 0, 8);
        t.master = true;
        let mut v = Channel::new("v", DataType::UintLe, 8, 1);
        v.linear = Some((0.5, 1.0));
        v.inval_bit = Some(0);
        let mut records = Vec::new();
        for i in 0..3u8 {
            records.extend_from_slice(&f64::from(i).to_le_bytes());
            records.extend_from_slice(&[i, u8::from(i == 1)]);
        }
        let g = Group {
            name: "M".into(),
            source: Source::Tool,
            bus_event: false,
            channels: vec![t, v],
            data_bytes: 9,
            inval_bytes: 1,
            records,
        };
        assert_eq!(g.cycles(), 3);
        let b = to_bytes(1_700_000_000_000_000_000, &[g]);
        assert_eq!(&b[0..8], b"MDF     ");
        assert_eq!(u16::from_le_bytes([b[28], b[29]]), 410);
        assert_eq!(&b[64..68], b"##HD");
        // HD → DG → CG → CN; every block header on an 8-byte boundary with a length that
        // keeps the next one aligned.
        let dg = u64_at(&b, 64 + 24) as usize;
        assert_eq!(&b[dg..dg + 4], b"##DG");
        let cg = u64_at(&b, dg + 24 + 8) as usize;
        assert_eq!(&b[cg..cg + 4], b"##CG");
        assert_eq!(u64_at(&b, cg + 24 + 48 + 8), 3, "cycle count");
        let mut at = 64;
        while at < b.len() {
            assert_eq!(at % 8, 0);
            assert_eq!(&b[at..at + 2], b"##");
            let next = at + u64_at(&b, at + 8) as usize;
            if next >= b.len() {
                assert_eq!(next, b.len(), "the last block ends the file");
                break;
            }
            at = next.div_ceil(8) * 8;
        }
        let dt = u64_at(&b, dg + 24 + 16) as usize;
        assert_eq!(&b[dt..dt + 4], b"##DT");
        assert_eq!(b[dt + 24 + 9 + 10], 1, "record 1's invalidation byte");
    }
}
