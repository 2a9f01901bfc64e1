//! Figures: stacked panels of lines, points and intervals, drawn by plotters to SVG (a file, or
//! inline in a report) or PNG, with DejaVu Sans bundled in the binary so that text is drawn on
//! a machine without system fonts.
//!
//! A [`Figure`] is data: what to draw and the words that describe it (its accessible text).
//! [`Figure::to_svg`] and [`Figure::write`] draw it. Colours are Okabe and Ito's palette, safe
//! for the common colour blindnesses, and series that differ by colour also differ by dash or
//! marker, so that a figure printed in grey still reads.

pub mod paper;
pub mod trace;

use std::path::Path;
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};

/// The bundled font, registered as plotters' "sans-serif".
static FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

/// Okabe and Ito's colour-blind-safe palette (black first, then blue, vermillion, bluish green,
/// orange, reddish purple, sky blue, yellow).
pub const PALETTE: [RGBColor; 8] = [
    RGBColor(0, 0, 0),
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(230, 159, 0),
    RGBColor(204, 121, 167),
    RGBColor(86, 180, 233),
    RGBColor(240, 228, 66),
];

#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("plot file {0} needs the extension .png or .svg")]
    Extension(String),
    #[error("drawing {path}: {message}")]
    Draw { path: String, message: String },
}

/// A figure: a title, the words that say what it shows, and panels stacked top to bottom.
#[derive(Clone, Debug)]
pub struct Figure {
    pub title: String,
    /// What the figure shows, in words: the SVG's `<desc>`, for readers who cannot see it.
    pub description: String,
    pub panels: Vec<Panel>,
    /// Width and height in pixels.
    pub size: (u32, u32),
}

/// One set of axes.
#[derive(Clone, Debug, Default)]
pub struct Panel {
    pub x_label: String,
    pub y_label: String,
    /// Axis ranges; `None` fits the data.
    pub x_range: Option<(f64, f64)>,
    pub y_range: Option<(f64, f64)>,
    /// Draw x on a log scale (values ≤ 0 are left out).
    pub log_x: bool,
    /// Names for y = 0, 1, 2, …: a panel of categories (one row per controller).
    pub y_categories: Option<Vec<String>>,
    pub series: Vec<Series>,
    /// Shaded spans of x, labelled (an evaluation window).
    pub spans: Vec<(f64, f64, String)>,
    /// Vertical lines at x, labelled (events).
    pub marks: Vec<(f64, String)>,
}

/// One series: its legend label, colour (an index into [`PALETTE`]) and data.
#[derive(Clone, Debug)]
pub struct Series {
    pub label: String,
    pub color: usize,
    pub data: Data,
}

#[derive(Clone, Debug)]
pub enum Data {
    /// A line through the points; a non-finite point breaks it.
    Line(Vec<(f64, f64)>),
    /// A dashed line.
    Dashed(Vec<(f64, f64)>),
    /// Markers at the points.
    Points(Vec<(f64, f64)>, Marker),
    /// Horizontal intervals (y, low, mid, high): an estimate and its confidence interval.
    Intervals(Vec<(f64, f64, f64, f64)>),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Marker {
    Circle,
    Cross,
    Triangle,
    Square,
}

impl Series {
    pub fn line(label: impl Into<String>, color: usize, points: Vec<(f64, f64)>) -> Series {
        Series {
            label: label.into(),
            color,
            data: Data::Line(points),
        }
    }

    /// Every (x, y) the series covers, intervals by their ends.
    fn extent(&self) -> Vec<(f64, f64)> {
        match &self.data {
            Data::Line(p) | Data::Dashed(p) | Data::Points(p, _) => p.clone(),
            Data::Intervals(v) => v
                .iter()
                .flat_map(|&(y, lo, mid, hi)| [(lo, y), (mid, y), (hi, y)])
                .collect(),
        }
    }
}

/// Registers the bundled font once.
fn font() {
    static DONE: OnceLock<()> = OnceLock::new();
    DONE.get_or_init(|| {
        let registered = register_font("sans-serif", FontStyle::Normal, FONT);
        assert!(registered.is_ok(), "the bundled font is valid");
    });
}

impl Figure {
    /// The figure as a standalone SVG document, its title and description as `<title>` and
    /// `<desc>`.
    pub fn to_svg(&self) -> Result<String, PlotError> {
        let svg = self.to_svg_raw()?;
        Ok(with_text(&svg, &self.title, &self.description, None))
    }

    /// The figure as an SVG element for an HTML page: it scales to its container (no fixed
    /// width and height), is an image to assistive technology, and is labelled by its
    /// `<title>` and `<desc>` (ids made from `id`).
    pub fn to_inline_svg(&self, id: &str) -> Result<String, PlotError> {
        let svg = self.to_svg_raw()?;
        Ok(with_text(&svg, &self.title, &self.description, Some(id)))
    }

    fn to_svg_raw(&self) -> Result<String, PlotError> {
        let mut svg = String::new();
        {
            let root = SVGBackend::with_string(&mut svg, self.size).into_drawing_area();
            self.draw(root).map_err(|message| PlotError::Draw {
                path: "SVG".into(),
                message,
            })?;
        }
        Ok(svg)
    }

    /// Writes the figure to `path`: PNG for `.png`, SVG for `.svg`.
    pub fn write(&self, path: &Path) -> Result<(), PlotError> {
        let shown = path.display().to_string();
        let failed = |message: String| PlotError::Draw {
            path: shown.clone(),
            message,
        };
        match path.extension().and_then(|e| e.to_str()) {
            Some("png") => {
                let root = BitMapBackend::new(path, self.size).into_drawing_area();
                self.draw(root).map_err(failed)
            }
            Some("svg") => {
                let svg = self.to_svg()?;
                std::fs::write(path, svg).map_err(|e| failed(e.to_string()))
            }
            _ => Err(PlotError::Extension(shown)),
        }
    }

    fn draw<DB: DrawingBackend>(&self, root: DrawingArea<DB, Shift>) -> Result<(), String> {
        font();
        let text = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
        root.fill(&WHITE).map_err(text)?;
        let root = root.titled(&self.title, ("sans-serif", 18)).map_err(text)?;
        let areas = root.split_evenly((self.panels.len().max(1), 1));
        for (panel, area) in self.panels.iter().zip(areas) {
            panel.draw(&area).map_err(text)?;
        }
        root.present().map_err(text)
    }
}

/// Puts `<title>` and `<desc>` first in an SVG document; with an id, drops the fixed size and
/// labels the image with them.
fn with_text(svg: &str, title: &str, description: &str, id: Option<&str>) -> String {
    let end = svg.find('>').map_or(0, |i| i + 1);
    let (open, rest) = svg.split_at(end);
    let (open, ids) = match id {
        Some(id) => {
            let open = strip_attribute(&strip_attribute(open, "width"), "height");
            let open = open.replacen(
                "<svg",
                &format!(r#"<svg role="img" aria-labelledby="{id}-title {id}-desc""#),
                1,
            );
            (
                open,
                (
                    format!(r#" id="{id}-title""#),
                    format!(r#" id="{id}-desc""#),
                ),
            )
        }
        None => (open.to_string(), (String::new(), String::new())),
    };
    format!(
        "{open}\n<title{}>{}</title>\n<desc{}>{}</desc>{rest}",
        ids.0,
        escape(title),
        ids.1,
        escape(description)
    )
}

/// `tag` without its attribute `name="…"`.
fn strip_attribute(tag: &str, name: &str) -> String {
    let key = format!(" {name}=\"");
    match tag.find(&key) {
        Some(start) => {
            let value = start + key.len();
            let end = tag[value..].find('"').map_or(tag.len(), |i| value + i + 1);
            format!("{}{}", &tag[..start], &tag[end..])
        }
        None => tag.to_string(),
    }
}

pub use crate::text::escape;

/// Most points a line keeps: more are thinned to each bucket's first, lowest and highest
/// point, which keeps an oscillation's envelope.
const MAX_LINE_POINTS: usize = 3000;

/// `points` thinned to at most about [`MAX_LINE_POINTS`], keeping every bucket's extremes (and
/// every non-finite point, which breaks the line).
pub fn thin(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let buckets = MAX_LINE_POINTS / 3;
    if points.len() <= MAX_LINE_POINTS {
        return points.to_vec();
    }
    let size = points.len().div_ceil(buckets);
    let mut out = Vec::with_capacity(3 * buckets + 1);
    for chunk in points.chunks(size) {
        if chunk.iter().any(|p| !p.1.is_finite()) {
            out.extend_from_slice(chunk);
            continue;
        }
        let low = chunk.iter().min_by(|a, b| a.1.total_cmp(&b.1));
        let high = chunk.iter().max_by(|a, b| a.1.total_cmp(&b.1));
        let mut keep = vec![
            chunk[0],
            *low.expect("non-empty"),
            *high.expect("non-empty"),
        ];
        keep.sort_by(|a, b| a.0.total_cmp(&b.0));
        keep.dedup();
        out.extend(keep);
    }
    let last = *points.last().expect("non-empty");
    if out.last() != Some(&last) {
        out.push(last);
    }
    out
}

/// A range covering `values` (finite ones), padded; a fallback for none or one value.
fn fit(values: impl Iterator<Item = f64>, pad: f64) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if lo > hi {
        return (0.0, 1.0);
    }
    if hi - lo <= 1e-12 * (1.0 + lo.abs()) {
        let d = if lo == 0.0 { 1.0 } else { 0.1 * lo.abs() };
        return (lo - d, hi + d);
    }
    let d = (hi - lo) * pad;
    (lo - d, hi + d)
}

/// An axis tick's number, short: 0.25, 40, 1.5e9.
fn tick(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let text = if (1e-3..1e5).contains(&v.abs()) {
        format!("{v:.6}")
    } else {
        return format!("{v:.1e}");
    };
    let text = text.trim_end_matches('0').trim_end_matches('.');
    if text == "-0" {
        "0".into()
    } else {
        text.to_string()
    }
}

/// Splits a line at non-finite points.
fn segments(points: &[(f64, f64)]) -> impl Iterator<Item = &[(f64, f64)]> {
    points
        .split(|p| !(p.0.is_finite() && p.1.is_finite()))
        .filter(|s| !s.is_empty())
}

impl Panel {
    fn transform(&self, x: f64) -> f64 {
        if self.log_x {
            if x > 0.0 { x.log10() } else { f64::NAN }
        } else {
            x
        }
    }

    fn draw<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        let points: Vec<(f64, f64)> = self
            .series
            .iter()
            .flat_map(Series::extent)
            .map(|(x, y)| (self.transform(x), y))
            .collect();
        let x_range = self
            .x_range
            .map(|(a, b)| (self.transform(a), self.transform(b)))
            .unwrap_or_else(|| fit(points.iter().map(|p| p.0), 0.0));
        let y_range = match (&self.y_categories, self.y_range) {
            (Some(names), _) => (-0.5, names.len() as f64 - 0.5),
            (None, Some(r)) => r,
            (None, None) => {
                let (lo, hi) = fit(points.iter().map(|p| p.1), 0.05);
                // Room at the top for the legend, so that it does not hide the data.
                let legend = self.series.iter().any(|s| !s.label.is_empty());
                (lo, if legend { hi + 0.25 * (hi - lo) } else { hi })
            }
        };
        let mut chart = ChartBuilder::on(area)
            .margin(8)
            .margin_right(20)
            .x_label_area_size(42)
            .y_label_area_size(if self.y_categories.is_some() { 140 } else { 70 })
            .build_cartesian_2d(x_range.0..x_range.1, y_range.0..y_range.1)?;
        let log_label = |v: &f64| tick(10f64.powf(*v));
        let category = |v: &f64| {
            let i = v.round();
            match &self.y_categories {
                Some(names) if (v - i).abs() < 1e-6 && i >= 0.0 => {
                    names.get(i as usize).cloned().unwrap_or_default()
                }
                _ => String::new(),
            }
        };
        let mut mesh = chart.configure_mesh();
        let number = |v: &f64| tick(*v);
        mesh.x_label_formatter(&number)
            .y_label_formatter(&number)
            .x_desc(&self.x_label)
            .y_desc(&self.y_label)
            .label_style(("sans-serif", 13))
            .axis_desc_style(("sans-serif", 14))
            .light_line_style(WHITE.mix(0.0));
        if self.log_x {
            mesh.x_label_formatter(&log_label);
        }
        if let Some(names) = &self.y_categories {
            mesh.y_labels(names.len() * 2 + 1)
                .y_label_formatter(&category);
        }
        mesh.draw()?;

        let (y0, y1) = y_range;
        for (i, (a, b, label)) in self.spans.iter().enumerate() {
            let (a, b) = (self.transform(*a), self.transform(*b));
            let color = PALETTE[6];
            let s = chart
                .draw_series([Rectangle::new([(a, y0), (b, y1)], color.mix(0.18).filled())])?;
            if i == 0 || !label.is_empty() {
                s.label(label.as_str()).legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 18, y + 5)], color.mix(0.4).filled())
                });
            }
        }
        let mut labelled = Vec::new();
        for (x, label) in &self.marks {
            let x = self.transform(*x);
            let color = PALETTE[5];
            let s = chart.draw_series(DashedLineSeries::new(
                [(x, y0), (x, y1)],
                4,
                4,
                color.stroke_width(1),
            ))?;
            if !labelled.contains(label) {
                labelled.push(label.clone());
                s.label(label.as_str()).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(1))
                });
            }
        }
        for series in &self.series {
            let color = PALETTE[series.color % PALETTE.len()];
            let style = color.stroke_width(2);
            let to_chart = |p: &[(f64, f64)]| -> Vec<(f64, f64)> {
                p.iter().map(|&(x, y)| (self.transform(x), y)).collect()
            };
            let label = series.label.as_str();
            // Each kind is drawn, and given its legend entry, by its own element type.
            let line_legend = move |(x, y): (i32, i32)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
            };
            match &series.data {
                Data::Line(p) | Data::Dashed(p) => {
                    let p = thin(&to_chart(p));
                    let dashed = matches!(series.data, Data::Dashed(_));
                    for (k, s) in segments(&p).enumerate() {
                        let drawn = if dashed {
                            chart.draw_series(DashedLineSeries::new(s.to_vec(), 8, 5, style))?
                        } else {
                            chart.draw_series(LineSeries::new(s.to_vec(), style))?
                        };
                        if k == 0 && !label.is_empty() {
                            drawn.label(label).legend(line_legend);
                        }
                    }
                }
                Data::Points(p, marker) => {
                    let p: Vec<(f64, f64)> = to_chart(p)
                        .into_iter()
                        .filter(|q| q.0.is_finite() && q.1.is_finite())
                        .collect();
                    let filled = color.filled();
                    let drawn = match marker {
                        Marker::Circle => {
                            let d =
                                chart.draw_series(p.iter().map(|&q| Circle::new(q, 3, filled)))?;
                            d.legend(move |(x, y)| Circle::new((x + 9, y), 3, filled))
                        }
                        Marker::Cross => {
                            let stroke = color.stroke_width(2);
                            let d =
                                chart.draw_series(p.iter().map(|&q| Cross::new(q, 4, stroke)))?;
                            d.legend(move |(x, y)| Cross::new((x + 9, y), 4, stroke))
                        }
                        Marker::Triangle => {
                            let d = chart.draw_series(
                                p.iter().map(|&q| TriangleMarker::new(q, 4, filled)),
                            )?;
                            d.legend(move |(x, y)| TriangleMarker::new((x + 9, y), 4, filled))
                        }
                        Marker::Square => {
                            let square = move |q| {
                                EmptyElement::at(q) + Rectangle::new([(-3, -3), (3, 3)], filled)
                            };
                            let d = chart.draw_series(p.iter().map(|&q| square(q)))?;
                            d.legend(move |(x, y)| {
                                Rectangle::new([(x + 6, y - 3), (x + 12, y + 3)], filled)
                            })
                        }
                    };
                    if !label.is_empty() {
                        drawn.label(label);
                    }
                }
                Data::Intervals(v) => {
                    for &(y, lo, mid, hi) in v {
                        let (lo, mid, hi) =
                            (self.transform(lo), self.transform(mid), self.transform(hi));
                        chart.draw_series([PathElement::new(vec![(lo, y), (hi, y)], style)])?;
                        for end in [lo, hi] {
                            chart.draw_series([PathElement::new(
                                vec![(end, y - 0.15), (end, y + 0.15)],
                                style,
                            )])?;
                        }
                        chart.draw_series([Circle::new((mid, y), 4, color.filled())])?;
                    }
                }
            }
        }
        let legend = self.series.iter().any(|s| !s.label.is_empty())
            || !self.marks.is_empty()
            || !self.spans.is_empty();
        if legend {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK.mix(0.4))
                .label_font(("sans-serif", 12))
                .draw()?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sine() -> Figure {
        let points: Vec<(f64, f64)> = (0..20_000)
            .map(|i| {
                let t = i as f64 * 1e-3;
                (t, (40.0 * t).sin())
            })
            .collect();
        Figure {
            title: "A <sine> & its mean".into(),
            description: "One oscillation of 6.4 Hz".into(),
            panels: vec![Panel {
                x_label: "t (s)".into(),
                y_label: "y".into(),
                series: vec![
                    Series::line("sine", 1, points),
                    Series {
                        label: "mean".into(),
                        color: 2,
                        data: Data::Dashed(vec![(0.0, 0.0), (20.0, 0.0)]),
                    },
                ],
                marks: vec![(5.0, "event".into())],
                spans: vec![(10.0, 20.0, "window".into())],
                ..Panel::default()
            }],
            size: (600, 300),
        }
    }

    #[test]
    fn thinning_keeps_the_envelope_and_the_ends() {
        let points = sine().panels[0].series[0].extent();
        let thin = thin(&points);
        assert!(thin.len() <= MAX_LINE_POINTS + 1, "{}", thin.len());
        let max = thin.iter().map(|p| p.1).fold(f64::MIN, f64::max);
        let min = thin.iter().map(|p| p.1).fold(f64::MAX, f64::min);
        assert!(max > 0.999 && min < -0.999, "{min} {max}");
        assert_eq!(thin[0], points[0]);
        assert_eq!(thin.last(), points.last());
        assert!(thin.windows(2).all(|w| w[0].0 < w[1].0));
    }

    #[test]
    fn svg_has_its_text_escaped_and_inline_svg_scales() {
        let fig = sine();
        let svg = fig.to_svg().unwrap();
        assert!(
            svg.starts_with("<svg width=\"600\" height=\"300\""),
            "{}",
            &svg[..80]
        );
        assert!(svg.contains("<title>A &lt;sine&gt; &amp; its mean</title>"));
        assert!(svg.contains("<desc>One oscillation of 6.4 Hz</desc>"));
        let inline = fig.to_inline_svg("f1").unwrap();
        let open = &inline[..inline.find('>').unwrap()];
        assert!(
            !open.contains("width=") && open.contains("viewBox=\"0 0 600 300\""),
            "{open}"
        );
        assert!(open.contains(r#"role="img" aria-labelledby="f1-title f1-desc""#));
        assert!(inline.contains(r#"<title id="f1-title">"#));
    }

    #[test]
    fn png_and_svg_files_and_a_bad_extension() {
        let dir = tempfile::tempdir().unwrap();
        let fig = sine();
        fig.write(&dir.path().join("a.png")).unwrap();
        let png = std::fs::read(dir.path().join("a.png")).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        fig.write(&dir.path().join("a.svg")).unwrap();
        let err = fig.write(&dir.path().join("a.jpg")).unwrap_err();
        assert!(err.to_string().contains(".png or .svg"), "{err}");
    }

    #[test]
    fn empty_and_non_finite_data_draw() {
        let fig = Figure {
            title: "nothing".into(),
            description: String::new(),
            panels: vec![
                Panel {
                    series: vec![Series::line(
                        "gaps",
                        0,
                        vec![
                            (0.0, 1.0),
                            (1.0, f64::NAN),
                            (2.0, f64::INFINITY),
                            (3.0, 2.0),
                        ],
                    )],
                    log_x: true,
                    ..Panel::default()
                },
                Panel::default(),
            ],
            size: (300, 300),
        };
        fig.to_svg().unwrap();
    }
}
