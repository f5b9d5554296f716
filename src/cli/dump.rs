//! `tldv dump [IFACE | --log FILE | -] [--dbc F]... [--json [--choice-names]]`: decode CAN
//! frames with one or more DBCs.

use crate::bus::candump::{CandumpReader, IfaceName, LogRecord};
use crate::codec::{Database, DbcKind};
use crate::signals::DEFAULT_DBC;
use crate::tools::dump::{push_json_line, push_text_line, Dumper};
use anyhow::{bail, Context};
use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;

/// Flags of this subcommand.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// CAN interface to listen on (e.g. vcan0), or `-` to read a `candump -L` log on stdin.
    #[arg(value_name = "IFACE|-")]
    source: Option<String>,
    /// Read a `candump -L` log file instead.
    #[arg(long, value_name = "FILE", conflicts_with = "source")]
    log: Option<PathBuf>,
    /// DBC file, any a vehicle ships (UTF-8 or Windows-1252); repeat for several ECUs' DBCs
    /// (a frame decodes with the first that has its ID). Default: the DBC built into tldv,
    /// `dbc/tldv.dbc`.
    #[arg(long, value_name = "FILE")]
    dbc: Vec<PathBuf>,
    /// One JSON object per frame instead of text.
    #[arg(long)]
    json: bool,
    /// With --json: a signal whose value has a VAL_ description is that name (a string),
    /// as `cantools decode` shows it, instead of its number.
    #[arg(long, requires = "json")]
    choice_names: bool,
}

/// Run the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let dbs = if args.dbc.is_empty() {
        vec![Database::from_dbc_str(DEFAULT_DBC).context("built-in DBC")?]
    } else {
        args.dbc
            .iter()
            .map(|p| super::see_input::load_dbc_file(p, DbcKind::Decode))
            .collect::<Result<_, _>>()?
    };
    let mut dumper = Dumper::with_databases(dbs);
    let choice_names = args.choice_names;
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::with_capacity(1 << 16, stdout.lock());
    let json = args.json;
    // One line buffer for the whole stream.
    let (mut text, mut bytes) = (String::new(), Vec::new());
    let mut emit =
        |dumper: &mut Dumper, rec: &LogRecord, out: &mut dyn Write| -> std::io::Result<()> {
            let r = dumper.process(rec);
            let line = if json {
                bytes.clear();
                push_json_line(&mut bytes, &r, choice_names);
                bytes.push(b'\n');
                &bytes[..]
            } else {
                text.clear();
                push_text_line(&mut text, &r);
                text.push('\n');
                text.as_bytes()
            };
            out.write_all(line)
        };
    let input: Box<dyn BufRead> = match (&args.log, args.source.as_deref()) {
        (Some(p), _) => Box::new(BufReader::with_capacity(
            1 << 16,
            std::fs::File::open(p).with_context(|| format!("cannot open log {}", p.display()))?,
        )),
        (None, Some("-")) => Box::new(BufReader::with_capacity(1 << 16, std::io::stdin())),
        (None, Some(iface)) => return live(iface, &mut dumper, &mut out, &mut emit),
        (None, None) => bail!("say where frames come from: a CAN interface (tldv dump vcan0), --log FILE, or - for stdin"),
    };
    let mut bad = 0usize;
    for item in CandumpReader::new(input) {
        match item {
            Ok(rec) => emit(&mut dumper, &rec, &mut out)?,
            Err(e @ crate::bus::BusError::Parse { .. }) => {
                bad += 1;
                out.flush()?;
                eprintln!("tldv dump: {e}");
            }
            Err(e) => {
                let from = args
                    .log
                    .as_ref()
                    .map_or_else(|| "stdin".to_string(), |p| p.display().to_string());
                return Err(anyhow::Error::new(e).context(format!("reading {from}")));
            }
        }
    }
    out.flush()?;
    if bad > 0 {
        bail!("{bad} line(s) of the log could not be parsed (shown above)");
    }
    Ok(())
}

type Emit<'a> = dyn FnMut(&mut Dumper, &LogRecord, &mut dyn Write) -> std::io::Result<()> + 'a;

/// Listen on a live interface until Ctrl-C; each line is flushed as it comes.
fn live(
    iface: &str,
    dumper: &mut Dumper,
    out: &mut dyn Write,
    emit: &mut Emit<'_>,
) -> anyhow::Result<()> {
    let name = IfaceName::new(iface).with_context(|| format!("bad interface name {iface:?}"))?;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    rt.block_on(async {
        let mut src = crate::bus::socketcan::SocketCanSource::open(iface)?;
        loop {
            let next = tokio::select! {
                r = src.recv() => r,
                _ = tokio::signal::ctrl_c() => return Ok(()),
            };
            match next {
                Ok((frame, t)) => {
                    emit(
                        dumper,
                        &LogRecord {
                            t,
                            iface: name,
                            frame,
                        },
                        out,
                    )?;
                    out.flush()?;
                }
                Err(e @ crate::bus::BusError::ErrorFrame(_)) => eprintln!("tldv dump: {e}"),
                Err(e) => return Err(anyhow::Error::from(e)),
            }
        }
    })
}
