//! CoVGS-IL through the public API: the similarity phase raises the cross-object similarity
//! of a synthetic category's task embeddings (against the same run without it), a resumed
//! run is bit-identical, and bad input is refused by type.
// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

#[allow(dead_code)]
mod common;

use common::{options, small_config, small_params, tmp};
use geotask_taskfn::{DeviceChoice, TaskFunction};
use geotask_trainers::covgs::{CovgsParams, train_covgs};
use geotask_trainers::synthetic::{SyntheticParams, approaching_pair};
use geotask_trainers::{Demo, Error};

/// A synthetic category: `objects` objects (each its own appearances), `demos` demos each
/// of `frames` frames (each its own motion).
fn category(objects: usize, demos: usize, frames: usize) -> Vec<Vec<Demo>> {
    (0..objects)
        .map(|k| {
            (0..demos)
                .map(|d| {
                    let sp = SyntheticParams {
                        frames,
                        appearance_seed: 10 + k as u64,
                        motion_seed: 100 + (k * demos + d) as u64,
                        ..SyntheticParams::default()
                    };
                    let (mut demo, _) = approaching_pair(&sp).unwrap();
                    demo.name = format!("object {k} demo {d}");
                    demo
                })
                .collect()
        })
        .collect()
}

#[test]
fn the_similarity_phase_raises_the_cross_object_similarity() {
    let objects = category(3, 1, 24);
    let config = small_config(SyntheticParams::default().dim);
    let params = small_params(6);
    let covgs = CovgsParams {
        n1: 3,
        n2: 3,
        ..CovgsParams::default()
    };
    let out = tmp("covgs-sim");
    let with = train_covgs(
        &objects,
        config.clone(),
        &params,
        &covgs,
        &options(out.clone(), false),
    )
    .unwrap();
    let ablation = tmp("covgs-nosim");
    let without = train_covgs(
        &objects,
        config,
        &params,
        &CovgsParams { n2: 0, ..covgs },
        &options(ablation.clone(), false),
    )
    .unwrap();
    let (first, last) = (&with.history[0], with.history.last().unwrap());
    eprintln!(
        "with: {:?}\nwithout: {:?}",
        with.history
            .iter()
            .map(|s| (s.sim_loss, s.similarity))
            .collect::<Vec<_>>(),
        without
            .history
            .iter()
            .map(|s| s.similarity)
            .collect::<Vec<_>>()
    );
    assert!(with.sim_steps > 0 && with.rounds > 0 && without.sim_steps == 0);
    assert!(
        last.sim_loss < first.sim_loss,
        "the similarity loss falls: {} -> {}",
        first.sim_loss,
        last.sim_loss
    );
    // The untrained network's embeddings are already alike (cos ~0.97): compare the
    // remaining dissimilarity `1 - cos`, which the similarity phase must at least halve.
    let plain = without.history.last().unwrap().similarity;
    assert!(
        1.0 - last.similarity < 0.5 * (1.0 - plain),
        "CoVGS-IL's probe similarity {} against VGS-IL's {plain}",
        last.similarity
    );
    // The run's files: the model, both losses in the curves.
    let csv = std::fs::read_to_string(out.join("curves.csv")).unwrap();
    assert!(
        csv.lines()
            .next()
            .unwrap()
            .ends_with("sim_loss,similarity,sim_steps")
    );
    assert_eq!(csv.lines().count(), 7);
    assert!(TaskFunction::load(&out, DeviceChoice::Ndarray).is_ok());
    for d in [out, ablation] {
        std::fs::remove_dir_all(&d).unwrap();
    }
}

#[test]
fn resumed_covgs_run_equals_uninterrupted_run() {
    let objects = category(2, 1, 10);
    let config = small_config(SyntheticParams::default().dim);
    let covgs = CovgsParams {
        n1: 2,
        n2: 1,
        sim_batch: 2,
        ..CovgsParams::default()
    };
    let (a, b) = (tmp("covgs-resume-a"), tmp("covgs-resume-b"));
    train_covgs(
        &objects,
        config.clone(),
        &small_params(3),
        &covgs,
        &options(a.clone(), false),
    )
    .unwrap();
    train_covgs(
        &objects,
        config.clone(),
        &small_params(1),
        &covgs,
        &options(b.clone(), false),
    )
    .unwrap();
    assert!(b.join("checkpoint-1").join("optim-sim.bpk").exists());
    let r = train_covgs(
        &objects,
        config.clone(),
        &small_params(3),
        &covgs,
        &options(b.clone(), true),
    )
    .unwrap();
    assert_eq!((r.resumed_after, r.epochs), (Some(1), 3));
    let file = |d: &std::path::Path, f: &str| std::fs::read(d.join(f)).unwrap();
    assert_eq!(
        file(&a, geotask_taskfn::WEIGHTS_FILE),
        file(&b, geotask_taskfn::WEIGHTS_FILE)
    );
    assert_eq!(
        file(&a, "checkpoint-3/optim-sim.bpk"),
        file(&b, "checkpoint-3/optim-sim.bpk")
    );
    assert_eq!(file(&a, "curves.csv"), file(&b, "curves.csv"));
    // Other CoVGS-IL parameters on resume are refused.
    let other = CovgsParams { n2: 2, ..covgs };
    let refused = train_covgs(
        &objects,
        config,
        &small_params(4),
        &other,
        &options(b.clone(), true),
    );
    assert!(
        matches!(refused, Err(Error::Invalid { what: "resume", .. })),
        "{refused:?}"
    );
    for d in [a, b] {
        std::fs::remove_dir_all(&d).unwrap();
    }
}

#[test]
fn bad_categories_are_refused_by_type() {
    let config = small_config(SyntheticParams::default().dim);
    let params = small_params(1);
    let covgs = CovgsParams::default();
    let out = tmp("covgs-refused");
    let run = |objects: &[Vec<Demo>], covgs: &CovgsParams| {
        train_covgs(
            objects,
            config.clone(),
            &params,
            covgs,
            &options(out.clone(), false),
        )
    };
    let one = category(1, 2, 6);
    assert!(matches!(
        run(&one, &covgs),
        Err(Error::TooFewObjects { found: 1 })
    ));
    let mut empty = category(2, 1, 6);
    empty[1].clear();
    assert!(matches!(
        run(&empty, &covgs),
        Err(Error::EmptyObject { object: 1, .. })
    ));
    let mut mixed = category(2, 1, 6);
    for f in &mut mixed[1][0].frames {
        f.feature_settings = 7;
    }
    assert!(matches!(
        run(&mixed, &covgs),
        Err(Error::ObjectFeatures {
            object: 1,
            found: 7,
            expected: 0,
            ..
        })
    ));
    let bad = CovgsParams {
        momentum: 1.5,
        ..covgs
    };
    assert!(matches!(
        run(&category(2, 1, 6), &bad),
        Err(Error::OutOfRange {
            field: "momentum",
            ..
        })
    ));
    let _ = std::fs::remove_dir_all(&out);
}

#[cfg(feature = "io")]
#[test]
fn a_run_refuses_one_object_and_an_empty_directory() {
    use geotask_trainers::covgs::{CovgsRunConfig, train_covgs_run};
    use geotask_trainers::run::{RunConfig, RunDir, TrainOptions};
    let config = CovgsRunConfig::new(
        RunConfig::new(
            geotask_geometry::ConstraintKind::PointToPoint,
            geotask_taskfn::EncoderKind::Deep,
        ),
        CovgsParams::default(),
    );
    let root = tmp("covgs-run-dirs");
    let (a, b) = (root.join("a"), root.join("b"));
    std::fs::create_dir_all(&a).unwrap();
    std::fs::create_dir_all(&b).unwrap();
    std::fs::write(a.join("x.mcap"), b"not a video").unwrap();
    let run = RunDir::new(root.join("run"));
    let options = TrainOptions::default();
    assert!(matches!(
        train_covgs_run(&config, std::slice::from_ref(&a), &run, &options),
        Err(Error::TooFewObjects { found: 1 })
    ));
    let refused = train_covgs_run(&config, &[a.clone(), b.clone()], &run, &options);
    assert!(
        matches!(&refused, Err(Error::EmptyObject { object: 1, source_name }) if source_name.ends_with('b')),
        "{refused:?}"
    );
    std::fs::remove_dir_all(&root).unwrap();
}

#[cfg(feature = "io")]
#[test]
fn a_covgs_run_json_is_a_graph_run_with_its_parameters() {
    use geotask_trainers::covgs::CovgsRunConfig;
    use geotask_trainers::run::{Algo, RunConfig, RunDir};
    let dir = RunDir::create(tmp("covgs-run-json")).unwrap();
    let graph = RunConfig::new(
        geotask_geometry::ConstraintKind::PointToPoint,
        geotask_taskfn::EncoderKind::Deep,
    )
    .resolved(400)
    .unwrap();
    let config = CovgsRunConfig::new(
        graph.clone(),
        CovgsParams {
            n1: 7,
            ..CovgsParams::default()
        },
    );
    dir.save_covgs_config(&config).unwrap();
    assert_eq!(dir.algo().unwrap(), Algo::CovgsIl);
    assert_eq!(dir.load_covgs_config().unwrap(), config);
    // Every VGS-IL loader reads its graph part; the pixel loader refuses it.
    assert_eq!(dir.load_config().unwrap(), graph);
    assert!(matches!(
        dir.load_pixel_config(),
        Err(Error::RunAlgo {
            found: "covgs-il",
            ..
        })
    ));
    std::fs::remove_dir_all(dir.path()).unwrap();
}

#[test]
fn the_task_embedding_of_a_ranking_is_the_weighted_embedding() {
    let objects = category(1, 1, 3);
    let config = small_config(SyntheticParams::default().dim);
    let device = DeviceChoice::Ndarray.device();
    let function = TaskFunction::new(config.clone(), 5, device.clone()).unwrap();
    for frame in &objects[0][0].frames {
        let ranking = function.rank(frame).unwrap();
        let z = geotask_trainers::covgs::task_embedding(&ranking);
        let prepared = geotask_taskfn::prepare(&config, frame, &device).unwrap();
        let tensor =
            geotask_trainers::covgs::weighted_embedding(function.model(), &prepared).unwrap();
        let expected = geotask_taskfn::to_vec(tensor).unwrap();
        assert_eq!(z.len(), expected.len());
        for (a, b) in z.iter().zip(&expected) {
            assert!((a - f64::from(*b)).abs() < 1e-4, "{a} vs {b}");
        }
    }
}
