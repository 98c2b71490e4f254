//! The task-file parser on arbitrary text: errors, never panics. The files a task names are
//! looked for under a folder that does not exist, so every one of them is a typed error.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let base = Path::new("/nonexistent/planner-fuzz");
    if let Ok(task) = planner::Task::parse(text, &base.join("task.toml"), base) {
        // A task that parses has a goal inside its space, or none.
        if let Some((goal, _)) = task.goal() {
            assert!(task.space.contains(&goal));
        }
    }
});
