//! The report's charts as PNG files (`waymark report --png DIR`), rendered from the same SVG by
//! resvg, a pure-Rust renderer: no browser or system library needed, and text is set in the
//! system's DejaVu Sans, the font the page names first.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use resvg::{tiny_skia, usvg};
use waymark_base::atomic::write_atomic;

use super::charts::Chart;

/// Pixels per SVG unit: twice the page's size, sharp in print and on high-density screens.
const SCALE: f32 = 2.0;

/// Writes each chart as `dir/<chart name>.png`; returns the paths.
pub fn write_pngs(charts: &[Chart], dir: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let fonts = usvg::FontdbResolver::system();
    let resolvers = usvg::Resolvers { font: &fonts, ..usvg::Resolvers::default() };
    let options = usvg::Options { font_family: "DejaVu Sans".to_string(), ..usvg::Options::default() };
    let mut written = Vec::with_capacity(charts.len());
    for chart in charts {
        let tree = usvg::Tree::from_str(&chart.svg, &options, &resolvers).with_context(|| format!("parsing the SVG of chart {}", chart.name))?;
        let size = tree.size().to_int_size().scale_by(SCALE).with_context(|| format!("chart {} has no size", chart.name))?;
        let mut pixmap =
            tiny_skia::Pixmap::new(size.width(), size.height()).with_context(|| format!("chart {} is too large to render", chart.name))?;
        resvg::render(&tree, tiny_skia::Transform::from_scale(SCALE, SCALE), &mut pixmap.as_mut());
        let png = pixmap.encode_png().with_context(|| format!("encoding chart {}", chart.name))?;
        let path = dir.join(format!("{}.png", chart.name));
        write_atomic(&path, &png).with_context(|| format!("writing {}", path.display()))?;
        written.push(path);
    }
    Ok(written)
}
