//! A small SVG writer for the report's charts: a canvas of shapes, linear axes with ticks, and a
//! colour per agent. Plain SVG text rather than a plotting crate: the report's charts are a few
//! kinds of simple shapes, each shape must carry the class and data attributes the browser test
//! counts and a `<title>` a reader can hover over, and nothing may need a font or a network at
//! view time.

use std::fmt::Write;

/// The font stack of every label: DejaVu Sans is on Debian (and is what the PNGs are rendered
/// with); browsers elsewhere fall back to their sans-serif.
const FONT: &str = "DejaVu Sans, Helvetica, Arial, sans-serif";

/// Tableau's ten colours: agent `k` of a report gets colour `k % 10` in every chart.
const PALETTE: [&str; 10] = ["#4e79a7", "#f28e2b", "#e15759", "#76b7b2", "#59a14f", "#edc948", "#b07aa1", "#ff9da7", "#9c755f", "#bab0ac"];

pub fn colour(k: usize) -> &'static str {
    PALETTE[k % PALETTE.len()]
}

/// Text escaped for XML content and attribute values.
pub fn esc(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// A number for an SVG coordinate: two decimals are a hundredth of a pixel.
fn num(v: f64) -> String {
    let s = format!("{v:.2}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".to_string() } else { s.to_string() }
}

/// One standalone `<svg>` chart being drawn.
pub struct Canvas {
    width: f64,
    height: f64,
    body: String,
}

impl Canvas {
    pub fn new(width: f64, height: f64) -> Canvas {
        Canvas { width, height, body: String::new() }
    }

    /// Appends raw SVG (an element this module has no helper for).
    pub fn raw(&mut self, svg: &str) {
        self.body.push_str(svg);
        self.body.push('\n');
    }

    /// A `<title>` child: the tooltip a browser shows on hover.
    fn title(title: Option<&str>) -> String {
        title.map(|t| format!("<title>{}</title>", esc(t))).unwrap_or_default()
    }

    /// A rectangle at `[x, y, width, height]`; `attrs` are extra attributes (class, data-*),
    /// already escaped.
    pub fn rect(&mut self, [x, y, w, h]: [f64; 4], fill: &str, attrs: &str, title: Option<&str>) {
        let _ = writeln!(
            self.body,
            r#"<rect x="{}" y="{}" width="{}" height="{}" fill="{fill}" {attrs}>{}</rect>"#,
            num(x),
            num(y),
            num(w.max(0.0)),
            num(h.max(0.0)),
            Self::title(title)
        );
    }

    pub fn line(&mut self, [x1, y1]: [f64; 2], [x2, y2]: [f64; 2], stroke: &str, width: f64, attrs: &str) {
        let _ = writeln!(
            self.body,
            r#"<line x1="{}" y1="{}" x2="{}" y2="{}" stroke="{stroke}" stroke-width="{}" {attrs}/>"#,
            num(x1),
            num(y1),
            num(x2),
            num(y2),
            num(width)
        );
    }

    pub fn circle(&mut self, [x, y]: [f64; 2], r: f64, fill: &str, attrs: &str, title: Option<&str>) {
        let _ =
            writeln!(self.body, r#"<circle cx="{}" cy="{}" r="{}" fill="{fill}" {attrs}>{}</circle>"#, num(x), num(y), num(r), Self::title(title));
    }

    fn points(points: &[[f64; 2]]) -> String {
        points.iter().map(|[x, y]| format!("{},{}", num(*x), num(*y))).collect::<Vec<_>>().join(" ")
    }

    /// An open line through `points`.
    pub fn polyline(&mut self, points: &[[f64; 2]], stroke: &str, width: f64, attrs: &str, title: Option<&str>) {
        let _ = writeln!(
            self.body,
            r#"<polyline points="{}" fill="none" stroke="{stroke}" stroke-width="{}" stroke-linejoin="round" {attrs}>{}</polyline>"#,
            Self::points(points),
            num(width),
            Self::title(title)
        );
    }

    /// A filled shape through `points`.
    pub fn polygon(&mut self, points: &[[f64; 2]], fill: &str, attrs: &str) {
        let _ = writeln!(self.body, r#"<polygon points="{}" fill="{fill}" stroke="none" {attrs}/>"#, Self::points(points));
    }

    /// Text at `xy`; `anchor` is `start`, `middle` or `end`; `rotate` in degrees about `xy`.
    pub fn text(&mut self, [x, y]: [f64; 2], text: &str, size: f64, anchor: &str, rotate: f64, attrs: &str) {
        let transform = if rotate == 0.0 { String::new() } else { format!(r#" transform="rotate({} {} {})""#, num(rotate), num(x), num(y)) };
        let _ = writeln!(
            self.body,
            r#"<text x="{}" y="{}" font-size="{}" text-anchor="{anchor}"{transform} {attrs}>{}</text>"#,
            num(x),
            num(y),
            num(size),
            esc(text)
        );
    }

    /// The finished chart: an `<svg>` element that stands alone (its own namespace, size and
    /// font), with `class` and `data-chart` (the chart's file name) for tests and styles, and
    /// `caption` as its first line.
    pub fn finish(self, class: &str, name: &str, caption: &str) -> String {
        let mut svg = format!(
            r#"<svg xmlns="http://www.w3.org/2000/svg" class="chart {class}" data-chart="{}" width="{}" height="{}" viewBox="0 0 {} {}" font-family="{FONT}">"#,
            esc(name),
            num(self.width),
            num(self.height),
            num(self.width),
            num(self.height)
        );
        svg.push('\n');
        let _ = writeln!(svg, r##"<rect width="100%" height="100%" fill="#ffffff"/>"##);
        let _ = writeln!(svg, r##"<text x="8" y="16" font-size="12" font-weight="bold" fill="#222">{}</text>"##, esc(caption));
        svg.push_str(&self.body);
        svg.push_str("</svg>");
        svg
    }
}

/// Round tick values covering `[min, max]`: steps of 1, 2 or 5 times a power of ten, about
/// `count` of them.
pub fn ticks(min: f64, max: f64, count: usize) -> Vec<f64> {
    if !(min.is_finite() && max.is_finite()) || max <= min {
        return vec![min];
    }
    let raw = (max - min) / count.max(1) as f64;
    let exponent = raw.log10().floor() as i32;
    let power = 10f64.powi(exponent);
    let multiple = [1i64, 2, 5, 10].into_iter().find(|&m| m as f64 * power >= raw).unwrap_or(10);
    let step = multiple as f64 * power;
    // Tick k is k * multiple * 10^exponent; dividing by 10^-exponent for a negative exponent
    // keeps 0.3 the number the literal 0.3 is.
    let value = |k: i64| if exponent >= 0 { (k * multiple) as f64 * power } else { (k * multiple) as f64 / 10f64.powi(-exponent) };
    ((min / step).ceil() as i64..=(max / step).floor() as i64).map(value).collect()
}

/// Labels of `ticks` (as [`ticks`] gives them): as many decimals as their spacing needs, and
/// thousands as `k` when every tick is a whole thousand.
pub fn tick_labels(ticks: &[f64]) -> Vec<String> {
    let step = if ticks.len() > 1 { ticks[1] - ticks[0] } else { 1.0 };
    if ticks.iter().all(|v| v % 1000.0 == 0.0) && ticks.iter().any(|v| *v != 0.0) {
        return ticks.iter().map(|v| if *v == 0.0 { "0".to_string() } else { format!("{}k", v / 1000.0) }).collect();
    }
    // The fewest decimals that write the spacing exactly (2.5: one, 0.05: two).
    let decimals = (0..9).find(|&d| {
        let scaled = step * 10f64.powi(d as i32);
        (scaled - scaled.round()).abs() < 1e-6 * scaled.abs().max(1.0)
    });
    let decimals = decimals.unwrap_or(9);
    ticks.iter().map(|v| format!("{v:.decimals$}")).collect()
}

/// A plot area inside a canvas and the data ranges it shows; maps data to pixels.
#[derive(Clone, Copy, Debug)]
pub struct Axes {
    /// Pixel box: left, top, right, bottom.
    pub left: f64,
    pub top: f64,
    pub right: f64,
    pub bottom: f64,
    pub x_range: [f64; 2],
    pub y_range: [f64; 2],
}

impl Axes {
    /// An axes whose ranges are widened to be non-empty.
    pub fn new(box_: [f64; 4], x_range: [f64; 2], y_range: [f64; 2]) -> Axes {
        let widen = |[lo, hi]: [f64; 2]| if hi > lo { [lo, hi] } else { [lo - 0.5, lo + 0.5] };
        Axes { left: box_[0], top: box_[1], right: box_[2], bottom: box_[3], x_range: widen(x_range), y_range: widen(y_range) }
    }

    pub fn x(&self, v: f64) -> f64 {
        self.left + (v - self.x_range[0]) / (self.x_range[1] - self.x_range[0]) * (self.right - self.left)
    }

    pub fn y(&self, v: f64) -> f64 {
        self.bottom - (v - self.y_range[0]) / (self.y_range[1] - self.y_range[0]) * (self.bottom - self.top)
    }

    pub fn xy(&self, [x, y]: [f64; 2]) -> [f64; 2] {
        [self.x(x), self.y(y)]
    }

    /// The frame, grid lines and tick labels; `x_ticks` false leaves the x axis unlabelled (a
    /// categorical axis labels itself).
    pub fn draw(&self, canvas: &mut Canvas, x_label: &str, y_label: &str, x_ticks: bool) {
        let y_ticks = ticks(self.y_range[0], self.y_range[1], 5);
        for (v, label) in y_ticks.iter().zip(tick_labels(&y_ticks)) {
            let y = self.y(*v);
            canvas.line([self.left, y], [self.right, y], "#e5e5e5", 1.0, "");
            canvas.text([self.left - 4.0, y + 3.5], &label, 10.0, "end", 0.0, r##"fill="#555""##);
        }
        if x_ticks {
            let x_ticks = ticks(self.x_range[0], self.x_range[1], 5);
            for (v, label) in x_ticks.iter().zip(tick_labels(&x_ticks)) {
                let x = self.x(*v);
                canvas.line([x, self.bottom], [x, self.bottom + 4.0], "#888", 1.0, "");
                canvas.text([x, self.bottom + 15.0], &label, 10.0, "middle", 0.0, r##"fill="#555""##);
            }
        }
        canvas.line([self.left, self.bottom], [self.right, self.bottom], "#888", 1.0, "");
        canvas.line([self.left, self.top], [self.left, self.bottom], "#888", 1.0, "");
        if !x_label.is_empty() {
            canvas.text([(self.left + self.right) / 2.0, self.bottom + 30.0], x_label, 11.0, "middle", 0.0, r##"fill="#333""##);
        }
        if !y_label.is_empty() {
            let at = [self.left - 36.0, (self.top + self.bottom) / 2.0];
            canvas.text(at, y_label, 11.0, "middle", -90.0, r##"fill="#333""##);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        assert_eq!(ticks(0.0, 100.0, 5), vec![0.0, 20.0, 40.0, 60.0, 80.0, 100.0]);
        assert_eq!(ticks(0.0, 50_000.0, 5), vec![0.0, 10_000.0, 20_000.0, 30_000.0, 40_000.0, 50_000.0]);
        assert_eq!(ticks(0.13, 0.61, 5), vec![0.2, 0.3, 0.4, 0.5, 0.6]);
        assert_eq!(ticks(3.0, 3.0, 5), vec![3.0]);
        assert_eq!(tick_labels(&ticks(0.0, 50_000.0, 5))[..3], ["0", "10k", "20k"]);
        assert_eq!(tick_labels(&ticks(0.0, 1500.0, 5)), ["0", "500", "1000", "1500"]);
        assert_eq!(tick_labels(&ticks(2.18, 2.31, 5)), ["2.20", "2.25", "2.30"]);
        assert_eq!(tick_labels(&[-2.5, 0.0, 2.5]), ["-2.5", "0.0", "2.5"]);
    }

    #[test]
    fn text_and_attributes_are_escaped() {
        assert_eq!(esc(r#"a<b & "c"'"#), "a&lt;b &amp; &quot;c&quot;&#39;");
        let mut c = Canvas::new(10.0, 10.0);
        c.text([1.0, 2.0], "<script>", 10.0, "start", 0.0, "");
        let svg = c.finish("x", "n\"", "a & b");
        assert!(svg.contains("&lt;script&gt;") && svg.contains("a &amp; b") && svg.contains(r#"data-chart="n&quot;""#), "{svg}");
        assert!(!svg.contains("<script>"));
    }
}
