//! Toolchain faults caught by `build.rs`: in one copy of the project, each fault is applied in
//! turn (and undone), `cargo check` runs the build script, and the build must fail with the
//! one `cargo::error=` line that names the file, what is wrong and the command that fixes it.
//! Only the first check (a leftover of an interrupted codegen run, which must *not* fail the
//! build) compiles the C; the faults stop the build script before that, in well under a second.
//!
//! The copy shares this crate's target directory (dependencies are built once) under a profile
//! setting of its own, so that its artifacts never replace the main crate's (see
//! `codegen/tests/test_new_robot.py`). `HDDP_ROBUSTNESS_BUILD_RS=<file>` replaces the copy's
//! `build.rs`, to show that the test fails without the checks (with the `build.rs` of an earlier
//! commit, say); that build gets yet another profile setting, so that its build script never
//! stands in for the real one in later copies (`test_new_robot.py` keeps file times).

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Tracked files and untracked ones git does not ignore (work in progress included).
fn project_files() -> Option<Vec<String>> {
    let out = Command::new("git")
        .args(["ls-files", "-z", "--cached", "--others", "--exclude-standard"])
        .current_dir(root())
        .output()
        .ok()?;
    if !out.status.success() {
        return None;
    }
    let list = String::from_utf8(out.stdout).ok()?;
    Some(list.split('\0').filter(|p| !p.is_empty() && root().join(p).is_file()).map(str::to_string).collect())
}

/// The target directory of this test binary (`<target>/debug/deps/robustness_build-*`).
fn target_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    exe.ancestors().nth(3).map(Path::to_path_buf).unwrap_or_else(|| root().join("target"))
}

struct Copy {
    dir: PathBuf,
}

impl Drop for Copy {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

impl Copy {
    fn new(files: &[String]) -> Copy {
        let dir = std::env::temp_dir().join(format!("hddp-robustness-build-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        for rel in files {
            let to = dir.join(rel);
            std::fs::create_dir_all(to.parent().unwrap()).unwrap();
            std::fs::copy(root().join(rel), &to).unwrap();
        }
        if let Ok(alt) = std::env::var("HDDP_ROBUSTNESS_BUILD_RS") {
            std::fs::copy(alt, dir.join("build.rs")).unwrap();
        }
        Copy { dir }
    }

    fn path(&self, rel: &str) -> PathBuf {
        self.dir.join(rel)
    }

    fn read(&self, rel: &str) -> String {
        std::fs::read_to_string(self.path(rel)).unwrap()
    }

    fn write(&self, rel: &str, text: &str) {
        std::fs::write(self.path(rel), text).unwrap();
    }

    /// `cargo check` in the copy: success, and stdout + stderr.
    fn check(&self) -> (bool, String) {
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".to_string());
        let units = if std::env::var_os("HDDP_ROBUSTNESS_BUILD_RS").is_some() { 254 } else { 255 };
        let separate = format!("profile.dev.package.hddp.codegen-units={units}");
        let out = Command::new(cargo)
            .args(["check", "--locked", "--offline", "--lib", "--config", &separate])
            .current_dir(&self.dir)
            .env("CARGO_TARGET_DIR", target_dir())
            // The copy's C is compiled once, portable only (its AVX2 twin checks nothing here).
            .env("HDDP_PORTABLE_ONLY", "1")
            .env_remove("CARGO_MANIFEST_DIR")
            .output()
            .expect("run cargo");
        let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
        (out.status.success(), text)
    }
}

/// Applies `fault` to the copy, checks that the build fails with `expected` (every part, in
/// order, on one `error:` line), then restores the files it named.
fn fails_with(copy: &Copy, what: &str, restore: &[&str], fault: impl FnOnce(&Copy), expected: &[&str]) {
    let saved: Vec<(String, Option<Vec<u8>>)> =
        restore.iter().map(|r| (r.to_string(), std::fs::read(copy.path(r)).ok())).collect();
    fault(copy);
    let start = std::time::Instant::now();
    let (ok, out) = copy.check();
    eprintln!("{what}: build {} in {:.1} s", if ok { "passed" } else { "failed" }, start.elapsed().as_secs_f64());
    for (rel, bytes) in saved {
        match bytes {
            Some(b) => std::fs::write(copy.path(&rel), b).unwrap(),
            None => {
                let _ = std::fs::remove_file(copy.path(&rel));
            }
        }
    }
    assert!(!ok, "{what}: the build passed despite the fault:\n{out}");
    assert!(out.contains("cargo::error="), "{what}: no cargo::error line:\n{out}");
    let line =
        out.lines().find(|l| l.starts_with("error: ") && expected.iter().all(|e| l.contains(e))).unwrap_or_else(|| {
            panic!("{what}: no error line with {expected:?} in:\n{out}");
        });
    let mut rest = line;
    for e in expected {
        let at = rest.find(e).unwrap_or_else(|| panic!("{what}: {expected:?} out of order in: {line}"));
        rest = &rest[at + e.len()..];
    }
}

fn edit_json(copy: &Copy, rel: &str, f: impl FnOnce(&mut serde_json::Value)) {
    let mut v: serde_json::Value = serde_json::from_str(&copy.read(rel)).unwrap();
    f(&mut v);
    copy.write(rel, &serde_json::to_string_pretty(&v).unwrap());
}

const MANIFEST: &str = "generated/coman/manifest.json";
const REGENERATE: &str = "regenerate it with `scripts/codegen generate coman`";

#[test]
fn build_rs_refuses_every_fault_of_the_generated_code_with_the_fix() {
    let Some(files) = project_files() else {
        eprintln!("skipped: not a git checkout (the project is copied from git's file list)");
        return;
    };
    let copy = Copy::new(&files);
    assert!(copy.path(MANIFEST).is_file(), "generated/coman is part of the project");

    // A staging folder left by a killed codegen run is skipped with a warning: the build passes.
    // (The only full build script run of this test: it compiles the C.)
    let staging = "generated/.coman.new.k1ll3d";
    std::fs::create_dir_all(copy.path(staging)).unwrap();
    copy.write(&format!("{staging}/manifest.json"), "{ half a manif");
    let start = std::time::Instant::now();
    let (ok, out) = copy.check();
    eprintln!(
        "leftover staging folder: build {} in {:.1} s",
        if ok { "passed" } else { "failed" },
        start.elapsed().as_secs_f64()
    );
    assert!(ok, "a leftover staging folder must not fail the build:\n{out}");
    assert!(
        out.contains(&format!(
            "{}: left by an interrupted codegen run and ignored; delete it",
            copy.path(staging).display()
        )),
        "{out}"
    );
    std::fs::remove_dir_all(copy.path(staging)).unwrap();

    let manifest = copy.path(MANIFEST).display().to_string();
    let m = manifest.as_str();

    fails_with(
        &copy,
        "an edited C file",
        &["generated/coman/coman_tasks.c"],
        |c| {
            let text = c.read("generated/coman/coman_tasks.c");
            c.write("generated/coman/coman_tasks.c", &format!("{text}/* edited */\n"));
        },
        &[
            "generated/coman/coman_tasks.c does not match its manifest (edited, or left by an interrupted run)",
            REGENERATE,
        ],
    );

    fails_with(
        &copy,
        "a missing generated file",
        &["generated/coman/coman.h"],
        |c| std::fs::remove_file(c.path("generated/coman/coman.h")).unwrap(),
        &["generated/coman/coman.h: ", REGENERATE],
    );

    // The format this tree is at, read from the codegen stage, and the one after it.
    let init = copy.read("codegen/hddp_codegen/__init__.py");
    let format = init
        .lines()
        .find_map(|l| l.strip_prefix("CODEGEN_VERSION = \""))
        .and_then(|v| v.strip_suffix('"'))
        .expect("codegen/hddp_codegen/__init__.py declares CODEGEN_VERSION")
        .to_string();
    let next = (format.parse::<u32>().expect("an integer format") + 1).to_string();
    fails_with(
        &copy,
        "an older codegen format",
        &[MANIFEST],
        |c| edit_json(c, MANIFEST, |v| v["format"] = "0".into()),
        &[m, &format!(": generated with codegen format 0 but this hddp needs format {format}; "), REGENERATE],
    );

    fails_with(
        &copy,
        "a codegen stage newer than the generated code",
        &["codegen/hddp_codegen/__init__.py"],
        |c| {
            let declared = format!("CODEGEN_VERSION = \"{format}\"");
            assert!(init.contains(&declared), "the codegen declares {declared}");
            c.write("codegen/hddp_codegen/__init__.py", &init.replace(&declared, &format!("CODEGEN_VERSION = \"{next}\"")));
        },
        &[
            m,
            &format!(": generated with codegen format {format} but the codegen stage in codegen/ is at format {next}: the generated code is older than its generator; "),
            REGENERATE,
        ],
    );

    fails_with(
        &copy,
        "a hand-edited format",
        &[MANIFEST],
        |c| edit_json(c, MANIFEST, |v| v["versions"]["hddp_codegen"] = "0".into()),
        &[
            m,
            &format!(
                ": \"format\" is {format} but \"versions\".\"hddp_codegen\" is 0: the manifest was edited by hand; "
            ),
            REGENERATE,
        ],
    );

    fails_with(
        &copy,
        "a manifest cut short",
        &[MANIFEST],
        |c| {
            let text = c.read(MANIFEST);
            c.write(MANIFEST, &text[..text.len() / 2]);
        },
        &[m, ": not a valid manifest: EOF while parsing", "regenerate the robot with `scripts/codegen generate coman`"],
    );

    fails_with(
        &copy,
        "a manifest without dt",
        &[MANIFEST],
        |c| {
            edit_json(c, MANIFEST, |v| {
                v.as_object_mut().unwrap().remove("dt");
            })
        },
        &[m, ": not a valid manifest: missing field `dt`"],
    );

    fails_with(
        &copy,
        "inconsistent dimensions",
        &[MANIFEST],
        |c| edit_json(c, MANIFEST, |v| v["nv"] = 12.into()),
        &[m, ": inconsistent dimensions (nq 11, nv 12, nx 22, nu 11, 11 joints); ", REGENERATE],
    );

    fails_with(
        &copy,
        "an armature of the wrong length",
        &[MANIFEST],
        |c| edit_json(c, MANIFEST, |v| v["armature"] = serde_json::json!([0.1, 0.2])),
        &[m, ": armature must be absent or 11 finite values >= 0, got [0.1, 0.2]; ", REGENERATE],
    );

    fails_with(
        &copy,
        "a function the C does not define",
        &[MANIFEST],
        |c| {
            edit_json(c, MANIFEST, |v| {
                let f =
                    v["functions"].as_array_mut().unwrap().iter_mut().find(|f| f["symbol"] == "coman_gravity").unwrap();
                f["symbol"] = "coman_gravty".into();
            })
        },
        &[
            m,
            ": the manifest names function coman_gravty but ",
            "generated/coman/coman_dynamics.c does not define it; ",
            REGENERATE,
        ],
    );

    fails_with(
        &copy,
        "a frame naming an unknown function",
        &[MANIFEST],
        |c| edit_json(c, MANIFEST, |v| v["frames"][0]["jacobian"] = "coman_l_wrist_jacobean".into()),
        &[m, ": frame 'l_wrist' refers to unknown function coman_l_wrist_jacobean; ", REGENERATE],
    );

    fails_with(&copy, "an input URDF changed after generation", &["models/coman.urdf"], |c| {
        let text = c.read("models/coman.urdf");
        c.write("models/coman.urdf", &format!("{text}<!-- edited -->\n"));
    }, &[m, ": models/coman.urdf changed after generated/coman was made from it (the generated code is older than its input); ", REGENERATE]);

    let old = copy.path("generated/.panda.old").display().to_string();
    fails_with(&copy, "a run interrupted between its two renames", &[], |c| std::fs::rename(c.path("generated/panda"), c.path("generated/.panda.old")).unwrap(),
        &[&old, ": generated/panda is missing and its previous version is here: a codegen run was interrupted while replacing it; rename ", " back to generated/panda, or regenerate the robot"]);
    std::fs::rename(copy.path("generated/.panda.old"), copy.path("generated/panda")).unwrap();
}
