//! `hddp view SOLUTION.json --out motion.html` (and `hddp solve --html`, `hddp reproduce
//! --plots`): one self-contained HTML page that animates a solution in 3D.
//!
//! The page is `viewer/page.html` with the viewer's own code (`viewer/viewer.js`,
//! `viewer/viewer.css`), three.js (`viewer/vendor/three`, MIT) and the motion's data
//! ([`motion`]) inlined, so it opens offline in any browser. The files are compiled into
//! the binary.

pub mod motion;

use crate::output::write_atomic;
use hddp::{Error, Result};
pub use motion::{Motion, Solved};
use std::path::{Path, PathBuf};

const TEMPLATE: &str = include_str!("../../../../viewer/page.html");
const STYLE: &str = include_str!("../../../../viewer/viewer.css");
const APP: &str = include_str!("../../../../viewer/viewer.js");
const THREE: &str = include_str!("../../../../viewer/vendor/three/three.module.min.js");
const ORBIT_CONTROLS: &str = include_str!("../../../../viewer/vendor/three/OrbitControls.js");
const THREE_LICENSE: &str = include_str!("../../../../viewer/vendor/three/LICENSE");

/// Arguments of `hddp view`.
#[derive(clap::Args)]
pub struct Args {
    /// A solution written by `hddp solve --out`.
    #[arg(value_name = "SOLUTION.json")]
    solution: PathBuf,
    /// The page to write (one self-contained HTML file).
    #[arg(long, value_name = "FILE.html")]
    out: PathBuf,
    /// The page's title (default: the solution file's name).
    #[arg(long)]
    title: Option<String>,
}

/// Reads the solution, writes the page.
pub fn run(args: &Args) -> Result<()> {
    let path = &args.solution;
    let text = std::fs::read_to_string(path).map_err(|source| Error::Io { path: path.clone(), source })?;
    let what = format!("solution {}", path.display());
    // Errors name the file, then the field.
    let in_file = |e: Error| match e {
        Error::Invalid { what: field, message } => Error::invalid(&what, format!("{field}: {message}")),
        other => other,
    };
    let json: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| Error::invalid(&what, format!("not JSON: {e}")))?;
    let title = args.title.clone().unwrap_or_else(|| format!("hddp: {}", path.display()));
    let solved = motion::from_solution_json(&json, title).map_err(in_file)?;
    let motion = Motion::new(&solved).map_err(in_file)?;
    write_atomic(&args.out, page(&motion)?.as_bytes())?;
    println!("wrote {}", args.out.display());
    Ok(())
}

/// Writes the page of `solved` to `out`, atomically.
pub fn write(out: &Path, solved: &Solved) -> Result<()> {
    write_atomic(out, page(&Motion::new(solved)?)?.as_bytes())
}

/// Text safe inside a `<script>` element: `</script` would end it early (JSON and JavaScript
/// both read `<\/` as `</`).
fn script_text(s: &str) -> String {
    s.replace("</", "<\\/")
}

/// Text safe as HTML element content or attribute value.
fn html_text(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

/// The page of `motion`.
pub fn page(motion: &Motion) -> Result<String> {
    let data = serde_json::to_string(motion).map_err(|e| Error::invalid("viewer data", e.to_string()))?;
    let title = motion.title();
    // three.js's licence travels with its code, as a comment at the top of the inlined module.
    let three = format!("/*\n{THREE_LICENSE}*/\n{THREE}");
    let slots = [
        ("{{GENERATOR}}", format!("hddp {} (hddp view)", env!("CARGO_PKG_VERSION"))),
        ("{{TITLE}}", html_text(title)),
        ("{{STYLE}}", STYLE.to_string()),
        ("{{DATA}}", script_text(&data)),
        ("{{THREE}}", script_text(&three)),
        ("{{ORBIT_CONTROLS}}", script_text(ORBIT_CONTROLS)),
        ("{{APP}}", script_text(APP)),
    ];
    // One pass over the template, so a slot's text is never searched for the next slot.
    let mut out = String::with_capacity(TEMPLATE.len() + data.len() + three.len() + ORBIT_CONTROLS.len() + APP.len());
    let mut rest = TEMPLATE;
    while let Some(start) = rest.find("{{") {
        let (name, value) = slots.iter().find(|(name, _)| rest[start..].starts_with(name)).ok_or_else(|| {
            Error::invalid(
                "viewer/page.html",
                format!("unknown slot at {:?}", &rest[start..start + 20.min(rest.len() - start)]),
            )
        })?;
        out.push_str(&rest[..start]);
        out.push_str(value);
        rest = &rest[start + name.len()..];
    }
    out.push_str(rest);
    Ok(out)
}
