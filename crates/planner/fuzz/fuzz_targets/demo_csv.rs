//! The demonstration CSV parser on arbitrary bytes, streamed as from a file, against a 2-D
//! and a 3-D space: errors, never panics.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use planner::{Demonstration, Space};

fuzz_target!(|data: &[u8]| {
    let file = Path::new("demo.csv");
    for columns in [&["x", "y"][..], &["x", "y", "z"][..]] {
        let names: Vec<String> = columns.iter().map(|c| c.to_string()).collect();
        let n = names.len();
        let Ok(space) = Space::new(&names, &vec![0.0; n], &vec![1.0; n], &[0.05]) else {
            return;
        };
        let _ = Demonstration::parse_reader(data, file, &space);
    }
});
