//! Brute-force descriptor matching: Hamming distance for binary descriptors, Euclidean (L2)
//! for float descriptors, with an optional cross-check (mutual nearest neighbours) and
//! Lowe's ratio test (best distance < ratio x second best).

use crate::error::{Error, Result};
use crate::orb::Descriptor;
use serde::{Deserialize, Serialize};

/// Matching settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MatchParams {
    /// Keep a match only if it is also the best match in the other direction
    /// (default `true`, OpenCV's `BFMatcher(crossCheck=true)`).
    pub cross_check: bool,
    /// Lowe's ratio test: keep a match only if `best < ratio * second_best`; `None`
    /// (default) disables it. Range `(0, 1]`.
    pub ratio: Option<f32>,
    /// Keep a match only if its distance is at most this (Hamming bits or L2 units);
    /// `None` (default) keeps all.
    pub max_distance: Option<f32>,
}

impl Default for MatchParams {
    fn default() -> Self {
        Self {
            cross_check: true,
            ratio: None,
            max_distance: None,
        }
    }
}

impl MatchParams {
    /// Checks the ratio and distance bounds.
    pub fn validate(&self) -> Result<()> {
        if let Some(r) = self.ratio
            && !(r > 0.0 && r <= 1.0)
        {
            return Err(Error::InvalidParameter {
                field: "ratio",
                reason: format!("{r} not in (0, 1]"),
            });
        }
        if let Some(d) = self.max_distance
            && !(d >= 0.0 && d.is_finite())
        {
            return Err(Error::InvalidParameter {
                field: "max_distance",
                reason: format!("{d} is not a finite non-negative distance"),
            });
        }
        Ok(())
    }
}

/// A match from `query[query]` to `train[train]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Match {
    /// Index into the query set.
    pub query: usize,
    /// Index into the train set.
    pub train: usize,
    /// The descriptor distance (Hamming bits, or L2).
    pub distance: f32,
}

/// Best and second-best `(index, distance)` of each row; ties go to the lower index.
fn nearest<D: Copy + PartialOrd>(
    n_rows: usize,
    n_cols: usize,
    dist: impl Fn(usize, usize) -> D,
) -> Vec<(usize, D, Option<D>)> {
    let mut out = Vec::with_capacity(n_rows);
    for i in 0..n_rows {
        let mut best: Option<(usize, D)> = None;
        let mut second: Option<D> = None;
        for j in 0..n_cols {
            let d = dist(i, j);
            match best {
                Some((_, b)) if d >= b => {
                    if second.is_none_or(|s| d < s) {
                        second = Some(d);
                    }
                }
                _ => {
                    second = best.map(|(_, b)| b);
                    best = Some((j, d));
                }
            }
        }
        if let Some((j, d)) = best {
            out.push((j, d, second));
        }
    }
    out
}

fn select(
    forward: Vec<(usize, f32, Option<f32>)>,
    backward: Option<Vec<usize>>,
    params: &MatchParams,
) -> Vec<Match> {
    forward
        .into_iter()
        .enumerate()
        .filter_map(|(i, (j, d, second))| {
            if let Some(back) = &backward
                && back.get(j) != Some(&i)
            {
                return None;
            }
            if let (Some(r), Some(s)) = (params.ratio, second)
                && d >= r * s
            {
                return None;
            }
            if params.max_distance.is_some_and(|m| d > m) {
                return None;
            }
            Some(Match {
                query: i,
                train: j,
                distance: d,
            })
        })
        .collect()
}

/// Brute-force Hamming matching of binary descriptors, in query order. With the ratio test
/// and a single train descriptor, there is no second best and the ratio test passes.
///
/// # Errors
/// [`Error::InvalidParameter`] for invalid `params`.
pub fn match_hamming(
    query: &[Descriptor],
    train: &[Descriptor],
    params: &MatchParams,
) -> Result<Vec<Match>> {
    params.validate()?;
    let fwd = nearest(query.len(), train.len(), |i, j| query[i].hamming(&train[j]));
    let backward = params.cross_check.then(|| {
        nearest(train.len(), query.len(), |j, i| train[j].hamming(&query[i]))
            .into_iter()
            .map(|(i, _, _)| i)
            .collect()
    });
    let fwd = fwd
        .into_iter()
        .map(|(j, d, s)| (j, d as f32, s.map(|s| s as f32)))
        .collect();
    Ok(select(fwd, backward, params))
}

/// Brute-force L2 matching of float descriptors (all of one length), in query order.
///
/// # Errors
/// [`Error::LengthMismatch`] when descriptors differ in length, [`Error::NonFinite`] for
/// NaN/infinite entries, [`Error::InvalidParameter`] for invalid `params`.
pub fn match_l2<V: AsRef<[f32]>>(
    query: &[V],
    train: &[V],
    params: &MatchParams,
) -> Result<Vec<Match>> {
    params.validate()?;
    let dim = query
        .first()
        .or(train.first())
        .map_or(0, |v| v.as_ref().len());
    for v in query.iter().chain(train) {
        let v = v.as_ref();
        if v.len() != dim {
            return Err(Error::LengthMismatch {
                what: "float descriptor",
                expected: dim,
                actual: v.len(),
            });
        }
        if let Some(&x) = v.iter().find(|x| !x.is_finite()) {
            return Err(Error::NonFinite {
                field: "float descriptor",
                value: f64::from(x),
            });
        }
    }
    let d2 =
        |a: &[f32], b: &[f32]| -> f32 { a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum() };
    let fwd = nearest(query.len(), train.len(), |i, j| {
        d2(query[i].as_ref(), train[j].as_ref())
    });
    let backward = params.cross_check.then(|| {
        nearest(train.len(), query.len(), |j, i| {
            d2(train[j].as_ref(), query[i].as_ref())
        })
        .into_iter()
        .map(|(i, _, _)| i)
        .collect()
    });
    let fwd = fwd
        .into_iter()
        .map(|(j, d, s)| (j, d.sqrt(), s.map(f32::sqrt)))
        .collect();
    Ok(select(fwd, backward, params))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn desc(seed: u8) -> Descriptor {
        let mut d = [0u8; 32];
        for (i, b) in d.iter_mut().enumerate() {
            *b = seed
                .wrapping_mul(31)
                .wrapping_add((i as u8).wrapping_mul(seed | 1))
                .rotate_left(u32::from(seed % 7));
        }
        Descriptor(d)
    }

    #[test]
    fn identity_and_permutation() {
        let a: Vec<Descriptor> = (0..20).map(desc).collect();
        let mut b = a.clone();
        b.reverse();
        let m = match_hamming(&a, &b, &MatchParams::default()).unwrap();
        assert_eq!(m.len(), 20);
        for x in &m {
            assert_eq!(x.train, 19 - x.query);
            assert_eq!(x.distance, 0.0);
        }
    }

    #[test]
    fn ratio_test_drops_ambiguous_matches() {
        let a = vec![Descriptor([0; 32])];
        let mut one = [0u8; 32];
        one[0] = 1;
        let mut two = [0u8; 32];
        two[1] = 1;
        let b = vec![Descriptor(one), Descriptor(two)]; // both at distance 1
        let p = MatchParams {
            cross_check: false,
            ratio: Some(0.8),
            max_distance: None,
        };
        assert!(match_hamming(&a, &b, &p).unwrap().is_empty());
        let p = MatchParams { ratio: None, ..p };
        assert_eq!(match_hamming(&a, &b, &p).unwrap()[0].train, 0);
        assert!(
            match_hamming(
                &a,
                &b,
                &MatchParams {
                    ratio: Some(1.5),
                    ..Default::default()
                }
            )
            .is_err()
        );
    }

    #[test]
    fn l2_checks_input() {
        let a = vec![vec![0.0f32, 1.0], vec![5.0, 5.0]];
        let b = vec![vec![5.0f32, 5.1], vec![0.1, 1.0]];
        let m = match_l2(&a, &b, &MatchParams::default()).unwrap();
        assert_eq!(m.iter().map(|m| m.train).collect::<Vec<_>>(), vec![1, 0]);
        assert!((m[0].distance - 0.1).abs() < 1e-6);
        let bad = vec![vec![0.0f32]];
        assert!(matches!(
            match_l2(&a, &bad, &MatchParams::default()),
            Err(Error::LengthMismatch { .. })
        ));
        let nan = vec![vec![f32::NAN, 0.0]];
        assert!(matches!(
            match_l2(&a, &nan, &MatchParams::default()),
            Err(Error::NonFinite { .. })
        ));
        let empty: Vec<Vec<f32>> = vec![];
        assert!(
            match_l2(&empty, &b, &MatchParams::default())
                .unwrap()
                .is_empty()
        );
    }

    proptest! {
        #[test]
        fn cross_checked_matches_are_mutual(seeds in proptest::collection::vec(any::<u8>(), 1..30), seeds2 in proptest::collection::vec(any::<u8>(), 1..30)) {
            let a: Vec<Descriptor> = seeds.iter().map(|&s| desc(s)).collect();
            let b: Vec<Descriptor> = seeds2.iter().map(|&s| desc(s)).collect();
            let m = match_hamming(&a, &b, &MatchParams::default()).unwrap();
            let mut trains: Vec<usize> = m.iter().map(|x| x.train).collect();
            trains.sort_unstable();
            trains.dedup();
            prop_assert_eq!(trains.len(), m.len());
            for x in &m {
                let best = b.iter().map(|d| a[x.query].hamming(d)).min().unwrap();
                prop_assert_eq!(x.distance as u32, best);
            }
        }
    }
}
