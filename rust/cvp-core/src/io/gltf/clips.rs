//! Animation clips: the channels that drive the skeleton's joints.

use std::collections::HashMap;

use gltf::animation::{Interpolation, Property};

use super::file::GltfFile;
use crate::error::Result;

/// What an animation channel drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChannelPath {
    Translation,
    Rotation,
    Scale,
    Weights,
}

impl ChannelPath {
    pub fn as_str(&self) -> &'static str {
        match self {
            ChannelPath::Translation => "translation",
            ChannelPath::Rotation => "rotation",
            ChannelPath::Scale => "scale",
            ChannelPath::Weights => "weights",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KeyInterpolation {
    Linear,
    Step,
    CubicSpline,
}

impl KeyInterpolation {
    pub fn as_str(&self) -> &'static str {
        match self {
            KeyInterpolation::Linear => "LINEAR",
            KeyInterpolation::Step => "STEP",
            KeyInterpolation::CubicSpline => "CUBICSPLINE",
        }
    }
}

/// One animation channel with its sampler's data.
#[derive(Debug, Clone, PartialEq)]
pub struct Channel {
    pub node: usize,
    /// Joint index when the node is a joint of the skeleton.
    pub joint: Option<usize>,
    pub path: ChannelPath,
    pub interpolation: KeyInterpolation,
    /// Key times in seconds (non-decreasing).
    pub times: Vec<f32>,
    /// Output values, row per output element: `(times × (3 if CUBICSPLINE else 1)) × width`.
    pub values: Vec<f32>,
    /// Components per output element (3, 4, or the morph-target count).
    pub width: usize,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Clip {
    pub name: String,
    pub channels: Vec<Channel>,
    /// Last key time over all channels.
    pub duration: f32,
}

pub(super) fn read_clips(
    file: &GltfFile,
    joint_of_node: &HashMap<usize, usize>,
) -> Result<Vec<Clip>> {
    let mut clips = Vec::new();
    for anim in file.doc.animations() {
        let name = anim
            .name()
            .map(str::to_owned)
            .unwrap_or_else(|| format!("clip{}", anim.index()));
        let mut channels = Vec::new();
        let mut duration = 0.0f32;
        for ch in anim.channels() {
            let item = format!(
                "animation {} '{}' channel {}",
                anim.index(),
                name,
                ch.index()
            );
            let sampler = ch.sampler();
            let (times, w) = file.read_accessor(&sampler.input(), &format!("{item} input"))?;
            if w != 1 || times.is_empty() {
                return Err(file.err(&item, "sampler input must be a non-empty scalar accessor"));
            }
            if times.windows(2).any(|t| t[1] < t[0]) || times[0] < 0.0 {
                return Err(file.err(&item, "key times must be non-negative and non-decreasing"));
            }
            let (values, vw) = file.read_accessor(&sampler.output(), &format!("{item} output"))?;
            let interpolation = match sampler.interpolation() {
                Interpolation::Linear => KeyInterpolation::Linear,
                Interpolation::Step => KeyInterpolation::Step,
                Interpolation::CubicSpline => KeyInterpolation::CubicSpline,
            };
            let per_key = if interpolation == KeyInterpolation::CubicSpline {
                3
            } else {
                1
            };
            let path = match ch.target().property() {
                Property::Translation => ChannelPath::Translation,
                Property::Rotation => ChannelPath::Rotation,
                Property::Scale => ChannelPath::Scale,
                Property::MorphTargetWeights => ChannelPath::Weights,
            };
            let elements = times.len() * per_key;
            let width = match path {
                ChannelPath::Translation | ChannelPath::Scale => 3,
                ChannelPath::Rotation => 4,
                ChannelPath::Weights => {
                    if vw != 1 || values.len() % elements != 0 {
                        return Err(file.err(
                            &item,
                            "morph weight output count is not a multiple of the key count",
                        ));
                    }
                    values.len() / elements
                }
            };
            if values.len() != elements * width {
                return Err(file.err(
                    &item,
                    format!(
                        "sampler output has {} values; {} keys of {} × {width} expected",
                        values.len(),
                        times.len(),
                        per_key
                    ),
                ));
            }
            let node = ch.target().node().index();
            duration = duration.max(*times.last().expect("non-empty") as f32);
            channels.push(Channel {
                node,
                joint: joint_of_node.get(&node).copied(),
                path,
                interpolation,
                times: times.iter().map(|&t| t as f32).collect(),
                values: values.iter().map(|&v| v as f32).collect(),
                width,
            });
        }
        clips.push(Clip {
            name,
            channels,
            duration,
        });
    }
    Ok(clips)
}
