//! `waymark report DIR... [--out report.html] [--png DIR]`: the HTML report of bench
//! directories or runs (`waymark::report`), one page for all of them.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;

use waymark::report;
use waymark_base::atomic::write_atomic;
use waymark_registry::Registry;

#[derive(Args, Clone)]
pub struct ReportArgs {
    /// Bench directories (`waymark bench --out`) or run directories (`waymark train --out`),
    /// shown one after the other.
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// Where to write the page (default: `DIR/report.html` for one directory; needed for several).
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
    let out = match (&args.out, args.dirs.as_slice()) {
        (Some(out), _) => out.clone(),
        (None, [dir]) => dir.join("report.html"),
        (None, _) => bail!("a report of several directories needs --out FILE"),
    };
    let reports = args.dirs.iter().map(|dir| report::load(dir, registry)).collect::<Result<Vec<_>>>()?;
    let html = report::page(&reports);
    write_atomic(&out, html.as_bytes()).with_context(|| format!("writing {}", out.display()))?;
    let charts = report::charts(&reports);
    let notes: Vec<&String> = reports.iter().flat_map(|r| &r.notes).collect();
    let pngs = match &args.png {
        Some(dir) => report::png::write_pngs(&charts, dir)?,
        None => Vec::new(),
    };
    if args.json {
        let doc = serde_json::json!({ "html": out, "charts": charts.iter().map(|c| &c.name).collect::<Vec<_>>(), "png": pngs, "notes": notes });
        println!("{}", serde_json::to_string_pretty(&doc)?);
        return Ok(());
    }
    println!("{}: {} charts, {:.0} kB", out.display(), charts.len(), html.len() as f64 / 1e3);
    for note in &notes {
        println!("  note: {note}");
    }
    if let Some(dir) = &args.png {
        println!("{}: {} PNG files", dir.display(), pngs.len());
    }
    Ok(())
}
