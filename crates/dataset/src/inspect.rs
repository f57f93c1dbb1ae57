//! [`Inspection`]: what `cargo xtask inspect` reports about a demo set: an MCAP file, a
//! rosbag2 `.db3` bag or a folder of frames.

use std::fmt::Write as _;
use std::path::Path;

use serde::Serialize;
use serde_json::Value;

use crate::reader::{DemoReader, ImageTopicInfo, ReadOptions, TopicInfo};
use crate::{FOLDER_TOPIC, Result};

/// The summary of a demo set: `{"topics": [...], "image": {...}, "metadata": {...}}`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Inspection {
    /// Every topic with its schema, message encoding and message count.
    pub topics: Vec<TopicInfo>,
    /// The chosen image topic (`null` when the file has none and none was asked for).
    pub image: Option<ImageTopicInfo>,
    /// The metadata object; `{}` when there is none.
    pub metadata: Value,
    /// In salvage mode, the damage that ended the file (skipped from the JSON when `None`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub damage: Option<String>,
}

impl Inspection {
    /// Inspects a file, a bag or a folder of frames; `topic` picks the image topic (default:
    /// the first). With `salvage`, a damaged file is summarised up to the damage.
    pub fn of(path: impl AsRef<Path>, topic: Option<&str>, salvage: bool) -> Result<Self> {
        let path = path.as_ref();
        if path.is_dir() && !crate::rosbag2::is_bag_dir(path) {
            let video = crate::Video::open(
                path,
                &crate::VideoOptions {
                    topic: topic.map(str::to_string),
                    ..Default::default()
                },
            )?;
            let first = video.frames()?.next().transpose()?;
            let (width, height, encoding) = first
                .map(|f| (f.image.width(), f.image.height(), f.encoding))
                .unwrap_or_default();
            let frames = video.len() as u64;
            return Ok(Self {
                topics: vec![TopicInfo {
                    name: FOLDER_TOPIC.into(),
                    schema: "image-folder".into(),
                    encoding: encoding.clone(),
                    count: frames,
                }],
                image: Some(ImageTopicInfo {
                    topic: FOLDER_TOPIC.into(),
                    width,
                    height,
                    encoding,
                    frames,
                }),
                metadata: video
                    .metadata()
                    .cloned()
                    .unwrap_or_else(|| Value::Object(Default::default())),
                damage: None,
            });
        }
        let reader = DemoReader::open_with(path, ReadOptions { salvage })?;
        let image = match topic {
            Some(t) => Some(reader.image_topic(Some(t))?),
            None => reader.image_topic(None).ok(),
        };
        Ok(Self {
            topics: reader.topics(),
            image,
            metadata: reader
                .metadata()
                .cloned()
                .unwrap_or_else(|| Value::Object(Default::default())),
            damage: reader.damage().map(ToString::to_string),
        })
    }

    /// A one-screen human-readable summary.
    pub fn human(&self, path: &Path) -> String {
        let mut out = String::new();
        let _ = writeln!(out, "{}", path.display());
        if let Some(d) = &self.damage {
            let _ = writeln!(out, "  DAMAGED (salvaged up to here): {d}");
        }
        let _ = writeln!(out, "  topics:");
        let width = self.topics.iter().map(|t| t.name.len()).max().unwrap_or(0);
        for t in &self.topics {
            let _ = writeln!(
                out,
                "    {:<width$}  {:>6} msgs  {} ({})",
                t.name, t.count, t.schema, t.encoding
            );
        }
        match &self.image {
            Some(i) => {
                let _ = writeln!(
                    out,
                    "  image: {} — {} frames of {}x{} {}",
                    i.topic, i.frames, i.width, i.height, i.encoding
                );
            }
            None => {
                let _ = writeln!(out, "  image: none");
            }
        }
        match self.metadata.as_object() {
            Some(m) if !m.is_empty() => {
                let _ = writeln!(out, "  metadata:");
                for (k, v) in m.iter().take(12) {
                    let mut text = v.to_string();
                    if text.chars().count() > 60 {
                        text = text.chars().take(57).collect::<String>() + "...";
                    }
                    let _ = writeln!(out, "    {k}: {text}");
                }
                if m.len() > 12 {
                    let _ = writeln!(out, "    ... {} more keys", m.len() - 12);
                }
            }
            _ => {
                let _ = writeln!(out, "  metadata: none");
            }
        }
        out
    }
}
