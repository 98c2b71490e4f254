//! The `.npy` reader on arbitrary bytes (f64 speed maps and bool masks): errors, never
//! panics, and never allocates for more data than the bytes hold.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let name = Path::new("fuzz.npy");
    if let Ok(g) = fmm::npy::parse_npy_with_cell(data, name, &[1.0]) {
        // The length matched the header: the cells are the bytes after it.
        assert!(g.data().len() * 8 <= data.len());
    }
    let _ = fmm::npy::parse_npy_mask(data, name);
});
