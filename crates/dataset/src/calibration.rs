//! The ROS `camera_info` YAML file, as written by the `camera_calibration` node and read by
//! `camera_info_manager` / `camera_calibration_parsers`, parsed and written by hand.
//!
//! Why a hand parser and not a YAML crate: the format is fixed (nine keys, four of them
//! `{rows, cols, data}` matrices), `serde_yaml` is deprecated and unmaintained, and a small
//! parser gives line-numbered errors and checks `rows * cols == data.len()`. It accepts what the
//! ROS tools write and what people hand-edit: `#` comments, blank lines, quoted or bare
//! strings, flow lists (`[1, 2, 3]`) on one line or wrapped over several, block lists
//! (`- 1.0`), and keys in any order. Anchors, tags and multi-document files are not accepted.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::msgs::{CameraInfo, Header, RegionOfInterest};
use crate::{Error, Result};

/// The contents of a `camera_info` YAML file.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraCalibration {
    /// Image columns.
    pub image_width: u32,
    /// Image rows.
    pub image_height: u32,
    /// Camera name (e.g. `narrow_stereo`).
    pub camera_name: String,
    /// Intrinsic matrix, 3x3 row-major.
    pub camera_matrix: [f64; 9],
    /// `plumb_bob`, `rational_polynomial`, `equidistant`, ...
    pub distortion_model: String,
    /// Distortion coefficients (a 1 x n matrix in the file).
    pub distortion_coefficients: Vec<f64>,
    /// Rectification matrix, 3x3 row-major.
    pub rectification_matrix: [f64; 9],
    /// Projection matrix, 3x4 row-major.
    pub projection_matrix: [f64; 12],
}

impl CameraCalibration {
    /// A pinhole camera without distortion: `fx = fy = focal_px`, principal point at the image
    /// centre, identity rectification, `P = [K | 0]`.
    pub fn pinhole(name: &str, width: u32, height: u32, focal_px: f64) -> Self {
        let cx = f64::from(width) / 2.0;
        let cy = f64::from(height) / 2.0;
        Self {
            image_width: width,
            image_height: height,
            camera_name: name.into(),
            camera_matrix: [focal_px, 0.0, cx, 0.0, focal_px, cy, 0.0, 0.0, 1.0],
            distortion_model: "plumb_bob".into(),
            distortion_coefficients: vec![0.0; 5],
            rectification_matrix: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            projection_matrix: [
                focal_px, 0.0, cx, 0.0, 0.0, focal_px, cy, 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
        }
    }

    /// The equivalent `sensor_msgs/msg/CameraInfo` (no binning, full-frame ROI).
    pub fn to_camera_info(&self, header: Header) -> CameraInfo {
        CameraInfo {
            header,
            height: self.image_height,
            width: self.image_width,
            distortion_model: self.distortion_model.clone(),
            d: self.distortion_coefficients.clone(),
            k: self.camera_matrix,
            r: self.rectification_matrix,
            p: self.projection_matrix,
            binning_x: 0,
            binning_y: 0,
            roi: RegionOfInterest::default(),
        }
    }

    /// From a `CameraInfo` message (the message carries no camera name).
    pub fn from_camera_info(camera_name: &str, info: &CameraInfo) -> Self {
        Self {
            image_width: info.width,
            image_height: info.height,
            camera_name: camera_name.into(),
            camera_matrix: info.k,
            distortion_model: info.distortion_model.clone(),
            distortion_coefficients: info.d.clone(),
            rectification_matrix: info.r,
            projection_matrix: info.p,
        }
    }

    /// Reads a `camera_info` YAML file.
    pub fn read(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            action: "reading",
            source,
        })?;
        Self::parse_named(&text, path)
    }

    /// Parses YAML text (errors name the file `<string>`).
    pub fn parse(text: &str) -> Result<Self> {
        Self::parse_named(text, Path::new("<string>"))
    }

    fn parse_named(text: &str, path: &Path) -> Result<Self> {
        Parser::new(text, path).parse()
    }

    /// The YAML text, in the layout of the ROS `camera_calibration` node (numbers in Rust's
    /// shortest round-trip form, so reading it back gives identical values).
    pub fn to_yaml(&self) -> String {
        fn list(v: &[f64]) -> String {
            v.iter()
                .map(|x| format_f64(*x))
                .collect::<Vec<_>>()
                .join(", ")
        }
        fn matrix(out: &mut String, key: &str, rows: usize, cols: usize, data: &[f64]) {
            let _ = writeln!(
                out,
                "{key}:\n  rows: {rows}\n  cols: {cols}\n  data: [{}]",
                list(data)
            );
        }
        let mut out = String::new();
        let _ = writeln!(out, "image_width: {}", self.image_width);
        let _ = writeln!(out, "image_height: {}", self.image_height);
        let _ = writeln!(out, "camera_name: {}", quote_if_needed(&self.camera_name));
        matrix(&mut out, "camera_matrix", 3, 3, &self.camera_matrix);
        let _ = writeln!(
            out,
            "distortion_model: {}",
            quote_if_needed(&self.distortion_model)
        );
        matrix(
            &mut out,
            "distortion_coefficients",
            1,
            self.distortion_coefficients.len(),
            &self.distortion_coefficients,
        );
        matrix(
            &mut out,
            "rectification_matrix",
            3,
            3,
            &self.rectification_matrix,
        );
        matrix(&mut out, "projection_matrix", 3, 4, &self.projection_matrix);
        out
    }

    /// Writes the YAML file atomically (temporary file, then rename).
    pub fn write(&self, path: impl AsRef<Path>) -> Result<()> {
        crate::write_atomically(path.as_ref(), self.to_yaml().as_bytes())
    }
}

fn format_f64(x: f64) -> String {
    if x.is_finite() && x == x.trunc() && x.abs() < 1e15 {
        // `1` reads as an integer in YAML; ROS writes `1.` or `1.0`; both parse as floats.
        format!("{x:.1}")
    } else {
        format!("{x}")
    }
}

fn quote_if_needed(s: &str) -> String {
    let plain = !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.' | '/'));
    if plain {
        s.to_string()
    } else {
        format!("\"{}\"", s.replace('\\', "\\\\").replace('"', "\\\""))
    }
}

#[derive(Debug, Default)]
struct Matrix {
    rows: Option<(usize, usize)>,
    cols: Option<(usize, usize)>,
    data: Option<(usize, Vec<f64>)>,
}

struct Parser<'a> {
    lines: Vec<(usize, &'a str)>,
    pos: usize,
    path: PathBuf,
}

fn strip_comment(line: &str) -> &str {
    // A `#` starts a comment unless inside quotes.
    let mut in_quote: Option<char> = None;
    for (i, c) in line.char_indices() {
        match (c, in_quote) {
            ('"' | '\'', None) => in_quote = Some(c),
            (q, Some(open)) if q == open => in_quote = None,
            ('#', None) if i == 0 || line[..i].ends_with([' ', '\t']) => return &line[..i],
            _ => {}
        }
    }
    line
}

impl<'a> Parser<'a> {
    fn new(text: &'a str, path: &Path) -> Self {
        let lines = text
            .lines()
            .enumerate()
            .map(|(i, l)| (i + 1, strip_comment(l).trim_end()))
            .filter(|(_, l)| !l.trim().is_empty() && l.trim() != "---")
            .collect();
        Self {
            lines,
            pos: 0,
            path: path.to_path_buf(),
        }
    }

    fn err(&self, line: usize, detail: impl Into<String>) -> Error {
        Error::Yaml {
            path: self.path.clone(),
            line,
            detail: detail.into(),
        }
    }

    fn parse(mut self) -> Result<CameraCalibration> {
        let mut width = None;
        let mut height = None;
        let mut name = None;
        let mut model = None;
        let mut matrices: [(&str, Matrix); 4] = [
            ("camera_matrix", Matrix::default()),
            ("distortion_coefficients", Matrix::default()),
            ("rectification_matrix", Matrix::default()),
            ("projection_matrix", Matrix::default()),
        ];
        while self.pos < self.lines.len() {
            let (line_no, line) = self.lines[self.pos];
            self.pos += 1;
            if line.starts_with([' ', '\t']) {
                return Err(self.err(
                    line_no,
                    format!("unexpected indented line `{}`", line.trim()),
                ));
            }
            let (key, value) = split_key(line).ok_or_else(|| {
                self.err(line_no, format!("expected `key: value`, found `{line}`"))
            })?;
            let seen = |slot: bool| {
                if slot {
                    Err(self.err(line_no, format!("duplicate key `{key}`")))
                } else {
                    Ok(())
                }
            };
            match key {
                "image_width" => {
                    seen(width.is_some())?;
                    width = Some(self.parse_u32(line_no, key, value)?);
                }
                "image_height" => {
                    seen(height.is_some())?;
                    height = Some(self.parse_u32(line_no, key, value)?);
                }
                "camera_name" => {
                    seen(name.is_some())?;
                    name = Some(self.parse_string(line_no, value)?);
                }
                "distortion_model" => {
                    seen(model.is_some())?;
                    model = Some(self.parse_string(line_no, value)?);
                }
                _ => {
                    let Some(slot) = matrices.iter().position(|(k, _)| *k == key) else {
                        return Err(self.err(line_no, format!("unknown key `{key}`")));
                    };
                    let m = &matrices[slot].1;
                    seen(m.rows.is_some() || m.cols.is_some() || m.data.is_some())?;
                    if !value.is_empty() {
                        return Err(self.err(
                            line_no,
                            format!("`{key}` must be a mapping with rows, cols and data"),
                        ));
                    }
                    matrices[slot].1 = self.parse_matrix(line_no, key)?;
                }
            }
        }
        let missing = |k: &str| self.err(0, format!("missing key `{k}`"));
        let image_width = width.ok_or_else(|| missing("image_width"))?;
        let image_height = height.ok_or_else(|| missing("image_height"))?;
        let camera_name = name.unwrap_or_default();
        let distortion_model = model.ok_or_else(|| missing("distortion_model"))?;
        let [(_, k), (_, d), (_, r), (_, p)] = matrices;
        let camera_matrix = self.fixed::<9>("camera_matrix", k, Some((3, 3)))?;
        let distortion_coefficients = self.checked("distortion_coefficients", d, None)?;
        let rectification_matrix = self.fixed::<9>("rectification_matrix", r, Some((3, 3)))?;
        let projection_matrix = self.fixed::<12>("projection_matrix", p, Some((3, 4)))?;
        Ok(CameraCalibration {
            image_width,
            image_height,
            camera_name,
            camera_matrix,
            distortion_model,
            distortion_coefficients,
            rectification_matrix,
            projection_matrix,
        })
    }

    fn checked(&self, key: &str, m: Matrix, shape: Option<(usize, usize)>) -> Result<Vec<f64>> {
        let (rows_line, rows) = m
            .rows
            .ok_or_else(|| self.err(0, format!("`{key}` has no rows")))?;
        let (_, cols) = m
            .cols
            .ok_or_else(|| self.err(0, format!("`{key}` has no cols")))?;
        let (data_line, data) = m
            .data
            .ok_or_else(|| self.err(0, format!("`{key}` has no data")))?;
        if let Some((er, ec)) = shape
            && (rows, cols) != (er, ec)
        {
            return Err(self.err(
                rows_line,
                format!("`{key}` must be {er}x{ec}, found {rows}x{cols}"),
            ));
        }
        if rows * cols != data.len() {
            return Err(self.err(
                data_line,
                format!(
                    "`{key}` is {rows}x{cols} but data has {} values",
                    data.len()
                ),
            ));
        }
        Ok(data)
    }

    fn fixed<const N: usize>(
        &self,
        key: &str,
        m: Matrix,
        shape: Option<(usize, usize)>,
    ) -> Result<[f64; N]> {
        let data = self.checked(key, m, shape)?;
        data.try_into()
            .map_err(|_| self.err(0, format!("`{key}` must have {N} values")))
    }

    fn parse_u32(&self, line: usize, key: &str, value: &str) -> Result<u32> {
        unquote(value).parse::<u32>().map_err(|_| {
            self.err(
                line,
                format!("`{key}` must be a non-negative integer, found `{value}`"),
            )
        })
    }

    fn parse_string(&self, line: usize, value: &str) -> Result<String> {
        let v = value.trim();
        if let Some(inner) = v.strip_prefix('"') {
            let inner = inner
                .strip_suffix('"')
                .ok_or_else(|| self.err(line, "unterminated double-quoted string"))?;
            let mut out = String::new();
            let mut chars = inner.chars();
            while let Some(c) = chars.next() {
                if c == '\\' {
                    match chars.next() {
                        Some('n') => out.push('\n'),
                        Some('t') => out.push('\t'),
                        Some(o) => out.push(o),
                        None => return Err(self.err(line, "dangling `\\` in string")),
                    }
                } else {
                    out.push(c);
                }
            }
            Ok(out)
        } else if let Some(inner) = v.strip_prefix('\'') {
            let inner = inner
                .strip_suffix('\'')
                .ok_or_else(|| self.err(line, "unterminated single-quoted string"))?;
            Ok(inner.replace("''", "'"))
        } else {
            Ok(v.to_string())
        }
    }

    fn parse_matrix(&mut self, key_line: usize, key: &str) -> Result<Matrix> {
        let mut m = Matrix::default();
        let mut any = false;
        while self.pos < self.lines.len() {
            let (line_no, line) = self.lines[self.pos];
            if !line.starts_with([' ', '\t']) {
                break;
            }
            self.pos += 1;
            any = true;
            let (sub, value) = split_key(line.trim_start()).ok_or_else(|| {
                self.err(
                    line_no,
                    format!("expected `rows`, `cols` or `data` in `{key}`"),
                )
            })?;
            match sub {
                "rows" => m.rows = Some((line_no, self.parse_count(line_no, value)?)),
                "cols" => m.cols = Some((line_no, self.parse_count(line_no, value)?)),
                "data" => m.data = Some((line_no, self.parse_list(line_no, value)?)),
                other => {
                    return Err(self.err(line_no, format!("unknown key `{other}` in `{key}`")));
                }
            }
        }
        if !any {
            return Err(self.err(key_line, format!("`{key}` has no rows, cols and data")));
        }
        Ok(m)
    }

    fn parse_count(&self, line: usize, value: &str) -> Result<usize> {
        value
            .trim()
            .parse::<usize>()
            .ok()
            .filter(|&n| n <= 64)
            .ok_or_else(|| self.err(line, format!("bad matrix size `{value}`")))
    }

    fn parse_list(&mut self, line: usize, value: &str) -> Result<Vec<f64>> {
        let value = value.trim();
        let mut text = String::new();
        if value.starts_with('[') {
            text.push_str(value);
            // A flow list may wrap over following (indented) lines.
            while !text.trim_end().ends_with(']') {
                let Some(&(_, next)) = self.lines.get(self.pos) else {
                    return Err(self.err(line, "unterminated `[` list"));
                };
                self.pos += 1;
                text.push(' ');
                text.push_str(next.trim());
            }
            let inner = text
                .trim()
                .strip_prefix('[')
                .and_then(|t| t.strip_suffix(']'))
                .ok_or_else(|| self.err(line, "malformed `[ ]` list"))?;
            if inner.trim().is_empty() {
                return Ok(Vec::new());
            }
            inner
                .split(',')
                .map(|v| self.parse_number(line, v))
                .collect()
        } else if value.is_empty() {
            // A block list: `- 1.0` items on the following, more indented lines.
            let mut out = Vec::new();
            while let Some(&(item_line, next)) = self.lines.get(self.pos) {
                let Some(item) = next.trim_start().strip_prefix('-') else {
                    break;
                };
                if !next.starts_with([' ', '\t']) {
                    break;
                }
                self.pos += 1;
                out.push(self.parse_number(item_line, item)?);
            }
            Ok(out)
        } else {
            Err(self.err(line, format!("expected a list, found `{value}`")))
        }
    }

    fn parse_number(&self, line: usize, value: &str) -> Result<f64> {
        let v = value.trim();
        let parsed = match v {
            ".nan" | ".NaN" | ".NAN" => None,
            ".inf" | ".Inf" | "+.inf" | ".INF" | "-.inf" | "-.Inf" | "-.INF" => None,
            _ => v.parse::<f64>().ok(),
        };
        parsed
            .filter(|x| x.is_finite())
            .ok_or_else(|| self.err(line, format!("`{v}` is not a finite number")))
    }
}

fn split_key(line: &str) -> Option<(&str, &str)> {
    let (k, v) = line.split_once(':')?;
    let k = k.trim();
    if k.is_empty() || k.contains(' ') {
        return None;
    }
    Some((k, v.trim()))
}

fn unquote(v: &str) -> &str {
    let v = v.trim();
    v.strip_prefix('"')
        .and_then(|s| s.strip_suffix('"'))
        .or_else(|| v.strip_prefix('\'').and_then(|s| s.strip_suffix('\'')))
        .unwrap_or(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A file in the exact layout the ROS `camera_calibration` node writes (from its
    /// `ost.yaml`), with the values of a 640x480 calibration.
    const ROS_SAMPLE: &str = "image_width: 640
image_height: 480
camera_name: narrow_stereo
camera_matrix:
  rows: 3
  cols: 3
  data: [ 628.20216,    0.     ,  318.39011,
            0.     ,  626.33807,  246.24937,
            0.     ,    0.     ,    1.     ]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0.102396, -0.181823, 0.003049, -0.000879, 0.000000]
rectification_matrix:
  rows: 3
  cols: 3
  data: [ 1.,  0.,  0.,
          0.,  1.,  0.,
          0.,  0.,  1.]
projection_matrix:
  rows: 3
  cols: 4
  data: [ 637.30621,    0.     ,  317.72434,    0.     ,
            0.     ,  636.23328,  247.49506,    0.     ,
            0.     ,    0.     ,    1.     ,    0.     ]
";

    #[test]
    fn reads_the_ros_sample() {
        let c = CameraCalibration::parse(ROS_SAMPLE).unwrap();
        assert_eq!(c.image_width, 640);
        assert_eq!(c.image_height, 480);
        assert_eq!(c.camera_name, "narrow_stereo");
        assert_eq!(c.camera_matrix[0], 628.20216);
        assert_eq!(c.camera_matrix[5], 246.24937);
        assert_eq!(c.camera_matrix[8], 1.0);
        assert_eq!(c.distortion_model, "plumb_bob");
        assert_eq!(
            c.distortion_coefficients,
            vec![0.102396, -0.181823, 0.003049, -0.000879, 0.0]
        );
        assert_eq!(c.rectification_matrix[4], 1.0);
        assert_eq!(c.projection_matrix[6], 247.49506);
        assert_eq!(c.projection_matrix[10], 1.0);
    }

    #[test]
    fn round_trips_exactly() {
        let mut c = CameraCalibration::parse(ROS_SAMPLE).unwrap();
        c.camera_name = "cam \"front\" #1".into();
        c.distortion_coefficients = vec![0.1, -1e-7, 3.0, 0.1 + 0.2, 5.0, 6.0, 7.0, 8.0];
        let text = c.to_yaml();
        let back = CameraCalibration::parse(&text).unwrap();
        assert_eq!(back, c);
        // Writing is stable.
        assert_eq!(back.to_yaml(), text);
    }

    #[test]
    fn block_lists_comments_and_quotes() {
        let text = "# calibration\nimage_width: 4 # px\nimage_height: '3'\ncamera_name: \"c\"\n\
            camera_matrix:\n  rows: 3\n  cols: 3\n  data:\n    - 1\n    - 0\n    - 2\n    - 0\n    - 1\n    - 1.5\n    - 0\n    - 0\n    - 1\n\
            distortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 0\n  data: []\n\
            rectification_matrix:\n  rows: 3\n  cols: 3\n  data: [1,0,0,0,1,0,0,0,1]\n\
            projection_matrix:\n  rows: 3\n  cols: 4\n  data: [1,0,2,0,0,1,1.5,0,0,0,1,0]\n";
        let c = CameraCalibration::parse(text).unwrap();
        assert_eq!(c.image_height, 3);
        assert_eq!(c.camera_matrix[2], 2.0);
        assert!(c.distortion_coefficients.is_empty());
    }

    #[test]
    fn errors_name_the_line() {
        let bad = ROS_SAMPLE.replace("cols: 5", "cols: 4");
        match CameraCalibration::parse(&bad) {
            Err(Error::Yaml { line, detail, .. }) => {
                assert_eq!(line, 14, "{detail}");
                assert!(detail.contains("1x4 but data has 5"), "{detail}");
            }
            other => panic!("{other:?}"),
        }
        let bad = ROS_SAMPLE.replace("image_width: 640", "image_width: -3");
        assert!(matches!(
            CameraCalibration::parse(&bad),
            Err(Error::Yaml { line: 1, .. })
        ));
        let bad = ROS_SAMPLE.replace("distortion_model: plumb_bob\n", "");
        assert!(matches!(
            CameraCalibration::parse(&bad),
            Err(Error::Yaml { line: 0, .. })
        ));
        let bad = ROS_SAMPLE.replace("0.102396", "nan");
        assert!(CameraCalibration::parse(&bad).is_err());
        let bad = ROS_SAMPLE.replace("1.     ]", "1.     ");
        assert!(CameraCalibration::parse(&bad).is_err());
        assert!(CameraCalibration::parse("").is_err());
    }

    #[test]
    fn camera_info_conversion() {
        let c = CameraCalibration::pinhole("sim", 640, 480, 500.0);
        let info = c.to_camera_info(Header::default());
        assert_eq!(info.k[2], 320.0);
        assert_eq!(CameraCalibration::from_camera_info("sim", &info), c);
    }
}
