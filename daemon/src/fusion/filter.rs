//! The extended Kalman filter: the robot's pose and motion in the local ENU frame, with the
//! wheel odometry's scale and the receiver's slowly varying offset.
//!
//! State (SI units, angles in radians):
//!
//! | index | | |
//! |---|---|---|
//! | 0, 1, 2 | `e`, `n`, `u` | the body origin, m |
//! | 3 | `h` | heading, clockwise from true north |
//! | 4 | `v` | forward speed, m/s |
//! | 5 | `w` | turn rate, clockwise positive, rad/s |
//! | 6, 7 | roll, pitch | body convention (right side down, nose down positive) |
//! | 8 | `s` | odometry scale error: the wheels report `(1 + s)·v` |
//! | 9, 10 | `b_e`, `b_n` | the receiver's slowly varying offset (Gauss-Markov), m |
//! | 11 | `d` | the compass's deviation: it reads `h + d` (Gauss-Markov over distance), rad |
//! | 12 | `g` | the gyro's yaw-rate bias: it reads `w + g` (a random walk), rad/s |
//!
//! The motion model is constant speed and turn rate between measurements, driven by white
//! acceleration noise. Every measurement model is a function of the state; its Jacobian is
//! taken by central differences (the state is small and measurements are few, so this is
//! cheap and leaves no hand-derived Jacobian to get wrong). A measurement whose Mahalanobis
//! distance exceeds the gate is refused and the state is left as it was.
//!
//! Pure: no I/O, no clock; time comes from the callers, in seconds of the local time base.

use nalgebra::{Matrix3, Rotation3, SMatrix, SVector, Vector3};

/// Number of states.
pub const N: usize = 13;
/// East.
pub const E: usize = 0;
/// North.
pub const NO: usize = 1;
/// Up.
pub const U: usize = 2;
/// Heading.
pub const H: usize = 3;
/// Forward speed.
pub const V: usize = 4;
/// Turn rate.
pub const W: usize = 5;
/// Roll.
pub const ROLL: usize = 6;
/// Pitch (nose down positive).
pub const PITCH: usize = 7;
/// Odometry scale error.
pub const S: usize = 8;
/// Receiver offset east.
pub const BE: usize = 9;
/// Receiver offset north.
pub const BN: usize = 10;
/// Compass deviation.
pub const D: usize = 11;
/// Gyro yaw-rate bias.
pub const G: usize = 12;

/// The state vector.
pub type State = SVector<f64, N>;
/// Its covariance.
pub type Cov = SMatrix<f64, N, N>;

/// The process noise the motion model assumes.
#[derive(Debug, Clone, Copy)]
pub struct Noise {
    /// Acceleration, m/s² (1σ).
    pub accel: f64,
    /// Turn acceleration, rad/s² (1σ).
    pub yaw_accel: f64,
    /// Correlation time of the receiver's offset, s.
    pub bias_tau_s: f64,
    /// Correlation distance of the compass's deviation, m.
    pub deviation_length_m: f64,
    /// Random walk of the gyro's bias, rad/s/√s.
    pub gyro_bias_walk: f64,
}

/// Horizontal position random walk: wheel slip sideways, the model's own errors, m/√s.
const POS_WALK: f64 = 0.002;
/// Vertical random walk, m/√s.
const UP_WALK: f64 = 0.05;
/// Heading random walk beside the turn rate, rad/√s.
const HEADING_WALK: f64 = 0.0001;
/// Roll and pitch random walk, rad/√s.
const TILT_WALK: f64 = 0.005;
/// Odometry scale random walk, 1/√s.
const SCALE_WALK: f64 = 1e-4;

/// The outcome of one measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Update {
    /// Taken; its Mahalanobis distance.
    Taken(f64),
    /// Refused by the gate; its Mahalanobis distance.
    Gated(f64),
    /// The innovation covariance was not invertible (a degenerate measurement).
    Degenerate,
}

/// The filter.
#[derive(Debug, Clone)]
pub struct Filter {
    /// The state.
    pub x: State,
    /// Its covariance.
    pub p: Cov,
    /// The time the state is for, s.
    pub t_s: f64,
    noise: Noise,
    /// Stationary variance of the receiver's offset per axis, m².
    pub bias_var: f64,
    /// Stationary variance of the compass's deviation where the robot is now, rad²: what
    /// the steel around may turn it by (0 in the open, where it is taken as calibrated).
    pub deviation_var: f64,
}

impl Filter {
    /// A filter at `(e, n, u)` with position variances `var_en`, `var_u`, at time `t_s`;
    /// heading unknown until measured.
    pub fn new(
        t_s: f64,
        enu: [f64; 3],
        var_en: f64,
        var_u: f64,
        noise: Noise,
        bias_var: f64,
        gyro_bias_var: f64,
    ) -> Self {
        let mut x = State::zeros();
        x[E] = enu[0];
        x[NO] = enu[1];
        x[U] = enu[2];
        let mut p = Cov::zeros();
        // The receiver's error is split between the position and its offset.
        p[(E, E)] = var_en;
        p[(NO, NO)] = var_en;
        p[(U, U)] = var_u;
        p[(H, H)] = std::f64::consts::PI.powi(2);
        p[(V, V)] = 1.0;
        p[(W, W)] = 0.1;
        p[(ROLL, ROLL)] = 5f64.to_radians().powi(2);
        p[(PITCH, PITCH)] = 5f64.to_radians().powi(2);
        p[(S, S)] = 0.05f64.powi(2);
        p[(BE, BE)] = bias_var;
        p[(BN, BN)] = bias_var;
        p[(G, G)] = gyro_bias_var;
        // The fix says position + offset: the two start anticorrelated so that their sum is
        // as certain as the fix's white part.
        p[(E, BE)] = -bias_var.min(var_en) * 0.999;
        p[(BE, E)] = p[(E, BE)];
        p[(NO, BN)] = p[(E, BE)];
        p[(BN, NO)] = p[(E, BE)];
        Self {
            x,
            p,
            t_s,
            noise,
            bias_var,
            deviation_var: 0.0,
        }
    }

    /// Moves the state to `t_s` (never back).
    pub fn predict(&mut self, t_s: f64) {
        let dt = t_s - self.t_s;
        if dt <= 0.0 {
            return;
        }
        // Long gaps in small steps, so the first-order model stays good.
        let steps = (dt / 0.1).ceil().max(1.0) as usize;
        let h = dt / steps as f64;
        for _ in 0..steps {
            self.step(h);
        }
        self.t_s = t_s;
    }

    fn step(&mut self, dt: f64) {
        let (heading, v, w) = (self.x[H], self.x[V], self.x[W]);
        let (sin, cos) = heading.sin_cos();
        let decay = (-dt / self.noise.bias_tau_s).exp();
        self.x[E] += v * sin * dt;
        self.x[NO] += v * cos * dt;
        self.x[H] = wrap_pi(heading + w * dt);
        self.x[BE] *= decay;
        self.x[BN] *= decay;
        // The deviation changes with where the robot is, not with time: over distance.
        let fade = (-(v * dt).abs() / self.noise.deviation_length_m).exp();
        self.x[D] *= fade;
        let mut f = Cov::identity();
        f[(E, H)] = v * cos * dt;
        f[(E, V)] = sin * dt;
        f[(NO, H)] = -v * sin * dt;
        f[(NO, V)] = cos * dt;
        f[(H, W)] = dt;
        f[(BE, BE)] = decay;
        f[(BN, BN)] = decay;
        f[(D, D)] = fade;
        let mut q = Cov::zeros();
        q[(E, E)] = POS_WALK.powi(2) * dt;
        q[(NO, NO)] = POS_WALK.powi(2) * dt;
        q[(U, U)] = UP_WALK.powi(2) * dt;
        q[(H, H)] = HEADING_WALK.powi(2) * dt;
        q[(V, V)] = self.noise.accel.powi(2) * dt;
        q[(W, W)] = self.noise.yaw_accel.powi(2) * dt;
        q[(ROLL, ROLL)] = TILT_WALK.powi(2) * dt;
        q[(PITCH, PITCH)] = TILT_WALK.powi(2) * dt;
        q[(S, S)] = SCALE_WALK.powi(2) * dt;
        let bias_q = self.bias_var * (1.0 - decay * decay);
        q[(BE, BE)] = bias_q;
        q[(BN, BN)] = bias_q;
        q[(D, D)] = self.deviation_var * (1.0 - fade * fade);
        q[(G, G)] = self.noise.gyro_bias_walk.powi(2) * dt;
        self.p = f * self.p * f.transpose() + q;
        self.symmetrize();
    }

    fn symmetrize(&mut self) {
        self.p = (self.p + self.p.transpose()) * 0.5;
    }

    /// The innovation of `z` under model `h` (noise `r`), its Jacobian and covariance, with
    /// the components listed in `angles` wrapped.
    fn innovate<const M: usize>(
        &self,
        z: &SVector<f64, M>,
        r: &SMatrix<f64, M, M>,
        angles: &[usize],
        h: &impl Fn(&State) -> SVector<f64, M>,
    ) -> (SVector<f64, M>, SMatrix<f64, M, N>, SMatrix<f64, M, M>) {
        let predicted = h(&self.x);
        let mut jac = SMatrix::<f64, M, N>::zeros();
        for j in 0..N {
            let step = match j {
                H | W | ROLL | PITCH | S | D | G => 1e-6,
                _ => 1e-4,
            };
            let (mut up, mut down) = (self.x, self.x);
            up[j] += step;
            down[j] -= step;
            let mut d = (h(&up) - h(&down)) / (2.0 * step);
            for &a in angles {
                d[a] = wrap_pi(d[a] * 2.0 * step) / (2.0 * step);
            }
            jac.set_column(j, &d);
        }
        let mut innovation = z - predicted;
        for &a in angles {
            innovation[a] = wrap_pi(innovation[a]);
        }
        let s = jac * self.p * jac.transpose() + r;
        (innovation, jac, s)
    }

    /// The innovation of `z` under model `h` (noise `r`; `angles` wrapped) and its
    /// covariance, without taking it.
    pub fn innovation<const M: usize>(
        &self,
        z: &SVector<f64, M>,
        r: &SMatrix<f64, M, M>,
        angles: &[usize],
        h: impl Fn(&State) -> SVector<f64, M>,
    ) -> (SVector<f64, M>, SMatrix<f64, M, M>) {
        let (innovation, _, s) = self.innovate(z, r, angles, &h);
        (innovation, s)
    }

    /// The Mahalanobis distance of `z` from its prediction, without taking it; `None` for a
    /// degenerate measurement.
    pub fn distance<const M: usize>(
        &self,
        z: &SVector<f64, M>,
        r: &SMatrix<f64, M, M>,
        h: impl Fn(&State) -> SVector<f64, M>,
    ) -> Option<f64> {
        let (innovation, _, s) = self.innovate(z, r, &[], &h);
        let d2 = (innovation.transpose() * s.try_inverse()? * innovation)[(0, 0)];
        d2.is_finite().then(|| d2.max(0.0).sqrt())
    }

    /// Updates with measurement `z` of model `h` (noise `r`); `angles` lists the components
    /// that are angles (their innovation is wrapped). Refused beyond `gate` standard
    /// deviations (Mahalanobis); `force` takes it regardless.
    pub fn update<const M: usize>(
        &mut self,
        z: &SVector<f64, M>,
        r: &SMatrix<f64, M, M>,
        angles: &[usize],
        gate: f64,
        force: bool,
        h: impl Fn(&State) -> SVector<f64, M>,
    ) -> Update {
        self.update_holding(z, r, angles, gate, force, &[], h)
    }

    /// [`Filter::update`], the states in `held` only considered (a Schmidt-Kalman update):
    /// their uncertainty counts in the measurement's, and their correlations with the rest
    /// are kept, but the measurement does not move them. For a state this measurement cannot
    /// tell apart from another (the wheels' scale from the speed, when only their product is
    /// measured), where the linearised update would otherwise walk both along what is not
    /// observed, with the noise.
    #[allow(clippy::too_many_arguments)]
    pub fn update_holding<const M: usize>(
        &mut self,
        z: &SVector<f64, M>,
        r: &SMatrix<f64, M, M>,
        angles: &[usize],
        gate: f64,
        force: bool,
        held: &[usize],
        h: impl Fn(&State) -> SVector<f64, M>,
    ) -> Update {
        let (innovation, jac, s) = self.innovate(z, r, angles, &h);
        let Some(s_inv) = s.try_inverse() else {
            return Update::Degenerate;
        };
        let d2 = (innovation.transpose() * s_inv * innovation)[(0, 0)];
        if !d2.is_finite() {
            return Update::Degenerate;
        }
        let distance = d2.max(0.0).sqrt();
        if distance > gate && !force {
            return Update::Gated(distance);
        }
        let mut k: SMatrix<f64, N, M> = self.p * jac.transpose() * s_inv;
        for &i in held {
            k.row_mut(i).fill(0.0);
        }
        self.x += k * innovation;
        self.x[H] = wrap_pi(self.x[H]);
        // Joseph form: stays symmetric and positive, and right for any gain (also one with
        // held rows).
        let i_kh = Cov::identity() - k * jac;
        self.p = i_kh * self.p * i_kh.transpose() + k * r * k.transpose();
        self.symmetrize();
        Update::Taken(distance)
    }

    /// The world-from-body rotation (ENU from x forward, y left, z up).
    pub fn rotation(x: &State) -> Matrix3<f64> {
        // Yaw in ENU: the body's x from east, anticlockwise.
        let yaw = std::f64::consts::FRAC_PI_2 - x[H];
        Rotation3::from_euler_angles(x[ROLL], x[PITCH], yaw).into_inner()
    }

    /// The body origin, ENU.
    pub fn position(x: &State) -> Vector3<f64> {
        Vector3::new(x[E], x[NO], x[U])
    }
}

/// `a` wrapped to (−π, π].
pub fn wrap_pi(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut w = a % two_pi;
    if w > std::f64::consts::PI {
        w -= two_pi;
    } else if w <= -std::f64::consts::PI {
        w += two_pi;
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;

    fn noise() -> Noise {
        Noise {
            accel: 0.5,
            yaw_accel: 0.5,
            bias_tau_s: 60.0,
            deviation_length_m: 10.0,
            gyro_bias_walk: 1e-4,
        }
    }

    #[test]
    fn a_straight_run_moves_along_the_heading() {
        let mut f = Filter::new(0.0, [0.0, 0.0, 0.0], 1.0, 4.0, noise(), 1.0, 0.0);
        f.x[H] = 90f64.to_radians();
        f.x[V] = 2.0;
        f.predict(10.0);
        assert!((f.x[E] - 20.0).abs() < 1e-9, "{}", f.x[E]);
        assert!(f.x[NO].abs() < 1e-9);
        // Uncertainty grows with time.
        assert!(f.p[(E, E)] > 1.0 && f.p[(NO, NO)] > 1.0);
    }

    #[test]
    fn a_measurement_pulls_the_state_and_the_gate_refuses_an_outlier() {
        let mut f = Filter::new(0.0, [0.0, 0.0, 0.0], 1.0, 4.0, noise(), 0.0, 0.0);
        let r = SMatrix::<f64, 2, 2>::from_diagonal(&SVector::from([0.01, 0.01]));
        let h = |x: &State| SVector::<f64, 2>::new(x[E], x[NO]);
        let z = SVector::<f64, 2>::new(0.5, -0.5);
        assert!(matches!(
            f.update(&z, &r, &[], 5.0, false, h),
            Update::Taken(_)
        ));
        assert!((f.x[E] - 0.495).abs() < 0.01, "{}", f.x[E]);
        assert!(f.p[(E, E)] < 0.011);
        let far = SVector::<f64, 2>::new(30.0, 0.0);
        let before = f.x;
        assert!(matches!(f.update(&far, &r, &[], 5.0, false, h), Update::Gated(d) if d > 100.0));
        assert_eq!(f.x, before);
    }

    #[test]
    fn angles_wrap_in_the_innovation() {
        let mut f = Filter::new(0.0, [0.0, 0.0, 0.0], 1.0, 4.0, noise(), 0.0, 0.0);
        f.x[H] = 179f64.to_radians();
        f.p[(H, H)] = 0.1;
        let r = SMatrix::<f64, 1, 1>::new(0.1);
        let z = SVector::<f64, 1>::new((-179f64).to_radians());
        assert!(matches!(
            f.update(
                &z,
                &r,
                &[0],
                5.0,
                false,
                |x: &State| SVector::<f64, 1>::new(x[H])
            ),
            Update::Taken(_)
        ));
        // Moved across ±180°, not the long way round.
        assert!(
            f.x[H].abs() > 179f64.to_radians(),
            "{}",
            f.x[H].to_degrees()
        );
    }
}
