//! A temp-dir harness for running `cairn`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// A temporary folder with helpers to write files and run `cairn` inside it.
pub struct TestDir {
    dir: tempfile::TempDir,
}

impl TestDir {
    /// A fresh empty folder.
    pub fn new() -> TestDir {
        TestDir { dir: tempfile::tempdir().expect("creating a temp dir") }
    }

    /// The folder's path.
    pub fn path(&self) -> &Path {
        self.dir.path()
    }

    /// Writes a file relative to the folder, creating parents.
    pub fn write(&self, relative: &str, contents: impl AsRef<[u8]>) -> PathBuf {
        let path = self.dir.path().join(relative);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).expect("creating parent folders");
        }
        std::fs::write(&path, contents).expect("writing a test file");
        path
    }

    /// Runs `cairn ARGS` with the folder as working directory.
    pub fn cairn(&self, args: &[&str]) -> Output {
        Command::new(env!("CARGO_BIN_EXE_cairn"))
            .args(args)
            .current_dir(self.dir.path())
            .output()
            .expect("running cairn")
    }

    /// Generates `count` small stones into `stones/` with the CLI.
    pub fn small_stones(&self, count: usize, seed: u64) {
        let out = self.cairn(&[
            "stones",
            "generate",
            "--count",
            &count.to_string(),
            "--seed",
            &seed.to_string(),
            "--min-size",
            "0.05",
            "--max-size",
            "0.12",
            "--out",
            "stones",
            "--quiet",
        ]);
        assert_success(&out);
    }
}

/// Asserts a zero exit status, showing stderr otherwise.
pub fn assert_success(out: &Output) {
    assert!(
        out.status.success(),
        "cairn failed: {}\nstdout:\n{}\nstderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Asserts a failure whose stderr is one `error:` line containing every `needle`, and no panic.
pub fn assert_clean_error(out: &Output, needles: &[&str]) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "expected a failure, got success; stderr:\n{stderr}");
    assert!(!stderr.contains("panicked"), "cairn panicked:\n{stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "expected one error line, got:\n{stderr}");
    assert!(lines[0].starts_with("error: "), "{stderr}");
    for needle in needles {
        assert!(lines[0].contains(needle), "missing {needle:?} in: {}", lines[0]);
    }
}
