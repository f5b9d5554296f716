//! `tldv check`: validate a configuration together with its DBC and print the effective plan.

use super::run::ConfigArgs;
use crate::ambiguity::TrackingLimits;
use crate::app::assemble::{build_encoder, build_pipeline, build_vehicle, send_plan};
use crate::app::config::InputSource;
use crate::app::design::{design, tracking, SamplingPlan};
use crate::gateway::schedule::Mode;
use crate::head::protocol::recording::RecordingReader;
use crate::head::sampling::SamplingMode;
use anyhow::Result;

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
    // The vehicle stage as `run` builds it: its DBC, the yaw-rate and speed signals in it,
    // a `log:` file (a `can:` interface is not opened here).
    let vehicle = build_vehicle(&config, std::time::Instant::now())?;
    let g = config.geometry.build()?;
    // A wav:, sigmf: or raw file: input is opened here, so a bad header fails the check
    // with the file and the key named.
    let blocks = crate::service::input::open_blocks(&config)?;
    outln!("config   {}", config.origin);
    outln!(
        "input    {} (pace {})",
        config.input.source,
        config.input.pace
    );
    if let Some(b) = &blocks {
        outln!("  {}", b.describe());
    } else if let (crate::app::config::InputFormat::Raw, Some(r)) =
        (config.input.format, config.input.raw)
    {
        outln!("  raw samples: {}", r.describe());
    } else if let InputSource::Serial { baud, .. } = &config.input.source {
        outln!(
            "  Doppler lines t_s,f1_hz…f{}_hz at {baud} baud, 8N1 (no SNR on the line)",
            g.beam_count()
        );
    }
    outln!(
        "output   {}, queue {} frames, retry {} ms",
        config.output.target,
        config.output.queue_len,
        config.output.retry_ms
    );
    if let Some(r) = &config.record {
        outln!(
            "record   {}{}{}",
            r.path,
            r.max_mb
                .map_or(String::new(), |m| format!(", a new file every {m} MB")),
            r.keep
                .map_or(String::new(), |k| format!(", the newest {k} kept"))
        );
    }
    if let Some(c) = &config.control {
        outln!(
            "control  socket {} (mode {:#o}), state file {}",
            c.socket
                .as_ref()
                .map_or("none (TLDV_Command only)".to_string(), |p| p
                    .display()
                    .to_string()),
            c.socket_mode,
            c.state_file
                .as_ref()
                .map_or("none".to_string(), |p| p.display().to_string())
        );
    }
    outln!(
        "dbc      {}",
        config
            .output
            .dbc
            .as_ref()
            .map_or("<embedded dbc/tldv.dbc>".to_string(), |p| p
                .display()
                .to_string())
    );
    if vehicle.is_some() {
        let v = config.vehicle_config();
        outln!(
            "vehicle  {} reference point(s), yaw rate {}.{} from {}",
            config.reference_points.len(),
            v.yaw_rate.message,
            v.yaw_rate.signal,
            v.source
        );
    }
    outln!(
        "geometry {} beams, λ {} nm, condition number {:.3}",
        g.beam_count(),
        config.geometry.wavelength_nm,
        g.condition_number()
    );
    for (i, b) in g.beams().iter().enumerate() {
        outln!(
            "  beam {}  A = ({:+.4}, {:+.4}, {:+.4})",
            i + 1,
            b.x,
            b.y,
            b.z
        );
    }
    let pipeline = build_pipeline(&config, g.beam_count())?;
    let d = pipeline.dsp();
    // Where the sampling mode comes from: a sim: scenario's head, a recording's header
    // (when it replaced the config's), or the config.
    let from = match &config.input.source {
        InputSource::Sim(_) => " (the sim: scenario's sampling)",
        InputSource::File(_) | InputSource::Wav(_) | InputSource::Sigmf(_)
            if d.direction != config.dsp.direction =>
        {
            " (the recording's sampling)"
        }
        _ if d.direction != config.dsp.direction => " (the raw stream's sampling)",
        _ => "",
    };
    // Real unsigned: the pipeline takes each beam's sign from input.sign_pattern (or the
    // scenario's / recording's).
    let direction = match d.direction {
        SamplingMode::RealUnsigned => {
            let signs: Vec<String> = pipeline
                .sign_pattern()
                .iter()
                .map(|s| s.to_string())
                .collect();
            format!("{}, signs {}", d.direction, signs.join(" "))
        }
        other => other.to_string(),
    };
    outln!(
        "dsp      {direction}{from}, estimator {}, window {}, averaging {} block(s), min N·K·SNR {} dB",
        d.estimator,
        d.window,
        d.averaging_blocks,
        d.min_block_snr_db
    );
    print_ranges(&config, &g, d)?;
    outln!("messages");
    for p in &plan {
        // A send plan holds only the kinds the encoder has.
        let Some(id) = encoder.id(p.kind).map(crate::codec::raw_id) else {
            continue;
        };
        let mode = match p.mode {
            Mode::Cyclic(d) => format!("cyclic every {} ms", d.as_millis()),
            Mode::OnMeasurement(d) => format!("on measurement, at most every {} ms", d.as_millis()),
        };
        outln!("  {:#05X}  {:<14} {mode}", id.0, p.kind.message_name());
    }
    outln!("ok");
    Ok(())
}

/// The unambiguous speed range and the range with tracking of the sampling in use (the
/// `sim:` scenario's or the recording's when the input is one, else `[dsp]`'s), with
/// `[ambiguity]`'s limits.
fn print_ranges(
    config: &crate::app::config::Config,
    g: &crate::physics::geometry::Geometry,
    d: &crate::dsp::EstimatorConfig,
) -> Result<()> {
    // The pipeline's direction is already the scenario's or the recording's where they set
    // it (build_pipeline); the rate and block length come from the input when it knows them.
    let (fs_hz, n, block_rate) = match &config.input.source {
        InputSource::Sim(name) => {
            let s = crate::app::assemble::load_scenario(name)?;
            Some((s.fs_hz, s.n as usize, Some(s.block_rate_hz)))
        }
        _ if raw_shape(config).is_some() => raw_shape(config),
        InputSource::File(p) => recording_shape(p, d.averaging_blocks),
        _ => None,
    }
    .unwrap_or((d.fs_hz, d.n, None));
    let plan = SamplingPlan {
        fs_hz,
        n,
        sampling: d.direction,
    };
    // Only the band figures are printed: a coarse resolution target (1 m/s) keeps the γ_max
    // part of the design from refusing fast sampling (40 MS/s cannot resolve 1 cm/s).
    let r = design(g, &plan, 1.0)?;
    let a = &config.ambiguity;
    let limits = TrackingLimits {
        max_accel_mps2: a.max_longitudinal_accel_mps2.max(a.max_lateral_accel_mps2),
        block_rate_hz: block_rate.unwrap_or(1000.0),
        max_dropout_s: config.gating.input_timeout_ms as f64 * 1e-3,
        max_speed_mps: a.max_speed_mps,
    };
    let t = tracking(g, &plan, &r, &limits)?;
    outln!(
        "range    unambiguous {:.3} m/s straight ahead ({:.3} m/s any heading) at fs {} Hz{}",
        r.max_speed_mps,
        r.max_speed_any_heading_mps,
        fs_hz,
        if block_rate.is_none() {
            "; block rate not known for this input, 1 kHz assumed"
        } else {
            ""
        }
    );
    outln!(
        "  (dropouts up to gating.input_timeout_ms; acquire = \"{}\")",
        a.acquire
    );
    let vehicle = config.vehicle_config();
    match &vehicle.speed {
        Some(s) if vehicle.source != crate::vehicle::VehicleSource::None => outln!(
            "  coarse speed {}.{} ({}) from {}: a start above the band can be resolved",
            s.message,
            s.signal,
            crate::vehicle::SignalUnit::as_str(s.unit),
            vehicle.source
        ),
        _ => outln!("  no coarse speed ([vehicle] speed): a start above the band stays invalid"),
    }
    super::design::print_tracking(
        &t,
        &limits,
        d.direction,
        r.max_speed_mps,
        a.start_above_band_factor,
    )?;
    Ok(())
}

/// Sample rate, block length and block rate of a `wav:`, `sigmf:` or raw input.
fn raw_shape(config: &crate::app::config::Config) -> Option<(f64, usize, Option<f64>)> {
    let f = match crate::service::input::open_blocks(config).ok().flatten() {
        Some(b) => *b.format(),
        None => match config.input.format {
            crate::app::config::InputFormat::Raw => config.input.raw?,
            crate::app::config::InputFormat::Tldv => return None,
        },
    };
    let n = f.block as usize / config.dsp.averaging_blocks.max(1);
    Some((f.fs_hz, n, Some(f.block_rate_hz())))
}

/// Sample rate, block length (per averaged block) and block rate of a recording, from its
/// first two records; `None` when it cannot be read (the run reports that).
fn recording_shape(path: &std::path::Path, averaging: usize) -> Option<(f64, usize, Option<f64>)> {
    let file = std::fs::File::open(path).ok()?;
    let mut r = RecordingReader::new(std::io::BufReader::new(file)).ok()?;
    let (fs_hz, n, t0) = r
        .next_record()
        .ok()
        .flatten()
        .map(|(_, v)| (v.header.sample_rate_hz, v.header.n, v.header.timestamp_ns))?;
    let rate = r.next_record().ok().flatten().and_then(|(_, v)| {
        let dt = v.header.timestamp_ns.checked_sub(t0)?;
        (dt > 0).then(|| 1e9 / dt as f64)
    });
    Some((fs_hz, n as usize / averaging.max(1), rate))
}
