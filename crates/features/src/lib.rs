//! Image features for geotask (thesis 5.4.2 and 7.2.2; DECISIONS §8-§10): everything later
//! stages know about a frame comes from here.
//!
//! - [`Orb`]: oriented FAST-9 keypoints (scale pyramid, Harris ranking, intensity-centroid
//!   orientation) with 256-bit rotated BRIEF descriptors, OpenCV's defaults, pure Rust;
//!   [`fast9`] alone for FAST corners.
//! - [`LineDetector`]: LSD-style line segments with subpixel endpoints, longest first.
//! - [`PatchExtractor`] / [`FrameFeatures`]: the per-frame record of normalised points
//!   (eq. 7.1) and fixed-size patches (20x20 at 640x480) around keypoints and segment
//!   endpoints.
//! - [`brief_bits_f32`] and [`sift_descriptor`]: hand-crafted node descriptors for the
//!   ORB-graph and SIFT-graph baselines.
//! - [`match_hamming`] / [`match_l2`]: brute-force matching with cross-check and ratio test.
//! - [`KltTracker`]: pyramidal Lucas-Kanade point tracking with a forward-backward check;
//!   [`track_line`]: moving-edge tracking of a straight edge (ViSP's `vpMeLine`).
//! - [`correspond`]: frame-to-frame correspondence of a frame's features — the candidates'
//!   choice ([`KeypointSelection`]), matching within a spatial gate ([`match_frames`]), KLT
//!   flow of the features ([`correspond::flow()`]) and its re-association with the next
//!   frame's detections, positions carried through many frames ([`correspond::carry()`]).
//! - [`eval`]: the homography repeatability / matching-score protocol;
//!   [`draw_overlay`] for inspection images, on the workspace's one set of drawing
//!   primitives ([`overlay`]: antialiased thick lines, rings, discs) and the plot font
//!   ([`plot`]).
//!
//! Images arrive as [`image::GrayImage`] (or any [`image::DynamicImage`] through
//! [`to_gray`]); sizes past [`MAX_IMAGE_SIDE`] / [`MAX_IMAGE_PIXELS`] are refused with
//! [`Error::ImageTooLarge`]. Every operation is deterministic: the same image gives the same
//! keypoints and bits.
//!
//! ```
//! use geotask_features::{Orb, OrbParams, match_hamming, MatchParams, synthetic};
//!
//! let img = synthetic::texture(320, 240, 1);
//! let orb = Orb::new(OrbParams::default())?;
//! let (keypoints, descriptors) = orb.detect_and_describe(&img)?;
//! assert_eq!(keypoints.len(), descriptors.len());
//! assert!(!keypoints.is_empty());
//! // An image matched against itself: every cross-checked match is the identity.
//! let matches = match_hamming(&descriptors, &descriptors, &MatchParams::default())?;
//! assert!(matches.iter().all(|m| m.query == m.train));
//! # Ok::<(), geotask_features::Error>(())
//! ```

pub mod correspond;
mod error;
pub mod eval;
pub mod fast;
mod gray;
mod imgproc;
mod klt;
mod lsd;
mod matching;
mod moving_edge;
mod orb;
pub mod overlay;
mod patch;
pub mod plot;
pub mod synthetic;

pub use correspond::{Flow, KeypointSelection, MatchGate, Matches, match_frames, select_features};
pub use error::{Error, Result};
pub use fast::{Corner, fast9};
pub use gray::{MAX_IMAGE_PIXELS, MAX_IMAGE_SIDE, check_size, load_gray, rgb_to_gray, to_gray};
pub use klt::{KltParams, KltPyramid, KltTracker, OPENCV_EIGEN_SCALE, Track, TrackStatus};
pub use lsd::{LineDetector, LsdParams, Segment};
pub use matching::{Match, MatchParams, match_hamming, match_l2};
pub use moving_edge::{LineTrack, MovingEdgeParams, track_line};
pub use orb::{DESCRIPTOR_BITS, DESCRIPTOR_BYTES, Descriptor, Keypoint, Orb, OrbParams};
pub use overlay::{draw_overlay, save_png_atomic};
pub use patch::{
    FeatureExtractor, FrameFeatures, KeypointRecord, Patch, PatchColour, PatchExtractor,
    REFERENCE_PATCH_SIDE_PX, SIFT_DESCRIPTOR_LEN, SegmentRecord, brief_bits_f32, sift_descriptor,
};
