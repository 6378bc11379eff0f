//! Loading the real test models: counts must match `tests/data/README.md`.
//!
//! The models are in the repository (`tests/data`); `CVP_TEST_DATA` points at another folder with
//! the same `sources/` (the Python tests read the same variable).

mod common;

use common::data_dir;
use cvp_core::io::load_rig;
use cvp_core::mesh::TriMesh;
use cvp_core::mesh::{MainComponent, PreparedSurface, DEFAULT_WELD_TOLERANCE};

/// (file, raw vertices, welded, faces, parts, joints, clips)
const SOURCES: &[(&str, usize, usize, usize, usize, usize, usize)] = &[
    ("CesiumMan.glb", 3273, 2338, 4672, 1, 19, 1),
    ("Fox.glb", 1728, 290, 576, 1, 24, 3),
    ("Quaternius_KnightCharacter.glb", 2058, 480, 956, 1, 31, 12),
    ("Quaternius_Husky.glb", 3900, 962, 1920, 1, 49, 12),
    (
        "GDQuest_mannequiny-0.3.0.glb",
        10366,
        7136,
        13932,
        59,
        45,
        10,
    ),
    // The README's 1820 welded / 63 parts are counted on the scene's default pose; in the bind
    // pose (what the rig uses, rigid parts placed by their joint's IBM) two rigid parts touch
    // differently: 1816 / 62. tests/test_load.py checks the default-pose count independently.
    ("RobotExpressive.glb", 7214, 1816, 3237, 62, 43, 14),
];

#[test]
fn sources_match_the_data_readme() {
    let dir = data_dir();
    for &(file, raw, welded, faces, parts, joints, clips) in SOURCES {
        let rig = load_rig(&dir.join("sources").join(file)).unwrap();
        let mesh = TriMesh::new(file, rig.positions.clone(), rig.faces.clone()).unwrap();
        let s = PreparedSurface::new(&mesh, DEFAULT_WELD_TOLERANCE, MainComponent::LargestArea)
            .unwrap();
        let got = (
            rig.positions.len(),
            s.weld.welded_count(),
            rig.faces.len(),
            s.topology.components.len(),
            rig.skeleton.len(),
            rig.clips.len(),
        );
        println!(
            "{file}: {got:?} main genus {:?} closed {} loops {} nm-e {} nm-v {} misor {} degen {} dup {}",
            s.main_info().genus,
            s.main_info().closed,
            s.topology.boundary_loops.len(),
            s.topology.non_manifold_edges.len(),
            s.topology.non_manifold_vertices.len(),
            s.topology.misoriented_edges.len(),
            s.degenerate_faces.len(),
            s.duplicate_faces.len()
        );
        assert_eq!(got, (raw, welded, faces, parts, joints, clips), "{file}");
        if parts == 1 {
            assert!(
                s.main_info().closed && s.main_info().genus == Some(0),
                "{file}: single part must be a closed sphere"
            );
        }
    }
}

/// The from-bytes entry points (what the fuzz targets call) read the same as the path ones.
#[test]
fn from_slice_loaders_match_the_path_loaders() {
    use cvp_core::io::text_mesh::{load_obj, load_obj_from_slice};
    use cvp_core::io::{load_gltf_mesh, load_gltf_mesh_from_slice, load_rig_from_slice};
    let dir = data_dir();
    for file in ["Fox.glb", "RobotExpressive.glb"] {
        let path = dir.join("sources").join(file);
        let bytes = std::fs::read(&path).unwrap();
        let shown = path.display().to_string();
        assert_eq!(
            load_rig_from_slice(&bytes, &shown, None).unwrap(),
            load_rig(&path).unwrap(),
            "{file}"
        );
        assert_eq!(
            load_gltf_mesh_from_slice(&bytes, &shown, None).unwrap(),
            load_gltf_mesh(&path).unwrap(),
            "{file}"
        );
    }
    let path = dir.join("targets").join("spot_low_resolution.obj");
    let bytes = std::fs::read(&path).unwrap();
    assert_eq!(
        load_obj_from_slice(&bytes, &path.display().to_string()).unwrap(),
        load_obj(&path).unwrap()
    );
}
