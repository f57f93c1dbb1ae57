//! Unit tests of the VGS-IL module's private pieces (the loss terms, the keypoint warm-up's
//! cut, the tilt, the epoch's windows); the training runs are tested through the public API
//! in `crates/trainers/tests/vgsil.rs`.

use burn::tensor::activation::softmax;
use burn::tensor::{Device, Tensor, TensorData};
use geotask_geometry::{AdmissibleSpace, ConstraintKind};
use geotask_taskfn::{DeviceChoice, EncoderKind, TaskFnConfig, burn, to_vec};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::prepare::{prepare_demos, windows};
use super::terms::{expected_term, int_tensor, warm_restrict};
use super::*;

fn dev() -> Device {
    DeviceChoice::Ndarray.autodiff()
}

fn t1(v: &[f32]) -> Tensor<1> {
    Tensor::<1>::from_data(TensorData::new(v.to_vec(), [v.len()]), &dev()).require_grad()
}

#[test]
fn the_keypoint_warm_up_scores_the_first_keypoints_only() {
    let params = geotask_geometry::AdmissibleParams::new(60, 64).unwrap();
    let pp = AdmissibleSpace::build(ConstraintKind::PointToPoint, 4, 0, &params);
    // Pairs of 4 keypoints: [0,1] [0,2] [0,3] [1,2] [1,3] [2,3]; the first 3 keypoints
    // admit the three pairs without keypoint 3.
    let admitted: Vec<bool> = (0..pp.len()).map(|j| warm_admits(&pp, j, 3)).collect();
    assert_eq!(admitted, [true, true, false, true, false, false]);
    assert!((0..pp.len()).all(|j| warm_admits(&pp, j, 4)));
    assert!(
        !warm_admits(&pp, pp.len(), 4),
        "an instance outside the space"
    );
    let pl = AdmissibleSpace::build(ConstraintKind::PointToLine, 3, 2, &params);
    assert_eq!(
        (0..pl.len()).filter(|&j| warm_admits(&pl, j, 1)).count(),
        2,
        "keypoint 0 with either segment"
    );
    let ll = AdmissibleSpace::build(ConstraintKind::LineToLine, 0, 3, &params);
    assert!((0..ll.len()).all(|j| warm_admits(&ll, j, 0)));
    // The cut keeps each admitted instance's fall with its own logit.
    let ids = [5, 3, 0, 2];
    let falls = [0.5, 0.3, 0.0, 0.2];
    let (kept, b) = warm_restrict(&pp, 3, &ids, &falls, t1(&[5.0, 3.0, 0.0, 2.0]), &dev()).unwrap();
    assert_eq!(kept.as_ref(), &[0.3, 0.0]);
    assert_eq!(to_vec(b).unwrap(), vec![3.0, 0.0]);
    assert!(warm_restrict(&pp, 2, &[5, 4], &[0.1, 0.2], t1(&[0.0, 1.0]), &dev()).is_none());
}

#[test]
fn rsw_and_gcr_have_the_intended_gradients() {
    let b = t1(&[2.0, 0.0, -1.0]);
    let g = softmax(b.clone(), 0);
    let top = int_tensor(
        &top_indices(&to_vec(b.clone().detach()).unwrap(), 1),
        &dev(),
    );
    assert_eq!(top_indices(&[2.0, 0.0, -1.0], 1), vec![0]);
    let grads = rsw(g, top).backward();
    let db = to_vec(b.grad(&grads).unwrap()).unwrap();
    // Raising the top instance's b lowers RSW; raising any other raises it.
    assert!(db[0] < 0.0 && db[1] > 0.0 && db[2] > 0.0);

    let bt = t1(&[1.0, 0.5, 3.0]);
    let bn = t1(&[0.0, 0.5]);
    // Instance 0 of t corresponds to 1 of t+1; instance 1 to 0; instance 2 has no match.
    let ia = int_tensor(&[0, 1], &dev());
    let ib = int_tensor(&[1, 0], &dev());
    let grads = gcr(bt.clone(), bn.clone(), ia, ib).backward();
    let dt = to_vec(bt.grad(&grads).unwrap()).unwrap();
    let dn = to_vec(bn.grad(&grads).unwrap()).unwrap();
    // mean of (1 - 0.5)^2 and (0.5 - 0)^2: d/db_t0 = (1 - 0.5) = 0.5, d/db_t1 = 0.5.
    assert!((dt[0] - 0.5).abs() < 1e-6 && (dt[1] - 0.5).abs() < 1e-6);
    assert!(
        dt[2].abs() < 1e-9,
        "unmatched instances get no GCR gradient"
    );
    assert!((dn[1] + 0.5).abs() < 1e-6 && (dn[0] + 0.5).abs() < 1e-6);
}

#[test]
fn the_tilt_keeps_the_optimum_and_its_gradient_does_not_vanish() {
    // 200 instances with uniform weights; instance 7 falls most.
    let n = 200;
    let mut falls = vec![0.0; n];
    falls[7] = 0.01;
    falls[3] = 0.005;
    let grad_of = |tilt: f64, logits: &[f32]| {
        let params = VgsIlParams {
            tilt,
            ..VgsIlParams::default()
        };
        let b = t1(logits);
        let (term, obj, _) = expected_term(&params, &falls, b.clone(), &dev()).unwrap();
        let loss = f64::from(term.clone().into_scalar::<f32>());
        let db = to_vec(b.grad(&term.backward()).unwrap()).unwrap();
        (loss, obj, db)
    };
    let uniform = vec![0.0f32; n];
    let (_, _, linear) = grad_of(0.0, &uniform);
    let (_, _, tilted) = grad_of(0.05, &uniform);
    // Both push the best instance up (negative gradient of the minimised term) ...
    assert!(linear[7] < 0.0 && tilted[7] < 0.0);
    // ... the tilted one several times more while the weights are spread (measured: 8x here).
    assert!(
        tilted[7] < 4.0 * linear[7],
        "{} vs {}",
        tilted[7],
        linear[7]
    );
    // The same optimum: all weight on the best instance earns the most under both, and the
    // surrogate equals the objective there (up to the e^-20 weight left on the others).
    let mut best = vec![0.0f32; n];
    best[7] = 20.0;
    let mut second = vec![0.0f32; n];
    second[3] = 20.0;
    for tilt in [0.0, 0.05] {
        let (l_best, obj_best, _) = grad_of(tilt, &best);
        let (l_second, _, _) = grad_of(tilt, &second);
        let (l_uniform, _, _) = grad_of(tilt, &uniform);
        assert!(l_best < l_second && l_best < l_uniform, "tilt {tilt}");
        assert!(
            (-l_best - obj_best).abs() < 1e-3,
            "tilt {tilt}: {l_best} vs {obj_best}"
        );
    }
}

#[test]
fn the_posterior_and_top_set_fits_push_the_best_up_whatever_the_weights_favour() {
    // 50 instances; instance 7 falls most, instance 3 next. The network's weights favour 3.
    let n = 50;
    let mut falls = vec![0.0; n];
    falls[7] = 0.01;
    falls[3] = 0.005;
    let mut favour3 = vec![0.0f32; n];
    favour3[3] = 6.0;
    let grad_of = |fit: ExpectedFit, fit_top: usize, logits: &[f32]| {
        let params = VgsIlParams {
            fit,
            fit_top,
            ..VgsIlParams::default()
        };
        let b = t1(logits);
        let (term, _, _) = expected_term(&params, &falls, b.clone(), &dev()).unwrap();
        let loss = f64::from(term.clone().into_scalar::<f32>());
        (loss, to_vec(b.grad(&term.backward()).unwrap()).unwrap())
    };
    // The expectation's tilted target carries the network's prior: with the weights on 3 it
    // pushes 3 up too. The posterior's target is the objective's alone: it pushes 7 up and
    // 3 down.
    let (_, expectation) = grad_of(ExpectedFit::Expectation, 5, &favour3);
    let (_, posterior) = grad_of(ExpectedFit::Posterior, 5, &favour3);
    assert!(
        expectation[7] < 0.0 && expectation[3] < 0.0,
        "{expectation:?}"
    );
    assert!(posterior[7] < 0.0 && posterior[3] > 0.0, "{posterior:?}");
    // The top set {7} pushes 7 up alone; the set {7, 3} is covered by the weight on 3
    // already, so its loss is small and both members are pushed up.
    let (_, top1) = grad_of(ExpectedFit::TopSet, 1, &favour3);
    assert!(top1[7] < 0.0 && top1[3] > 0.0, "{top1:?}");
    let (loss2, top2) = grad_of(ExpectedFit::TopSet, 2, &favour3);
    let (loss1, _) = grad_of(ExpectedFit::TopSet, 1, &favour3);
    assert!(loss2 < loss1 && top2[7] < 0.0 && top2[3] < 0.0, "{top2:?}");
    // The posterior needs a temperature.
    let bad = VgsIlParams {
        fit: ExpectedFit::Posterior,
        tilt: 0.0,
        ..VgsIlParams::default()
    };
    assert!(bad.validate().is_err());
}

fn small_config(dim: usize) -> TaskFnConfig {
    TaskFnConfig::new(ConstraintKind::PointToPoint, EncoderKind::Sift, dim, 0)
        .with_hidden(16)
        .with_layers(2)
}

#[test]
fn windows_cover_the_demo_with_bounded_gaps() {
    let (demo, _) =
        crate::synthetic::approaching_pair(&crate::synthetic::SyntheticParams::default()).unwrap();
    let config = small_config(demo.frames[0].rows.dim);
    let data = prepare_demos(&config, &VgsIlParams::default(), &[demo], &dev()).unwrap();
    let n = data[0].frames.len() - 1;
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    // span 1: consecutive frames, every transition exactly once.
    let w = windows(&data, 4, 1, &mut rng);
    let mut seen = vec![0usize; n];
    for (_, frames) in &w {
        assert!(frames.len() >= 2 && frames.len() <= 5);
        for pair in frames.windows(2) {
            assert_eq!(pair[1], pair[0] + 1);
            seen[pair[0]] += 1;
        }
    }
    assert!(seen.iter().all(|&c| c == 1), "{seen:?}");
    // span 7: increasing frames, gaps in [1, 7], at least n transitions, some gap > 1.
    let w = windows(&data, 4, 7, &mut rng);
    let mut total = 0;
    let mut long = 0;
    for (_, frames) in &w {
        for pair in frames.windows(2) {
            let gap = pair[1] - pair[0];
            assert!((1..=7).contains(&gap) && pair[1] <= n);
            long += usize::from(gap > 1);
            total += 1;
        }
    }
    assert!(
        total >= n && long > 0,
        "{total} transitions, {long} longer than 1"
    );
}
