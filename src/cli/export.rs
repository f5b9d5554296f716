//! `tldv export LOG [--dbc F] --format mf4|csv|mf4-bus --out F`: a candump log as MDF4 or CSV
//! (see `tldv::export` for the file layouts).

use super::see_input::{load_db, read_records};
use anyhow::Context;
use std::io::Write;
use std::path::PathBuf;
use tldv::decoded_log::DecodedLog;
use tldv::export::{write_csv, write_mf4, write_mf4_bus, Format};

/// Flags of this subcommand.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The `candump -L` log (`-` for stdin).
    #[arg(value_name = "LOG")]
    log: PathBuf,
    /// DBC file (default: the DBC built into tldv, `dbc/tldv.dbc`).
    #[arg(long, value_name = "FILE")]
    dbc: Option<PathBuf>,
    /// mf4 (decoded signals), csv (decoded signals) or mf4-bus (raw CAN bus logging).
    #[arg(long, value_name = "FORMAT")]
    format: String,
    /// Output file (`-` for stdout).
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
}

/// Run the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let format: Format = args.format.parse()?;
    let records = read_records(&args.log)?;
    let mut bytes = Vec::new();
    match format {
        Format::Mf4Bus => write_mf4_bus(&records, &mut bytes)?,
        Format::Mf4 | Format::Csv => {
            let db = load_db(args.dbc.as_deref())?;
            let log = DecodedLog::from_records(&records, db)
                .with_context(|| format!("decoding {}", args.log.display()))?;
            if format == Format::Mf4 {
                write_mf4(&log, &mut bytes)?;
            } else {
                write_csv(&log, &mut bytes)?;
            }
        }
    }
    if args.out.as_os_str() == "-" {
        let mut out = std::io::stdout().lock();
        out.write_all(&bytes)?;
        out.flush()?;
    } else {
        std::fs::write(&args.out, &bytes)
            .with_context(|| format!("cannot write {}", args.out.display()))?;
    }
    Ok(())
}
