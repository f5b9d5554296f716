//! `candump -L` log format: writer ([`CandumpSink`]), line formatter and parser, and a reader
//! generic over [`BufRead`].
//!
//! One frame per line, exactly as can-utils writes and `canplayer` reads it:
//!
//! ```text
//! (1700000000.123456) vcan0 123#DEADBEEF        classic, standard ID (3 hex digits)
//! (1700000000.123456) vcan0 1ABCDEF0#0102       classic, extended ID (8 hex digits)
//! (1700000000.123456) vcan0 123#R4              remote frame, DLC 4
//! (1700000000.123456) vcan0 123##1DEADBEEF00112233   CAN FD, flags nibble (1 BRS, 2 ESI)
//! ```
//!
//! The reader also accepts `.` between data bytes (`123#DE.AD`), as can-utils' parser does.

use super::{BusError, FrameSink, Timestamp};
use crate::codec::{make_id, CanFrame};
use embedded_can::Frame;
use std::fmt::Write as _;
use std::io::{BufRead, Write};

/// One parsed log line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LogRecord {
    /// Time stamp.
    pub t: Timestamp,
    /// Interface name (up to 15 bytes, as Linux allows).
    pub iface: IfaceName,
    /// The frame.
    pub frame: CanFrame,
}

/// A network interface name stored inline (Linux IFNAMSIZ is 16 with the NUL).
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct IfaceName {
    len: u8,
    bytes: [u8; 16],
}

impl IfaceName {
    /// `None` if longer than 16 bytes or empty.
    pub fn new(name: &str) -> Option<Self> {
        let b = name.as_bytes();
        if b.is_empty() || b.len() > 16 {
            return None;
        }
        let mut bytes = [0u8; 16];
        bytes[..b.len()].copy_from_slice(b);
        Some(Self {
            len: b.len() as u8,
            bytes,
        })
    }

    /// The name.
    pub fn as_str(&self) -> &str {
        std::str::from_utf8(&self.bytes[..usize::from(self.len)]).unwrap_or("?")
    }
}

/// Checks a network interface name as Linux does (`dev_valid_name`): 1 to 15 bytes, not `.`
/// or `..`, no `/`, `:` or white space; and, so that a candump line naming it reads back,
/// printable ASCII only. `Err` says what is wrong.
pub fn check_iface_name(name: &str) -> Result<(), String> {
    if name.is_empty() || name.len() > 15 {
        return Err(format!(
            "{name:?}: an interface name has 1 to 15 characters, not {}",
            name.len()
        ));
    }
    if name == "." || name == ".." {
        return Err(format!("{name:?} is not an interface name"));
    }
    if let Some(c) = name
        .chars()
        .find(|&c| !c.is_ascii_graphic() || c == '/' || c == ':')
    {
        return Err(format!(
            "{name:?}: an interface name cannot contain {c:?} (printable ASCII without '/', \
             ':' or spaces, e.g. vcan0)"
        ));
    }
    Ok(())
}

impl std::fmt::Debug for IfaceName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:?}", self.as_str())
    }
}

impl std::fmt::Display for IfaceName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Upper-case hex digits, by value.
pub(crate) const HEX: &[u8; 16] = b"0123456789ABCDEF";

/// Append `bytes` as upper-case hex, two digits a byte.
pub(crate) fn push_hex(out: &mut String, bytes: &[u8]) {
    for b in bytes {
        out.push(char::from(HEX[usize::from(b >> 4)]));
        out.push(char::from(HEX[usize::from(b & 0xF)]));
    }
}

/// Append the frame part (`123#DEADBEEF`, `123##1...`, `123#R`) to `out`.
pub(crate) fn format_frame(out: &mut String, frame: &CanFrame) {
    let (id, ext) = frame.raw_id();
    // As "{id:08X}" / "{id:03X}" (the ID fits the width).
    let digits = if ext { 8 } else { 3 };
    for k in (0..digits).rev() {
        out.push(char::from(HEX[((id >> (4 * k)) & 0xF) as usize]));
    }
    if frame.is_remote_frame() {
        out.push_str("#R");
        if frame.dlc() > 0 {
            out.push(char::from(HEX[frame.dlc() & 0xF]));
        }
        return;
    }
    out.push('#');
    if frame.is_fd() {
        out.push('#');
        out.push(char::from(HEX[usize::from(frame.is_brs())]));
    }
    push_hex(out, frame.data());
}

/// A whole log line without the newline.
pub fn format_line(t: Timestamp, iface: &str, frame: &CanFrame) -> String {
    let mut s = String::with_capacity(48 + 2 * frame.len());
    let _ = write!(s, "({t}) {iface} ");
    format_frame(&mut s, frame);
    s
}

/// Writes `candump -L` lines to any writer (a file, stdout). Lines are built in a reused
/// buffer (no allocation per frame once it has grown). A file write can block on a slow
/// disk; the service runs this sink off the send path or accepts that.
pub struct CandumpSink<W: Write> {
    out: W,
    iface: String,
    line: String,
    what: String,
}

impl<W: Write> CandumpSink<W> {
    /// `iface` is the interface name written on each line; `what` names the destination in
    /// error messages (e.g. the file path).
    pub fn new(out: W, iface: &str, what: &str) -> Self {
        Self {
            out,
            iface: iface.to_string(),
            line: String::with_capacity(192),
            what: what.to_string(),
        }
    }

    /// The writer back (after a final flush by the caller).
    pub fn into_inner(self) -> W {
        self.out
    }
}

/// Append one `candump -L` line (with its newline) for `frame` sent at `at` on `iface`.
pub fn append_line(out: &mut String, at: Timestamp, iface: &str, frame: &CanFrame) {
    let _ = write!(out, "({at}) {iface} ");
    format_frame(out, frame);
    out.push('\n');
}

impl<W: Write> FrameSink for CandumpSink<W> {
    fn send(&mut self, frame: &CanFrame, at: Timestamp) -> Result<(), BusError> {
        self.line.clear();
        append_line(&mut self.line, at, &self.iface, frame);
        self.out
            .write_all(self.line.as_bytes())
            .map_err(|e| BusError::Io {
                context: format!("writing candump log {}", self.what),
                source: e,
            })
    }

    fn flush(&mut self) -> Result<(), BusError> {
        self.out.flush().map_err(|e| BusError::Io {
            context: format!("flushing candump log {}", self.what),
            source: e,
        })
    }
}

fn hex_nibble(c: u8) -> Option<u8> {
    match c {
        b'0'..=b'9' => Some(c - b'0'),
        b'a'..=b'f' => Some(c - b'a' + 10),
        b'A'..=b'F' => Some(c - b'A' + 10),
        _ => None,
    }
}

/// Parse one `candump -L` line (`line_no` only for error messages).
pub fn parse_line(text: &str, line_no: usize) -> Result<LogRecord, BusError> {
    parse_canonical(text).map_or_else(|| parse_words(text, line_no), Ok)
}

/// [`parse_line`] for any shape: split into words, each checked with a reason for the error.
fn parse_words(text: &str, line_no: usize) -> Result<LogRecord, BusError> {
    let err = |reason: &str| BusError::Parse {
        line: line_no,
        reason: reason.to_string(),
        text: text.chars().take(80).collect(),
    };
    let mut parts = text.split_ascii_whitespace();
    let ts = parts.next().ok_or_else(|| err("empty line"))?;
    let iface = parts.next().ok_or_else(|| err("missing interface name"))?;
    let frame = parts.next().ok_or_else(|| err("missing frame"))?;
    // Newer candump may append a direction flag (` R`/` T`) after the frame; nothing else.
    if let Some(extra) = parts.next() {
        if !(extra == "R" || extra == "T") || parts.next().is_some() {
            return Err(err("unexpected text after the frame"));
        }
    }
    let ts = ts
        .strip_prefix('(')
        .and_then(|t| t.strip_suffix(')'))
        .ok_or_else(|| err("time stamp must look like (1700000000.123456)"))?;
    let (s, us) = ts
        .split_once('.')
        .ok_or_else(|| err("time stamp needs a '.'"))?;
    let secs: u64 = s
        .parse()
        .map_err(|_| err("time stamp seconds are not a number"))?;
    if us.is_empty() || us.len() > 9 || !us.bytes().all(|c| c.is_ascii_digit()) {
        return Err(err("time stamp fraction must be 1 to 9 digits"));
    }
    // Normalise the fraction to microseconds (candump writes 6 digits).
    let mut micros: u64 = us.parse().map_err(|_| err("bad time stamp fraction"))?;
    let digits = us.len() as u32;
    micros = if digits >= 6 {
        micros / 10u64.pow(digits - 6)
    } else {
        micros * 10u64.pow(6 - digits)
    };
    let iface = IfaceName::new(iface).ok_or_else(|| err("interface name longer than 16 bytes"))?;
    let frame = parse_frame(frame).map_err(err)?;
    Ok(LogRecord {
        t: Timestamp {
            secs,
            micros: micros as u32,
        },
        iface,
        frame,
    })
}

/// A line as candump writes it, `(SECS.UUUUUU) IFACE FRAME` with single spaces and six
/// fraction digits, read without splitting it into words (the hot path of `tldv dump`);
/// `None` for any other shape, and [`parse_line`] then decides and says what is wrong. Takes
/// nothing [`parse_line`] refuses, and reads the record it reads.
fn parse_canonical(text: &str) -> Option<LogRecord> {
    fn digits(b: &[u8]) -> Option<u64> {
        b.iter().try_fold(0u64, |n, &c| {
            c.is_ascii_digit().then(|| n * 10 + u64::from(c - b'0'))
        })
    }
    let b = text.as_bytes();
    let dot = b.iter().position(|&c| c == b'.')?;
    // Up to 19 digits of seconds cannot overflow a u64.
    if b.first() != Some(&b'(') || !(2..=20).contains(&dot) {
        return None;
    }
    let secs = digits(&b[1..dot])?;
    let micros = digits(b.get(dot + 1..dot + 7)?)?;
    if b.get(dot + 7..dot + 9)? != b") " {
        return None;
    }
    let rest = &text[dot + 9..];
    let (iface, frame) = rest.split_once(' ')?;
    if iface.is_empty()
        || frame.is_empty()
        || rest.bytes().filter(u8::is_ascii_whitespace).count() != 1
    {
        return None;
    }
    Some(LogRecord {
        t: Timestamp {
            secs,
            micros: micros as u32,
        },
        iface: IfaceName::new(iface)?,
        frame: parse_frame(frame).ok()?,
    })
}

/// Parse the frame part of a line (`123#DEADBEEF`, ...).
pub(crate) fn parse_frame(s: &str) -> Result<CanFrame, &'static str> {
    let (id_s, rest) = s
        .split_once('#')
        .ok_or("frame needs '#' between ID and data")?;
    let ext = match id_s.len() {
        3 => false,
        8 => true,
        _ => return Err("ID must be 3 (standard) or 8 (extended) hex digits"),
    };
    let id = u32::from_str_radix(id_s, 16).map_err(|_| "ID is not hexadecimal")?;
    let id = make_id(id, ext).ok_or(if ext {
        "extended ID above 0x1FFFFFFF"
    } else {
        "standard ID above 0x7FF"
    })?;
    let rest = rest.as_bytes();
    if let Some(r) = rest.strip_prefix(b"R") {
        let dlc = match r {
            [] => 0,
            [c] => usize::from(
                hex_nibble(*c)
                    .filter(|&d| d <= 8)
                    .ok_or("remote DLC must be 0..8")?,
            ),
            _ => return Err("remote frame: at most one DLC digit after R"),
        };
        return CanFrame::new_remote(id, dlc).ok_or("bad remote frame");
    }
    let (fd, brs, data) = match rest.strip_prefix(b"#") {
        Some(r) => {
            let (&f, d) = r
                .split_first()
                .ok_or("CAN FD frame needs a flags digit after ##")?;
            let flags = hex_nibble(f).ok_or("CAN FD flags digit is not hex")?;
            (true, flags & 1 != 0, d)
        }
        None => (false, false, rest),
    };
    let mut buf = [0u8; 64];
    let mut n = 0;
    let mut i = 0;
    while i < data.len() {
        if data[i] == b'.' {
            i += 1;
            continue;
        }
        let hi = hex_nibble(data[i]).ok_or("data is not hexadecimal")?;
        let lo = data
            .get(i + 1)
            .copied()
            .and_then(hex_nibble)
            .ok_or("data must be whole hex byte pairs")?;
        if n == buf.len() {
            return Err("more than 64 data bytes");
        }
        buf[n] = hi << 4 | lo;
        n += 1;
        i += 2;
    }
    if fd {
        CanFrame::new_fd(id, &buf[..n], brs)
            .ok_or("CAN FD length must be 0..8, 12, 16, 20, 24, 32, 48 or 64")
    } else {
        CanFrame::new_data(id, &buf[..n])
            .filter(|_| n <= 8)
            .ok_or("classic CAN frame has more than 8 data bytes")
    }
}

/// Reads `candump -L` records from any [`BufRead`]; blank lines are skipped. Each item is a
/// record or an error naming the line number. A line that is not UTF-8 is a
/// [`BusError::Parse`] error and reading goes on with the next line; a line longer than
/// [`crate::limits::MAX_LINE_BYTES`] or a read error is a [`BusError::Io`] error and ends the
/// iteration (there may be no end of that line to skip to: `/dev/zero`).
pub struct CandumpReader<R: BufRead> {
    input: R,
    line_no: usize,
    buf: Vec<u8>,
    limit: usize,
    done: bool,
}

impl<R: BufRead> CandumpReader<R> {
    /// Wrap a reader.
    pub fn new(input: R) -> Self {
        Self::with_line_limit(input, crate::limits::MAX_LINE_BYTES)
    }

    /// Wrap a reader with another line-length limit (tests).
    pub fn with_line_limit(input: R, limit: usize) -> Self {
        Self {
            input,
            line_no: 0,
            buf: Vec::new(),
            limit,
            done: false,
        }
    }
}

impl<R: BufRead> Iterator for CandumpReader<R> {
    type Item = Result<LogRecord, BusError>;

    fn next(&mut self) -> Option<Self::Item> {
        use crate::limits::{read_line, Line};
        while !self.done {
            self.line_no += 1;
            let fatal = |source: std::io::Error| BusError::Io {
                context: format!("reading candump log line {}", self.line_no),
                source,
            };
            match read_line(&mut self.input, &mut self.buf, self.limit) {
                Ok(Line::Eof) => self.done = true,
                Ok(Line::Read) => {
                    let Ok(text) = std::str::from_utf8(&self.buf) else {
                        return Some(Err(BusError::Parse {
                            line: self.line_no,
                            reason: "not UTF-8 text".into(),
                            text: String::from_utf8_lossy(&self.buf)
                                .chars()
                                .take(80)
                                .collect(),
                        }));
                    };
                    let t = text.trim();
                    if t.is_empty() {
                        continue;
                    }
                    return Some(parse_line(t, self.line_no));
                }
                Ok(Line::TooLong) => {
                    self.done = true;
                    return Some(Err(fatal(std::io::Error::new(
                        std::io::ErrorKind::InvalidData,
                        format!("longer than the limit of {} bytes", self.limit),
                    ))));
                }
                Err(e) => {
                    self.done = true;
                    return Some(Err(fatal(e)));
                }
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roundtrip_all_frame_forms() {
        for line in [
            "(1700000000.123456) vcan0 123#DEADBEEF",
            "(1700000000.000001) vcan0 1ABCDEF0#0102",
            "(0000000001.500000) can1 7FF#",
            "(1700000000.123456) vcan0 123#R4",
            "(1700000000.123456) vcan0 123#R",
            "(1700000000.124000) vcan0 123##1DEADBEEF00112233",
            "(1700000000.124000) vcan0 00000123##0000102030405060708090A0B",
        ] {
            let r = parse_line(line, 1).unwrap();
            assert_eq!(format_line(r.t, r.iface.as_str(), &r.frame), line);
        }
    }

    #[test]
    fn the_canonical_fast_path_reads_what_the_word_parser_reads() {
        let mut fast = 0;
        for line in [
            "(1700000000.123456) vcan0 123#DEADBEEF",
            "(1700000000.000001) vcan0 1ABCDEF0#0102",
            "(0000000001.500000) can1 7FF#",
            "(1700000000.123456) vcan0 123#R4",
            "(1700000000.124000) vcan0 00000123##0000102030405060708090A0B",
            "(9999999999999999999.999999) vcan0 123#00",
            "(99999999999999999999.999999) vcan0 123#00",
            "(18446744073709551616.000000) vcan0 123#00",
            "(+1.000000) vcan0 123#00",
            "(1.000000) vcan0 123#00 R",
            "(1.000000) vcan0 123#00 X",
            "(1.000000)  vcan0 123#00",
            "(1.000000) vcan0\t123#00",
            "(1.000000) vcan0 123#0",
            "(1.000000) vcan0 800#00",
            "(1.0000000) vcan0 123#00",
            "(1.00000) vcan0 123#00",
            "(1.00000a) vcan0 123#00",
            "(.000000) vcan0 123#00",
            "(1.000000)vcan0 123#00",
            "(1.000000) vcan0 ",
            "(1.000000)  123#00",
            "(1.000000) abcdefghijklmnopq 123#00",
            "(1.000000) é 123#00",
            "(1.000000) vcan0 123#00\u{a0}",
            "(1.000000) vcan0 123#00\n",
            "1.000000 vcan0 123#00",
            "(1700000000.123456) vcan0 123#de.ad",
        ] {
            let words = parse_words(line, 1);
            match parse_canonical(line) {
                Some(r) => {
                    fast += 1;
                    assert_eq!(words.ok(), Some(r), "{line:?}");
                }
                None => assert_eq!(parse_line(line, 1).ok(), words.ok(), "{line:?}"),
            }
        }
        assert_eq!(fast, 8);
    }

    #[test]
    fn sink_writes_exact_lines() {
        let f =
            CanFrame::new_data(make_id(0x123, false).unwrap(), &[0xDE, 0xAD, 0xBE, 0xEF]).unwrap();
        let mut s = CandumpSink::new(Vec::new(), "vcan0", "test");
        s.send(
            &f,
            Timestamp {
                secs: 1_700_000_000,
                micros: 123_456,
            },
        )
        .unwrap();
        assert_eq!(s.into_inner(), b"(1700000000.123456) vcan0 123#DEADBEEF\n");
    }

    #[test]
    fn lenient_forms() {
        let r = parse_line("(1700000000.5) vcan0 123#de.ad T", 1).unwrap();
        assert_eq!(
            r.t,
            Timestamp {
                secs: 1_700_000_000,
                micros: 500_000
            }
        );
        assert_eq!(r.frame.data(), &[0xDE, 0xAD]);
    }

    #[test]
    fn errors_name_the_line() {
        let input = "(1.000000) vcan0 123#00\n\n(2.000000) vcan0 1234#00\n";
        let got: Vec<_> = CandumpReader::new(input.as_bytes()).collect();
        assert_eq!(got.len(), 2);
        assert!(got[0].is_ok());
        let e = got[1].as_ref().unwrap_err().to_string();
        assert!(
            e.contains("line 3") && e.contains("3 (standard) or 8"),
            "{e}"
        );
        for bad in [
            "1.0 vcan0 123#00",
            "(1.0) vcan0 123#0",
            "(1.0) vcan0 123#000000000000000000",
            "(1.0) vcan0 800#00",
            "(1.0) vcan0 123##100000000000000000",
            "(1.0) vcan0 123#00 extra",
            "(1.0) vcan0",
        ] {
            assert!(parse_line(bad, 7).is_err(), "{bad}");
        }
    }

    #[test]
    fn interface_names_follow_linux_rules() {
        for ok in ["vcan0", "can-1_a", "x", "abcdefghijklmno"] {
            assert_eq!(check_iface_name(ok), Ok(()), "{ok}");
        }
        for bad in [
            "",
            "a b)c",
            "abcdefghijklmnop",
            ".",
            "..",
            "a/b",
            "a:b",
            "tab\t",
            "é",
        ] {
            assert!(check_iface_name(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn a_non_utf8_line_is_a_parse_error_and_reading_goes_on() {
        let input = b"(1.000000) vcan0 123#00\n\xff\xfe junk\n(2.000000) vcan0 124#01\n";
        let got: Vec<_> = CandumpReader::new(&input[..]).collect();
        assert_eq!(got.len(), 3, "{got:?}");
        assert!(got[0].is_ok() && got[2].is_ok());
        match &got[1] {
            Err(BusError::Parse {
                line: 2, reason, ..
            }) => assert!(reason.contains("UTF-8")),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_line_past_the_limit_ends_the_log_with_an_error_naming_it() {
        let input = b"(1.000000) vcan0 123#00\n(2.000000) vcan0 124#0102030405060708\nnever read\n";
        let got: Vec<_> = CandumpReader::with_line_limit(&input[..], 30).collect();
        assert_eq!(got.len(), 2, "{got:?}");
        let e = crate::report::chain(got[1].as_ref().unwrap_err());
        assert!(
            e.contains("line 2") && e.contains("limit of 30 bytes"),
            "{e}"
        );
        // An endless line (`/dev/zero`) ends too, after at most the limit in memory.
        let mut zeros = CandumpReader::new(std::io::BufReader::new(std::io::repeat(0)));
        assert!(matches!(zeros.next(), Some(Err(BusError::Io { .. }))));
        assert!(zeros.next().is_none());
    }
}
