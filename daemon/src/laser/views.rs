//! The observing cameras as the core sees them (`[[camera]] observes`): each observer frame's
//! spots paired with the observed camera's frame taken nearest in time, located
//! ([`super::view::locate`]), and published as a `view` sample, once per observer frame.
//!
//! Pairing. An observer frame pairs with the observed camera's stored frame nearest in time
//! within its window (`observe_window_ms`). When the nearest stored frame is earlier by more
//! than half the window, a later frame may be nearer: the observer frame waits for the next
//! frame of the observed camera (or for its own next frame) and then takes the nearest of all.
//! An observer frame with no frame of the observed camera within the window is published as
//! `no_subject_frame`; one whose paired frame gave no plane as `subject_refused`.
//!
//! The prior. Matching starts from the observer's last pose when it is recent (2 s), else from
//! the two cameras' mounts; when the last pose finds no match, from the mounts; when the mounts
//! find none, from no prior at all (every matching is tried), at most once a second, and the
//! pose it finds is taken only within 30° of the mounts'.
//!
//! Pure: no I/O, no clock (time comes from the events), so a record replays exactly.

use std::collections::VecDeque;

use umbra_msg::{view_prior, ViewObservation};

use super::config::CameraSection;
use super::event::{PlaneEvent, SightEvent};
use super::intrinsics::Intrinsics;
use super::view::{locate, mounted_pose, Pose, ViewRefusal, ViewSettings, ViewSolution};
use super::{PlaneSolution, Rig};
use crate::body::BodyPose;

/// The observer's last pose is a prior for this long, ns.
const LAST_POSE_PRIOR_NS: u64 = 2_000_000_000;
/// The search without a prior (every matching of seen spots to beams, about a millisecond) is
/// tried at most this often per observer, ns: a scene whose spots the observer does not see
/// must not cost that every frame.
const SEARCH_INTERVAL_NS: u64 = 1_000_000_000;
/// A pose found without a prior is taken only within this angle of the mounts' pose, rad
/// (30°): a pattern of beams with a symmetry images alike turned by it (a pentagon by 72°),
/// and the search cannot always tell; the mounts can, even when they are too far off for the
/// matching to start from them.
const SEARCH_MOUNT_TOLERANCE_RAD: f64 = 30.0 * std::f64::consts::PI / 180.0;
/// The observed camera's frames each observer keeps to pair with.
const KEPT_SUBJECT_FRAMES: usize = 4;

/// One observing camera.
#[derive(Debug, Clone)]
struct Observer {
    id: u32,
    subject_id: u32,
    subject_rig: Rig,
    camera: Intrinsics,
    settings: ViewSettings,
    subject_body: BodyPose,
    mounted: Pose,
    window_ns: u64,
    /// The observed camera's latest frames: when taken, and the plane (`None`: refused).
    subjects: VecDeque<(u64, Option<PlaneSolution>)>,
    /// An observer frame waiting for a nearer frame of the observed camera.
    held: Option<SightEvent>,
    /// The last pose found, and its frame's time.
    last: Option<(Pose, u64)>,
    /// When the search without a prior was last tried.
    searched_ns: Option<u64>,
    /// Whether the last frame gave a pose (the status line).
    located: bool,
}

/// Every observing camera.
#[derive(Debug, Clone, Default)]
pub struct Views {
    observers: Vec<Observer>,
}

impl Views {
    /// The observing cameras of `cameras` (those with `observes` and a loaded rig, whose
    /// observed camera has one too).
    pub fn new(cameras: &[CameraSection]) -> Self {
        let observers = cameras
            .iter()
            .filter_map(|c| {
                let subject_id = c.observes?;
                let subject = cameras.iter().find(|s| s.id == subject_id)?;
                let (rig, subject_rig) = (c.rig()?, subject.rig()?);
                let subject_body = BodyPose::from_mount(&subject.mount);
                Some(Observer {
                    id: c.id,
                    subject_id,
                    subject_rig: subject_rig.clone(),
                    camera: rig.camera,
                    settings: ViewSettings::from_rig(rig),
                    subject_body,
                    mounted: mounted_pose(&subject_body, &BodyPose::from_mount(&c.mount)),
                    window_ns: c.observe_window_ns(subject),
                    subjects: VecDeque::new(),
                    held: None,
                    last: None,
                    searched_ns: None,
                    located: false,
                })
            })
            .collect();
        Self { observers }
    }

    /// A processed frame of a camera with lasers: kept for its observers, and any of their
    /// frames that waited for it resolved.
    pub fn plane(&mut self, event: &PlaneEvent, out: &mut impl FnMut(ViewObservation)) {
        for o in self
            .observers
            .iter_mut()
            .filter(|o| o.subject_id == event.camera_id)
        {
            if o.subjects.len() == KEPT_SUBJECT_FRAMES {
                o.subjects.pop_front();
            }
            o.subjects
                .push_back((event.frame_mono_ns, event.result.as_ref().ok().cloned()));
            if let Some(held) = o.held.take() {
                // Resolved now whichever way: a frame after it has come.
                out(o.resolve(&held));
            }
        }
    }

    /// A processed frame of an observing camera: published when it pairs now, else held for
    /// the observed camera's next frame.
    pub fn sight(&mut self, event: &SightEvent, out: &mut impl FnMut(ViewObservation)) {
        let Some(o) = self.observers.iter_mut().find(|o| o.id == event.camera_id) else {
            return;
        };
        if let Some(held) = o.held.take() {
            out(o.resolve(&held));
        }
        match o.nearest(event.frame_mono_ns) {
            Some((t, _)) if t + o.window_ns / 2 < event.frame_mono_ns => {
                o.held = Some(event.clone());
            }
            Some(_) => out(o.resolve(event)),
            None => o.held = Some(event.clone()),
        }
    }

    /// This part of the status line: observers whose last frame gave a pose, of those
    /// configured, e.g. `view 1/1; `.
    pub fn status(&self, line: &mut String) {
        use std::fmt::Write as _;
        if self.observers.is_empty() {
            return;
        }
        let located = self.observers.iter().filter(|o| o.located).count();
        let _ = write!(line, "view {located}/{}; ", self.observers.len());
    }
}

impl Observer {
    /// The stored frame of the observed camera nearest `t` within the window.
    fn nearest(&self, t: u64) -> Option<(u64, Option<&PlaneSolution>)> {
        self.subjects
            .iter()
            .filter(|(ts, _)| ts.abs_diff(t) <= self.window_ns)
            .min_by_key(|(ts, _)| ts.abs_diff(t))
            .map(|(ts, p)| (*ts, p.as_ref()))
    }

    /// The `view` sample of the observer frame `event`, paired with the nearest stored frame.
    fn resolve(&mut self, event: &SightEvent) -> ViewObservation {
        let mut obs = ViewObservation {
            header: umbra_msg::Header {
                mono_ns: event.frame_mono_ns,
                utc_ns: umbra_msg::UTC_UNKNOWN,
                ..umbra_msg::Header::default()
            },
            frame_mono_ns: event.frame_mono_ns,
            processing_ns: event.processing_ns,
            camera_id: self.id,
            subject_camera_id: self.subject_id,
            ..ViewObservation::default()
        };
        let result = self.locate(event, &mut obs);
        self.located = result.is_ok();
        match result {
            Ok((solution, prior)) => {
                self.last = Some((solution.pose, event.frame_mono_ns));
                fill(&mut obs, &solution, &self.subject_body);
                obs.prior = prior;
            }
            Err(reason) => {
                obs.refusal_reason = reason.code();
            }
        }
        obs
    }

    /// The pose of `event`'s frame, and the prior it was matched from.
    fn locate(
        &mut self,
        event: &SightEvent,
        obs: &mut ViewObservation,
    ) -> Result<(ViewSolution, u8), ViewRefusal> {
        let seen = event.result.as_ref().map_err(|r| *r)?;
        obs.spots_seen = u8::try_from(seen.len()).unwrap_or(u8::MAX);
        let (subject_ns, plane) = self
            .nearest(event.frame_mono_ns)
            .ok_or(ViewRefusal::NoSubjectFrame)?;
        obs.subject_frame_mono_ns = subject_ns;
        let plane = plane.ok_or(ViewRefusal::SubjectRefused)?.clone();
        let recent = self
            .last
            .filter(|(_, t)| event.frame_mono_ns.saturating_sub(*t) <= LAST_POSE_PRIOR_NS)
            .map(|(p, _)| p);
        let mut priors: Vec<(Option<Pose>, u8)> = Vec::with_capacity(3);
        if let Some(p) = recent {
            priors.push((Some(p), view_prior::LAST_POSE));
        }
        priors.push((Some(self.mounted), view_prior::MOUNTS));
        let t = event.frame_mono_ns;
        if self
            .searched_ns
            .is_none_or(|s| t.saturating_sub(s) >= SEARCH_INTERVAL_NS)
        {
            priors.push((None, view_prior::NONE));
        }
        let mut refusal = ViewRefusal::NoMatch;
        for (prior, code) in priors {
            if prior.is_none() {
                self.searched_ns = Some(t);
            }
            match locate(
                &self.subject_rig,
                &plane,
                &self.camera,
                seen,
                prior.as_ref(),
                &self.settings,
            ) {
                Ok(s) if prior.is_some() => return Ok((s, code)),
                Ok(s) if s.pose.angle_to(&self.mounted) <= SEARCH_MOUNT_TOLERANCE_RAD => {
                    return Ok((s, code))
                }
                // Found without a prior, and turned far from the mounts: not trusted.
                Ok(_) => refusal = ViewRefusal::NoMatch,
                // Another prior may match where this one found nothing.
                Err(r @ ViewRefusal::NoMatch) => refusal = r,
                // The first prior's ambiguity stands: a weaker prior can only add to it.
                Err(ViewRefusal::Ambiguous) if refusal == ViewRefusal::NoMatch => {
                    return Err(ViewRefusal::Ambiguous)
                }
                Err(r) => return Err(r),
            }
        }
        Err(refusal)
    }
}

/// Writes the pose of `s` into `obs`, and through the observed camera's mount `body`, the
/// observer's pose in the body frame.
fn fill(obs: &mut ViewObservation, s: &ViewSolution, body: &BodyPose) {
    obs.ok = 1;
    obs.position_mm = s.pose.position_mm.into();
    obs.rotation_xyzw = s.pose.quaternion_xyzw();
    for (k, v) in obs.covariance.iter_mut().enumerate() {
        *v = s.covariance[(k / 6, k % 6)];
    }
    let in_body = Pose {
        rotation: body.rotation() * s.pose.rotation,
        position_mm: body.rotation() * s.pose.position_mm + body.origin_mm(),
    };
    obs.body_position_mm = in_body.position_mm.into();
    obs.body_rotation_xyzw = in_body.quaternion_xyzw();
    obs.rms_px = s.rms_px;
    obs.noise_px = s.noise_px;
    obs.spots_used = u8::try_from(s.matches.len()).unwrap_or(u8::MAX);
}

#[cfg(test)]
mod tests;
