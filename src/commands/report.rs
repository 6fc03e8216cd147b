//! `waymark report DIR [--out report.html] [--png DIR]`: the HTML report of a bench directory
//! or a run (`waymark::report`).

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

use waymark::report;
use waymark_base::atomic::write_atomic;
use waymark_registry::Registry;

#[derive(Args, Clone)]
pub struct ReportArgs {
    /// A bench directory (`waymark bench --out`) or a run directory (`waymark train --out`).
    pub dir: PathBuf,
    /// Where to write the page (default: `DIR/report.html`).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Also write each chart as `DIR/<chart>.png`.
    #[arg(long, value_name = "DIR")]
    pub png: Option<PathBuf>,
    /// Print what was written as JSON.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: ReportArgs, registry: &Registry) -> Result<()> {
    let report = report::load(&args.dir, registry)?;
    let out = args.out.unwrap_or_else(|| args.dir.join("report.html"));
    let html = report.to_html();
    write_atomic(&out, html.as_bytes()).with_context(|| format!("writing {}", out.display()))?;
    let charts = report.charts();
    let pngs = match &args.png {
        Some(dir) => report::png::write_pngs(&charts, dir)?,
        None => Vec::new(),
    };
    if args.json {
        let doc =
            serde_json::json!({ "html": out, "charts": charts.iter().map(|c| &c.name).collect::<Vec<_>>(), "png": pngs, "notes": report.notes });
        println!("{}", serde_json::to_string_pretty(&doc)?);
        return Ok(());
    }
    println!("{}: {} charts, {:.0} kB", out.display(), charts.len(), html.len() as f64 / 1e3);
    for note in &report.notes {
        println!("  note: {note}");
    }
    if let Some(dir) = &args.png {
        println!("{}: {} PNG files", dir.display(), pngs.len());
    }
    Ok(())
}
