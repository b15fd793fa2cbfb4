//! The set of possible states at one time, projected on a pair of states:
//! figure 13 of the paper (the HTS's (theta, theta_dot) plane, constant norm
//! bounds against online identification), and the same for any model.

use std::ops::Range;
use std::path::Path;

use anyhow::Result;
use plotters::prelude::*;

use super::{AXIS_FONT, FONT, TICK_FONT, TITLE_FONT, draw_legend};
use crate::wire::Estimate;

/// Points on the boundary of a 2-D set.
const BOUNDARY_POINTS: usize = 361;

/// The boundary {c + L [cos s, sin s]} of the ellipse
/// {x : (x - c)' E^-1 (x - c) <= 1}, L the Cholesky factor of E; `None`
/// when E is not positive definite.
pub fn from_shape(c: [f64; 2], e: [[f64; 2]; 2], n: usize) -> Option<Vec<(f64, f64)>> {
    let l11 = e[0][0].sqrt();
    let l21 = 0.5 * (e[0][1] + e[1][0]) / l11;
    let l22 = (e[1][1] - l21 * l21).sqrt();
    if !(l11 > 0.0 && l22 > 0.0 && l21.is_finite()) {
        return None;
    }
    Some(circle(n, |(co, si)| {
        (c[0] + l11 * co, c[1] + l21 * co + l22 * si)
    }))
}

/// The boundary c + a1 cos s v1 + a2 sin s v2 from semi-axes a and unit
/// directions v (works for a flat ellipse too).
pub fn from_axes(c: [f64; 2], semi: [f64; 2], dirs: [[f64; 2]; 2], n: usize) -> Vec<(f64, f64)> {
    circle(n, |(co, si)| {
        let (u, v) = (semi[0] * co, semi[1] * si);
        (
            c[0] + u * dirs[0][0] + v * dirs[1][0],
            c[1] + u * dirs[0][1] + v * dirs[1][1],
        )
    })
}

fn circle(n: usize, f: impl Fn((f64, f64)) -> (f64, f64)) -> Vec<(f64, f64)> {
    (0..n.max(3))
        .map(|i| {
            let s = 2.0 * std::f64::consts::PI * i as f64 / (n.max(3) - 1) as f64;
            f((s.cos(), s.sin()))
        })
        .collect()
}

fn two<T: Copy>(v: &[T]) -> Option<[T; 2]> {
    Some([*v.first()?, *v.get(1)?])
}

/// The boundary of an estimate's set projected on the states `(i, j)`: the
/// projection of {x : (x - c)' E^-1 (x - c) <= 1} is the ellipse of the 2 x 2
/// block of E on (i, j), centred at (c_i, c_j). For n = 2 a flat set (no
/// Cholesky factor) is drawn from its semi-axes. `None` without a set.
pub fn boundary(e: &Estimate, (i, j): (usize, usize)) -> Option<Vec<(f64, f64)>> {
    let centre = e.centre.as_deref()?;
    let c = [*centre.get(i)?, *centre.get(j)?];
    let shape = e.shape.as_ref().and_then(|s| {
        let (ri, rj) = (s.get(i)?, s.get(j)?);
        Some([[*ri.get(i)?, *ri.get(j)?], [*rj.get(i)?, *rj.get(j)?]])
    });
    if let Some(points) = shape.and_then(|s| from_shape(c, s, BOUNDARY_POINTS)) {
        return Some(points);
    }
    if centre.len() != 2 || (i, j) != (0, 1) {
        return None;
    }
    let semi = two(e.semi_axes.as_deref()?)?;
    let axes = e.axes.as_ref()?;
    let dirs = [two(axes.first()?)?, two(axes.get(1)?)?];
    Some(from_axes(c, semi, dirs, BOUNDARY_POINTS))
}

/// One set to draw: the last estimate of a run, its name and colour.
#[derive(Clone, Copy, Debug)]
pub struct SetRef<'a> {
    /// The run's estimates (the last one is drawn).
    pub estimates: &'a [Estimate],
    /// Legend text.
    pub label: &'a str,
    /// Colour.
    pub colour: RGBColor,
}

/// A set figure: the title, the pair of states and their axis labels.
#[derive(Clone, Debug)]
pub struct Plane {
    /// Title above the plot.
    pub title: String,
    /// The states (i, j) on the x and y axes.
    pub states: (usize, usize),
    /// The axes' labels, with units.
    pub labels: (String, String),
}

/// Draws figure 13 into `path`: the set at the last sample with constant
/// bounds (blue) and with identification (red), their centres and the true
/// state. A run without a set at the end is left out.
pub fn draw(path: &Path, constant: &[Estimate], identified: &[Estimate], mass: f64) -> Result<()> {
    let t = constant.last().or(identified.last()).map_or(0.0, |e| e.t);
    draw_sets(
        path,
        &Plane {
            title: format!("Fig. 13: set of possible states at t = {t:.2} s, M₂ = {mass} kg"),
            states: (0, 1),
            labels: (
                "angular position θ (rad)".into(),
                "angular velocity dθ/dt (rad/s)".into(),
            ),
        },
        &[
            SetRef {
                estimates: constant,
                label: "constant norm bounds",
                colour: BLUE,
            },
            SetRef {
                estimates: identified,
                label: "online identification",
                colour: RED,
            },
        ],
    )
}

/// The plot's x and y ranges around `points`, a tenth wider on each side
/// and two tenths higher at the top (for the legend); the unit square when
/// there is nothing to draw.
fn plot_ranges(points: impl Iterator<Item = (f64, f64)>) -> (Range<f64>, Range<f64>) {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for (x, y) in points {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    if x0 > x1 {
        (x0, x1, y0, y1) = (-1.0, 1.0, -1.0, 1.0);
    }
    let (px, py) = (0.1 * (x1 - x0).max(1e-9), 0.1 * (y1 - y0).max(1e-9));
    (x0 - px..x1 + px, y0 - py..y1 + 2.0 * py)
}

/// The corner the sets leave free for the legend: upper left when states
/// `(i, j)` of the first set are positively correlated, else upper right.
fn legend_corner(first: Option<&Estimate>, (i, j): (usize, usize)) -> SeriesLabelPosition {
    let correlation = first
        .and_then(|e| e.shape.as_ref()?.get(i)?.get(j).copied())
        .unwrap_or(0.0);
    if correlation > 0.0 {
        SeriesLabelPosition::UpperLeft
    } else {
        SeriesLabelPosition::UpperRight
    }
}

/// The set's size for its legend entry: its area in a 2-D model, else its
/// volume; or that it is empty.
fn size_note(e: &Estimate) -> String {
    match e.volume {
        _ if !e.realizable => ", empty (not realizable)".to_string(),
        Some(v) if e.centre.as_ref().is_some_and(|c| c.len() == 2) => format!(", area {v:.4}"),
        Some(v) => format!(", volume {v:.4e}"),
        None => String::new(),
    }
}

/// Draws the sets of `sets` (each at its last sample) projected on
/// `plane.states`, their centres and the true state (of the first run that
/// has one). A run without a set at the end is left out.
pub fn draw_sets(path: &Path, plane: &Plane, sets: &[SetRef]) -> Result<()> {
    let (i, j) = plane.states;
    let drawn: Vec<_> = sets
        .iter()
        .filter_map(|s| {
            let e = s.estimates.last()?;
            Some((e, boundary(e, (i, j))?, s.label, s.colour))
        })
        .collect();
    let truth = sets
        .iter()
        .filter_map(|s| s.estimates.last()?.truth.as_deref())
        .find_map(|x| Some([*x.get(i)?, *x.get(j)?]));
    let all = drawn
        .iter()
        .flat_map(|d| d.1.iter().copied())
        .chain(truth.map(|x| (x[0], x[1])));
    let (xr, yr) = plot_ranges(all);
    let legend = legend_corner(drawn.first().map(|d| d.0), (i, j));
    let root = BitMapBackend::new(path, (1000, 850)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(plane.title.as_str(), (FONT, TITLE_FONT))
        .margin(20)
        .x_label_area_size(55)
        .y_label_area_size(95)
        .build_cartesian_2d(xr.clone(), yr.clone())?;
    chart
        .configure_mesh()
        .x_desc(plane.labels.0.as_str())
        .y_desc(plane.labels.1.as_str())
        .x_label_formatter(&super::series::ticks_for(xr.start, xr.end))
        .y_label_formatter(&super::series::ticks_for(yr.start, yr.end))
        .label_style((FONT, TICK_FONT))
        .axis_desc_style((FONT, AXIS_FONT))
        .light_line_style(RGBColor(235, 235, 235))
        .bold_line_style(RGBColor(210, 210, 210))
        .draw()?;
    for (e, points, label, colour) in &drawn {
        let colour = *colour;
        chart.draw_series(std::iter::once(Polygon::new(
            points.clone(),
            colour.mix(0.12).filled(),
        )))?;
        chart
            .draw_series(LineSeries::new(points.clone(), colour.stroke_width(2)))?
            .label(format!("{label}{}", size_note(e)))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 28, y)], colour.stroke_width(2))
            });
        if let Some(c) = e.centre.as_deref() {
            chart.draw_series(std::iter::once(Cross::new(
                (c[i], c[j]),
                6,
                colour.stroke_width(2),
            )))?;
        }
    }
    if let Some(x) = truth {
        chart
            .draw_series(std::iter::once(Circle::new(
                (x[0], x[1]),
                5,
                BLACK.filled(),
            )))?
            .label("true state")
            .legend(|(x, y)| Circle::new((x + 15, y), 5, BLACK.filled()));
    }
    draw_legend(&mut chart, legend)?;
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shape_boundary_is_on_the_ellipse_and_matches_axes() {
        let (c, e) = ([0.1, -0.2], [[0.005, 0.013], [0.013, 0.094]]);
        let det = e[0][0] * e[1][1] - e[0][1] * e[1][0];
        let inv = [
            [e[1][1] / det, -e[0][1] / det],
            [-e[1][0] / det, e[0][0] / det],
        ];
        let pts = from_shape(c, e, 100).unwrap();
        for &(x, y) in &pts {
            let (dx, dy) = (x - c[0], y - c[1]);
            let q = dx * (inv[0][0] * dx + inv[0][1] * dy) + dy * (inv[1][0] * dx + inv[1][1] * dy);
            assert!((q - 1.0).abs() < 1e-9, "{q}");
        }
        // The same ellipse from its eigen-decomposition has the same x extent.
        let (semi, dirs, _) =
            crate::core::ellipsoid::axes(2, &[e[0][0], e[1][0], e[0][1], e[1][1]]);
        let by_axes = from_axes(
            c,
            [semi[0], semi[1]],
            [[dirs[0][0], dirs[0][1]], [dirs[1][0], dirs[1][1]]],
            2001,
        );
        let max_x = |p: &[(f64, f64)]| p.iter().map(|q| q.0).fold(f64::MIN, f64::max);
        assert!((max_x(&by_axes) - (c[0] + e[0][0].sqrt())).abs() < 1e-6);
        assert!(from_shape(c, [[1.0, 2.0], [2.0, 1.0]], 10).is_none());
    }
}
