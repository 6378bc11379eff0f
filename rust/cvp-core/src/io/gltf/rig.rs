//! The rig: a unified skeleton over every skin, its bind frames, and the skinned and rigid parts
//! concatenated in skin space.

use std::collections::HashMap;
use std::path::Path;

use glam::{DMat4, DQuat, DVec3};

use super::clips::{read_clips, Clip};
use super::file::{node_trs, GltfFile};
use super::validate::check_count;
use crate::error::Result;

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

/// Loads the rig of a glTF file. See the module docs for the coordinate conventions.
///
/// ```no_run
/// let rig = cvp_core::io::load_rig(std::path::Path::new("character.glb"))?;
/// println!("{} joints, {} clips", rig.skeleton.len(), rig.clips.len());
/// # Ok::<(), cvp_core::CvpError>(())
/// ```
///
/// Errors: [`CvpError::Io`] when the file cannot be read, [`CvpError::Format`] naming the item for
/// malformed content, a file without a skin, or a skinned primitive without JOINTS_0/WEIGHTS_0.
///
/// [`CvpError::Io`]: crate::error::CvpError::Io
/// [`CvpError::Format`]: crate::error::CvpError::Format
pub fn load_rig(path: &Path) -> Result<Rig> {
    rig_of(&GltfFile::open(path)?)
}

/// [`load_rig`] of a glTF document held in memory (`.glb` or `.gltf` bytes).
///
/// `name` is what error messages and [`Rig::path`] call the document; external buffers are read
/// relative to `base`, or refused when it is `None` (see [`GltfFile::from_slice`]). Any input
/// gives `Ok` or a [`CvpError`](crate::CvpError), never a panic (this is the fuzzed entry point).
pub fn load_rig_from_slice(bytes: &[u8], name: &str, base: Option<&Path>) -> Result<Rig> {
    rig_of(&GltfFile::from_slice(bytes, name, base)?)
}

/// The rig of an opened file (shared by [`load_rig`] and the static-mesh loader).
pub(super) fn rig_of(file: &GltfFile) -> Result<Rig> {
    let skins: Vec<gltf::Skin> = file.doc.skins().collect();
    if skins.is_empty() {
        return Err(file.err(
            "skins",
            "the file has no skin: it is not a rigged character",
        ));
    }
    let joints = SkinJoints::unify(file, &skins)?;
    let frames = BindFrames::merge(file, &skins, &joints)?;
    let mut rig = empty_rig(file, build_skeleton(file, &joints, &frames)?);
    for node in file.doc.nodes() {
        append_node_parts(&mut rig, file, &skins, &joints, &frames, &node)?;
    }
    if rig.parts.is_empty() {
        return Err(file.err("meshes", "no skinned mesh in the default scene"));
    }
    if rig.faces.is_empty() {
        return Err(file.err("meshes", "the skinned meshes have no faces"));
    }
    settle_skin_frame(&mut rig, file);
    rig.clips = read_clips(file, &joints.joint_of_node)?;
    Ok(rig)
}

/// The unified skeleton's joints: skin 0's joints first, then the joints other skins add, each
/// node once.
struct SkinJoints {
    joint_of_node: HashMap<usize, usize>,
    /// Node of each joint, in joint order.
    joint_nodes: Vec<usize>,
}

impl SkinJoints {
    /// Errors: more joints than a u16 joint index can address.
    fn unify(file: &GltfFile, skins: &[gltf::Skin]) -> Result<SkinJoints> {
        let mut joint_of_node: HashMap<usize, usize> = HashMap::new();
        let mut joint_nodes: Vec<usize> = Vec::new();
        for skin in skins {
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
        Ok(SkinJoints {
            joint_of_node,
            joint_nodes,
        })
    }

    /// The nearest joint among the proper ancestors of `node`, if any.
    fn parent_joint(&self, file: &GltfFile, node: usize) -> Option<usize> {
        let mut cur = file.parent[node];
        while let Some(p) = cur {
            if let Some(&j) = self.joint_of_node.get(&p) {
                return Some(j);
            }
            cur = file.parent[p];
        }
        None
    }

    /// Joint indices of a skin's joints, in the skin's order.
    fn of_skin(&self, skin: &gltf::Skin) -> Vec<usize> {
        skin.joints()
            .map(|j| self.joint_of_node[&j.index()])
            .collect()
    }
}

/// Bind frames of the unified skeleton: every joint's IBM in skin 0's POSITION space, and the
/// transform of each skin's POSITION space into it.
struct BindFrames {
    inverse_bind: Vec<DMat4>,
    skin_to_common: Vec<DMat4>,
}

impl BindFrames {
    /// A joint shared by several skins takes the IBM of the first skin that has it; a later skin's
    /// frame is fixed by its first joint shared with an earlier skin. Errors as
    /// [`skin_inverse_binds`].
    fn merge(file: &GltfFile, skins: &[gltf::Skin], joints: &SkinJoints) -> Result<BindFrames> {
        let skin_ibms = skins
            .iter()
            .map(|skin| skin_inverse_binds(file, skin))
            .collect::<Result<Vec<_>>>()?;
        let n = joints.joint_nodes.len();
        let mut inverse_bind = vec![DMat4::IDENTITY; n];
        let mut assigned = vec![false; n];
        let mut skin_to_common = vec![DMat4::IDENTITY; skins.len()];
        for (s, skin) in skins.iter().enumerate() {
            let joints = joints.of_skin(skin);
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
        Ok(BindFrames {
            inverse_bind,
            skin_to_common,
        })
    }
}

/// One skin's inverse bind matrices, one per joint (identity when the skin has none).
///
/// Errors: a skin without joints, fewer matrices than joints, a singular matrix.
fn skin_inverse_binds(file: &GltfFile, skin: &gltf::Skin) -> Result<Vec<DMat4>> {
    let item = format!("skin {} inverseBindMatrices", skin.index());
    let nj = skin.joints().count();
    if nj == 0 {
        return Err(file.err(format!("skin {}", skin.index()), "has no joints"));
    }
    let ibm = match skin.inverse_bind_matrices() {
        Some(acc) => {
            let m: Vec<[f64; 16]> = file.read_vec::<16>(&acc, &item)?;
            if m.len() < nj {
                return Err(file.err(&item, format!("has {} matrices for {nj} joints", m.len())));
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
    Ok(ibm)
}

/// The skeleton in joint order, with the rest pose of each joint's node.
///
/// Errors: no root joint (every joint has a joint ancestor).
fn build_skeleton(file: &GltfFile, joints: &SkinJoints, frames: &BindFrames) -> Result<Vec<Joint>> {
    let skeleton: Vec<Joint> = joints
        .joint_nodes
        .iter()
        .map(|&node| {
            let nd = file.doc.nodes().nth(node).expect("valid node index");
            Joint {
                name: file.node_name(node),
                node,
                parent: joints.parent_joint(file, node),
                rest: node_trs(&nd),
                inverse_bind: frames.inverse_bind[joints.joint_of_node[&node]],
            }
        })
        .collect();
    if !skeleton.iter().any(|j| j.parent.is_none()) {
        return Err(file.err(
            "skins",
            "the joints have no root (every joint has a joint ancestor)",
        ));
    }
    Ok(skeleton)
}

/// A rig with its skeleton and materials and no parts yet; skin space is the first root joint's
/// parent frame.
fn empty_rig(file: &GltfFile, skeleton: Vec<Joint>) -> Rig {
    let root = skeleton
        .iter()
        .position(|j| j.parent.is_none())
        .expect("build_skeleton checked for a root");
    let skin_to_world = file.parent[skeleton[root].node].map_or(DMat4::IDENTITY, |p| file.world[p]);
    Rig {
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
        material_names: file
            .doc
            .materials()
            .enumerate()
            .map(|(i, m)| {
                m.name()
                    .map(str::to_owned)
                    .unwrap_or_else(|| format!("material{i}"))
            })
            .collect(),
    }
}

/// Appends every primitive of a mesh node in the default scene as a part: skinned by its skin,
/// or rigid under its own or nearest ancestor joint. Scenery outside the skeleton is skipped.
///
/// Errors: a mesh without primitives, or as [`append_primitive`].
fn append_node_parts(
    rig: &mut Rig,
    file: &GltfFile,
    skins: &[gltf::Skin],
    joints: &SkinJoints,
    frames: &BindFrames,
    node: &gltf::Node,
) -> Result<()> {
    let Some(mesh) = node.mesh() else {
        return Ok(());
    };
    if !file.in_scene[node.index()] {
        return Ok(());
    }
    let binding = match node.skin() {
        Some(skin) => Binding::Skinned { skin: skin.index() },
        None => match joints
            .joint_of_node
            .get(&node.index())
            .copied()
            .or_else(|| joints.parent_joint(file, node.index()))
        {
            Some(joint) => Binding::Rigid { joint },
            None => return Ok(()), // scenery outside the skeleton: not part of the character
        },
    };
    // Rigid parts: node space → world → joint space at rest → skin space at bind.
    let to_skin = match binding {
        Binding::Skinned { skin } => frames.skin_to_common[skin],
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
    let skin_joints = match binding {
        Binding::Skinned { skin } => joints.of_skin(&skins[skin]),
        Binding::Rigid { .. } => Vec::new(),
    };
    for prim in mesh.primitives() {
        let placed = PlacedPrimitive {
            node,
            mesh: &mesh,
            prim: &prim,
            binding,
            to_skin,
            skin_joints: &skin_joints,
        };
        append_primitive(rig, file, &placed)?;
    }
    Ok(())
}

/// A primitive with where it goes: its node and mesh, how it follows the skeleton, its transform
/// into skin space, and (skinned) the joint index of each of its skin's joints.
struct PlacedPrimitive<'a> {
    node: &'a gltf::Node<'a>,
    mesh: &'a gltf::Mesh<'a>,
    prim: &'a gltf::Primitive<'a>,
    binding: Binding,
    to_skin: DMat4,
    skin_joints: &'a [usize],
}

/// Appends one primitive's vertices (in skin space), normals, UV sets, influences and faces, and
/// its [`Part`].
///
/// Errors: no POSITION or no vertices, attribute counts that differ from POSITION's, malformed
/// triangles, or as [`read_influences`].
fn append_primitive(rig: &mut Rig, file: &GltfFile, placed: &PlacedPrimitive<'_>) -> Result<()> {
    let PlacedPrimitive {
        node,
        mesh,
        prim,
        binding,
        to_skin,
        ..
    } = *placed;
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
    let faces = file.read_triangles(prim, nv, &item)?;
    let base = rig.positions.len() as u32;
    let part_id = rig.parts.len() as u32;
    rig.positions.extend(
        pos.iter()
            .map(|p| to_skin.transform_point3(DVec3::from_array(*p))),
    );
    let normals = match prim.get(&gltf::Semantic::Normals) {
        Some(acc) => {
            let n = file.read_vec::<3>(&acc, &format!("{item} NORMAL"))?;
            check_count(file, &item, "NORMAL", n.len(), nv)?;
            Some(n)
        }
        None => None,
    };
    let normal_m = glam::DMat3::from_mat4(to_skin).inverse().transpose();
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
                check_count(file, &item, &format!("TEXCOORD_{set}"), uv.len(), nv)?;
                rig.uvs[set as usize].extend(uv.iter().map(|t| [t[0] as f32, t[1] as f32]));
                uv_sets += 1;
            }
            None => rig.uvs[set as usize].extend(std::iter::repeat_n([0.0f32; 2], nv)),
        }
    }
    let (joints, weights) = read_influences(rig, file, placed, &item, nv)?;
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
    Ok(())
}

/// Joint indices and weights, 8 slots per vertex (sets 0 and 1).
type Influences = (Vec<[u16; 8]>, Vec<[f32; 8]>);

/// Up to 8 influences per vertex of a primitive with `nv` vertices: JOINTS/WEIGHTS sets 0 and 1
/// mapped to skeleton joints (skinned; sets `rig.influence_sets` to 2 when set 1 is present), or
/// weight 1 on the part's joint (rigid).
///
/// Errors: a skinned primitive lacking JOINTS_0/WEIGHTS_0 (or only one of JOINTS_1/WEIGHTS_1),
/// counts that differ from POSITION's, a negative weight, a used joint index beyond the skin's
/// joints, a vertex whose weights are all zero.
fn read_influences(
    rig: &mut Rig,
    file: &GltfFile,
    placed: &PlacedPrimitive<'_>,
    item: &str,
    nv: usize,
) -> Result<Influences> {
    let prim = placed.prim;
    let skin_joints = placed.skin_joints;
    let mut joints = vec![[0u16; 8]; nv];
    let mut weights = vec![[0f32; 8]; nv];
    match placed.binding {
        Binding::Skinned { skin } => {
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
                            item,
                            format!("is skinned but lacks JOINTS_{set} or WEIGHTS_{set}"),
                        ))
                    }
                };
                let jv = file.read_vec::<4>(&ja, &format!("{item} JOINTS_{set}"))?;
                let wv = file.read_vec::<4>(&wa, &format!("{item} WEIGHTS_{set}"))?;
                check_count(file, item, &format!("JOINTS_{set}"), jv.len(), nv)?;
                check_count(file, item, &format!("WEIGHTS_{set}"), wv.len(), nv)?;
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
    Ok((joints, weights))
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
