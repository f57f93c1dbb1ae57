//! From the features crate's per-frame record to task-function input, and the frame-to-frame
//! matches GCR uses; the feature settings are hashed so a model can refuse features computed
//! otherwise, and so a features cache is keyed by them.
//!
//! Node rows per encoder: `deep` — the 20x20 patch (keypoints and segment endpoints); `sift`
//! — the SIFT-style descriptor of the same patches; `orb` — the 256 BRIEF bits, which the
//! features crate computes at keypoints only, so the ORB-graph's frames carry no segments and
//! it supports PP only (`train` refuses ORB with PL/LL).

use std::path::{Path, PathBuf};

use geotask_features::{FrameFeatures, LsdParams, OrbParams, brief_bits_f32, sift_descriptor};
use geotask_taskfn::{EncoderKind, FrameInput, NodeRows, write_atomic};

use crate::data::FrameMatches;
use crate::error::{Error, Result, io_err};

/// Everything that decides a frame's task-function input.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FeatureSettings {
    /// ORB settings.
    pub orb: OrbParams,
    /// Segment detector settings.
    pub lines: LsdParams,
    /// The node encoder the rows are for.
    pub encoder: EncoderKind,
    /// Keypoints kept per frame.
    pub max_keypoints: usize,
    /// Segments kept per frame (longest first).
    pub max_segments: usize,
    /// How the kept keypoints are chosen among ORB's detections.
    #[serde(default)]
    pub selection: KeypointSelection,
}

/// How a frame's `max_keypoints` candidates are chosen among ORB's detections (all pyramid
/// levels).
///
/// ORB lists its keypoints best first *within each pyramid level*, level 0 first, so keeping
/// its first `m` keeps the `m` strongest full-resolution corners — on a textured scene they
/// cluster on the most textured region (a poster, a printed box) and the task's parts are
/// often not among the candidates at all (measured: docs/LEARNING.md). `Spread` is the
/// bucketing that ORB-SLAM-style front ends use for the same reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum KeypointSelection {
    /// ORB's first `max_keypoints`.
    Strongest,
    /// All levels by Harris response, a detection within [`SPREAD_MIN_SEPARATION`] of the
    /// frame width of a kept one dropped (the same corner found at two scales), then taken
    /// round-robin over a [`SPREAD_GRID`] grid of cells (4 x 3: of 1 x 1, 4 x 3, 8 x 6 and 16 x 12, the one
    /// whose candidates most often held a correct pair on simulated sorting, insertion and
    /// screwing videos; docs/LEARNING.md): first the best of every cell, then
    /// every cell's second best, and so on, until `max_keypoints` are kept. The kept
    /// keypoints are listed in that order.
    #[default]
    Spread,
}

impl std::str::FromStr for KeypointSelection {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        match s {
            "strongest" => Ok(Self::Strongest),
            "spread" => Ok(Self::Spread),
            other => Err(Error::Invalid {
                what: "keypoint selection",
                detail: format!("{other:?}: expected strongest or spread"),
            }),
        }
    }
}

/// Columns and rows of the [`KeypointSelection::Spread`] grid.
pub const SPREAD_GRID: (usize, usize) = (4, 3);
/// Smallest distance between two kept keypoints under [`KeypointSelection::Spread`], as a
/// share of the frame width (8 px at 640).
pub const SPREAD_MIN_SEPARATION: f32 = 1.0 / 80.0;

/// The candidates of one frame: `features` with its keypoints chosen by
/// `settings.selection` (at most `max_keypoints`) and its segments cut to `max_segments`
/// (longest first; none for the ORB-graph). Everything downstream ([`frame_input`],
/// [`frame_matches`]) takes the frame's records in the returned order.
pub fn select_features(features: &FrameFeatures, settings: &FeatureSettings) -> FrameFeatures {
    let m = settings.max_keypoints;
    let chosen: Vec<usize> = match settings.selection {
        KeypointSelection::Strongest => (0..features.keypoints.len().min(m)).collect(),
        KeypointSelection::Spread => spread(features, m),
    };
    let seg_cap = settings.max_segments;
    FrameFeatures {
        width: features.width,
        height: features.height,
        patch_side_px: features.patch_side_px,
        keypoints: chosen
            .into_iter()
            .map(|i| features.keypoints[i].clone())
            .collect(),
        segments: features.segments.iter().take(seg_cap).cloned().collect(),
    }
}

/// Indices of [`KeypointSelection::Spread`]'s choice.
fn spread(features: &FrameFeatures, m: usize) -> Vec<usize> {
    let kps = &features.keypoints;
    let mut order: Vec<usize> = (0..kps.len()).collect();
    // Strongest first; ties (and NaN-free responses are guaranteed by ORB) by record order.
    order.sort_by(|&a, &b| {
        kps[b]
            .keypoint
            .response
            .total_cmp(&kps[a].keypoint.response)
            .then(a.cmp(&b))
    });
    let (cols, rows) = SPREAD_GRID;
    let (w, h) = (features.width.max(1) as f32, features.height.max(1) as f32);
    let min_d2 = (SPREAD_MIN_SEPARATION * w).powi(2);
    let cell = |i: usize| {
        let k = &kps[i].keypoint;
        let c = ((k.x / w * cols as f32) as usize).min(cols - 1);
        let r = ((k.y / h * rows as f32) as usize).min(rows - 1);
        r * cols + c
    };
    // Per cell, its distinct detections strongest first.
    let mut kept: Vec<usize> = Vec::new();
    let mut cells: Vec<Vec<usize>> = vec![Vec::new(); cols * rows];
    for &i in &order {
        let (x, y) = (kps[i].keypoint.x, kps[i].keypoint.y);
        let duplicate = kept.iter().any(|&j| {
            let (u, v) = (kps[j].keypoint.x, kps[j].keypoint.y);
            (u - x).powi(2) + (v - y).powi(2) < min_d2
        });
        if !duplicate {
            kept.push(i);
            cells[cell(i)].push(i);
        }
    }
    let mut chosen = Vec::with_capacity(m.min(kept.len()));
    let deepest = cells.iter().map(Vec::len).max().unwrap_or(0);
    'rounds: for round in 0..deepest {
        for c in &cells {
            if chosen.len() == m {
                break 'rounds;
            }
            if let Some(&i) = c.get(round) {
                chosen.push(i);
            }
        }
    }
    chosen
}

impl FeatureSettings {
    /// FNV-1a (64-bit) of the settings' canonical JSON: stable across runs and machines.
    pub fn hash(&self) -> Result<u64> {
        let text = serde_json::to_string(self).map_err(|e| Error::Invalid {
            what: "feature settings",
            detail: e.to_string(),
        })?;
        Ok(fnv1a(text.as_bytes()))
    }

    /// Length of one node row for the encoder (`patch_side^2`, 256 or 128).
    pub fn row_dim(&self, patch_side: usize) -> usize {
        match self.encoder {
            EncoderKind::Deep => patch_side * patch_side,
            EncoderKind::Orb => geotask_features::DESCRIPTOR_BITS,
            EncoderKind::Sift => geotask_features::SIFT_DESCRIPTOR_LEN,
        }
    }
}

/// 64-bit FNV-1a.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// The task-function input of one frame of candidates (see [`select_features`]): its first
/// `max_keypoints` keypoints and `max_segments` segments, with rows for `settings.encoder`.
pub fn frame_input(features: &FrameFeatures, settings: &FeatureSettings) -> Result<FrameInput> {
    let hash = settings.hash()?;
    let kps = &features.keypoints[..features.keypoints.len().min(settings.max_keypoints)];
    let segs = &features.segments[..features.segments.len().min(settings.max_segments)];
    let dim = settings.row_dim(features.patch_side_px);
    let mut values = Vec::with_capacity((kps.len() + 2 * segs.len()) * dim);
    for k in kps {
        match settings.encoder {
            EncoderKind::Deep => values.extend_from_slice(&k.patch.values),
            EncoderKind::Orb => values.extend(brief_bits_f32(&k.descriptor)),
            EncoderKind::Sift => values.extend(sift_descriptor(&k.patch)),
        }
    }
    for s in segs {
        for (end, patch) in s.patches.iter().enumerate() {
            match settings.encoder {
                EncoderKind::Deep => values.extend_from_slice(&patch.values),
                EncoderKind::Sift => values.extend(sift_descriptor(patch)),
                // BRIEF at the endpoints (features' `Orb::describe_at`).
                EncoderKind::Orb => match &s.descriptors {
                    Some(d) => values.extend(brief_bits_f32(&d[end])),
                    None => {
                        return Err(Error::Invalid {
                            what: "orb encoder",
                            detail: "segment records without endpoint descriptors (made by an \
                                     older features crate); re-extract the features"
                                .to_owned(),
                        });
                    }
                },
            }
        }
    }
    if values.len() != (kps.len() + 2 * segs.len()) * dim {
        return Err(Error::Invalid {
            what: "node rows",
            detail: format!(
                "patch side {} gives rows of another length",
                features.patch_side_px
            ),
        });
    }
    Ok(FrameInput {
        feature_settings: hash,
        points: kps.iter().map(|k| k.point).collect(),
        segments: segs.iter().map(|s| s.endpoints).collect(),
        rows: NodeRows { dim, values },
    })
}

/// Matches frame `a`'s features to frame `b`'s: keypoints by mutual best BRIEF (Hamming)
/// distance among the keypoints of the other frame within `max_shift` normalised units (a
/// spatial gate: consecutive frames of a video move a feature by a few pixels, and a scene's
/// repeated corners — four corners of one block — look alike, so an ungated global match
/// confuses them or the cross-check drops them) and at most `max_hamming` bits apart;
/// segments by mutual nearest midpoint within `max_midpoint` normalised units and direction
/// within 15 degrees.
pub fn frame_matches(
    a: &FrameInput,
    fa: &FrameFeatures,
    b: &FrameInput,
    fb: &FrameFeatures,
    max_hamming: f32,
    max_shift: f64,
    max_midpoint: f64,
) -> Result<FrameMatches> {
    let da: Vec<_> = fa
        .keypoints
        .iter()
        .take(a.points.len())
        .map(|k| k.descriptor)
        .collect();
    let db: Vec<_> = fb
        .keypoints
        .iter()
        .take(b.points.len())
        .map(|k| k.descriptor)
        .collect();
    // Best gated candidate of each keypoint in the other frame: (index, bits), ties by index.
    let best = |from: &[geotask_geometry::Point],
                dfrom: &[geotask_features::Descriptor],
                to: &[geotask_geometry::Point],
                dto: &[geotask_features::Descriptor],
                i: usize|
     -> Option<usize> {
        let (p, d) = (from.get(i)?, dfrom.get(i)?);
        to.iter()
            .zip(dto)
            .enumerate()
            .filter(|(_, (q, _))| (q.x - p.x).hypot(q.y - p.y) <= max_shift)
            .map(|(j, (_, e))| (j, d.hamming(e)))
            .filter(|&(_, bits)| bits as f32 <= max_hamming)
            .min_by(|x, y| x.1.cmp(&y.1).then(x.0.cmp(&y.0)))
            .map(|(j, _)| j)
    };
    let keypoints = (0..a.points.len())
        .map(|i| {
            best(&a.points, &da, &b.points, &db, i)
                .filter(|&j| best(&b.points, &db, &a.points, &da, j) == Some(i))
                .map(|j| j as u16)
        })
        .collect();
    let mid = |s: &geotask_geometry::Segment| ((s[0].x + s[1].x) / 2.0, (s[0].y + s[1].y) / 2.0);
    let dir = |s: &geotask_geometry::Segment| {
        let (dx, dy) = (s[1].x - s[0].x, s[1].y - s[0].y);
        let n = (dx * dx + dy * dy).sqrt().max(1e-12);
        (dx / n, dy / n)
    };
    let nearest =
        |from: &[geotask_geometry::Segment], to: &[geotask_geometry::Segment], i: usize| {
            let (mx, my) = mid(&from[i]);
            let (ux, uy) = dir(&from[i]);
            to.iter()
                .enumerate()
                .filter(|(_, s)| {
                    let (vx, vy) = dir(s);
                    (ux * vx + uy * vy).abs() > 15f64.to_radians().cos()
                })
                .map(|(j, s)| {
                    let (x, y) = mid(s);
                    (j, ((x - mx).powi(2) + (y - my).powi(2)).sqrt())
                })
                .filter(|&(_, d)| d <= max_midpoint)
                .min_by(|x, y| x.1.total_cmp(&y.1))
                .map(|(j, _)| j)
        };
    let segments = (0..a.segments.len())
        .map(|i| {
            nearest(&a.segments, &b.segments, i)
                .filter(|&j| nearest(&b.segments, &a.segments, j) == Some(i))
                .map(|j| j as u16)
        })
        .collect();
    Ok(FrameMatches {
        keypoints,
        segments,
        ..FrameMatches::default()
    })
}

/// Where the cached task-function input of one video lives:
/// `dir/<stem>-<settings hash>.features` (a little-endian binary file, see [`save_frames`]).
pub fn cache_path(dir: &Path, stem: &str, hash: u64) -> PathBuf {
    dir.join(format!("{stem}-{hash:016x}.features"))
}

const MAGIC: &[u8; 8] = b"GTFEAT01";

/// What a features cache records of its video besides the features, so that a cache hit
/// needs no frame decoded: the frame size and every frame's time (to look its ground truth up).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct VideoSource {
    /// Frame width and height in pixels.
    pub size_px: (u32, u32),
    /// Each frame's log time, nanoseconds, in frame order.
    pub times_nanos: Vec<u64>,
}

/// Writes frames (and their matches, and optionally their video's [`VideoSource`])
/// atomically in a compact binary layout: magic, JSON header length + JSON header (hash,
/// per-frame point/segment counts and row dim, matches without their flow, source), then
/// every frame's points, segment endpoints (f64) and rows (f32), then the matches' flow.
pub fn save_frames(
    path: &Path,
    frames: &[FrameInput],
    matches: &[FrameMatches],
    source: Option<&VideoSource>,
) -> Result<()> {
    // The flow goes into the binary body (exact f64; JSON would round), the rest of the
    // matches into the header.
    let plain: Vec<FrameMatches> = matches
        .iter()
        .map(|m| FrameMatches {
            keypoints: m.keypoints.clone(),
            segments: m.segments.clone(),
            ..FrameMatches::default()
        })
        .collect();
    let header = serde_json::json!({
        "frames": frames.iter().map(|f| (f.feature_settings, f.points.len(), f.segments.len(), f.rows.dim)).collect::<Vec<_>>(),
        "matches": plain,
        "source": source,
    });
    let header = serde_json::to_vec(&header).map_err(|e| io_err(path, e))?;
    let mut out = Vec::new();
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&(header.len() as u64).to_le_bytes());
    out.extend_from_slice(&header);
    for f in frames {
        for p in &f.points {
            out.extend_from_slice(&p.x.to_le_bytes());
            out.extend_from_slice(&p.y.to_le_bytes());
        }
        for s in &f.segments {
            for p in s {
                out.extend_from_slice(&p.x.to_le_bytes());
                out.extend_from_slice(&p.y.to_le_bytes());
            }
        }
        for v in &f.rows.values {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    // Flow block: transitions, then per transition the point and segment counts (u32) and
    // per entry a present flag (u8) and the coordinates (f64), absent ones zero.
    out.extend_from_slice(&(matches.len() as u64).to_le_bytes());
    for m in matches {
        out.extend_from_slice(&(m.flow_points.len() as u32).to_le_bytes());
        out.extend_from_slice(&(m.flow_segments.len() as u32).to_le_bytes());
        for p in &m.flow_points {
            out.push(u8::from(p.is_some()));
            let p = p.unwrap_or_default();
            out.extend_from_slice(&p.x.to_le_bytes());
            out.extend_from_slice(&p.y.to_le_bytes());
        }
        for sg in &m.flow_segments {
            out.push(u8::from(sg.is_some()));
            for p in sg.unwrap_or_default() {
                out.extend_from_slice(&p.x.to_le_bytes());
                out.extend_from_slice(&p.y.to_le_bytes());
            }
        }
    }
    write_atomic(path, &out)?;
    Ok(())
}

type Header = (Vec<(u64, usize, usize, usize)>, Vec<FrameMatches>);

/// Frames, matches and (if recorded) the video's source, as [`load_frames`] reads them.
pub type CachedFrames = (Vec<FrameInput>, Vec<FrameMatches>, Option<VideoSource>);

/// Reads a file written by [`save_frames`]; a truncated or foreign file is a typed error. A
/// file written before sources were recorded reads with `None` for it.
pub fn load_frames(path: &Path) -> Result<CachedFrames> {
    let bytes = std::fs::read(path).map_err(|e| io_err(path, e))?;
    let bad = |detail: &str| Error::Invalid {
        what: "features cache",
        detail: format!("{}: {detail}", path.display()),
    };
    if bytes.len() < 16 || &bytes[..8] != MAGIC {
        return Err(bad("not a features cache file"));
    }
    let mut len8 = [0u8; 8];
    len8.copy_from_slice(&bytes[8..16]);
    let hlen = usize::try_from(u64::from_le_bytes(len8)).map_err(|_| bad("header length"))?;
    let body = bytes
        .get(16..16 + hlen)
        .ok_or_else(|| bad("truncated header"))?;
    let value: serde_json::Value = serde_json::from_slice(body).map_err(|e| bad(&e.to_string()))?;
    let frames_meta: Vec<(u64, usize, usize, usize)> =
        serde_json::from_value(value["frames"].clone()).map_err(|e| bad(&e.to_string()))?;
    let matches: Vec<FrameMatches> =
        serde_json::from_value(value["matches"].clone()).map_err(|e| bad(&e.to_string()))?;
    let source: Option<VideoSource> = match &value["source"] {
        serde_json::Value::Null => None,
        v => Some(serde_json::from_value(v.clone()).map_err(|e| bad(&e.to_string()))?),
    };
    if let Some(src) = &source
        && src.times_nanos.len() != frames_meta.len()
    {
        return Err(bad("source times do not match the frame count"));
    }
    let header: Header = (frames_meta, matches);
    let at = std::cell::Cell::new(16 + hlen);
    let take = |n: usize| -> Result<&[u8]> {
        let s = bytes
            .get(at.get()..at.get() + n)
            .ok_or_else(|| bad("truncated body"))?;
        at.set(at.get() + n);
        Ok(s)
    };
    let f64_at = |s: &[u8], i: usize| {
        let mut b = [0u8; 8];
        b.copy_from_slice(&s[8 * i..8 * i + 8]);
        f64::from_le_bytes(b)
    };
    let u64_at = |s: &[u8]| {
        let mut b = [0u8; 8];
        b.copy_from_slice(&s[..8]);
        u64::from_le_bytes(b)
    };
    let mut frames = Vec::with_capacity(header.0.len());
    for &(hash, m, s, dim) in &header.0 {
        let pts = take(16 * m)?;
        let points = (0..m)
            .map(|i| geotask_geometry::Point::new(f64_at(pts, 2 * i), f64_at(pts, 2 * i + 1)))
            .collect::<std::result::Result<Vec<_>, _>>()?;
        let sg = take(32 * s)?;
        let segments = (0..s)
            .map(|i| {
                Ok([
                    geotask_geometry::Point::new(f64_at(sg, 4 * i), f64_at(sg, 4 * i + 1))?,
                    geotask_geometry::Point::new(f64_at(sg, 4 * i + 2), f64_at(sg, 4 * i + 3))?,
                ])
            })
            .collect::<Result<Vec<_>>>()?;
        let n = (m + 2 * s) * dim;
        let raw = take(4 * n)?;
        let values = raw
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        frames.push(FrameInput {
            feature_settings: hash,
            points,
            segments,
            rows: NodeRows { dim, values },
        });
    }
    // The flow block (absent in files written before flow was recorded).
    let mut matches = header.1;
    if at.get() < bytes.len() {
        let count = u64_at(take(8)?);
        if count != matches.len() as u64 {
            return Err(bad("flow block does not match the transitions"));
        }
        let point =
            |b: &[u8], i: usize| geotask_geometry::Point::new(f64_at(b, i), f64_at(b, i + 1));
        for m in &mut matches {
            let counts = take(8)?;
            let np = u64::from(u32::from_le_bytes([
                counts[0], counts[1], counts[2], counts[3],
            ]));
            let ns = u64::from(u32::from_le_bytes([
                counts[4], counts[5], counts[6], counts[7],
            ]));
            let np = usize::try_from(np).map_err(|_| bad("flow count"))?;
            let ns = usize::try_from(ns).map_err(|_| bad("flow count"))?;
            m.flow_points = (0..np)
                .map(|_| {
                    let flag = take(1)?[0];
                    let b = take(16)?;
                    Ok(if flag == 1 { Some(point(b, 0)?) } else { None })
                })
                .collect::<Result<_>>()?;
            m.flow_segments = (0..ns)
                .map(|_| {
                    let flag = take(1)?[0];
                    let b = take(32)?;
                    Ok(if flag == 1 {
                        Some([point(b, 0)?, point(b, 2)?])
                    } else {
                        None
                    })
                })
                .collect::<Result<_>>()?;
        }
    }
    if at.get() != bytes.len() {
        return Err(bad("trailing bytes"));
    }
    Ok((frames, matches, source))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_hash_changes_with_settings() {
        let a = FeatureSettings {
            orb: OrbParams::default(),
            lines: LsdParams::default(),
            encoder: EncoderKind::Deep,
            max_keypoints: 60,
            max_segments: 64,
            selection: KeypointSelection::Spread,
        };
        let mut b = a.clone();
        b.orb.max_features = 400;
        assert_ne!(a.hash().unwrap(), b.hash().unwrap());
        assert_eq!(a.hash().unwrap(), a.clone().hash().unwrap());
        let mut c = a.clone();
        c.selection = KeypointSelection::Strongest;
        assert_ne!(a.hash().unwrap(), c.hash().unwrap());
    }

    #[test]
    fn gated_matching_follows_a_shifted_frame() {
        // Frame b is frame a moved 3 px right: every match must move by 3 px, and most
        // keypoints must find one.
        let a_img = geotask_features::synthetic::texture(320, 240, 11);
        let mut b_img = a_img.clone();
        for (x, y, p) in b_img.enumerate_pixels_mut() {
            *p = *a_img.get_pixel(x.saturating_sub(3), y);
        }
        let settings = FeatureSettings {
            orb: OrbParams::default(),
            lines: LsdParams::default(),
            encoder: EncoderKind::Sift,
            max_keypoints: 60,
            max_segments: 4,
            selection: KeypointSelection::Spread,
        };
        let ex =
            geotask_features::FeatureExtractor::new(OrbParams::default(), LsdParams::default())
                .unwrap();
        let fa = select_features(&ex.extract(&a_img).unwrap(), &settings);
        let fb = select_features(&ex.extract(&b_img).unwrap(), &settings);
        let (ia, ib) = (
            frame_input(&fa, &settings).unwrap(),
            frame_input(&fb, &settings).unwrap(),
        );
        let m = frame_matches(&ia, &fa, &ib, &fb, 64.0, 0.1, 0.1).unwrap();
        let (mut matched, mut wrong) = (0, 0);
        for (i, j) in m.keypoints.iter().enumerate() {
            let Some(j) = j else { continue };
            matched += 1;
            let (ka, kb) = (
                fa.keypoints[i].keypoint,
                fb.keypoints[usize::from(*j)].keypoint,
            );
            let (dx, dy) = (kb.x - ka.x, kb.y - ka.y);
            // Coarser pyramid levels locate a corner to about 2 px.
            wrong += usize::from(!((dx - 3.0).abs() <= 2.5 && dy.abs() <= 2.5));
        }
        assert!(
            matched * 10 >= ia.points.len() * 7,
            "{matched} of {} matched",
            ia.points.len()
        );
        // The texture repeats itself in places: allow a few look-alikes inside the gate.
        assert!(
            wrong * 20 <= matched,
            "{wrong} of {matched} matches moved elsewhere"
        );
        // A gate of 1 px cannot reach a 3-px move: nothing is matched.
        let tight = frame_matches(&ia, &fa, &ib, &fb, 64.0, 1.0 / 160.0, 0.1).unwrap();
        assert!(tight.keypoints.iter().all(Option::is_none));
    }

    #[test]
    fn spread_selection_covers_the_frame_without_duplicates() {
        // A textured left half and a sparser right half: the strongest corners crowd left.
        let mut img = geotask_features::synthetic::texture(320, 240, 5);
        for (x, _, p) in img.enumerate_pixels_mut() {
            if x >= 160 {
                p.0[0] = p.0[0] / 4 + 96;
            }
        }
        let features =
            geotask_features::FeatureExtractor::new(OrbParams::default(), LsdParams::default())
                .unwrap()
                .extract(&img)
                .unwrap();
        let mut settings = FeatureSettings {
            orb: OrbParams::default(),
            lines: LsdParams::default(),
            encoder: EncoderKind::Deep,
            max_keypoints: 40,
            max_segments: 5,
            selection: KeypointSelection::Strongest,
        };
        let strongest = select_features(&features, &settings);
        assert_eq!(strongest.keypoints[..], features.keypoints[..40]);
        assert!(strongest.segments.len() <= 5);
        settings.selection = KeypointSelection::Spread;
        let spread = select_features(&features, &settings);
        assert_eq!(spread.keypoints.len(), 40);
        let min = SPREAD_MIN_SEPARATION * 320.0;
        for (i, a) in spread.keypoints.iter().enumerate() {
            for b in &spread.keypoints[i + 1..] {
                let d = (a.keypoint.x - b.keypoint.x).hypot(a.keypoint.y - b.keypoint.y);
                assert!(d >= min, "two kept keypoints {d} px apart");
            }
        }
        let cells = |f: &FrameFeatures| {
            let mut seen = std::collections::BTreeSet::new();
            for k in &f.keypoints {
                seen.insert(((k.keypoint.x / 40.0) as u32, (k.keypoint.y / 40.0) as u32));
            }
            seen.len()
        };
        assert!(
            cells(&spread) > cells(&strongest),
            "spread {} cells, strongest {}",
            cells(&spread),
            cells(&strongest)
        );
        let right =
            |f: &FrameFeatures| f.keypoints.iter().filter(|k| k.keypoint.x >= 160.0).count();
        assert!(right(&spread) > right(&strongest));
        // Deterministic.
        assert_eq!(select_features(&features, &settings), spread);
    }

    #[test]
    fn cache_round_trip_and_truncation() {
        let (demo, _) = crate::synthetic::approaching_pair(&crate::synthetic::SyntheticParams {
            frames: 3,
            ..Default::default()
        })
        .unwrap();
        let dir = std::env::temp_dir().join(format!("geotask-cache-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = cache_path(&dir, "v", 7);
        save_frames(&path, &demo.frames, &demo.matches, None).unwrap();
        let (frames, matches, source) = load_frames(&path).unwrap();
        assert_eq!(source, None);
        assert_eq!(frames, demo.frames);
        assert_eq!(matches, demo.matches);
        // With the video's source recorded.
        let src = VideoSource {
            size_px: (64, 48),
            times_nanos: vec![0, 33_333_333, 66_666_666],
        };
        save_frames(&path, &demo.frames, &demo.matches, Some(&src)).unwrap();
        let (frames, _, source) = load_frames(&path).unwrap();
        assert_eq!(frames, demo.frames);
        assert_eq!(source, Some(src.clone()));
        // A source whose times disagree with the frames is refused.
        let wrong = VideoSource {
            times_nanos: vec![0],
            ..src
        };
        save_frames(&path, &demo.frames, &demo.matches, Some(&wrong)).unwrap();
        assert!(load_frames(&path).is_err());
        save_frames(&path, &demo.frames, &demo.matches, None).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 3]).unwrap();
        assert!(load_frames(&path).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
