//! Obstacle avoidance from the sonar array's picture ([`ObstacleState`]).
//!
//! - Inside the stop distance (any sector at `stop`): stop. An obstacle that stays there
//!   longer than `obstacle_wait_s` (a parked vehicle, a wall the robot met head-on) is turned
//!   away from on the spot, to the side avoidance would take, until the way ahead opens; a
//!   person who steps in front and walks on is waited for.
//! - Inside the caution distance (any sector at `caution`): turn away from the nearer side;
//!   when both sides are equally near (or only the centre sees something), turn toward the
//!   side the waypoint is on. The side is kept until the avoidance ends, and kept again if an
//!   obstacle comes back soon after, so a symmetric obstacle never makes the robot swing
//!   left and right.
//! - Once nothing is inside the caution distance, hold the turned course until the path ahead
//!   has stayed clear for `avoid_clear_m` driven; then re-plan the leg from where the robot
//!   is to the active waypoint (the paper's "adjust the destination from its current
//!   location").
//! - The speed falls with the nearest range ([`speed_limit`]): from cruise to the avoidance
//!   speed at the caution distance, braking at `obstacle_decel_mps2`, then in proportion to
//!   zero at the stop distance, so the robot turns away at walking pace and, near the stop
//!   distance, on the spot: turning away from what it sees never carries it inside.
//! - A blind sector, or no picture younger than `max_obstacle_age_s`, is never clear: it is
//!   reported as blind, and guidance stops or slows as configured. A sensor that is not usable
//!   while its sector still sees through others is "degraded".
//!
//! Pure: time and position come from the caller.

use umbra_msg::{obstacle_flags, obstacle_level, ObstacleState};

use crate::geo::{bearing_distance, Geodetic};

/// Ranges closer than this to each other count as equally near, m.
const SIDE_TIE_M: f64 = 0.1;

/// A side to turn to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// Turn left.
    Left,
    /// Turn right.
    Right,
}

/// What guidance needs of one obstacle picture.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObstacleView {
    /// Some sector is at `stop`.
    pub stop: bool,
    /// Some sector is at `caution` (or `stop`).
    pub caution: bool,
    /// Nearest range left, centre and right, m; infinite when the sector sees nothing.
    pub left_m: f64,
    /// Centre.
    pub centre_m: f64,
    /// Right.
    pub right_m: f64,
    /// Some sector is blind, or the picture is too old (or there is none).
    pub blind: bool,
    /// Some sensor is not usable.
    pub degraded: bool,
    /// The picture's stop distance, m (NaN when blind).
    pub stop_m: f64,
    /// The picture's caution distance, m (NaN when blind).
    pub caution_m: f64,
}

impl ObstacleView {
    /// A view that sees nothing: no picture yet, or one too old.
    pub fn blind() -> Self {
        Self {
            stop: false,
            caution: false,
            left_m: f64::INFINITY,
            centre_m: f64::INFINITY,
            right_m: f64::INFINITY,
            blind: true,
            degraded: true,
            stop_m: f64::NAN,
            caution_m: f64::NAN,
        }
    }

    /// The view of `state`, seen at `now_ns`; blind when the picture is older than
    /// `max_age_ns`.
    pub fn of(state: &ObstacleState, now_ns: u64, max_age_ns: u64) -> Self {
        if now_ns.saturating_sub(state.header.mono_ns) > max_age_ns {
            return Self::blind();
        }
        let range = |i: usize| {
            let r = state.sectors[i].nearest_m;
            if r.is_finite() {
                r
            } else {
                f64::INFINITY
            }
        };
        let level = |l: u8| state.sectors.iter().any(|s| s.level >= l);
        Self {
            stop: level(obstacle_level::STOP),
            caution: level(obstacle_level::CAUTION),
            left_m: range(0),
            centre_m: range(1),
            right_m: range(2),
            blind: state.flags & obstacle_flags::BLIND != 0
                || state.sectors.iter().any(|s| s.blind != 0),
            degraded: state.flags & obstacle_flags::DEGRADED != 0,
            stop_m: state.stop_m,
            caution_m: state.caution_m,
        }
    }

    /// The nearest range any sector sees, m; infinite when none sees anything.
    pub fn nearest_m(&self) -> f64 {
        self.left_m.min(self.centre_m).min(self.right_m)
    }

    /// The side to turn away to: away from the nearer side; toward `tie` when both are
    /// equally near.
    fn away_side(&self, tie: Side) -> Side {
        let (l, r) = (self.left_m, self.right_m);
        if l.is_infinite() && r.is_infinite() || (l - r).abs() < SIDE_TIE_M {
            tie
        } else if l < r {
            Side::Right
        } else {
            Side::Left
        }
    }
}

/// The fastest the robot may go with `view`'s nearest obstacle where it is, m/s: the speed
/// from which braking at `decel_mps2` comes down to `avoid_mps` at the caution distance;
/// inside it, `avoid_mps` scaled down to zero at the stop distance. Infinite when nothing is
/// seen (or the view is blind: what to do then is the sonar fallback's).
pub fn speed_limit(view: &ObstacleView, avoid_mps: f64, decel_mps2: f64) -> f64 {
    let d = view.nearest_m();
    let (stop, caution) = (view.stop_m, view.caution_m);
    if !d.is_finite() || !stop.is_finite() || !caution.is_finite() {
        return f64::INFINITY;
    }
    if d >= caution {
        (avoid_mps * avoid_mps + 2.0 * decel_mps2 * (d - caution)).sqrt()
    } else if d <= stop {
        0.0
    } else {
        avoid_mps * (d - stop) / (caution - stop)
    }
}

/// What avoidance asks of guidance at one update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Action {
    /// Nothing to avoid: steer to the waypoint.
    Steer,
    /// Something inside the stop distance.
    Stop,
    /// Something has stayed inside the stop distance for the wait: turn away on the spot.
    Escape(Side),
    /// Turn away to this side.
    Turn(Side),
    /// Hold the turned course (no turn) while the path ahead proves clear.
    Hold(Side),
    /// Avoidance is over: re-plan the leg from here, then steer.
    Replan,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum State {
    Clear,
    Turning(Side),
    Holding { side: Side, from: Geodetic },
}

/// The avoidance state machine.
#[derive(Debug, Clone)]
pub struct Avoidance {
    state: State,
    /// The side of the last avoidance and where it ended, to keep the same side when another
    /// obstacle (or the same one, seen again) comes soon after.
    recent: Option<(Side, Geodetic)>,
    /// Since when something has been inside the stop distance, ns.
    stopped_since_ns: Option<u64>,
}

impl Default for Avoidance {
    fn default() -> Self {
        Self {
            state: State::Clear,
            recent: None,
            stopped_since_ns: None,
        }
    }
}

/// How avoidance is tuned: from `[guidance]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tuning {
    /// The distance the path ahead must stay clear before re-planning, m.
    pub clear_m: f64,
    /// How long an obstacle inside the stop distance is waited for before turning away on the
    /// spot, ns (`u64::MAX`: for good).
    pub wait_ns: u64,
}

impl Avoidance {
    /// One update at `now_ns` with `view` at `position`; `toward` is the side the waypoint is
    /// on (for ties).
    pub fn step(
        &mut self,
        view: &ObstacleView,
        position: Geodetic,
        toward: Side,
        now_ns: u64,
        tuning: Tuning,
    ) -> Action {
        let clear_m = tuning.clear_m;
        if view.stop {
            let since = *self.stopped_since_ns.get_or_insert(now_ns);
            // Stopped, but still avoiding: the side stays chosen for when the way opens.
            let side = match self.state {
                State::Turning(side) | State::Holding { side, .. } => Some(side),
                State::Clear => None,
            };
            if now_ns.saturating_sub(since) >= tuning.wait_ns {
                let side = side
                    .or_else(|| self.recent_side(position, clear_m))
                    .unwrap_or_else(|| view.away_side(toward));
                self.state = State::Turning(side);
                return Action::Escape(side);
            }
            if let Some(side) = side {
                self.state = State::Turning(side);
            }
            return Action::Stop;
        }
        self.stopped_since_ns = None;
        if view.caution {
            let side = match self.state {
                State::Turning(side) | State::Holding { side, .. } => side,
                State::Clear => self
                    .recent_side(position, clear_m)
                    .unwrap_or_else(|| view.away_side(toward)),
            };
            self.state = State::Turning(side);
            return Action::Turn(side);
        }
        match self.state {
            State::Clear => Action::Steer,
            State::Turning(side) => {
                self.state = State::Holding {
                    side,
                    from: position,
                };
                Action::Hold(side)
            }
            State::Holding { side, from } => {
                if bearing_distance(&from, &position).1 >= clear_m {
                    self.state = State::Clear;
                    self.recent = Some((side, position));
                    Action::Replan
                } else {
                    Action::Hold(side)
                }
            }
        }
    }

    /// When a stop that goes on turns into turning away on the spot, ns.
    pub fn escape_due_ns(&self, tuning: Tuning) -> Option<u64> {
        self.stopped_since_ns
            .map(|since| since.saturating_add(tuning.wait_ns))
    }

    /// Whether an avoidance is under way.
    pub fn active(&self) -> bool {
        self.state != State::Clear
    }

    /// Forgets the avoidance (a new route, a skipped waypoint, a resume).
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    /// The side of an avoidance that ended less than a few clear distances (at least 2 m) from
    /// `position`.
    fn recent_side(&self, position: Geodetic, clear_m: f64) -> Option<Side> {
        let (side, at) = self.recent?;
        (bearing_distance(&at, &position).1 < (4.0 * clear_m).max(2.0)).then_some(side)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use umbra_msg::ObstacleSector;

    fn state(left: f64, centre: f64, right: f64, stop_m: f64, caution_m: f64) -> ObstacleState {
        let mut s = ObstacleState::default();
        for (sector, r) in s.sectors.iter_mut().zip([left, centre, right]) {
            *sector = ObstacleSector {
                nearest_m: r,
                level: if r < stop_m {
                    obstacle_level::STOP
                } else if r < caution_m {
                    obstacle_level::CAUTION
                } else {
                    obstacle_level::CLEAR
                },
                sensors_mask: 1,
                usable_mask: 1,
                ..ObstacleSector::default()
            };
        }
        s.header.mono_ns = 1_000;
        s.stop_m = stop_m;
        s.caution_m = caution_m;
        s
    }

    const S: u64 = 1_000_000_000;
    const TUNING: Tuning = Tuning {
        clear_m: 1.5,
        wait_ns: 3 * S,
    };

    fn view(left: f64, centre: f64, right: f64) -> ObstacleView {
        ObstacleView::of(&state(left, centre, right, 0.35, 1.0), 1_000, 1_000_000_000)
    }

    fn at(north_m: f64) -> Geodetic {
        Geodetic {
            lat_deg: 52.0 + north_m / 111_250.0,
            lon_deg: 4.0,
            h_m: 0.0,
        }
    }

    #[test]
    fn views_read_levels_ranges_and_blindness() {
        let v = view(f64::NAN, 0.8, 2.0);
        assert!(v.caution && !v.stop && !v.blind);
        assert_eq!((v.left_m, v.centre_m, v.right_m), (f64::INFINITY, 0.8, 2.0));
        let mut s = state(3.0, 3.0, 3.0, 0.35, 1.0);
        s.sectors[2].blind = 1;
        assert!(ObstacleView::of(&s, 1_000, 10).blind);
        // Too old a picture is blind, whatever it says.
        let s = state(3.0, 3.0, 3.0, 0.35, 1.0);
        assert!(ObstacleView::of(&s, 2_000, 999).blind);
        assert!(!ObstacleView::of(&s, 2_000, 1_000).blind);
    }

    #[test]
    fn turns_away_from_the_nearer_side() {
        let mut a = Avoidance::default();
        assert_eq!(
            a.step(&view(0.6, 0.9, 2.0), at(0.0), Side::Left, 0, TUNING),
            Action::Turn(Side::Right)
        );
        let mut a = Avoidance::default();
        assert_eq!(
            a.step(&view(2.0, 0.9, 0.6), at(0.0), Side::Right, 0, TUNING),
            Action::Turn(Side::Left)
        );
    }

    #[test]
    fn ties_turn_toward_the_waypoint_and_the_side_is_kept() {
        let mut a = Avoidance::default();
        assert_eq!(
            a.step(
                &view(f64::NAN, 0.8, f64::NAN),
                at(0.0),
                Side::Right,
                0,
                TUNING
            ),
            Action::Turn(Side::Right)
        );
        // The picture now says the right is nearer: the side does not flip.
        assert_eq!(
            a.step(&view(2.0, 0.8, 0.7), at(0.1), Side::Left, 0, TUNING),
            Action::Turn(Side::Right)
        );
    }

    #[test]
    fn holds_until_clear_for_the_distance_then_replans() {
        let mut a = Avoidance::default();
        a.step(&view(0.6, 0.9, 2.0), at(0.0), Side::Left, 0, TUNING);
        let clear = view(3.0, 3.0, 3.0);
        assert_eq!(
            a.step(&clear, at(0.2), Side::Left, 0, TUNING),
            Action::Hold(Side::Right)
        );
        assert_eq!(
            a.step(&clear, at(1.0), Side::Left, 0, TUNING),
            Action::Hold(Side::Right)
        );
        // Something again while holding: back to turning, same side.
        assert_eq!(
            a.step(&view(2.0, 0.9, 0.8), at(1.1), Side::Left, 0, TUNING),
            Action::Turn(Side::Right)
        );
        assert_eq!(
            a.step(&clear, at(1.2), Side::Left, 0, TUNING),
            Action::Hold(Side::Right)
        );
        assert_eq!(
            a.step(&clear, at(2.8), Side::Left, 0, TUNING),
            Action::Replan
        );
        assert!(!a.active());
        // Soon after, the same side again even where the picture would say otherwise.
        assert_eq!(
            a.step(&view(2.0, 0.9, 0.8), at(3.5), Side::Left, 0, TUNING),
            Action::Turn(Side::Right)
        );
        a.reset();
        assert_eq!(
            a.step(&view(2.0, 0.9, 0.8), at(3.5), Side::Left, 0, TUNING),
            Action::Turn(Side::Left)
        );
    }

    #[test]
    fn stop_wins_and_keeps_the_side() {
        let mut a = Avoidance::default();
        assert_eq!(
            a.step(&view(0.6, 0.3, 2.0), at(0.0), Side::Left, 0, TUNING),
            Action::Stop
        );
        assert_eq!(
            a.step(&view(0.6, 0.5, 2.0), at(0.0), Side::Left, 0, TUNING),
            Action::Turn(Side::Right)
        );
        assert_eq!(
            a.step(&view(0.6, 0.3, 2.0), at(0.0), Side::Left, 0, TUNING),
            Action::Stop
        );
        assert_eq!(
            a.step(&view(0.6, 0.5, 0.55), at(0.0), Side::Left, 0, TUNING),
            Action::Turn(Side::Right)
        );
    }

    #[test]
    fn a_stop_that_lasts_turns_away_on_the_spot() {
        let mut a = Avoidance::default();
        let blocked = view(0.3, 0.3, 0.6);
        assert_eq!(
            a.step(&blocked, at(0.0), Side::Left, S, TUNING),
            Action::Stop
        );
        assert_eq!(a.escape_due_ns(TUNING), Some(4 * S));
        assert_eq!(
            a.step(&blocked, at(0.0), Side::Left, 4 * S - 1, TUNING),
            Action::Stop
        );
        // Away from the nearer left, though the waypoint is to the left.
        assert_eq!(
            a.step(&blocked, at(0.0), Side::Left, 4 * S, TUNING),
            Action::Escape(Side::Right)
        );
        // Out of the stop distance: the turn away goes on as an avoidance, same side.
        assert_eq!(
            a.step(&view(2.0, 0.5, 0.6), at(0.0), Side::Left, 4 * S + 1, TUNING),
            Action::Turn(Side::Right)
        );
        assert_eq!(a.escape_due_ns(TUNING), None);
        // A new stop waits again; waiting for good never turns.
        let forever = Tuning {
            wait_ns: u64::MAX,
            ..TUNING
        };
        assert_eq!(
            a.step(&blocked, at(0.0), Side::Left, 5 * S, forever),
            Action::Stop
        );
        assert_eq!(a.escape_due_ns(forever), Some(u64::MAX));
        assert_eq!(
            a.step(&blocked, at(0.0), Side::Left, 1_000 * S, forever),
            Action::Stop
        );
    }

    #[test]
    fn the_speed_falls_to_the_avoidance_speed_at_caution_and_to_zero_at_stop() {
        let limit = |r: f64| speed_limit(&view(f64::NAN, r, f64::NAN), 0.3, 0.5);
        assert_eq!(limit(f64::NAN), f64::INFINITY);
        // sqrt(0.3² + 2 × 0.5 × 1.0) at 1 m beyond the caution distance.
        assert!((limit(2.0) - 1.09_f64.sqrt()).abs() < 1e-12);
        assert!((limit(1.0) - 0.3).abs() < 1e-12);
        assert!((limit(0.675) - 0.15).abs() < 1e-12);
        assert_eq!(limit(0.35), 0.0);
        assert_eq!(limit(0.1), 0.0);
        // The nearest sector counts.
        let v = view(0.675, 3.0, f64::NAN);
        assert!((speed_limit(&v, 0.3, 0.5) - 0.15).abs() < 1e-12);
        assert_eq!(speed_limit(&ObstacleView::blind(), 0.3, 0.5), f64::INFINITY);
    }
}
