//! `sensor_msgs/msg/JointState`: a robot's joint names, positions, velocities and efforts at
//! one instant, its `ros2msg` schema text and CDR codec (the layout of [`crate::msgs`]).
//!
//! The field list is ROS 2 Humble's `sensor_msgs/msg/JointState.msg` (unchanged through
//! Rolling) with its comments stripped: `std_msgs/Header header`, `string[] name`,
//! `float64[] position`, `float64[] velocity`, `float64[] effort`.

use crate::cdr::{CdrReader, CdrResult, CdrWriter};
use crate::msgs::{Header, fits_u32, header_deps};

/// Schema name of joint states.
pub const JOINT_STATE_SCHEMA: &str = "sensor_msgs/msg/JointState";

/// The `ros2msg` schema text of `sensor_msgs/msg/JointState` (dependencies appended in the
/// `rosbag2_storage_mcap` style).
pub fn joint_state_schema_text() -> String {
    format!(
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n\
         float64[] effort\n{}",
        header_deps()
    )
}

/// `sensor_msgs/msg/JointState`. Every array has one entry per joint, in `name` order, or is
/// empty (e.g. `effort` of a velocity-controlled arm).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct JointState {
    /// Stamp (the frame id is usually empty for joint states).
    pub header: Header,
    /// Joint names, e.g. `joint_1` .. `joint_7` of a Kinova Gen3.
    pub name: Vec<String>,
    /// Positions, rad (revolute) or m (prismatic).
    pub position: Vec<f64>,
    /// Velocities, rad/s or m/s.
    pub velocity: Vec<f64>,
    /// Efforts, N m or N.
    pub effort: Vec<f64>,
}

impl JointState {
    /// Encodes as little-endian CDR. Fails when a field is longer than a CDR length allows.
    pub fn encode(&self) -> CdrResult<Vec<u8>> {
        fits_u32(self.header.frame_id.len() + 1, "frame_id")?;
        fits_u32(self.name.len(), "name")?;
        for n in &self.name {
            fits_u32(n.len() + 1, "joint name")?;
        }
        let mut w = CdrWriter::with_capacity(
            64 + 16 * self.name.len()
                + 8 * (self.position.len() + self.velocity.len() + self.effort.len()),
        );
        self.header.encode(&mut w);
        w.string_sequence(&self.name);
        w.f64_sequence(&self.position);
        w.f64_sequence(&self.velocity);
        w.f64_sequence(&self.effort);
        Ok(w.finish())
    }

    /// Decodes CDR bytes.
    pub fn decode(bytes: &[u8]) -> CdrResult<Self> {
        let mut r = CdrReader::new(bytes)?;
        let header = Header::decode(&mut r)?;
        let name = r.string_sequence()?;
        let position = r.f64_sequence()?;
        let velocity = r.f64_sequence()?;
        let effort = r.f64_sequence()?;
        Ok(Self {
            header,
            name,
            position,
            velocity,
            effort,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msgs::Time;

    fn state() -> JointState {
        JointState {
            header: Header {
                stamp: Time {
                    sec: 2,
                    nanosec: 33_333_333,
                },
                frame_id: String::new(),
            },
            name: (1..=7).map(|i| format!("joint_{i}")).collect(),
            position: vec![0.1, -0.2, 0.3, 1.5, 0.0, -1.0, 3.0],
            velocity: vec![0.0, 0.5, 0.0, -0.8727, 0.0, 0.1, 0.0],
            effort: Vec::new(),
        }
    }

    #[test]
    fn round_trip() {
        let s = state();
        assert_eq!(JointState::decode(&s.encode().unwrap()).unwrap(), s);
    }

    #[test]
    fn layout_is_ros2_cdr() {
        // Header: sec, nanosec, frame_id "" (length 1 + NUL), pad to 4; then the name count.
        let bytes = state().encode().unwrap();
        assert_eq!(&bytes[..4], &[0, 1, 0, 0]);
        assert_eq!(&bytes[4..8], &2i32.to_le_bytes());
        assert_eq!(&bytes[12..16], &1u32.to_le_bytes());
        assert_eq!(bytes[16], 0);
        assert_eq!(&bytes[20..24], &7u32.to_le_bytes());
        // "joint_1" is length 8 with its NUL.
        assert_eq!(&bytes[24..28], &8u32.to_le_bytes());
        assert_eq!(&bytes[28..36], b"joint_1\0");
    }

    #[test]
    fn truncated_messages_fail_at_every_length() {
        let bytes = state().encode().unwrap();
        for len in 0..bytes.len() {
            assert!(JointState::decode(&bytes[..len]).is_err(), "length {len}");
        }
    }

    #[test]
    fn schema_text_is_humbles_definition() {
        let text = joint_state_schema_text();
        let own: Vec<&str> = text.lines().take_while(|l| !l.starts_with('=')).collect();
        assert_eq!(
            own,
            [
                "std_msgs/Header header",
                "string[] name",
                "float64[] position",
                "float64[] velocity",
                "float64[] effort"
            ]
        );
        assert!(text.contains("MSG: std_msgs/Header\n"));
        assert!(text.contains("MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"));
    }
}
