//! A test's output directory (captures, figures) under the system temp dir: removed when the
//! test passes, kept and named when it fails (a failed run's capture is what one looks at).
//! Without it every CI run left ≈ 95 MB of scenario captures in /tmp.

use std::path::{Path, PathBuf};

/// `TMP/NAME-PID`, removed on drop unless the thread is panicking.
pub struct OutDir(PathBuf);

impl OutDir {
    /// Creates `TMP/NAME-PID`, emptied first.
    pub fn new(name: &str) -> Self {
        let path = std::env::temp_dir().join(format!("{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&path);
        std::fs::create_dir_all(&path).expect("creating the test's output directory");
        Self(path)
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for OutDir {
    fn drop(&mut self) {
        if std::thread::panicking() {
            eprintln!(
                "the test failed: its output is kept in {}",
                self.0.display()
            );
        } else {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}
