//! The motion page in a real browser, headless Chromium: the page loads without a console
//! error, the robot is drawn, and it moves between two instants set through the page's hook
//! (`#t=...` in the URL calls `window.hddpViewer.setTime`).
//!
//! Needs Chromium, hence ignored by a plain `cargo test`; `scripts/test` installs Debian's
//! package where it can and runs it: `cargo test --test viewer_browser -- --ignored`.
//! `scripts/chromium` holds the browser's flags (HDDP_CHROMIUM names another binary).

#[path = "common/cli.rs"]
mod cli;

use cli::{hddp, s, scratch, success, text};
use std::path::Path;
use std::process::Command;

/// Runs `scripts/chromium` with `args`; returns its stdout.
fn chromium(args: &[&str]) -> String {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/chromium");
    let out = Command::new(&script).args(args).output().expect("run scripts/chromium");
    assert!(out.status.success(), "scripts/chromium {args:?} failed:\n{}", text(&out.stderr));
    text(&out.stdout)
}

/// An RGB screenshot: width, height, pixels.
struct Shot {
    width: usize,
    height: usize,
    rgb: Vec<[u8; 3]>,
}

fn screenshot(url: &str, file: &Path) -> Shot {
    chromium(&["--window-size=1200,800", &format!("--screenshot={}", s(file)), url]);
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(file).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    let channels = info.color_type.samples();
    assert!(channels >= 3, "an RGB(A) screenshot, got {:?}", info.color_type);
    let rgb = buf[..info.buffer_size()].chunks(channels).map(|p| [p[0], p[1], p[2]]).collect();
    Shot { width: info.width as usize, height: info.height as usize, rgb }
}

/// The pixels of the 3D view (the page's left part, below the header, above the time bar).
fn view_pixels(shot: &Shot) -> impl Iterator<Item = (usize, [u8; 3])> + '_ {
    let (x1, y0, y1) = (shot.width - 400, 50, shot.height - 50);
    (y0..y1).flat_map(move |y| (0..x1).map(move |x| (y * shot.width + x, shot.rgb[y * shot.width + x])))
}

/// The attributes the page sets on `<html>`.
fn page_state(url: &str) -> String {
    let dom = chromium(&["--dump-dom", url]);
    dom.lines().find(|l| l.starts_with("<html")).unwrap_or_else(|| panic!("no <html> in:\n{dom}")).to_string()
}

#[test]
#[ignore = "needs Chromium; scripts/test installs it and runs this test"]
fn the_robot_is_drawn_and_moves_without_console_errors() {
    let dir = scratch("viewer_browser", "test2");
    let problem = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/test2.toml");
    let page = dir.join("test2.html");
    success(&hddp(&["solve", s(&problem), "--max-iterations", "20", "--html", s(&page)]), "hddp solve --html");
    let url = |t: &str| format!("file://{}#t={t}", s(&page));

    for (t, step) in [("0", 0), ("end", 50)] {
        let state = page_state(&url(t));
        assert!(state.contains(r#"data-viewer="ready""#), "the viewer ran to its end at t={t}: {state}");
        assert!(state.contains(r#"data-errors="0""#), "no error at t={t}: {state}");
        assert!(state.contains(&format!(r#"data-step="{step}""#)), "t={t} shows step {step}: {state}");
    }

    let start = screenshot(&url("0"), &dir.join("start.png"));
    let end = screenshot(&url("end"), &dir.join("end.png"));
    // The background, floor grid and translucent targets are light; the robot's links and
    // joints are dark.
    let dark = |p: &[u8; 3]| p.iter().all(|&c| c < 110);
    for (name, shot) in [("start", &start), ("end", &end)] {
        let robot = view_pixels(shot).filter(|(_, p)| dark(p)).count();
        eprintln!("{name}: {robot} dark pixels in the view");
        assert!(robot > 2000, "{name}: the robot covers {robot} pixels of the view; expected a drawn robot");
    }
    let moved = view_pixels(&start)
        .filter(|&(i, p)| {
            let q = end.rgb[i];
            (0..3).map(|c| (p[c] as i32 - q[c] as i32).abs()).sum::<i32>() > 90
        })
        .count();
    eprintln!("{moved} pixels changed");
    assert!(moved > 1000, "only {moved} pixels of the view changed between the first and the last step");
}
