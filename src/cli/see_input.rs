//! Inputs shared by `tldv plot`, `tldv export` and `tldv monitor`: the DBC and a candump log.

use crate::bus::candump::{CandumpReader, LogRecord};
use crate::codec::Database;
use crate::signals::DEFAULT_DBC;
use anyhow::Context;
use std::io::{BufRead, BufReader};
use std::path::Path;

/// The DBC named by `--dbc`, or the built-in one.
pub fn load_db(path: Option<&Path>) -> anyhow::Result<Database> {
    Ok(match path {
        Some(p) => load_dbc_file(p, crate::codec::DbcKind::Send)?,
        None => Database::from_dbc_str(DEFAULT_DBC).context("built-in DBC")?,
    })
}

/// A DBC file; every error names the file once (a read error already does).
pub fn load_dbc_file(path: &Path, kind: crate::codec::DbcKind) -> anyhow::Result<Database> {
    Database::load_file(path, kind).map_err(|e| match e {
        crate::codec::DbcError::Read { .. } => anyhow::Error::new(e),
        other => anyhow::Error::new(other).context(format!("DBC {}", path.display())),
    })
}

/// Open a log file, or stdin for `-`.
pub fn open_log(path: &Path) -> anyhow::Result<Box<dyn BufRead + Send>> {
    Ok(if path.as_os_str() == "-" {
        Box::new(BufReader::new(std::io::stdin()))
    } else {
        Box::new(BufReader::new(std::fs::File::open(path).with_context(
            || format!("cannot open log {}", path.display()),
        )?))
    })
}

/// Every record of a candump log; the first bad line is an error naming the file.
pub fn read_records(path: &Path) -> anyhow::Result<Vec<LogRecord>> {
    CandumpReader::new(open_log(path)?)
        .collect::<Result<Vec<_>, _>>()
        .with_context(|| format!("reading {}", path.display()))
}
