//! The OBJ and OFF readers (the Python `load_mesh` for `.obj` / `.off`): every input goes through
//! both. Every input must give `Ok` or a `CvpError`, never a panic or an absurd allocation (over
//! `cvp_fuzz::LIMIT`).
#![no_main]

use cvp_core::io::text_mesh::{load_obj_from_slice, load_off_from_slice};
use libfuzzer_sys::fuzz_target;

#[global_allocator]
static ALLOC: cvp_fuzz::CappedAlloc = cvp_fuzz::CappedAlloc;

fuzz_target!(|data: &[u8]| {
    let _ = load_obj_from_slice(data, "<fuzz>");
    let _ = load_off_from_slice(data, "<fuzz>");
});
