//! `tldv export LOG [--dbc F] --format mf4|csv|mf4-bus --out F`: a candump log as MDF4 or CSV
//! (see `crate::tools::export` for the file layouts).

use super::see_input::{load_db, open_log, read_records};
use crate::tools::decoded_log::DecodedLog;
use crate::tools::export::{write_csv, write_mf4, write_mf4_bus, Format};
use anyhow::Context;
use std::io::Write;
use std::path::PathBuf;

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

/// Run the subcommand. The log is decoded as it is read (only `mf4-bus` keeps the raw
/// records), and the output is written as it is made, into a temporary file beside `--out`
/// that replaces it only when complete: memory holds the decoded columns once, not also the
/// records and the whole output file (1 M frames: 504 MB before).
pub fn run(args: Args) -> anyhow::Result<()> {
    let format: Format = args.format.parse()?;
    let write = |out: &mut dyn Write| -> anyhow::Result<()> {
        let mut out = std::io::BufWriter::new(out);
        match format {
            Format::Mf4Bus => write_mf4_bus(&read_records(&args.log)?, &mut out)?,
            Format::Mf4 | Format::Csv => {
                let db = load_db(args.dbc.as_deref())?;
                let log = DecodedLog::read(open_log(&args.log)?, db)
                    .with_context(|| format!("decoding {}", args.log.display()))?;
                if format == Format::Mf4 {
                    write_mf4(&log, &mut out)?;
                } else {
                    write_csv(&log, &mut out)?;
                }
            }
        }
        out.flush()?;
        Ok(())
    };
    if args.out.as_os_str() == "-" {
        return write(&mut std::io::stdout().lock());
    }
    let dir = match args.out.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => std::path::Path::new("."),
    };
    let mut tmp = tempfile::NamedTempFile::new_in(dir)
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    write(tmp.as_file_mut())?;
    // A temporary file is created 0600; the export is an ordinary file (as `fs::write`
    // made it before).
    use std::os::unix::fs::PermissionsExt;
    tmp.as_file()
        .set_permissions(std::fs::Permissions::from_mode(0o644))
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    tmp.persist(&args.out)
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    Ok(())
}
