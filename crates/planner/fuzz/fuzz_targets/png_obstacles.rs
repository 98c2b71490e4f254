//! The occupancy-PNG decoder on arbitrary bytes, under a small pixel budget: errors, never
//! panics, never decodes more pixels than the budget.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use planner::occupancy::OccupancyImage;

const BUDGET: u64 = 1 << 16;

fuzz_target!(|data: &[u8]| {
    if let Ok(image) = OccupancyImage::decode(data.to_vec(), Path::new("fuzz.png"), 128, BUDGET) {
        assert!((image.width * image.height) as u64 <= BUDGET);
        assert_eq!(image.occupied.len(), image.width * image.height);
    }
});
