//! Transparent huge pages for the commands that solve whole maps (`learn`, `plan`, `solve`).
//!
//! Their maps are tens to hundreds of megabytes, written once each, and on 4 KiB pages most
//! of a fresh process's time in a map goes to page faults: fig10 at 2000 x 2000 took 29 k
//! faults for 85 MB. glibc's malloc advises the kernel to back its large blocks by huge
//! pages when the tunable `glibc.malloc.hugetlb=1` is set, which glibc reads only as a
//! process starts, from `GLIBC_TUNABLES`. So these commands start themselves once more with
//! it set, before any thread or file: `exec` keeps the process id, arguments, working
//! directory and open files. Measured side by side (`tests/bench/learn-fine.sh
//! --baseline-env GLIBC_TUNABLES=glibc.malloc.hugetlb=0`): fig10 at 2000² 0.198 -> 0.142 s,
//! box3d at 200³ with the paper's learner 0.811 -> 0.654 s, the same peak memory.
//!
//! A `GLIBC_TUNABLES` that already names `glibc.malloc.hugetlb` is the user's choice and is
//! kept (`glibc.malloc.hugetlb=0` turns this off); it is also what stops the second start
//! from starting a third. Where the kernel's THP setting is `never`, or glibc is older than
//! 2.35, the tunable changes nothing. The pendant, `sim` and `replay` run control loops and
//! keep the default: a huge page's fault can stall on compaction.
//!
//! A tool that follows one process (`valgrind` without `--trace-children=yes`, `perf stat`
//! is fine) sees only the first start: profile with `GLIBC_TUNABLES=glibc.malloc.hugetlb=0`
//! (or `=1`) set, so that there is one.

use std::ffi::{OsStr, OsString};

/// glibc's tunable: advise huge pages for malloc's large blocks (`madvise(MADV_HUGEPAGE)`).
const TUNABLE: &str = "glibc.malloc.hugetlb";

/// `GLIBC_TUNABLES` with [`TUNABLE`]` = 1` added to `current` (its value in this process,
/// `None` when unset), or `None` when `current` already sets the tunable (to anything).
/// Tunables are `name=value` pairs separated by colons.
pub(crate) fn tunables_with_huge_pages(current: Option<&OsStr>) -> Option<OsString> {
    let Some(current) = current.filter(|c| !c.is_empty()) else {
        return Some(format!("{TUNABLE}=1").into());
    };
    let names = current.to_string_lossy();
    if names
        .split(':')
        .any(|pair| pair.split('=').next() == Some(TUNABLE))
    {
        return None;
    }
    let mut value = current.to_owned();
    value.push(format!(":{TUNABLE}=1"));
    Some(value)
}

/// Replaces this process by the same program with the same arguments and
/// [`tunables_with_huge_pages`] in `GLIBC_TUNABLES`; returns (having changed nothing) when
/// the tunable is already set or the program cannot be started again, and the command then
/// runs on 4 KiB pages as before.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
pub(crate) fn restart_with_huge_pages() {
    use std::os::unix::process::CommandExt as _;

    let Some(value) = tunables_with_huge_pages(std::env::var_os("GLIBC_TUNABLES").as_deref())
    else {
        return;
    };
    // Started through the dynamic loader (`ld-linux-x86-64.so.2 marcha ...`),
    // `/proc/self/exe` is the loader, which would read the arguments as its own.
    let loader = std::env::current_exe().is_ok_and(|exe| {
        exe.file_name()
            .is_some_and(|name| name.to_string_lossy().starts_with("ld-"))
    });
    if loader {
        return;
    }
    let mut args = std::env::args_os();
    let Some(arg0) = args.next() else {
        return;
    };
    // `/proc/self/exe`, not the path in `arg0`: the same file even when `marcha` was found
    // on `PATH`, or has since been replaced by a new build. `exec` returns only on failure.
    let _failed = std::process::Command::new("/proc/self/exe")
        .arg0(arg0)
        .args(args)
        .env("GLIBC_TUNABLES", value)
        .exec();
}

/// Elsewhere glibc's tunable does not exist: nothing to do.
#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
pub(crate) fn restart_with_huge_pages() {}

#[cfg(test)]
mod tests {
    use super::tunables_with_huge_pages;
    use std::ffi::OsStr;

    fn with(current: Option<&str>) -> Option<String> {
        tunables_with_huge_pages(current.map(OsStr::new)).map(|v| v.to_string_lossy().into())
    }

    #[test]
    fn the_tunable_is_added_to_what_the_user_set() {
        assert_eq!(with(None).as_deref(), Some("glibc.malloc.hugetlb=1"));
        assert_eq!(with(Some("")).as_deref(), Some("glibc.malloc.hugetlb=1"));
        assert_eq!(
            with(Some("glibc.malloc.arena_max=2")).as_deref(),
            Some("glibc.malloc.arena_max=2:glibc.malloc.hugetlb=1")
        );
    }

    #[test]
    fn a_tunable_the_user_set_is_kept_and_ends_the_restarts() {
        for set in [
            "glibc.malloc.hugetlb=0",
            "glibc.malloc.hugetlb=1",
            "glibc.malloc.arena_max=2:glibc.malloc.hugetlb=2",
            // The value the first start gives the second.
            &with(Some("glibc.malloc.arena_max=2")).unwrap_or_default(),
        ] {
            assert_eq!(with(Some(set)), None, "{set}");
        }
        // A tunable whose name only contains it is another tunable.
        assert!(with(Some("glibc.malloc.hugetlb_x=1")).is_some());
    }
}
