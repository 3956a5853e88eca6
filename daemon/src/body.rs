//! The body frame, and where a sensor sits on it.
//!
//! Body frame: x forward, y left, z up, metres, origin at the centre of the robot's footprint
//! (`[sonar.footprint]` is centred on it). Attitudes are degrees: roll about x (right side
//! down positive), pitch about y (looking down positive), yaw about z (left positive), applied
//! yaw first: `Rz(yaw)·Ry(pitch)·Rx(roll)`.
//!
//! One [`Mount`] type for every sensor, sonars and cameras alike, in the daemon's
//! configuration and in the simulator's scenarios; what belongs to the sensor rather than to
//! where it sits (a sonar's beam width) stays with the sensor. A `mount` table is a camera's
//! spelling of it (every key optional); a sensor with fewer degrees of freedom spells it with a
//! [`MountForm`] (a level sonar: its keys required, no roll or pitch). A camera's mount is
//! turned into the transform from its own coordinates to the body's by [`BodyPose`].
//!
//! Pure: no I/O, no clock; a leaf (it imports nothing of the daemon).

use std::fmt;

use nalgebra::{Matrix3, Rotation3, Vector3};
use serde::de::{self, DeserializeSeed, MapAccess, SeqAccess, Visitor};
use serde::ser::SerializeStruct;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// Where a sensor sits on the body: position, m, and attitude, degrees (see the module for the
/// frame and the order of the rotations). All zeros: at the body origin, facing forward. As a
/// camera's `mount` table every key is optional (0 when left out); a sonar's `mount` table is
/// read with a [`MountForm`] (the daemon's: no height, roll or pitch, every key required, the
/// beam width beside them; the simulator's scenario: x, y, z and yaw, every key required).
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

impl Mount {
    /// The value behind a key of the `mount` table; `None` for a key that is not a mount's.
    fn get(mut self, key: &str) -> Option<f64> {
        self.slot(key).copied()
    }

    /// The field behind a key of the `mount` table; `None` for a key that is not a mount's.
    fn slot(&mut self, key: &str) -> Option<&mut f64> {
        match key {
            "x_m" => Some(&mut self.x_m),
            "y_m" => Some(&mut self.y_m),
            "z_m" => Some(&mut self.z_m),
            "roll_deg" => Some(&mut self.roll_deg),
            "pitch_deg" => Some(&mut self.pitch_deg),
            "yaw_deg" => Some(&mut self.yaw_deg),
            _ => None,
        }
    }
}

/// How a sensor's file spells its `mount` table when the sensor has fewer degrees of freedom
/// than a camera: the table has exactly `keys`, each one required, in the order errors list
/// them. Those that are [`Mount`]'s fields are the mount's (the others are 0); any other key is the
/// sensor's own, written in the same table (a sonar's beam width), and read beside the mount
/// as a number. Errors are serde's as for a derived struct (`unknown field`, `missing field`,
/// `invalid type: ..., expected {expecting}`), so that a file's reader names the key.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MountForm {
    /// What the table was expected to be, for an error on a value of another type
    /// (`struct Mount`).
    pub expecting: &'static str,
    /// The table's keys.
    pub keys: &'static [&'static str],
}

impl MountForm {
    /// Writes `mount` and the sensor's own values (`beside`, one for each key of the form
    /// that is not a mount's, in order) as the form's table.
    pub fn serialize<S: Serializer>(
        &self,
        mount: &Mount,
        beside: &[f64],
        serializer: S,
    ) -> Result<S::Ok, S::Error> {
        let mut table = serializer.serialize_struct("Mount", self.keys.len())?;
        let mut beside = beside.iter();
        for key in self.keys {
            let value = match mount.get(key) {
                Some(v) => v,
                None => *beside.next().ok_or_else(|| {
                    serde::ser::Error::custom(format!("no value for `{key}` beside the mount"))
                })?,
            };
            table.serialize_field(key, &value)?;
        }
        table.end()
    }

    /// The mount and the sensor's own values (in the form's order) from the form's values, in
    /// the form's order.
    fn assemble(&self, values: Vec<f64>) -> (Mount, Vec<f64>) {
        let mut mount = Mount::default();
        let mut beside = Vec::new();
        for (key, v) in self.keys.iter().zip(values) {
            match mount.slot(key) {
                Some(slot) => *slot = v,
                None => beside.push(v),
            }
        }
        (mount, beside)
    }
}

impl<'de> DeserializeSeed<'de> for MountForm {
    /// The mount, and the sensor's own values in the form's order.
    type Value = (Mount, Vec<f64>);

    fn deserialize<D: Deserializer<'de>>(self, deserializer: D) -> Result<Self::Value, D::Error> {
        deserializer.deserialize_struct("Mount", self.keys, self)
    }
}

impl<'de> Visitor<'de> for MountForm {
    type Value = (Mount, Vec<f64>);

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str(self.expecting)
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Self::Value, A::Error> {
        let mut values: Vec<Option<f64>> = vec![None; self.keys.len()];
        while let Some(i) = map.next_key_seed(FormKey(self.keys))? {
            if values[i].is_some() {
                return Err(de::Error::duplicate_field(self.keys[i]));
            }
            values[i] = Some(map.next_value()?);
        }
        let values = self
            .keys
            .iter()
            .zip(values)
            .map(|(key, v)| v.ok_or_else(|| de::Error::missing_field(key)))
            .collect::<Result<_, _>>()?;
        Ok(self.assemble(values))
    }

    /// The values in the form's order, as serde's derived tables also take them.
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
        let mut values = Vec::with_capacity(self.keys.len());
        for i in 0..self.keys.len() {
            let v = seq
                .next_element()?
                .ok_or_else(|| de::Error::invalid_length(i, &self))?;
            values.push(v);
        }
        Ok(self.assemble(values))
    }
}

/// A key of a [`MountForm`]'s table, read as its index among the form's keys.
struct FormKey(&'static [&'static str]);

impl<'de> DeserializeSeed<'de> for FormKey {
    type Value = usize;

    fn deserialize<D: Deserializer<'de>>(self, deserializer: D) -> Result<usize, D::Error> {
        deserializer.deserialize_identifier(self)
    }
}

impl<'de> Visitor<'de> for FormKey {
    type Value = usize;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("field identifier")
    }

    fn visit_str<E: de::Error>(self, key: &str) -> Result<usize, E> {
        self.0
            .iter()
            .position(|k| *k == key)
            .ok_or_else(|| E::unknown_field(key, self.0))
    }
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

    /// A sonar's `mount` table as the configuration spelled it with a derived struct: the
    /// errors a [`MountForm`] gives must be the same, at the same place.
    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields, expecting = "struct Mount")]
    struct Derived {
        x_m: f64,
        y_m: f64,
        yaw_deg: f64,
        beam_width_deg: f64,
    }

    #[derive(Debug, Deserialize)]
    struct ByDerive {
        mount: Derived,
    }

    const FORM: MountForm = MountForm {
        expecting: "struct Mount",
        keys: &["x_m", "y_m", "yaw_deg", "beam_width_deg"],
    };

    #[derive(Debug, Deserialize, Serialize)]
    struct ByForm {
        #[serde(deserialize_with = "read", serialize_with = "write")]
        mount: (Mount, Vec<f64>),
    }

    fn read<'de, D: Deserializer<'de>>(d: D) -> Result<(Mount, Vec<f64>), D::Error> {
        FORM.deserialize(d)
    }

    fn write<S: Serializer>(m: &(Mount, Vec<f64>), s: S) -> Result<S::Ok, S::Error> {
        FORM.serialize(&m.0, &m.1, s)
    }

    #[test]
    fn a_mount_form_reads_and_refuses_as_a_derived_table_does() {
        type Read = Result<[f64; 4], (String, Option<std::ops::Range<usize>>)>;
        let by_derive = |text: &str| -> Read {
            toml::from_str::<ByDerive>(text)
                .map(|d| {
                    let m = d.mount;
                    [m.x_m, m.y_m, m.yaw_deg, m.beam_width_deg]
                })
                .map_err(|e| (e.message().to_string(), e.span()))
        };
        let by_form = |text: &str| -> Read {
            toml::from_str::<ByForm>(text)
                .map(|f| {
                    let (m, beside) = f.mount;
                    assert_eq!((m.z_m, m.roll_deg, m.pitch_deg), (0.0, 0.0, 0.0));
                    [m.x_m, m.y_m, m.yaw_deg, beside[0]]
                })
                .map_err(|e| (e.message().to_string(), e.span()))
        };
        for text in [
            "mount = { x_m = 0.3, y_m = -0.1, yaw_deg = 45.0, beam_width_deg = 30.0 }",
            "mount = { yaw_deg = 45, beam_width_deg = 30.0, y_m = 0.1, x_m = 0.3 }",
            "[mount]\nx_m = 0.3\ny_m = 0.1\nyaw_deg = 0.0\nbeam_width_deg = 20.0\n",
            "mount = [0.3, 0.1, 0.0, 20.0]",
            "mount = { x_m = 0.3, y_m = 0.1, z_m = 0.2, yaw_deg = 0.0, beam_width_deg = 20.0 }",
            "mount = { x_m = 0.3, y_m = 0.1, beam_width_deg = 20.0 }",
            "[mount]\nx_m = 0.3\n",
            "mount = { x_m = \"0.3\", y_m = 0.1, yaw_deg = 0.0, beam_width_deg = 20.0 }",
            "mount = 3",
            "mount = [0.3, 0.1]",
            "mount = {}",
        ] {
            let (derived, form) = (by_derive(text), by_form(text));
            assert_eq!(form, derived, "{text}");
        }
        // The refusals say what they should.
        let refused = |text: &str| by_form(text).unwrap_err().0;
        assert!(refused("mount = 3").contains("expected struct Mount"));
        assert!(refused("mount = { x_m = 0.3, y_m = 0.1, yaw_deg = 0.0, pitch_deg = 1.0 }")
            .contains("unknown field `pitch_deg`, expected one of `x_m`, `y_m`, `yaw_deg`, `beam_width_deg`"));
        assert!(refused("mount = { x_m = 0.3, y_m = 0.1, yaw_deg = 0.0 }")
            .contains("missing field `beam_width_deg`"));
    }

    #[test]
    fn a_mount_form_writes_what_it_reads() {
        let read = ByForm {
            mount: (
                Mount {
                    x_m: 0.25,
                    y_m: -0.125,
                    yaw_deg: -30.0,
                    ..Mount::default()
                },
                vec![25.0],
            ),
        };
        let text = toml::to_string(&read).unwrap();
        assert_eq!(
            text,
            "[mount]\nx_m = 0.25\ny_m = -0.125\nyaw_deg = -30.0\nbeam_width_deg = 25.0\n"
        );
        let back: ByForm = toml::from_str(&text).unwrap();
        assert_eq!(back.mount, read.mount);
    }
}
