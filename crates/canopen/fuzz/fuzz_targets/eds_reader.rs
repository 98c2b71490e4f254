//! The EDS reader on arbitrary text: errors, never panics.
#![no_main]

use canopen::NodeId;
use canopen::od::eds;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Some(node) = NodeId::new(7) {
        let _ = eds::read(text, node);
    }
});
