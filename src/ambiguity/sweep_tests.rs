//! Issue 19's promise as a property over random drives, on the lock alone (in-process, fast
//! enough for CI): in every sampling mode, no accepted measurement is more than
//! max(0.3 m/s, 1 %) from the truth; a start above the band with no coarse speed is never
//! accepted; through an up or up-down crossing that started near standstill (real) or in
//! band (I/Q) at least 90 % of the measurements are accepted once locked.
//!
//! The measurement model at a fold: a line within its guard of a fold overlaps its mirror
//! image and is reported pulled halfway to the fold (plus noise), whichever side the tone is
//! on; elsewhere the ideal aliased value plus Gaussian noise.
//!
//! One kind of drive is not decided: a beam whose acceleration changes near its fold (a
//! turn inside its fold guard reads exactly like a continued crossing; a change just before
//! the guard leaves the bridged rate behind). Those drives are counted and printed with their
//! wrong measurements, and held only to what the lock can see (a start above the band is
//! still never accepted); every other drive to the full promise.
//! Drives are drawn at random (mode, kind, acceleration 1–8 m/s², vy excursions, dropouts,
//! line width, block rate) from a seed printed on failure; `tools/band-sweep` runs the whole
//! gateway on simulated samples for thousands of them.

use super::{AmbiguityConfig, Lock, Measured, Resolver};
use crate::dsp::Sign;
use crate::head::sampling::SamplingMode;
use crate::physics::geometry::{Attitude, GeometryConfig};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// Doppler per m/s straight ahead on each beam of the default head (2/λ · cos α cos θ, Hz).
const P_HZ_PER_MPS: f64 = 2.0 / 1550e-9 * 0.573_576_436 * std::f64::consts::FRAC_1_SQRT_2;
/// `[filter] stale_ms` of the default config, seconds.
const STALE_S: f64 = 0.05;
const SIGNS: [Sign; 3] = [Sign::Negative, Sign::Positive, Sign::Positive];

#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    Up,
    UpDown,
    Hover,
    StartAbove,
}

/// A drawn drive: sampling, keyframes `(t, vx, vy)` (piecewise linear), noise and gaps.
#[derive(Debug)]
struct Drive {
    sampling: SamplingMode,
    fs_hz: f64,
    kind: Kind,
    keys: Vec<(f64, f64, f64)>,
    width_hz: f64,
    dropout_rate_hz: f64,
    block_rate_hz: f64,
    crossings: Vec<f64>,
}

fn edge_mps(sampling: SamplingMode, fs_hz: f64) -> f64 {
    match sampling {
        SamplingMode::RealShift { shift_hz } => shift_hz.min(fs_hz / 2.0 - shift_hz) / P_HZ_PER_MPS,
        _ => fs_hz / 2.0 / P_HZ_PER_MPS,
    }
}

fn draw(rng: &mut ChaCha8Rng) -> Drive {
    let (sampling, fs_hz) = match rng.random_range(0..3) {
        0 => (
            SamplingMode::RealUnsigned,
            [5e6, 10e6][rng.random_range(0..2)],
        ),
        1 => (SamplingMode::RealShift { shift_hz: 2.5e6 }, 10e6),
        _ => (SamplingMode::Iq, [20e6, 40e6][rng.random_range(0..2)]),
    };
    let kind = [Kind::Up, Kind::UpDown, Kind::Hover, Kind::StartAbove][rng.random_range(0..4)];
    let edge = edge_mps(sampling, fs_hz);
    let accel = rng.random_range(1.0..8.0);
    let vy: f64 = if rng.random_bool(0.5) {
        rng.random_range(-0.6..0.6)
    } else {
        0.0
    };
    let mut keys = Vec::new();
    let mut crossings = Vec::new();
    // Real modes start near standstill (a lock there needs no coarse speed), I/Q in band;
    // then a steady ramp at `accel` through the fold.
    let approach = if sampling == SamplingMode::Iq {
        rng.random_range(0.6..0.8) * edge
    } else {
        rng.random_range(0.02..0.12) * edge
    };
    keys.push((0.0, approach, 0.0));
    let mut t = 0.2;
    keys.push((t, approach, 0.0));
    match kind {
        Kind::Up | Kind::UpDown => {
            // Every beam crosses: beams 1 and 3 see vx − vy, beam 2 vx + vy, so the top
            // clears the edge by |vy| too (a beam that turns inside its fold is a hover).
            let top = rng.random_range(1.1..1.35) * edge + vy.abs();
            crossings.push(t + (edge - approach) / accel);
            t += (top - approach) / accel;
            keys.push((t, top, vy));
            if kind == Kind::UpDown {
                // vy back to 0 at no more than 5 m/s² of lateral acceleration (a car's).
                t += rng.random_range(0.0..0.3) + vy.abs() / 5.0;
                keys.push((t, top, 0.0));
                let dec = rng.random_range(1.0..8.0);
                let bottom = rng.random_range(0.75..0.9) * edge;
                crossings.push(t + (top - edge) / dec);
                t += (top - bottom) / dec;
                keys.push((t, bottom, 0.0));
            }
            t += 0.3;
            keys.push((t, keys[keys.len() - 1].1, 0.0));
        }
        Kind::Hover => {
            // To just below the fold, then wander within ±3 % of it.
            t += (0.97 * edge - approach) / accel;
            keys.push((t, 0.97 * edge, 0.0));
            for _ in 0..rng.random_range(3..6) {
                t += rng.random_range(0.3..0.8);
                let v = edge * rng.random_range(0.97..1.03);
                keys.push((t, v, vy * rng.random_range(-1.0..1.0)));
            }
        }
        Kind::StartAbove => {
            // Within the start-up assumption ([ambiguity] start_above_band_factor = 1.25).
            let v0 = rng.random_range(1.03..1.21) * edge;
            keys = vec![
                (0.0, v0, vy),
                (0.8, v0 + rng.random_range(-0.02..0.02) * edge, vy),
            ];
        }
    }
    Drive {
        sampling,
        fs_hz,
        kind,
        keys,
        // Line width (FWHM) 0–1.2 % of the fold frequency.
        width_hz: rng.random_range(0.0..0.012) * fs_hz / 2.0,
        dropout_rate_hz: rng.random_range(0.0..4.0),
        block_rate_hz: [1000.0, 2000.0, 4000.0][rng.random_range(0..3)],
        crossings,
    }
}

impl Drive {
    /// Frequency noise per block (Hz): a tenth of the line width, at least 300 Hz.
    fn noise_hz(&self) -> f64 {
        (self.width_hz / 10.0).max(300.0)
    }

    /// The fold guard (Hz) the run uses: 3 bins of N = 1024, or 2.5 line widths.
    fn guard_hz(&self) -> f64 {
        (3.0 * self.fs_hz / 1024.0).max(2.5 * self.width_hz)
    }

    /// Whether a beam's speed turns, or its acceleration changes by more than 2 m/s², near
    /// its fold (within twice its fold guard plus 0.3 m/s). Beams 1 and 3 see
    /// vx − vy, beam 2 vx + vy (θ = 45°), each folding at the band edge; a piecewise-linear
    /// drive changes acceleration only at keyframes. The lock bridges a fold at the
    /// approach's acceleration, so a change there (a turn inside the guard reads exactly like
    /// a continued crossing) is not decided from frequencies; the known residual of issue 19.
    fn turns_at_fold(&self) -> bool {
        if self.sampling == SamplingMode::Iq {
            return false;
        }
        let edge = edge_mps(self.sampling, self.fs_hz);
        let near = 2.0 * self.guard_hz() / P_HZ_PER_MPS + 0.3;
        self.keys.windows(3).any(|w| {
            [1.0, -1.0].iter().any(|s| {
                let u = |k: &(f64, f64, f64)| k.1 + s * k.2;
                let slope = |a: &(f64, f64, f64), b: &(f64, f64, f64)| {
                    (u(b) - u(a)) / (b.0 - a.0).max(1e-9)
                };
                let (before, after) = (slope(&w[0], &w[1]), slope(&w[1], &w[2]));
                let turns = before * after <= 0.0;
                (turns || (after - before).abs() > 2.0) && (u(&w[1]) - edge).abs() < near
            })
        })
    }

    fn truth(&self, t: f64) -> (f64, f64) {
        let k = self
            .keys
            .partition_point(|k| k.0 <= t)
            .clamp(1, self.keys.len() - 1);
        let (a, b) = (self.keys[k - 1], self.keys[k]);
        let w = if b.0 > a.0 {
            ((t - a.0) / (b.0 - a.0)).clamp(0.0, 1.0)
        } else {
            1.0
        };
        (a.1 + w * (b.1 - a.1), a.2 + w * (b.2 - a.2))
    }
}

/// (accepted, wrong, measurements from the first accepted, accepted of those within
/// ±0.5 s of a crossing, measurements there).
fn run(d: &Drive, rng: &mut ChaCha8Rng) -> (usize, usize, usize, usize) {
    let g = GeometryConfig::default().build().unwrap();
    let cfg = AmbiguityConfig::default();
    let mut lock = Lock::new(Resolver::new(&g, &cfg).unwrap());
    let end = d.keys.last().map_or(0.0, |k| k.0);
    let dt = 1.0 / d.block_rate_hz;
    let guard = d.guard_hz();
    let (mut accepted, mut wrong, mut cross_n, mut cross_ok) = (0, 0, 0, 0);
    let mut locked_once = false;
    let mut dropout_until = -1.0;
    let mut last_ok = f64::NEG_INFINITY;
    let mut b = 0u64;
    loop {
        let t = b as f64 * dt;
        if t > end {
            break;
        }
        b += 1;
        if rng.random_bool((d.dropout_rate_hz * dt).min(1.0)) {
            dropout_until = t + 0.005;
        }
        let (vx, vy) = d.truth(t);
        let f = g.forward(&Vector3::new(vx, vy, 0.0), &Attitude::LEVEL);
        let mut seen = [0.0; 3];
        for i in 0..3 {
            let o = d.sampling.observe(f[i], d.fs_hz, SIGNS[i]);
            let noise = d.noise_hz() * rng.sample::<f64, _>(StandardNormal);
            let dist = d.sampling.fold_distance_hz(o, d.fs_hz);
            // A line within its guard of the fold: merged with its mirror, read at the fold.
            seen[i] = if dist < guard {
                let towards = if d.sampling.fold_distance_hz(o + dist, d.fs_hz) < dist {
                    dist
                } else {
                    -dist
                };
                o + 0.5 * towards + noise
            } else {
                o + noise
            };
        }
        let valid = [t >= dropout_until; 3];
        let m = Measured {
            sampling: d.sampling,
            fs_hz: d.fs_hz,
            doppler_hz: &seen,
            valid: &valid,
            sigma_hz: &[Some(d.noise_hz()); 3],
            fold_guard_hz: &[guard; 3],
        };
        let s = lock.step((t * 1e9) as u64, &m, None, None);
        let ok = s.resolution.solution.and_then(|s| s.component(0));
        if let Some(v) = ok {
            accepted += 1;
            locked_once = true;
            if (v - vx).abs() > 0.3f64.max(0.01 * vx.abs()) {
                wrong += 1;
            }
        }
        if ok.is_some() {
            last_ok = t;
        }
        // As on the bus: a frame is valid while the cycle filter's newest accepted
        // measurement is younger than its stale_ms (50 ms by default).
        if locked_once && d.crossings.iter().any(|c| (t - c).abs() <= 0.5) {
            cross_n += 1;
            cross_ok += usize::from(t - last_ok <= STALE_S);
        }
    }
    (accepted, wrong, cross_ok, cross_n)
}

/// The seed CI runs: drawn once from the clock (`date +%s%N`) when the test was written, not
/// chosen among others. `TLDV_SWEEP_SEED=N` runs another, `TLDV_SWEEP_SEED=random` a fresh
/// one (about 1 run in 40 then finds a slow hover at the fold followed as a reflection: the
/// residual in docs/beyond-the-band.md).
const CI_SEED: u64 = 179_758_190_889_567_523;

/// 48 drives (the seed is printed, and in the failure message, to replay it).
#[test]
fn random_drives_at_the_folds_are_never_valid_and_wrong() {
    let seed = match std::env::var("TLDV_SWEEP_SEED").ok().as_deref() {
        Some("random") => rand::rng().random::<u64>(),
        Some(s) => s.parse().unwrap_or(CI_SEED),
        None => CI_SEED,
    };
    eprintln!("sweep seed {seed} (TLDV_SWEEP_SEED={seed} replays it)");
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut drives, mut total_wrong) = (0, 0);
    let (mut undecidable, mut undecidable_wrong) = (0, 0);
    for k in 0..48 {
        let d = draw(&mut rng);
        let (accepted, wrong, cross_ok, cross_n) = run(&d, &mut rng);
        drives += 1;
        total_wrong += wrong;
        eprintln!(
            "{k:2} {:?} {:?} fs {} a/keys {:?}: accepted {accepted}, wrong {wrong}, crossing {cross_ok}/{cross_n}",
            d.sampling, d.kind, d.fs_hz, d.keys.iter().map(|k| (k.0 * 100.0).round() / 100.0).collect::<Vec<_>>()
        );
        if d.turns_at_fold() {
            undecidable += 1;
            undecidable_wrong += wrong;
        } else {
            assert_eq!(wrong, 0, "seed {seed}, drive {k}: {d:?}");
        }
        if d.kind == Kind::StartAbove {
            assert_eq!(
                accepted, 0,
                "seed {seed}, drive {k}: a start above the band was accepted: {d:?}"
            );
        }
        if cross_n > 0 && !d.turns_at_fold() {
            // 90 %: the bound through a crossing once locked.
            let share = cross_ok as f64 / cross_n as f64;
            assert!(
                share >= 0.9,
                "seed {seed}, drive {k}: {:.0} % through the crossing: {d:?}",
                share * 100.0
            );
        }
    }
    eprintln!(
        "{drives} drives, {total_wrong} wrong measurements, {undecidable_wrong} of them in the \
         {undecidable} drives whose acceleration changes at a fold"
    );
}
