//! Renders every SVG figure of a run directory to PNG beside it, to look at the figures as a
//! reader's viewer would draw them:
//! `cargo run -p integration-tests --example svg_to_png -- <run-dir> [<dir>...]`.

use resvg::{tiny_skia, usvg};
use std::path::Path;

fn render(svg: &Path, opt: &usvg::Options) -> Result<(), String> {
    let text = std::fs::read_to_string(svg).map_err(|e| format!("{}: {e}", svg.display()))?;
    let tree = usvg::Tree::from_str(&text, opt).map_err(|e| format!("{}: {e}", svg.display()))?;
    let size = tree.size().to_int_size();
    let mut pixmap = tiny_skia::Pixmap::new(size.width(), size.height())
        .ok_or_else(|| format!("{}: empty image", svg.display()))?;
    pixmap.fill(tiny_skia::Color::WHITE);
    resvg::render(&tree, tiny_skia::Transform::default(), &mut pixmap.as_mut());
    let png = svg.with_extension("png");
    pixmap
        .save_png(&png)
        .map_err(|e| format!("{}: {e}", png.display()))?;
    println!("{}", png.display());
    Ok(())
}

fn main() -> std::process::ExitCode {
    let dirs: Vec<String> = std::env::args().skip(1).collect();
    if dirs.is_empty() {
        eprintln!("usage: svg_to_png <run-dir> [<dir>...]");
        return std::process::ExitCode::from(2);
    }
    let mut opt = usvg::Options::default();
    opt.fontdb_mut().load_system_fonts();
    opt.fontdb_mut().set_sans_serif_family("DejaVu Sans");
    let mut failed = false;
    for dir in &dirs {
        let entries = match std::fs::read_dir(dir) {
            Ok(e) => e,
            Err(e) => {
                eprintln!("{dir}: {e}");
                failed = true;
                continue;
            }
        };
        let mut svgs: Vec<_> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "svg"))
            .collect();
        svgs.sort();
        for svg in svgs {
            if let Err(e) = render(&svg, &opt) {
                eprintln!("{e}");
                failed = true;
            }
        }
    }
    if failed {
        std::process::ExitCode::FAILURE
    } else {
        std::process::ExitCode::SUCCESS
    }
}
