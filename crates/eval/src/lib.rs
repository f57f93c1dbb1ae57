//! geotask-eval: the one crate that judges against the simulator's ground truth (thesis
//! 5.5, Table 5.1).
//!
//! - [`judge`]: whether a selected instance is correct ([`judge()`], [`coincident_pp`]) and
//!   the parsed per-frame truth of a video ([`truths_of`]).
//! - [`selection`]: ground-truth selections: the reachable share, uniform weights on the
//!   correct instances, the oracle's correct sets.
//! - [`metrics`]: Acc and ConAcc of a task function on a video.
//! - [`run`]: a trained run evaluated on videos ([`evaluate_run`] -> [`EvalReport`]).
//! - [`tracks`], [`goal`]: diagnostics of tracked pairs and of the to-goal ranking.
//! - [`hand_tracking`]: the hand-tracking baseline of Table 5.1 (N ground-truth pairs chosen
//!   on frame 0, followed by KLT).
//! - [`candidates`]: what a video's candidates offer before training ([`measure_candidates`]).
//! - [`overlay`]: the top instances drawn on the frames (Fig. 5.12).
//! - [`pixel`]: a Chapter 3 pixel run's relevance against the tool's progress to its goal.
//!
//! It does not define the correctness of one keypoint or segment (the sim crate's
//! `truth::Tolerances` does), train, or format text for people (xtask does).
//!
//! ```
//! use geotask_eval::lag2_autocorrelation;
//!
//! // A consistent selection gives a smooth error series: ConAcc near 1.
//! let smooth: Vec<f64> = (0..100).map(|t| (t as f64 * 0.05).sin()).collect();
//! assert!(lag2_autocorrelation(&smooth).is_some_and(|c| c > 0.9));
//! ```

pub mod candidates;
mod error;
#[cfg(test)]
mod fixture;
pub mod goal;
pub mod hand_tracking;
pub mod judge;
pub mod metrics;
pub mod overlay;
pub mod pixel;
pub mod run;
pub mod selection;
pub mod tracks;

pub use candidates::{CandidateOptions, CandidatesVideo, TrackOptions, measure_candidates};
pub use error::{Error, Result};
pub use goal::{GoalRanking, GoalRankings, TENTHS, goal_rankings};
pub use hand_tracking::{
    DEFAULT_PAIRS, HandTrackingOptions, HandTrackingReport, HandTrackingVideo, hand_track,
    hand_track_videos,
};
pub use judge::{coincident_pp, judge, truths_of};
pub use metrics::{Judge, KEPT_PER_FRAME, VideoEval, evaluate_video, lag2_autocorrelation};
pub use run::{EvalOptions, EvalReport, OverlayOptions, VideoReport, evaluate_run};
pub use selection::{oracle_truth, reachable_share, truth_weights};
pub use tracks::{MatchingStats, TrackedPairs, matching_stats, track_ids, tracked_pairs};
