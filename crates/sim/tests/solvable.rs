//! The tasks are solvable from features: on rendered 640x480 human-video frames the project's
//! ORB detector finds a keypoint within the correctness radius (12 px) of every visible
//! task-relevant point part in at least 80% of the frames where that part is visible, and the
//! segment detector finds a segment along a visible task-relevant edge (tolerances of
//! `truth::Tolerances`) in at least 60% of the frames where the edge is visible.

use geotask_features::{LineDetector, LsdParams, Orb, OrbParams, rgb_to_gray};
use geotask_sim::task::TaskName;
use geotask_sim::truth::Tolerances;
use geotask_sim::video::{Video, VideoKind, VideoSpec};
use geotask_sim::world::WorldConfig;

const FRAMES: [usize; 5] = [0, 15, 30, 45, 59];

#[test]
fn every_task_is_solvable_from_orb_keypoints_and_segments() {
    let orb = Orb::new(OrbParams::default()).unwrap();
    let lsd = LineDetector::new(LsdParams::default()).unwrap();
    let tol = Tolerances::default();
    let mut failures = Vec::new();
    for task in TaskName::ALL {
        let mut config = WorldConfig::new(task);
        config.seed = 11;
        let mut video = Video::new(VideoSpec {
            frames: 60,
            ..VideoSpec::new(config, VideoKind::Human)
        })
        .unwrap();
        let parts: Vec<String> = video
            .world
            .task
            .points
            .iter()
            .map(|p| p.name.clone())
            .collect();
        let edges: Vec<String> = video
            .world
            .task
            .edges
            .iter()
            .map(|p| p.name.clone())
            .collect();
        let mut point_hits = vec![(0usize, 0usize); parts.len()];
        let mut edge_hits = vec![(0usize, 0usize); edges.len()];
        for &i in &FRAMES {
            let (frame, truth) = video.frame(i).unwrap();
            let gray = rgb_to_gray(&frame.to_image());
            let keypoints = orb.detect(&gray).unwrap();
            for (k, part) in parts.iter().enumerate() {
                if truth.points.iter().any(|p| &p.part == part && p.visible) {
                    point_hits[k].1 += 1;
                    if keypoints.iter().any(|kp| {
                        tol.keypoint_correct(&truth, part, f64::from(kp.x), f64::from(kp.y))
                    }) {
                        point_hits[k].0 += 1;
                    }
                }
            }
            if !edges.is_empty() {
                let segments = lsd.detect(&gray).unwrap();
                for (k, part) in edges.iter().enumerate() {
                    if truth.segments.iter().any(|s| &s.part == part && s.visible) {
                        edge_hits[k].1 += 1;
                        let found = segments.iter().any(|s| {
                            tol.segment_correct(
                                &truth,
                                part,
                                [f64::from(s.x0), f64::from(s.y0)],
                                [f64::from(s.x1), f64::from(s.y1)],
                            )
                        });
                        if found {
                            edge_hits[k].0 += 1;
                        } else if std::env::var("SIM_DEBUG").is_ok() {
                            for t in truth
                                .segments
                                .iter()
                                .filter(|s| &s.part == part && s.visible)
                            {
                                let m = |p: [f64; 2]| {
                                    segments
                                        .iter()
                                        .map(|s| {
                                            (f64::from(s.x0) - p[0])
                                                .hypot(f64::from(s.y0) - p[1])
                                                .min(
                                                    (f64::from(s.x1) - p[0])
                                                        .hypot(f64::from(s.y1) - p[1]),
                                                )
                                        })
                                        .fold(f64::MAX, f64::min)
                                };
                                println!(
                                    "  miss {part} {:?} nearest endpoint {:.1} {:.1}",
                                    t.endpoints_px,
                                    m(t.endpoints_px[0]),
                                    m(t.endpoints_px[1])
                                );
                            }
                        }
                    }
                }
            }
        }
        for (k, (hit, seen)) in point_hits.iter().enumerate() {
            println!("{task:>13} point {:<20} {hit}/{seen}", parts[k]);
            if *seen > 0 && (*hit as f64) < 0.8 * *seen as f64 {
                failures.push(format!(
                    "{task}: point {} found in {hit}/{seen} frames",
                    parts[k]
                ));
            }
        }
        for (k, (hit, seen)) in edge_hits.iter().enumerate() {
            println!("{task:>13} edge  {:<20} {hit}/{seen}", edges[k]);
            if *seen > 0 && (*hit as f64) < 0.6 * *seen as f64 {
                failures.push(format!(
                    "{task}: edge {} found in {hit}/{seen} frames",
                    edges[k]
                ));
            }
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}
