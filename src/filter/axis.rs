//! [`AxisFilter`]: a constant-acceleration Kalman filter of one velocity component on head
//! time. State `[v, a]` (velocity, its rate), white jerk as process noise; measurements of
//! `v` with a given variance. Prediction, innovation test and update are separate calls, so
//! a caller can gate with its own rule before it updates.

/// A predicted (or filtered) value of one axis with its variance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisState {
    /// Velocity (m/s) at the instant asked for.
    pub v: f64,
    /// Its rate (m/s²).
    pub a: f64,
    /// Covariance `[[var v, cov], [cov, var a]]`.
    pub p: [[f64; 2]; 2],
}

impl AxisState {
    /// Standard deviation of `v`.
    pub fn sigma(&self) -> f64 {
        self.p[0][0].max(0.0).sqrt()
    }
}

/// The innovation of a measurement against the prediction at its time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Innovation {
    /// Measurement minus prediction (m/s).
    pub nu: f64,
    /// Its predicted variance: prediction variance + measurement variance.
    pub s: f64,
}

impl Innovation {
    /// Normalised distance |ν|/√S (in σ).
    pub(crate) fn sigmas(&self) -> f64 {
        self.nu.abs() / self.s.sqrt()
    }
}

/// One axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisFilter {
    /// Jerk spectral density q (m²/s⁵, i.e. (m/s³)²/Hz).
    q: f64,
    /// Posterior at `t_ns`, if started.
    state: Option<(u64, AxisState)>,
}

/// Initial σ of the acceleration when the filter (re)starts (m/s²): anything a road vehicle
/// does is well inside it.
pub(crate) const INITIAL_ACCEL_SIGMA: f64 = 10.0;

impl AxisFilter {
    /// A filter with jerk density `jerk_mps3²` ((m/s³)²/Hz), not started.
    pub fn new(jerk_mps3: f64) -> Self {
        AxisFilter {
            q: jerk_mps3 * jerk_mps3,
            state: None,
        }
    }

    /// Forget everything (the next update starts afresh).
    pub fn reset(&mut self) {
        self.state = None;
    }

    /// Head time (ns) of the last update, if started.
    pub(crate) fn last_update_ns(&self) -> Option<u64> {
        self.state.map(|(t, _)| t)
    }

    /// The state predicted to head time `t_ns` (never backwards: a time before the last
    /// update gives the posterior at the last update). `None` before the first update.
    pub(crate) fn predict(&self, t_ns: u64) -> Option<AxisState> {
        let (t0, s) = self.state?;
        let dt = t_ns.saturating_sub(t0) as f64 * 1e-9;
        Some(propagate(&s, dt, self.q))
    }

    /// The innovation of measurement `z` with variance `r` at head time `t_ns` (`None`
    /// before the first update).
    pub fn innovation(&self, t_ns: u64, z: f64, r: f64) -> Option<Innovation> {
        let p = self.predict(t_ns)?;
        Some(Innovation {
            nu: z - p.v,
            s: p.p[0][0] + r,
        })
    }

    /// Fold in measurement `z` (m/s) with variance `r` (m²/s², > 0) taken at head time
    /// `t_ns`. A first measurement (or one after [`AxisFilter::reset`]) starts the filter at
    /// `z` with zero rate. A non-finite `z` or a non-positive `r` is ignored (returns false).
    pub fn update(&mut self, t_ns: u64, z: f64, r: f64) -> bool {
        if !(z.is_finite() && r.is_finite() && r > 0.0) {
            return false;
        }
        let Some(p) = self.predict(t_ns) else {
            let a2 = INITIAL_ACCEL_SIGMA * INITIAL_ACCEL_SIGMA;
            self.state = Some((
                t_ns,
                AxisState {
                    v: z,
                    a: 0.0,
                    p: [[r, 0.0], [0.0, a2]],
                },
            ));
            return true;
        };
        let s = p.p[0][0] + r;
        let k = [p.p[0][0] / s, p.p[1][0] / s];
        let nu = z - p.v;
        let pp = p.p;
        // Joseph-free form is fine here: 2×2, r > 0, and the result is re-symmetrised.
        let p00 = (1.0 - k[0]) * pp[0][0];
        let p01 = (1.0 - k[0]) * pp[0][1];
        let p11 = pp[1][1] - k[1] * pp[0][1];
        let t = t_ns.max(self.state.map_or(t_ns, |(t0, _)| t0));
        self.state = Some((
            t,
            AxisState {
                v: p.v + k[0] * nu,
                a: p.a + k[1] * nu,
                p: [[p00, p01], [p01, p11]],
            },
        ));
        true
    }
}

/// `s` carried `dt` seconds ahead under white jerk of density `q`.
fn propagate(s: &AxisState, dt: f64, q: f64) -> AxisState {
    let p = s.p;
    let p00 = p[0][0] + 2.0 * dt * p[0][1] + dt * dt * p[1][1] + q * dt.powi(3) / 3.0;
    let p01 = p[0][1] + dt * p[1][1] + q * dt * dt / 2.0;
    let p11 = p[1][1] + q * dt;
    AxisState {
        v: s.v + s.a * dt,
        a: s.a,
        p: [[p00, p01], [p01, p11]],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn a_noise_free_ramp_is_followed_without_lag() {
        // 5 m/s² from 10 m/s, measured every ms with σ = 1 mm/s (r = 1e-6): after 200 ms the
        // CA model predicts 10 ms ahead exactly (a ramp is in its model), to 1e-4 m/s.
        let mut f = AxisFilter::new(20.0);
        for k in 0..=200u64 {
            let t = k * MS;
            f.update(t, 10.0 + 5.0 * t as f64 * 1e-9, 1e-6);
        }
        let p = f.predict(210 * MS).unwrap_or_else(|| panic!("started"));
        assert!((p.v - (10.0 + 5.0 * 0.210)).abs() < 1e-4, "{p:?}");
        assert!((p.a - 5.0).abs() < 0.05, "{p:?}");
    }

    #[test]
    fn prediction_variance_grows_and_update_shrinks_it() {
        let mut f = AxisFilter::new(20.0);
        assert!(f.predict(0).is_none() && f.innovation(0, 1.0, 1.0).is_none());
        f.update(0, 1.0, 1e-4);
        let a = f.predict(MS).map(|s| s.p[0][0]).unwrap_or(f64::NAN);
        let b = f.predict(10 * MS).map(|s| s.p[0][0]).unwrap_or(f64::NAN);
        assert!(b > a && a >= 1e-4, "{a} {b}");
        f.update(MS, 1.0, 1e-4);
        let c = f.predict(MS).map(|s| s.p[0][0]).unwrap_or(f64::NAN);
        assert!(c < a, "{c} {a}");
        // Bad input is refused and leaves the state alone.
        let before = f;
        assert!(!f.update(2 * MS, f64::NAN, 1e-4));
        assert!(!f.update(2 * MS, 1.0, 0.0));
        assert_eq!(f, before);
    }

    #[test]
    fn white_noise_is_averaged_and_sigma_matches_the_scatter() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        // A truth that moves as the model says (white jerk of density 20² (m/s³)²/Hz) around
        // 20 m/s, σ = 40 mm/s per measurement at 1 kHz, predicted 1 ms ahead of the last one.
        // 3900 frames of the steady state: the error RMS must match the filter's σ within
        // ±10 % (the RMS of 3900 Gaussian values scatters by ≈ 1.1 %; the rest is room for
        // the correlation of consecutive frames), and be well below 40 mm/s.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let noise = Normal::new(0.0, 0.04).unwrap_or_else(|_| panic!("normal"));
        let jerk = Normal::new(0.0, 20.0 / 1e-3f64.sqrt()).unwrap_or_else(|_| panic!("normal"));
        let mut f = AxisFilter::new(20.0);
        let (mut e2, mut s2, mut n) = (0.0, 0.0, 0);
        let (mut v, mut a) = (20.0, 0.0);
        for k in 0..40_000u64 {
            let t = k * MS;
            f.update(t, v + noise.sample(&mut rng), 0.04 * 0.04);
            // Truth over the next ms: jerk constant over it, density q → variance q/dt.
            let j = jerk.sample(&mut rng);
            let dt = 1e-3;
            let (v_next, a_next) = (v + a * dt + j * dt * dt / 2.0, a + j * dt);
            if k >= 1000 && k % 10 == 0 {
                // Compared 1 ms ahead, where the truth is known (the next step's).
                let p1 = f.predict(t + MS).unwrap_or_else(|| panic!("started"));
                e2 += (p1.v - v_next).powi(2);
                s2 += p1.p[0][0];
                n += 1;
            }
            (v, a) = (v_next, a_next);
        }
        let (rms, sig) = ((e2 / n as f64).sqrt(), (s2 / n as f64).sqrt());
        assert!((rms / sig - 1.0).abs() < 0.1, "rms {rms} σ {sig}");
        assert!(rms < 0.02, "rms {rms}");
    }
}
