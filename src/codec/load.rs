//! Reading DBC files as real tools write them, and the two kinds of database.
//!
//! Text: UTF-8 (a byte-order mark is dropped), else Windows-1252 — what Vector CANdb++ writes
//! by default; CRLF and CR line ends are accepted by the grammar. The decoding uses
//! `encoding_rs` (re-exported by `can-dbc`), which maps all 256 bytes, so a file never fails
//! on its encoding.
//!
//! Kinds ([`DbcKind`]): a **send** database is the one the gateway writes frames with
//! (`dbc/tldv.dbc`): its not-available, range, layout and E2E rules are enforced and a
//! violation is an error. A **decode** database is anything a vehicle ships: the same file
//! compiles, but the gateway's rules only describe it (an E2E layout that does not fit is
//! ignored, a not-available entry inside the range narrows nothing, overlapping signals and
//! duplicate IDs are accepted as cantools accepts them) and never make loading fail.

use super::plan::Database;
use super::{DbcError, DbcKind};
use std::borrow::Cow;
use std::path::Path;

/// The text of a DBC file: UTF-8 (BOM dropped) if it is valid UTF-8, else Windows-1252.
pub fn decode_text(bytes: &[u8]) -> Cow<'_, str> {
    let bytes = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
    match std::str::from_utf8(bytes) {
        Ok(s) => Cow::Borrowed(s),
        Err(_) => {
            can_dbc::encodings::WINDOWS_1252
                .decode_without_bom_handling(bytes)
                .0
        }
    }
}

impl Database {
    /// Read, decode (see `decode_text`), parse and compile a DBC file of the given kind.
    pub fn load_file(path: &Path, kind: DbcKind) -> Result<Self, DbcError> {
        let bytes = crate::limits::read_file(path, crate::limits::MAX_DBC_BYTES).map_err(|e| {
            DbcError::Read {
                path: path.display().to_string(),
                source: e,
            }
        })?;
        // Callers name the file (every caller has it, and most say it already).
        Self::from_dbc_str_kind(&decode_text(&bytes), kind)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utf8_bom_and_cp1252() {
        assert_eq!(
            decode_text(b"\xEF\xBB\xBFVERSION \"\xC2\xB0\""),
            "VERSION \"°\""
        );
        assert_eq!(decode_text("CM_ \"Größe\"".as_bytes()), "CM_ \"Größe\"");
        // Windows-1252: 0xB0 degree, 0xE4 a-umlaut, 0x80 euro sign.
        assert_eq!(decode_text(b"\"\xB0C \xE4 \x80\""), "\"°C ä €\"");
    }

    #[test]
    fn crlf_file_loads() {
        let text = "VERSION \"\"\r\n\r\nNS_ :\r\n\r\nBS_:\r\n\r\nBU_: A\r\n\r\nBO_ 1 M: 1 A\r\n SG_ S : 0|8@1+ (1,0) [0|0] \"\" A\r\n\r\n";
        let db = Database::from_dbc_str_kind(text, DbcKind::Decode).unwrap();
        assert_eq!(db.messages()[0].signals[0].name, "S");
    }
}
