//! How a sampled head measures a Doppler shift, and every true shift a measurement allows.
//!
//! - I/Q (complex samples): the tone is known modulo fs; the estimator reports it in
//!   `[−fs/2, fs/2)`. True Doppler `f = f_meas + k·fs`.
//! - Real with an optical shift s: the tone `s + f` is folded into `[0, fs/2]` (`p`); the
//!   estimator reports `p − s`. True Doppler `f = ±p + k·fs − s`.
//! - Real unsigned: `|f|` folded into `[0, fs/2]`; the estimator reports `sign · p` with the
//!   assumed sign. True Doppler `f = ±p + k·fs` (of the assumed sign only, when a lock is
//!   acquired with no track: the sign pattern is then the configuration's assumption).
//!
//! [`SamplingMode::observe`] is the forward model (what an ideal estimator reports for a true
//! shift); [`SamplingMode::candidates`] inverts it within an interval.

use crate::dsp::Sign;
use crate::head::sampling::SamplingMode;

/// Most candidates one beam may have inside a window; more means the window is wider than the
/// alias spacing allows to resolve (the caller reports the measurement as ambiguous).
pub const MAX_CANDIDATES: usize = 8;

/// A window holds more candidates than [`MAX_CANDIDATES`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TooManyCandidates;

/// `x` folded into `[0, fs/2]` (what a real spectrum shows of a tone at `x`).
pub fn fold(x: f64, fs_hz: f64) -> f64 {
    let r = x.rem_euclid(fs_hz);
    if r > fs_hz / 2.0 {
        fs_hz - r
    } else {
        r
    }
}

/// `x` wrapped into `[−fs/2, fs/2)` (what a complex spectrum shows of a tone at `x`).
pub fn wrap(x: f64, fs_hz: f64) -> f64 {
    (x + fs_hz / 2.0).rem_euclid(fs_hz) - fs_hz / 2.0
}

/// The aliasing maths of each sampling mode, kept beside the resolver that uses it.
impl SamplingMode {
    /// The optical shift in Hz, subtracted from the tone (0 unless real with a shift).
    pub fn shift_hz(self) -> f64 {
        match self {
            SamplingMode::RealShift { shift_hz } => shift_hz,
            _ => 0.0,
        }
    }

    /// The signed Doppler band `(lo, hi)` reported as itself (open interval); for real
    /// unsigned sampling the half that the assumed `sign` selects.
    pub fn band_hz(self, fs_hz: f64, sign: Sign) -> (f64, f64) {
        let half = fs_hz / 2.0;
        match (self, sign) {
            (SamplingMode::Iq, _) => (-half, half),
            (SamplingMode::RealShift { shift_hz }, _) => (-shift_hz, half - shift_hz),
            (SamplingMode::RealUnsigned, Sign::Positive) => (0.0, half),
            (SamplingMode::RealUnsigned, Sign::Negative) => (-half, 0.0),
        }
    }

    /// How far (Hz) the tone behind the reported `measured_hz` lies from the nearest fold of
    /// a real spectrum, where a broadened line overlaps its own mirror image and the estimate
    /// is pulled toward the fold: the tone `shift + f` against 0 and fs/2 (real with a shift),
    /// `|f|` against fs/2 (real unsigned: the fold at 0 is the assumed sign's, not tracked).
    /// Infinite for I/Q (a wrap, not a fold: the estimator measures across it) and without
    /// a sample rate.
    pub fn fold_distance_hz(self, measured_hz: f64, fs_hz: f64) -> f64 {
        if !(fs_hz.is_finite() && fs_hz > 0.0 && measured_hz.is_finite()) {
            return f64::INFINITY;
        }
        let half = fs_hz / 2.0;
        match self {
            SamplingMode::Iq => f64::INFINITY,
            SamplingMode::RealShift { shift_hz } => {
                let p = fold(shift_hz + measured_hz, fs_hz);
                p.min(half - p)
            }
            SamplingMode::RealUnsigned => half - fold(measured_hz, fs_hz),
        }
    }

    /// What an ideal estimator reports for true Doppler `f_hz` (`sign`: the assumed sign of
    /// real unsigned sampling; ignored otherwise).
    pub fn observe(self, f_hz: f64, fs_hz: f64, sign: Sign) -> f64 {
        match self {
            SamplingMode::Iq => wrap(f_hz, fs_hz),
            SamplingMode::RealShift { shift_hz } => fold(shift_hz + f_hz, fs_hz) - shift_hz,
            SamplingMode::RealUnsigned => sign.factor() * fold(f_hz, fs_hz),
        }
    }

    /// Every true Doppler in `[lo_hz, hi_hz]` that is reported as `measured_hz`, ascending,
    /// written to the front of `out`; returns how many. Two candidates closer than 1 Hz (a
    /// tone at a fold) count once. Without a sample rate (`fs_hz` not > 0) only the reported
    /// value itself.
    pub fn candidates(
        self,
        measured_hz: f64,
        fs_hz: f64,
        lo_hz: f64,
        hi_hz: f64,
        out: &mut [f64; MAX_CANDIDATES],
    ) -> Result<usize, TooManyCandidates> {
        self.candidates_with(measured_hz, fs_hz, lo_hz, hi_hz, out, false)
    }

    /// [`SamplingMode::candidates`]; with `assumed_sign`, real unsigned sampling keeps only the
    /// candidates of the reported (assumed) sign — an acquisition with no track takes the
    /// configured sign pattern as given, where tracking lets the prediction decide a sign
    /// through zero. A reading of exactly 0 allows both.
    pub(crate) fn candidates_with(
        self,
        measured_hz: f64,
        fs_hz: f64,
        lo_hz: f64,
        hi_hz: f64,
        out: &mut [f64; MAX_CANDIDATES],
        assumed_sign: bool,
    ) -> Result<usize, TooManyCandidates> {
        let mut n = 0usize;
        let sign = match self {
            SamplingMode::RealUnsigned if assumed_sign && measured_hz != 0.0 => {
                measured_hz.signum()
            }
            _ => 0.0,
        };
        let mut push = |f: f64, n: &mut usize| -> Result<(), TooManyCandidates> {
            if f < lo_hz || f > hi_hz || sign * f < 0.0 {
                return Ok(());
            }
            if out[..*n].iter().any(|c| (c - f).abs() < 1.0) {
                return Ok(());
            }
            if *n == MAX_CANDIDATES {
                return Err(TooManyCandidates);
            }
            out[*n] = f;
            *n += 1;
            Ok(())
        };
        // Base values b with f = b + k·fs.
        let s = self.shift_hz();
        let (bases, count) = match self {
            SamplingMode::Iq => ([measured_hz, 0.0], 1),
            SamplingMode::RealShift { .. } => {
                let p = measured_hz + s;
                ([p - s, -p - s], 2)
            }
            SamplingMode::RealUnsigned => {
                let p = measured_hz.abs();
                ([p, -p], 2)
            }
        };
        if lo_hz.partial_cmp(&hi_hz).is_none_or(|o| o.is_gt()) || !measured_hz.is_finite() {
            return Ok(0);
        }
        if !(fs_hz.is_finite() && fs_hz > 0.0) {
            // No sample rate known (a head that reports frequencies without one): the value
            // as reported is the only candidate.
            push(measured_hz, &mut n)?;
            return Ok(n);
        }
        for &b in &bases[..count] {
            let k0 = ((lo_hz - b) / fs_hz).ceil();
            let k1 = ((hi_hz - b) / fs_hz).floor();
            if !(k0.is_finite() && k1.is_finite()) || k1 < k0 {
                continue;
            }
            if k1 - k0 >= MAX_CANDIDATES as f64 {
                return Err(TooManyCandidates);
            }
            // Counted in integers: beyond 2^53 `k += 1.0` would not move k (found by
            // fuzzing: a record with fs = 1e-307 Hz looped for ever).
            let steps = (k1 - k0) as usize;
            for j in 0..=steps {
                push(b + (k0 + j as f64) * fs_hz, &mut n)?;
            }
        }
        out[..n].sort_by(f64::total_cmp);
        Ok(n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FS: f64 = 10e6;
    const MODES: [SamplingMode; 3] = [
        SamplingMode::Iq,
        SamplingMode::RealShift { shift_hz: 2.5e6 },
        SamplingMode::RealUnsigned,
    ];

    /// A sample rate so small that k·fs spans more than 2^53 steps between the bounds'
    /// multiples: the enumeration still ends (it looped for ever when counting in floats).
    #[test]
    fn candidates_end_for_a_vanishing_sample_rate() {
        let mut out = [0.0; MAX_CANDIDATES];
        for a in MODES {
            // k0 = k1 = 1e17: one multiple at most (rounding may put it outside the bound).
            let r = a.candidates(0.0, 1e-12, 1e5, 1e5, &mut out);
            assert!(matches!(r, Ok(n) if n <= 1), "{a:?}: {r:?}");
            // Far more multiples than MAX_CANDIDATES: refused, not enumerated.
            let r = a.candidates(3.0, 1e-3, -1e9, 1e9, &mut out);
            assert!(r.is_err(), "{a:?}: {r:?}");
            // k beyond f64's range (fs = 6e-308 Hz, the fuzzer's record): no candidate.
            let r = a.candidates(3.0, 6e-308, -1e9, 1e9, &mut out);
            assert!(matches!(r, Ok(0)), "{a:?}: {r:?}");
        }
    }

    #[test]
    fn observe_is_identity_inside_the_band_and_aliases_outside() {
        // In band: reported as itself (exact arithmetic on these values).
        assert_eq!(SamplingMode::Iq.observe(4.0e6, FS, Sign::Positive), 4.0e6);
        assert_eq!(SamplingMode::Iq.observe(6.0e6, FS, Sign::Positive), -4.0e6);
        let shift = SamplingMode::RealShift { shift_hz: 2.5e6 };
        assert_eq!(shift.observe(-2.0e6, FS, Sign::Positive), -2.0e6);
        // 3 MHz + 2.5 MHz = 5.5 MHz folds to 4.5 MHz, reported as 2 MHz.
        assert_eq!(shift.observe(3.0e6, FS, Sign::Positive), 2.0e6);
        // −3 MHz + 2.5 MHz = −0.5 MHz folds to +0.5 MHz, reported as −2 MHz.
        assert_eq!(shift.observe(-3.0e6, FS, Sign::Positive), -2.0e6);
        let u = SamplingMode::RealUnsigned;
        assert_eq!(u.observe(-3.0e6, FS, Sign::Negative), -3.0e6);
        assert_eq!(u.observe(6.0e6, FS, Sign::Positive), 4.0e6);
        assert_eq!(
            u.observe(-1.0e6, FS, Sign::Positive),
            1.0e6,
            "sign lost at 0"
        );
    }

    /// Every true value in a window is among the candidates of what it is observed as, and
    /// every candidate is observed as the same value (the inversion is exact and complete).
    #[test]
    fn candidates_invert_observe_in_every_mode() {
        let mut out = [0.0; MAX_CANDIDATES];
        for mode in MODES {
            for i in 0..2000 {
                let f = -17.0e6 + i as f64 * 17_003.0;
                for sign in [Sign::Positive, Sign::Negative] {
                    let m = mode.observe(f, FS, sign);
                    let n = mode
                        .candidates(m, FS, f - 12e6, f + 12e6, &mut out)
                        .unwrap();
                    // 1 Hz: candidates are rebuilt from m with a few additions of fs.
                    assert!(
                        out[..n].iter().any(|c| (c - f).abs() < 1.0),
                        "{mode:?} f {f} m {m}: {:?}",
                        &out[..n]
                    );
                    for c in &out[..n] {
                        let back = mode.observe(*c, FS, sign);
                        // Real unsigned loses the sign: compare magnitudes there.
                        let same = if mode == SamplingMode::RealUnsigned {
                            (back.abs() - m.abs()).abs() < 1.0
                        } else {
                            (back - m).abs() < 1.0
                        };
                        assert!(same, "{mode:?} candidate {c} of {m} observes as {back}");
                    }
                }
            }
        }
    }

    #[test]
    fn iq_candidates_are_fs_apart_and_a_wide_window_is_refused() {
        let mut out = [0.0; MAX_CANDIDATES];
        let n = SamplingMode::Iq
            .candidates(1.0e6, FS, -20e6, 20e6, &mut out)
            .unwrap();
        assert_eq!(&out[..n], &[-19e6, -9e6, 1e6, 11e6]);
        assert_eq!(
            SamplingMode::Iq.candidates(1.0e6, FS, -1e9, 1e9, &mut out),
            Err(TooManyCandidates)
        );
        assert_eq!(
            SamplingMode::Iq.candidates(1.0e6, FS, 2e6, 1e6, &mut out),
            Ok(0),
            "empty window"
        );
        let n = SamplingMode::Iq
            .candidates(1.0e6, 0.0, -20e6, 20e6, &mut out)
            .unwrap();
        assert_eq!(&out[..n], &[1e6], "no sample rate: as reported");
    }

    #[test]
    fn the_assumed_sign_keeps_only_candidates_of_that_sign() {
        let mut out = [0.0; MAX_CANDIDATES];
        let u = SamplingMode::RealUnsigned;
        let n = u.candidates(1e6, FS, -12e6, 12e6, &mut out).unwrap();
        assert_eq!(&out[..n], &[-11e6, -9e6, -1e6, 1e6, 9e6, 11e6]);
        let n = u
            .candidates_with(1e6, FS, -12e6, 12e6, &mut out, true)
            .unwrap();
        assert_eq!(&out[..n], &[1e6, 9e6, 11e6]);
        let n = u
            .candidates_with(-1e6, FS, -12e6, 12e6, &mut out, true)
            .unwrap();
        assert_eq!(&out[..n], &[-11e6, -9e6, -1e6]);
    }

    #[test]
    fn fold_distance_is_measured_from_the_folds_each_mode_has() {
        // Exact arithmetic on these values (sums of multiples of 0.5 MHz).
        assert_eq!(SamplingMode::Iq.fold_distance_hz(4.9e6, FS), f64::INFINITY);
        assert_eq!(
            SamplingMode::RealUnsigned.fold_distance_hz(4.5e6, FS),
            0.5e6
        );
        assert_eq!(
            SamplingMode::RealUnsigned.fold_distance_hz(-4.5e6, FS),
            0.5e6
        );
        // Near 0 Hz the unsigned fold is the assumed sign's: measured from fs/2 only.
        assert_eq!(
            SamplingMode::RealUnsigned.fold_distance_hz(0.5e6, FS),
            4.5e6
        );
        let shift = SamplingMode::RealShift { shift_hz: 2.5e6 };
        // Tone at 2.5 + 2 = 4.5 MHz: 0.5 MHz below fs/2; at 2.5 − 2 = 0.5 MHz: 0.5 above 0.
        assert_eq!(shift.fold_distance_hz(2.0e6, FS), 0.5e6);
        assert_eq!(shift.fold_distance_hz(-2.0e6, FS), 0.5e6);
        assert_eq!(shift.fold_distance_hz(0.0, FS), 2.5e6);
        assert_eq!(shift.fold_distance_hz(1.0, 0.0), f64::INFINITY, "no fs");
    }

    #[test]
    fn a_tone_at_a_fold_gives_one_candidate_not_two() {
        let mut out = [0.0; MAX_CANDIDATES];
        // Real unsigned at exactly fs/2: +5 MHz and −5 MHz + 10 MHz coincide.
        let n = SamplingMode::RealUnsigned
            .candidates(5.0e6, FS, 0.0, 9.0e6, &mut out)
            .unwrap();
        assert_eq!(&out[..n], &[5.0e6]);
    }
}
