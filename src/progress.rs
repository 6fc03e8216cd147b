//! Progress for the person waiting: a bar when stderr is a terminal, and otherwise a line at a
//! fixed interval (done/total, rate, time left), so a Slurm log or `make demo | tee` shows life
//! during a long training run instead of nothing (indicatif hides its bars off a terminal).

use std::io::IsTerminal;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};

/// Seconds between log lines off a terminal; `WAYMARK_PROGRESS_EVERY` changes it (0: every step).
const LOG_EVERY_VAR: &str = "WAYMARK_PROGRESS_EVERY";
const DEFAULT_LOG_EVERY: Duration = Duration::from_secs(30);

/// Progress of one task of `total` units (`unit`: "steps", "episodes").
pub struct Progress {
    bar: Option<ProgressBar>,
    lines: Option<Lines>,
}

/// The off-terminal form: counters and when the last line went out.
struct Lines {
    label: String,
    unit: &'static str,
    total: u64,
    done: AtomicU64,
    /// Where the count stood when this call began (a resumed run), for the rate.
    first: u64,
    started: Instant,
    every: Duration,
    last: Mutex<Instant>,
}

impl Progress {
    /// Progress that shows nothing.
    pub fn hidden() -> Progress {
        Progress { bar: None, lines: None }
    }

    /// A bar on a terminal, interval lines elsewhere; nothing at all unless `show`.
    pub fn new(label: impl Into<String>, unit: &'static str, total: u64, show: bool) -> Progress {
        let label = label.into();
        if !show {
            return Progress::hidden();
        }
        if std::io::stderr().is_terminal() {
            let bar = ProgressBar::new(total);
            let template = format!("{{msg}} [{{bar:30}}] {{pos}}/{{len}} {unit}, {{per_sec}}, eta {{eta}}");
            bar.set_style(ProgressStyle::with_template(&template).expect("a valid template").progress_chars("=> "));
            bar.set_message(label);
            return Progress { bar: Some(bar), lines: None };
        }
        let every = std::env::var(LOG_EVERY_VAR).ok().and_then(|s| s.parse::<f64>().ok()).filter(|s| s.is_finite() && *s >= 0.0);
        let every = every.map_or(DEFAULT_LOG_EVERY, Duration::from_secs_f64);
        let now = Instant::now();
        let lines = Lines { label, unit, total, done: AtomicU64::new(0), first: 0, started: now, every, last: Mutex::new(now) };
        Progress { bar: None, lines: Some(lines) }
    }

    /// Starts the count at `done` (a resumed run).
    pub fn start_at(&mut self, done: u64) {
        if let Some(bar) = &self.bar {
            bar.set_position(done);
        }
        if let Some(lines) = &mut self.lines {
            lines.done.store(done, Ordering::Relaxed);
            lines.first = done;
        }
    }

    /// `n` more units done (from any thread).
    pub fn inc(&self, n: u64) {
        if let Some(bar) = &self.bar {
            bar.inc(n);
        }
        if let Some(lines) = &self.lines {
            let done = lines.done.fetch_add(n, Ordering::Relaxed) + n;
            let mut last = lines.last.lock().expect("progress lock");
            if last.elapsed() >= lines.every || done == lines.total {
                *last = Instant::now();
                drop(last);
                eprintln!("{}", lines.line(done));
            }
        }
    }

    /// A line of its own, above the bar on a terminal.
    pub fn println(&self, line: &str) {
        match &self.bar {
            Some(bar) => bar.println(line),
            None if self.lines.is_some() => eprintln!("{line}"),
            None => {}
        }
    }

    pub fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

impl Lines {
    /// `training hiql: 12000/50000 steps (24%), 61 steps/s, 10 min 23 s left`.
    fn line(&self, done: u64) -> String {
        let seconds = self.started.elapsed().as_secs_f64();
        let rate = (done - self.first.min(done)) as f64 / seconds.max(1e-9);
        let percent = (100 * done).checked_div(self.total).unwrap_or(100);
        let left = if rate > 0.0 { self.total.saturating_sub(done) as f64 / rate } else { f64::INFINITY };
        let left = if left.is_finite() { format!("{} left", minutes_and_seconds(left)) } else { "time left unknown".into() };
        format!("{}: {done}/{} {} ({percent}%), {rate:.0} {}/s, {left}", self.label, self.total, self.unit, self.unit)
    }
}

/// `seconds` as `10 min 23 s` (whole seconds), as the progress lines and `bench status` say
/// how long is left.
pub fn minutes_and_seconds(seconds: f64) -> String {
    let whole = seconds as u64;
    format!("{} min {} s", whole / 60, whole % 60)
}
