//! The pixel trainer's tests: the synthetic approach/retreat scene, resume, validation.

use super::*;
use crate::synthetic::{SquareParams, moving_square};
use geotask_taskfn::pixel::{PIXEL_WEIGHTS_FILE, modular_difference_of};
use geotask_taskfn::{DeviceChoice, PixelConfig, PixelTaskFunction};

/// Input side of the tests' networks (CI-sized).
const SIDE: usize = 32;

fn tmp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("geotask-pixel-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// A point `radius` px from the target at `degrees`.
fn around(p: &SquareParams, degrees: f64, radius: f64) -> (f64, f64) {
    let a = degrees.to_radians();
    (p.target.0 + radius * a.cos(), p.target.1 + radius * a.sin())
}

/// Approaches from `count` directions (`phase` + k 360/count degrees), 12 frames each.
fn approaches(count: usize, phase: f64, towards: bool) -> Vec<Vec<image::GrayImage>> {
    let p = SquareParams::default();
    (0..count)
        .map(|k| {
            let far = around(&p, phase + k as f64 * 360.0 / count as f64, 44.0);
            let (from, to) = if towards {
                (far, p.target)
            } else {
                (p.target, far)
            };
            moving_square(&p, from, to, 12).unwrap()
        })
        .collect()
}

fn config(negatives: Negatives, epochs: usize) -> PixelRunConfig {
    PixelRunConfig::new(
        PixelConfig {
            input_side: SIDE,
            ..PixelConfig::default()
        },
        PixelTrainConfig {
            epochs,
            negatives,
            ..PixelTrainConfig::default()
        },
    )
}

fn demos(videos: &[Vec<image::GrayImage>]) -> Vec<PixelDemo> {
    videos
        .iter()
        .map(|v| PixelDemo::from_frames(v, SIDE).unwrap())
        .collect()
}

/// Mean `r` over every transition of `videos` under the model in `dir`.
fn mean_score(dir: &std::path::Path, videos: &[Vec<image::GrayImage>]) -> f64 {
    let mut f = PixelTaskFunction::load(dir).unwrap();
    let (mut sum, mut n) = (0.0, 0);
    for v in videos {
        for t in 0..v.len() - 1 {
            let dz = f.relevance(&v[t], &v[t + 1]).unwrap();
            assert_eq!(dz.len(), f.dof());
            assert!(dz.iter().all(|x| x.is_finite() && (-1.0..=1.0).contains(x)));
            sum += dz.iter().sum::<f64>() / dz.len() as f64;
            n += 1;
        }
    }
    sum / n as f64
}

/// Trains on approaches from 8 directions and scores approaches and retreats along 8
/// directions between them: `(approach, retreat)` mean scores.
fn held_out_scores(
    antisymmetric: bool,
    negatives: Negatives,
    epochs: usize,
    name: &str,
) -> (f64, f64, PixelTrainReport) {
    let out = tmp(name);
    let mut cfg = config(negatives, epochs);
    cfg.model.antisymmetric = antisymmetric;
    let report = train_pixel(
        &demos(&approaches(8, 0.0, true)),
        &cfg,
        &PixelOptions::new(&out),
    )
    .unwrap();
    let scores = (
        mean_score(&out, &approaches(8, 22.5, true)),
        mean_score(&out, &approaches(8, 22.5, false)),
    );
    std::fs::remove_dir_all(&out).unwrap();
    (scores.0, scores.1, report)
}

#[test]
fn the_score_rises_on_an_approach_and_falls_on_a_retreat() {
    // The test: trained on approach sequences (the defaults: the antisymmetric
    // network, no negatives), the pixel task function's score of held-out approaches is
    // positive and of held-out retreats negative.
    let (approach, retreat, report) = held_out_scores(true, Negatives::default(), 20, "approach");
    eprintln!(
        "default: approach {approach:.3}, retreat {retreat:.3}, {:.2} s/epoch",
        report.secs_per_epoch
    );
    assert!(approach > 0.0, "approach {approach}");
    assert!(retreat < 0.0, "retreat {retreat}");
    let last = report.history.last().unwrap();
    assert!(
        last.score_forward > 0.0 && last.score_reversed < 0.0,
        "{last:?}"
    );
}

#[test]
fn the_thesis_form_scores_every_motion_up() {
    // Without negatives the objective is maximised by r = +1 everywhere: the retreat's score
    // rises with the approach's (docs/LEARNING.md, "The pixel task function").
    let (approach, retreat, report) = held_out_scores(false, Negatives::None, 20, "thesis");
    eprintln!("none: approach {approach:.3}, retreat {retreat:.3}");
    assert!(approach > 0.5 && retreat > 0.5, "{approach} {retreat}");
    let first = &report.history[0];
    let last = report.history.last().unwrap();
    assert!(
        last.score_reversed > first.score_reversed,
        "{first:?} {last:?}"
    );
}

#[test]
fn resume_is_bit_identical() {
    let data = demos(&approaches(4, 0.0, true));
    let cfg = config(Negatives::ReversedStill, 2);
    let whole = tmp("whole");
    train_pixel(&data, &cfg, &PixelOptions::new(&whole)).unwrap();
    let split = tmp("split");
    let first = train_pixel(
        &data,
        &cfg,
        &PixelOptions {
            stop_after: Some(1),
            ..PixelOptions::new(&split)
        },
    )
    .unwrap();
    assert_eq!(first.epochs, 1);
    let resumed = train_pixel(
        &data,
        &cfg,
        &PixelOptions {
            resume: true,
            ..PixelOptions::new(&split)
        },
    )
    .unwrap();
    assert_eq!((resumed.epochs, resumed.resumed_after), (2, Some(1)));
    let bytes = |d: &std::path::Path| std::fs::read(d.join(PIXEL_WEIGHTS_FILE)).unwrap();
    assert_eq!(bytes(&whole), bytes(&split));
    // Other parameters are refused on resume.
    let mut other = cfg.clone();
    other.training.learning_rate = 2e-3;
    assert!(matches!(
        train_pixel(
            &data,
            &other,
            &PixelOptions {
                resume: true,
                ..PixelOptions::new(&split)
            }
        ),
        Err(crate::Error::Invalid { what: "resume", .. })
    ));
    for d in [whole, split] {
        assert!(d.join("curves.csv").exists());
        std::fs::remove_dir_all(d).unwrap();
    }
}

#[test]
fn config_validation_errors_are_typed() {
    assert!(PixelRunConfig::default().validate().is_ok());
    let bad = |f: fn(&mut PixelTrainConfig)| {
        let mut c = PixelRunConfig::default();
        f(&mut c.training);
        c.validate()
    };
    for f in [
        (|c: &mut PixelTrainConfig| c.epochs = 0) as fn(&mut PixelTrainConfig),
        |c| c.learning_rate = 0.0,
        |c| c.learning_rate = f64::NAN,
        |c| c.batch = 0,
        |c| c.sigma0 = 0.0,
        |c| c.estimator = crate::PartitionEstimator::MonteCarlo { samples: 0 },
    ] {
        assert!(matches!(bad(f), Err(crate::Error::OutOfRange { .. })));
    }
    let mut c = PixelRunConfig::default();
    c.model.dof = 0;
    assert!(matches!(c.validate(), Err(crate::Error::TaskFn(_))));
    c = PixelRunConfig::default();
    c.algo = Algo::VgsIl;
    assert!(c.validate().is_err());
    // No transitions, and frames of another side, are refused.
    let out = tmp("empty");
    let one = PixelDemo {
        side: SIDE,
        frames: vec![vec![0; SIDE * SIDE]],
    };
    assert!(
        train_pixel(
            &[one],
            &config(Negatives::None, 1),
            &PixelOptions::new(&out)
        )
        .is_err()
    );
    let wrong = PixelDemo {
        side: 16,
        frames: vec![vec![0; 256]; 3],
    };
    assert!(
        train_pixel(
            &[wrong],
            &config(Negatives::None, 1),
            &PixelOptions::new(&out)
        )
        .is_err()
    );
    let _ = std::fs::remove_dir_all(out);
}

#[test]
fn the_synthetic_square_moves_and_wraps_in_the_difference() {
    let v = &approaches(1, 0.0, true)[0];
    let d = PixelDemo::from_frames(v, SIDE).unwrap();
    let diff = modular_difference_of(&d.frames[0], &d.frames[1]).unwrap();
    // Brightened (leading edge) and darkened (trailing edge, wrapped above 0.5) pixels.
    assert!(diff.iter().any(|&x| x > 0.0 && x < 0.5));
    assert!(diff.iter().any(|&x| x > 0.5));
    let _ = DeviceChoice::Flex;
}

#[test]
#[ignore = "a measurement: cargo test -p geotask-trainers --profile test --lib pixel::tests::sweep -- --ignored --nocapture"]
fn sweep() {
    let forms: Vec<(bool, Negatives)> = std::env::var("PIXEL_SWEEP_PLAIN")
        .map(|_| {
            vec![
                (false, Negatives::None),
                (false, Negatives::Reversed),
                (false, Negatives::ReversedStill),
            ]
        })
        .unwrap_or_default()
        .into_iter()
        .chain([(true, Negatives::None), (true, Negatives::Reversed)])
        .collect();
    for (antisymmetric, negatives) in forms {
        for lr in [3e-3, 1e-3, 3e-4] {
            for seed in [0u64, 1, 2] {
                let out = tmp("sweep");
                let mut cfg = config(negatives, 20);
                cfg.training.learning_rate = lr;
                cfg.model.seed = seed;
                cfg.model.antisymmetric = antisymmetric;
                let report = train_pixel(
                    &demos(&approaches(8, 0.0, true)),
                    &cfg,
                    &PixelOptions::new(&out),
                )
                .unwrap();
                let a = mean_score(&out, &approaches(8, 22.5, true));
                let r = mean_score(&out, &approaches(8, 22.5, false));
                let last = report.history.last().unwrap();
                eprintln!(
                    "antisymmetric {antisymmetric} {} lr {lr:e} seed {seed}: held-out approach {a:.3} retreat {r:.3}; train fwd {:.3} rev {:.3} still {:.3}",
                    negatives.name(),
                    last.score_forward,
                    last.score_reversed,
                    last.score_still
                );
                std::fs::remove_dir_all(&out).unwrap();
            }
        }
    }
}

/// A measurement on videos: `PIXEL_RUN=RUN PIXEL_DATA=DIR cargo test -p geotask-trainers
/// --profile test --features io --lib pixel::tests::score_videos -- --ignored --nocapture`
/// prints, per video of `DIR`, the mean score of its transitions, of their reversals, and
/// the share of transitions scored above 0 among those whose frames differ.
#[cfg(feature = "io")]
#[test]
#[ignore = "a measurement on videos named by PIXEL_RUN and PIXEL_DATA"]
fn score_videos() {
    let (Ok(run), Ok(data)) = (std::env::var("PIXEL_RUN"), std::env::var("PIXEL_DATA")) else {
        eprintln!("set PIXEL_RUN and PIXEL_DATA");
        return;
    };
    let f = PixelTaskFunction::load(std::path::Path::new(&run)).unwrap();
    for path in crate::video::list_videos(std::path::Path::new(&data)).unwrap() {
        let demo = load_pixel_demo(&path, f.input_side()).unwrap();
        let (mut fwd, mut rev, mut moving, mut up) = (0.0, 0.0, 0usize, 0usize);
        let n = demo.frames.len() - 1;
        for t in 0..n {
            let score = |a: &[u8], b: &[u8]| {
                let dz = f
                    .relevance_of_differences(modular_difference_of(a, b).unwrap(), 1)
                    .unwrap();
                dz[0].iter().sum::<f64>() / dz[0].len() as f64
            };
            let (a, b) = (&demo.frames[t], &demo.frames[t + 1]);
            let r = score(a, b);
            fwd += r;
            rev += score(b, a);
            if a != b {
                moving += 1;
                up += usize::from(r > 0.0);
            }
        }
        eprintln!(
            "{}: {n} transitions, mean r {:.3}, reversed {:.3}; {up} of {moving} moving transitions above 0",
            path.display(),
            fwd / n as f64,
            rev / n as f64
        );
    }
}

#[test]
fn a_non_finite_score_stops_with_a_typed_error_and_keeps_the_checkpoint() {
    use geotask_taskfn::burn::module::{Module, ModuleMapper, Param};
    use geotask_taskfn::burn::tensor::Tensor;
    use geotask_taskfn::pixel::{load_pixel_weights, save_pixel_weights};
    /// Every weight times NaN.
    struct Poison;
    impl ModuleMapper for Poison {
        fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
            let (id, value, mapper) = param.consume();
            Param::from_mapped_value(id, value * f32::NAN, mapper)
        }
    }
    let data = demos(&approaches(2, 0.0, true));
    let cfg = config(Negatives::None, 2);
    let out = tmp("nan");
    train_pixel(
        &data,
        &cfg,
        &PixelOptions {
            stop_after: Some(1),
            ..PixelOptions::new(&out)
        },
    )
    .unwrap();
    let weights = out.join("checkpoint-1").join(PIXEL_WEIGHTS_FILE);
    let device = DeviceChoice::Flex.device();
    let poisoned = load_pixel_weights(&cfg.model, &weights, &device)
        .unwrap()
        .map(&mut Poison);
    save_pixel_weights(&poisoned, &weights).unwrap();
    let resumed = train_pixel(
        &data,
        &cfg,
        &PixelOptions {
            resume: true,
            ..PixelOptions::new(&out)
        },
    );
    assert!(
        matches!(
            resumed,
            Err(crate::Error::NonFiniteLoss {
                epoch: 1,
                step: 0,
                ..
            })
        ),
        "{resumed:?}"
    );
    assert_eq!(
        std::fs::read_to_string(out.join("latest")).unwrap(),
        "checkpoint-1"
    );
    assert!(weights.exists());
    std::fs::remove_dir_all(&out).unwrap();
}
