//! VGS-IL through the public API: the score's and the objective's signs, every score form
//! learning the synthetic approaching pair, the oracle, the keypoint warm-up, `init`,
//! `resume`, non-finite losses and parameter validation.
// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use std::path::PathBuf;

use common::{first_frame_ranking, options, small_config, small_params, t1, tmp};
use geotask_geometry::{AdmissibleSpace, ConstraintKind};
use geotask_taskfn::{DeviceChoice, TaskFunction, to_vec};
use geotask_trainers::synthetic::{SyntheticParams, approaching_pair};
use geotask_trainers::vgsil::{
    ErrorScale, ScoreForm, demo_objectives, latest_checkpoint, score, selection_objective,
    weighted_error,
};
use geotask_trainers::{Error, InMaxEnt, RunOptions, VgsIlParams, train};

#[test]
fn score_rises_when_the_weighted_error_falls() {
    let norms = t1(&[0.5, 0.1]).detach();
    let next = t1(&[0.3, 0.1]).detach();
    // Weight on instance 0, whose error falls from 0.5 to 0.3: positive score.
    let g = t1(&[0.9, 0.1]);
    let r = score(
        weighted_error(g.clone(), norms.clone(), 10.0),
        weighted_error(g.clone(), next.clone(), 10.0),
    );
    let rv = r.clone().into_scalar::<f32>();
    assert!(rv > 0.0);
    // d r / d g_0 > 0: more weight on the falling error raises the score.
    let grads = r.backward();
    let dg = to_vec(g.grad(&grads).unwrap()).unwrap();
    assert!(dg[0] > 0.0 && dg[1].abs() < 1e-6);
    // Eq. 5.15 form: 2 / (1 + exp(beta (err_{t+1} - err_t))) - 1.
    let (e0, e1) = (10.0 * (0.9 * 0.5 + 0.01), 10.0 * (0.9 * 0.3 + 0.01));
    let eq = 2.0 / (1.0 + f64::exp(e1 - e0)) - 1.0;
    assert!((f64::from(rv) - eq).abs() < 1e-5);
}

#[test]
fn the_selection_objective_prefers_a_falling_error() {
    let im = InMaxEnt::default();
    // Instance 0 falls steadily, instance 1 is constant, instance 2 rises.
    let norms: Vec<Vec<f64>> = (0..10)
        .map(|t| vec![1.0 - 0.05 * t as f64, 0.5, 0.2 + 0.05 * t as f64])
        .collect();
    let pick = |j: usize| -> Vec<Vec<f64>> {
        (0..10)
            .map(|_| (0..3).map(|k| if k == j { 1.0 } else { 0.0 }).collect())
            .collect()
    };
    let obj = |j| {
        selection_objective(&im, 20.0, &norms, &pick(j))
            .unwrap()
            .unwrap()
    };
    let (falling, constant, rising) = (obj(0), obj(1), obj(2));
    assert_eq!(falling.2, 9);
    assert!(falling.1 > 0.0 && constant.1 == 0.0 && rising.1 < 0.0);
    assert!(falling.0 > constant.0 && constant.0 > rising.0);
    // Frames without weights are skipped; none at all gives None.
    let mut partial = pick(0);
    partial[5].clear();
    assert_eq!(
        selection_objective(&im, 20.0, &norms, &partial)
            .unwrap()
            .unwrap()
            .2,
        7
    );
    assert!(
        selection_objective(&im, 20.0, &norms, &vec![vec![]; 10])
            .unwrap()
            .is_none()
    );
}

#[test]
fn the_approaching_pair_out_earns_the_uniform_selection_on_a_demo() {
    let sp = SyntheticParams::default();
    let (demo, truth) = approaching_pair(&sp).unwrap();
    let kind = geotask_geometry::ConstraintKind::PointToPoint;
    let admissible = geotask_geometry::AdmissibleParams::default();
    let spaces: Vec<_> = demo
        .frames
        .iter()
        .map(|f| {
            geotask_geometry::AdmissibleSpace::build(
                kind,
                f.points.len(),
                f.segments.len(),
                &admissible,
            )
        })
        .collect();
    let truth_w: Vec<Vec<f64>> = spaces
        .iter()
        .zip(&truth)
        .map(|(s, pair)| {
            s.pairs()
                .iter()
                .map(|p| f64::from(u8::from(p == pair)))
                .collect()
        })
        .collect();
    let uniform: Vec<Vec<f64>> = spaces
        .iter()
        .map(|s| vec![1.0 / s.len() as f64; s.len()])
        .collect();
    let beta20 = VgsIlParams {
        beta: 20.0,
        ..VgsIlParams::default()
    };
    let (t_thesis, t_matched) =
        demo_objectives(kind, &demo, &admissible, &beta20, &truth_w).unwrap();
    let (u_thesis, u_matched) =
        demo_objectives(kind, &demo, &admissible, &beta20, &uniform).unwrap();
    let (t_thesis, u_thesis) = (t_thesis.unwrap(), u_thesis.unwrap());
    let (t_matched, u_matched) = (t_matched.unwrap(), u_matched.unwrap());
    assert!(t_thesis.0 > u_thesis.0, "{t_thesis:?} vs {u_thesis:?}");
    assert!(t_matched.0 > u_matched.0, "{t_matched:?} vs {u_matched:?}");
    // Every transition counts for the thesis form; the matched form needs the pair matched.
    assert_eq!(t_thesis.2, demo.frames.len() - 1);
    assert!(t_matched.2 >= 1 && t_matched.2 < demo.frames.len());
}

#[test]
fn the_log_error_prefers_the_pair_that_closes() {
    // Two fixed selections over the same motion: a pair that closes from 0.5 to 0.01 and
    // one that falls by the same amount from 1.0 to 0.51 (a static point beyond the goal).
    // The linear error scores them equally; the log error prefers the one that closes.
    let steps = 40;
    let series = |from: f64, to: f64| -> Vec<Vec<f64>> {
        (0..=steps)
            .map(|t| vec![from + (to - from) * t as f64 / steps as f64])
            .collect()
    };
    let (closing, beyond) = (series(0.5, 0.01), series(1.0, 0.51));
    let one = vec![vec![1.0]; steps + 1];
    let im = InMaxEnt::default();
    let objective = |norms: &[Vec<f64>], error: ErrorScale, beta: f64| {
        let e: Vec<Vec<f64>> = norms
            .iter()
            .map(|n| n.iter().map(|&x| error.apply(x, 0.005)).collect())
            .collect();
        selection_objective(&im, beta, &e, &one).unwrap().unwrap().0
    };
    let lin = (
        objective(&closing, ErrorScale::Linear, 20.0),
        objective(&beyond, ErrorScale::Linear, 20.0),
    );
    assert!((lin.0 - lin.1).abs() < 1e-9, "{lin:?}");
    let log = (
        objective(&closing, ErrorScale::Log, 20.0),
        objective(&beyond, ErrorScale::Log, 20.0),
    );
    assert!(log.0 > log.1 + 0.05, "{log:?}");
    #[cfg(feature = "clap")]
    {
        use clap::ValueEnum;
        assert_eq!(ErrorScale::from_str("log", false), Ok(ErrorScale::Log));
        assert!(ErrorScale::from_str("cubic", false).is_err());
    }
    assert!(
        VgsIlParams {
            log_floor: 0.0,
            ..VgsIlParams::default()
        }
        .validate()
        .is_err()
    );
}

#[test]
fn vgsil_learns_the_approaching_pair() {
    // Every score form must find it, and the goal term must not lose it.
    use geotask_trainers::vgsil::ExpectedFit::{Expectation, Posterior, TopSet};
    for (form, goal_weight, fit) in [
        (ScoreForm::Matched, 0.0, Expectation),
        (ScoreForm::Thesis, 0.0, Expectation),
        (ScoreForm::Matched, 1.0, Expectation),
        (ScoreForm::Expected, 0.0, Expectation),
        (ScoreForm::Tracked, 0.0, Expectation),
        // Marker for the library defaults (tracked, log error, beta 100, alpha_gcr 1, tilt
        // 0.05, flow correspondences), and the to-goal form on them, with each fit.
        (ScoreForm::Tracked, -1.0, Expectation),
        (ScoreForm::ToGoal, -1.0, Expectation),
        (ScoreForm::ToGoal, -1.0, Posterior),
        (ScoreForm::ToGoal, -1.0, TopSet),
    ] {
        let sp = SyntheticParams::default();
        let (demo, _) = approaching_pair(&sp).unwrap();
        let (held_out, truth) = approaching_pair(&SyntheticParams {
            motion_seed: 99,
            frames: 60,
            ..sp.clone()
        })
        .unwrap();
        let out = tmp(&format!("learn-{form:?}-{goal_weight}-{fit:?}"));
        let params = if goal_weight < 0.0 {
            VgsIlParams {
                score: form,
                fit,
                learning_rate: 1e-2,
                epochs: 12,
                patience: 0,
                seed: 5,
                ..VgsIlParams::default()
            }
        } else {
            VgsIlParams {
                score: form,
                goal_weight,
                ..small_params(12)
            }
        };
        let report = train(
            &[demo],
            small_config(sp.dim),
            &params,
            &options(out.clone(), false),
        )
        .unwrap();
        assert_eq!(report.epochs, 12);
        assert!(out.join("curves.csv").exists());
        #[cfg(feature = "io")]
        assert!(out.join("curves.png").exists());
        let f = TaskFunction::load(&out, DeviceChoice::Ndarray).unwrap();
        let acc = common::top1_accuracy(&f, &held_out.frames, &truth);
        assert!(
            acc >= 0.95,
            "{form:?}, goal {goal_weight}, {fit:?}: held-out top-1 accuracy {acc}; history {:?}",
            report.history
        );
        std::fs::remove_dir_all(&out).unwrap();
    }
}

#[test]
fn the_oracle_learns_the_truth_and_refuses_demos_without_it() {
    let sp = SyntheticParams::default();
    let (mut demo, truth) = approaching_pair(&sp).unwrap();
    let config = small_config(sp.dim);
    let params = VgsIlParams {
        score: ScoreForm::Oracle,
        ..small_params(6)
    };
    let out = tmp("oracle");
    let refused = train(
        &[demo.clone()],
        config.clone(),
        &params,
        &options(out.clone(), false),
    );
    assert!(
        matches!(&refused, Err(Error::Invalid { detail, .. }) if detail.contains("ground truth")),
        "{refused:?}"
    );
    let admissible =
        geotask_geometry::AdmissibleParams::new(config.max_keypoints, config.max_segments).unwrap();
    demo.truth = demo
        .frames
        .iter()
        .zip(&truth)
        .map(|(f, pair)| {
            let space = AdmissibleSpace::build(
                ConstraintKind::PointToPoint,
                f.points.len(),
                0,
                &admissible,
            );
            space
                .pairs()
                .iter()
                .position(|p| p == pair)
                .into_iter()
                .collect()
        })
        .collect();
    assert!(demo.truth.iter().all(|t| t.len() == 1));
    train(
        &[demo.clone()],
        config,
        &params,
        &options(out.clone(), false),
    )
    .unwrap();
    let f = TaskFunction::load(&out, DeviceChoice::Ndarray).unwrap();
    let acc = common::top1_accuracy(&f, &demo.frames, &truth);
    assert!(acc >= 0.95, "oracle top-1 accuracy on its own demo {acc}");
    // Ground truth of the wrong length is refused.
    demo.truth.pop();
    assert!(matches!(demo.validate(), Err(Error::Invalid { .. })));
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn a_warm_up_over_every_keypoint_changes_nothing_and_a_smaller_one_does() {
    // What the session-6 default relies on: at `max_keypoints <= warmup_keypoints` (the
    // 40-keypoint protocol) the warm-up is bit-for-bit a no-op; below it, it is active.
    let sp = SyntheticParams {
        frames: 12,
        ..SyntheticParams::default()
    };
    let (demo, _) = approaching_pair(&sp).unwrap();
    let tracked = |warmup_keypoints: usize, warmup_epochs: usize| VgsIlParams {
        score: ScoreForm::Tracked,
        error: ErrorScale::Log,
        beta: 100.0,
        tilt: 0.05,
        warmup_keypoints,
        warmup_epochs,
        ..small_params(2)
    };
    let first_b = |name: &str, params: &VgsIlParams| {
        let out = tmp(name);
        train(
            std::slice::from_ref(&demo),
            small_config(sp.dim),
            params,
            &options(out.clone(), false),
        )
        .unwrap();
        let bits: Vec<u32> = first_frame_ranking(&out, &demo)
            .iter()
            .map(|i| i.b.to_bits())
            .collect();
        std::fs::remove_dir_all(&out).unwrap();
        bits
    };
    let off = first_b("warm-off", &tracked(0, 0));
    assert_eq!(off, first_b("warm-all", &tracked(sp.points, 2)));
    assert_ne!(off, first_b("warm-three", &tracked(3, 2)));
}

#[test]
fn init_starts_from_the_given_weights() {
    let sp = SyntheticParams {
        frames: 12,
        ..SyntheticParams::default()
    };
    let (demo, _) = approaching_pair(&sp).unwrap();
    let a = tmp("init-a");
    let b = tmp("init-b");
    let c = tmp("init-c");
    train(
        std::slice::from_ref(&demo),
        small_config(sp.dim),
        &small_params(2),
        &options(a.clone(), false),
    )
    .unwrap();
    // A vanishing learning rate keeps the start: the run from `a` ends where `a` did, a
    // run from the seed does not.
    let still = VgsIlParams {
        learning_rate: 1e-12,
        ..small_params(1)
    };
    let from = |out: &PathBuf, init: Option<PathBuf>| {
        train(
            std::slice::from_ref(&demo),
            small_config(sp.dim),
            &still,
            &RunOptions {
                init,
                ..options(out.clone(), false)
            },
        )
        .unwrap();
        first_frame_ranking(out, &demo)
    };
    let ra = first_frame_ranking(&a, &demo);
    let rb = from(&b, Some(a.clone()));
    let rc = from(&c, None);
    let gap = |r: &[geotask_taskfn::RankedInstance]| {
        ra.iter()
            .zip(r)
            .map(|(x, y)| (x.b - y.b).abs())
            .fold(0.0f32, f32::max)
    };
    assert!(gap(&rb) < 1e-4, "{}", gap(&rb));
    assert!(gap(&rc) > 1e-3, "{}", gap(&rc));
    for d in [a, b, c] {
        std::fs::remove_dir_all(&d).unwrap();
    }
}

#[test]
fn resumed_run_equals_uninterrupted_run() {
    let sp = SyntheticParams {
        frames: 12,
        ..SyntheticParams::default()
    };
    let (demo, _) = approaching_pair(&sp).unwrap();
    let a = tmp("resume-a");
    let b = tmp("resume-b");
    train(
        std::slice::from_ref(&demo),
        small_config(sp.dim),
        &small_params(3),
        &options(a.clone(), false),
    )
    .unwrap();
    train(
        std::slice::from_ref(&demo),
        small_config(sp.dim),
        &small_params(1),
        &options(b.clone(), false),
    )
    .unwrap();
    let r = train(
        std::slice::from_ref(&demo),
        small_config(sp.dim),
        &small_params(3),
        &options(b.clone(), true),
    )
    .unwrap();
    assert_eq!(r.resumed_after, Some(1));
    assert_eq!(r.epochs, 3);
    let fa = TaskFunction::load(&a, DeviceChoice::Ndarray).unwrap();
    let fb = TaskFunction::load(&b, DeviceChoice::Ndarray).unwrap();
    let ra = fa.rank(&demo.frames[0]).unwrap();
    let rb = fb.rank(&demo.frames[0]).unwrap();
    for (x, y) in ra.instances.iter().zip(&rb.instances) {
        assert_eq!(x.b.to_bits(), y.b.to_bits());
    }
    // Same seed, same bytes: the resumed run's weights file is the uninterrupted one's.
    let weights =
        |d: &std::path::Path| std::fs::read(d.join(geotask_taskfn::WEIGHTS_FILE)).unwrap();
    assert_eq!(weights(&a), weights(&b));
    // Changing a training parameter on resume is refused.
    let mut other = small_params(4);
    other.beta = 3.0;
    assert!(
        train(
            std::slice::from_ref(&demo),
            small_config(sp.dim),
            &other,
            &options(b.clone(), true)
        )
        .is_err()
    );
    std::fs::remove_dir_all(&a).unwrap();
    std::fs::remove_dir_all(&b).unwrap();
}

#[test]
fn non_finite_loss_stops_and_names_the_step() {
    let sp = SyntheticParams {
        frames: 6,
        ..SyntheticParams::default()
    };
    let (demo, _) = approaching_pair(&sp).unwrap();
    let out = tmp("nan");
    train(
        std::slice::from_ref(&demo),
        small_config(sp.dim),
        &small_params(1),
        &options(out.clone(), false),
    )
    .unwrap();
    // An absurd error scale overflows the thesis form's weighted errors to inf - inf.
    let mut params = small_params(2);
    params.beta = 1e39;
    params.score = ScoreForm::Thesis;
    let err = train(
        std::slice::from_ref(&demo),
        small_config(sp.dim),
        &params,
        &options(out.clone(), false),
    )
    .unwrap_err();
    assert!(
        matches!(
            err,
            Error::NonFiniteLoss {
                epoch: 0,
                step: 0,
                ..
            }
        ),
        "{err}"
    );
    // The last good checkpoint is still there.
    assert!(
        latest_checkpoint(&out)
            .unwrap()
            .unwrap()
            .join("model.bpk")
            .exists()
    );
    // Descriptor rows that overflow the encoder's codes stop the step the same way.
    let mut huge = demo.clone();
    for frame in &mut huge.frames {
        for v in &mut frame.rows.values {
            *v = 3e38;
        }
    }
    let err = train(
        std::slice::from_ref(&huge),
        small_config(sp.dim),
        &small_params(1),
        &options(out.clone(), false),
    )
    .unwrap_err();
    assert!(
        matches!(
            err,
            Error::NonFiniteLoss {
                epoch: 0,
                step: 0,
                ..
            }
        ),
        "{err}"
    );
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn params_are_validated() {
    let mut p = VgsIlParams::default();
    assert!(p.validate().is_ok());
    p.beta = f64::NAN;
    assert!(p.validate().is_err());
    let p = VgsIlParams {
        batch: 0,
        ..VgsIlParams::default()
    };
    assert!(p.validate().is_err());
}
