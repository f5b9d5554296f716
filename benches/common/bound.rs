//! The speckle- and noise-limited bound for the filtered velocity of a scenario (issue 23).
//!
//! **Per block and beam.** The simulator's line is a tone of amplitude `a·e_k` (`e_k` the
//! block's fading envelope) in white noise, whose phase walks as a Wiener process of
//! increment variance 2π·Γ·dt (a Lorentzian of FWHM Γ = `line_broadening`·|f|). Over a block
//! of T = N/fs the phase walk moves the block's mean frequency by (φ(T) − φ(0))/(2πT), of
//! variance Γ/(2πT): no estimator can recover it, because the walk *is* the signal. The walk's
//! increments over disjoint blocks are independent, so this error is white from block to block
//! whatever the duty cycle (T·rate). On top of it, the noise: the Cramér–Rao bound of a tone's
//! frequency, 6·fs²/((2π)²·ρ·N(N²−1)) for I/Q (ρ = A²/σ² per sample) and 12·fs²/(… η …) for real
//! samples (η = A²/(2σ²)), at the block's own SNR. A beam is seen when N·SNR reaches the
//! simulator's detection threshold (and not in a dropout).
//!
//! **Per block, the velocity.** The three beams' frequencies at that σ, solved by the gateway's
//! own weighted least squares ([`Solver`]).
//!
//! **Filtered.** The oracle estimator hands exactly that (the truth plus noise at the bound,
//! unbiased, never aliased) to the gateway's own cycle filter with the gateway's settings
//! (its bandwidth meets the scenario's dynamics there, lag included) and reads it at the
//! 10 ms frames, rounded to the DBC's step, as the bus does. Its RMS error against the truth,
//! by Monte Carlo over the drive, is the bound the gateway is compared with. The analytic
//! check: the filter's steady-state σ on a straight line (the Riccati equation of its
//! constant-acceleration model, iterated at the block rate with the drive's mean per-block
//! variance), with the rounding's step²/12; on a steady drive the Monte Carlo meets it.

use rand::{Rng, SeedableRng};
use std::f64::consts::TAU;
use tldv::filter::{AxisMeasurement, FilterConfig, VelocityFilter};
use tldv::physics::solve::{ComponentStatus, Solver};
use tldv::sim::truth::Truth;
use tldv::sim::Scenario;

/// The simulator's detection threshold on N·SNR (16 dB), below which a head reports no
/// frequency.
const MIN_NSNR: f64 = 39.810_717_055_349_73;

/// One oracle frame: head time (s), vx and vy as the filter has them (not yet rounded: the
/// gateway computes the slip from these, and rounds the velocities for the bus).
pub type OracleFrame = (f64, Option<f64>, Option<f64>);

/// The oracle run of a scenario.
pub struct Oracle {
    /// Frames at every cycle.
    pub frames: Vec<OracleFrame>,
    /// Mean per-block variance of vx and vy from the solver (m²/s²).
    pub block_var: [f64; 2],
    /// The filter's steady-state σ of vx and vy at that variance, with the rounding (m/s).
    pub analytic: [f64; 2],
}

/// Per-block frequency variance of one beam (Hz²) at true Doppler `f` and per-sample SNR
/// `snr` (ρ or η, linear).
pub fn beam_variance(sc: &Scenario, f: f64, snr: f64) -> f64 {
    let n = f64::from(sc.n);
    let t = n / sc.fs_hz;
    let speckle = sc.speckle.line_broadening * f.abs() / (TAU * t);
    let c = if sc.is_complex() { 6.0 } else { 12.0 };
    let noise = c * sc.fs_hz * sc.fs_hz / (TAU * TAU * snr * n * (n * n - 1.0));
    speckle + noise
}

/// The oracle over `truth` (one row per block, as the simulator drew them): frames every
/// `cycle_ms` through a filter of `fc`; `step` is the bus's rounding (in the analytic σ);
/// `seed` draws the noise and the fading.
pub fn run(
    sc: &Scenario,
    truth: &[Truth],
    fc: &FilterConfig,
    cycle_ms: u64,
    step: f64,
    seed: u64,
) -> Oracle {
    let solver = Solver::new(&sc.geometry.build().expect("geometry")).expect("solver");
    let mut f = VelocityFilter::new(fc).expect("filter");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let normal =
        |rng: &mut rand_chacha::ChaCha8Rng| -> f64 { rng.sample(rand_distr::StandardNormal) };
    // The simulator's fading: a unit-power complex Gauss-Markov process per beam.
    let period = 1.0 / sc.block_rate_hz;
    let fade_r = (-period / sc.speckle.fading_time_s).exp();
    let depth = sc.speckle.amplitude_fading;
    let mut fading = [(0.0f64, 0.0f64); 3];
    for g in &mut fading {
        *g = (
            normal(&mut rng) * 0.5f64.sqrt(),
            normal(&mut rng) * 0.5f64.sqrt(),
        );
    }
    let snr0: Vec<f64> = sc.snr_db.iter().map(|d| 10f64.powf(d / 10.0)).collect();
    let (mut frames, mut var_sum, mut var_n) = (Vec::new(), [0.0; 2], [0usize; 2]);
    let cycle_ns = cycle_ms * 1_000_000;
    let mut next_ns = 0u64;
    let t0 = truth.first().map_or(0.0, |r| r.t_s);
    for row in truth {
        let t_ns = ((row.t_s - t0) * 1e9).round() as u64;
        while next_ns < t_ns {
            let o = f.outputs(next_ns);
            frames.push((
                next_ns as f64 * 1e-9 + t0,
                o[0].map(|a| a.value),
                o[1].map(|a| a.value),
            ));
            next_ns += cycle_ns;
        }
        let (mut hz, mut sig, mut valid) = ([0.0; 3], [0.0; 3], [false; 3]);
        for b in 0..3 {
            let w = (
                normal(&mut rng) * 0.5f64.sqrt(),
                normal(&mut rng) * 0.5f64.sqrt(),
            );
            let g = &mut fading[b];
            let s = (1.0 - fade_r * fade_r).sqrt();
            *g = (g.0 * fade_r + w.0 * s, g.1 * fade_r + w.1 * s);
            let e2 = 1.0 - depth + depth * (g.0 * g.0 + g.1 * g.1);
            let snr = snr0.get(b).copied().unwrap_or(1.0) * e2;
            valid[b] = row.signal[b] && snr * f64::from(sc.n) >= MIN_NSNR;
            let var = beam_variance(sc, row.doppler_hz[b], snr);
            sig[b] = var.sqrt();
            hz[b] = row.doppler_hz[b] + sig[b] * normal(&mut rng);
        }
        let mut m = [None; 3];
        if let Ok(sol) = solver.solve_masked(&hz, &valid, Some(&sig)) {
            for (j, slot) in m.iter_mut().enumerate() {
                if let (ComponentStatus::Exact, Some(v), Some(s)) =
                    (sol.status[j], sol.component(j), sol.sigma(j))
                {
                    *slot = Some(AxisMeasurement {
                        value: v,
                        variance: Some(s * s),
                    });
                    if j < 2 {
                        var_sum[j] += s * s;
                        var_n[j] += 1;
                    }
                }
            }
        }
        f.update(t_ns, m);
    }
    let block_var = [0, 1].map(|j| var_sum[j] / var_n[j].max(1) as f64);
    let analytic =
        block_var.map(|r| (steady_sigma(fc, r, period).powi(2) + step * step / 12.0).sqrt());
    Oracle {
        frames,
        block_var,
        analytic,
    }
}

/// The filter's steady-state σ for a constant value measured every `period` s with
/// variance `r`: its own update iterated for 20 s (the Riccati recursion of its model).
pub fn steady_sigma(fc: &FilterConfig, r: f64, period: f64) -> f64 {
    let mut f = VelocityFilter::new(fc).expect("filter");
    let dt = (period * 1e9).round() as u64;
    let blocks = (20.0 / period) as u64;
    for k in 0..blocks {
        let z = Some(AxisMeasurement {
            value: 10.0,
            variance: Some(r),
        });
        f.update(k * dt, [z, None, None]);
    }
    f.output(0, (blocks - 1) * dt).map_or(f64::NAN, |o| o.sigma)
}
