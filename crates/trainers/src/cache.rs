//! From the features crate's per-frame record to task-function input, and the frame-to-frame
//! matches GCR uses; the feature settings are hashed so a model can refuse features computed
//! otherwise, and so a features cache is keyed by them.
//!
//! Node rows per encoder: `deep` — the 20x20 patch (keypoints and segment endpoints); `sift`
//! — the SIFT-style descriptor of the same patches; `orb` — the 256 BRIEF bits, which the
//! features crate computes at keypoints only, so the ORB-graph's frames carry no segments and
//! it supports PP only (`train` refuses ORB with PL/LL).

use std::path::{Path, PathBuf};

use geotask_features::correspond::{self, MatchGate};
use geotask_features::{
    Descriptor, FrameFeatures, LsdParams, OrbParams, PatchColour, brief_bits_f32, sift_descriptor,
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
    /// Keypoints kept per frame.
    pub max_keypoints: usize,
    /// Segments kept per frame (longest first).
    pub max_segments: usize,
    /// How the kept keypoints are chosen among ORB's detections.
    #[serde(default)]
    pub selection: KeypointSelection,
    /// The deep encoder's patches in grey or colour (thesis 7.2.2's `c` channels). Grey is
    /// left out of the JSON, so settings from before colour keep their hash.
    #[serde(default, skip_serializing_if = "PatchColour::is_grey")]
    pub patch_colour: PatchColour,
    /// The deep encoder's patch side at 640x480 in pixels, scaled with the frame
    /// (`FeatureExtractor::with_patch_side`). The thesis's 20 is left out of the JSON, so
    /// settings from before the option keep their hash.
    #[serde(
        default = "default_patch_side_px",
        skip_serializing_if = "is_default_patch_side_px"
    )]
    pub patch_side_px: usize,
}

/// The thesis's patch side at 640x480 (7.2.2: `w0 = h0 = 20`).
pub fn default_patch_side_px() -> usize {
    geotask_features::REFERENCE_PATCH_SIDE_PX
}

fn is_default_patch_side_px(side: &usize) -> bool {
    *side == default_patch_side_px()
}

pub use geotask_features::correspond::{KeypointSelection, SPREAD_GRID, SPREAD_MIN_SEPARATION};

/// The candidates of one frame: `features` with its keypoints chosen by
/// `settings.selection` (at most `max_keypoints`) and its segments cut to `max_segments`
/// (longest first; none for the ORB-graph). Everything downstream ([`frame_input`],
/// [`frame_matches`]) takes the frame's records in the returned order. A thin adapter over
/// [`geotask_features::select_features`].
pub fn select_features(features: &FrameFeatures, settings: &FeatureSettings) -> FrameFeatures {
    geotask_features::select_features(
        features,
        settings.selection,
        settings.max_keypoints,
        settings.max_segments,
    )
}

impl FeatureSettings {
    /// Channels of the deep encoder's patches (1 grey, 3 colour; the descriptor encoders
    /// describe the luma either way).
    pub fn patch_channels(&self) -> usize {
        self.patch_colour.channels()
    }

    /// FNV-1a (64-bit) of the settings' canonical JSON: stable across runs and machines.
    pub fn hash(&self) -> Result<u64> {
        let text = serde_json::to_string(self).map_err(|e| Error::Invalid {
            what: "feature settings",
            detail: e.to_string(),
        })?;
        Ok(fnv1a(text.as_bytes()))
    }

    /// Length of one node row for the encoder (`channels x patch_side^2`, 256 or 128).
    pub fn row_dim(&self, patch_side: usize) -> usize {
        match self.encoder {
            EncoderKind::Deep => self.patch_channels() * patch_side * patch_side,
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

/// Matches frame `a`'s features to frame `b`'s (the task-function inputs `a`, `b` and the
/// features `fa`, `fb` they were made from): keypoints by
/// [`geotask_features::correspond::match_keypoints`] (mutual best BRIEF distance within
/// `max_shift` normalised units and at most `max_hamming` bits apart), segments by
/// [`geotask_features::correspond::match_segments`] (mutual nearest midpoint within
/// `max_midpoint` normalised units and direction within 15 degrees). A thin adapter: the
/// matches carry no flow.
///
/// # Errors
/// When `fa` (`fb`) has fewer keypoints than `a` (`b`) has points, or for a bad gate.
pub fn frame_matches(
    a: &FrameInput,
    fa: &FrameFeatures,
    b: &FrameInput,
    fb: &FrameFeatures,
    max_hamming: f32,
    max_shift: f64,
    max_midpoint: f64,
) -> Result<FrameMatches> {
    let gate = MatchGate {
        max_hamming_bits: max_hamming,
        max_shift,
        max_midpoint,
    };
    // The input's points are the features' first ones, in order.
    let descriptors = |input: &FrameInput, f: &FrameFeatures| -> Vec<Descriptor> {
        f.keypoints
            .iter()
            .take(input.points.len())
            .map(|k| k.descriptor)
            .collect()
    };
    let keypoints = correspond::match_keypoints(
        &a.points,
        &descriptors(a, fa),
        &b.points,
        &descriptors(b, fb),
        &gate,
    )?;
    let segments = correspond::match_segments(&a.segments, &b.segments, &gate)?;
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
    // Every size read from the file is checked before it is used: a crafted length must give
    // a typed error, not an overflow (found by the cache fuzz target's design review).
    let end = 16usize
        .checked_add(hlen)
        .ok_or_else(|| bad("header length"))?;
    let body = bytes.get(16..end).ok_or_else(|| bad("truncated header"))?;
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
    let at = std::cell::Cell::new(end);
    let take = |n: Option<usize>| -> Result<&[u8]> {
        let n = n.ok_or_else(|| bad("sizes overflow"))?;
        let stop = at
            .get()
            .checked_add(n)
            .ok_or_else(|| bad("truncated body"))?;
        let s = bytes
            .get(at.get()..stop)
            .ok_or_else(|| bad("truncated body"))?;
        at.set(stop);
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
        let pts = take(m.checked_mul(16))?;
        let points = (0..m)
            .map(|i| geotask_geometry::Point::new(f64_at(pts, 2 * i), f64_at(pts, 2 * i + 1)))
            .collect::<std::result::Result<Vec<_>, _>>()?;
        let sg = take(s.checked_mul(32))?;
        let segments = (0..s)
            .map(|i| {
                Ok([
                    geotask_geometry::Point::new(f64_at(sg, 4 * i), f64_at(sg, 4 * i + 1))?,
                    geotask_geometry::Point::new(f64_at(sg, 4 * i + 2), f64_at(sg, 4 * i + 3))?,
                ])
            })
            .collect::<Result<Vec<_>>>()?;
        let n = s
            .checked_mul(2)
            .and_then(|x| x.checked_add(m))
            .and_then(|x| x.checked_mul(dim));
        let raw = take(n.and_then(|n| n.checked_mul(4)))?;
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
        let count = u64_at(take(Some(8))?);
        if count != matches.len() as u64 {
            return Err(bad("flow block does not match the transitions"));
        }
        let point =
            |b: &[u8], i: usize| geotask_geometry::Point::new(f64_at(b, i), f64_at(b, i + 1));
        for m in &mut matches {
            let counts = take(Some(8))?;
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
                    let flag = take(Some(1))?[0];
                    let b = take(Some(16))?;
                    Ok(if flag == 1 { Some(point(b, 0)?) } else { None })
                })
                .collect::<Result<_>>()?;
            m.flow_segments = (0..ns)
                .map(|_| {
                    let flag = take(Some(1))?[0];
                    let b = take(Some(32))?;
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
            patch_colour: Default::default(),
            patch_side_px: default_patch_side_px(),
        };
        let mut b = a.clone();
        b.orb.max_features = 400;
        assert_ne!(a.hash().unwrap(), b.hash().unwrap());
        assert_eq!(a.hash().unwrap(), a.clone().hash().unwrap());
        let mut c = a.clone();
        c.selection = KeypointSelection::Strongest;
        assert_ne!(a.hash().unwrap(), c.hash().unwrap());
        // Grey is left out of the JSON: the settings of runs trained before colour existed
        // keep their hash (the system crate's fixture run is checked against it).
        let json = serde_json::to_string(&a).unwrap();
        assert!(!json.contains("patch_colour"), "{json}");
        let mut d = a.clone();
        d.patch_colour = PatchColour::Rgb;
        assert_ne!(a.hash().unwrap(), d.hash().unwrap());
        let back: FeatureSettings =
            serde_json::from_str(&serde_json::to_string(&d).unwrap()).unwrap();
        assert_eq!(back, d);
        // Likewise the thesis's patch side; another side is part of the hash and read back.
        assert!(!json.contains("patch_side_px"), "{json}");
        let mut e = a.clone();
        e.patch_side_px = 32;
        assert_ne!(a.hash().unwrap(), e.hash().unwrap());
        let back: FeatureSettings =
            serde_json::from_str(&serde_json::to_string(&e).unwrap()).unwrap();
        assert_eq!(back, e);
    }

    #[test]
    fn colour_rows_hold_three_planes_per_node() {
        let grey = geotask_features::synthetic::texture(320, 240, 5);
        let rgb = image::RgbImage::from_fn(320, 240, |x, y| {
            let g = grey.get_pixel(x, y).0[0];
            image::Rgb([g, 255 - g, g / 2])
        });
        let mut settings = FeatureSettings::for_encoder(EncoderKind::Deep);
        settings.patch_colour = PatchColour::Rgb;
        let ex =
            geotask_features::FeatureExtractor::new(OrbParams::default(), LsdParams::default())
                .unwrap();
        let f = select_features(&ex.extract_with(&grey, Some(&rgb)).unwrap(), &settings);
        let input = frame_input(&f, &settings).unwrap();
        let side = f.patch_side_px;
        assert_eq!(input.rows.dim, 3 * side * side);
        assert_eq!(
            input.rows.values.len(),
            (f.keypoints.len() + 2 * f.segments.len()) * 3 * side * side
        );
        // Grey features under colour settings are refused, not silently read as colour.
        let f = select_features(&ex.extract(&grey).unwrap(), &settings);
        assert!(frame_input(&f, &settings).is_err());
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
            patch_colour: Default::default(),
            patch_side_px: default_patch_side_px(),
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

    #[test]
    fn crafted_sizes_are_typed_errors_not_overflows() {
        let dir = std::env::temp_dir().join(format!("geotask-cache-craft-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("crafted.bin");
        let file = |hlen: u64, header: &str| {
            let mut b = MAGIC.to_vec();
            b.extend_from_slice(&hlen.to_le_bytes());
            b.extend_from_slice(header.as_bytes());
            b
        };
        // A header length at the top of the range, and frame sizes whose byte counts overflow.
        let huge = usize::MAX / 4;
        let cases = [
            file(u64::MAX, "{}"),
            file(
                64,
                &format!(r#"{{"frames":[[1,{huge},0,1]],"matches":[]}}"#),
            ),
            file(
                64,
                &format!(r#"{{"frames":[[1,1,{huge},{huge}]],"matches":[]}}"#),
            ),
        ];
        for bytes in cases {
            let mut bytes = bytes;
            // Fix the declared header length to the real one where it was not the point.
            let real = (bytes.len() - 16) as u64;
            if u64::from_le_bytes(bytes[8..16].try_into().unwrap()) != u64::MAX {
                bytes[8..16].copy_from_slice(&real.to_le_bytes());
            }
            std::fs::write(&path, &bytes).unwrap();
            let err = load_frames(&path).unwrap_err();
            assert!(err.to_string().contains("features cache"), "{err}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
