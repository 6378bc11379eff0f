//! What the fuzz targets share: an allocator that refuses absurd allocations.
//!
//! libFuzzer's `-malloc_limit_mb` needs a sanitizer's allocator hooks; the stable-toolchain build
//! of `.ci/run` has none, and a `calloc` of gigabytes of zeros does not raise the RSS either. So
//! every target allocates through [`CappedAlloc`]: one allocation over [`LIMIT`] bytes aborts,
//! which libFuzzer reports as a crash. No reader needs that much for a fuzz input (`-max_len` is
//! at most 64 KiB).
//!
//! Standard library only: cvp-core's corpus replay (`rust/cvp-core/tests/fuzz_inputs.rs`)
//! compiles this file into its test with `#[path]`, so both run under the same allocator.

use std::alloc::{GlobalAlloc, Layout, System};

/// The largest single allocation a fuzz input may cause: 256 MiB.
pub const LIMIT: usize = 256 << 20;

/// The system allocator, refusing any allocation over [`LIMIT`] (Rust then aborts with "memory
/// allocation of N bytes failed").
pub struct CappedAlloc;

// SAFETY: forwards to `System` unchanged, or returns null (allocation failure), which the
// `GlobalAlloc` contract allows.
unsafe impl GlobalAlloc for CappedAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if layout.size() > LIMIT {
            return std::ptr::null_mut();
        }
        System.alloc(layout)
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if layout.size() > LIMIT {
            return std::ptr::null_mut();
        }
        System.alloc_zeroed(layout)
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if new_size > LIMIT {
            return std::ptr::null_mut();
        }
        System.realloc(ptr, layout, new_size)
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        System.dealloc(ptr, layout)
    }
}
