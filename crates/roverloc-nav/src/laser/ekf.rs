//! Planar EKF fusing wheel odometry (prediction) with the scan-match pose (measurement), with
//! Mahalanobis outlier gating (Thrun, Burgard & Fox, *Probabilistic Robotics*, 2005, §3.3 and
//! the odometry motion model of §5.4; the loose SLAM–filter coupling of seed 004 §4.4).
//!
//! State: the laser pose `x = T_map_laser = (x, y, θ)` and its 3 × 3 covariance P.
//!
//! Prediction with the odometry increment `u = T_laser(k−1)_laser(k)` (from two odometry
//! poses, mount applied by the caller):
//!
//! ```text
//! x⁻ = x ⊕ u,   P⁻ = F P Fᵀ + G Q Gᵀ
//! F = | 1 0 −sinθ u_x − cosθ u_y |    G = | R(θ) 0 |    Q = diag(σ_x², σ_y², σ_θ²),
//!     | 0 1  cosθ u_x − sinθ u_y |        |  0   1 |    σ = α · |motion| + σ_min
//!     | 0 0  1                   |
//! ```
//!
//! Update with a matched pose z (covariance R): innovation `y = z − x⁻` (angle wrapped),
//! `S = P⁻ + R`, `d² = yᵀ S⁻¹ y`; if `d²` exceeds the gate (χ²₃ quantile) the measurement is
//! rejected and the prediction kept, unless `max_consecutive_rejections` have been rejected in
//! a row (then the filter re-initialises on the measurement: odometry alone has drifted too
//! far to judge it). Otherwise `K = P⁻ S⁻¹`, `x = x⁻ + K y`, `P = (I − K) P⁻ (I − K)ᵀ + K R Kᵀ`
//! (Joseph form).
//!
//! The 3D-attitude part of seed 004's filter (gyro, gravity, heading fixes) is
//! [`crate::attitude_ekf`]; no CARMEN log carries an IMU, so `roverloc laser` does not use it.
//!
//! Failure modes: a singular S rejects the update (counted as rejected); non-finite inputs
//! leave the state unchanged.

use nalgebra::{Matrix3, Vector3};

use super::{Pose2, wrap_angle};

/// Noise and gating options.
#[derive(Debug, Clone, PartialEq)]
pub struct EkfOptions {
    /// Translational odometry noise per metre travelled (σ, m/m).
    pub alpha_trans: f64,
    /// Rotational odometry noise per radian turned (σ, rad/rad).
    pub alpha_rot: f64,
    /// Rotational noise per metre travelled (σ, rad/m).
    pub alpha_rot_per_m: f64,
    /// Floor of the translational σ per step, m.
    pub sigma_trans_min: f64,
    /// Floor of the rotational σ per step, rad.
    pub sigma_rot_min: f64,
    /// Gate on d² (χ²₃: 11.34 = 99 %, 16.27 = 99.9 %).
    pub gate: f64,
    /// Rejections in a row after which the measurement is accepted as a reset.
    pub max_consecutive_rejections: usize,
}

impl Default for EkfOptions {
    fn default() -> Self {
        Self {
            alpha_trans: 0.1,
            alpha_rot: 0.1,
            alpha_rot_per_m: 0.05,
            sigma_trans_min: 0.005,
            sigma_rot_min: 0.2f64.to_radians(),
            gate: 16.27,
            max_consecutive_rejections: 5,
        }
    }
}

/// What an update did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum UpdateOutcome {
    /// Fused; the Mahalanobis distance² of the innovation.
    Accepted(f64),
    /// Gated out (or S singular); d² (NaN when S was singular).
    Rejected(f64),
    /// Accepted as a reset after too many rejections.
    Reset(f64),
    /// Gated out, then accepted by the caller as a reset ([`PlanarEkf::reset_to`]).
    Overruled(f64),
}

/// The filter.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanarEkf {
    /// Current `T_map_laser`.
    pub state: Pose2,
    /// Its covariance over (x, y, θ).
    pub covariance: Matrix3<f64>,
    /// Options.
    pub options: EkfOptions,
    consecutive_rejections: usize,
}

impl PlanarEkf {
    /// A filter at `state` with covariance `covariance`.
    pub fn new(state: Pose2, covariance: Matrix3<f64>, options: EkfOptions) -> Self {
        Self {
            state,
            covariance,
            options,
            consecutive_rejections: 0,
        }
    }

    /// Prediction by the increment `u = T_laser(k−1)_laser(k)`.
    pub fn predict(&mut self, u: &Pose2) {
        if !(u.x.is_finite() && u.y.is_finite() && u.theta.is_finite()) {
            return;
        }
        let o = &self.options;
        let d = u.x.hypot(u.y);
        let st = o.alpha_trans * d + o.sigma_trans_min;
        let sr = o.alpha_rot * u.theta.abs() + o.alpha_rot_per_m * d + o.sigma_rot_min;
        let q = Matrix3::from_diagonal(&Vector3::new(st * st, st * st, sr * sr));
        let (s, c) = self.state.theta.sin_cos();
        let f = Matrix3::new(
            1.0,
            0.0,
            -s * u.x - c * u.y,
            0.0,
            1.0,
            c * u.x - s * u.y,
            0.0,
            0.0,
            1.0,
        );
        let g = Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0);
        self.covariance = f * self.covariance * f.transpose() + g * q * g.transpose();
        self.state = self.state.compose(u);
    }

    /// Re-initialises the filter on `z` with covariance `r` (a measurement the caller judged
    /// right although the gate rejected it).
    pub fn reset_to(&mut self, z: &Pose2, r: &Matrix3<f64>) {
        self.state = *z;
        self.covariance = *r;
        self.consecutive_rejections = 0;
    }

    /// Update with a measured pose `z` of covariance `r`.
    pub fn update(&mut self, z: &Pose2, r: &Matrix3<f64>) -> UpdateOutcome {
        let y = Vector3::new(
            z.x - self.state.x,
            z.y - self.state.y,
            wrap_angle(z.theta - self.state.theta),
        );
        if !y.iter().all(|v| v.is_finite()) || !r.iter().all(|v| v.is_finite()) {
            return UpdateOutcome::Rejected(f64::NAN);
        }
        let s = self.covariance + r;
        let Some(s_inv) = s.try_inverse() else {
            self.consecutive_rejections += 1;
            return UpdateOutcome::Rejected(f64::NAN);
        };
        let d2 = (y.transpose() * s_inv * y)[0];
        // NaN d² (a degenerate S) fails the gate too.
        if d2.is_nan() || d2 > self.options.gate {
            self.consecutive_rejections += 1;
            if self.consecutive_rejections <= self.options.max_consecutive_rejections {
                return UpdateOutcome::Rejected(d2);
            }
            self.reset_to(z, r);
            return UpdateOutcome::Reset(d2);
        }
        self.consecutive_rejections = 0;
        let k = self.covariance * s_inv;
        let dx = k * y;
        self.state = Pose2::new(
            self.state.x + dx[0],
            self.state.y + dx[1],
            wrap_angle(self.state.theta + dx[2]),
        );
        let i_k = Matrix3::identity() - k;
        self.covariance = i_k * self.covariance * i_k.transpose() + k * r * k.transpose();
        UpdateOutcome::Accepted(d2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fuses_by_inverse_covariance_and_gates_outliers() {
        let p0 = Matrix3::from_diagonal(&Vector3::new(0.01, 0.01, 0.001));
        let mut f = PlanarEkf::new(Pose2::default(), p0, EkfOptions::default());
        // Equal covariances: the update lands half-way.
        let z = Pose2::new(0.1, -0.1, 0.02);
        assert!(matches!(f.update(&z, &p0), UpdateOutcome::Accepted(_)));
        assert!((f.state.x - 0.05).abs() < 1e-12 && (f.state.theta - 0.01).abs() < 1e-12);
        assert!((f.covariance[(0, 0)] - 0.005).abs() < 1e-12);
        // A 3 m jump is gated out; the state is kept.
        let before = f.state;
        assert!(matches!(
            f.update(&Pose2::new(3.0, 0.0, 0.0), &p0),
            UpdateOutcome::Rejected(_)
        ));
        assert_eq!(f.state, before);
        // Too many rejections in a row: reset onto the measurement.
        let far = Pose2::new(3.0, 0.0, 0.0);
        let mut last = UpdateOutcome::Rejected(0.0);
        for _ in 0..EkfOptions::default().max_consecutive_rejections {
            last = f.update(&far, &p0);
        }
        assert!(matches!(last, UpdateOutcome::Reset(_)), "{last:?}");
        assert_eq!(f.state, far);
        // Non-finite measurement: rejected, state unchanged.
        let nan = Pose2::new(f64::NAN, 0.0, 0.0);
        assert!(matches!(f.update(&nan, &p0), UpdateOutcome::Rejected(_)));
        assert_eq!(f.state, far);
    }

    #[test]
    fn prediction_composes_and_grows_the_covariance() {
        let mut f = PlanarEkf::new(
            Pose2::new(1.0, 2.0, std::f64::consts::FRAC_PI_2),
            Matrix3::zeros(),
            EkfOptions::default(),
        );
        f.predict(&Pose2::new(1.0, 0.0, 0.1));
        assert!((f.state.x - 1.0).abs() < 1e-12 && (f.state.y - 3.0).abs() < 1e-12);
        assert!((f.state.theta - (std::f64::consts::FRAC_PI_2 + 0.1)).abs() < 1e-12);
        let p1 = f.covariance;
        f.predict(&Pose2::new(1.0, 0.0, 0.0));
        // The heading uncertainty turns into lateral (here: −x) uncertainty.
        assert!(f.covariance[(0, 0)] > p1[(0, 0)] + p1[(2, 2)] * 0.9);
        assert!(f.covariance.symmetric_eigen().eigenvalues.min() > 0.0);
    }
}
