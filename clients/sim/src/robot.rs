//! The simulated robot: a differential drive that follows `guidance` as a motor controller
//! would, the wheel odometry its encoders give, and what an IMU on it measures.
//!
//! - **Command.** A driving command (`forward`, `left`, `right`, `avoid_*`) asks for its
//!   `speed_mps` and `turn_rate_dps` (positive = right); every other command, and guidance
//!   older than [`COMMAND_TIMEOUT_S`] (the controller's watchdog: a silent daemon must not
//!   leave the robot driving), asks for a standstill.
//! - **Limits.** The speed changes by at most `max_accel_mps2`, the turn rate by at most
//!   [`TURN_ACCEL_PER_S`] × `max_turn_rate_dps` per second, and both wheels stay within
//!   `max_speed_mps`: a turn asked for at full speed slows the robot rather than widens.
//! - **Odometry.** Each wheel's travel is the true travel times `1 + scale error` (a per-wheel
//!   error drawn once: tyres differ) plus slip noise growing with the square root of the
//!   distance rolled, plus a slow yaw drift that shows as a steady difference between the
//!   wheels. The published rates are over the last odometry interval.
//! - **IMU.** Each gyro reads the true turn rate about its axis over the last interval (REP 103:
//!   x forward, y left, z up, anticlockwise positive, so a right turn reads a negative z), plus
//!   its bias and white noise per sample. The bias is drawn once per axis at turn-on and walks
//!   by `gyro_bias_walk_dps` per √s. The ground is flat: the true x and y rates are 0. The
//!   accelerometers give the true specific force, without noise: the change of speed over the
//!   interval forward, the centripetal acceleration sideways, gravity up.
//!
//! Pure: time comes from the caller; randomness from a seeded generator.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use umbra_msg::{guidance_command as cmd, Guidance, Imu, Odometry};

/// Guidance older than this is no command: the robot stops, s.
pub const COMMAND_TIMEOUT_S: f64 = 0.5;
/// The turn rate's largest change per second, as a multiple of `max_turn_rate_dps`.
pub const TURN_ACCEL_PER_S: f64 = 4.0;

/// What the robot can do, from the scenario.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotParams {
    /// Fastest either wheel turns, m/s.
    pub max_speed_mps: f64,
    /// Largest change of speed, m/s².
    pub max_accel_mps2: f64,
    /// Fastest turn, deg/s.
    pub max_turn_rate_dps: f64,
    /// Distance between the wheels, m.
    pub track_width_m: f64,
}

/// The odometry's errors, from the scenario.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdometryParams {
    /// 1-sigma of each wheel's scale error, a fraction.
    pub scale_error: f64,
    /// 1-sigma slip per square root of metre rolled, a fraction (m per √m).
    pub slip_sigma: f64,
    /// Steady yaw drift the wheels show, deg/s.
    pub yaw_drift_dps: f64,
}

/// The IMU's gyro errors, from the scenario.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuParams {
    /// White noise of each turn rate, degrees/s per sample (1 sigma).
    pub gyro_noise_dps: f64,
    /// 1 sigma of each gyro's turn-on bias, degrees/s.
    pub gyro_bias_dps: f64,
    /// Random walk of each gyro's bias, degrees/s per √s.
    pub gyro_bias_walk_dps: f64,
}

/// Standard gravity, m/s²: what the accelerometers of a robot on level ground feel upwards.
pub const GRAVITY_MPS2: f64 = 9.80665;

/// The robot's true state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    /// East of the datum, m.
    pub e: f64,
    /// North of the datum, m.
    pub n: f64,
    /// Degrees true, [0, 360).
    pub heading_deg: f64,
    /// Forward speed, m/s.
    pub speed_mps: f64,
    /// Turn rate, deg/s, positive = right.
    pub turn_rate_dps: f64,
}

/// The command the robot follows: the last guidance and when it came (sim seconds).
#[derive(Debug, Clone, Copy)]
pub struct Command {
    /// The guidance sample.
    pub guidance: Guidance,
    /// When it was received, sim seconds.
    pub at_s: f64,
}

/// Whether a motor controller drives on `command` (else it stops).
pub fn drives(command: u8) -> bool {
    matches!(
        command,
        cmd::FORWARD | cmd::LEFT | cmd::RIGHT | cmd::AVOID_LEFT | cmd::AVOID_RIGHT
    )
}

/// The differential-drive robot.
#[derive(Debug, Clone)]
pub struct Robot {
    params: RobotParams,
    state: State,
    /// True travel of each wheel since the start, m.
    wheels_m: [f64; 2],
}

impl Robot {
    /// A robot at rest at `(e, n)` facing `heading_deg`.
    pub fn new(params: RobotParams, e: f64, n: f64, heading_deg: f64) -> Self {
        Self {
            params,
            state: State {
                e,
                n,
                heading_deg: heading_deg.rem_euclid(360.0),
                speed_mps: 0.0,
                turn_rate_dps: 0.0,
            },
            wheels_m: [0.0; 2],
        }
    }

    /// The true state.
    pub fn state(&self) -> State {
        self.state
    }

    /// The true travel of the left and right wheel since the start, m.
    pub fn wheels_m(&self) -> [f64; 2] {
        self.wheels_m
    }

    /// The speed and turn rate `command` asks for at `now_s`, within the robot's limits.
    fn target(&self, command: Option<&Command>, now_s: f64) -> (f64, f64) {
        let Some(c) = command.filter(|c| now_s - c.at_s <= COMMAND_TIMEOUT_S) else {
            return (0.0, 0.0);
        };
        let g = &c.guidance;
        if !drives(g.command) || !g.speed_mps.is_finite() || !g.turn_rate_dps.is_finite() {
            return (0.0, 0.0);
        }
        let p = &self.params;
        let rate = g
            .turn_rate_dps
            .clamp(-p.max_turn_rate_dps, p.max_turn_rate_dps);
        // The outer wheel must stay within the top speed: slow down for the turn.
        let wheel_extra = rate.abs().to_radians() * p.track_width_m / 2.0;
        let speed = g
            .speed_mps
            .clamp(0.0, (p.max_speed_mps - wheel_extra).max(0.0));
        (speed, rate)
    }

    /// One step of `dt_s` ending at `now_s` under `command`.
    pub fn step(&mut self, command: Option<&Command>, now_s: f64, dt_s: f64) {
        let (speed, rate) = self.target(command, now_s);
        let p = self.params;
        let s = &mut self.state;
        let dv = (speed - s.speed_mps).clamp(-p.max_accel_mps2 * dt_s, p.max_accel_mps2 * dt_s);
        let max_dw = TURN_ACCEL_PER_S * p.max_turn_rate_dps * dt_s;
        let dw = (rate - s.turn_rate_dps).clamp(-max_dw, max_dw);
        let (v0, w0) = (s.speed_mps, s.turn_rate_dps);
        s.speed_mps += dv;
        s.turn_rate_dps += dw;
        // Midpoint: the mean speed along the mean heading of the step.
        let v = 0.5 * (v0 + s.speed_mps);
        let w = 0.5 * (w0 + s.turn_rate_dps);
        let mid = (s.heading_deg + w * dt_s / 2.0).to_radians();
        s.e += v * dt_s * mid.sin();
        s.n += v * dt_s * mid.cos();
        s.heading_deg = (s.heading_deg + w * dt_s).rem_euclid(360.0);
        // A right turn (w > 0) rolls the left wheel further.
        let half = w.to_radians() * p.track_width_m / 2.0 * dt_s;
        self.wheels_m[0] += v * dt_s + half;
        self.wheels_m[1] += v * dt_s - half;
    }
}

/// The wheel encoders: true travel in, odometry with its errors out.
#[derive(Debug, Clone)]
pub struct Encoders {
    params: OdometryParams,
    track_width_m: f64,
    rng: ChaCha8Rng,
    scale: [f64; 2],
    /// Measured travel since the start, m.
    measured_m: [f64; 2],
    /// True travel at the last reading, m.
    last_true_m: [f64; 2],
    /// Measured travel and time at the last reading.
    last: Option<([f64; 2], f64)>,
}

impl Encoders {
    /// Encoders with their errors drawn from `seed`.
    pub fn new(params: OdometryParams, track_width_m: f64, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let scale = match Normal::new(0.0, params.scale_error.max(0.0)) {
            Ok(d) => [1.0 + d.sample(&mut rng), 1.0 + d.sample(&mut rng)],
            Err(_) => [1.0, 1.0],
        };
        Self {
            params,
            track_width_m,
            rng,
            scale,
            measured_m: [0.0; 2],
            last_true_m: [0.0; 2],
            last: None,
        }
    }

    /// The per-wheel scale factors drawn at the start.
    pub fn scale(&self) -> [f64; 2] {
        self.scale
    }

    /// A reading at `now_s` of wheels that have truly rolled `wheels_m` since the start.
    pub fn read(&mut self, wheels_m: [f64; 2], now_s: f64) -> Odometry {
        let drift_m = match &self.last {
            Some((_, t)) => {
                self.params.yaw_drift_dps.to_radians() * self.track_width_m / 2.0 * (now_s - t)
            }
            None => 0.0,
        };
        for (i, sign) in [(0, 1.0), (1, -1.0)] {
            let rolled = wheels_m[i] - self.last_true_m[i];
            let slip = gaussian(&mut self.rng, self.params.slip_sigma * rolled.abs().sqrt());
            self.measured_m[i] += rolled * self.scale[i] + slip + sign * drift_m;
        }
        self.last_true_m = wheels_m;
        let mut odometry = Odometry {
            left_m: self.measured_m[0],
            right_m: self.measured_m[1],
            track_width_m: self.track_width_m,
            ..Odometry::default()
        };
        if let Some((before, t)) = self.last {
            let dt = now_s - t;
            if dt > 0.0 {
                let dl = self.measured_m[0] - before[0];
                let dr = self.measured_m[1] - before[1];
                odometry.speed_mps = (dl + dr) / 2.0 / dt;
                odometry.yaw_rate_dps = ((dl - dr) / self.track_width_m / dt).to_degrees();
            }
        }
        self.last = Some((self.measured_m, now_s));
        odometry
    }
}

/// The inertial unit: the true motion in, turn rates with their errors and the specific
/// force out.
#[derive(Debug, Clone)]
pub struct InertialUnit {
    params: ImuParams,
    rng: ChaCha8Rng,
    /// Each gyro's bias now, degrees/s (x, y, z).
    bias_dps: [f64; 3],
    /// The heading and speed at the last reading, and its time.
    last: Option<(f64, f64, f64)>,
}

impl InertialUnit {
    /// An IMU with its turn-on biases drawn from `seed`.
    pub fn new(params: ImuParams, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let bias_dps = [(); 3].map(|_| gaussian(&mut rng, params.gyro_bias_dps));
        Self {
            params,
            rng,
            bias_dps,
            last: None,
        }
    }

    /// Each gyro's bias now, degrees/s, about x, y and z.
    pub fn bias_dps(&self) -> [f64; 3] {
        self.bias_dps
    }

    /// A reading at `now_s` of a robot in `state`: the rates and the forward acceleration over
    /// the interval since the last reading (at the first, the turn rate at the instant and
    /// none).
    pub fn read(&mut self, state: &State, now_s: f64) -> Imu {
        let (rate_z_dps, accel_x_mps2) = match self.last {
            Some((heading_deg, speed_mps, t)) if now_s > t => {
                let dt = now_s - t;
                // Clockwise from north is clockwise about up: the change of heading, negated.
                let turned_deg =
                    (state.heading_deg - heading_deg + 540.0).rem_euclid(360.0) - 180.0;
                (-turned_deg / dt, (state.speed_mps - speed_mps) / dt)
            }
            _ => (-state.turn_rate_dps, 0.0),
        };
        let walk = match self.last {
            Some((_, _, t)) => self.params.gyro_bias_walk_dps * (now_s - t).max(0.0).sqrt(),
            None => 0.0,
        };
        self.last = Some((state.heading_deg, state.speed_mps, now_s));
        let noise = self.params.gyro_noise_dps;
        let truth = [0.0, 0.0, rate_z_dps];
        let mut rates = [0.0; 3];
        for (axis, rate) in rates.iter_mut().enumerate() {
            self.bias_dps[axis] += gaussian(&mut self.rng, walk);
            *rate = truth[axis] + self.bias_dps[axis] + gaussian(&mut self.rng, noise);
        }
        Imu {
            rate_x_dps: rates[0],
            rate_y_dps: rates[1],
            rate_z_dps: rates[2],
            accel_x_mps2,
            // Towards the centre of the turn: left (+y) in a left (positive) turn.
            accel_y_mps2: state.speed_mps * (-state.turn_rate_dps).to_radians(),
            accel_z_mps2: GRAVITY_MPS2,
            ..Imu::default()
        }
    }
}

/// A draw of zero-mean white noise of `sigma` (0 or less: none, and nothing drawn).
fn gaussian(rng: &mut ChaCha8Rng, sigma: f64) -> f64 {
    match Normal::new(0.0, sigma) {
        Ok(d) if sigma > 0.0 => d.sample(rng),
        _ => 0.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> RobotParams {
        RobotParams {
            max_speed_mps: 1.5,
            max_accel_mps2: 1.0,
            max_turn_rate_dps: 60.0,
            track_width_m: 0.5,
        }
    }

    fn command(command: u8, speed: f64, rate: f64, at_s: f64) -> Command {
        Command {
            guidance: Guidance {
                command,
                speed_mps: speed,
                turn_rate_dps: rate,
                ..Guidance::default()
            },
            at_s,
        }
    }

    /// Steps the robot for `seconds` at 10 ms with a command renewed every step.
    fn drive(robot: &mut Robot, c: (u8, f64, f64), from_s: f64, seconds: f64) -> f64 {
        let dt = 0.01;
        let steps = (seconds / dt).round() as usize;
        let mut t = from_s;
        for _ in 0..steps {
            t += dt;
            robot.step(Some(&command(c.0, c.1, c.2, t)), t, dt);
        }
        t
    }

    #[test]
    fn accelerates_within_the_limit_and_drives_along_its_heading() {
        let mut r = Robot::new(params(), 0.0, 0.0, 90.0);
        drive(&mut r, (cmd::FORWARD, 1.0, 0.0), 0.0, 0.5);
        assert!((r.state().speed_mps - 0.5).abs() < 1e-9);
        drive(&mut r, (cmd::FORWARD, 1.0, 0.0), 0.5, 2.5);
        let s = r.state();
        assert!((s.speed_mps - 1.0).abs() < 1e-9);
        // 0.5 m accelerating to 1 m/s, then 2 m at 1 m/s: 2.5 m east.
        assert!((s.e - 2.5).abs() < 1e-9 && s.n.abs() < 1e-9, "{s:?}");
        assert_eq!(r.wheels_m()[0], r.wheels_m()[1]);
    }

    #[test]
    fn a_right_turn_is_clockwise_and_the_left_wheel_rolls_further() {
        let mut r = Robot::new(params(), 0.0, 0.0, 0.0);
        // Turn on the spot at 45 deg/s for 2 s after the 0.1875 s ramp to that rate.
        drive(&mut r, (cmd::RIGHT, 0.0, 45.0), 0.0, 2.0);
        let s = r.state();
        assert!((s.turn_rate_dps - 45.0).abs() < 1e-9);
        // The ramp's kink falls inside a 10 ms step: within 0.01 degrees of the continuous
        // figure.
        let expected = 45.0 * 2.0 - 45.0 * (45.0 / 240.0) / 2.0;
        assert!((s.heading_deg - expected).abs() < 0.01, "{}", s.heading_deg);
        assert!(s.e.abs() < 1e-12 && s.n.abs() < 1e-12);
        let [l, rr] = r.wheels_m();
        assert!((l + rr).abs() < 1e-12 && l > 0.0);
        assert!((l - s.heading_deg.to_radians() * 0.25).abs() < 1e-9);
    }

    #[test]
    fn a_circle_closes_on_itself() {
        let mut r = Robot::new(params(), 0.0, 0.0, 0.0);
        // 1 m/s at 36 deg/s: a circle of radius 1/0.628 m every 10 s, after reaching it.
        let t = drive(&mut r, (cmd::RIGHT, 1.0, 36.0), 0.0, 5.0);
        let a = r.state();
        drive(&mut r, (cmd::RIGHT, 1.0, 36.0), t, 10.0);
        let b = r.state();
        assert!(((a.e - b.e).hypot(a.n - b.n)) < 1e-6, "{a:?} {b:?}");
        assert!((a.heading_deg - b.heading_deg).abs() < 1e-6);
    }

    #[test]
    fn stops_on_stop_commands_and_on_stale_guidance() {
        let mut r = Robot::new(params(), 0.0, 0.0, 0.0);
        drive(&mut r, (cmd::FORWARD, 1.0, 0.0), 0.0, 2.0);
        drive(&mut r, (cmd::STOP, 1.0, 30.0), 2.0, 1.5);
        assert_eq!(r.state().speed_mps, 0.0);
        assert_eq!(r.state().turn_rate_dps, 0.0);
        // A driving command that stops coming: the watchdog stops the robot.
        let mut r = Robot::new(params(), 0.0, 0.0, 0.0);
        let c = command(cmd::FORWARD, 1.0, 0.0, 0.0);
        let mut t = 0.0;
        while t < 2.0 {
            t += 0.01;
            r.step(Some(&c), t, 0.01);
        }
        // Accelerated for 0.5 s (to 0.5 m/s), then braked from 0.5 s on.
        assert_eq!(r.state().speed_mps, 0.0);
        assert!((r.state().n - 0.25).abs() < 0.02, "{:?}", r.state());
    }

    #[test]
    fn a_turn_at_full_speed_slows_the_robot() {
        let mut r = Robot::new(params(), 0.0, 0.0, 0.0);
        drive(&mut r, (cmd::RIGHT, 5.0, 60.0), 0.0, 3.0);
        let s = r.state();
        let outer = s.speed_mps + s.turn_rate_dps.to_radians() * 0.25;
        assert!((outer - 1.5).abs() < 1e-9, "outer wheel at {outer}");
    }

    #[test]
    fn odometry_has_the_drawn_scale_slip_and_drift() {
        let p = OdometryParams {
            scale_error: 0.01,
            slip_sigma: 0.0,
            yaw_drift_dps: 0.0,
        };
        let mut enc = Encoders::new(p, 0.5, 7);
        let [kl, kr] = enc.scale();
        assert!(kl != 1.0 && kr != 1.0 && kl != kr);
        enc.read([0.0, 0.0], 0.0);
        let o = enc.read([10.0, 10.0], 10.0);
        assert!((o.left_m - 10.0 * kl).abs() < 1e-12);
        assert!((o.right_m - 10.0 * kr).abs() < 1e-12);
        assert!((o.speed_mps - 5.0 * (kl + kr) / 10.0 * 1.0).abs() < 1e-12);
        // Drift alone: 0.05 deg/s for 100 s of standing still reads as 5 degrees of turn.
        let p = OdometryParams {
            scale_error: 0.0,
            slip_sigma: 0.0,
            yaw_drift_dps: 0.05,
        };
        let mut enc = Encoders::new(p, 0.5, 7);
        enc.read([0.0, 0.0], 0.0);
        let o = enc.read([0.0, 0.0], 100.0);
        let turned = ((o.left_m - o.right_m) / 0.5).to_degrees();
        assert!((turned - 5.0).abs() < 1e-9, "{turned}");
        assert!((o.yaw_rate_dps - 0.05).abs() < 1e-12);
        // Slip: the same seed gives the same readings, another seed others.
        let p = OdometryParams {
            scale_error: 0.0,
            slip_sigma: 0.02,
            yaw_drift_dps: 0.0,
        };
        let run = |seed| {
            let mut enc = Encoders::new(p, 0.5, seed);
            (1..=100)
                .map(|i| enc.read([i as f64, i as f64], i as f64).left_m)
                .last()
                .unwrap()
        };
        assert_eq!(run(3), run(3));
        assert_ne!(run(3), run(4));
        // 100 m in 1 m steps: slip sigma 0.02 × √1 per step, 0.2 m after 100 steps.
        let spread: f64 = (0..200).map(|s| (run(s) - 100.0).powi(2)).sum::<f64>() / 200.0;
        assert!((spread.sqrt() - 0.2).abs() < 0.04, "{}", spread.sqrt());
    }

    fn imu(noise: f64, bias: f64, walk: f64) -> ImuParams {
        ImuParams {
            gyro_noise_dps: noise,
            gyro_bias_dps: bias,
            gyro_bias_walk_dps: walk,
        }
    }

    fn at_rest(heading_deg: f64) -> State {
        State {
            e: 0.0,
            n: 0.0,
            heading_deg,
            speed_mps: 0.0,
            turn_rate_dps: 0.0,
        }
    }

    /// Mean and standard deviation.
    fn stats(v: &[f64]) -> (f64, f64) {
        let n = v.len() as f64;
        let mean = v.iter().sum::<f64>() / n;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
        (mean, var.sqrt())
    }

    #[test]
    fn a_right_turn_reads_a_negative_yaw_rate_and_a_pull_to_the_right() {
        let mut r = Robot::new(params(), 0.0, 0.0, 350.0);
        let mut unit = InertialUnit::new(imu(0.0, 0.0, 0.0), 5);
        // 1 m/s turning right at 30°/s, across north (350° -> 10° and on), read at 50 Hz.
        let mut t = drive(&mut r, (cmd::RIGHT, 1.0, 30.0), 0.0, 2.0);
        unit.read(&r.state(), t);
        for _ in 0..25 {
            t = drive(&mut r, (cmd::RIGHT, 1.0, 30.0), t, 0.02);
            let i = unit.read(&r.state(), t);
            assert!((i.rate_z_dps + 30.0).abs() < 1e-6, "{}", i.rate_z_dps);
            assert_eq!((i.rate_x_dps, i.rate_y_dps), (0.0, 0.0));
            // v·ω towards the centre, on the right: -y.
            let centripetal = 1.0 * 30f64.to_radians();
            assert!(
                (i.accel_y_mps2 + centripetal).abs() < 1e-9,
                "{}",
                i.accel_y_mps2
            );
            assert!(i.accel_x_mps2.abs() < 1e-9);
            assert_eq!(i.accel_z_mps2, GRAVITY_MPS2);
        }
        // A left turn the other way.
        let mut r = Robot::new(params(), 0.0, 0.0, 10.0);
        let mut unit = InertialUnit::new(imu(0.0, 0.0, 0.0), 5);
        let t = drive(&mut r, (cmd::LEFT, 0.0, -20.0), 0.0, 2.0);
        unit.read(&r.state(), t);
        let t = drive(&mut r, (cmd::LEFT, 0.0, -20.0), t, 0.1);
        assert!((unit.read(&r.state(), t).rate_z_dps - 20.0).abs() < 1e-6);
    }

    #[test]
    fn the_forward_acceleration_is_the_change_of_speed_over_the_interval() {
        let mut r = Robot::new(params(), 0.0, 0.0, 0.0);
        let mut unit = InertialUnit::new(imu(0.0, 0.0, 0.0), 5);
        let first = unit.read(&r.state(), 0.0);
        assert_eq!((first.accel_x_mps2, first.rate_z_dps), (0.0, 0.0));
        // The limit is 1 m/s².
        drive(&mut r, (cmd::FORWARD, 1.0, 0.0), 0.0, 0.5);
        let i = unit.read(&r.state(), 0.5);
        assert!((i.accel_x_mps2 - 1.0).abs() < 1e-9, "{}", i.accel_x_mps2);
    }

    #[test]
    fn gyro_biases_noise_and_walk_have_their_sigmas() {
        // Turn-on biases over 2000 seeds: zero mean, σ 0.2°/s on each axis.
        let biases: Vec<[f64; 3]> = (0..2000)
            .map(|seed| InertialUnit::new(imu(0.1, 0.2, 0.0), seed).bias_dps())
            .collect();
        for axis in 0..3 {
            let (mean, sigma) = stats(&biases.iter().map(|b| b[axis]).collect::<Vec<_>>());
            assert!(mean.abs() < 0.015, "axis {axis}: mean {mean}");
            assert!((sigma - 0.2).abs() < 0.015, "axis {axis}: σ {sigma}");
        }
        // One IMU at rest, 5000 samples at 50 Hz: each axis its bias plus white noise of σ 0.1.
        let mut unit = InertialUnit::new(imu(0.1, 0.2, 0.0), 11);
        let bias = unit.bias_dps();
        let samples: Vec<Imu> = (0..5000)
            .map(|k| unit.read(&at_rest(123.0), k as f64 * 0.02))
            .collect();
        let axes = [
            samples.iter().map(|i| i.rate_x_dps).collect::<Vec<_>>(),
            samples.iter().map(|i| i.rate_y_dps).collect(),
            samples.iter().map(|i| i.rate_z_dps).collect(),
        ];
        for (axis, rates) in axes.iter().enumerate() {
            let (mean, sigma) = stats(rates);
            assert!(
                (mean - bias[axis]).abs() < 0.006,
                "axis {axis}: {mean} vs {}",
                bias[axis]
            );
            assert!((sigma - 0.1).abs() < 0.005, "axis {axis}: σ {sigma}");
        }
        // The walk: after 100 s the bias has moved by 0.002 × √100 = 0.02°/s (σ, over seeds).
        let moved: Vec<f64> = (0..500)
            .map(|seed| {
                let mut unit = InertialUnit::new(imu(0.0, 0.2, 0.002), seed);
                let before = unit.bias_dps()[2];
                for k in 0..=100 {
                    unit.read(&at_rest(0.0), k as f64);
                }
                unit.bias_dps()[2] - before
            })
            .collect();
        let (mean, sigma) = stats(&moved);
        assert!(mean.abs() < 0.003, "{mean}");
        assert!((sigma - 0.02).abs() < 0.002, "{sigma}");
    }

    #[test]
    fn an_imu_reads_the_same_for_a_seed_and_otherwise_for_another() {
        let run = |seed| {
            let mut unit = InertialUnit::new(imu(0.1, 0.2, 0.002), seed);
            (0..50)
                .map(|k| unit.read(&at_rest(0.0), k as f64 * 0.02).rate_z_dps)
                .collect::<Vec<_>>()
        };
        assert_eq!(run(3), run(3));
        assert_ne!(run(3), run(4));
    }
}
