//! From the features crate's per-frame record to task-function input, and the frame-to-frame
//! matches GCR uses; the feature settings are hashed so a model can refuse features computed
//! otherwise, and so a features cache is keyed by them.
//!
//! Node rows per encoder: `deep` — the 20x20 patch (keypoints and segment endpoints); `sift`
//! — the SIFT-style descriptor of the same patches; `orb` — the 256 BRIEF bits, which the
//! features crate computes at keypoints only, so the ORB-graph's frames carry no segments and
//! it supports PP only (`train` refuses ORB with PL/LL).

use std::path::{Path, PathBuf};

use geotask_features::{
    FrameFeatures, LsdParams, MatchParams, OrbParams, brief_bits_f32, match_hamming,
    sift_descriptor,
};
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
    /// Keypoints kept per frame (strongest first).
    pub max_keypoints: usize,
    /// Segments kept per frame (longest first).
    pub max_segments: usize,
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

/// The task-function input of one frame: the first `max_keypoints` keypoints and
/// `max_segments` segments, with rows for `settings.encoder`.
pub fn frame_input(features: &FrameFeatures, settings: &FeatureSettings) -> Result<FrameInput> {
    let hash = settings.hash()?;
    let kps = &features.keypoints[..features.keypoints.len().min(settings.max_keypoints)];
    // BRIEF bits exist at keypoints only, so the ORB-graph's input has no segments (PP only).
    let seg_cap = match settings.encoder {
        EncoderKind::Orb => 0,
        _ => settings.max_segments,
    };
    let segs = &features.segments[..features.segments.len().min(seg_cap)];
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
        for patch in &s.patches {
            match settings.encoder {
                EncoderKind::Deep => values.extend_from_slice(&patch.values),
                EncoderKind::Sift => values.extend(sift_descriptor(patch)),
                EncoderKind::Orb => {
                    return Err(Error::Invalid {
                        what: "orb encoder",
                        detail:
                            "BRIEF descriptors exist at keypoints only; use deep or sift for PL/LL"
                                .to_owned(),
                    });
                }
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

/// Matches frame `a`'s features to frame `b`'s: keypoints by cross-checked Hamming matching of
/// their BRIEF descriptors (at most `max_hamming` bits apart); segments by mutual nearest
/// midpoint within `max_midpoint` normalised units and direction within 15 degrees.
pub fn frame_matches(
    a: &FrameInput,
    fa: &FrameFeatures,
    b: &FrameInput,
    fb: &FrameFeatures,
    max_hamming: f32,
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
    let params = MatchParams {
        max_distance: Some(max_hamming),
        ..MatchParams::default()
    };
    let mut keypoints = vec![None; a.points.len()];
    for m in match_hamming(&da, &db, &params)? {
        if let Some(slot) = keypoints.get_mut(m.query) {
            *slot = Some(m.train as u16);
        }
    }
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
    })
}

/// Where the cached task-function input of one video lives:
/// `dir/<stem>-<settings hash>.features` (a little-endian binary file, see [`save_frames`]).
pub fn cache_path(dir: &Path, stem: &str, hash: u64) -> PathBuf {
    dir.join(format!("{stem}-{hash:016x}.features"))
}

const MAGIC: &[u8; 8] = b"GTFEAT01";

/// Writes frames (and their matches) atomically in a compact binary layout:
/// magic, JSON header length + JSON header (hash, per-frame point/segment counts and row
/// dim, matches), then every frame's points, segment endpoints (f64) and rows (f32).
pub fn save_frames(path: &Path, frames: &[FrameInput], matches: &[FrameMatches]) -> Result<()> {
    let header = serde_json::json!({
        "frames": frames.iter().map(|f| (f.feature_settings, f.points.len(), f.segments.len(), f.rows.dim)).collect::<Vec<_>>(),
        "matches": matches,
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
    write_atomic(path, &out)?;
    Ok(())
}

type Header = (Vec<(u64, usize, usize, usize)>, Vec<FrameMatches>);

/// Reads a file written by [`save_frames`]; a truncated or foreign file is a typed error.
pub fn load_frames(path: &Path) -> Result<(Vec<FrameInput>, Vec<FrameMatches>)> {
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
    let header: Header = (frames_meta, matches);
    let mut at = 16 + hlen;
    let mut take = |n: usize| -> Result<&[u8]> {
        let s = bytes.get(at..at + n).ok_or_else(|| bad("truncated body"))?;
        at += n;
        Ok(s)
    };
    let f64_at = |s: &[u8], i: usize| {
        let mut b = [0u8; 8];
        b.copy_from_slice(&s[8 * i..8 * i + 8]);
        f64::from_le_bytes(b)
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
    if at != bytes.len() {
        return Err(bad("trailing bytes"));
    }
    Ok((frames, header.1))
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
        };
        let mut b = a.clone();
        b.orb.max_features = 400;
        assert_ne!(a.hash().unwrap(), b.hash().unwrap());
        assert_eq!(a.hash().unwrap(), a.clone().hash().unwrap());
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
        save_frames(&path, &demo.frames, &demo.matches).unwrap();
        let (frames, matches) = load_frames(&path).unwrap();
        assert_eq!(frames, demo.frames);
        assert_eq!(matches, demo.matches);
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 3]).unwrap();
        assert!(load_frames(&path).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
