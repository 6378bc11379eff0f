//! The glTF/GLB reader, through the two entry points the Python `load_rig` and `load_mesh` use.
//! Every input must give `Ok` or a `CvpError`; a panic, an abort or an absurd allocation is a
//! crash (one allocation over `cvp_fuzz::LIMIT`, libFuzzer's `-rss_limit_mb` / `-malloc_limit_mb`).
#![no_main]

use cvp_core::io::{load_gltf_mesh_from_slice, load_rig_from_slice};
use libfuzzer_sys::fuzz_target;

#[global_allocator]
static ALLOC: cvp_fuzz::CappedAlloc = cvp_fuzz::CappedAlloc;

fuzz_target!(|data: &[u8]| {
    // `base = None`: a fuzz input never makes the reader open a file.
    let _ = load_rig_from_slice(data, "<fuzz>", None);
    let _ = load_gltf_mesh_from_slice(data, "<fuzz>", None);
});
