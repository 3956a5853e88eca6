//! Obstacle avoidance from the sonar array's picture ([`ObstacleState`]).
//!
//! - Inside the stop distance (any sector at `stop`): stop.
//! - Inside the caution distance (any sector at `caution`): turn away from the nearer side;
//!   when both sides are equally near (or only the centre sees something), turn toward the
//!   side the waypoint is on. The side is kept until the avoidance ends, and kept again if an
//!   obstacle comes back soon after, so a symmetric obstacle never makes the robot swing
//!   left and right.
//! - Once nothing is inside the caution distance, hold the turned course until the path ahead
//!   has stayed clear for `avoid_clear_m` driven; then re-plan the leg from where the robot
//!   is to the active waypoint (the paper's "adjust the destination from its current
//!   location").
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
        }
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

/// What avoidance asks of guidance at one update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Action {
    /// Nothing to avoid: steer to the waypoint.
    Steer,
    /// Something inside the stop distance.
    Stop,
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
}

impl Default for Avoidance {
    fn default() -> Self {
        Self {
            state: State::Clear,
            recent: None,
        }
    }
}

impl Avoidance {
    /// One update with `view` at `position`; `toward` is the side the waypoint is on (for
    /// ties), `clear_m` the distance the path ahead must stay clear before re-planning.
    pub fn step(
        &mut self,
        view: &ObstacleView,
        position: Geodetic,
        toward: Side,
        clear_m: f64,
    ) -> Action {
        if view.stop {
            // Stopped, but still avoiding: the side stays chosen for when the way opens.
            if let State::Holding { side, .. } = self.state {
                self.state = State::Turning(side);
            }
            return Action::Stop;
        }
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
        s
    }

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
            a.step(&view(0.6, 0.9, 2.0), at(0.0), Side::Left, 1.5),
            Action::Turn(Side::Right)
        );
        let mut a = Avoidance::default();
        assert_eq!(
            a.step(&view(2.0, 0.9, 0.6), at(0.0), Side::Right, 1.5),
            Action::Turn(Side::Left)
        );
    }

    #[test]
    fn ties_turn_toward_the_waypoint_and_the_side_is_kept() {
        let mut a = Avoidance::default();
        assert_eq!(
            a.step(&view(f64::NAN, 0.8, f64::NAN), at(0.0), Side::Right, 1.5),
            Action::Turn(Side::Right)
        );
        // The picture now says the right is nearer: the side does not flip.
        assert_eq!(
            a.step(&view(2.0, 0.8, 0.7), at(0.1), Side::Left, 1.5),
            Action::Turn(Side::Right)
        );
    }

    #[test]
    fn holds_until_clear_for_the_distance_then_replans() {
        let mut a = Avoidance::default();
        a.step(&view(0.6, 0.9, 2.0), at(0.0), Side::Left, 1.5);
        let clear = view(3.0, 3.0, 3.0);
        assert_eq!(
            a.step(&clear, at(0.2), Side::Left, 1.5),
            Action::Hold(Side::Right)
        );
        assert_eq!(
            a.step(&clear, at(1.0), Side::Left, 1.5),
            Action::Hold(Side::Right)
        );
        // Something again while holding: back to turning, same side.
        assert_eq!(
            a.step(&view(2.0, 0.9, 0.8), at(1.1), Side::Left, 1.5),
            Action::Turn(Side::Right)
        );
        assert_eq!(
            a.step(&clear, at(1.2), Side::Left, 1.5),
            Action::Hold(Side::Right)
        );
        assert_eq!(a.step(&clear, at(2.8), Side::Left, 1.5), Action::Replan);
        assert!(!a.active());
        // Soon after, the same side again even where the picture would say otherwise.
        assert_eq!(
            a.step(&view(2.0, 0.9, 0.8), at(3.5), Side::Left, 1.5),
            Action::Turn(Side::Right)
        );
        a.reset();
        assert_eq!(
            a.step(&view(2.0, 0.9, 0.8), at(3.5), Side::Left, 1.5),
            Action::Turn(Side::Left)
        );
    }

    #[test]
    fn stop_wins_and_keeps_the_side() {
        let mut a = Avoidance::default();
        assert_eq!(
            a.step(&view(0.6, 0.3, 2.0), at(0.0), Side::Left, 1.5),
            Action::Stop
        );
        assert_eq!(
            a.step(&view(0.6, 0.5, 2.0), at(0.0), Side::Left, 1.5),
            Action::Turn(Side::Right)
        );
        assert_eq!(
            a.step(&view(0.6, 0.3, 2.0), at(0.0), Side::Left, 1.5),
            Action::Stop
        );
        assert_eq!(
            a.step(&view(0.6, 0.5, 0.55), at(0.0), Side::Left, 1.5),
            Action::Turn(Side::Right)
        );
    }
}
