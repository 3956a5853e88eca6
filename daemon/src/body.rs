//! The body frame, and where a sensor sits on it.
//!
//! Body frame: x forward, y left, z up, metres, origin at the centre of the robot's footprint
//! (`[sonar.footprint]` is centred on it). Attitudes are degrees: roll about x (right side
//! down positive), pitch about y (looking down positive), yaw about z (left positive), applied
//! yaw first: `Rz(yaw)·Ry(pitch)·Rx(roll)`.
//!
//! One [`Mount`] type for every sensor, sonars and cameras alike; what belongs to the sensor
//! rather than to where it sits (a sonar's beam width) stays with the sensor. A camera's mount
//! is turned into the transform from its own coordinates to the body's by [`BodyPose`].
//!
//! Pure: no I/O, no clock; a leaf (it imports nothing of the daemon).

use nalgebra::{Matrix3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};

/// Where a sensor sits on the body: position, m, and attitude, degrees (see the module for the
/// frame and the order of the rotations). All zeros: at the body origin, facing forward. As a
/// camera's `mount` table every key is optional (0 when left out); a sonar's `mount` table is
/// the sonar configuration's own (`sonar::config`: no height, roll or pitch, every key
/// required, the beam width beside them).
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize, Serialize)]
// Named as it was when only cameras had this table: a config error is CLI output.
#[serde(deny_unknown_fields, expecting = "struct CameraMount")]
pub struct Mount {
    /// Forward of the body origin, m.
    #[serde(default)]
    pub x_m: f64,
    /// Left of the body origin, m.
    #[serde(default)]
    pub y_m: f64,
    /// Above the body origin, m.
    #[serde(default)]
    pub z_m: f64,
    /// Roll, degrees, right side down positive.
    #[serde(default)]
    pub roll_deg: f64,
    /// Pitch, degrees, looking down positive.
    #[serde(default)]
    pub pitch_deg: f64,
    /// Yaw, degrees, left positive.
    #[serde(default)]
    pub yaw_deg: f64,
}

/// Where a camera sits on the body: the rigid transform from camera coordinates (x right, y
/// down, z forward) to body coordinates (x forward, y left, z up), from its `mount`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyPose {
    /// Body-from-camera rotation.
    rotation: Matrix3<f64>,
    /// The camera's projection centre in the body frame, mm.
    origin_mm: Vector3<f64>,
}

impl BodyPose {
    /// The pose of a camera mounted at `mount`: with no rotation it looks forward (its z along
    /// body x), its x to the right (body −y), its y down (body −z); the mount's rotation is
    /// `Rz(yaw)·Ry(pitch)·Rx(roll)` on top (yaw left positive, pitch positive looking down).
    pub fn from_mount(mount: &Mount) -> Self {
        #[rustfmt::skip]
        let level = Matrix3::new(
            0.0, 0.0, 1.0,
            -1.0, 0.0, 0.0,
            0.0, -1.0, 0.0,
        );
        let turn = Rotation3::from_euler_angles(
            mount.roll_deg.to_radians(),
            mount.pitch_deg.to_radians(),
            mount.yaw_deg.to_radians(),
        );
        Self {
            rotation: turn.matrix() * level,
            origin_mm: Vector3::new(mount.x_m, mount.y_m, mount.z_m) * 1000.0,
        }
    }

    /// A plane `n·p = d` of the camera frame (`normal`, `perpendicular_mm`) in the body frame:
    /// its normal and its distance from the body origin along that normal, mm.
    pub fn plane(&self, normal: [f64; 3], perpendicular_mm: f64) -> ([f64; 3], f64) {
        let n = self.rotation * Vector3::from(normal);
        (n.into(), perpendicular_mm + n.dot(&self.origin_mm))
    }

    /// The body-from-camera rotation.
    pub fn rotation(&self) -> Matrix3<f64> {
        self.rotation
    }

    /// The camera's projection centre in the body frame, mm.
    pub fn origin_mm(&self) -> Vector3<f64> {
        self.origin_mm
    }

    /// A point of the camera frame in the body frame, mm.
    pub fn point(&self, camera_mm: [f64; 3]) -> [f64; 3] {
        (self.rotation * Vector3::from(camera_mm) + self.origin_mm).into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn planes_turn_into_the_body_frame_by_the_mount() {
        let close = |a: ([f64; 3], f64), b: ([f64; 3], f64)| {
            a.0.iter().zip(&b.0).all(|(x, y)| (x - y).abs() < 1e-12) && (a.1 - b.1).abs() < 1e-9
        };
        let mount = |x_m, z_m, roll_deg, pitch_deg, yaw_deg| {
            BodyPose::from_mount(&Mount {
                x_m,
                y_m: 0.0,
                z_m,
                roll_deg,
                pitch_deg,
                yaw_deg,
            })
        };
        // A wall straight ahead of a level camera 0.4 m forward of the origin: 2 m from the
        // camera, 2.4 m from the origin, its normal along body x.
        let level = mount(0.4, 0.3, 0.0, 0.0, 0.0);
        assert!(close(
            level.plane([0.0, 0.0, 1.0], 2000.0),
            ([1.0, 0.0, 0.0], 2400.0)
        ));
        // Camera axes: its x (right) is body -y, its y (down) is body -z.
        assert!(close(
            level.plane([1.0, 0.0, 0.0], 100.0),
            ([0.0, -1.0, 0.0], 100.0)
        ));
        assert!(close(
            level.plane([0.0, 1.0, 0.0], 100.0),
            ([0.0, 0.0, -1.0], 100.0 - 300.0)
        ));
        // Pitched down 90°: it looks at the ground, 0.3 m + 1.2 m below the origin.
        let down = mount(0.0, 0.3, 0.0, 90.0, 0.0);
        assert!(close(
            down.plane([0.0, 0.0, 1.0], 1500.0),
            ([0.0, 0.0, -1.0], 1200.0)
        ));
        // Yawed 90° left: it looks along body y.
        let left = mount(0.0, 0.0, 0.0, 0.0, 90.0);
        assert!(close(
            left.plane([0.0, 0.0, 1.0], 800.0),
            ([0.0, 1.0, 0.0], 800.0)
        ));
        // Rolled 90° (about its axis, which is body x): its right points down.
        let rolled = mount(0.0, 0.0, 90.0, 0.0, 0.0);
        assert!(close(
            rolled.plane([1.0, 0.0, 0.0], 50.0),
            ([0.0, 0.0, -1.0], 50.0)
        ));
    }
}
