//! Reruns of real-wire tests on a proven host stall, and tests skipped on purpose, are said
//! loudly and listed for CI: `#[path = "common/rerun.rs"] mod rerun;`.
//! `scripts/test.sh` sets `HRC_RERUN_LOG` and `HRC_SKIP_LOG`, prints every line of both in its
//! closing summary, fails above its stated rerun count and counts each skip as skipped, not
//! passed.

#![allow(dead_code)] // each test binary uses its own subset

/// Appends `test<TAB>why` to the file named by `$var` (when set).
fn log(var: &str, test: &str, why: &str) {
    if let Ok(path) = std::env::var(var) {
        use std::io::Write as _;
        if let Ok(mut f) = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
        {
            let _ = writeln!(f, "{test}\t{}", why.replace(['\n', '\t'], " "));
        }
    }
}

/// Prints `HOST STALL: why` and appends `test<TAB>why` to `$HRC_RERUN_LOG` (when set).
pub fn host_stall(test: &str, why: &str) {
    println!("HOST STALL: {why}");
    log("HRC_RERUN_LOG", test, why);
}

/// Prints `skipped: why` and appends `test<TAB>why` to `$HRC_SKIP_LOG` (when set), the test
/// being the current libtest thread's name: the test then returns, and CI counts it skipped.
pub fn skipped(why: &str) {
    println!("skipped: {why}");
    let thread = std::thread::current();
    log("HRC_SKIP_LOG", thread.name().unwrap_or("?"), why);
}
