//! Unit tests of CoVGS-IL's pieces: the momentum update's arithmetic, the phase pairing, the
//! cosine and the parameters' validation (the training runs: `crates/trainers/tests/covgs.rs`).

use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::{Tensor, TensorData};
use geotask_geometry::ConstraintKind;
use geotask_taskfn::{DeviceChoice, EncoderKind, TaskFnConfig, TaskFnModel, burn, to_vec};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::*;

/// Every float parameter's values, in visiting order.
struct Values(Vec<Vec<f32>>);

impl ModuleVisitor for Values {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let v = param.val();
        let n = v.shape().num_elements();
        self.0.push(to_vec(v.reshape([n])).unwrap());
    }
}

fn values(m: &TaskFnModel) -> Vec<Vec<f32>> {
    let mut v = Values(Vec::new());
    m.visit(&mut v);
    v.0
}

fn config() -> TaskFnConfig {
    TaskFnConfig::new(ConstraintKind::PointToPoint, EncoderKind::Sift, 16, 0)
        .with_hidden(8)
        .with_layers(1)
}

#[test]
fn the_momentum_update_blends_every_parameter() {
    let device = DeviceChoice::Ndarray.autodiff();
    let theta = TaskFnModel::new(&config(), 1, &device);
    let sim = TaskFnModel::new(&config(), 2, &device);
    let (a, b) = (values(&theta), values(&sim));
    assert!(a != b, "two seeds, two networks");
    let blended = momentum_update(theta, &sim, 0.75).unwrap();
    let c = values(&blended);
    assert_eq!(c.len(), a.len());
    let mut checked = 0;
    for ((x, y), z) in a.iter().zip(&b).zip(&c) {
        for ((x, y), z) in x.iter().zip(y).zip(z) {
            let want = 0.75 * x + 0.25 * y;
            assert!(
                (z - want).abs() <= 1e-6 * (1.0 + want.abs()),
                "{z} vs {want}"
            );
            checked += 1;
        }
    }
    assert!(checked > 100, "{checked} weights");
    // The blend of a network with itself is itself.
    let same = momentum_update(blended.clone(), &blended, 0.3).unwrap();
    for (x, y) in values(&same).iter().flatten().zip(c.iter().flatten()) {
        assert!((x - y).abs() <= 1e-6 * (1.0 + y.abs()));
    }
    // A network of other sizes is refused.
    let other = TaskFnModel::new(&config().with_hidden(4), 2, &device);
    assert!(momentum_update(same, &other, 0.5).is_err());
}

#[test]
fn phase_pairs_join_two_objects_at_the_same_phase() {
    // Object 0: demos 0 (11 frames) and 1 (21); object 1: demo 2 (41); object 2: demo 3 (6).
    let objects = vec![vec![(0, 11), (1, 21)], vec![(2, 41)], vec![(3, 6)]];
    let object_of = |d: usize| match d {
        0 | 1 => 0,
        2 => 1,
        _ => 2,
    };
    let frames = |d: usize| [11, 21, 41, 6][d];
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let pairs = phase_pairs(&objects, 400, &mut rng);
    assert_eq!(pairs.len(), 400);
    let mut seen = [[0usize; 3]; 3];
    for &((da, ta), (db, tb)) in &pairs {
        let (oa, ob) = (object_of(da), object_of(db));
        assert_ne!(oa, ob, "a pair joins two different objects");
        assert!(ta < frames(da) && tb < frames(db));
        let ua = ta as f64 / (frames(da) - 1) as f64;
        let ub = tb as f64 / (frames(db) - 1) as f64;
        // Rounded to frames: within half a frame of the coarser demo.
        let tol = 0.5 / (frames(da).min(frames(db)) - 1) as f64 + 0.5 / 40.0;
        assert!((ua - ub).abs() <= tol, "phases {ua} {ub}");
        seen[oa][ob] += 1;
    }
    // Every ordered pair of objects is drawn.
    for (a, row) in seen.iter().enumerate() {
        for (b, &n) in row.iter().enumerate() {
            assert!(a == b || n > 10, "{seen:?}");
        }
    }
    // Seeded: the same stream, the same pairs; one object gives none.
    assert_eq!(
        pairs,
        phase_pairs(&objects, 400, &mut ChaCha8Rng::seed_from_u64(4))
    );
    assert!(phase_pairs(&objects[..1], 5, &mut rng).is_empty());
}

#[test]
fn the_cosine_is_the_normalised_dot_product() {
    let device = DeviceChoice::Ndarray.autodiff();
    let t = |v: &[f32]| Tensor::<1>::from_data(TensorData::new(v.to_vec(), [v.len()]), &device);
    let c = |a: &[f32], b: &[f32]| to_vec(cosine(t(a), t(b))).unwrap()[0];
    assert!((c(&[1.0, 0.0], &[3.0, 0.0]) - 1.0).abs() < 1e-6);
    assert!(c(&[1.0, 0.0], &[0.0, 2.0]).abs() < 1e-6);
    assert!((c(&[1.0, 1.0], &[-2.0, -2.0]) + 1.0).abs() < 1e-6);
    assert!((c(&[3.0, 4.0], &[4.0, 3.0]) - 24.0 / 25.0).abs() < 1e-6);
    assert!(c(&[0.0, 0.0], &[1.0, 0.0]).is_finite(), "a zero vector");
}

#[test]
fn params_are_validated() {
    assert!(CovgsParams::default().validate().is_ok());
    let bad = [
        CovgsParams {
            n1: 0,
            ..CovgsParams::default()
        },
        CovgsParams {
            momentum: 1.0,
            ..CovgsParams::default()
        },
        CovgsParams {
            momentum: 0.0,
            ..CovgsParams::default()
        },
        CovgsParams {
            momentum: f64::NAN,
            ..CovgsParams::default()
        },
        CovgsParams {
            sim_weight: 0.0,
            ..CovgsParams::default()
        },
        CovgsParams {
            sim_weight: f64::INFINITY,
            ..CovgsParams::default()
        },
        CovgsParams {
            sim_batch: 0,
            ..CovgsParams::default()
        },
        CovgsParams {
            n2: 100_001,
            ..CovgsParams::default()
        },
    ];
    for p in bad {
        assert!(
            matches!(p.validate(), Err(crate::Error::OutOfRange { .. })),
            "{p:?}"
        );
    }
    // N2 = 0 is the ablation (no similarity phase), not an error.
    assert!(
        CovgsParams {
            n2: 0,
            ..CovgsParams::default()
        }
        .validate()
        .is_ok()
    );
}
