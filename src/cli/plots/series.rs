//! Time-series figures: labelled lines over time with a title, axis labels
//! and a legend. The y range ignores the set's start-up transient (the first
//! bounds are wide), and every line is clipped to it, so nothing is drawn
//! over the axes.

use std::path::Path;

use anyhow::Result;
use plotters::element::DashedPathElement;
use plotters::prelude::*;

use super::{AXIS_FONT, FONT, SIZE, TICK_FONT, TITLE_FONT, draw_legend};

/// Fraction of the y range added on top per legend row.
const LEGEND_ROW: f64 = 0.06;

/// Labels for the ticks of an axis over [lo, hi]: the decimals the tick
/// spacing needs (plotters puts about ten ticks at 1, 2 or 5 times a power
/// of ten), the same for every tick, so that neighbouring labels differ
/// however narrow the range (3200 3201 3202, or 0.32501 0.32502), and no "-0".
pub fn ticks_for(lo: f64, hi: f64) -> impl Fn(&f64) -> String {
    let span = (hi - lo).abs();
    let decimals = if span > 0.0 && span.is_finite() {
        (-(span / 10.0).log10()).ceil().clamp(0.0, 12.0) as usize
    } else {
        4
    };
    move |v: &f64| {
        let s = format!("{v:.decimals$}");
        if s.starts_with('-') && s[1..].chars().all(|c| c == '0' || c == '.') {
            s[1..].to_string()
        } else {
            s
        }
    }
}

/// How a line is stroked.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stroke {
    /// A continuous line.
    Solid,
    /// A dashed line.
    Dashed,
}

/// One legend entry: one or more polylines (e.g. the lower and the upper
/// bound) of (t, value) points drawn alike.
#[derive(Clone, Debug)]
pub struct Line {
    /// Legend text.
    pub label: String,
    /// Colour.
    pub colour: RGBColor,
    /// Stroke.
    pub stroke: Stroke,
    /// Stroke width, pixels.
    pub width: u32,
    /// The polylines; a gap in the data starts a new one.
    pub pieces: Vec<Vec<(f64, f64)>>,
    /// True when the line's values before [`TimeFigure::settle`] should not
    /// widen the y range (the set's bounds).
    pub transient: bool,
}

/// A time-series figure.
#[derive(Clone, Debug)]
pub struct TimeFigure {
    /// Title above the plot.
    pub title: String,
    /// Label of the y axis, with its unit.
    pub y_label: String,
    /// Lines, drawn in this order (the last on top).
    pub lines: Vec<Line>,
    /// Time before which transient lines do not set the y range, s.
    pub settle: f64,
    /// Where the legend goes.
    pub legend: SeriesLabelPosition,
}

/// The y range covering every line, the transient ones only from `settle`
/// on, padded by 8 % (never empty).
pub fn y_range(fig: &TimeFigure) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for line in &fig.lines {
        for &(t, v) in line.pieces.iter().flatten() {
            if v.is_finite() && (!line.transient || t >= fig.settle) {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
    }
    if !(lo.is_finite() && hi.is_finite()) {
        return (-1.0, 1.0);
    }
    let pad = if hi > lo {
        0.08 * (hi - lo)
    } else {
        0.1 * lo.abs().max(1e-12)
    };
    (lo - pad, hi + pad)
}

/// The parts of a polyline inside lo <= y <= hi; a segment that crosses a
/// limit is cut where it crosses.
pub fn clip_y(points: &[(f64, f64)], lo: f64, hi: f64) -> Vec<Vec<(f64, f64)>> {
    let inside = |y: f64| (lo..=hi).contains(&y);
    let mut out: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut cur: Vec<(f64, f64)> = Vec::new();
    if let Some(&p) = points.first().filter(|p| inside(p.1)) {
        cur.push(p);
    }
    for w in points.windows(2) {
        let ((x0, y0), (x1, y1)) = (w[0], w[1]);
        if !(y0.is_finite() && y1.is_finite()) {
            flush(&mut out, &mut cur);
            continue;
        }
        // Parameters s in [0, 1] of the segment that lie inside the band.
        let (mut s0, mut s1) = (0.0f64, 1.0f64);
        let dy = y1 - y0;
        for (limit, below) in [(lo, true), (hi, false)] {
            if dy == 0.0 {
                let out_side = if below { y0 < limit } else { y0 > limit };
                if out_side {
                    s1 = -1.0;
                }
            } else {
                let s = (limit - y0) / dy;
                let entering = if below { dy > 0.0 } else { dy < 0.0 };
                if entering {
                    s0 = s0.max(s);
                } else {
                    s1 = s1.min(s);
                }
            }
        }
        if s0 > s1 {
            flush(&mut out, &mut cur);
            continue;
        }
        let at = |s: f64| (x0 + s * (x1 - x0), (y0 + s * dy).clamp(lo, hi));
        if s0 > 0.0 {
            flush(&mut out, &mut cur);
            cur.push(at(s0));
        } else if cur.is_empty() {
            cur.push((x0, y0));
        }
        cur.push(at(s1));
        if s1 < 1.0 {
            flush(&mut out, &mut cur);
        }
    }
    flush(&mut out, &mut cur);
    out
}

fn flush(out: &mut Vec<Vec<(f64, f64)>>, cur: &mut Vec<(f64, f64)>) {
    if cur.len() >= 2 {
        out.push(std::mem::take(cur));
    } else {
        cur.clear();
    }
}

/// Draws `fig` into a PNG at `path`.
pub fn draw(path: &Path, fig: &TimeFigure) -> Result<()> {
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE)?;
    let (y0, mut y1) = y_range(fig);
    // Room above the data for the legend, one row per line.
    y1 += (y1 - y0) * LEGEND_ROW * fig.lines.len() as f64;
    let t_end = fig
        .lines
        .iter()
        .flat_map(|l| l.pieces.iter().flatten())
        .map(|p| p.0)
        .fold(0.0f64, f64::max);
    let t_end = if t_end > 0.0 { t_end } else { 1.0 };
    let mut chart = ChartBuilder::on(&root)
        .caption(&fig.title, (FONT, TITLE_FONT))
        .margin(20)
        .x_label_area_size(55)
        .y_label_area_size(95)
        .build_cartesian_2d(0.0..t_end, y0..y1)?;
    chart
        .configure_mesh()
        .x_desc("time t (s)")
        .y_desc(fig.y_label.as_str())
        .x_label_formatter(&ticks_for(0.0, t_end))
        .y_label_formatter(&ticks_for(y0, y1))
        .label_style((FONT, TICK_FONT))
        .axis_desc_style((FONT, AXIS_FONT))
        .light_line_style(RGBColor(235, 235, 235))
        .bold_line_style(RGBColor(210, 210, 210))
        .draw()?;
    for line in &fig.lines {
        let style = ShapeStyle {
            color: line.colour.to_rgba(),
            filled: false,
            stroke_width: line.width,
        };
        let anno = chart.draw_series(std::iter::empty::<PathElement<(f64, f64)>>())?;
        anno.label(line.label.as_str());
        match line.stroke {
            Stroke::Solid => {
                anno.legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 28, y)], style))
            }
            Stroke::Dashed => anno.legend(move |(x, y)| {
                DashedPathElement::new(vec![(x, y), (x + 28, y)], 7, 4, style)
            }),
        };
        for piece in &line.pieces {
            for part in clip_y(piece, y0, y1) {
                match line.stroke {
                    // Segment by segment: plotters fills a wide polyline as
                    // one polygon, which leaves holes where a noisy line
                    // turns sharply.
                    Stroke::Solid => chart.draw_series(
                        part.windows(2)
                            .map(|w| PathElement::new(vec![w[0], w[1]], style)),
                    )?,
                    Stroke::Dashed => {
                        chart.draw_series(DashedLineSeries::new(part, 9, 6, style))?
                    }
                };
            }
        }
    }
    draw_legend(&mut chart, fig.legend.clone())?;
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tick_labels_have_the_decimals_of_the_range() {
        let wide = ticks_for(0.0, 20.0);
        assert_eq!((wide(&2.0), wide(&-0.0)), ("2".into(), "0".into()));
        let narrow = ticks_for(3200.0, 3210.0);
        assert_eq!(
            (narrow(&3201.0), narrow(&3202.0)),
            ("3201".into(), "3202".into())
        );
        let tiny = ticks_for(0.32501, 0.32503);
        assert_ne!(tiny(&0.325012), tiny(&0.325014));
        assert_eq!(tiny(&-0.0000001), "0.000000");
        assert_eq!(ticks_for(-0.2, 0.2)(&-0.05), "-0.05");
    }

    #[test]
    fn clip_keeps_inside_and_cuts_at_limits() {
        let pts = [(0.0, 0.0), (1.0, 2.0), (2.0, 0.0), (3.0, 0.5)];
        let parts = clip_y(&pts, -1.0, 1.0);
        assert_eq!(parts.len(), 2);
        assert_eq!(parts[0], vec![(0.0, 0.0), (0.5, 1.0)]);
        assert_eq!(parts[1], vec![(1.5, 1.0), (2.0, 0.0), (3.0, 0.5)]);
    }

    #[test]
    fn clip_drops_lines_outside() {
        assert!(clip_y(&[(0.0, 5.0), (1.0, 6.0)], -1.0, 1.0).is_empty());
        let all = [(0.0, 0.1), (1.0, 0.2), (2.0, 0.3)];
        assert_eq!(clip_y(&all, -1.0, 1.0), vec![all.to_vec()]);
    }

    #[test]
    fn range_ignores_transient_before_settle() {
        let fig = TimeFigure {
            title: String::new(),
            y_label: String::new(),
            lines: vec![
                Line {
                    label: "a".into(),
                    colour: BLUE,
                    stroke: Stroke::Solid,
                    width: 2,
                    pieces: vec![vec![(0.0, 0.0), (1.0, 1.0)]],
                    transient: false,
                },
                Line {
                    label: "b".into(),
                    colour: BLACK,
                    stroke: Stroke::Solid,
                    width: 2,
                    pieces: vec![vec![(0.0, 100.0), (1.0, 2.0)]],
                    transient: true,
                },
            ],
            settle: 0.5,
            legend: SeriesLabelPosition::UpperRight,
        };
        let (lo, hi) = y_range(&fig);
        assert!((lo + 0.16).abs() < 1e-12 && (hi - 2.16).abs() < 1e-12);
    }
}
