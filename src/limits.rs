//! Limits on how much of an input is read, and the two bounded readers that enforce them.
//!
//! Nothing the gateway or its tools read may grow memory without end: a `tldv dump --log
//! /dev/zero` or a `--config` pointing at a named pipe must end with an error, not with the
//! machine out of memory. Every line-oriented text input (candump logs for `dump`, `monitor`,
//! `plot`, `export`, `tldv-replay can`, vehicle logs; sample CSV) is read with
//! [`read_line`], and every whole-file text input (configuration, DBC, scenario) with
//! [`read_file`]:
//!
//! | input | limit | past it |
//! |---|---|---|
//! | one line of a text log | [`MAX_LINE_BYTES`] (64 KiB; a CAN FD candump line is < 200 B) | an error naming the line; reading stops |
//! | a configuration or scenario file | [`MAX_CONFIG_BYTES`] (1 MiB; the shipped ones are < 20 KiB) | an error naming the file |
//! | a DBC file | [`MAX_DBC_BYTES`] (16 MiB; the largest of the opendbc corpus is < 1 MiB) | an error naming the file |
//!
//! Recordings and wire records are bounded by their own format (`crate::head::protocol`).

use std::io::{self, BufRead, Read};
use std::path::Path;

/// Longest line of a text log, newline excluded.
pub const MAX_LINE_BYTES: usize = 64 * 1024;
/// Largest configuration or scenario file.
pub const MAX_CONFIG_BYTES: u64 = 1024 * 1024;
/// Largest DBC file.
pub const MAX_DBC_BYTES: u64 = 16 * 1024 * 1024;

/// What [`read_line`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Line {
    /// A line (possibly the last one, without a newline) is in the buffer, newline removed.
    Read,
    /// End of input, nothing read.
    Eof,
    /// The line is longer than the limit; the buffer holds its first `limit` bytes and the
    /// rest of it has not been read.
    TooLong,
}

/// Reads one line (up to `\n`, which is consumed and not stored) of at most `limit` bytes
/// into `buf` (cleared first), never holding more than `limit` bytes whatever the input.
/// Bytes are returned as they are: the caller decides what a non-UTF-8 line means.
pub fn read_line<R: BufRead + ?Sized>(
    input: &mut R,
    buf: &mut Vec<u8>,
    limit: usize,
) -> io::Result<Line> {
    buf.clear();
    let mut any = false;
    loop {
        let chunk = match input.fill_buf() {
            Ok(c) => c,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(e),
        };
        if chunk.is_empty() {
            return Ok(if any { Line::Read } else { Line::Eof });
        }
        any = true;
        let (take, newline) = match memchr::memchr(b'\n', chunk) {
            Some(i) => (i, true),
            None => (chunk.len(), false),
        };
        let room = limit - buf.len();
        if take > room {
            buf.extend_from_slice(&chunk[..room]);
            input.consume(room);
            return Ok(Line::TooLong);
        }
        buf.extend_from_slice(&chunk[..take]);
        input.consume(take + usize::from(newline));
        if newline {
            return Ok(Line::Read);
        }
    }
}

/// Reads a whole file of at most `limit` bytes. A larger file (or an endless one such as
/// `/dev/zero` or a pipe) is an `InvalidData` error saying the limit, after reading at most
/// `limit + 1` bytes.
pub fn read_file(path: &Path, limit: u64) -> io::Result<Vec<u8>> {
    let f = std::fs::File::open(path)?;
    let mut bytes = Vec::new();
    f.take(limit.saturating_add(1)).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > limit {
        return Err(too_large(limit));
    }
    Ok(bytes)
}

/// [`read_file`] for a text file: not UTF-8 is an `InvalidData` error.
pub fn read_text_file(path: &Path, limit: u64) -> io::Result<String> {
    String::from_utf8(read_file(path, limit)?).map_err(|e| {
        io::Error::new(
            io::ErrorKind::InvalidData,
            format!("not UTF-8 text (at byte {})", e.utf8_error().valid_up_to()),
        )
    })
}

fn too_large(limit: u64) -> io::Error {
    io::Error::new(
        io::ErrorKind::InvalidData,
        format!("larger than the limit of {limit} bytes (not a text file of this kind?)"),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lines(input: &[u8], limit: usize) -> Vec<(Line, Vec<u8>)> {
        // A tiny BufReader capacity makes lines span many fill_buf chunks.
        let mut r = io::BufReader::with_capacity(3, input);
        let mut out = Vec::new();
        let mut buf = Vec::new();
        loop {
            let l = read_line(&mut r, &mut buf, limit).unwrap();
            out.push((l, buf.clone()));
            if l != Line::Read {
                return out;
            }
        }
    }

    #[test]
    fn lines_are_split_at_newlines_with_or_without_a_final_one() {
        let got = lines(b"ab\n\ncdefg\nh", 8);
        let want: Vec<(Line, Vec<u8>)> = vec![
            (Line::Read, b"ab".to_vec()),
            (Line::Read, b"".to_vec()),
            (Line::Read, b"cdefg".to_vec()),
            (Line::Read, b"h".to_vec()),
            (Line::Eof, b"".to_vec()),
        ];
        assert_eq!(got, want);
    }

    #[test]
    fn a_line_of_exactly_the_limit_is_read_one_byte_more_is_too_long() {
        assert_eq!(lines(b"abcd\n", 4)[0], (Line::Read, b"abcd".to_vec()));
        assert_eq!(lines(b"abcd", 4)[0], (Line::Read, b"abcd".to_vec()));
        assert_eq!(lines(b"abcde\n", 4)[0], (Line::TooLong, b"abcd".to_vec()));
    }

    #[test]
    fn an_endless_line_stops_at_the_limit() {
        let mut zeros = io::BufReader::new(io::repeat(0));
        let mut buf = Vec::new();
        assert_eq!(
            read_line(&mut zeros, &mut buf, 1000).unwrap(),
            Line::TooLong
        );
        assert_eq!(buf.len(), 1000);
    }

    #[test]
    fn files_past_the_limit_are_errors_and_dev_zero_ends() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f");
        std::fs::write(&p, b"12345").unwrap();
        assert_eq!(read_file(&p, 5).unwrap(), b"12345");
        let e = read_file(&p, 4).unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::InvalidData);
        assert!(e.to_string().contains("limit of 4 bytes"), "{e}");
        let e = read_file(Path::new("/dev/zero"), 1 << 20).unwrap_err();
        assert!(e.to_string().contains("limit"), "{e}");
        std::fs::write(&p, b"a\xffb").unwrap();
        let e = read_text_file(&p, 10).unwrap_err();
        assert!(e.to_string().contains("UTF-8"), "{e}");
    }
}
