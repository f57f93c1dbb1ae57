//! The ROS 2 message types of a demo set — `sensor_msgs/msg/Image`, `CompressedImage`,
//! `CameraInfo` (with `std_msgs/msg/Header`, `builtin_interfaces/msg/Time`,
//! `sensor_msgs/msg/RegionOfInterest`) — their `ros2msg` schema texts and CDR codecs.
//!
//! Field order and types follow the ROS 2 (Humble..Rolling) `.msg` definitions; the schema texts
//! are those definitions with comments stripped, dependencies appended in the
//! `rosbag2_storage_mcap` style (a line of 80 `=`, then `MSG: pkg/Type`), so Foxglove and
//! `ros2 bag` recognise them.

use crate::cdr::{CdrError, CdrReader, CdrResult, CdrWriter};

/// Schema name of camera frames.
pub const IMAGE_SCHEMA: &str = "sensor_msgs/msg/Image";
/// Schema name of compressed camera frames.
pub const COMPRESSED_IMAGE_SCHEMA: &str = "sensor_msgs/msg/CompressedImage";
/// Schema name of camera intrinsics.
pub const CAMERA_INFO_SCHEMA: &str = "sensor_msgs/msg/CameraInfo";
/// Type of a text message: how a rosbag2 `.db3` bag carries the JSON metadata and ground
/// truth (every message of a rosbag2 topic is in its `serialization_format`, `cdr`).
pub const STRING_SCHEMA: &str = "std_msgs/msg/String";
/// Schema encoding of the ROS 2 message definitions.
pub const ROS2MSG: &str = "ros2msg";
/// Message encoding of ROS 2 messages.
pub const CDR: &str = "cdr";

const SEPARATOR: &str =
    "================================================================================";

pub(crate) fn header_deps() -> String {
    format!(
        "{SEPARATOR}\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n\
         {SEPARATOR}\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
    )
}

/// The `ros2msg` schema text of `sensor_msgs/msg/Image`.
pub fn image_schema_text() -> String {
    format!(
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\n\
         uint32 step\nuint8[] data\n{}",
        header_deps()
    )
}

/// The `ros2msg` schema text of `sensor_msgs/msg/CompressedImage`.
pub fn compressed_image_schema_text() -> String {
    format!(
        "std_msgs/Header header\nstring format\nuint8[] data\n{}",
        header_deps()
    )
}

/// The `ros2msg` schema text of `sensor_msgs/msg/CameraInfo`.
pub fn camera_info_schema_text() -> String {
    format!(
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\n\
         float64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\n\
         uint32 binning_y\nsensor_msgs/RegionOfInterest roi\n{}{SEPARATOR}\n\
         MSG: sensor_msgs/RegionOfInterest\nuint32 x_offset\nuint32 y_offset\nuint32 height\n\
         uint32 width\nbool do_rectify\n",
        header_deps()
    )
}

/// `builtin_interfaces/msg/Time`: seconds and nanoseconds since the epoch (or since the start
/// of a simulated run).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Default)]
pub struct Time {
    /// Whole seconds.
    pub sec: i32,
    /// Nanoseconds within the second, `< 1_000_000_000`.
    pub nanosec: u32,
}

impl Time {
    /// Splits a nanosecond count; `None` when the seconds do not fit an `i32` (year 2038+).
    pub fn from_nanos(nanos: u64) -> Option<Self> {
        let sec = i32::try_from(nanos / 1_000_000_000).ok()?;
        // The remainder is < 1e9 and fits a u32.
        let nanosec = u32::try_from(nanos % 1_000_000_000).ok()?;
        Some(Self { sec, nanosec })
    }

    /// Total nanoseconds; `None` for a negative time.
    pub fn to_nanos(self) -> Option<u64> {
        let sec = u64::try_from(self.sec).ok()?;
        Some(sec * 1_000_000_000 + u64::from(self.nanosec))
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Header {
    /// Acquisition time of the data.
    pub stamp: Time,
    /// Coordinate frame of the data, e.g. `camera_optical_frame`.
    pub frame_id: String,
}

impl Header {
    pub(crate) fn encode(&self, w: &mut CdrWriter) {
        w.i32(self.stamp.sec);
        w.u32(self.stamp.nanosec);
        w.string(&self.frame_id);
    }

    pub(crate) fn decode(r: &mut CdrReader<'_>) -> CdrResult<Self> {
        let sec = r.i32()?;
        let nanosec = r.u32()?;
        let frame_id = r.string()?;
        Ok(Self {
            stamp: Time { sec, nanosec },
            frame_id,
        })
    }
}

/// The pixel encodings of `sensor_msgs/msg/Image` this crate decodes (names as in
/// `sensor_msgs/image_encodings.hpp`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PixelEncoding {
    /// 3 bytes per pixel, red first.
    Rgb8,
    /// 3 bytes per pixel, blue first (OpenCV's default; most USB camera drivers).
    Bgr8,
    /// 1 byte per pixel, grey.
    Mono8,
    /// 4 bytes per pixel, red first, alpha last.
    Rgba8,
    /// 4 bytes per pixel, blue first, alpha last.
    Bgra8,
    /// 2 bytes per pixel, grey; byte order from `is_bigendian`.
    Mono16,
}

impl PixelEncoding {
    /// All supported encodings.
    pub const ALL: [Self; 6] = [
        Self::Rgb8,
        Self::Bgr8,
        Self::Mono8,
        Self::Rgba8,
        Self::Bgra8,
        Self::Mono16,
    ];

    /// The ROS name, e.g. `"rgb8"`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Rgb8 => "rgb8",
            Self::Bgr8 => "bgr8",
            Self::Mono8 => "mono8",
            Self::Rgba8 => "rgba8",
            Self::Bgra8 => "bgra8",
            Self::Mono16 => "mono16",
        }
    }

    /// Parses a ROS name; `None` for encodings this crate does not decode (e.g. `yuv422`,
    /// `32FC1`, Bayer patterns). `8UC1` and `16UC1` are read as `mono8` / `mono16`.
    pub fn parse(name: &str) -> Option<Self> {
        Some(match name {
            "rgb8" => Self::Rgb8,
            "bgr8" => Self::Bgr8,
            "mono8" | "8UC1" => Self::Mono8,
            "rgba8" => Self::Rgba8,
            "bgra8" => Self::Bgra8,
            "mono16" | "16UC1" => Self::Mono16,
            _ => return None,
        })
    }

    /// Bytes per pixel.
    pub fn bytes_per_pixel(self) -> usize {
        match self {
            Self::Mono8 => 1,
            Self::Mono16 => 2,
            Self::Rgb8 | Self::Bgr8 => 3,
            Self::Rgba8 | Self::Bgra8 => 4,
        }
    }
}

/// `sensor_msgs/msg/Image`: an uncompressed frame. `data` holds `height` rows of `step` bytes.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Image {
    /// Stamp and optical frame.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Pixel encoding name (`rgb8`, `bgr8`, `mono8`, ...; kept as text so that any recorded
    /// encoding can be carried and reported).
    pub encoding: String,
    /// 1 when multi-byte pixels are big-endian.
    pub is_bigendian: u8,
    /// Bytes per row (at least `width * bytes_per_pixel`).
    pub step: u32,
    /// Pixel bytes, `step * height` of them.
    pub data: Vec<u8>,
}

/// The fixed fields of an [`Image`] with its pixel bytes borrowed from the message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ImageView<'a> {
    /// Stamp and optical frame.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Pixel encoding name.
    pub encoding: String,
    /// 1 when multi-byte pixels are big-endian.
    pub is_bigendian: u8,
    /// Bytes per row.
    pub step: u32,
    /// Pixel bytes.
    pub data: &'a [u8],
}

impl<'a> ImageView<'a> {
    /// Decodes the CDR bytes of an `Image` without copying the pixels.
    pub fn decode(bytes: &'a [u8]) -> CdrResult<Self> {
        let mut r = CdrReader::new(bytes)?;
        let header = Header::decode(&mut r)?;
        let height = r.u32()?;
        let width = r.u32()?;
        let encoding = r.string()?;
        let is_bigendian = r.u8()?;
        let step = r.u32()?;
        let data = r.byte_sequence()?;
        Ok(Self {
            header,
            height,
            width,
            encoding,
            is_bigendian,
            step,
            data,
        })
    }

    /// Copies into an owned [`Image`].
    pub fn to_owned_image(&self) -> Image {
        Image {
            header: self.header.clone(),
            height: self.height,
            width: self.width,
            encoding: self.encoding.clone(),
            is_bigendian: self.is_bigendian,
            step: self.step,
            data: self.data.to_vec(),
        }
    }
}

pub(crate) fn fits_u32(len: usize, what: &str) -> CdrResult<()> {
    if u32::try_from(len).is_err() {
        return Err(CdrError {
            offset: 0,
            what: format!("{what} of {len} bytes does not fit a CDR length"),
        });
    }
    Ok(())
}

impl ImageView<'_> {
    /// Encodes as little-endian CDR. Fails when a field is longer than a CDR length allows.
    pub fn encode(&self) -> CdrResult<Vec<u8>> {
        fits_u32(self.data.len(), "image data")?;
        fits_u32(self.encoding.len() + 1, "encoding")?;
        fits_u32(self.header.frame_id.len() + 1, "frame_id")?;
        let mut w = CdrWriter::with_capacity(self.data.len() + 64);
        self.header.encode(&mut w);
        w.u32(self.height);
        w.u32(self.width);
        w.string(&self.encoding);
        w.u8(self.is_bigendian);
        w.u32(self.step);
        w.byte_sequence(self.data);
        Ok(w.finish())
    }
}

impl Image {
    /// A view borrowing the pixel bytes.
    pub fn view(&self) -> ImageView<'_> {
        ImageView {
            header: self.header.clone(),
            height: self.height,
            width: self.width,
            encoding: self.encoding.clone(),
            is_bigendian: self.is_bigendian,
            step: self.step,
            data: &self.data,
        }
    }

    /// Encodes as little-endian CDR. Fails when a field is longer than a CDR length allows.
    pub fn encode(&self) -> CdrResult<Vec<u8>> {
        self.view().encode()
    }

    /// Decodes CDR bytes.
    pub fn decode(bytes: &[u8]) -> CdrResult<Self> {
        ImageView::decode(bytes).map(|v| v.to_owned_image())
    }
}

/// Encodes `std_msgs/msg/String` (one `string data` field) as little-endian CDR.
pub fn encode_string(text: &str) -> CdrResult<Vec<u8>> {
    fits_u32(text.len() + 1, "string data")?;
    let mut w = CdrWriter::with_capacity(text.len() + 16);
    w.string(text);
    Ok(w.finish())
}

/// Decodes a `std_msgs/msg/String` CDR message into its text.
pub fn decode_string(bytes: &[u8]) -> CdrResult<String> {
    CdrReader::new(bytes)?.string()
}

/// `sensor_msgs/msg/CompressedImage`: a PNG or JPEG frame.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct CompressedImage {
    /// Stamp and optical frame.
    pub header: Header,
    /// `png`, `jpeg`, or the `image_transport` form `"rgb8; jpeg compressed bgr8"`.
    pub format: String,
    /// The compressed file bytes.
    pub data: Vec<u8>,
}

impl CompressedImage {
    /// Encodes as little-endian CDR.
    pub fn encode(&self) -> CdrResult<Vec<u8>> {
        fits_u32(self.data.len(), "compressed image data")?;
        fits_u32(self.format.len() + 1, "format")?;
        fits_u32(self.header.frame_id.len() + 1, "frame_id")?;
        let mut w = CdrWriter::with_capacity(self.data.len() + 64);
        self.header.encode(&mut w);
        w.string(&self.format);
        w.byte_sequence(&self.data);
        Ok(w.finish())
    }

    /// Decodes CDR bytes.
    pub fn decode(bytes: &[u8]) -> CdrResult<Self> {
        let mut r = CdrReader::new(bytes)?;
        let header = Header::decode(&mut r)?;
        let format = r.string()?;
        let data = r.byte_sequence()?.to_vec();
        Ok(Self {
            header,
            format,
            data,
        })
    }
}

/// `sensor_msgs/msg/RegionOfInterest`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RegionOfInterest {
    /// Leftmost pixel of the region.
    pub x_offset: u32,
    /// Topmost pixel of the region.
    pub y_offset: u32,
    /// Rows (0 = full resolution).
    pub height: u32,
    /// Columns (0 = full resolution).
    pub width: u32,
    /// Whether the region is to be rectified.
    pub do_rectify: bool,
}

/// `sensor_msgs/msg/CameraInfo`: intrinsics `k`, distortion `d`, rectification `r` and
/// projection `p` (all row-major), as the ROS camera drivers publish them.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CameraInfo {
    /// Stamp and optical frame.
    pub header: Header,
    /// Image rows the calibration is for.
    pub height: u32,
    /// Image columns the calibration is for.
    pub width: u32,
    /// `plumb_bob`, `rational_polynomial`, `equidistant`, ...
    pub distortion_model: String,
    /// Distortion coefficients (5 for `plumb_bob`: k1 k2 t1 t2 k3).
    pub d: Vec<f64>,
    /// Intrinsic matrix `[fx 0 cx; 0 fy cy; 0 0 1]`, row-major, pixels.
    pub k: [f64; 9],
    /// Rectification rotation, row-major.
    pub r: [f64; 9],
    /// Projection matrix `[fx' 0 cx' Tx; 0 fy' cy' Ty; 0 0 1 0]`, row-major.
    pub p: [f64; 12],
    /// Horizontal binning (0 or 1 = none).
    pub binning_x: u32,
    /// Vertical binning (0 or 1 = none).
    pub binning_y: u32,
    /// Region of interest.
    pub roi: RegionOfInterest,
}

impl CameraInfo {
    /// Encodes as little-endian CDR.
    pub fn encode(&self) -> CdrResult<Vec<u8>> {
        fits_u32(self.distortion_model.len() + 1, "distortion_model")?;
        fits_u32(self.header.frame_id.len() + 1, "frame_id")?;
        let mut w = CdrWriter::with_capacity(512);
        self.header.encode(&mut w);
        w.u32(self.height);
        w.u32(self.width);
        w.string(&self.distortion_model);
        w.f64_sequence(&self.d);
        w.f64_array(&self.k);
        w.f64_array(&self.r);
        w.f64_array(&self.p);
        w.u32(self.binning_x);
        w.u32(self.binning_y);
        w.u32(self.roi.x_offset);
        w.u32(self.roi.y_offset);
        w.u32(self.roi.height);
        w.u32(self.roi.width);
        w.bool(self.roi.do_rectify);
        Ok(w.finish())
    }

    /// Decodes CDR bytes.
    pub fn decode(bytes: &[u8]) -> CdrResult<Self> {
        let mut r = CdrReader::new(bytes)?;
        let header = Header::decode(&mut r)?;
        let height = r.u32()?;
        let width = r.u32()?;
        let distortion_model = r.string()?;
        let d = r.f64_sequence()?;
        let k = r.f64_array::<9>()?;
        let rect = r.f64_array::<9>()?;
        let p = r.f64_array::<12>()?;
        let binning_x = r.u32()?;
        let binning_y = r.u32()?;
        let roi = RegionOfInterest {
            x_offset: r.u32()?,
            y_offset: r.u32()?,
            height: r.u32()?,
            width: r.u32()?,
            do_rectify: r.bool()?,
        };
        Ok(Self {
            header,
            height,
            width,
            distortion_model,
            d,
            k,
            r: rect,
            p,
            binning_x,
            binning_y,
            roi,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header() -> Header {
        Header {
            stamp: Time {
                sec: 12,
                nanosec: 345_678_901,
            },
            frame_id: "camera_optical_frame".into(),
        }
    }

    #[test]
    fn image_round_trip() {
        let img = Image {
            header: header(),
            height: 2,
            width: 3,
            encoding: "bgr8".into(),
            is_bigendian: 0,
            step: 9,
            data: (0..18).collect(),
        };
        let bytes = img.encode().unwrap();
        assert_eq!(Image::decode(&bytes).unwrap(), img);
    }

    #[test]
    fn compressed_image_round_trip() {
        let img = CompressedImage {
            header: header(),
            format: "png".into(),
            data: vec![0x89, b'P', b'N', b'G'],
        };
        let bytes = img.encode().unwrap();
        assert_eq!(CompressedImage::decode(&bytes).unwrap(), img);
    }

    #[test]
    fn camera_info_round_trip() {
        let info = CameraInfo {
            header: header(),
            height: 480,
            width: 640,
            distortion_model: "plumb_bob".into(),
            d: vec![0.1, -0.2, 0.001, 0.002, 0.0],
            k: [500.0, 0.0, 320.0, 0.0, 505.0, 240.0, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [
                500.0, 0.0, 320.0, 0.0, 0.0, 505.0, 240.0, 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
            binning_x: 1,
            binning_y: 2,
            roi: RegionOfInterest {
                x_offset: 1,
                y_offset: 2,
                height: 3,
                width: 4,
                do_rectify: true,
            },
        };
        let bytes = info.encode().unwrap();
        assert_eq!(CameraInfo::decode(&bytes).unwrap(), info);
    }

    #[test]
    fn truncated_messages_fail_at_every_length() {
        let img = Image {
            header: header(),
            height: 1,
            width: 2,
            encoding: "mono8".into(),
            is_bigendian: 0,
            step: 2,
            data: vec![1, 2],
        };
        let bytes = img.encode().unwrap();
        for len in 0..bytes.len() {
            assert!(Image::decode(&bytes[..len]).is_err(), "length {len}");
        }
    }

    #[test]
    fn time_conversion() {
        let t = Time::from_nanos(3_000_000_007).unwrap();
        assert_eq!(t, Time { sec: 3, nanosec: 7 });
        assert_eq!(t.to_nanos(), Some(3_000_000_007));
        assert!(Time::from_nanos(u64::MAX).is_none());
        assert!(
            Time {
                sec: -1,
                nanosec: 0
            }
            .to_nanos()
            .is_none()
        );
    }

    #[test]
    fn encodings_parse_back() {
        for e in PixelEncoding::ALL {
            assert_eq!(PixelEncoding::parse(e.as_str()), Some(e));
        }
        assert_eq!(PixelEncoding::parse("yuv422"), None);
    }
}
