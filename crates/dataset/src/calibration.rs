//! The ROS `camera_info` YAML file, as written by the `camera_calibration` node and read by
//! `camera_info_manager` / `camera_calibration_parsers`: read through `serde-saphyr` (a
//! maintained, panic-free YAML parser), written by hand in the node's layout.
//!
//! Reading accepts any YAML that carries the keys (block or flow mappings, flow or block
//! lists, comments, quoted strings, keys in any order, extra keys ignored), then checks each
//! matrix's `rows x cols` against its data and its required shape; errors name the field and
//! the line. The writer stays hand-written so its output is stable byte for byte.

use std::fmt::Write as _;
use std::path::Path;

use serde::Deserialize;
use serde_saphyr::Spanned;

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
        parse_file(text, path)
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

/// A `{rows, cols, data}` matrix as the file has it, with where its parts are.
#[derive(Deserialize)]
struct FileMatrix {
    rows: Spanned<usize>,
    cols: usize,
    data: Spanned<Vec<f64>>,
}

/// The file's keys (others are ignored).
#[derive(Deserialize)]
struct CalibrationFile {
    image_width: u32,
    image_height: u32,
    #[serde(default)]
    camera_name: Option<String>,
    camera_matrix: Spanned<FileMatrix>,
    distortion_model: String,
    distortion_coefficients: Spanned<FileMatrix>,
    rectification_matrix: Spanned<FileMatrix>,
    projection_matrix: Spanned<FileMatrix>,
}

/// Largest `rows` or `cols` accepted.
const MAX_MATRIX_SIDE: usize = 64;

fn yaml_error(path: &Path, line: u64, detail: impl Into<String>) -> Error {
    Error::Yaml {
        path: path.to_path_buf(),
        line: usize::try_from(line).unwrap_or(usize::MAX),
        detail: detail.into(),
    }
}

/// The matrix `key`'s data after its checks: `rows`, `cols` at most [`MAX_MATRIX_SIDE`],
/// `rows x cols` equal to `shape` (when given) and to the data's length, every value finite.
fn checked(
    path: &Path,
    key: &str,
    m: Spanned<FileMatrix>,
    shape: Option<(usize, usize)>,
) -> Result<Vec<f64>> {
    let (rows, cols) = (m.value.rows.value, m.value.cols);
    let rows_line = m.value.rows.referenced.line();
    let (data_line, data) = (m.value.data.referenced.line(), m.value.data.value);
    if rows > MAX_MATRIX_SIDE || cols > MAX_MATRIX_SIDE {
        return Err(yaml_error(
            path,
            rows_line,
            format!("`{key}` is {rows}x{cols}; at most {MAX_MATRIX_SIDE} rows and columns"),
        ));
    }
    if let Some((er, ec)) = shape
        && (rows, cols) != (er, ec)
    {
        return Err(yaml_error(
            path,
            rows_line,
            format!("`{key}` must be {er}x{ec}, found {rows}x{cols}"),
        ));
    }
    if rows * cols != data.len() {
        return Err(yaml_error(
            path,
            data_line,
            format!(
                "`{key}` is {rows}x{cols} but data has {} values",
                data.len()
            ),
        ));
    }
    if let Some(bad) = data.iter().find(|v| !v.is_finite()) {
        return Err(yaml_error(
            path,
            data_line,
            format!("`{key}` has the value {bad}, which is not finite"),
        ));
    }
    Ok(data)
}

/// [`checked`] for a matrix of fixed shape.
fn fixed<const N: usize>(
    path: &Path,
    key: &str,
    m: Spanned<FileMatrix>,
    shape: (usize, usize),
) -> Result<[f64; N]> {
    let line = m.referenced.line();
    checked(path, key, m, Some(shape))?
        .try_into()
        .map_err(|_| yaml_error(path, line, format!("`{key}` must have {N} values")))
}

/// Parses the text of a `camera_info` file; errors name `path`.
fn parse_file(text: &str, path: &Path) -> Result<CameraCalibration> {
    let mut options = serde_saphyr::Options::default();
    options.with_snippet = false;
    let file: CalibrationFile =
        serde_saphyr::from_str_with_options(text, options).map_err(|e| {
            let line = e.location().map_or(0, |l| l.line());
            yaml_error(path, line, e.to_string())
        })?;
    Ok(CameraCalibration {
        image_width: file.image_width,
        image_height: file.image_height,
        camera_name: file.camera_name.unwrap_or_default(),
        camera_matrix: fixed(path, "camera_matrix", file.camera_matrix, (3, 3))?,
        distortion_model: file.distortion_model,
        distortion_coefficients: checked(
            path,
            "distortion_coefficients",
            file.distortion_coefficients,
            None,
        )?,
        rectification_matrix: fixed(
            path,
            "rectification_matrix",
            file.rectification_matrix,
            (3, 3),
        )?,
        projection_matrix: fixed(path, "projection_matrix", file.projection_matrix, (3, 4))?,
    })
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
        let text = "# calibration\nimage_width: 4 # px\nimage_height: 3\ncamera_name: 'c''s'\n\
            camera_matrix:\n  rows: 3\n  cols: 3\n  data:\n    - 1\n    - 0\n    - 2\n    - 0\n    - 1\n    - 1.5\n    - 0\n    - 0\n    - 1\n\
            distortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 0\n  data: []\n\
            rectification_matrix:\n  rows: 3\n  cols: 3\n  data: [1,0,0,0,1,0,0,0,1]\n\
            projection_matrix:\n  rows: 3\n  cols: 4\n  data: [1,0,2,0,0,1,1.5,0,0,0,1,0]\n";
        let c = CameraCalibration::parse(text).unwrap();
        assert_eq!(c.image_height, 3);
        assert_eq!(c.camera_name, "c's");
        assert_eq!(c.camera_matrix[2], 2.0);
        assert!(c.distortion_coefficients.is_empty());
    }

    #[test]
    fn flow_mappings_and_extra_keys() {
        // What `camera_calibration_parsers` writes with flow mappings, plus keys this crate
        // does not use (binning, ROI, a tool's own notes).
        let text = "image_width: 640\nimage_height: 480\ncamera_name: narrow_stereo\n\
            camera_matrix: {rows: 3, cols: 3, data: [628.2, 0, 318.4, 0, 626.3, 246.2, 0, 0, 1]}\n\
            distortion_model: plumb_bob\n\
            distortion_coefficients: {rows: 1, cols: 5, data: [0.1, -0.2, 0.003, -0.0009, 0]}\n\
            rectification_matrix: {rows: 3, cols: 3, data: [1, 0, 0, 0, 1, 0, 0, 0, 1]}\n\
            projection_matrix:\n  rows: 3\n  cols: 4\n  data: [637.3, 0, 317.7, 0, 0, 636.2, 247.5, 0, 0, 0, 1, 0]\n\
            binning_x: 0\nbinning_y: 0\nroi: {x_offset: 0, y_offset: 0, height: 0, width: 0, do_rectify: false}\n\
            notes:\n  - recalibrated\n";
        let c = CameraCalibration::parse(text).unwrap();
        assert_eq!(c.camera_matrix[0], 628.2);
        assert_eq!(c.camera_matrix[8], 1.0);
        assert_eq!(c.distortion_coefficients.len(), 5);
        assert_eq!(c.projection_matrix[6], 247.5);
        // Same values as the block layout the writer produces.
        assert_eq!(CameraCalibration::parse(&c.to_yaml()).unwrap(), c);
        // No camera name (or an empty one): the empty string.
        let unnamed = text.replace("camera_name: narrow_stereo\n", "camera_name:\n");
        assert_eq!(CameraCalibration::parse(&unnamed).unwrap().camera_name, "");
        let unnamed = text.replace("camera_name: narrow_stereo\n", "");
        assert_eq!(CameraCalibration::parse(&unnamed).unwrap().camera_name, "");
    }

    #[test]
    fn errors_name_the_field_and_the_line() {
        let detail = |text: &str| match CameraCalibration::parse(text) {
            Err(Error::Yaml { line, detail, .. }) => (line, detail),
            other => panic!("{other:?}"),
        };
        let bad = ROS_SAMPLE.replace("cols: 5", "cols: 4");
        let (line, d) = detail(&bad);
        assert_eq!(line, 14, "{d}");
        assert!(
            d.contains("`distortion_coefficients` is 1x4 but data has 5"),
            "{d}"
        );
        let bad = ROS_SAMPLE.replace("  rows: 3\n  cols: 4", "  rows: 4\n  cols: 3");
        let (line, d) = detail(&bad);
        assert_eq!(line, 22, "{d}");
        assert!(
            d.contains("`projection_matrix` must be 3x4, found 4x3"),
            "{d}"
        );
        let bad = ROS_SAMPLE.replace("  rows: 1\n  cols: 5", "  rows: 1\n  cols: 5000");
        assert!(detail(&bad).1.contains("at most 64"));
        let bad = ROS_SAMPLE.replace("image_width: 640", "image_width: -3");
        assert_eq!(detail(&bad).0, 1);
        let bad = ROS_SAMPLE.replace("distortion_model: plumb_bob\n", "");
        assert!(detail(&bad).1.contains("distortion_model"));
        let bad = ROS_SAMPLE.replace("0.102396", ".nan");
        let (line, d) = detail(&bad);
        assert!(
            line == 14 || d.contains("distortion_coefficients"),
            "{line}: {d}"
        );
        let bad = ROS_SAMPLE.replace("1.     ]", "1.     ");
        assert!(CameraCalibration::parse(&bad).is_err());
        let bad = format!("{ROS_SAMPLE}image_width: 320\n");
        assert!(CameraCalibration::parse(&bad).is_err(), "duplicate key");
        let bad = ROS_SAMPLE.replace("  data: [0.102396", "  data: [oops");
        assert!(CameraCalibration::parse(&bad).is_err());
        assert!(CameraCalibration::parse("").is_err());
        assert!(CameraCalibration::parse("- just\n- a list\n").is_err());
    }

    #[test]
    fn camera_info_conversion() {
        let c = CameraCalibration::pinhole("sim", 640, 480, 500.0);
        let info = c.to_camera_info(Header::default());
        assert_eq!(info.k[2], 320.0);
        assert_eq!(CameraCalibration::from_camera_info("sim", &info), c);
    }
}
