//! Build stage of the toolchain: finds every `generated/<robot>/manifest.json`, checks that the
//! manifest matches its sources and this crate's codegen format, compiles the C with `cc`
//! (optimised even in debug builds), and writes the Rust side (FFI declarations, dimensions
//! and a registry of robots) to `$OUT_DIR/generated_robots.rs`.

use serde::Deserialize;
use sha2::{Digest, Sha256};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The generated-code format this crate understands (`CODEGEN_VERSION` of the codegen stage).
const CODEGEN_FORMAT: &str = "1";

#[derive(Deserialize)]
struct Manifest {
    format: String,
    name: String,
    nq: usize,
    nv: usize,
    nx: usize,
    nu: usize,
    dt: f64,
    joints: Vec<String>,
    frames: Vec<FrameEntry>,
    functions: Vec<Function>,
    files: Vec<FileEntry>,
    made_by: String,
}

#[derive(Deserialize)]
struct FrameEntry {
    name: String,
    position: String,
    reach: String,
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

fn load(dir: &Path) -> Manifest {
    let path = dir.join("manifest.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| fail(format!("{}: {e}", path.display())));
    let manifest: Manifest =
        serde_json::from_str(&text).unwrap_or_else(|e| fail(format!("{}: not a valid manifest: {e}", path.display())));
    let regenerate = format!("regenerate it with `{}`", manifest.made_by);
    if manifest.format != CODEGEN_FORMAT {
        fail(format!(
            "{}: generated with codegen format {} but this hddp needs format {CODEGEN_FORMAT}; {regenerate}",
            path.display(),
            manifest.format
        ));
    }
    let folder = dir.file_name().and_then(|n| n.to_str()).unwrap_or_default();
    if manifest.name != folder || !is_identifier(&manifest.name) {
        fail(format!("{}: robot name '{}' must be a C identifier equal to its folder name '{folder}'", path.display(), manifest.name));
    }
    if manifest.nx != 2 * manifest.nv || manifest.nu != manifest.nv || manifest.nq != manifest.nv || manifest.joints.len() != manifest.nv {
        fail(format!("{}: inconsistent dimensions (nq {}, nv {}, nx {}, nu {}, {} joints); {regenerate}", path.display(), manifest.nq, manifest.nv, manifest.nx, manifest.nu, manifest.joints.len()));
    }
    for file in &manifest.files {
        let p = dir.join(&file.path);
        let bytes = std::fs::read(&p).unwrap_or_else(|e| fail(format!("{}: {e}; {regenerate}", p.display())));
        if sha256_hex(&bytes) != file.sha256 {
            fail(format!("{} does not match its manifest (edited, or left by an interrupted run); {regenerate}", p.display()));
        }
    }
    for f in &manifest.functions {
        let source = dir.join(&f.file);
        if !manifest.files.iter().any(|e| e.path == f.file) || !source.extension().is_some_and(|e| e == "c") {
            fail(format!("{}: function {} is in '{}', which is not a listed C source; {regenerate}", path.display(), f.symbol, f.file));
        }
        let text = std::fs::read_to_string(&source).unwrap_or_default();
        let definition = format!("int {}(const casadi_real** arg", f.symbol);
        if !is_identifier(&f.symbol) || !text.contains(&definition) {
            fail(format!("{}: the manifest names function {} but {} does not define it; {regenerate}", path.display(), f.symbol, source.display()));
        }
    }
    for frame in &manifest.frames {
        for symbol in [&frame.position, &frame.reach] {
            if !manifest.functions.iter().any(|f| &f.symbol == symbol) {
                fail(format!("{}: frame '{}' refers to unknown function {symbol}", path.display(), frame.name));
            }
        }
    }
    manifest
}

fn is_identifier(s: &str) -> bool {
    let mut chars = s.chars();
    chars.next().is_some_and(|c| c.is_ascii_alphabetic() || c == '_') && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

fn rust_str(s: &str) -> String {
    format!("{s:?}")
}

fn shapes(list: &[Shape]) -> String {
    let items: Vec<String> =
        list.iter().map(|s| format!("Shape {{ name: {}, rows: {}, cols: {} }}", rust_str(&s.name), s.rows, s.cols)).collect();
    format!("&[{}]", items.join(", "))
}

fn function_spec(m: &Manifest, symbol: &str) -> String {
    let f = m.functions.iter().find(|f| f.symbol == symbol).unwrap_or_else(|| fail(format!("generated/{}: no function {symbol}; regenerate it with `{}`", m.name, m.made_by)));
    format!(
        "FunctionSpec {{ symbol: {}, eval: {sym}, work: {sym}_work, sparsity_in: {sym}_sparsity_in, sparsity_out: {sym}_sparsity_out, inputs: {}, outputs: {} }}",
        rust_str(symbol),
        shapes(&f.inputs),
        shapes(&f.outputs),
        sym = symbol
    )
}

fn main() {
    let root = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR"));
    let generated = root.join("generated");
    println!("cargo::rerun-if-changed={}", generated.display());
    let mut dirs: Vec<PathBuf> = match std::fs::read_dir(&generated) {
        Ok(entries) => entries.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.join("manifest.json").is_file()).collect(),
        Err(_) => Vec::new(),
    };
    dirs.sort();
    let manifests: Vec<Manifest> = dirs.iter().map(|d| load(d)).collect();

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
            let _ = writeln!(out, "    fn {}(arg: *const *const f64, res: *const *mut f64, iw: *mut i64, w: *mut f64, mem: i32) -> i32;", f.symbol);
            let _ = writeln!(out, "    fn {}_work(sz_arg: *mut i64, sz_res: *mut i64, sz_iw: *mut i64, sz_w: *mut i64) -> i32;", f.symbol);
            let _ = writeln!(out, "    fn {}_sparsity_in(i: i64) -> *const i64;", f.symbol);
            let _ = writeln!(out, "    fn {}_sparsity_out(i: i64) -> *const i64;", f.symbol);
        }
        out.push_str("}\n\n");
        let frames: Vec<String> = m
            .frames
            .iter()
            .map(|f| format!("FrameSpec {{ name: {}, position: {}, reach: {} }}", rust_str(&f.name), function_spec(m, &f.position), function_spec(m, &f.reach)))
            .collect();
        let joints: Vec<String> = m.joints.iter().map(|j| rust_str(j)).collect();
        let dir_str = dir.display().to_string();
        registry.push(format!(
            "RobotSpec {{\n    name: {name},\n    nv: {nv},\n    dt: {dt:?},\n    joints: &[{joints}],\n    frames: &[{frames}],\n    step: {step},\n    derivatives: {deriv},\n    gravity: {grav},\n    model_urdf: include_str!({urdf}),\n    manifest: include_str!({manifest}),\n}}",
            name = rust_str(&m.name),
            nv = m.nv,
            dt = m.dt,
            joints = joints.join(", "),
            frames = frames.join(", "),
            step = function_spec(m, &format!("{}_step", m.name)),
            deriv = function_spec(m, &format!("{}_step_derivatives", m.name)),
            grav = function_spec(m, &format!("{}_gravity", m.name)),
            urdf = rust_str(&format!("{dir_str}/model.urdf")),
            manifest = rust_str(&format!("{dir_str}/manifest.json")),
        ));
    }
    let _ = writeln!(out, "/// Every robot of `generated/`, by name order.\npub static ROBOTS: &[RobotSpec] = &[\n{}\n];", registry.join(",\n"));
    let out_dir = PathBuf::from(std::env::var("OUT_DIR").expect("cargo sets OUT_DIR"));
    std::fs::write(out_dir.join("generated_robots.rs"), out).unwrap_or_else(|e| fail(format!("cannot write OUT_DIR: {e}")));

    if !sources.is_empty() {
        cc::Build::new()
            .files(&sources)
            .opt_level(3)
            .debug(false)
            .warnings(false)
            .compile("hddp_generated");
    }
}
