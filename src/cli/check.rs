//! `tldv check`: validate a configuration together with its DBC and print the effective plan.

use super::run::ConfigArgs;
use anyhow::Result;
use tldv::assemble::{build_encoder, build_pipeline, send_plan};
use tldv::config::InputSource;
use tldv::dsp::Direction;
use tldv::gateway::schedule::Mode;

/// Flags of `tldv check`: the same as `tldv run`'s.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    config: ConfigArgs,
}

/// Run `tldv check`.
pub fn run(args: Args) -> Result<()> {
    let config = args.config.effective()?;
    let (encoder, _db) = build_encoder(&config)?;
    let plan = send_plan(&config, &encoder)?;
    let g = config.geometry.build()?;
    println!("config   {}", config.origin);
    println!(
        "input    {} (pace {})",
        config.input_source()?,
        config.input.pace
    );
    println!(
        "output   {}, queue {} frames, retry {} ms",
        config.output_target()?,
        config.output.queue_len,
        config.output.retry_ms
    );
    println!(
        "dbc      {}",
        config
            .output
            .dbc
            .as_ref()
            .map_or("<embedded dbc/tldv.dbc>".to_string(), |p| p
                .display()
                .to_string())
    );
    println!(
        "geometry {} beams, λ {} nm, condition number {:.3}",
        g.beam_count(),
        config.geometry.wavelength_nm,
        g.condition_number()
    );
    for (i, b) in g.beams().iter().enumerate() {
        println!(
            "  beam {}  A = ({:+.4}, {:+.4}, {:+.4})",
            i + 1,
            b.x,
            b.y,
            b.z
        );
    }
    let pipeline = build_pipeline(&config, g.beam_count())?;
    let d = pipeline.dsp();
    let from_sim = matches!(config.input_source()?, InputSource::Sim(_));
    // Real unsigned: the pipeline takes each beam's sign from input.sign_pattern.
    let direction = match d.direction {
        Direction::RealUnsigned { .. } => format!(
            "RealUnsigned, signs {:?} (input.sign_pattern)",
            config.input.sign_pattern
        ),
        other => format!("{other:?}"),
    };
    println!(
        "dsp      {direction}{}, estimator {:?}, window {:?}, averaging {} block(s), min N·K·SNR {} dB",
        if from_sim { " (the sim: scenario's sampling)" } else { "" },
        d.estimator,
        d.window,
        d.averaging_blocks,
        d.min_block_snr_db
    );
    println!("messages");
    for p in &plan {
        let id = tldv::codec::raw_id(encoder.id(p.kind));
        let mode = match p.mode {
            Mode::Cyclic(d) => format!("cyclic every {} ms", d.as_millis()),
            Mode::OnMeasurement(d) => format!("on measurement, at most every {} ms", d.as_millis()),
        };
        println!("  {:#05X}  {:<14} {mode}", id.0, p.kind.message_name());
    }
    println!("ok");
    Ok(())
}
