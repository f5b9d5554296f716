//! `tldv export LOG [--dbc F] --format mf4|csv|mf4-bus --out F`: a candump log as MDF4 or CSV
//! (see `crate::tools::export` for the file layouts); `tldv export REC --format sigmf --out
//! BASE [--config F]`: a recording of sample records as SigMF with the estimated Doppler per
//! block (`crate::tools::export::sigmf`).

use super::see_input::{load_db, open_log, read_records};
use crate::tools::decoded_log::DecodedLog;
use crate::tools::export::{write_csv, write_mf4, write_mf4_bus, Format};
use anyhow::Context;
use std::io::Write;
use std::path::PathBuf;

/// Flags of this subcommand.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The `candump -L` log (`-` for stdin); for `--format sigmf` a recording (`tldv
    /// simulate --out`, `tldv run --record`).
    #[arg(value_name = "LOG|REC")]
    log: PathBuf,
    /// DBC file (default: the DBC built into tldv, `dbc/tldv.dbc`).
    #[arg(long, value_name = "FILE")]
    dbc: Option<PathBuf>,
    /// mf4 (decoded signals), csv (decoded signals), mf4-bus (raw CAN bus logging), or
    /// sigmf (a recording's samples, `--out` is the base name of the pair).
    #[arg(long, value_name = "FORMAT")]
    format: String,
    /// Output file (`-` for stdout); for sigmf the base name: BASE.sigmf-data and
    /// BASE.sigmf-meta.
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// For sigmf: the config whose [geometry] and [dsp] estimate the Doppler per block
    /// (default: the embedded one).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
}

/// Run the subcommand. The log is decoded as it is read (only `mf4-bus` keeps the raw
/// records), and the output is written as it is made, into a temporary file beside `--out`
/// that replaces it only when complete: memory holds the decoded columns once, not also the
/// records and the whole output file (1 M frames: 504 MB before).
pub fn run(args: Args) -> anyhow::Result<()> {
    if args.format == "sigmf" {
        let config = match &args.config {
            Some(p) => crate::app::config::Config::load(p)?,
            None => crate::app::config::Config::embedded_default()?,
        };
        let s = crate::tools::export::sigmf::export_sigmf(&config, &args.log, &args.out)?;
        eprintln!(
            "tldv export: {} blocks, {} samples per channel of {} → {}.sigmf-data, .sigmf-meta",
            s.blocks,
            s.samples,
            s.datatype,
            args.out.display()
        );
        return Ok(());
    }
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
