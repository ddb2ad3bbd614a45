//! Helpers of the command-line tests (`#[path = "common/cli.rs"] mod cli;`): run the binary,
//! scratch folders, one-line errors.
#![allow(dead_code)] // each test file uses a part

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Runs the `hddp` binary of this build with `args`.
pub fn hddp(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hddp")).args(args).output().expect("run the hddp binary")
}

/// Bytes as text, lossily.
pub fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// `p` as a `&str` (test paths are UTF-8).
pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// An empty scratch folder `group/name` for one test.
pub fn scratch(group: &str, name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(group).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Asserts a successful run; returns its stdout.
pub fn success(out: &Output, what: &str) -> String {
    assert!(out.status.success(), "{what} failed:\n{}", text(&out.stderr));
    text(&out.stdout)
}

/// The single line an invocation that must fail wrote to stderr.
pub fn error_line(out: &Output) -> String {
    assert!(!out.status.success(), "expected a failure, got stdout {}", text(&out.stdout));
    let err = text(&out.stderr).trim().to_string();
    assert_eq!(err.lines().count(), 1, "one-line error expected, got:\n{err}");
    assert!(err.starts_with("error: ") && !err.contains("panicked"), "{err}");
    err
}

/// The file names in `dir`, sorted.
pub fn listing(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> =
        std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    names.sort();
    names
}
