//! geotask-sim: the simulated world in which the thesis's experiments are measured.
//!
//! A pinhole camera ([`camera`], intrinsics from a ROS `camera_info`, optional plumb-bob
//! distortion) looks at a table on which one of nine tasks ([`task`]) is set up: parametric
//! objects with procedural textures ([`mesh`], [`texture`]), drawn by a software rasteriser
//! ([`raster`]: z-buffer, perspective-correct texturing, Lambert + ambient + directional +
//! spotlight, 2x2 supersampling, sensor noise). A person's hand or the Kinova Gen3 (from
//! `geotask-kinova`) moves the tool ([`world`], [`video`]), under one of the thesis's
//! environmental variations if asked ([`variation`]); every frame comes with its ground
//! truth and the evaluation rule ([`truth`]). [`generate`] writes videos as MCAP demo sets
//! through `geotask-dataset`; [`preview`] draws the ground truth for people.
//!
//! Nothing downstream depends on this crate except through the dataset files and the
//! ground-truth types of [`truth`].
//!
//! ```
//! use geotask_sim::camera::Intrinsics;
//! use geotask_sim::task::TaskName;
//! use geotask_sim::truth::Tolerances;
//! use geotask_sim::video::{Video, VideoKind, VideoSpec};
//! use geotask_sim::world::WorldConfig;
//!
//! let mut world = WorldConfig::new(TaskName::Hammering);
//! world.intrinsics = Intrinsics::new(160, 120, 131.25, 131.25, 79.5, 59.5)?; // small, for the doctest
//! let mut video = Video::new(VideoSpec { frames: 30, ..VideoSpec::new(world, VideoKind::Human) })?;
//! let (frame, truth) = video.frame(29)?;
//! assert_eq!(frame.rgb.len(), 160 * 120 * 3);
//! assert!(truth.success, "a human demonstration ends at the goal");
//! // The evaluation rule: a keypoint on a visible hammer-face corner is correct.
//! let tol = Tolerances::for_width(160)?;
//! let corner = truth.points.iter().find(|p| p.part == "hammer-face" && p.visible).unwrap();
//! assert!(tol.keypoint_correct(&truth, "hammer-face", corner.u_px + 1.0, corner.v_px));
//! # Ok::<(), geotask_sim::Error>(())
//! ```

pub mod camera;
pub mod error;
pub mod generate;
pub mod mesh;
pub mod preview;
pub mod raster;
pub mod task;
pub mod texture;
pub mod truth;
pub mod variation;
pub mod video;
pub mod world;

pub use error::{Error, Result};
