//! Loading a rigged, animated character (or a static mesh) from glTF 2.0.
//!
//! Bounds are checked here, not trusted to the file: every accessor is read by
//! [`GltfFile::read_accessor`], which validates offsets, strides and counts against the buffer it
//! reads from, so a malformed file gives a [`CvpError::Format`] naming the item, never a panic.
//!
//! The bind pose comes from the inverse bind matrices (IBM), not from the scene's node pose. All
//! geometry is returned in *skin space*: the space of the first skin's POSITION data, in which
//! joint `j`'s bind transform is `IBM_j⁻¹`.

use std::collections::HashMap;
use std::path::Path;

use base64::Engine;
use glam::{DMat4, DQuat, DVec3};
use gltf::animation::{Interpolation, Property};
use gltf::mesh::Mode;

use crate::error::{CvpError, Result};

/// A node's local transform, decomposed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trs {
    pub translation: DVec3,
    /// Unit quaternion.
    pub rotation: DQuat,
    pub scale: DVec3,
}

impl Trs {
    pub fn matrix(&self) -> DMat4 {
        DMat4::from_scale_rotation_translation(self.scale, self.rotation, self.translation)
    }
}

/// One joint of the unified skeleton.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    pub name: String,
    /// glTF node index.
    pub node: usize,
    /// Index of the nearest ancestor that is also a joint.
    pub parent: Option<usize>,
    /// The node's local transform as stored (the scene's rest pose, not necessarily the bind pose).
    pub rest: Trs,
    /// Inverse bind matrix: skin space → joint space at bind.
    pub inverse_bind: DMat4,
}

/// How a part follows the skeleton.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Binding {
    /// Skinned by glTF skin `skin` (its JOINTS/WEIGHTS, remapped onto the unified skeleton).
    Skinned { skin: usize },
    /// A mesh node below joint `joint` in the hierarchy: moves rigidly with it (weight 1).
    Rigid { joint: usize },
}

/// One primitive of one mesh node, as it sits in the concatenated arrays.
#[derive(Debug, Clone, PartialEq)]
pub struct Part {
    /// `node name/mesh name/primitive index`.
    pub name: String,
    pub node: usize,
    pub mesh: usize,
    pub primitive: usize,
    pub material: Option<usize>,
    pub binding: Binding,
    pub vertex_start: usize,
    pub vertex_count: usize,
    pub face_start: usize,
    pub face_count: usize,
    pub has_normals: bool,
    /// Number of TEXCOORD sets present (0, 1 or 2 are kept).
    pub uv_sets: usize,
    pub morph_targets: usize,
}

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

/// A rigged character: all skinned primitives (and rigid parts below joints) concatenated in
/// document (node) order, the skeleton, and every clip.
#[derive(Debug, Clone, PartialEq)]
pub struct Rig {
    pub path: String,
    /// Bind-pose positions in skin space.
    pub positions: Vec<DVec3>,
    /// Per vertex; zero where the part has none (see [`Part::has_normals`]).
    pub normals: Vec<[f32; 3]>,
    /// TEXCOORD_0 and TEXCOORD_1 per vertex; zero where the part has none.
    pub uvs: [Vec<[f32; 2]>; 2],
    pub faces: Vec<[u32; 3]>,
    pub vertex_part: Vec<u32>,
    pub face_part: Vec<u32>,
    pub parts: Vec<Part>,
    /// Up to 8 influences per vertex (sets 0 and 1), joint indices into `skeleton`.
    pub joints: Vec<[u16; 8]>,
    pub weights: Vec<[f32; 8]>,
    /// 1 or 2: how many JOINTS/WEIGHTS sets the file used.
    pub influence_sets: usize,
    pub skeleton: Vec<Joint>,
    pub clips: Vec<Clip>,
    /// Skin space → scene world at rest: the world transform of the root joints' parent node.
    pub skin_to_world: DMat4,
    /// The file's POSITION space → skin space: identity unless the IBMs were written against the
    /// skinned mesh node's world frame (see `settle_skin_frame`). Feature files give source
    /// positions in POSITION space.
    pub mesh_to_skin: DMat4,
    pub material_names: Vec<String>,
}

/// A static glTF mesh in scene world coordinates (or a rigged one's bind-pose surface).
#[derive(Debug, Clone, PartialEq)]
pub struct GltfMesh {
    pub positions: Vec<DVec3>,
    pub faces: Vec<[u32; 3]>,
    pub vertex_part: Vec<u32>,
    pub part_names: Vec<String>,
}

/// A parsed glTF document with its buffers resolved, and the scene hierarchy.
pub struct GltfFile {
    path: String,
    doc: gltf::Document,
    buffers: Vec<Vec<u8>>,
    parent: Vec<Option<usize>>,
    /// Nodes reachable from the default scene (all nodes when there is no scene).
    in_scene: Vec<bool>,
    world: Vec<DMat4>,
}

fn node_local(node: &gltf::Node) -> DMat4 {
    let m = node.transform().matrix();
    DMat4::from_cols_array_2d(&m.map(|c| c.map(|x| x as f64)))
}

fn node_trs(node: &gltf::Node) -> Trs {
    match node.transform() {
        gltf::scene::Transform::Decomposed {
            translation,
            rotation,
            scale,
        } => Trs {
            translation: DVec3::from_array(translation.map(|x| x as f64)),
            rotation: DQuat::from_array(rotation.map(|x| x as f64)).normalize(),
            scale: DVec3::from_array(scale.map(|x| x as f64)),
        },
        gltf::scene::Transform::Matrix { .. } => {
            let (s, r, t) = node_local(node).to_scale_rotation_translation();
            Trs {
                translation: t,
                rotation: r.normalize(),
                scale: s,
            }
        }
    }
}

impl GltfFile {
    /// Reads and validates a `.glb` or `.gltf` file and resolves its buffers (GLB chunk, data
    /// URIs, or files relative to the document).
    pub fn open(path: &Path) -> Result<GltfFile> {
        let shown = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|e| CvpError::Io {
            path: shown.clone(),
            message: e.to_string(),
        })?;
        let gltf = gltf::Gltf::from_slice_without_validation(&bytes).map_err(|e| {
            CvpError::format(&shown, "glTF", format!("not a valid glTF 2.0 file: {e}"))
        })?;
        let gltf::Gltf {
            document: doc,
            blob,
        } = gltf;
        validate_document(&shown, &doc)?;
        let base = path.parent().unwrap_or(Path::new("."));
        let mut buffers = Vec::new();
        for buffer in doc.buffers() {
            let item = format!("buffer {}", buffer.index());
            let data = match buffer.source() {
                gltf::buffer::Source::Bin => blob.clone().ok_or_else(|| {
                    CvpError::format(
                        &shown,
                        &item,
                        "refers to the GLB binary chunk, which is missing",
                    )
                })?,
                gltf::buffer::Source::Uri(uri) => read_uri(&shown, &item, base, uri)?,
            };
            if data.len() < buffer.length() {
                return Err(CvpError::format(
                    &shown,
                    &item,
                    format!(
                        "declares {} bytes but only {} are present",
                        buffer.length(),
                        data.len()
                    ),
                ));
            }
            buffers.push(data);
        }
        let n = doc.nodes().len();
        let mut parent = vec![None; n];
        for node in doc.nodes() {
            for child in node.children() {
                if parent[child.index()].is_some() || child.index() == node.index() {
                    return Err(CvpError::format(
                        &shown,
                        format!("node {}", child.index()),
                        "has more than one parent (the node hierarchy must be a forest)",
                    ));
                }
                parent[child.index()] = Some(node.index());
            }
        }
        // Cycles: walking up from any node must end within n steps.
        for start in 0..n {
            let (mut cur, mut steps) = (start, 0);
            while let Some(p) = parent[cur] {
                cur = p;
                steps += 1;
                if steps > n {
                    return Err(CvpError::format(
                        &shown,
                        format!("node {start}"),
                        "the node hierarchy has a cycle",
                    ));
                }
            }
        }
        let scene = doc.default_scene().or_else(|| doc.scenes().next());
        let mut in_scene = vec![scene.is_none(); n];
        if let Some(scene) = &scene {
            let mut stack: Vec<usize> = scene.nodes().map(|x| x.index()).collect();
            while let Some(i) = stack.pop() {
                if !in_scene[i] {
                    in_scene[i] = true;
                    stack.extend(
                        doc.nodes()
                            .nth(i)
                            .expect("validated node index")
                            .children()
                            .map(|c| c.index()),
                    );
                }
            }
        }
        let locals: Vec<DMat4> = doc.nodes().map(|nd| node_local(&nd)).collect();
        let mut world = vec![DMat4::IDENTITY; n];
        let mut done = vec![false; n];
        for i in 0..n {
            let mut chain = vec![i];
            while let Some(p) = parent[*chain.last().expect("non-empty")] {
                if done[p] {
                    break;
                }
                chain.push(p);
            }
            for &k in chain.iter().rev() {
                if !done[k] {
                    world[k] = parent[k].map_or(DMat4::IDENTITY, |p| world[p]) * locals[k];
                    done[k] = true;
                }
            }
        }
        Ok(GltfFile {
            path: shown,
            doc,
            buffers,
            parent,
            in_scene,
            world,
        })
    }

    pub fn document(&self) -> &gltf::Document {
        &self.doc
    }

    fn err(&self, item: impl Into<String>, message: impl Into<String>) -> CvpError {
        CvpError::format(&self.path, item, message)
    }

    /// Reads accessor `accessor` as `f64` values (normalized integers mapped to [0, 1] / [−1, 1]),
    /// flattened, with its element width. Sparse accessors are applied.
    pub fn read_accessor(
        &self,
        accessor: &gltf::Accessor,
        item: &str,
    ) -> Result<(Vec<f64>, usize)> {
        use gltf::accessor::{DataType, Dimensions};
        let item = format!("{item} (accessor {})", accessor.index());
        let width = match accessor.dimensions() {
            Dimensions::Scalar => 1,
            Dimensions::Vec2 => 2,
            Dimensions::Vec3 => 3,
            Dimensions::Vec4 => 4,
            Dimensions::Mat2 => 4,
            Dimensions::Mat3 => 9,
            Dimensions::Mat4 => 16,
        };
        let dt = accessor.data_type();
        let csize = dt.size();
        if matches!(accessor.dimensions(), Dimensions::Mat2 | Dimensions::Mat3) && csize < 4 {
            return Err(self.err(
                &item,
                "byte/short matrices (column padding) are not supported",
            ));
        }
        let count = accessor.count();
        let norm = accessor.normalized();
        let decode = |b: &[u8]| -> f64 {
            match dt {
                DataType::F32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
                DataType::U32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
                DataType::U16 => {
                    let v = u16::from_le_bytes([b[0], b[1]]) as f64;
                    if norm {
                        v / 65535.0
                    } else {
                        v
                    }
                }
                DataType::I16 => {
                    let v = i16::from_le_bytes([b[0], b[1]]) as f64;
                    if norm {
                        (v / 32767.0).max(-1.0)
                    } else {
                        v
                    }
                }
                DataType::U8 => {
                    let v = b[0] as f64;
                    if norm {
                        v / 255.0
                    } else {
                        v
                    }
                }
                DataType::I8 => {
                    let v = b[0] as i8 as f64;
                    if norm {
                        (v / 127.0).max(-1.0)
                    } else {
                        v
                    }
                }
            }
        };
        let elem = width * csize;
        let total = count
            .checked_mul(width)
            .ok_or_else(|| self.err(&item, "count overflows"))?;
        if total > 1 << 31 {
            return Err(self.err(&item, format!("count {count} is implausibly large")));
        }
        let mut out = vec![0.0f64; total];
        if let Some(view) = accessor.view() {
            let data = self.view_bytes(&view, &item)?;
            let stride = view.stride().unwrap_or(elem);
            if stride < elem {
                return Err(self.err(
                    &item,
                    format!("byteStride {stride} is smaller than the element size {elem}"),
                ));
            }
            let start = accessor.offset();
            if count > 0 {
                let need = start
                    .checked_add(
                        stride
                            .checked_mul(count - 1)
                            .ok_or_else(|| self.err(&item, "size overflows"))?,
                    )
                    .and_then(|x| x.checked_add(elem))
                    .ok_or_else(|| self.err(&item, "size overflows"))?;
                if need > data.len() {
                    return Err(self.err(
                        &item,
                        format!(
                            "reads bytes up to {need} of buffer view {} which has {} bytes",
                            view.index(),
                            data.len()
                        ),
                    ));
                }
            }
            for i in 0..count {
                let base = start + i * stride;
                for k in 0..width {
                    out[i * width + k] = decode(&data[base + k * csize..base + (k + 1) * csize]);
                }
            }
        }
        if let Some(sparse) = accessor.sparse() {
            let n = sparse.count();
            if n > count {
                return Err(self.err(
                    &item,
                    format!("sparse count {n} exceeds the accessor count {count}"),
                ));
            }
            let ind = sparse.indices();
            let ind_bytes = self.view_bytes(&ind.view(), &item)?;
            let isize = match ind.index_type() {
                gltf::accessor::sparse::IndexType::U8 => 1,
                gltf::accessor::sparse::IndexType::U16 => 2,
                gltf::accessor::sparse::IndexType::U32 => 4,
            };
            let vals = sparse.values();
            let val_bytes = self.view_bytes(&vals.view(), &item)?;
            let (io, vo) = (ind.offset(), vals.offset());
            if io + n * isize > ind_bytes.len() || vo + n * elem > val_bytes.len() {
                return Err(self.err(&item, "sparse indices or values run past their buffer view"));
            }
            for s in 0..n {
                let b = &ind_bytes[io + s * isize..io + (s + 1) * isize];
                let idx = match isize {
                    1 => b[0] as usize,
                    2 => u16::from_le_bytes([b[0], b[1]]) as usize,
                    _ => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize,
                };
                if idx >= count {
                    return Err(self.err(
                        &item,
                        format!("sparse index {idx} is out of range (count {count})"),
                    ));
                }
                for k in 0..width {
                    let at = vo + s * elem + k * csize;
                    out[idx * width + k] = decode(&val_bytes[at..at + csize]);
                }
            }
        }
        if let Some(bad) = out.iter().position(|x| !x.is_finite()) {
            return Err(self.err(&item, format!("element {} is not finite", bad / width)));
        }
        Ok((out, width))
    }

    fn view_bytes(&self, view: &gltf::buffer::View, item: &str) -> Result<&[u8]> {
        let buf = &self.buffers[view.buffer().index()];
        let (off, len) = (view.offset(), view.length());
        match off.checked_add(len) {
            Some(end) if end <= buf.len() => Ok(&buf[off..end]),
            _ => Err(self.err(
                item,
                format!(
                    "buffer view {} (offset {off}, length {len}) runs past buffer {} ({} bytes)",
                    view.index(),
                    view.buffer().index(),
                    buf.len()
                ),
            )),
        }
    }

    fn read_vec<const N: usize>(
        &self,
        accessor: &gltf::Accessor,
        item: &str,
    ) -> Result<Vec<[f64; N]>> {
        let (v, w) = self.read_accessor(accessor, item)?;
        if w != N {
            return Err(self.err(
                item,
                format!("expected {N} components per element, found {w}"),
            ));
        }
        Ok(v.chunks_exact(N)
            .map(|c| std::array::from_fn(|k| c[k]))
            .collect())
    }

    /// Triangle faces of a primitive (indexed or not); an error for points and lines.
    fn read_triangles(
        &self,
        prim: &gltf::Primitive,
        vertex_count: usize,
        item: &str,
    ) -> Result<Vec<[u32; 3]>> {
        let idx: Vec<u32> = match prim.indices() {
            Some(acc) => {
                let (v, w) = self.read_accessor(&acc, &format!("{item} indices"))?;
                if w != 1 {
                    return Err(self.err(item, "indices must be scalars"));
                }
                v.into_iter().map(|x| x as u32).collect()
            }
            None => (0..vertex_count as u32).collect(),
        };
        if let Some(&bad) = idx.iter().find(|&&i| i as usize >= vertex_count) {
            return Err(self.err(
                item,
                format!("vertex index {bad} is out of range (the primitive has {vertex_count} vertices)"),
            ));
        }
        let faces: Vec<[u32; 3]> = match prim.mode() {
            Mode::Triangles => {
                if idx.len() % 3 != 0 {
                    return Err(self.err(
                        item,
                        format!("{} indices is not a multiple of 3", idx.len()),
                    ));
                }
                idx.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
            }
            Mode::TriangleStrip => (2..idx.len())
                .map(|i| {
                    if i % 2 == 0 {
                        [idx[i - 2], idx[i - 1], idx[i]]
                    } else {
                        [idx[i - 1], idx[i - 2], idx[i]]
                    }
                })
                .collect(),
            Mode::TriangleFan => (2..idx.len())
                .map(|i| [idx[0], idx[i - 1], idx[i]])
                .collect(),
            other => {
                return Err(self.err(
                    item,
                    format!(
                    "primitive mode {other:?} is not triangles; only triangle meshes are supported"
                ),
                ))
            }
        };
        Ok(faces)
    }

    fn node_name(&self, i: usize) -> String {
        let node = self.doc.nodes().nth(i).expect("valid node index");
        node.name()
            .map(str::to_owned)
            .unwrap_or_else(|| format!("node{i}"))
    }
}

/// Runs `gltf`'s validation, guarded: its hooks index arrays that it has not checked yet, and
/// it skips animation targets that its wrappers later `unwrap()` (both found by fuzzing).
fn validate_document(shown: &str, doc: &gltf::Document) -> Result<()> {
    use gltf::json::validation::{Checked, Validate};
    let root = doc.as_json();
    let n_acc = root.accessors.len();
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, prim) in mesh.primitives.iter().enumerate() {
            for (sem, acc) in &prim.attributes {
                if acc.value() >= n_acc {
                    let name = match sem {
                        Checked::Valid(s) => s.to_string(),
                        Checked::Invalid => "attribute".into(),
                    };
                    return Err(CvpError::format(
                        shown,
                        format!("mesh {m} primitive {p} {name}"),
                        format!(
                            "accessor {} does not exist ({n_acc} accessors)",
                            acc.value()
                        ),
                    ));
                }
            }
        }
    }
    let mut first: Option<String> = None;
    let ran = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        root.validate(root, gltf::json::Path::new, &mut |path, err| {
            if first.is_none() {
                first = Some(format!("{}: {err}", path()));
            }
        })
    }));
    if ran.is_err() {
        return Err(CvpError::format(
            shown,
            "glTF",
            "not a valid glTF 2.0 file: inconsistent references",
        ));
    }
    if let Some(msg) = first {
        return Err(CvpError::format(
            shown,
            "glTF",
            format!("not a valid glTF 2.0 file: {msg}"),
        ));
    }
    for (a, anim) in root.animations.iter().enumerate() {
        for (c, ch) in anim.channels.iter().enumerate() {
            let item = || format!("animation {a} channel {c} target");
            if ch.target.node.value() >= root.nodes.len() {
                return Err(CvpError::format(
                    shown,
                    item(),
                    format!(
                        "node {} does not exist ({} nodes)",
                        ch.target.node.value(),
                        root.nodes.len()
                    ),
                ));
            }
            if !matches!(ch.target.path, Checked::Valid(_)) {
                return Err(CvpError::format(
                    shown,
                    item(),
                    "path is not translation, rotation, scale or weights",
                ));
            }
        }
    }
    Ok(())
}

fn read_uri(shown: &str, item: &str, base: &Path, uri: &str) -> Result<Vec<u8>> {
    if let Some(rest) = uri.strip_prefix("data:") {
        let (_, payload) = rest
            .split_once(";base64,")
            .ok_or_else(|| CvpError::format(shown, item, "data URI is not base64"))?;
        return base64::engine::general_purpose::STANDARD
            .decode(payload)
            .map_err(|e| CvpError::format(shown, item, format!("bad base64 data URI: {e}")));
    }
    if uri.contains("://") {
        return Err(CvpError::format(
            shown,
            item,
            format!("remote URI '{uri}' is not supported (nothing is downloaded)"),
        ));
    }
    let decoded = percent_decode(uri);
    let file = base.join(&decoded);
    std::fs::read(&file).map_err(|e| {
        CvpError::format(
            shown,
            item,
            format!("cannot read '{}': {e}", file.display()),
        )
    })
}

fn percent_decode(s: &str) -> String {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' && i + 2 < b.len() {
            if let Ok(v) =
                u8::from_str_radix(std::str::from_utf8(&b[i + 1..i + 3]).unwrap_or("zz"), 16)
            {
                out.push(v);
                i += 3;
                continue;
            }
        }
        out.push(b[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// Loads the rig of a glTF file. See the module docs for the coordinate conventions.
///
/// Errors: [`CvpError::Io`] when the file cannot be read, [`CvpError::Format`] naming the item for
/// malformed content, a file without a skin, or a skinned primitive without JOINTS_0/WEIGHTS_0.
pub fn load_rig(path: &Path) -> Result<Rig> {
    let file = GltfFile::open(path)?;
    let doc = &file.doc;
    let skins: Vec<gltf::Skin> = doc.skins().collect();
    if skins.is_empty() {
        return Err(file.err(
            "skins",
            "the file has no skin: it is not a rigged character",
        ));
    }

    // Unified skeleton: skin 0's joints first, then joints other skins add.
    let mut joint_of_node: HashMap<usize, usize> = HashMap::new();
    let mut joint_nodes: Vec<usize> = Vec::new();
    for skin in &skins {
        for j in skin.joints() {
            joint_of_node.entry(j.index()).or_insert_with(|| {
                joint_nodes.push(j.index());
                joint_nodes.len() - 1
            });
        }
    }
    if joint_nodes.len() > u16::MAX as usize {
        return Err(file.err("skins", "more than 65535 joints"));
    }
    // Per skin: IBMs and the transform of its POSITION space into skin 0's.
    let mut skin_ibms: Vec<Vec<DMat4>> = Vec::new();
    for skin in &skins {
        let item = format!("skin {} inverseBindMatrices", skin.index());
        let nj = skin.joints().count();
        if nj == 0 {
            return Err(file.err(format!("skin {}", skin.index()), "has no joints"));
        }
        let ibm = match skin.inverse_bind_matrices() {
            Some(acc) => {
                let m: Vec<[f64; 16]> = file.read_vec::<16>(&acc, &item)?;
                if m.len() < nj {
                    return Err(
                        file.err(&item, format!("has {} matrices for {nj} joints", m.len()))
                    );
                }
                m.iter().take(nj).map(DMat4::from_cols_array).collect()
            }
            None => vec![DMat4::IDENTITY; nj],
        };
        for (k, m) in ibm.iter().enumerate() {
            if m.determinant().abs() < 1e-30 {
                return Err(file.err(&item, format!("matrix {k} is singular")));
            }
        }
        skin_ibms.push(ibm);
    }
    let mut inverse_bind = vec![DMat4::IDENTITY; joint_nodes.len()];
    let mut assigned = vec![false; joint_nodes.len()];
    let mut skin_to_common = vec![DMat4::IDENTITY; skins.len()];
    for (s, skin) in skins.iter().enumerate() {
        // First joint shared with an already assigned skin fixes this skin's frame.
        let joints: Vec<usize> = skin.joints().map(|j| joint_of_node[&j.index()]).collect();
        if let Some(k) = joints.iter().position(|&j| assigned[j]) {
            skin_to_common[s] = inverse_bind[joints[k]].inverse() * skin_ibms[s][k];
        }
        let to_skin = skin_to_common[s].inverse();
        for (k, &j) in joints.iter().enumerate() {
            if !assigned[j] {
                inverse_bind[j] = skin_ibms[s][k] * to_skin;
                assigned[j] = true;
            }
        }
    }

    let joint_parent = |node: usize| -> Option<usize> {
        let mut cur = file.parent[node];
        while let Some(p) = cur {
            if let Some(&j) = joint_of_node.get(&p) {
                return Some(j);
            }
            cur = file.parent[p];
        }
        None
    };
    let skeleton: Vec<Joint> = joint_nodes
        .iter()
        .map(|&node| {
            let nd = doc.nodes().nth(node).expect("valid node index");
            Joint {
                name: file.node_name(node),
                node,
                parent: joint_parent(node),
                rest: node_trs(&nd),
                inverse_bind: inverse_bind[joint_of_node[&node]],
            }
        })
        .collect();
    let root = skeleton
        .iter()
        .position(|j| j.parent.is_none())
        .ok_or_else(|| {
            file.err(
                "skins",
                "the joints have no root (every joint has a joint ancestor)",
            )
        })?;
    let skin_to_world = file.parent[skeleton[root].node].map_or(DMat4::IDENTITY, |p| file.world[p]);

    let mut rig = Rig {
        path: file.path.clone(),
        positions: Vec::new(),
        normals: Vec::new(),
        uvs: [Vec::new(), Vec::new()],
        faces: Vec::new(),
        vertex_part: Vec::new(),
        face_part: Vec::new(),
        parts: Vec::new(),
        joints: Vec::new(),
        weights: Vec::new(),
        influence_sets: 1,
        skeleton,
        clips: Vec::new(),
        skin_to_world,
        mesh_to_skin: DMat4::IDENTITY,
        material_names: doc
            .materials()
            .enumerate()
            .map(|(i, m)| {
                m.name()
                    .map(str::to_owned)
                    .unwrap_or_else(|| format!("material{i}"))
            })
            .collect(),
    };

    for node in doc.nodes() {
        let Some(mesh) = node.mesh() else { continue };
        if !file.in_scene[node.index()] {
            continue;
        }
        let binding = match node.skin() {
            Some(skin) => Binding::Skinned { skin: skin.index() },
            None => match joint_of_node
                .get(&node.index())
                .copied()
                .or_else(|| joint_parent(node.index()))
            {
                Some(joint) => Binding::Rigid { joint },
                None => continue, // scenery outside the skeleton: not part of the character
            },
        };
        // Rigid parts: node space → world → joint space at rest → skin space at bind.
        let to_skin = match binding {
            Binding::Skinned { skin } => skin_to_common[skin],
            Binding::Rigid { joint } => {
                let jnode = rig.skeleton[joint].node;
                rig.skeleton[joint].inverse_bind.inverse()
                    * file.world[jnode].inverse()
                    * file.world[node.index()]
            }
        };
        if mesh.primitives().len() == 0 {
            return Err(file.err(
                format!(
                    "node {} '{}' mesh {}",
                    node.index(),
                    file.node_name(node.index()),
                    mesh.index()
                ),
                "has no primitives (an empty mesh)",
            ));
        }
        let normal_m = glam::DMat3::from_mat4(to_skin).inverse().transpose();
        for prim in mesh.primitives() {
            let item = format!(
                "node {} '{}' mesh {} primitive {}",
                node.index(),
                file.node_name(node.index()),
                mesh.index(),
                prim.index()
            );
            let pos_acc = prim
                .get(&gltf::Semantic::Positions)
                .ok_or_else(|| file.err(&item, "has no POSITION attribute"))?;
            let pos = file.read_vec::<3>(&pos_acc, &format!("{item} POSITION"))?;
            let nv = pos.len();
            if nv == 0 {
                return Err(file.err(&item, "has no vertices"));
            }
            let faces = file.read_triangles(&prim, nv, &item)?;
            let base = rig.positions.len() as u32;
            let part_id = rig.parts.len() as u32;
            rig.positions.extend(
                pos.iter()
                    .map(|p| to_skin.transform_point3(DVec3::from_array(*p))),
            );
            let normals = match prim.get(&gltf::Semantic::Normals) {
                Some(acc) => {
                    let n = file.read_vec::<3>(&acc, &format!("{item} NORMAL"))?;
                    check_count(&file, &item, "NORMAL", n.len(), nv)?;
                    Some(n)
                }
                None => None,
            };
            match &normals {
                Some(n) => rig.normals.extend(n.iter().map(|v| {
                    let t = (normal_m * DVec3::from_array(*v)).normalize_or_zero();
                    [t.x as f32, t.y as f32, t.z as f32]
                })),
                None => rig.normals.extend(std::iter::repeat_n([0.0f32; 3], nv)),
            }
            let mut uv_sets = 0;
            for set in 0..2u32 {
                match prim.get(&gltf::Semantic::TexCoords(set)) {
                    Some(acc) => {
                        let uv = file.read_vec::<2>(&acc, &format!("{item} TEXCOORD_{set}"))?;
                        check_count(&file, &item, &format!("TEXCOORD_{set}"), uv.len(), nv)?;
                        rig.uvs[set as usize].extend(uv.iter().map(|t| [t[0] as f32, t[1] as f32]));
                        uv_sets += 1;
                    }
                    None => rig.uvs[set as usize].extend(std::iter::repeat_n([0.0f32; 2], nv)),
                }
            }
            let mut joints = vec![[0u16; 8]; nv];
            let mut weights = vec![[0f32; 8]; nv];
            match binding {
                Binding::Skinned { skin } => {
                    let skin_joints: Vec<usize> = skins[skin]
                        .joints()
                        .map(|j| joint_of_node[&j.index()])
                        .collect();
                    for set in 0..2u32 {
                        let (ja, wa) = (
                            prim.get(&gltf::Semantic::Joints(set)),
                            prim.get(&gltf::Semantic::Weights(set)),
                        );
                        let (ja, wa) = match (ja, wa) {
                            (Some(j), Some(w)) => (j, w),
                            (None, None) if set == 1 => break,
                            _ => {
                                return Err(file.err(
                                    &item,
                                    format!("is skinned but lacks JOINTS_{set} or WEIGHTS_{set}"),
                                ))
                            }
                        };
                        let jv = file.read_vec::<4>(&ja, &format!("{item} JOINTS_{set}"))?;
                        let wv = file.read_vec::<4>(&wa, &format!("{item} WEIGHTS_{set}"))?;
                        check_count(&file, &item, &format!("JOINTS_{set}"), jv.len(), nv)?;
                        check_count(&file, &item, &format!("WEIGHTS_{set}"), wv.len(), nv)?;
                        if set == 1 {
                            rig.influence_sets = 2;
                        }
                        for v in 0..nv {
                            for k in 0..4 {
                                let (j, w) = (jv[v][k], wv[v][k]);
                                if w < 0.0 {
                                    return Err(file.err(
                                        format!("{item} WEIGHTS_{set}"),
                                        format!("vertex {v} has negative weight {w}"),
                                    ));
                                }
                                let ji = j as usize;
                                if ji >= skin_joints.len() {
                                    if w == 0.0 {
                                        continue; // an unused slot may hold any index
                                    }
                                    return Err(file.err(
                                        format!("{item} JOINTS_{set}"),
                                        format!(
                                            "vertex {v} uses joint {ji} but skin {skin} has {} joints",
                                            skin_joints.len()
                                        ),
                                    ));
                                }
                                let slot = set as usize * 4 + k;
                                joints[v][slot] = skin_joints[ji] as u16;
                                weights[v][slot] = w as f32;
                            }
                        }
                    }
                    if let Some(v) = weights.iter().position(|w| w.iter().sum::<f32>() <= 0.0) {
                        return Err(file.err(
                            format!("{item} WEIGHTS_0"),
                            format!("vertex {v} has all weights zero"),
                        ));
                    }
                }
                Binding::Rigid { joint } => {
                    for (j, w) in joints.iter_mut().zip(weights.iter_mut()) {
                        j[0] = joint as u16;
                        w[0] = 1.0;
                    }
                }
            }
            rig.joints.extend(joints);
            rig.weights.extend(weights);
            let face_start = rig.faces.len();
            rig.faces.extend(faces.iter().map(|f| f.map(|v| v + base)));
            rig.vertex_part.extend(std::iter::repeat_n(part_id, nv));
            rig.face_part
                .extend(std::iter::repeat_n(part_id, faces.len()));
            rig.parts.push(Part {
                name: format!(
                    "{}/{}/{}",
                    file.node_name(node.index()),
                    mesh.name().unwrap_or("mesh"),
                    prim.index()
                ),
                node: node.index(),
                mesh: mesh.index(),
                primitive: prim.index(),
                material: prim.material().index(),
                binding,
                vertex_start: base as usize,
                vertex_count: nv,
                face_start,
                face_count: faces.len(),
                has_normals: normals.is_some(),
                uv_sets,
                morph_targets: prim.morph_targets().count(),
            });
        }
    }
    if rig.parts.is_empty() {
        return Err(file.err("meshes", "no skinned mesh in the default scene"));
    }
    if rig.faces.is_empty() {
        return Err(file.err("meshes", "the skinned meshes have no faces"));
    }
    settle_skin_frame(&mut rig, &file);
    rig.clips = read_clips(&file, &joint_of_node)?;
    Ok(rig)
}

/// Joint transforms of the scene's rest pose (the nodes' stored TRS), by forward kinematics from
/// the root joints' parent frame.
fn rest_pose_globals(skeleton: &[Joint]) -> Vec<DMat4> {
    let mut global: Vec<Option<DMat4>> = vec![None; skeleton.len()];
    for start in 0..skeleton.len() {
        let mut chain = vec![start];
        while let Some(p) = skeleton[*chain.last().expect("non-empty")].parent {
            if global[p].is_some() {
                break;
            }
            chain.push(p);
        }
        for &j in chain.iter().rev() {
            if global[j].is_none() {
                let base = skeleton[j]
                    .parent
                    .map_or(DMat4::IDENTITY, |p| global[p].expect("parent first"));
                global[j] = Some(base * skeleton[j].rest.matrix());
            }
        }
    }
    global.into_iter().map(|g| g.expect("all solved")).collect()
}

/// Puts positions and IBMs in the frame of the root joints' parent (`skin_to_world`'s frame).
///
/// glTF ignores a skinned mesh node's transform and does not say in which frame the IBMs were
/// written: Blender's exporter writes them against the armature (the root joints' parent), other
/// writers against the mesh node's world frame (mesh at the scene root, skeleton under a
/// transformed armature node). Posing comes out the same either way; the rest shape's placement
/// does not. The candidate frame in which the scene's rest pose reproduces the stored positions
/// clearly better is taken; files where both frames coincide are untouched.
fn settle_skin_frame(rig: &mut Rig, file: &GltfFile) {
    let Some(part) = rig
        .parts
        .iter()
        .find(|p| matches!(p.binding, Binding::Skinned { .. }))
    else {
        return;
    };
    let mesh_to_parent = rig.skin_to_world.inverse() * file.world[part.node];
    if mesh_to_parent.abs_diff_eq(DMat4::IDENTITY, 1e-9)
        || mesh_to_parent.determinant().abs() < 1e-30
    {
        return;
    }
    // Skinned nodes placed differently cannot all match one set of IBMs: keep the file's frame.
    if rig.parts.iter().any(|p| {
        matches!(p.binding, Binding::Skinned { .. })
            && !file.world[p.node].abs_diff_eq(file.world[part.node], 1e-9)
    }) {
        return;
    }
    let global = rest_pose_globals(&rig.skeleton);
    let skin: Vec<DMat4> = global
        .iter()
        .zip(&rig.skeleton)
        .map(|(g, j)| *g * j.inverse_bind)
        .collect();
    let range = part.vertex_start..part.vertex_start + part.vertex_count;
    let step = (part.vertex_count / 4000).max(1);
    let (mut as_is, mut moved) = (Vec::new(), Vec::new());
    for v in range.step_by(step) {
        let p = rig.positions[v];
        let mut posed = DVec3::ZERO;
        let mut total = 0.0;
        for k in 0..8 {
            let w = f64::from(rig.weights[v][k]);
            if w > 0.0 {
                posed += w * skin[rig.joints[v][k] as usize].transform_point3(p);
                total += w;
            }
        }
        if total <= 0.0 {
            continue;
        }
        posed /= total;
        as_is.push(posed.distance(p));
        moved.push(posed.distance(mesh_to_parent.transform_point3(p)));
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(0.0)
    };
    let (a, m) = (median(&mut as_is), median(&mut moved));
    if m >= 0.5 * a {
        return;
    }
    let back = mesh_to_parent.inverse();
    let normal_m = glam::DMat3::from_mat4(back).transpose();
    for p in &mut rig.positions {
        *p = mesh_to_parent.transform_point3(*p);
    }
    for n in &mut rig.normals {
        let v = normal_m * DVec3::from_array(n.map(f64::from));
        if v.length_squared() > 0.0 {
            *n = v.normalize().as_vec3().to_array();
        }
    }
    for j in &mut rig.skeleton {
        j.inverse_bind *= back;
    }
    rig.mesh_to_skin = mesh_to_parent;
}

fn check_count(file: &GltfFile, item: &str, what: &str, got: usize, want: usize) -> Result<()> {
    if got != want {
        return Err(file.err(
            item,
            format!("{what} has {got} elements but POSITION has {want}"),
        ));
    }
    Ok(())
}

fn read_clips(file: &GltfFile, joint_of_node: &HashMap<usize, usize>) -> Result<Vec<Clip>> {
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

/// Loads every triangle mesh of a glTF file as one static mesh.
///
/// A rigged file gives its bind-pose surface in skin space (the same frame as [`load_rig`]); a
/// static file gives its mesh nodes in the default scene's world coordinates.
pub fn load_gltf_mesh(path: &Path) -> Result<GltfMesh> {
    let file = GltfFile::open(path)?;
    if file.doc.skins().next().is_some() {
        drop(file);
        let rig = load_rig(path)?;
        return Ok(GltfMesh {
            positions: rig.positions,
            faces: rig.faces,
            vertex_part: rig.vertex_part,
            part_names: rig.parts.into_iter().map(|p| p.name).collect(),
        });
    }
    let mut out = GltfMesh {
        positions: Vec::new(),
        faces: Vec::new(),
        vertex_part: Vec::new(),
        part_names: Vec::new(),
    };
    for node in file.doc.nodes() {
        let Some(mesh) = node.mesh() else { continue };
        if !file.in_scene[node.index()] {
            continue;
        }
        let m = file.world[node.index()];
        for prim in mesh.primitives() {
            let item = format!(
                "node {} mesh {} primitive {}",
                node.index(),
                mesh.index(),
                prim.index()
            );
            let acc = prim
                .get(&gltf::Semantic::Positions)
                .ok_or_else(|| file.err(&item, "has no POSITION attribute"))?;
            let pos = file.read_vec::<3>(&acc, &format!("{item} POSITION"))?;
            let faces = file.read_triangles(&prim, pos.len(), &item)?;
            let base = out.positions.len() as u32;
            let part = out.part_names.len() as u32;
            out.positions.extend(
                pos.iter()
                    .map(|p| m.transform_point3(DVec3::from_array(*p))),
            );
            out.faces.extend(faces.iter().map(|f| f.map(|v| v + base)));
            out.vertex_part.extend(std::iter::repeat_n(part, pos.len()));
            out.part_names
                .push(format!("{}/{}", file.node_name(node.index()), prim.index()));
        }
    }
    if out.faces.is_empty() {
        return Err(file.err("meshes", "no triangle mesh in the default scene"));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::percent_decode;

    #[test]
    fn percent_decoding_never_splits_characters() {
        assert_eq!(percent_decode("a%20b.bin"), "a b.bin");
        assert_eq!(percent_decode("%é1"), "%é1");
        assert_eq!(percent_decode("%"), "%");
        assert_eq!(percent_decode("x%2"), "x%2");
    }
}
