//! A glTF file read into memory: the document with its buffers resolved (data URIs, relative
//! files), the scene hierarchy, and bounds-checked accessor reading.

use std::path::Path;

use base64::Engine;
use glam::{DMat4, DQuat, DVec3};
use gltf::mesh::Mode;

use super::rig::Trs;
use super::validate::validate_document;
use crate::error::{CvpError, Result};

/// A parsed glTF document with its buffers resolved, and the scene hierarchy.
pub struct GltfFile {
    pub(super) path: String,
    pub(super) doc: gltf::Document,
    buffers: Vec<Vec<u8>>,
    pub(super) parent: Vec<Option<usize>>,
    /// Nodes reachable from the default scene (all nodes when there is no scene).
    pub(super) in_scene: Vec<bool>,
    pub(super) world: Vec<DMat4>,
}

fn node_local(node: &gltf::Node) -> DMat4 {
    let m = node.transform().matrix();
    DMat4::from_cols_array_2d(&m.map(|c| c.map(|x| x as f64)))
}

pub(super) fn node_trs(node: &gltf::Node) -> Trs {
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
    /// URIs, or files relative to the document): [`GltfFile::from_slice`] on the file's bytes,
    /// with the file's directory as `base`.
    pub fn open(path: &Path) -> Result<GltfFile> {
        let shown = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|e| CvpError::Io {
            path: shown.clone(),
            message: e.to_string(),
        })?;
        GltfFile::from_slice(
            &bytes,
            &shown,
            Some(path.parent().unwrap_or(Path::new("."))),
        )
    }

    /// Parses and validates a glTF document (`.glb` or `.gltf` bytes) held in memory.
    ///
    /// `name` is what error messages call the document (a path, or e.g. `"<memory>"`). Buffers
    /// come from the GLB binary chunk, `data:` URIs, or, when `base` is given, files relative to
    /// `base`; with `base = None` a buffer that refers to a file is a
    /// [`CvpError::Format`] error (nothing outside `bytes` is read). Any input gives `Ok` or a
    /// `CvpError`, never a panic.
    pub fn from_slice(bytes: &[u8], name: &str, base: Option<&Path>) -> Result<GltfFile> {
        let shown = name.to_owned();
        // A GLB header whose total length is shorter than the header itself: `gltf` subtracts
        // the header size from it unchecked (an overflow panic with overflow checks on).
        if let Some(h) = bytes.strip_prefix(b"glTF").filter(|h| h.len() >= 8) {
            let length = u32::from_le_bytes([h[4], h[5], h[6], h[7]]);
            if length < 12 {
                return Err(CvpError::format(
                    &shown,
                    "GLB header",
                    format!("total length {length} is shorter than the 12-byte header"),
                ));
            }
        }
        let gltf = gltf::Gltf::from_slice_without_validation(bytes).map_err(|e| {
            CvpError::format(&shown, "glTF", format!("not a valid glTF 2.0 file: {e}"))
        })?;
        let gltf::Gltf {
            document: doc,
            blob,
        } = gltf;
        validate_document(&shown, &doc)?;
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

    pub(super) fn err(&self, item: impl Into<String>, message: impl Into<String>) -> CvpError {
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
        // The count is the file's claim: nothing is allocated before it is backed by data (a
        // view's bytes, checked below) or, for an accessor without a view (zeros, plus sparse
        // values), bounded by the file's buffer bytes: such an accessor mirrors one that has
        // data, of at least a byte per element.
        let view = accessor.view();
        let buffer_bytes: usize = self.buffers.iter().map(Vec::len).sum();
        if view.is_none() && count > buffer_bytes {
            return Err(self.err(
                &item,
                format!(
                    "has no bufferView and {count} elements, more than the file's {buffer_bytes} \
                     buffer bytes back"
                ),
            ));
        }
        let mut out = vec![];
        if let Some(view) = view {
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
            out.reserve_exact(total);
            for i in 0..count {
                let base = start + i * stride;
                for k in 0..width {
                    out.push(decode(&data[base + k * csize..base + (k + 1) * csize]));
                }
            }
        } else {
            out = vec![0.0f64; total];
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
            // Checked: the offsets are the file's (any u64).
            let fits = |off: usize, size: usize, len: usize| {
                n.checked_mul(size)
                    .and_then(|b| b.checked_add(off))
                    .is_some_and(|end| end <= len)
            };
            if !fits(io, isize, ind_bytes.len()) || !fits(vo, elem, val_bytes.len()) {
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

    pub(super) fn read_vec<const N: usize>(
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
    pub(super) fn read_triangles(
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

    pub(super) fn node_name(&self, i: usize) -> String {
        let node = self.doc.nodes().nth(i).expect("valid node index");
        node.name()
            .map(str::to_owned)
            .unwrap_or_else(|| format!("node{i}"))
    }
}

fn read_uri(shown: &str, item: &str, base: Option<&Path>, uri: &str) -> Result<Vec<u8>> {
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
    let Some(base) = base else {
        return Err(CvpError::format(
            shown,
            item,
            format!("refers to the file '{uri}', but the document was read from memory"),
        ));
    };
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

#[cfg(test)]
mod tests {
    use super::{percent_decode, GltfFile};
    use crate::CvpError;

    /// A GLB of `json` and a binary chunk of `bin` (padded).
    fn glb(json: &str, bin: &[u8]) -> Vec<u8> {
        let mut js = json.as_bytes().to_vec();
        js.resize(js.len().next_multiple_of(4), b' ');
        let mut bin = bin.to_vec();
        bin.resize(bin.len().next_multiple_of(4), 0);
        let total = 12 + 8 + js.len() + 8 + bin.len();
        let mut out = Vec::new();
        for word in [0x4654_6c67, 2, total as u32, js.len() as u32, 0x4e4f_534a] {
            out.extend_from_slice(&u32::to_le_bytes(word));
        }
        out.extend_from_slice(&js);
        for word in [bin.len() as u32, 0x004e_4942] {
            out.extend_from_slice(&u32::to_le_bytes(word));
        }
        out.extend_from_slice(&bin);
        out
    }

    /// One 48-byte buffer view and `accessor` (JSON) as accessor 0.
    fn read_one(accessor: &str) -> crate::Result<Vec<f64>> {
        let json = format!(
            r#"{{"asset": {{"version": "2.0"}}, "buffers": [{{"byteLength": 48}}],
            "bufferViews": [{{"buffer": 0, "byteLength": 48}}], "accessors": [{accessor}]}}"#
        );
        let file = GltfFile::from_slice(&glb(&json, &[0; 48]), "t.glb", None)?;
        let acc = file.document().accessors().next().unwrap();
        file.read_accessor(&acc, "a").map(|(v, _)| v)
    }

    #[test]
    fn accessors_read_within_their_view() {
        let v = read_one(r#"{"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3"}"#);
        assert_eq!(v.unwrap(), vec![0.0; 12]);
    }

    /// Fuzz regression (tests/fuzz/regressions/): a count of 2^27 VEC3 was allocated (3 GB) before the bounds check.
    #[test]
    fn an_accessor_count_is_checked_before_allocating() {
        let e = read_one(
            r#"{"bufferView": 0, "componentType": 5126, "count": 134217728, "type": "VEC3"}"#,
        )
        .unwrap_err();
        assert!(
            e.to_string()
                .contains("reads bytes up to 1610612736 of buffer view 0"),
            "{e}"
        );
        // Without a view (zeros plus sparse values) the count is bounded by the buffer bytes.
        let sparse = r#""sparse": {"count": 1, "indices": {"bufferView": 0, "componentType": 5121},
            "values": {"bufferView": 0}}"#;
        let e = read_one(&format!(
            r#"{{"componentType": 5126, "count": 134217728, "type": "VEC3", {sparse}}}"#
        ))
        .unwrap_err();
        assert!(
            e.to_string()
                .contains("has no bufferView and 134217728 elements, more than the file's 48"),
            "{e}"
        );
        let v = read_one(&format!(
            r#"{{"componentType": 5126, "count": 16, "type": "VEC3", {sparse}}}"#
        ));
        assert_eq!(v.unwrap(), vec![0.0; 48]);
    }

    /// Fuzz regression (tests/fuzz/regressions/): sparse byteOffsets near u64::MAX overflowed the bounds check.
    #[test]
    fn sparse_offsets_cannot_overflow() {
        for (io, vo) in [(u64::MAX, 0), (0, u64::MAX), (u64::MAX - 3, 0)] {
            let e = read_one(&format!(
                r#"{{"componentType": 5126, "count": 4, "type": "VEC3", "sparse": {{"count": 1,
                "indices": {{"bufferView": 0, "componentType": 5121, "byteOffset": {io}}},
                "values": {{"bufferView": 0, "byteOffset": {vo}}}}}}}"#
            ))
            .unwrap_err();
            assert!(e.to_string().contains("run past their buffer view"), "{e}");
        }
    }

    /// Fuzz regression (tests/fuzz/regressions/gltf/overflow-glb-header-length.glb, found by the
    /// `.ci/run` fuzz build, which has overflow checks): a GLB length under 12.
    #[test]
    fn a_glb_length_shorter_than_its_header_is_an_error() {
        let mut data = glb(r#"{"asset": {"version": "2.0"}}"#, &[]);
        data[8..12].copy_from_slice(&2u32.to_le_bytes());
        let e = GltfFile::from_slice(&data, "h.glb", None).err().unwrap();
        assert_eq!(
            e.to_string(),
            "h.glb: GLB header: total length 2 is shorter than the 12-byte header"
        );
    }

    #[test]
    fn documents_read_from_memory_never_read_files() {
        let doc =
            br#"{"asset": {"version": "2.0"}, "buffers": [{"uri": "a.bin", "byteLength": 4}]}"#;
        let e = GltfFile::from_slice(doc, "<memory>", None).err().unwrap();
        assert!(
            matches!(&e, CvpError::Format { path, item, message }
                if path == "<memory>" && item == "buffer 0" && message.contains("read from memory")),
            "{e}"
        );
        // With a base folder the same document looks for the file there.
        let e = GltfFile::from_slice(doc, "<memory>", Some(std::path::Path::new("/nonexistent")))
            .err()
            .unwrap();
        assert!(
            e.to_string().contains("cannot read '/nonexistent/a.bin'"),
            "{e}"
        );
    }

    #[test]
    fn percent_decoding_never_splits_characters() {
        assert_eq!(percent_decode("a%20b.bin"), "a b.bin");
        assert_eq!(percent_decode("%é1"), "%é1");
        assert_eq!(percent_decode("%"), "%");
        assert_eq!(percent_decode("x%2"), "x%2");
    }
}
