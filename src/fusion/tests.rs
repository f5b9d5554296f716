//! The rigid-body filter against a synthetic truth: a slalom (20 m/s, yaw rate
//! 15 °/s · sin(2π · 0.5 Hz · t), lateral velocity −0.01 m/s per °/s of yaw rate) seen by
//! heads at 1 kHz, each sampled at its own offset, with white noise of 12 mm/s per component.

use nalgebra::{Matrix3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use super::*;

const MS: u64 = 1_000_000;
const SIGMA: f64 = 0.012;
const DEG: f64 = std::f64::consts::PI / 180.0;

/// The slalom truth at `t` s: origin velocity and angular rate; `roll_pitch` adds roll and
/// pitch rates (4 °/s at 0.8 Hz, 2 °/s at 1.1 Hz) for the three-head tests.
fn truth(t: f64, roll_pitch: bool) -> (Vector3<f64>, Vector3<f64>) {
    let tau = std::f64::consts::TAU;
    let yaw_deg = 15.0 * (tau * 0.5 * t).sin();
    let v = Vector3::new(20.0, -0.01 * yaw_deg, 0.0);
    let (p, q) = if roll_pitch {
        (4.0 * (tau * 0.8 * t).sin(), 2.0 * (tau * 1.1 * t).sin())
    } else {
        (0.0, 0.0)
    };
    (v, Vector3::new(p, q, yaw_deg) * DEG)
}

fn two_heads() -> Vec<Vector3<f64>> {
    vec![Vector3::new(2.8, -0.4, 0.0), Vector3::new(0.0, 0.4, 0.0)]
}

fn three_heads() -> Vec<Vector3<f64>> {
    vec![
        Vector3::new(2.8, -0.4, 0.0),
        Vector3::new(0.0, 0.4, 0.0),
        Vector3::new(0.0, -0.4, 0.0),
    ]
}

/// Sampling offsets of heads 1, 2, 3 within each 1 ms cycle.
const OFFSETS_NS: [u64; 3] = [0, 400_000, 700_000];

/// What a head sends at `t` s: `None` when cut, else the bias added to its velocity.
type Fault<'a> = &'a dyn Fn(usize, f64) -> Option<Vector3<f64>>;

/// Runs `seconds` of the drive; after each cycle `k` calls `observe(filter, t_ns)` at the
/// start of the next cycle, `(k + 1)` ms, i.e. a prediction 1 ms past head 1's sample.
fn drive(
    f: &mut RigidBodyFilter,
    arms: &[Vector3<f64>],
    seconds: f64,
    roll_pitch: bool,
    fault: Fault<'_>,
    mut observe: impl FnMut(&RigidBodyFilter, u64, usize, &[Option<Verdict>]),
) {
    let mut rng = ChaCha8Rng::seed_from_u64(24);
    let noise = Normal::new(0.0, SIGMA).unwrap();
    let cov = Matrix3::identity() * SIGMA * SIGMA;
    let cycles = (seconds * 1000.0) as usize;
    for k in 0..cycles {
        let mut verdicts = vec![None; arms.len()];
        for (i, r) in arms.iter().enumerate() {
            let t_ns = k as u64 * MS + OFFSETS_NS[i];
            let t = t_ns as f64 * 1e-9;
            // Drawn before the fault is asked, so that a cut leaves the others' noise alone.
            let n = Vector3::from_fn(|_, _| noise.sample(&mut rng));
            let Some(bias) = fault(i, t) else { continue };
            let (v, w) = truth(t, roll_pitch);
            let z = v + w.cross(r) + bias + n;
            verdicts[i] = Some(f.update(i, t_ns, z, cov).unwrap());
        }
        observe(f, (k as u64 + 1) * MS, k, &verdicts);
    }
}

fn none(_: usize, _: f64) -> Option<Vector3<f64>> {
    Some(Vector3::zeros())
}

fn rms(e2: f64, n: usize) -> f64 {
    (e2 / n as f64).sqrt()
}

fn slip_truth(t: f64, p: &Vector3<f64>) -> f64 {
    let (v, w) = truth(t, false);
    let vp = v + w.cross(p);
    vp.y.atan2(vp.x)
}

#[test]
fn slalom_with_two_heads_gives_the_yaw_rate_and_the_slip_at_both_axles() {
    // Issue 24's "done when": yaw rate RMS ≤ 0.2 °/s, slip at each axle ≤ 0.05 ° RMS, from
    // 9.5 s of steady state (after 0.5 s to settle). The σ is honest when RMS(error)/RMS(σ)
    // is within 0.7..1.4: 9500 correlated samples (the filter's memory is ≈ 50 ms, so about
    // 190 independent ones) scatter the RMS by ≈ 5 %; the rest is room for the model's
    // lag on the sinusoid (a CA model with white jerk is not a sinusoid).
    let arms = two_heads();
    let mut f = RigidBodyFilter::new(&arms, FusionSettings::default()).unwrap();
    assert_eq!(f.observable_rates(), 2);
    let front = Vector3::new(2.8, 0.0, 0.0);
    let rear = Vector3::zeros();
    let (mut e2, mut s2, mut n) = (0.0, 0.0, 0);
    let (mut ef2, mut er2) = (0.0, 0.0);
    let (mut vy_e2, mut vy_s2) = (0.0, 0.0);
    drive(&mut f, &arms, 10.0, false, &none, |f, t_ns, k, _| {
        if k < 500 {
            return;
        }
        let t = t_ns as f64 * 1e-9;
        let (_, w) = truth(t, false);
        let r = f.rates(t_ns).unwrap();
        assert!(r.yaw.valid);
        // The heads differ along (2.8, −0.8, 0): the rotation about that axis (a mix of roll
        // and pitch) is unseen, so neither roll nor pitch is valid.
        assert!(!r.roll.valid && !r.pitch.valid);
        e2 += (r.yaw.value_radps - w.z).powi(2);
        s2 += r.yaw.sigma_radps.powi(2);
        n += 1;
        let vf = f.velocity_at(t_ns, &front).unwrap();
        let vr = f.velocity_at(t_ns, &rear).unwrap();
        // Longitudinal and lateral velocities valid at both axles; the vertical one is
        // touched by the unseen roll/pitch mix (off the heads' line), so it is not.
        assert_eq!(vf.valid, [true, true, false]);
        assert_eq!(vr.valid, [true, true, false]);
        let (sf, _, okf) = vf.slip();
        let (sr, _, okr) = vr.slip();
        assert!(okf && okr);
        ef2 += (sf - slip_truth(t, &front)).powi(2);
        let (v, w) = truth(t, false);
        vy_e2 += (vf.v.y - (v + w.cross(&front)).y).powi(2);
        vy_s2 += vf.cov[(1, 1)];
        er2 += (sr - slip_truth(t, &rear)).powi(2);
    });
    let (yaw, sig) = (rms(e2, n) / DEG, rms(s2, n) / DEG);
    let (slip_f, slip_r) = (rms(ef2, n) / DEG, rms(er2, n) / DEG);
    eprintln!(
        "two heads: yaw RMS {yaw:.4} °/s, σ {sig:.4} °/s (ratio {:.3}); slip RMS front \
         {slip_f:.5} °, rear {slip_r:.5} °",
        yaw / sig
    );
    assert!(yaw <= 0.2, "yaw rate RMS {yaw} °/s");
    assert!((0.7..=1.4).contains(&(yaw / sig)), "RMS {yaw} σ {sig}");
    assert!(slip_f <= 0.05 && slip_r <= 0.05, "{slip_f} {slip_r}");
    // The lateral velocity at the front axle has an honest σ too (same bounds, same reason).
    let (vy, vys) = (rms(vy_e2, n), rms(vy_s2, n));
    eprintln!(
        "front axle v_y RMS {:.2} mm/s, σ {:.2} mm/s",
        vy * 1e3,
        vys * 1e3
    );
    assert!((0.7..=1.4).contains(&(vy / vys)), "{vy} {vys}");
}

#[test]
fn a_cut_head_makes_what_it_determined_invalid_and_it_comes_back() {
    // Head 2 (rear) cut from 3 s to 5 s. The yaw rate must be invalid from 3 s + stale_ms +
    // one cycle (1 ms) to 5 s and valid again within 0.2 s of 5 s. Throughout the drive, every
    // valid component of every output must be within 5σ of the truth (a Gaussian error
    // leaves 5σ with probability 6·10⁻⁷; the drive has ≈ 10⁵ checked values): nothing valid
    // is wrong. From 0.2 s after the return the yaw rate RMS is within 0.2 °/s again.
    let arms = two_heads();
    let s = FusionSettings::default();
    let stale_s = s.stale_ms * 1e-3;
    let mut f = RigidBodyFilter::new(&arms, s).unwrap();
    let cut = |i: usize, t: f64| (i != 1 || !(3.0..5.0).contains(&t)).then(Vector3::zeros);
    let points = [
        arms[0],
        arms[1],
        Vector3::new(2.8, 0.0, 0.0),
        Vector3::zeros(),
    ];
    let (mut invalid_from, mut valid_again) = (None::<f64>, None::<f64>);
    let mut head_point_valid_in_cut = 0;
    let (mut back_e2, mut back_n) = (0.0, 0);
    drive(&mut f, &arms, 7.0, false, &cut, |f, t_ns, k, _| {
        let t = t_ns as f64 * 1e-9;
        let (v, w) = truth(t, false);
        let yaw = f.yaw_rate(t_ns).unwrap();
        if t > 3.0 && !yaw.valid && invalid_from.is_none() {
            invalid_from = Some(t);
        }
        if t >= 5.0 && yaw.valid && valid_again.is_none() {
            valid_again = Some(t);
        }
        if t >= 3.0 + stale_s + 1e-3 && t < 5.0 {
            assert!(!yaw.valid, "yaw rate valid at {t} s with head 2 cut");
            let r = f.head_report(1, t_ns).unwrap();
            assert_eq!(r.status, HeadStatus::Stale);
        }
        if k < 500 {
            return;
        }
        if yaw.valid {
            let e = (yaw.value_radps - w.z).abs();
            assert!(
                e <= 5.0 * yaw.sigma_radps,
                "yaw at {t}: {e} vs σ {}",
                yaw.sigma_radps
            );
        }
        for p in &points {
            let vp = f.velocity_at(t_ns, p).unwrap();
            let truth_p = v + w.cross(p);
            for j in 0..3 {
                if vp.valid[j] {
                    let e = (vp.v[j] - truth_p[j]).abs();
                    assert!(
                        e <= 5.0 * vp.sigma(j),
                        "{p} [{j}] at {t}: {e} σ {}",
                        vp.sigma(j)
                    );
                }
            }
        }
        if t >= 5.2 {
            back_e2 += (yaw.value_radps - w.z).powi(2);
            back_n += 1;
        }
        if (3.1..5.0).contains(&t) {
            let vh = f.velocity_at(t_ns, &arms[0]).unwrap();
            // Head 1 alone determines the velocity at its own point, all three components.
            assert_eq!(vh.valid, [true; 3]);
            // At the rear axle, 2.8 m away along X (and 0.4 m across), nothing is determined.
            assert_eq!(
                f.velocity_at(t_ns, &Vector3::zeros()).unwrap().valid,
                [false; 3]
            );
            head_point_valid_in_cut += 1;
        }
    });
    let (off, on) = (invalid_from.unwrap(), valid_again.unwrap());
    eprintln!("cut: yaw invalid from {off:.4} s, valid again at {on:.4} s");
    assert!(off <= 3.0 + stale_s + 1e-3 + 1e-9, "{off}");
    assert!(on <= 5.2, "{on}");
    // And it is as good as before the cut from 0.2 s after the return (the bound of the
    // slalom test).
    let back = rms(back_e2, back_n) / DEG;
    eprintln!("cut: yaw RMS from 5.2 s to 7 s {back:.4} °/s");
    assert!(back <= 0.2, "{back}");
    assert!(head_point_valid_in_cut > 1800);
}

#[test]
fn three_heads_see_roll_and_pitch() {
    // Three heads not on one line (front right, rear left, rear right): all of ω is seen.
    // Roll from the vertical velocities of heads 0.8 m apart in Y: one pair of samples gives
    // it to √2 · 12 mm/s / 0.8 m ≈ 1.2 °/s; the filter (memory ≈ 50 ms at 1 kHz) brings that
    // to a few tenths. Tolerances: roll RMS ≤ 0.5 °/s, pitch (2.8 m base) ≤ 0.2 °/s, yaw
    // ≤ 0.2 °/s, and σ honest within 0.7..1.4 for each.
    let arms = three_heads();
    let mut f = RigidBodyFilter::new(&arms, FusionSettings::default()).unwrap();
    assert_eq!(f.observable_rates(), 3);
    let mut e2 = [0.0; 3];
    let mut s2 = [0.0; 3];
    let mut n = 0;
    drive(&mut f, &arms, 10.0, true, &none, |f, t_ns, k, _| {
        if k < 500 {
            return;
        }
        let (_, w) = truth(t_ns as f64 * 1e-9, true);
        let r = f.rates(t_ns).unwrap();
        for (j, est) in [r.roll, r.pitch, r.yaw].iter().enumerate() {
            assert!(est.valid);
            e2[j] += (est.value_radps - w[j]).powi(2);
            s2[j] += est.sigma_radps.powi(2);
        }
        assert_eq!(
            f.velocity_at(t_ns, &Vector3::zeros()).unwrap().valid,
            [true; 3]
        );
        n += 1;
    });
    let e = e2.map(|x| rms(x, n) / DEG);
    let s = s2.map(|x| rms(x, n) / DEG);
    eprintln!(
        "three heads: RMS roll {:.4} pitch {:.4} yaw {:.4} °/s; σ {:.4} {:.4} {:.4}",
        e[0], e[1], e[2], s[0], s[1], s[2]
    );
    assert!(e[0] <= 0.5 && e[1] <= 0.2 && e[2] <= 0.2, "{e:?}");
    for j in 0..3 {
        assert!((0.7..=1.4).contains(&(e[j] / s[j])), "{j}: {e:?} {s:?}");
    }
}

#[test]
fn with_three_heads_a_biased_head_is_flagged_and_does_not_pull_the_yaw_rate() {
    // Head 3 gains a 0.3 m/s lateral bias at 3 s (a knocked head). Its innovation is then
    // ≈ 0.3 / 0.013 ≈ 20σ: rejected every time, flagged disagreeing after `disagree_after`
    // (5) cycles. Heads 1 and 2 still determine the yaw rate: its RMS error after the onset
    // stays ≤ 0.2 °/s and it stays valid; roll and pitch (only head 3 made them observable)
    // go invalid.
    let arms = three_heads();
    let s = FusionSettings::default();
    let mut f = RigidBodyFilter::new(&arms, s).unwrap();
    let bias = |i: usize, t: f64| {
        Some(if i == 2 && t >= 3.0 {
            Vector3::new(0.0, 0.3, 0.0)
        } else {
            Vector3::zeros()
        })
    };
    let (mut e2, mut n) = (0.0, 0);
    let mut flagged_at = None;
    drive(&mut f, &arms, 8.0, true, &bias, |f, t_ns, _, v| {
        let t = t_ns as f64 * 1e-9;
        if t <= 3.0 {
            return;
        }
        assert!(
            matches!(v[2], Some(Verdict::Rejected { .. })),
            "head 3 at {t}: {:?}",
            v[2]
        );
        let rep = f.head_report(2, t_ns).unwrap();
        if rep.status == HeadStatus::Disagreeing && flagged_at.is_none() {
            flagged_at = Some(t);
        }
        if t > 3.01 {
            assert_eq!(rep.status, HeadStatus::Disagreeing, "at {t}");
        }
        let r = f.rates(t_ns).unwrap();
        assert!(r.yaw.valid);
        if t > 3.0 + s.stale_ms * 1e-3 + 1e-3 {
            assert!(!r.roll.valid && !r.pitch.valid, "at {t}");
        }
        let (_, w) = truth(t, true);
        e2 += (r.yaw.value_radps - w.z).powi(2);
        n += 1;
    });
    let yaw = rms(e2, n) / DEG;
    // Roll and pitch are unseen since the onset: without the cap their σ would have grown
    // to ≈ 3 · √(5³/3) ≈ 19 rad/s; it is held near 2 · unobserved_rate_sigma (0.6 rad/s;
    // 1 % over for the growth between two caps).
    let end = f.rates(8_000 * MS).unwrap();
    let cap = 2.0 * s.unobserved_rate_sigma_radps * 1.01;
    assert!(
        end.roll.sigma_radps <= cap && end.pitch.sigma_radps <= cap,
        "{end:?}"
    );
    let c = f.head_report(2, 8_000 * MS).unwrap().counters;
    eprintln!(
        "biased third head: flagged at {flagged_at:?} s, yaw RMS {yaw:.4} °/s, roll σ at the \
         end {:.3} rad/s, {c:?}",
        end.roll.sigma_radps
    );
    assert!(yaw <= 0.2, "{yaw}");
    assert!(flagged_at.is_some_and(|t| t <= 3.006));
    assert_eq!(f.head_report(0, 8_000 * MS).unwrap().counters.rejected, 0);
}

#[test]
fn with_two_heads_a_jump_is_rejected_but_a_lasting_bias_cannot_be_told_from_yaw() {
    // One sample of head 2 jumps 0.3 m/s sideways at 3 s: rejected, counted, the head stays
    // ok (a single outlier), and the yaw rate is untouched: a rejected measurement changes
    // nothing, so the yaw rate is bit for bit that of the same drive (same noise) with that
    // sample missing.
    let arms = two_heads();
    let yaws = |fault: Fault<'_>| {
        let mut f = RigidBodyFilter::new(&arms, FusionSettings::default()).unwrap();
        let mut out = Vec::new();
        drive(&mut f, &arms, 4.0, false, fault, |f, t_ns, k, v| {
            if k == 3000 {
                assert!(matches!(v[1], Some(Verdict::Rejected { .. })), "{v:?}");
                assert_eq!(f.head_report(1, t_ns).unwrap().status, HeadStatus::Ok);
            }
            out.push(f.yaw_rate(t_ns).unwrap().value_radps);
        });
        (out, f.head_report(1, 4_000 * MS).unwrap().counters.rejected)
    };
    let spike = |i: usize, t: f64| {
        Some(if i == 1 && (3.0..3.0005).contains(&t) {
            Vector3::new(0.0, 0.3, 0.0)
        } else {
            Vector3::zeros()
        })
    };
    // The same drive with that sample never sent.
    let clean = |i: usize, t: f64| (i != 1 || !(3.0..3.0005).contains(&t)).then(Vector3::zeros);
    let (with_spike, rejected) = yaws(&spike);
    let mut f = RigidBodyFilter::new(&arms, FusionSettings::default()).unwrap();
    let mut without = Vec::new();
    drive(&mut f, &arms, 4.0, false, &clean, |f, t_ns, _, _| {
        without.push(f.yaw_rate(t_ns).unwrap().value_radps);
    });
    assert_eq!(rejected, 1);
    assert!(
        with_spike == without,
        "the rejected jump moved the yaw rate"
    );

    // The same jump lasting: rejected and flagged at first, but with head 2 out the yaw
    // rate is unknown again, head 2's prediction widens, and once it passes the gate the
    // bias is taken for a rate. In the plane, the difference of the two heads is
    // `Δv = ω × d = (−ω_z d_y, ω_z d_x)` with `d = (2.8, −0.8)`: the least-squares yaw rate
    // from a lateral bias b on the rear head is `−b d_x / |d|²` = −0.099 rad/s (−5.67 °/s);
    // only the bias's share along d (the rigid distance between the heads, `Δv · d = 0`)
    // is left as a residual, too small per sample for the gate. Checked within 3 % (the
    // noise on the last 2 s of 1 kHz data is far below that). Two heads cannot detect this;
    // three can (the test above).
    let mut f = RigidBodyFilter::new(&arms, FusionSettings::default()).unwrap();
    let lasting = |i: usize, t: f64| {
        Some(if i == 1 && t >= 3.0 {
            Vector3::new(0.0, 0.3, 0.0)
        } else {
            Vector3::zeros()
        })
    };
    let mut flagged = false;
    let mut off = 0.0;
    drive(&mut f, &arms, 5.0, false, &lasting, |f, t_ns, _, _| {
        let t = t_ns as f64 * 1e-9;
        flagged |= f.head_report(1, t_ns).unwrap().status == HeadStatus::Disagreeing;
        off = f.yaw_rate(t_ns).unwrap().value_radps - truth(t, false).1.z;
    });
    eprintln!(
        "two heads, lasting bias: flagged {flagged}, yaw off {:.3} °/s at the end",
        off / DEG
    );
    assert!(flagged);
    // Let back in, head 2 is thrown out again and again while the state settles on the
    // bias (25 flags in these 2 s): its record keeps every one, for the bus to show.
    let rep = f.head_report(1, 5_000 * MS).unwrap();
    eprintln!("two heads, lasting bias: {:?}", rep.counters);
    assert!(rep.counters.flagged > 1);
    let expected = -0.3 * 2.8 / (2.8f64.powi(2) + 0.8f64.powi(2));
    assert!((off / expected - 1.0).abs() < 0.03, "{} °/s", off / DEG);
}

#[test]
fn bad_input_is_an_error_not_a_number() {
    let arms = two_heads();
    let mut f = RigidBodyFilter::new(&arms, FusionSettings::default()).unwrap();
    let c = Matrix3::identity() * 1e-4;
    let v = Vector3::new(20.0, 0.0, 0.0);
    // Before any measurement: nothing to report, no panic.
    assert!(f.rates(0).is_none() && f.velocity_at(0, &Vector3::zeros()).is_none());
    assert_eq!(
        f.update(0, 0, Vector3::new(f64::NAN, 0.0, 0.0), c),
        Err(FusionError::NonFinite { head: 0 })
    );
    assert!(f.last_update_ns().is_none());
    // Heads 0 and 1 start 300 ms in, so a measurement of time 0 is older than the state
    // by more than MAX_LATE_NS (200 ms): refused as out of order.
    let t0 = 300 * MS;
    f.update(0, t0, v, c).unwrap();
    f.update(1, t0 + MS, v, c).unwrap();
    let before = f.clone();
    let bad = [
        Matrix3::identity() * f64::NAN,
        Matrix3::zeros(),
        Matrix3::from_diagonal(&Vector3::new(1e-4, -1e-4, 1e-4)),
        Matrix3::new(1e-4, 5e-5, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1e-4),
        Matrix3::new(1e-4, 2e-4, 0.0, 2e-4, 1e-4, 0.0, 0.0, 0.0, 1e-4),
    ];
    for b in bad {
        assert_eq!(
            f.update(0, t0 + 2 * MS, v, b),
            Err(FusionError::NotPositiveDefinite { head: 0 }),
            "{b}"
        );
    }
    assert_eq!(
        f.update(0, t0 + 2 * MS, Vector3::new(0.0, f64::INFINITY, 0.0), c),
        Err(FusionError::NonFinite { head: 0 })
    );
    assert_eq!(
        f.update(5, t0 + 2 * MS, v, c),
        Err(FusionError::UnknownHead(5))
    );
    assert!(matches!(
        f.update(0, 0, v, c),
        Err(FusionError::OutOfOrder { .. })
    ));
    let counters = f.head_report(0, t0 + 2 * MS).unwrap().counters;
    assert_eq!((counters.invalid, counters.out_of_order), (7, 1));
    // The state did not move.
    assert_eq!(f.state, before.state);
    // A NaN point gives invalid outputs, not a panic.
    let p = f
        .velocity_at(t0 + 2 * MS, &Vector3::new(f64::NAN, 0.0, 0.0))
        .unwrap();
    assert_eq!(p.valid, [false; 3]);

    // Construction.
    assert_eq!(
        RigidBodyFilter::new(&[], FusionSettings::default()).err(),
        Some(FusionError::NoHeads)
    );
    assert_eq!(
        RigidBodyFilter::new(
            &[Vector3::new(0.0, f64::NAN, 0.0)],
            FusionSettings::default()
        )
        .err(),
        Some(FusionError::BadLeverArm { head: 0 })
    );
    assert!(RigidBodyFilter::new(
        &[Vector3::zeros(); MAX_HEADS + 1],
        FusionSettings::default()
    )
    .is_err());
    let s = FusionSettings {
        gate_sigma: f64::NAN,
        ..FusionSettings::default()
    };
    assert!(matches!(
        RigidBodyFilter::new(&arms, s),
        Err(FusionError::Setting {
            key: "gate_sigma",
            ..
        })
    ));
    let s = FusionSettings {
        disagree_after: 0,
        ..FusionSettings::default()
    };
    assert!(RigidBodyFilter::new(&arms, s).is_err());
}

#[test]
fn one_head_determines_only_its_own_point() {
    // A single head: no rate is seen; the velocity at its point is valid with the head's σ
    // (after 100 samples of σ = 10 mm/s at 1 kHz the CA filter is well below 10 mm/s); the
    // velocity 1 m ahead along X keeps its X component valid (a rotation changes no velocity
    // along the line joining two points) and loses Y and Z.
    let r = Vector3::new(1.0, 0.5, 0.3);
    let mut f = RigidBodyFilter::new(&[r], FusionSettings::default()).unwrap();
    assert_eq!(f.observable_rates(), 0);
    let c = Matrix3::identity() * 1e-4;
    for k in 0..100 {
        f.update(0, k * MS, Vector3::new(20.0, 0.1, 0.0), c)
            .unwrap();
    }
    let here = f.velocity_at(100 * MS, &r).unwrap();
    assert_eq!(here.valid, [true; 3]);
    assert!((here.v - Vector3::new(20.0, 0.1, 0.0)).amax() < 1e-9 && here.sigma(1) < 0.01);
    let ahead = f
        .velocity_at(100 * MS, &(r + Vector3::new(1.0, 0.0, 0.0)))
        .unwrap();
    assert_eq!(ahead.valid, [true, false, false]);
    let rates = f.rates(100 * MS).unwrap();
    assert!(!rates.yaw.valid && !rates.roll.valid && !rates.pitch.valid);
    // Stale after stale_ms: nothing valid.
    assert_eq!(f.velocity_at(200 * MS, &r).unwrap().valid, [false; 3]);
}

/// A measurement a little older than the state (another head's younger one came first) is
/// carried forward by the model, not refused: on a constant 2 m/s² ramp the result equals
/// folding it in at its own time to within 1 mm/s.
#[test]
fn a_late_measurement_is_carried_forward_not_refused() {
    let arms = two_heads();
    let c = Matrix3::identity() * 1e-4;
    let v_at = |t: u64| Vector3::new(20.0 + 2.0 * t as f64 * 1e-9, 0.0, 0.0);
    let mut in_order = RigidBodyFilter::new(&arms, FusionSettings::default()).unwrap();
    let mut late = in_order.clone();
    for k in 0..500u64 {
        let (t0, t1) = (k * 2 * MS, k * 2 * MS + MS);
        in_order.update(0, t0, v_at(t0), c).unwrap();
        in_order.update(1, t1, v_at(t1), c).unwrap();
        // Head 1's record first, head 0's (1 ms older) after it.
        late.update(1, t1, v_at(t1), c).unwrap();
        late.update(0, t0, v_at(t0), c).unwrap();
    }
    let t = 1000 * MS;
    let (a, b) = (
        in_order.velocity_at(t, &Vector3::zeros()).unwrap(),
        late.velocity_at(t, &Vector3::zeros()).unwrap(),
    );
    assert!((a.v - b.v).norm() < 1e-3, "{} vs {}", a.v, b.v);
    assert_eq!(late.head_report(0, t).unwrap().counters.out_of_order, 0);
}
