//! The vehicle's yaw-rate sensor (a gyro on the vehicle bus) as one more input of the
//! rigid-body filter: it measures `ω_z` directly, `z = ẑᵀ U θ + noise`, and while it is fresh
//! the yaw direction counts as seen whatever the heads do — one head and a gyro give the
//! velocity at any point at the head's height, and a cut head no longer takes the yaw rate
//! with it.
//!
//! A gyro has a bias (a few tenths of a °/s is common): its σ should say so. Its samples pass
//! the same innovation gate as a head's; a sample that contradicts the heads' yaw rate is
//! rejected and counted, not averaged in.

use super::filter::{RigidBodyFilter, State, Verdict, MAX_LATE_NS};
use super::heads::YawSensor;
use super::FusionError;
use nalgebra::{DMatrix, DVector, Vector3};

impl RigidBodyFilter {
    /// A filter for heads at `arms` that also fuses a yaw-rate sensor: the yaw direction is
    /// in the state even when the heads cannot see it (one head, heads on a line along Z).
    pub fn with_yaw_sensor(
        arms: &[Vector3<f64>],
        settings: super::FusionSettings,
    ) -> Result<Self, FusionError> {
        let mut f = RigidBodyFilter::new(arms, settings)?;
        f.all = super::Observability::with_rate_sensors(
            arms,
            &[Vector3::z()],
            settings.min_separation_m,
        );
        f.basis = f.all.basis();
        f.yaw_sensor = Some(YawSensor::default());
        Ok(f)
    }

    /// Whether a yaw-rate sample was accepted within `stale_ms` of `t_ns`.
    pub(crate) fn yaw_sensor_active(&self, t_ns: u64) -> bool {
        self.yaw_sensor.is_some_and(|y| {
            y.track
                .report(t_ns, self.settings.stale_ns(), self.settings.disagree_after)
                .status
                == super::HeadStatus::Ok
        })
    }

    /// The sensor's counters (`None`: no sensor fused).
    pub fn yaw_sensor_counters(&self) -> Option<super::HeadCounters> {
        self.yaw_sensor.map(|y| y.track.counters)
    }

    /// Fold in the yaw rate `yaw_radps` (about +Z, SAE J670) with variance `var`, taken at
    /// `t_ns`. Before the first head measurement there is nothing to correct: ignored
    /// (`Ok(None)`). A sample up to [`MAX_LATE_NS`] older than the state is carried forward
    /// by the model.
    pub fn update_yaw_rate(
        &mut self,
        t_ns: u64,
        yaw_radps: f64,
        var: f64,
    ) -> Result<Option<Verdict>, FusionError> {
        let Some(sensor) = self.yaw_sensor else {
            return Err(FusionError::Setting {
                key: "yaw_sensor",
                why: "the filter was built without a yaw-rate sensor".into(),
            });
        };
        if !(yaw_radps.is_finite() && var.is_finite() && var > 0.0) {
            let mut s = sensor;
            s.track.counters.invalid += 1;
            self.yaw_sensor = Some(s);
            return Err(FusionError::Setting {
                key: "yaw_rate",
                why: format!("{yaw_radps} rad/s with variance {var} is not a measurement"),
            });
        }
        let Some(state) = self.state.as_ref() else {
            return Ok(None);
        };
        let k = self.basis.ncols();
        let n = 6 + 2 * k;
        // ẑᵀ U: the yaw row of the rate basis.
        let mut h = DVector::<f64>::zeros(n);
        for j in 0..k {
            h[6 + j] = self.basis[(2, j)];
        }
        let (t_ns, z) = if t_ns < state.t_ns {
            let late = state.t_ns - t_ns;
            if late > MAX_LATE_NS {
                let mut s = sensor;
                s.track.counters.out_of_order += 1;
                self.yaw_sensor = Some(s);
                return Err(FusionError::OutOfOrder {
                    head: usize::MAX,
                    t_ns,
                    state_ns: state.t_ns,
                });
            }
            let mut hd = DVector::<f64>::zeros(n);
            for j in 0..k {
                hd[6 + k + j] = self.basis[(2, j)];
            }
            (
                state.t_ns,
                yaw_radps + hd.dot(&state.x) * late as f64 * 1e-9,
            )
        } else {
            (t_ns, yaw_radps)
        };
        let Some(mut prior) = self.predict(t_ns) else {
            return Ok(None);
        };
        let ph = &prior.p * &h;
        let s_var = h.dot(&ph) + var;
        let nu = z - h.dot(&prior.x);
        let distance = nu.abs() / s_var.sqrt();
        let mut track = sensor.track;
        if !distance.is_finite() || distance > self.settings.gate_sigma {
            track.reject(self.settings.disagree_after);
            self.yaw_sensor = Some(YawSensor { track });
            return Ok(Some(Verdict::Rejected { distance }));
        }
        scalar_update(&mut prior, &h, &ph, s_var, nu, var);
        self.state = Some(prior);
        track.accept(t_ns);
        self.yaw_sensor = Some(YawSensor { track });
        Ok(Some(Verdict::Accepted { distance }))
    }
}

/// The scalar Kalman update `hᵀx = z` (innovation `nu`, `S = hᵀPh + r`), Joseph form.
fn scalar_update(s: &mut State, h: &DVector<f64>, ph: &DVector<f64>, s_var: f64, nu: f64, r: f64) {
    let kg = ph / s_var;
    s.x += &kg * nu;
    let n = s.x.len();
    let ikh = DMatrix::<f64>::identity(n, n) - &kg * h.transpose();
    let p = &ikh * &s.p * ikh.transpose() + &kg * kg.transpose() * r;
    s.p = (&p + p.transpose()) * 0.5;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fusion::FusionSettings;

    /// One head at the front and a gyro: the rear point's lateral velocity is determined
    /// (v_rear = v_front − ω × 2.8 m x̂), within 3σ of the truth on a steady turn; without
    /// the gyro it is not valid at all.
    #[test]
    fn one_head_and_a_gyro_determine_the_rear_point() {
        let arms = [Vector3::new(1.4, 0.0, 0.0)];
        let mut f = RigidBodyFilter::with_yaw_sensor(&arms, FusionSettings::default()).unwrap();
        let mut plain = RigidBodyFilter::new(&arms, FusionSettings::default()).unwrap();
        // Steady turn: ω = 0.2 rad/s, v at the origin (20, −0.3, 0).
        let w = 0.2;
        let v0 = Vector3::new(20.0, -0.3, 0.0);
        let front = v0 + Vector3::new(0.0, 0.0, w).cross(&arms[0]);
        let cov = nalgebra::Matrix3::identity() * 1e-4;
        for k in 0..2000u64 {
            let t = k * 1_000_000;
            f.update(0, t, front, cov).unwrap();
            plain.update(0, t, front, cov).unwrap();
            if k % 10 == 0 {
                f.update_yaw_rate(t, w, 0.003f64.powi(2)).unwrap();
            }
        }
        let t = 1_999_000_000;
        let rear = Vector3::new(-1.4, 0.0, 0.0);
        let got = f.velocity_at(t, &rear).unwrap();
        let truth = v0 + Vector3::new(0.0, 0.0, w).cross(&rear);
        assert!(got.valid[0] && got.valid[1], "{got:?}");
        assert!(
            (got.v.y - truth.y).abs() <= 3.0 * got.sigma(1) + 1e-6,
            "{} vs {} (σ {})",
            got.v.y,
            truth.y,
            got.sigma(1)
        );
        let yaw = f.yaw_rate(t).unwrap();
        assert!(yaw.valid && (yaw.value_radps - w).abs() < 0.01, "{yaw:?}");
        let without = plain.velocity_at(t, &rear).unwrap();
        assert!(
            !without.valid[1],
            "one head alone cannot tell the rear point's vy"
        );
        // A gyro sample that contradicts the heads by 50σ is rejected, not averaged in.
        let v = f.update_yaw_rate(t, w + 0.5, 0.003f64.powi(2)).unwrap();
        assert!(matches!(v, Some(Verdict::Rejected { .. })), "{v:?}");
        assert_eq!(f.yaw_sensor_counters().unwrap().rejected, 1);
        // NaN is an error, counted.
        assert!(f.update_yaw_rate(t, f64::NAN, 1e-6).is_err());
        assert_eq!(f.yaw_sensor_counters().unwrap().invalid, 1);
    }
}
