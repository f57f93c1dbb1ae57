//! The behaviour-cloning trainer's tests: a synthetic image -> "joint" mapping (a square's
//! position), held-out error against the constant predictor, resume, labels, validation.

use super::*;
use geotask_taskfn::bc::{BC_WEIGHTS_FILE, downscale_rgb};
use geotask_taskfn::{BcConfig, BcRegressor, DeviceChoice};
use rand::{Rng, SeedableRng};

const W: usize = 32;
const H: usize = 24;

fn tmp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("geotask-bc-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// A dark frame with a bright 6 x 6 square whose top-left corner is at `(x, y)`.
fn square(x: f64, y: f64) -> image::RgbImage {
    image::RgbImage::from_fn(W as u32, H as u32, |u, v| {
        let inside =
            (u as f64) >= x && (u as f64) < x + 6.0 && (v as f64) >= y && (v as f64) < y + 6.0;
        if inside {
            image::Rgb([230, 200, 40])
        } else {
            image::Rgb([20, 30, 25])
        }
    })
}

/// `count` demos of 30 frames: the square moving along a random line, its "joints" the
/// corner's position in [0, 1]: the mapping the network must learn from the image.
fn demos(count: usize, seed: u64) -> Vec<BcDemo> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let (xm, ym) = ((W - 6) as f64, (H - 6) as f64);
    (0..count)
        .map(|_| {
            let a = [rng.random_range(0.0..xm), rng.random_range(0.0..ym)];
            let b = [rng.random_range(0.0..xm), rng.random_range(0.0..ym)];
            let mut demo = BcDemo {
                frames: Vec::new(),
                q_rad: Vec::new(),
                times_secs: Vec::new(),
            };
            for t in 0..30 {
                let s = t as f64 / 29.0;
                let (x, y) = (a[0] + (b[0] - a[0]) * s, a[1] + (b[1] - a[1]) * s);
                let (x, y) = (x.round(), y.round());
                demo.frames
                    .push(downscale_rgb(&square(x, y), W, H).unwrap());
                demo.q_rad.push(vec![x / xm, y / ym]);
                demo.times_secs.push(t as f64 / 30.0);
            }
            demo
        })
        .collect()
}

fn config(epochs: usize) -> BcRunConfig {
    BcRunConfig::new(
        BcTarget::Position,
        BcConfig {
            input_width: W,
            input_height: H,
            channels: [8, 16, 16, 16],
            hidden: 32,
            outputs: 2,
            seed: 0,
        },
        BcTrainConfig {
            epochs,
            horizon_frames: 0,
            ..BcTrainConfig::default()
        },
    )
}

#[test]
fn it_fits_a_synthetic_image_to_joint_mapping_better_than_a_constant() {
    // 8 demos trained on, the 9th held out (a line the network has not seen).
    let data = demos(9, 7);
    let dir = tmp("fit");
    let report = train_bc(&data, &config(12), &BcOptions::new(&dir)).unwrap();
    assert_eq!((report.train_pairs, report.validation_pairs), (240, 30));
    let constant = report.constant_rmse.unwrap();
    let last = report.history.last().unwrap();
    let held = last.validation_rmse.unwrap();
    assert!(
        held < 0.35 * constant,
        "held-out RMSE {held:.4} against the constant predictor's {constant:.4}"
    );
    assert!(last.loss < report.history[0].loss);
    // The saved model predicts the held-out frames as the report says.
    let r = BcRegressor::load(&dir, DeviceChoice::Flex).unwrap();
    let demo = &data[8];
    let mut sq = 0.0;
    for (f, q) in demo.frames.iter().zip(&demo.q_rad) {
        let p = r.predict_downscaled(f, 1).unwrap().pop().unwrap();
        sq += p.iter().zip(q).map(|(a, b)| (a - b).powi(2)).sum::<f64>();
    }
    let rmse = (sq / 60.0).sqrt();
    assert!((rmse - held).abs() < 1e-4, "{rmse} vs {held}");
    assert!(dir.join("curves.csv").exists() && dir.join("curves.png").exists());
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn two_trainings_write_the_same_checkpoint_bytes() {
    // The optimizer's state included: burn writes its tensors in a randomly seeded hash
    // map's order, the checkpoint writer in name order (`vgsil::checkpoint`).
    let data = demos(3, 1);
    let cfg = config(2);
    let (a, b) = (tmp("twice-a"), tmp("twice-b"));
    train_bc(&data, &cfg, &BcOptions::new(&a)).unwrap();
    train_bc(&data, &cfg, &BcOptions::new(&b)).unwrap();
    let latest = std::fs::read_to_string(a.join("latest")).unwrap();
    for file in [BC_WEIGHTS_FILE, "optim.bpk", "state.json"] {
        let read = |d: &std::path::Path| std::fs::read(d.join(latest.trim()).join(file)).unwrap();
        assert_eq!(read(&a), read(&b), "{file}");
    }
    for d in [a, b] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

#[test]
fn resume_is_bit_identical() {
    let data = demos(3, 1);
    let cfg = config(2);
    let whole = tmp("whole");
    train_bc(&data, &cfg, &BcOptions::new(&whole)).unwrap();
    let split = tmp("split");
    let first = train_bc(
        &data,
        &cfg,
        &BcOptions {
            stop_after: Some(1),
            ..BcOptions::new(&split)
        },
    )
    .unwrap();
    assert_eq!(first.epochs, 1);
    let resumed = train_bc(
        &data,
        &cfg,
        &BcOptions {
            resume: true,
            ..BcOptions::new(&split)
        },
    )
    .unwrap();
    assert_eq!((resumed.epochs, resumed.resumed_after), (2, Some(1)));
    let bytes = |d: &std::path::Path| std::fs::read(d.join(BC_WEIGHTS_FILE)).unwrap();
    assert_eq!(bytes(&whole), bytes(&split));
    let mut other = cfg.clone();
    other.training.horizon_frames = 3;
    assert!(matches!(
        train_bc(
            &data,
            &other,
            &BcOptions {
                resume: true,
                ..BcOptions::new(&split)
            }
        ),
        Err(crate::Error::Invalid { what: "resume", .. })
    ));
    for d in [whole, split] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

#[test]
fn labels_look_ahead_and_velocities_are_per_second() {
    let demo = BcDemo {
        frames: vec![Vec::new(); 4],
        q_rad: vec![vec![0.0], vec![0.1], vec![0.3], vec![0.6]],
        times_secs: vec![0.0, 0.5, 1.0, 1.5],
    };
    assert_eq!(demo.label(0, BcTarget::Position, 2), vec![0.3]);
    assert_eq!(demo.label(3, BcTarget::Position, 2), vec![0.6]);
    let v = demo.label(1, BcTarget::Velocity, 2);
    assert!((v[0] - 0.5).abs() < 1e-12);
    assert_eq!(demo.label(3, BcTarget::Velocity, 2), vec![0.0]);
}

#[test]
fn bad_settings_are_typed_errors() {
    let mut c = config(1);
    c.training.learning_rate = 0.0;
    assert!(matches!(
        c.validate(),
        Err(crate::Error::OutOfRange {
            field: "learning_rate",
            ..
        })
    ));
    let mut c = config(1);
    c.target = BcTarget::Velocity;
    assert!(c.validate().is_err());
    // Every demo held out: nothing to train on.
    let mut c = config(1);
    c.training.validation_demos = 2;
    assert!(matches!(
        train_bc(&demos(2, 0), &c, &BcOptions::new(tmp("none"))),
        Err(crate::Error::Invalid {
            what: "bc demos",
            ..
        })
    ));
    // Joint states of the wrong length.
    let mut d = demos(2, 0);
    d[0].q_rad[3].push(0.0);
    assert!(train_bc(&d, &config(1), &BcOptions::new(tmp("len"))).is_err());
}
