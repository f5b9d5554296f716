//! Mounting calibration from straight driving: the head's yaw and pitch on the vehicle.
//!
//! Driving straight, the vehicle origin moves along vehicle X, so the head measures
//! `v_head = Rᵀ (V·x̂ + ω × r_H)`. With the lever-arm term removed (using the yaw rate when
//! one is configured), the direction `u = v_head / |v_head|` gives, once undone the known
//! roll (`w = Rx(roll) u = (cos ψ cos θ, −sin ψ, cos ψ sin θ)`), the yaw
//! `ψ = atan2(−w_y, hypot(w_x, w_z))` and the pitch `θ = atan2(w_z, w_x)`.
//! **Roll cannot be seen** from straight driving: it turns the head about the direction of
//! travel. It is taken from the config (`[mounting] roll_deg`, measured).
//!
//! The head time is cut into windows of [`CalibrationSettings::window_s`]. A window counts
//! as straight when at least half its samples have a velocity (the others are skipped:
//! dropouts), its mean speed is at least
//! `min_speed_mps`, its speed trend (least squares) is within `max_accel_mps2`, and, when a
//! yaw rate is configured, every sample has a valid yaw rate within `max_yaw_rate_dps`.
//! The estimate is the mean of the window angles; its σ is their standard deviation over
//! √windows (batch means: honest for noise correlated over less than a window). Too few
//! seconds of straight windows, or a configured yaw rate that never arrives, is an error.

use super::mounting::{rotation_zyx, yaw_lever};
use nalgebra::Vector3;
use thiserror::Error;

/// Settings of the estimator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationSettings {
    /// Slowest mean speed of a straight window, m/s.
    pub min_speed_mps: f64,
    /// Largest |yaw rate| in a straight window, deg/s.
    pub max_yaw_rate_dps: f64,
    /// Largest |speed trend| in a straight window, m/s².
    pub max_accel_mps2: f64,
    /// Window length, s.
    pub window_s: f64,
    /// Least straight driving accepted, s.
    pub min_straight_s: f64,
    /// Fewest straight windows accepted (σ needs several).
    pub min_windows: usize,
    /// The head's roll on the vehicle (not observable here), degrees.
    pub roll_deg: f64,
    /// The head's position in the vehicle frame (for the lever-arm term), m.
    pub head_position_m: [f64; 3],
}

impl Default for CalibrationSettings {
    fn default() -> Self {
        CalibrationSettings {
            min_speed_mps: 5.0,
            max_yaw_rate_dps: 0.5,
            max_accel_mps2: 0.5,
            window_s: 0.5,
            min_straight_s: 3.0,
            min_windows: 4,
            roll_deg: 0.0,
            head_position_m: [0.0; 3],
        }
    }
}

/// The yaw rate of one calibration sample (a configured yaw rate that is missing at any
/// sample of a window disqualifies the window: its straightness is unknown).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CalibrationYaw {
    /// No yaw rate configured: straightness is assumed from speed and steadiness alone.
    NotConfigured,
    /// A valid yaw rate, rad/s about +Z.
    Valid(f64),
    /// A yaw rate is configured but none is valid at this sample.
    Missing,
}

/// Errors of the calibration.
#[derive(Debug, Error, PartialEq)]
pub enum CalibrationError {
    /// Not enough straight driving.
    #[error(
        "too little straight driving: {straight_s:.2} s in {windows} windows, need at least \
         {need_s:.2} s and {need_windows} windows of {window_s} s (windows rejected: \
         {slow} too slow, {turning} turning, {unsteady} accelerating, {gaps} with invalid \
         velocity or yaw rate); drive straight at a steady speed above {min_speed_mps} m/s"
    )]
    TooLittleStraight {
        /// Straight driving found, s.
        straight_s: f64,
        /// Straight windows found.
        windows: usize,
        /// Needed, s.
        need_s: f64,
        /// Needed windows.
        need_windows: usize,
        /// Window length, s.
        window_s: f64,
        /// Speed threshold, m/s.
        min_speed_mps: f64,
        /// Windows below the speed threshold.
        slow: usize,
        /// Windows with a yaw rate above the threshold.
        turning: usize,
        /// Windows with a speed trend above the threshold.
        unsteady: usize,
        /// Windows with a missing velocity or yaw rate.
        gaps: usize,
    },
    /// A yaw rate is configured but no sample of the drive had a valid one.
    #[error(
        "a yaw rate is configured but none was valid in {samples} samples: check [vehicle] \
         source, message and signal (or set source = \"none\" to calibrate without it)"
    )]
    NoYawRate {
        /// Samples seen.
        samples: u64,
    },
    /// A setting is out of range.
    #[error("calibration setting {name} = {value} is invalid: {why}")]
    BadSetting {
        /// The setting.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What is accepted.
        why: &'static str,
    },
}

/// The result: what to paste into `[mounting]`, with uncertainty.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Calibration {
    /// Head yaw on the vehicle, degrees.
    pub yaw_deg: f64,
    /// Head pitch on the vehicle, degrees.
    pub pitch_deg: f64,
    /// Standard error of the yaw, degrees.
    pub sigma_yaw_deg: f64,
    /// Standard error of the pitch, degrees.
    pub sigma_pitch_deg: f64,
    /// Straight driving used, s.
    pub straight_s: f64,
    /// Straight windows used.
    pub windows: usize,
    /// The roll assumed (from the config), degrees.
    pub roll_deg: f64,
    /// Whether straightness was checked against a yaw rate.
    pub yaw_rate_checked: bool,
}

#[derive(Debug, Clone, Copy, Default)]
struct Window {
    t0: f64,
    t_last: f64,
    n: usize,
    sum_v: Vector3<f64>,
    sum_w: f64,
    // Least-squares sums for the speed trend (t relative to t0).
    st: f64,
    stt: f64,
    ss: f64,
    sts: f64,
    /// Samples without a velocity.
    missing: usize,
    gap: bool,
    turning: bool,
}

/// Streaming estimator: [`Calibrator::push`] every cycle, then [`Calibrator::finish`].
#[derive(Debug, Clone)]
pub struct Calibrator {
    s: CalibrationSettings,
    roll_inv: nalgebra::Matrix3<f64>,
    r_head: Vector3<f64>,
    win: Option<Window>,
    /// Straight windows: mean head velocity, mean yaw rate, duration.
    straight: Vec<(Vector3<f64>, f64, f64)>,
    rejected: [usize; 4],
    samples: u64,
    yaw_configured: bool,
    yaw_seen: bool,
}

impl Calibrator {
    /// A calibrator; `yaw_configured` says whether samples will carry a yaw rate.
    pub fn new(s: CalibrationSettings, yaw_configured: bool) -> Result<Self, CalibrationError> {
        let checks: [(&'static str, f64, bool, &'static str); 6] = [
            (
                "min_speed_mps",
                s.min_speed_mps,
                s.min_speed_mps > 0.0,
                "must be > 0",
            ),
            (
                "max_yaw_rate_dps",
                s.max_yaw_rate_dps,
                s.max_yaw_rate_dps > 0.0,
                "must be > 0",
            ),
            (
                "max_accel_mps2",
                s.max_accel_mps2,
                s.max_accel_mps2 > 0.0,
                "must be > 0",
            ),
            ("window_s", s.window_s, s.window_s > 0.0, "must be > 0"),
            (
                "min_straight_s",
                s.min_straight_s,
                s.min_straight_s >= 0.0,
                "must be ≥ 0",
            ),
            (
                "roll_deg",
                s.roll_deg,
                s.roll_deg.abs() <= 180.0,
                "must lie within ±180°",
            ),
        ];
        for (name, value, ok, why) in checks {
            if !(value.is_finite() && ok) {
                return Err(CalibrationError::BadSetting { name, value, why });
            }
        }
        // Rx(roll): undoes the roll in u = Rx(roll)ᵀ Ry(pitch)ᵀ Rz(yaw)ᵀ x̂.
        let roll_inv = rotation_zyx(0.0, 0.0, s.roll_deg.to_radians());
        Ok(Calibrator {
            s,
            roll_inv,
            r_head: Vector3::from(s.head_position_m),
            win: None,
            straight: Vec::new(),
            rejected: [0; 4],
            samples: 0,
            yaw_configured,
            yaw_seen: false,
        })
    }

    /// One cycle at head time `t_s`: the head velocity in head axes (`None`: not all three
    /// components available) and the yaw rate.
    pub fn push(&mut self, t_s: f64, v_head: Option<Vector3<f64>>, yaw: CalibrationYaw) {
        self.samples += 1;
        let t_s = if t_s.is_finite() { t_s } else { return };
        if let Some(w) = &self.win {
            // A window closes at its length; a step back in head time or one longer than a
            // quarter window (lost cycles) discards it.
            let step = t_s - w.t_last;
            if !(0.0..=self.s.window_s / 4.0).contains(&step) {
                if let Some(w) = self.win.as_mut() {
                    w.gap = true;
                }
                self.close();
            } else if t_s - w.t0 >= self.s.window_s {
                self.close();
            }
        }
        let win = self.win.get_or_insert(Window {
            t0: t_s,
            t_last: t_s,
            ..Window::default()
        });
        win.t_last = t_s;
        let omega = match yaw {
            CalibrationYaw::NotConfigured => Some(0.0),
            CalibrationYaw::Valid(w) if w.is_finite() => {
                self.yaw_seen = true;
                if w.to_degrees().abs() > self.s.max_yaw_rate_dps {
                    win.turning = true;
                }
                Some(w)
            }
            CalibrationYaw::Valid(_) | CalibrationYaw::Missing => None,
        };
        let Some(omega) = omega else {
            win.gap = true;
            return;
        };
        let Some(v) = v_head.filter(|v| v.iter().all(|c| c.is_finite())) else {
            win.missing += 1;
            return;
        };
        // The speed trend is taken with the lever-arm term removed in roll axes (to first
        // order); the angles get it removed exactly in `finish`.
        let speed = (v - self.roll_inv.transpose() * yaw_lever(omega, &self.r_head)).norm();
        let t = t_s - win.t0;
        win.n += 1;
        win.sum_v += v;
        win.sum_w += omega;
        win.st += t;
        win.stt += t * t;
        win.ss += speed;
        win.sts += t * speed;
    }

    fn close(&mut self) {
        let Some(w) = self.win.take() else { return };
        if w.gap || w.n < 3 || w.missing > w.n {
            self.rejected[3] += 1;
            return;
        }
        if w.turning {
            self.rejected[1] += 1;
            return;
        }
        let n = w.n as f64;
        if w.ss / n < self.s.min_speed_mps {
            self.rejected[0] += 1;
            return;
        }
        let denom = n * w.stt - w.st * w.st;
        let slope = if denom > 0.0 {
            (n * w.sts - w.st * w.ss) / denom
        } else {
            0.0
        };
        if slope.abs() > self.s.max_accel_mps2 {
            self.rejected[2] += 1;
            return;
        }
        let total = (w.n + w.missing) as f64;
        let duration = (w.t_last - w.t0) * total / (total - 1.0);
        self.straight.push((w.sum_v / n, w.sum_w / n, duration));
    }

    /// Yaw and pitch (rad) of a window's mean head velocity `v` and yaw rate `w`, with the
    /// lever-arm term `Rᵀ (ω × r_H)` removed using the mounting guess `(yaw, pitch)`.
    fn window_angles(&self, v: &Vector3<f64>, w: f64, guess: (f64, f64)) -> (f64, f64) {
        let r = rotation_zyx(guess.0, guess.1, self.s.roll_deg.to_radians());
        let u = v - r.transpose() * yaw_lever(w, &self.r_head);
        let r = self.roll_inv * u;
        ((-r.y).atan2(r.x.hypot(r.z)), r.z.atan2(r.x))
    }

    /// Straight windows so far.
    pub fn windows(&self) -> usize {
        self.straight.len()
    }

    /// The estimate, or why there is none.
    pub fn finish(mut self) -> Result<Calibration, CalibrationError> {
        self.close();
        if self.yaw_configured && !self.yaw_seen {
            return Err(CalibrationError::NoYawRate {
                samples: self.samples,
            });
        }
        let k = self.straight.len();
        let straight_s: f64 = self.straight.iter().map(|a| a.2).sum();
        if k < self.s.min_windows.max(2) || straight_s < self.s.min_straight_s {
            let [slow, turning, unsteady, gaps] = self.rejected;
            return Err(CalibrationError::TooLittleStraight {
                straight_s,
                windows: k,
                need_s: self.s.min_straight_s,
                need_windows: self.s.min_windows.max(2),
                window_s: self.s.window_s,
                min_speed_mps: self.s.min_speed_mps,
                slow,
                turning,
                unsteady,
                gaps,
            });
        }
        let kf = k as f64;
        // Fixed point on the mounting guess used for the lever-arm term: each pass shrinks
        // its error by ≈ |ω × r| / V (< 1e-3 on straights), so three passes reach rounding.
        let mut guess = (0.0, 0.0);
        let mut angles = Vec::with_capacity(k);
        for _ in 0..3 {
            angles.clear();
            angles.extend(
                self.straight
                    .iter()
                    .map(|(v, w, _)| self.window_angles(v, *w, guess)),
            );
            guess = (
                angles.iter().map(|a| a.0).sum::<f64>() / kf,
                angles.iter().map(|a| a.1).sum::<f64>() / kf,
            );
        }
        let (my, mp) = guess;
        let se = |m: f64, f: fn(&(f64, f64)) -> f64| {
            let var = angles.iter().map(|a| (f(a) - m).powi(2)).sum::<f64>() / (kf - 1.0);
            (var / kf).sqrt()
        };
        Ok(Calibration {
            yaw_deg: my.to_degrees(),
            pitch_deg: mp.to_degrees(),
            sigma_yaw_deg: se(my, |a| a.0).to_degrees(),
            sigma_pitch_deg: se(mp, |a| a.1).to_degrees(),
            straight_s,
            windows: k,
            roll_deg: self.s.roll_deg,
            yaw_rate_checked: self.yaw_configured,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vehicle::Mounting;
    use proptest::prelude::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::StandardNormal;

    /// Head velocity for a vehicle driving at `v_o` (vehicle axes) with yaw rate `w`.
    fn head(m: &Mounting, v_o: Vector3<f64>, w: f64) -> Vector3<f64> {
        m.to_head(&(v_o + yaw_lever(w, &m.position())))
    }

    fn settings(m: &Mounting) -> CalibrationSettings {
        let p = m.position();
        CalibrationSettings {
            roll_deg: m.angles_rad()[2].to_degrees(),
            head_position_m: [p.x, p.y, p.z],
            ..Default::default()
        }
    }

    #[test]
    fn recovers_yaw_and_pitch_from_clean_straight_driving() {
        let m = Mounting::new(
            Vector3::new(1.5, -0.4, 0.3),
            1.3f64.to_radians(),
            0.8f64.to_radians(),
            0.5f64.to_radians(),
        );
        let mut c = Calibrator::new(settings(&m), true).unwrap();
        for k in 0..5000 {
            let v = head(&m, Vector3::new(20.0, 0.0, 0.0), 0.0);
            c.push(k as f64 * 1e-3, Some(v), CalibrationYaw::Valid(0.0));
        }
        let cal = c.finish().unwrap();
        // Noise-free: exact to rounding (1e-9°).
        assert!((cal.yaw_deg - 1.3).abs() < 1e-9, "{cal:?}");
        assert!((cal.pitch_deg - 0.8).abs() < 1e-9, "{cal:?}");
        assert!(cal.sigma_yaw_deg < 1e-9);
        // 5 s in 0.5 s windows, each exactly 0.5 s long.
        assert_eq!(cal.windows, 10);
        assert!((cal.straight_s - 5.0).abs() < 1e-9);
    }

    #[test]
    fn turning_windows_are_rejected_and_the_lever_arm_removed() {
        let m = Mounting::new(Vector3::new(1.8, 0.6, 0.0), 1.0f64.to_radians(), 0.0, 0.0);
        let mut c = Calibrator::new(settings(&m), true).unwrap();
        // 4 s straight with a tiny yaw rate (within the threshold: lever removed), then 4 s
        // turning at 12°/s (rejected, although its head direction is steady too).
        for k in 0..8000 {
            let w: f64 = if k < 4000 {
                0.3f64.to_radians()
            } else {
                12f64.to_radians()
            };
            let v = head(&m, Vector3::new(20.0, 0.0, 0.0), w);
            c.push(k as f64 * 1e-3, Some(v), CalibrationYaw::Valid(w));
        }
        let cal = c.finish().unwrap();
        assert_eq!(cal.windows, 8);
        // Noise-free and the lever term removed with the estimated rotation: exact to
        // rounding (1e-9°). Without it the yaw would be off by ≈ 1.6e-4°.
        assert!((cal.yaw_deg - 1.0).abs() < 1e-9, "{cal:?}");
    }

    #[test]
    fn sigma_matches_the_scatter_of_white_noise() {
        // 20 m/s with σ = 0.02 m/s white noise on vy per sample, 500 samples per window:
        // σ_yaw ≈ 0.02 / 20 / √(N_total) rad. Over 40 windows the batch-means estimate of
        // σ has a relative standard error of 1/√(2·39) ≈ 11 %; accept ±40 %.
        let m = Mounting::default();
        let mut c = Calibrator::new(settings(&m), false).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let n = 20_000;
        for k in 0..n {
            let e: f64 = rng.sample(StandardNormal);
            let v = Vector3::new(20.0, 0.02 * e, 0.0);
            c.push(k as f64 * 1e-3, Some(v), CalibrationYaw::NotConfigured);
        }
        let cal = c.finish().unwrap();
        let expect = (0.02 / 20.0 / (n as f64).sqrt()).to_degrees();
        let ratio = cal.sigma_yaw_deg / expect;
        assert!(
            (0.6..1.4).contains(&ratio),
            "σ {} vs {expect}",
            cal.sigma_yaw_deg
        );
        // And the estimate is within 4σ of the truth (0).
        assert!(cal.yaw_deg.abs() < 4.0 * expect, "{cal:?}");
    }

    #[test]
    fn too_little_straight_driving_is_an_error() {
        let mut c = Calibrator::new(CalibrationSettings::default(), true).unwrap();
        for k in 0..2000 {
            let (v, w) = if k < 1000 { (20.0, 0.0) } else { (2.0, 0.0) };
            c.push(
                k as f64 * 1e-3,
                Some(Vector3::new(v, 0.0, 0.0)),
                CalibrationYaw::Valid(w),
            );
        }
        match c.finish() {
            Err(CalibrationError::TooLittleStraight { windows, slow, .. }) => {
                assert_eq!(windows, 2);
                assert_eq!(slow, 2);
            }
            r => panic!("expected too little straight driving, got {r:?}"),
        }
    }

    #[test]
    fn accelerating_and_invalid_windows_are_rejected() {
        let mut c = Calibrator::new(CalibrationSettings::default(), true).unwrap();
        for k in 0..2000 {
            let t = k as f64 * 1e-3;
            // 1 s at +2 m/s², then 1 s with the yaw rate missing.
            let (v, yaw) = if k < 1000 {
                (10.0 + 2.0 * t, CalibrationYaw::Valid(0.0))
            } else {
                (20.0, CalibrationYaw::Missing)
            };
            c.push(t, Some(Vector3::new(v, 0.0, 0.0)), yaw);
        }
        match c.finish() {
            Err(CalibrationError::TooLittleStraight { unsteady, gaps, .. }) => {
                assert_eq!((unsteady, gaps), (2, 2));
            }
            r => panic!("expected a rejection, got {r:?}"),
        }
    }

    #[test]
    fn dropouts_are_skipped_unless_they_are_most_of_a_window() {
        let mut c = Calibrator::new(CalibrationSettings::default(), false).unwrap();
        let v = Vector3::new(20.0, -0.2, 0.1);
        for k in 0..8000 {
            // First 4 s: every third sample missing (kept); last 4 s: two in three (rejected).
            let missing = if k < 4000 { k % 3 == 0 } else { k % 3 != 0 };
            let v = (!missing).then_some(v);
            c.push(k as f64 * 1e-3, v, CalibrationYaw::NotConfigured);
        }
        let cal = c.finish().unwrap();
        assert_eq!(cal.windows, 8);
        // Durations count every sample period, valid or not: 8 × 0.5 s (1e-9 s rounding).
        assert!((cal.straight_s - 4.0).abs() < 1e-9, "{cal:?}");
    }

    #[test]
    fn configured_yaw_rate_that_never_arrives_is_an_error() {
        let mut c = Calibrator::new(CalibrationSettings::default(), true).unwrap();
        for k in 0..10_000 {
            c.push(
                k as f64 * 1e-3,
                Some(Vector3::new(20.0, 0.0, 0.0)),
                CalibrationYaw::Missing,
            );
        }
        assert_eq!(
            c.finish(),
            Err(CalibrationError::NoYawRate { samples: 10_000 })
        );
    }

    #[test]
    fn bad_settings_are_errors() {
        let s = CalibrationSettings {
            window_s: 0.0,
            ..Default::default()
        };
        assert!(matches!(
            Calibrator::new(s, false),
            Err(CalibrationError::BadSetting {
                name: "window_s",
                ..
            })
        ));
    }

    proptest! {
        // Any mounting within ±5° yaw/pitch, any known roll within ±5°, noise-free straight
        // driving: recovered to 1e-9° (rounding only).
        #[test]
        fn recovers_any_small_mounting(yaw in -5.0f64..5.0, pitch in -5.0f64..5.0,
                                       roll in -5.0f64..5.0, speed in 6.0f64..60.0) {
            let m = Mounting::new(Vector3::zeros(), yaw.to_radians(), pitch.to_radians(),
                                  roll.to_radians());
            let mut c = Calibrator::new(settings(&m), false).unwrap();
            for k in 0..4000 {
                let v = head(&m, Vector3::new(speed, 0.0, 0.0), 0.0);
                c.push(k as f64 * 1e-3, Some(v), CalibrationYaw::NotConfigured);
            }
            let cal = c.finish().unwrap();
            prop_assert!((cal.yaw_deg - yaw).abs() < 1e-9);
            prop_assert!((cal.pitch_deg - pitch).abs() < 1e-9);
        }
    }
}
