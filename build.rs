//! Build stage of the toolchain: finds every `generated/<robot>/manifest.json`, checks that the
//! manifest matches its sources and this crate's codegen format, compiles the C with `cc`
//! (optimised even in debug builds; on x86-64 a second time for AVX2, with the same results bit
//! for bit), and writes the Rust side (FFI declarations, dimensions and a registry of robots) to
//! `$OUT_DIR/generated_robots.rs`.

use serde::Deserialize;
use sha2::{Digest, Sha256};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The generated-code format this crate understands (`CODEGEN_VERSION` of the codegen stage).
const CODEGEN_FORMAT: &str = "3";

#[derive(Deserialize)]
struct Manifest {
    format: String,
    name: String,
    nq: usize,
    nv: usize,
    nx: usize,
    nu: usize,
    dt: f64,
    /// Reflected rotor inertia per joint; absent: none.
    #[serde(default)]
    armature: Vec<f64>,
    joints: Vec<String>,
    frames: Vec<FrameEntry>,
    functions: Vec<Function>,
    files: Vec<FileEntry>,
    made_by: String,
    #[serde(default)]
    input: Option<Input>,
    #[serde(default)]
    versions: Option<Versions>,
}

#[derive(Deserialize)]
struct Input {
    urdf: String,
    sha256: String,
}

#[derive(Deserialize)]
struct Versions {
    hddp_codegen: String,
}

#[derive(Deserialize)]
struct FrameEntry {
    name: String,
    position: String,
    jacobian: String,
}

#[derive(Deserialize)]
struct Function {
    symbol: String,
    file: String,
    inputs: Vec<Shape>,
    outputs: Vec<Shape>,
}

#[derive(Deserialize)]
struct Shape {
    name: String,
    rows: usize,
    cols: usize,
}

#[derive(Deserialize)]
struct FileEntry {
    path: String,
    sha256: String,
}

/// Fails the build with a message that says what is wrong and how to fix it.
fn fail(message: String) -> ! {
    println!("cargo::error={message}");
    std::process::exit(1);
}

fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().fold(String::new(), |mut s, b| {
        let _ = write!(s, "{b:02x}");
        s
    })
}

/// The `CODEGEN_VERSION` of the codegen stage beside this crate (`codegen/hddp_codegen`), if
/// it is there (a crate used from a registry has none).
fn codegen_version(root: &Path) -> Option<String> {
    let init = root.join("codegen").join("hddp_codegen").join("__init__.py");
    let text = std::fs::read_to_string(&init).ok()?;
    println!("cargo::rerun-if-changed={}", init.display());
    let line = text.lines().find(|l| l.trim_start().starts_with("CODEGEN_VERSION"))?;
    let value = line.split_once('=')?.1.trim().trim_matches(|c| c == '"' || c == '\'');
    Some(value.to_string())
}

fn load(root: &Path, dir: &Path, codegen: Option<&str>) -> Manifest {
    let path = dir.join("manifest.json");
    let folder = dir.file_name().and_then(|n| n.to_str()).unwrap_or_default();
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| fail(format!("{}: {e}", path.display())));
    let manifest: Manifest = serde_json::from_str(&text).unwrap_or_else(|e| {
        fail(format!(
            "{}: not a valid manifest: {e}; regenerate the robot with `scripts/codegen generate {folder}` (with the options it was made with)",
            path.display()
        ))
    });
    let regenerate = format!("regenerate it with `{}`", manifest.made_by);
    if manifest.format != CODEGEN_FORMAT {
        fail(format!(
            "{}: generated with codegen format {} but this hddp needs format {CODEGEN_FORMAT}; {regenerate}",
            path.display(),
            manifest.format
        ));
    }
    if let Some(v) = &manifest.versions {
        if v.hddp_codegen != manifest.format {
            fail(format!(
                "{}: \"format\" is {} but \"versions\".\"hddp_codegen\" is {}: the manifest was edited by hand; {regenerate}",
                path.display(),
                manifest.format,
                v.hddp_codegen
            ));
        }
    }
    if let Some(version) = codegen {
        if version != manifest.format {
            fail(format!(
                "{}: generated with codegen format {} but the codegen stage in codegen/ is at format {version}: the generated code is older than its generator; {regenerate}",
                path.display(),
                manifest.format
            ));
        }
    }
    if manifest.name != folder || !is_identifier(&manifest.name) {
        fail(format!(
            "{}: robot name '{}' must be a C identifier equal to its folder name '{folder}'",
            path.display(),
            manifest.name
        ));
    }
    if manifest.nx != 2 * manifest.nv
        || manifest.nu != manifest.nv
        || manifest.nq != manifest.nv
        || manifest.joints.len() != manifest.nv
    {
        fail(format!(
            "{}: inconsistent dimensions (nq {}, nv {}, nx {}, nu {}, {} joints); {regenerate}",
            path.display(),
            manifest.nq,
            manifest.nv,
            manifest.nx,
            manifest.nu,
            manifest.joints.len()
        ));
    }
    if !(manifest.armature.is_empty() || manifest.armature.len() == manifest.nv)
        || manifest.armature.iter().any(|a| !(a.is_finite() && *a >= 0.0))
    {
        fail(format!(
            "{}: armature must be absent or {} finite values >= 0, got {:?}; {regenerate}",
            path.display(),
            manifest.nv,
            manifest.armature
        ));
    }
    for file in &manifest.files {
        let p = dir.join(&file.path);
        let bytes = std::fs::read(&p).unwrap_or_else(|e| fail(format!("{}: {e}; {regenerate}", p.display())));
        if sha256_hex(&bytes) != file.sha256 {
            fail(format!(
                "{} does not match its manifest (edited, or left by an interrupted run); {regenerate}",
                p.display()
            ));
        }
    }
    for f in &manifest.functions {
        let source = dir.join(&f.file);
        if !manifest.files.iter().any(|e| e.path == f.file) || source.extension().is_none_or(|e| e != "c") {
            fail(format!(
                "{}: function {} is in '{}', which is not a listed C source; {regenerate}",
                path.display(),
                f.symbol,
                f.file
            ));
        }
        let text = std::fs::read_to_string(&source).unwrap_or_default();
        let definition = format!("int {}(const casadi_real** arg", f.symbol);
        if !is_identifier(&f.symbol) || !text.contains(&definition) {
            fail(format!(
                "{}: the manifest names function {} but {} does not define it; {regenerate}",
                path.display(),
                f.symbol,
                source.display()
            ));
        }
    }
    for frame in &manifest.frames {
        for symbol in [&frame.position, &frame.jacobian] {
            if !manifest.functions.iter().any(|f| &f.symbol == symbol) {
                fail(format!(
                    "{}: frame '{}' refers to unknown function {symbol}; {regenerate}",
                    path.display(),
                    frame.name
                ));
            }
        }
    }
    // The input URDF, when it is a file of this project, must be the one the code was made from.
    if let Some(input) = &manifest.input {
        let source = Path::new(&input.urdf);
        if !input.urdf.contains(':') && source.is_relative() {
            let source = root.join(source);
            if let Ok(bytes) = std::fs::read(&source) {
                println!("cargo::rerun-if-changed={}", source.display());
                if sha256_hex(&bytes) != input.sha256 {
                    fail(format!(
                        "{}: {} changed after generated/{folder} was made from it (the generated code is older than its input); {regenerate}",
                        path.display(),
                        input.urdf
                    ));
                }
            }
        }
    }
    manifest
}

/// The robot folders of `generated/`. Hidden folders are what an interrupted codegen run can
/// leave behind (`.<name>.new.*` while writing, `.<name>.old` while swapping): they are skipped,
/// and an old folder whose robot is missing (the run stopped between its two renames) fails the
/// build with the command that repairs it.
fn robot_dirs(generated: &Path) -> Vec<PathBuf> {
    let mut dirs = Vec::new();
    let Ok(entries) = std::fs::read_dir(generated) else { return dirs };
    for path in entries.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.is_dir()) {
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or_default().to_string();
        if let Some(hidden) = name.strip_prefix('.') {
            if let Some(robot) = hidden.strip_suffix(".old") {
                if !generated.join(robot).join("manifest.json").is_file() {
                    fail(format!(
                        "{}: generated/{robot} is missing and its previous version is here: a codegen run was interrupted while replacing it; rename {} back to generated/{robot}, or regenerate the robot",
                        path.display(),
                        path.display()
                    ));
                }
            }
            println!("cargo::warning={}: left by an interrupted codegen run and ignored; delete it", path.display());
            continue;
        }
        if path.join("manifest.json").is_file() {
            dirs.push(path);
        }
    }
    dirs.sort();
    dirs
}

fn is_identifier(s: &str) -> bool {
    let mut chars = s.chars();
    chars.next().is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

fn rust_str(s: &str) -> String {
    format!("{s:?}")
}

fn shapes(list: &[Shape]) -> String {
    let items: Vec<String> = list
        .iter()
        .map(|s| format!("Shape {{ name: {}, rows: {}, cols: {} }}", rust_str(&s.name), s.rows, s.cols))
        .collect();
    format!("&[{}]", items.join(", "))
}

fn function_spec(m: &Manifest, symbol: &str, avx2: bool) -> String {
    let f = m.functions.iter().find(|f| f.symbol == symbol).unwrap_or_else(|| {
        fail(format!("generated/{}: no function {symbol}; regenerate it with `{}`", m.name, m.made_by))
    });
    format!(
        "FunctionSpec {{ symbol: {}, eval: {sym}, eval_avx2: {}, work: {sym}_work, sparsity_in: {sym}_sparsity_in, sparsity_out: {sym}_sparsity_out, inputs: {}, outputs: {} }}",
        rust_str(symbol),
        if avx2 { format!("Some({symbol}_avx2)") } else { "None".to_string() },
        shapes(&f.inputs),
        shapes(&f.outputs),
        sym = symbol
    )
}

fn main() {
    let root = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR"));
    let generated = root.join("generated");
    println!("cargo::rerun-if-changed={}", generated.display());
    let dirs = robot_dirs(&generated);
    let codegen = codegen_version(&root);
    let manifests: Vec<Manifest> = dirs.iter().map(|d| load(&root, d, codegen.as_deref())).collect();

    let avx2 = avx2_build();
    let mut out = String::from("// Written by build.rs from generated/*/manifest.json; do not edit.\n\n");
    let mut registry = Vec::new();
    let mut sources = Vec::new();
    for (dir, m) in dirs.iter().zip(&manifests) {
        for file in &m.files {
            let p = dir.join(&file.path);
            println!("cargo::rerun-if-changed={}", p.display());
            if p.extension().is_some_and(|e| e == "c") {
                sources.push(p);
            }
        }
        out.push_str("extern \"C\" {\n");
        for f in &m.functions {
            let _ = writeln!(
                out,
                "    fn {}(arg: *const *const f64, res: *const *mut f64, iw: *mut i64, w: *mut f64, mem: i32) -> i32;",
                f.symbol
            );
            let _ = writeln!(
                out,
                "    fn {}_work(sz_arg: *mut i64, sz_res: *mut i64, sz_iw: *mut i64, sz_w: *mut i64) -> i32;",
                f.symbol
            );
            let _ = writeln!(out, "    fn {}_sparsity_in(i: i64) -> *const i64;", f.symbol);
            let _ = writeln!(out, "    fn {}_sparsity_out(i: i64) -> *const i64;", f.symbol);
            if avx2 {
                let _ = writeln!(
                    out,
                    "    fn {}_avx2(arg: *const *const f64, res: *const *mut f64, iw: *mut i64, w: *mut f64, mem: i32) -> i32;",
                    f.symbol
                );
            }
        }
        out.push_str("}\n\n");
        let frames: Vec<String> = m
            .frames
            .iter()
            .map(|f| {
                format!(
                    "FrameSpec {{ name: {}, position: {}, jacobian: {} }}",
                    rust_str(&f.name),
                    function_spec(m, &f.position, avx2),
                    function_spec(m, &f.jacobian, avx2)
                )
            })
            .collect();
        let joints: Vec<String> = m.joints.iter().map(|j| rust_str(j)).collect();
        let dir_str = dir.display().to_string();
        registry.push(format!(
            "RobotSpec {{\n    name: {name},\n    nv: {nv},\n    dt: {dt:?},\n    armature: &[{armature}],\n    joints: &[{joints}],\n    frames: &[{frames}],\n    step: {step},\n    derivatives: {deriv},\n    curvature: {curv},\n    gravity: {grav},\n    model_urdf: include_str!({urdf}),\n    manifest: include_str!({manifest}),\n}}",
            name = rust_str(&m.name),
            nv = m.nv,
            dt = m.dt,
            armature = m.armature.iter().map(|a| format!("{a:?}")).collect::<Vec<_>>().join(", "),
            joints = joints.join(", "),
            frames = frames.join(", "),
            step = function_spec(m, &format!("{}_step", m.name), avx2),
            deriv = function_spec(m, &format!("{}_step_derivatives", m.name), avx2),
            curv = function_spec(m, &format!("{}_rnea_hessian", m.name), avx2),
            grav = function_spec(m, &format!("{}_gravity", m.name), avx2),
            urdf = rust_str(&format!("{dir_str}/model.urdf")),
            manifest = rust_str(&format!("{dir_str}/manifest.json")),
        ));
    }
    let _ = writeln!(
        out,
        "/// Every robot of `generated/`, by name order.\npub static ROBOTS: &[RobotSpec] = &[\n{}\n];",
        registry.join(",\n")
    );
    let out_dir = PathBuf::from(std::env::var("OUT_DIR").expect("cargo sets OUT_DIR"));
    // Written beside and renamed into place: an interrupted build never leaves half a file.
    let target = out_dir.join("generated_robots.rs");
    let partial = out_dir.join("generated_robots.rs.partial");
    std::fs::write(&partial, out)
        .and_then(|()| std::fs::rename(&partial, &target))
        .unwrap_or_else(|e| fail(format!("cannot write {}: {e}", target.display())));

    if !sources.is_empty() {
        c_build().files(&sources).compile("hddp_generated");
        if avx2 {
            compile_avx2(&sources, &out_dir);
        }
    }
}

/// Whether the generated C is also compiled for AVX2: on x86-64 targets with a GCC-like
/// compiler (the flags below are theirs), unless `HDDP_PORTABLE_ONLY=1` (half the C compile
/// time; the tests' throw-away copies of the crate set it). `src/robots/ffi.rs` picks that
/// build at run time on CPUs that have AVX2.
fn avx2_build() -> bool {
    println!("cargo::rerun-if-env-changed=HDDP_PORTABLE_ONLY");
    !std::env::var("HDDP_PORTABLE_ONLY").is_ok_and(|v| v == "1")
        && std::env::var("CARGO_CFG_TARGET_ARCH").is_ok_and(|a| a == "x86_64")
        && !cc::Build::new().try_get_compiler().is_ok_and(|c| c.is_like_msvc())
}

/// The names a CasADi source exports (`CASADI_SYMBOL_EXPORT <type> <name>(`).
fn exported_names(text: &str) -> Vec<&str> {
    text.lines()
        .filter_map(|line| line.strip_prefix("CASADI_SYMBOL_EXPORT "))
        .filter_map(|rest| rest.split_once('(').map(|(head, _)| head))
        .filter_map(|head| head.rsplit([' ', '*']).next())
        .filter(|name| is_identifier(name))
        .collect()
}

/// Compiles every generated source a second time, for AVX2 and without contracting products
/// and sums into fused multiply-adds (`-ffp-contract=off`), so that each operation rounds as in
/// the portable build and the results are the same bit for bit (`tests/generated_avx2.rs`);
/// the compiler vectorises the straight-line code four doubles wide. Each source is included
/// by a wrapper that suffixes its exported names with `_avx2` and prefixes its internal ones,
/// so that both builds link side by side.
fn compile_avx2(sources: &[PathBuf], out_dir: &Path) {
    let dir = out_dir.join("avx2");
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| fail(format!("cannot create {}: {e}", dir.display())));
    let mut wrappers = Vec::new();
    for source in sources {
        let text = std::fs::read_to_string(source).unwrap_or_else(|e| fail(format!("{}: {e}", source.display())));
        let stem = source.file_stem().and_then(|s| s.to_str()).unwrap_or_default();
        let mut wrapper = format!(
            "/* Written by build.rs: {} for AVX2, exported names suffixed _avx2. */\n#define CASADI_CODEGEN_PREFIX\n#define CODEGEN_PREFIX {stem}_avx2__\n",
            source.display()
        );
        for name in exported_names(&text) {
            let _ = writeln!(wrapper, "#define {name} {name}_avx2");
        }
        let _ = writeln!(wrapper, "#include {}", rust_str(&source.display().to_string()));
        let path = dir.join(format!("{stem}.c"));
        std::fs::write(&path, wrapper).unwrap_or_else(|e| fail(format!("cannot write {}: {e}", path.display())));
        wrappers.push(path);
    }
    c_build().files(&wrappers).flag("-mavx2").flag("-ffp-contract=off").compile("hddp_generated_avx2");
}

/// The compiler settings of both builds of the generated C: optimised even in debug builds,
/// no debug information, no warnings (the code is CasADi's).
fn c_build() -> cc::Build {
    let mut build = cc::Build::new();
    build.opt_level(3).debug(false).warnings(false);
    build
}
