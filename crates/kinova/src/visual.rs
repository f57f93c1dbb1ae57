//! A simple visual model of a chain: capsules (and boxes) per link, in link frames, that a
//! renderer poses with forward kinematics and draws so the arm appears in robot videos and
//! occludes the scene.

use nalgebra::{Isometry3, Point3, Vector3};

use crate::chain::{Chain, isometry_is_finite};
use crate::error::{Error, Result};

/// One solid primitive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    /// The segment `start -> end` swept by a sphere of radius `radius_m`.
    Capsule {
        /// One end of the axis segment, m.
        start: Point3<f64>,
        /// The other end, m.
        end: Point3<f64>,
        /// Radius, m (positive).
        radius_m: f64,
    },
    /// A box with half extents `half_extents_m` along its own axes, posed by `frame_from_box`.
    Cuboid {
        /// Pose of the box centre and axes in the frame the shape is expressed in.
        frame_from_box: Isometry3<f64>,
        /// Half side lengths, m (positive).
        half_extents_m: Vector3<f64>,
    },
}

impl Shape {
    /// The shape expressed in another frame: `target_from_frame * shape`.
    pub fn transformed(&self, target_from_frame: &Isometry3<f64>) -> Self {
        match *self {
            Self::Capsule {
                start,
                end,
                radius_m,
            } => Self::Capsule {
                start: target_from_frame * start,
                end: target_from_frame * end,
                radius_m,
            },
            Self::Cuboid {
                frame_from_box,
                half_extents_m,
            } => Self::Cuboid {
                frame_from_box: target_from_frame * frame_from_box,
                half_extents_m,
            },
        }
    }
}

/// The shapes of one link, in that link's frame.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkVisual {
    /// Index of the link in [`Chain::frames`] (the pose that places these shapes).
    pub frame: usize,
    /// The link's name.
    pub name: String,
    /// The shapes, in the link frame.
    pub shapes: Vec<Shape>,
    /// A display colour, linear RGB in `[0, 1]`.
    pub rgb: [f64; 3],
}

/// The drawable model of a chain: per-link shapes in link frames.
#[derive(Debug, Clone, PartialEq)]
pub struct VisualModel {
    /// Drawn links, in chain order.
    pub links: Vec<LinkVisual>,
}

/// Light and dark grey, alternated along the arm so neighbouring links stay distinguishable.
const LINK_COLOURS: [[f64; 3]; 2] = [[0.78, 0.79, 0.80], [0.30, 0.31, 0.33]];

impl VisualModel {
    /// One capsule per named link: from the link's origin to the next frame's origin (the
    /// next joint, in this link's frame), with the given radius. Links not named are not
    /// drawn; the last frame (no next joint) is drawn as a sphere of its radius if named.
    ///
    /// # Errors
    /// [`Error::VisualModel`] for a name that is not a frame of `chain` or a radius that is
    /// not positive and finite.
    pub fn from_chain(chain: &Chain, radii_m: &[(&str, f64)]) -> Result<Self> {
        let frames = chain.frames();
        let mut links = Vec::new();
        for &(name, radius_m) in radii_m {
            let Some(index) = chain.frame_index(name) else {
                return Err(Error::VisualModel {
                    what: format!("link {name:?} is not a frame of the chain"),
                });
            };
            if !(radius_m.is_finite() && radius_m > 0.0) {
                return Err(Error::VisualModel {
                    what: format!("link {name:?} has radius {radius_m} (must be positive)"),
                });
            }
            let end = frames.get(index + 1).map_or(Point3::origin(), |next| {
                Point3::from(next.parent_from_origin.translation.vector)
            });
            links.push(LinkVisual {
                frame: index,
                name: name.to_owned(),
                shapes: vec![Shape::Capsule {
                    start: Point3::origin(),
                    end,
                    radius_m,
                }],
                rgb: LINK_COLOURS[index % 2],
            });
        }
        links.sort_by_key(|l| l.frame);
        Ok(Self { links })
    }

    /// Adds a shape to frame `frame` (e.g. a held tool's box at the tool frame), creating
    /// the link entry if the frame has none.
    ///
    /// # Errors
    /// [`Error::FrameIndex`] for a frame outside `chain`, [`Error::VisualModel`] for a
    /// non-positive or non-finite size, [`Error::NonFinitePose`] for a non-finite pose.
    pub fn add_shape(
        &mut self,
        chain: &Chain,
        frame: usize,
        shape: Shape,
        rgb: [f64; 3],
    ) -> Result<()> {
        let Some(info) = chain.frames().get(frame) else {
            return Err(Error::FrameIndex {
                index: frame,
                count: chain.frames().len(),
            });
        };
        match shape {
            Shape::Capsule {
                start,
                end,
                radius_m,
            } => {
                let finite = start.iter().chain(end.iter()).all(|v| v.is_finite());
                if !(finite && radius_m.is_finite() && radius_m > 0.0) {
                    return Err(Error::VisualModel {
                        what: format!(
                            "capsule on {:?} is not finite or has radius <= 0",
                            info.name
                        ),
                    });
                }
            }
            Shape::Cuboid {
                frame_from_box,
                half_extents_m,
            } => {
                if !isometry_is_finite(&frame_from_box) {
                    return Err(Error::NonFinitePose {
                        what: "cuboid frame_from_box",
                    });
                }
                if !half_extents_m.iter().all(|v| v.is_finite() && *v > 0.0) {
                    return Err(Error::VisualModel {
                        what: format!("cuboid on {:?} has a non-positive extent", info.name),
                    });
                }
            }
        }
        match self.links.iter_mut().find(|l| l.frame == frame) {
            Some(link) => link.shapes.push(shape),
            None => {
                self.links.push(LinkVisual {
                    frame,
                    name: info.name.clone(),
                    shapes: vec![shape],
                    rgb,
                });
                self.links.sort_by_key(|l| l.frame);
            }
        }
        Ok(())
    }

    /// Every shape in the base frame, given the frame poses from [`Chain::forward`]:
    /// `(link index into self.links, shape)`.
    ///
    /// # Errors
    /// [`Error::FrameIndex`] if `poses` is shorter than a drawn link's frame index.
    pub fn placed(&self, base_from_frames: &[Isometry3<f64>]) -> Result<Vec<(usize, Shape)>> {
        let mut out = Vec::new();
        for (i, link) in self.links.iter().enumerate() {
            let Some(pose) = base_from_frames.get(link.frame) else {
                return Err(Error::FrameIndex {
                    index: link.frame,
                    count: base_from_frames.len(),
                });
            };
            out.extend(link.shapes.iter().map(|s| (i, s.transformed(pose))));
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gen3::{Gen3, gen3};

    #[test]
    fn gen3_capsules_join_consecutive_joints() {
        let arm = Gen3::new().unwrap();
        assert_eq!(arm.visual.links.len(), 8);
        let q = [0.3, 0.5, -0.4, 1.2, 0.2, -0.8, 0.6];
        let poses = arm.chain.forward(&q).unwrap();
        let placed = arm.visual.placed(&poses).unwrap();
        assert_eq!(placed.len(), 8);
        for (k, (link, shape)) in placed.iter().enumerate() {
            let Shape::Capsule {
                start,
                end,
                radius_m,
            } = shape
            else {
                panic!("capsule expected");
            };
            // Each capsule runs from its link's origin to the next frame's origin.
            let frame = arm.visual.links[*link].frame;
            assert_eq!(frame, k);
            assert!((start.coords - poses[k].translation.vector).norm() < 1e-12);
            assert!((end.coords - poses[k + 1].translation.vector).norm() < 1e-12);
            assert!((0.03..=0.05).contains(radius_m));
        }
        // The drawn arm is as long as the kinematic one: 1.1874 m straight up at zero.
        let zero = arm.chain.forward(&[0.0; 7]).unwrap();
        let top = arm
            .visual
            .placed(&zero)
            .unwrap()
            .iter()
            .fold(0.0_f64, |m, (_, s)| match s {
                Shape::Capsule { end, .. } => m.max(end.z),
                Shape::Cuboid { .. } => m,
            });
        assert!((top - 1.1874).abs() < 1e-3);
    }

    #[test]
    fn shapes_can_be_added_and_bad_tables_are_refused() {
        let chain = gen3().unwrap();
        let mut model = VisualModel::from_chain(&chain, &[("ForeArm_Link", 0.04)]).unwrap();
        let tool = Shape::Cuboid {
            frame_from_box: Isometry3::translation(0.0, 0.0, 0.05),
            half_extents_m: Vector3::new(0.01, 0.01, 0.05),
        };
        model.add_shape(&chain, 8, tool, [0.6, 0.4, 0.2]).unwrap();
        assert_eq!(model.links.len(), 2);
        assert_eq!(model.links[1].name, "EndEffector_Link");
        let poses = chain.forward(&[0.0; 7]).unwrap();
        let placed = model.placed(&poses).unwrap();
        let Shape::Cuboid { frame_from_box, .. } = placed[1].1 else {
            panic!("cuboid expected");
        };
        // The flange faces up at zero, so the box centre is 5 cm above the effector.
        assert!((frame_from_box.translation.vector.z - (1.1874 + 0.05)).abs() < 1e-3);
        assert!(model.placed(&poses[..3]).is_err());
        assert!(model.add_shape(&chain, 42, tool, [0.0; 3]).is_err());
        let flat = Shape::Cuboid {
            frame_from_box: Isometry3::identity(),
            half_extents_m: Vector3::new(0.01, 0.0, 0.05),
        };
        assert!(model.add_shape(&chain, 2, flat, [0.0; 3]).is_err());
        assert!(VisualModel::from_chain(&chain, &[("Elbow", 0.04)]).is_err());
        assert!(VisualModel::from_chain(&chain, &[("ForeArm_Link", -0.04)]).is_err());
    }
}
