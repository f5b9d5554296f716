//! Issue 10's figures: per scenario, the frames an ECU receives compared with the truth at
//! each frame's own time — invalid `TLDV_Velocity` fraction, vx / vy RMS error and bias,
//! slip RMS error, RMS(error)/RMS(σ) — for `[filter] mode = "newest"` (the gateway before
//! the filter) and `"kalman"` (the default), each run through the gateway (the in-process
//! equivalent of `tldv run --input sim:S --pace fast --output log:L`) and decoded from the
//! bus with the DBC; a plain per-cycle mean as a reference; plus the filter's step and ramp
//! response, and the DSP's σ on broadened lines.
//!
//! `cargo bench --bench filter_eval` prints markdown tables (`-- --quick` runs 1 s of each
//! scenario); with `TLDV_BENCH_DOCS=docs/performance.md` it replaces the part between
//! `<!-- filter:begin -->` and `<!-- filter:end -->` of that file.

#![allow(clippy::unwrap_used, clippy::expect_used)] // bench code: a panic is the failure report

#[path = "common/bound.rs"]
mod bound;

use embedded_can::Frame;
use tldv::app::assemble::{build_pipeline, load_scenario};
use tldv::app::config::Config;
use tldv::codec::{CanFrame, Database};
use tldv::filter::{AxisMeasurement, FilterConfig, VelocityFilter};
use tldv::physics::solve::{ComponentStatus, Solver};
use tldv::signals::DEFAULT_DBC;
use tldv::sim::{MotionProfile, Scenario, Simulator};
use tldv::testkit::offline::run_to_memory;

/// Scenarios: the shipped built-ins, then the ones written for this issue.
const SCENARIOS: &[&str] = &[
    "straight",
    "cornering",
    "bumpy",
    "standstill",
    "config/scenarios/drift20.toml",
    "config/scenarios/braking.toml",
    "config/scenarios/smooth.toml",
    "config/scenarios/rough.toml",
];

/// `TLDV_Velocity` cycle (ms), as in the DBC.
const CYCLE_MS: u64 = 10;
/// DBC resolution of Vx / Vy (m/s) and of SlipAngle (°).
const V_STEP: f64 = 0.01;
const SLIP_STEP: f64 = 0.01;
/// Slip is sent above this speed (gating default).
const SLIP_ON_MPS: f64 = 1.0;

/// One frame as the ECU sees it.
#[derive(Debug, Clone, Copy)]
struct Seen {
    t_s: f64,
    vx: Option<f64>,
    vy: Option<f64>,
    sigma: [Option<f64>; 2],
    slip_deg: Option<f64>,
}

#[derive(Debug, Default, Clone, Copy)]
struct Stats {
    frames: usize,
    invalid: usize,
    mean_speed: f64,
    rms: [f64; 2],
    bias: [f64; 2],
    ratio: [f64; 2],
    slip_rms: f64,
    slip_n: usize,
}

fn stats(seen: &[Seen], profile: &MotionProfile) -> Stats {
    let mut s = Stats {
        frames: seen.len(),
        ..Default::default()
    };
    let (mut e2, mut e1, mut s2, mut n) = ([0.0; 2], [0.0; 2], [0.0; 2], [0usize; 2]);
    let (mut sl2, mut speed) = (0.0, 0.0);
    for f in seen {
        let truth = profile.at(f.t_s).v;
        speed += truth.x.hypot(truth.y);
        if f.vx.is_none() {
            s.invalid += 1;
        }
        for (j, v) in [f.vx, f.vy].into_iter().enumerate() {
            let (Some(v), Some(sig)) = (v, f.sigma[j]) else {
                continue;
            };
            let e = v - truth[j];
            e2[j] += e * e;
            e1[j] += e;
            s2[j] += sig * sig;
            n[j] += 1;
        }
        if let Some(sl) = f.slip_deg {
            let want = truth.y.atan2(truth.x).to_degrees();
            sl2 += (sl - want).powi(2);
            s.slip_n += 1;
        }
    }
    s.mean_speed = speed / seen.len().max(1) as f64;
    for j in 0..2 {
        let k = n[j].max(1) as f64;
        s.rms[j] = (e2[j] / k).sqrt();
        s.bias[j] = e1[j] / k;
        s.ratio[j] = s.rms[j] / (s2[j] / k).sqrt();
    }
    s.slip_rms = (sl2 / s.slip_n.max(1) as f64).sqrt();
    s
}

fn value(db: &Database, frame: &CanFrame, signal: &str) -> Option<f64> {
    let plan = db.message(frame.id())?;
    let s = &plan.signals[plan.signal_index(signal)?];
    s.active(plan.mux_value(frame.data()))
        .then(|| s.decode(frame.data()))
        .flatten()
}

/// `signal` when its valid bit `flag` is 1.
fn valid(db: &Database, frame: &CanFrame, flag: &str, signal: &str) -> Option<f64> {
    (value(db, frame, flag)? == 1.0)
        .then(|| value(db, frame, signal))
        .flatten()
}

/// The scenario's records and the truth of each.
fn records(sc: &Scenario, seconds: Option<f64>) -> (Vec<Vec<u8>>, Vec<tldv::sim::truth::Truth>) {
    let mut sim = Simulator::new(sc).expect("simulator");
    if let Some(d) = seconds {
        sim.limit_blocks((d * sc.block_rate_hz) as u64);
    }
    let (mut out, mut truth) = (Vec::new(), Vec::new());
    loop {
        let mut buf = Vec::new();
        match sim.next_record(&mut buf).expect("synthesis") {
            Some(t) => {
                out.push(buf);
                truth.push(t);
            }
            None => return (out, truth),
        }
    }
}

/// The oracle's frames as the ECU would see them: vx, vy rounded to the bus step, the slip
/// from the filter's unrounded vx, vy above the slip speed (as the gateway computes it),
/// with the analytic bound as their σ.
fn oracle_seen(o: &bound::Oracle) -> Vec<Seen> {
    o.frames
        .iter()
        .map(|&(t_s, vx, vy)| Seen {
            t_s,
            vx: vx.map(|v| quantise(v, V_STEP)),
            vy: vy.map(|v| quantise(v, V_STEP)),
            sigma: [Some(o.analytic[0]), Some(o.analytic[1])],
            slip_deg: vx
                .zip(vy)
                .filter(|(x, y)| x.hypot(*y) >= SLIP_ON_MPS)
                .map(|(x, y)| quantise(y.atan2(x).to_degrees(), SLIP_STEP)),
        })
        .collect()
}

fn config(name: &str, mode: &str) -> Config {
    Config::from_toml(
        &format!(
            "[input]\nsource = \"sim:{name}\"\n[filter]\nmode = \"{mode}\"\n[log]\nsummary_interval_s = 0\n"
        ),
        "filter_eval",
    )
    .expect("config")
}

/// The gateway with `[filter] mode = mode`: frames decoded from the bus; each
/// `TLDV_Velocity` frame is paired with the σ of the newest `TLDV_Quality` page 1 before it
/// (what an ECU has at that moment) and the `TLDV_Angles` frame of the same tick.
fn gateway(name: &str, recs: &[Vec<u8>], mode: &str) -> Vec<Seen> {
    let cfg = config(name, mode);
    let (_, frames) = run_to_memory(&cfg, recs, 1 << 16).expect("run");
    let db = Database::from_dbc_str(DEFAULT_DBC).expect("dbc");
    let id = |n: &str| db.message_by_name(n).expect("message").id;
    let (vel, qual, ang) = (id("TLDV_Velocity"), id("TLDV_Quality"), id("TLDV_Angles"));
    let t0 = frames.first().map_or(0.0, |f| f.0.as_secs_f64());
    let mut sigma = [None, None];
    let mut out = Vec::new();
    for (ts, f) in &frames {
        if f.id() == qual {
            if let (Some(x), Some(y)) = (value(&db, f, "SigmaVx"), value(&db, f, "SigmaVy")) {
                sigma = [Some(x), Some(y)];
            }
        } else if f.id() == ang {
            // Angles leave right after Velocity in the same tick.
            if let Some(last) = out.last_mut() {
                let last: &mut Seen = last;
                last.slip_deg = valid(&db, f, "SlipValid", "SlipAngle");
            }
        } else if f.id() == vel {
            out.push(Seen {
                t_s: ts.as_secs_f64() - t0,
                vx: valid(&db, f, "VxValid", "Vx"),
                vy: valid(&db, f, "VyValid", "Vy"),
                sigma,
                slip_deg: None,
            });
        }
    }
    out
}

fn quantise(v: f64, step: f64) -> f64 {
    (v / step).round() * step
}

/// The plain mean of each cycle's valid measurements (the baseline, not a mode of
/// the gateway): value and σ of the mean (from the measurements' own σ), no prediction.
fn cycle_mean(name: &str, recs: &[Vec<u8>]) -> Vec<Seen> {
    let cfg = config(name, "newest");
    let mut pipeline = build_pipeline(&cfg, 3).expect("pipeline");
    let solver = Solver::new(&cfg.geometry.build().expect("geometry")).expect("solver");
    let mut out = Vec::new();
    let mut next_ns = 0u64;
    let mut t_first = None;
    // Per axis: Σ value, Σ variance, count.
    let mut acc = [(0.0, 0.0, 0usize); 2];
    let emit = |acc: &mut [(f64, f64, usize); 2], t_ns: u64, out: &mut Vec<Seen>| {
        let q2 = V_STEP * V_STEP / 12.0;
        let v = acc.map(|(s, _, n)| (n > 0).then(|| s / n as f64));
        let sig = acc.map(|(_, var, n)| {
            (n > 0).then(|| quantise((var / (n * n) as f64 + q2).sqrt(), 0.001))
        });
        let slip = match (v[0], v[1]) {
            (Some(x), Some(y)) if x.hypot(y) >= SLIP_ON_MPS => {
                Some(quantise(y.atan2(x).to_degrees(), SLIP_STEP))
            }
            _ => None,
        };
        out.push(Seen {
            t_s: t_ns as f64 * 1e-9,
            vx: v[0].map(|x| quantise(x, V_STEP)),
            vy: v[1].map(|x| quantise(x, V_STEP)),
            sigma: sig,
            slip_deg: slip,
        });
        *acc = [(0.0, 0.0, 0); 2];
    };
    for r in recs {
        let Ok(m) = pipeline.process(r) else { continue };
        let t0 = *t_first.get_or_insert(m.head_time_ns);
        let t = m.head_time_ns - t0;
        while next_ns < t {
            emit(&mut acc, next_ns, &mut out);
            next_ns += CYCLE_MS * 1_000_000;
        }
        let sig: Vec<f64> = (0..3).map(|b| m.sigma_hz[b].unwrap_or(0.0)).collect();
        if let Ok(sol) = solver.solve_masked(&m.doppler_hz[..3], &m.valid[..3], Some(&sig)) {
            for (j, a) in acc.iter_mut().enumerate() {
                if let (ComponentStatus::Exact, Some(v), Some(s)) =
                    (sol.status[j], sol.component(j), sol.sigma(j))
                {
                    *a = (a.0 + v, a.1 + s * s, a.2 + 1);
                }
            }
        }
        if next_ns == t {
            emit(&mut acc, next_ns, &mut out);
            next_ns += CYCLE_MS * 1_000_000;
        }
    }
    out
}

/// Step and ramp response of the filter on noise-free measurements at 1 kHz whose claimed
/// σ is 40 mm/s (the straight scenario's per-measurement scatter), read at 10 ms frames.
/// Returns (delay to 50 % of a `step` (ms), its overshoot (fraction), the steady error on
/// a 5 m/s² ramp (m/s) and that error as a delay (ms)).
fn responses(fc: &FilterConfig, step: f64) -> (f64, f64, f64, f64) {
    let r = 0.04f64 * 0.04;
    let run = |truth: &dyn Fn(f64) -> f64| {
        let mut f = VelocityFilter::new(fc).expect("filter");
        let mut seen = Vec::new();
        for k in 0..3000u64 {
            let t = k * 1_000_000;
            let z = Some(AxisMeasurement {
                value: truth(k as f64 * 1e-3),
                variance: Some(r),
            });
            f.update(t, [z, None, None]);
            if k % CYCLE_MS == 0 {
                if let Some(o) = f.output(0, t) {
                    seen.push((t as f64 * 1e-9, o.value));
                }
            }
        }
        seen
    };
    // The step at 1 s: frames at 1 s and later, delay to 50 %, overshoot.
    let stepped = run(&|t| if t >= 1.0 { 10.0 + step } else { 10.0 });
    let half = stepped
        .iter()
        .find(|(t, v)| *t >= 1.0 && *v >= 10.0 + step / 2.0)
        .map_or(f64::NAN, |(t, _)| t - 1.0);
    let over = stepped
        .iter()
        .filter(|(t, _)| *t >= 1.0)
        .map(|(_, v)| v - 10.0 - step)
        .fold(0.0f64, f64::max)
        / step;
    // Ramp 5 m/s² from 1 s: the steady error (mean over 2–3 s) and its equivalent delay.
    let ramp = run(&|t| 10.0 + 5.0 * (t - 1.0).max(0.0));
    let late: Vec<f64> = ramp
        .iter()
        .filter(|(t, _)| *t >= 2.0)
        .map(|(t, v)| v - (10.0 + 5.0 * (t - 1.0)))
        .collect();
    let lag = late.iter().sum::<f64>() / late.len().max(1) as f64;
    (half * 1e3, over, lag, -lag / 5.0 * 1e3)
}

/// One beam's estimator on Wiener-phase (Lorentzian) lines of FWHM `gamma` bins at a
/// per-sample SNR of 0 dB (N·SNR 30 dB), tone uniform within bin 200: RMSE / RMS(σ_hz), the
/// smoothed width against the truth, and the invalid fraction.
fn line_row(real: bool, gamma: f64, trials: usize) -> String {
    use rand::{Rng, SeedableRng};
    use std::f64::consts::PI;
    use tldv::dsp::{BeamEstimator, EstimatorConfig};
    use tldv::head::sampling::SamplingMode;
    let n = 1024;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let direction = if real {
        SamplingMode::RealShift { shift_hz: 1.0 }
    } else {
        SamplingMode::Iq
    };
    let cfg = EstimatorConfig {
        fs_hz: n as f64,
        n,
        direction,
        ..Default::default()
    };
    let mut e = BeamEstimator::new(&cfg).expect("estimator");
    let (mut e2, mut s2, mut ok, mut w) = (0.0, 0.0, 0usize, 0.0);
    let mut x = Vec::with_capacity(2 * n);
    for _ in 0..trials {
        let f0 = 200.0 + rng.random::<f64>();
        let step = (2.0 * PI * gamma / n as f64).sqrt();
        let mut ph: f64 = rng.random_range(0.0..2.0 * PI);
        x.clear();
        for i in 0..n {
            let th = 2.0 * PI * f0 * i as f64 / n as f64 + ph;
            let (a, b): (f64, f64) = (
                rng.sample(rand_distr::StandardNormal),
                rng.sample(rand_distr::StandardNormal),
            );
            if real {
                // η = A²/(2σ²) = 1 with A = √2, σ = 1.
                x.push((2f64.sqrt() * th.cos() + a) as f32);
            } else {
                // ρ = A²/σ² = 1 with A = 1, σ² = 1.
                x.push((th.cos() + a * 0.5f64.sqrt()) as f32);
                x.push((th.sin() + b * 0.5f64.sqrt()) as f32);
            }
            let dw: f64 = rng.sample(rand_distr::StandardNormal);
            ph += step * dw;
        }
        let r = if real {
            e.estimate_real_f32(&x)
        } else {
            e.estimate_iq_f32(&x)
        };
        w += e.line_width_hz();
        if let (Ok(f), Some(sig)) = (r.result, r.sigma_hz) {
            let f = if real { f + 1.0 } else { f };
            e2 += (f - f0).powi(2);
            s2 += sig * sig;
            ok += 1;
        }
    }
    let k = ok.max(1) as f64;
    format!(
        "| {} | {gamma} | {:.3} | {:.3} | {:.2} | {:.3} | {:.1} % |\n",
        if real { "real" } else { "complex" },
        (e2 / k).sqrt(),
        (s2 / k).sqrt(),
        (e2 / s2.max(1e-300)).sqrt(),
        w / trials as f64,
        100.0 * (trials - ok) as f64 / trials as f64
    )
}

/// A drive drawn at random over the class of issue 10's scenarios: I/Q at 40 MHz or real
/// with a 15 MHz shift at 60 MHz, 4 s at 1 kHz, per-sample SNR −4…2 dB, line broadening
/// 0–1.5 %, fading 0–0.5, dropouts 0–2 /s, vx 5–25 m/s changing by up to 3 m/s² each
/// second, vy ±1 m/s and yaw rate ±10 °/s. Returns its name (what it drew) and its TOML.
fn random_drive(rng: &mut rand_chacha::ChaCha8Rng, seed: u64) -> (String, String) {
    use rand::Rng;
    let iq = rng.random_bool(0.5);
    let snr: f64 = rng.random_range(-4.0..2.0);
    let lb: f64 = rng.random_range(0.0..0.015);
    let fade: f64 = rng.random_range(0.0..0.5);
    let drops: f64 = rng.random_range(0.0..2.0);
    // A drive starts where the head can lock without a coarse speed: real sampling locks at
    // start-up only below 0.75× its band edge (≈ 28.5 m/s here: `start_above_band_factor`),
    // so a real drive starts below 20 m/s; it may then speed up to 25.
    let mut vx: f64 = rng.random_range(5.0..if iq { 25.0 } else { 20.0 });
    let head = if iq {
        "fs_hz = 40.0e6\nmode = \"iq\"\n"
    } else {
        "fs_hz = 60.0e6\nmode = \"real\"\nshift_hz = 15.0e6\n"
    };
    let mut text = format!(
        "duration_s = 4.0\nblock_rate_hz = 1000.0\nn = 1024\n{head}output = \"samples\"\n\
         sample_type = \"i16\"\nsnr_db = [{snr}, {snr}, {snr}]\nseed = {seed}\n\
         [geometry]\nwavelength_nm = 1550.0\nalpha_deg = 55.0\ntheta_deg = 45.0\n\
         [speckle]\nline_broadening = {lb}\namplitude_fading = {fade}\nfading_time_s = 0.01\n\
         [dropouts]\nrate_hz = {drops}\nmean_duration_s = 0.003\n"
    );
    for k in 0..5 {
        let (vy, yaw): (f64, f64) = if k == 0 {
            (0.0, 0.0)
        } else {
            (rng.random_range(-1.0..1.0), rng.random_range(-10.0..10.0))
        };
        text += &format!(
            "[[motion]]\nt_s = {k}.0\nvx_mps = {vx}\nvy_mps = {vy}\nyaw_rate_dps = {yaw}\n"
        );
        vx = (vx + rng.random_range(-3.0..3.0)).clamp(5.0, 25.0);
    }
    let name = format!(
        "{} {snr:.1} dB, line {:.2} %, fading {fade:.2}",
        if iq { "I/Q" } else { "real" },
        lb * 100.0
    );
    (name, text)
}

/// Header of the one-beam Lorentzian table ([`line_row`]).
const LINES_HEADER: &str = "| input | line FWHM Γ (bins) | RMSE (bins) | RMS σ_hz (bins) | RMSE / RMS σ | smoothed width (bins) | invalid |\n|---|---:|---:|---:|---:|---:|---:|\n";

/// Header of the random-drive table ([`drive_row`]).
const DRIVE_HEADER: &str = "| drive | mean speed | invalid frames | vx RMS (% of speed) | slip RMS | bound vx (%) / slip | RMS ÷ bound vx / vy / slip |\n|---|---:|---:|---:|---:|---:|---:|\n";

/// One row of the random-drive table: the gateway's Kalman output on scenario file `name`
/// against its bound (the oracle drawn with `oracle_seed`).
fn drive_row(what: &str, name: &str, oracle_seed: u64) -> String {
    let kalman = config("straight", "kalman").filter;
    let sc = load_scenario(name).expect("drive scenario");
    let profile = sc.profile().expect("profile");
    let (recs, truth) = records(&sc, None);
    let o = bound::run(&sc, &truth, &kalman, CYCLE_MS, V_STEP, oracle_seed);
    let b = stats(&oracle_seen(&o), &profile);
    let s = stats(&gateway(name, &recs, "kalman"), &profile);
    let pct = |x: &Stats| 100.0 * x.rms[0] / x.mean_speed.max(1e-9);
    format!(
        "| {what} | {:.1} m/s | {:.1} % | {:.3} % | {:.3}° | {:.3} % / {:.3}° | {:.2} / {:.2} / {:.2} |\n",
        s.mean_speed,
        100.0 * s.invalid as f64 / s.frames.max(1) as f64,
        pct(&s),
        s.slip_rms,
        pct(&b),
        b.slip_rms,
        s.rms[0] / b.rms[0].max(1e-12),
        s.rms[1] / b.rms[1].max(1e-12),
        s.slip_rms / b.slip_rms.max(1e-12),
    )
}

/// Kalman against the bound on `n` random drives ([`random_drive`]) drawn from `seed`.
fn random_drives(n: usize, seed: u64) -> String {
    use rand::SeedableRng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let dir = tempfile::tempdir().expect("tempdir");
    let mut t = format!("Random drives (seed {seed}, `TLDV_EVAL_SEED`):\n\n{DRIVE_HEADER}");
    for i in 0..n {
        let (what, text) = random_drive(&mut rng, seed.wrapping_add(i as u64));
        let path = dir.path().join(format!("drive{i}.toml"));
        std::fs::write(&path, &text).expect("write drive");
        // `TLDV_EVAL_KEEP=DIR`: keep the drives, to rerun one (`tldv simulate DIR/driveN.toml`).
        if let Ok(keep) = std::env::var("TLDV_EVAL_KEEP") {
            let kept = std::path::Path::new(&keep).join(format!("drive{i}.toml"));
            std::fs::create_dir_all(&keep).expect("TLDV_EVAL_KEEP directory");
            std::fs::write(&kept, &text).expect("keep drive");
        }
        let name = path.display().to_string();
        t.push_str(&drive_row(&what, &name, 23 + i as u64));
        eprintln!("random drive {i} done");
    }
    t
}

/// `TLDV_EVAL_SEED` (default: the clock) and `TLDV_EVAL_DRIVES` (default 8, 2 quick).
fn random_drives_from_env(quick: bool) -> String {
    let seed = std::env::var("TLDV_EVAL_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(1, |d| d.as_secs())
        });
    let n = std::env::var("TLDV_EVAL_DRIVES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(if quick { 2 } else { 8 });
    random_drives(n, seed)
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    // `cargo bench --bench filter_eval -- --drive FILE…`: only these scenario files, as
    // rows of the random-drive table (a kept drive rerun, or your own).
    let args: Vec<String> = std::env::args().collect();
    if let Some(i) = args.iter().position(|a| a == "--drive") {
        let mut t = String::from(DRIVE_HEADER);
        for (j, f) in args[i + 1..]
            .iter()
            .filter(|a| !a.starts_with("--"))
            .enumerate()
        {
            t.push_str(&drive_row(f, f, 23 + j as u64));
        }
        println!("{t}");
        return;
    }
    // `cargo bench --bench filter_eval -- --lines`: only the one-beam Lorentzian table.
    if args.iter().any(|a| a == "--lines") {
        let mut t = String::from(LINES_HEADER);
        for real in [false, true] {
            for gamma in [0.0, 0.3, 0.6, 1.0, 1.5, 2.5, 4.0, 6.0] {
                t.push_str(&line_row(real, gamma, 2000));
            }
        }
        println!("{t}");
        return;
    }
    // `cargo bench --bench filter_eval -- --random-only`: only the random drives.
    if std::env::args().any(|a| a == "--random-only") {
        println!("{}", random_drives_from_env(quick));
        return;
    }
    let seconds = quick.then_some(1.0);
    let fc = FilterConfig::default();
    let mut table = String::from(
        "| scenario | mean speed | mode | invalid frames | vx RMS (mm/s, % of speed) | vx bias | vy RMS | vy bias | slip RMS | RMS(err)/RMS(σ) vx / vy | RMS ÷ bound vx / vy / slip |\n|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    let mut bounds = String::from(
        "| scenario | per-block σ vx / vy (mm/s) | filtered σ, analytic, vx / vy (mm/s) | oracle RMS vx (mm/s, % of speed) / vy | oracle slip RMS | oracle ÷ analytic vx / vy |\n|---|---:|---:|---:|---:|---:|\n",
    );
    let kalman = config("straight", "kalman").filter;
    for name in SCENARIOS {
        let sc = load_scenario(name).expect("scenario");
        let profile = sc.profile().expect("profile");
        let (recs, truth) = records(&sc, seconds);
        let short = name
            .trim_start_matches("config/scenarios/")
            .trim_end_matches(".toml");
        let o = bound::run(&sc, &truth, &kalman, CYCLE_MS, V_STEP, 23);
        let b = stats(&oracle_seen(&o), &profile);
        bounds.push_str(&format!(
            "| {short} | {:.1} / {:.1} | {:.2} / {:.2} | {:.2} ({:.4} %) / {:.2} | {:.4}° | {:.2} / {:.2} |\n",
            o.block_var[0].sqrt() * 1e3,
            o.block_var[1].sqrt() * 1e3,
            o.analytic[0] * 1e3,
            o.analytic[1] * 1e3,
            b.rms[0] * 1e3,
            100.0 * b.rms[0] / b.mean_speed.max(1e-9),
            b.rms[1] * 1e3,
            b.slip_rms,
            b.ratio[0],
            b.ratio[1],
        ));
        for (mode, seen) in [
            ("newest", gateway(name, &recs, "newest")),
            ("cycle mean", cycle_mean(name, &recs)),
            ("kalman", gateway(name, &recs, "kalman")),
            ("oracle (bound)", oracle_seen(&o)),
        ] {
            let s = stats(&seen, &profile);
            let over = |a: f64, bnd: f64| a / bnd.max(1e-12);
            table.push_str(&format!(
                "| {short} | {:.1} m/s | {mode} | {:.1} % of {} | {:.1} ({:.3} %) | {:+.1} | {:.1} | {:+.1} | {:.3}° | {:.2} / {:.2} | {:.2} / {:.2} / {:.2} |\n",
                s.mean_speed,
                100.0 * s.invalid as f64 / s.frames.max(1) as f64,
                s.frames,
                s.rms[0] * 1e3,
                100.0 * s.rms[0] / s.mean_speed.max(1e-9),
                s.bias[0] * 1e3,
                s.rms[1] * 1e3,
                s.bias[1] * 1e3,
                s.slip_rms,
                s.ratio[0],
                s.ratio[1],
                over(s.rms[0], b.rms[0]),
                over(s.rms[1], b.rms[1]),
                over(s.slip_rms, b.slip_rms),
            ));
        }
        eprintln!("{short} done");
    }
    let mut resp = String::from(
        "| filter | step | delay to 50 % | overshoot | ramp 5 m/s²: steady error | as a delay |\n|---|---:|---:|---:|---:|---:|\n",
    );
    for sm in [0.0, 100.0] {
        let c = FilterConfig {
            smoothing_ms: sm,
            ..fc.clone()
        };
        // 0.1 m/s lies inside the gate (2.5 σ of one measurement); 1 m/s is rejected
        // `max_rejects` times, then the filter restarts at the new level.
        for step in [0.1, 1.0] {
            let (d, o, lag, eq) = responses(&c, step);
            resp.push_str(&format!(
                "| kalman, smoothing_ms = {sm} | {step} m/s | {d:.0} ms | {:.1} % | {:+.1} mm/s | {eq:.1} ms |\n",
                o * 100.0,
                lag * 1e3
            ));
        }
    }
    let mut lines = String::from(LINES_HEADER);
    let trials = if quick { 300 } else { 2000 };
    for real in [false, true] {
        for gamma in [0.0, 0.3, 0.6, 1.0, 1.5, 2.5] {
            lines.push_str(&line_row(real, gamma, trials));
        }
    }
    let random = random_drives_from_env(quick);
    println!("{table}\n{bounds}\n{random}\n{resp}\n{lines}");
    if let (false, Ok(path)) = (quick, std::env::var("TLDV_BENCH_DOCS")) {
        let doc = std::fs::read_to_string(&path).unwrap_or_default();
        let (b, e) = ("<!-- filter:begin -->", "<!-- filter:end -->");
        let body = format!(
            "{b}\nFrames compared with the truth at their own time (`TLDV_BENCH_DOCS=docs/performance.md cargo bench --bench filter_eval`); the last column divides each RMS by the oracle's (the bound, below):\n\n{table}\nThe bound (`benches/common/bound.rs`): an oracle estimator at the speckle and noise limit of each block (the truth plus noise of variance Γ/(2πT) from the phase walk and the Cramér–Rao bound at the block's SNR and fading), solved by the gateway's solver, through the gateway's cycle filter, read at 10 ms frames rounded to the bus step; the analytic column is the filter's steady state at the mean per-block variance:\n\n{bounds}\n{random}\nStep (1 m/s) and ramp response of the filter, noise-free measurements at 1 kHz claiming σ = 40 mm/s, read at 10 ms frames:\n\n{resp}\nOne beam's estimator on Lorentzian (Wiener-phase) lines at N·SNR 30 dB, {trials} blocks per row: σ_hz follows the line width (`KAPPA`·Γ bins² on top of the CRLB), and the width smoothed over ~16 blocks tracks the truth:\n\n{lines}{e}"
        );
        let new = match (doc.find(b), doc.find(e)) {
            (Some(i), Some(j)) if j > i => format!("{}{}{}", &doc[..i], body, &doc[j + e.len()..]),
            _ => format!("{doc}\n## Cycle filter: frames against the truth (issue 10)\n\n{body}\n"),
        };
        std::fs::write(&path, new).expect("write docs");
        eprintln!("updated {path}");
    }
}
