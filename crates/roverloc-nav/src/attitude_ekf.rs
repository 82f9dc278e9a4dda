//! 3D attitude EKF: gyro propagation, accelerometer (gravity) updates for roll and pitch, and
//! heading updates from a scan matcher or VO, with Mahalanobis gating — the IMU half of seed
//! 004's filter (the planar half, odometry with the scan-match pose, is
//! [`crate::laser::ekf`]).
//!
//! Problem: the rover attitude `R_world_rover` (NED world, rover x forward, y right, z down;
//! yaw/pitch/roll as in `docs/CONVENTIONS.md`, `R = Rz(ψ) Ry(θ) Rx(φ)`) and the gyro bias,
//! from angular rates, specific forces and occasional heading fixes.
//!
//! Method: an error-state EKF (Solà 2017, "Quaternion kinematics for the error-state Kalman
//! filter", §6–7) on the nominal `R` (an [`So3`]) and the gyro bias `b`, with the error
//! `δx = [δθ; δb]` in the right tangent space (`R_true = R · exp(δθ)`):
//!
//! ```text
//! predict (ω_m over dt):  R ← R · exp((ω_m − b) dt)
//!                         F = | exp(−(ω_m − b) dt)   −I dt |    Q = diag(σ_g² dt I, σ_bw² dt I)
//!                             | 0                      I   |
//! gravity (f_m / ‖f_m‖):   u = −Rᵀ ĝ,  H = [ [u]×  0 ]
//! heading (ψ_m):          h = ψ(R),  H = [ 0, sin φ / cos θ, cos φ / cos θ, 0, 0, 0 ]
//! ```
//!
//! For gravity the measurement is the unit specific force `f_m / ‖f_m‖`, predicted
//! `u = −Rᵀ ĝ` (at rest the accelerometer reads the reaction to gravity, `ĝ = (0, 0, 1)` in
//! NED); with `R exp(δθ)`, `u(δθ) ≈ (I − [δθ]×) u`, so `H = [ [u]×  0 ]`. It is used only while
//! `|‖f_m‖ − g| < accel_tolerance` (the rover not accelerating) and carries no heading. The
//! heading row is the body-rate-to-yaw-rate row of the ZYX kinematics. Each update is gated
//! on `yᵀ S⁻¹ y` (χ², 99.9 %), applied as `δx = K y`, `R ← R exp(δθ)`, `b ← b + δb`, Joseph
//! covariance.
//!
//! Failure modes: non-finite inputs and a non-positive `dt` leave the filter unchanged; a
//! heading update at pitch ±90° (gimbal lock of yaw) is refused; an update whose innovation
//! covariance is singular is rejected.

use nalgebra::{Matrix3, Matrix6, SMatrix, Vector3, Vector6};
use roverloc_geom::lie::{So3, hat};

/// Standard gravity, m/s².
pub const GRAVITY: f64 = 9.80665;

/// Noise and gating options.
#[derive(Debug, Clone, PartialEq)]
pub struct AttitudeEkfOptions {
    /// Gyro white noise density, rad/s/√Hz.
    pub gyro_noise: f64,
    /// Gyro bias random walk, rad/s²/√Hz.
    pub gyro_bias_walk: f64,
    /// σ of the gravity direction, rad (accelerometer noise and vibration).
    pub gravity_sigma: f64,
    /// The gravity update is used while `|‖f‖ − g|` is below this, m/s².
    pub accel_tolerance: f64,
    /// Gravity magnitude, m/s² (the Moon: 1.62).
    pub gravity: f64,
    /// χ² gate of the gravity update (2 effective dof; 3 dof quantile).
    pub gravity_gate: f64,
    /// χ² gate of the heading update (1 dof, 99.9 %: 10.83).
    pub heading_gate: f64,
}

impl Default for AttitudeEkfOptions {
    fn default() -> Self {
        Self {
            gyro_noise: 0.002,
            gyro_bias_walk: 1e-5,
            gravity_sigma: 0.01,
            accel_tolerance: 0.5,
            gravity: GRAVITY,
            gravity_gate: 16.27,
            heading_gate: 10.83,
        }
    }
}

/// What an update did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AttitudeUpdate {
    /// Fused; the χ² of the innovation.
    Accepted(f64),
    /// Gated out; its χ².
    Rejected(f64),
    /// Not used (accelerating, gimbal lock, non-finite input, singular S).
    Skipped,
}

/// The filter.
#[derive(Debug, Clone, PartialEq)]
pub struct AttitudeEkf {
    /// `R_world_rover`.
    pub R_world_rover: So3,
    /// Gyro bias, rad/s (rover frame).
    pub gyro_bias: Vector3<f64>,
    /// Covariance of `[δθ; δb]`.
    pub covariance: Matrix6<f64>,
    /// Options.
    pub options: AttitudeEkfOptions,
}

/// `(yaw, pitch, roll)` of `R = Rz(yaw) Ry(pitch) Rx(roll)`, rad.
pub fn yaw_pitch_roll(r: &Matrix3<f64>) -> (f64, f64, f64) {
    let pitch = (-r[(2, 0)]).clamp(-1.0, 1.0).asin();
    (
        r[(1, 0)].atan2(r[(0, 0)]),
        pitch,
        r[(2, 1)].atan2(r[(2, 2)]),
    )
}

fn wrap(a: f64) -> f64 {
    crate::laser::wrap_angle(a)
}

impl AttitudeEkf {
    /// A filter at `R_world_rover` with attitude σ `sigma_attitude` (rad, each axis) and bias σ
    /// `sigma_bias` (rad/s).
    pub fn new(
        R_world_rover: So3,
        sigma_attitude: f64,
        sigma_bias: f64,
        options: AttitudeEkfOptions,
    ) -> Self {
        let mut covariance = Matrix6::zeros();
        for k in 0..3 {
            covariance[(k, k)] = sigma_attitude * sigma_attitude;
            covariance[(k + 3, k + 3)] = sigma_bias * sigma_bias;
        }
        Self {
            R_world_rover,
            gyro_bias: Vector3::zeros(),
            covariance,
            options,
        }
    }

    /// `(yaw, pitch, roll)` now, rad.
    pub fn yaw_pitch_roll(&self) -> (f64, f64, f64) {
        yaw_pitch_roll(&self.R_world_rover.matrix())
    }

    /// Propagates by the measured angular rate `omega_rover` (rad/s, rover frame) over `dt` s.
    pub fn predict(&mut self, omega_rover: &Vector3<f64>, dt: f64) {
        if !(dt > 0.0 && dt.is_finite() && omega_rover.iter().all(|v| v.is_finite())) {
            return;
        }
        let w = omega_rover - self.gyro_bias;
        let step = So3::exp(&(w * dt));
        self.R_world_rover = (self.R_world_rover * step).normalized();
        let mut f = Matrix6::identity();
        f.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&step.inverse().matrix());
        f.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(-Matrix3::identity() * dt));
        let o = &self.options;
        let mut q = Matrix6::zeros();
        for k in 0..3 {
            q[(k, k)] = o.gyro_noise * o.gyro_noise * dt;
            q[(k + 3, k + 3)] = o.gyro_bias_walk * o.gyro_bias_walk * dt;
        }
        self.covariance = f * self.covariance * f.transpose() + q;
    }

    fn apply<const M: usize>(
        &mut self,
        y: SMatrix<f64, M, 1>,
        h: SMatrix<f64, M, 6>,
        r: SMatrix<f64, M, M>,
        gate: f64,
    ) -> AttitudeUpdate {
        let s = h * self.covariance * h.transpose() + r;
        let Some(s_inv) = s.try_inverse() else {
            return AttitudeUpdate::Skipped;
        };
        let chi2 = (y.transpose() * s_inv * y)[0];
        if chi2.is_nan() {
            return AttitudeUpdate::Skipped;
        }
        if chi2 > gate {
            return AttitudeUpdate::Rejected(chi2);
        }
        let k = self.covariance * h.transpose() * s_inv;
        let dx: Vector6<f64> = k * y;
        self.R_world_rover = self
            .R_world_rover
            .plus(&Vector3::new(dx[0], dx[1], dx[2]))
            .normalized();
        self.gyro_bias += Vector3::new(dx[3], dx[4], dx[5]);
        let i_kh = Matrix6::identity() - k * h;
        self.covariance = i_kh * self.covariance * i_kh.transpose() + k * r * k.transpose();
        AttitudeUpdate::Accepted(chi2)
    }

    /// Updates roll and pitch from the specific force `f_rover` (m/s², rover frame), when its
    /// magnitude says the rover is not accelerating.
    pub fn update_gravity(&mut self, f_rover: &Vector3<f64>) -> AttitudeUpdate {
        let o = self.options.clone();
        let n = f_rover.norm();
        if !n.is_finite() || (n - o.gravity).abs() > o.accel_tolerance || n == 0.0 {
            return AttitudeUpdate::Skipped;
        }
        let measured = f_rover / n;
        let u = -self
            .R_world_rover
            .inverse()
            .rotate(&Vector3::new(0.0, 0.0, 1.0));
        let y = measured - u;
        let mut h = SMatrix::<f64, 3, 6>::zeros();
        h.fixed_view_mut::<3, 3>(0, 0).copy_from(&hat(&u));
        let r = Matrix3::identity() * (o.gravity_sigma * o.gravity_sigma);
        self.apply(y, h, r, o.gravity_gate)
    }

    /// Updates the heading from a measured yaw `yaw` (rad) of σ `sigma` (rad): a scan
    /// matcher's or VO's heading.
    pub fn update_heading(&mut self, yaw: f64, sigma: f64) -> AttitudeUpdate {
        let (psi, theta, phi) = self.yaw_pitch_roll();
        if !(yaw.is_finite() && sigma > 0.0 && sigma.is_finite()) || theta.cos().abs() < 1e-6 {
            return AttitudeUpdate::Skipped;
        }
        let y = SMatrix::<f64, 1, 1>::new(wrap(yaw - psi));
        let (c, sp, cp) = (theta.cos(), phi.sin(), phi.cos());
        let h = SMatrix::<f64, 1, 6>::from_row_slice(&[0.0, sp / c, cp / c, 0.0, 0.0, 0.0]);
        let r = SMatrix::<f64, 1, 1>::new(sigma * sigma);
        let gate = self.options.heading_gate;
        self.apply(y, h, r, gate)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    fn ypr_matrix(yaw: f64, pitch: f64, roll: f64) -> So3 {
        So3::exp(&Vector3::new(0.0, 0.0, yaw))
            * So3::exp(&Vector3::new(0.0, pitch, 0.0))
            * So3::exp(&Vector3::new(roll, 0.0, 0.0))
    }

    #[test]
    fn yaw_pitch_roll_round_trips() {
        for &(y, p, r) in &[(0.3, -0.2, 0.1), (-2.9, 0.5, -1.2), (1.0, 0.0, 0.0)] {
            let (a, b, c) = yaw_pitch_roll(&ypr_matrix(y, p, r).matrix());
            assert!((a - y).abs() < 1e-12 && (b - p).abs() < 1e-12 && (c - r).abs() < 1e-12);
        }
    }

    #[test]
    fn measurement_jacobians_match_finite_differences() {
        let f = AttitudeEkf::new(
            ypr_matrix(0.4, 0.2, -0.3),
            0.1,
            0.01,
            AttitudeEkfOptions::default(),
        );
        let u = |r: &So3| -r.inverse().rotate(&Vector3::new(0.0, 0.0, 1.0));
        let yaw = |r: &So3| yaw_pitch_roll(&r.matrix()).0;
        let (_, theta, phi) = f.yaw_pitch_roll();
        let h_yaw = [0.0, phi.sin() / theta.cos(), phi.cos() / theta.cos()];
        let u0 = u(&f.R_world_rover);
        let h_g = hat(&u0);
        let e = 1e-6;
        for k in 0..3 {
            let mut d = Vector3::zeros();
            d[k] = e;
            let (rp, rm) = (f.R_world_rover.plus(&d), f.R_world_rover.plus(&-d));
            let dy = (yaw(&rp) - yaw(&rm)) / (2.0 * e);
            assert!(
                (dy - h_yaw[k]).abs() < 1e-6,
                "yaw col {k}: {dy} vs {}",
                h_yaw[k]
            );
            let du = (u(&rp) - u(&rm)) / (2.0 * e);
            for r in 0..3 {
                assert!((du[r] - h_g[(r, k)]).abs() < 1e-6, "gravity ({r},{k})");
            }
        }
    }

    /// A rover turning and rocking for 60 s with a biased, noisy gyro: gravity fixes roll and
    /// pitch, 1 Hz headings fix yaw, the bias is learned, and a wrong heading is gated out.
    #[test]
    fn tracks_a_rocking_turn_and_learns_the_gyro_bias() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(4);
        let noise = Normal::new(0.0, 1.0).unwrap();
        let truth = |t: f64| ypr_matrix(0.05 * t, 0.1 * (0.3 * t).sin(), 0.08 * (0.5 * t).cos());
        let bias = Vector3::new(0.01, -0.008, 0.005);
        let dt = 0.01;
        let o = AttitudeEkfOptions::default();
        let mut f = AttitudeEkf::new(ypr_matrix(0.1, 0.05, -0.05), 0.2, 0.02, o.clone());
        let (mut worst_late, mut sum_sq, mut late): (f64, f64, usize) = (0.0, 0.0, 0);
        let (mut gated, mut headings) = (0, 0);
        for k in 0..6000 {
            let t = k as f64 * dt;
            let (r0, r1) = (truth(t), truth(t + dt));
            let omega = (r0.inverse() * r1).log() / dt;
            let gyro = omega
                + bias
                + Vector3::from_fn(|_, _| o.gyro_noise / dt.sqrt() * noise.sample(&mut rng));
            f.predict(&gyro, dt);
            let r = truth(t + dt);
            let g_rover = -r.inverse().rotate(&Vector3::new(0.0, 0.0, o.gravity));
            let accel = g_rover + Vector3::from_fn(|_, _| 0.05 * noise.sample(&mut rng));
            f.update_gravity(&accel);
            if k % 100 == 99 {
                let yaw = yaw_pitch_roll(&r.matrix()).0;
                // Every tenth heading is wrong by 30°.
                let z = if k % 1000 == 999 {
                    yaw + 0.5
                } else {
                    yaw + 0.005 * noise.sample(&mut rng)
                };
                headings += 1;
                if matches!(f.update_heading(z, 0.005), AttitudeUpdate::Rejected(_)) {
                    gated += 1;
                }
            }
            if t > 20.0 {
                let err = f.R_world_rover.minus(&r).norm();
                worst_late = worst_late.max(err);
                sum_sq += err * err;
                late += 1;
            }
        }
        // Headings of σ 5 mrad once a second bound the yaw; gravity holds roll and pitch.
        let rms = (sum_sq / late as f64).sqrt();
        eprintln!("attitude error after 20 s: rms {rms} rad, worst {worst_late} rad");
        assert!(
            rms < 0.006 && worst_late < 0.02,
            "rms {rms}, worst {worst_late} rad"
        );
        assert!(
            (f.gyro_bias - bias).norm() < 0.003,
            "bias {:?}",
            f.gyro_bias
        );
        assert_eq!(gated, 6, "the six wrong headings of {headings}");
    }

    #[test]
    fn bad_inputs_leave_the_filter_alone() {
        let mut f = AttitudeEkf::new(So3::identity(), 0.1, 0.01, AttitudeEkfOptions::default());
        let before = f.clone();
        f.predict(&Vector3::new(f64::NAN, 0.0, 0.0), 0.01);
        f.predict(&Vector3::zeros(), 0.0);
        f.predict(&Vector3::zeros(), -1.0);
        assert_eq!(f, before);
        // Accelerating (2 g) or NaN: skipped.
        assert_eq!(
            f.update_gravity(&Vector3::new(0.0, 0.0, -19.6)),
            AttitudeUpdate::Skipped
        );
        assert_eq!(
            f.update_gravity(&Vector3::new(f64::NAN, 0.0, -9.8)),
            AttitudeUpdate::Skipped
        );
        assert_eq!(
            f.update_heading(f64::INFINITY, 0.01),
            AttitudeUpdate::Skipped
        );
        assert_eq!(f.update_heading(0.1, 0.0), AttitudeUpdate::Skipped);
        assert_eq!(f, before);
        // At pitch 90° the heading is undefined: refused.
        let mut up = AttitudeEkf::new(
            ypr_matrix(0.0, std::f64::consts::FRAC_PI_2, 0.0),
            0.1,
            0.01,
            AttitudeEkfOptions::default(),
        );
        assert_eq!(up.update_heading(0.3, 0.01), AttitudeUpdate::Skipped);
    }
}
