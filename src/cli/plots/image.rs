//! Figure 6: the MMAE's probability mass function over time as an image,
//! one column per time, one row per class (grid point of the filter bank:
//! the HTS's rider masses, a parametric model's theta); lighter = more probable.

use std::path::Path;

use anyhow::Result;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::{AXIS_FONT, FONT, SIZE, TICK_FONT, TITLE_FONT};
use crate::wire::Estimate;

/// Most columns drawn; longer runs are averaged into this many.
const MAX_COLUMNS: usize = 1000;

/// One image column: the time span it covers and the mean probabilities.
#[derive(Clone, Debug, PartialEq)]
pub struct Column {
    /// Start of the span, s.
    pub t0: f64,
    /// End of the span, s.
    pub t1: f64,
    /// Mean probability of each class over the span.
    pub p: Vec<f64>,
}

/// The columns of the image: each sample covers the time since the one
/// before (the first from t = 0); at most `max` columns, averaging
/// neighbouring samples when there are more.
pub fn columns(es: &[Estimate], max: usize) -> Vec<Column> {
    let rows: Vec<(f64, &[f64])> = es
        .iter()
        .filter_map(|e| Some((e.t, e.identification.as_ref()?.probabilities())))
        .collect();
    let per = rows.len().div_ceil(max.max(1)).max(1);
    let mut out = Vec::with_capacity(rows.len() / per + 1);
    let mut t0 = 0.0f64.min(rows.first().map_or(0.0, |r| r.0));
    for chunk in rows.chunks(per) {
        let k = chunk[0].1.len();
        let mut p = vec![0.0; k];
        for (_, probs) in chunk {
            for (acc, v) in p.iter_mut().zip(probs.iter()) {
                *acc += v / chunk.len() as f64;
            }
        }
        let t1 = chunk[chunk.len() - 1].0;
        out.push(Column { t0, t1, p });
        t0 = t1;
    }
    out
}

fn grey(p: f64) -> RGBColor {
    let v = (255.0 * p.clamp(0.0, 1.0)).round() as u8;
    RGBColor(v, v, v)
}

/// Draws figure 6 into `path`. `masses` is the filter bank's grid (class k
/// is `masses[k - 1]`), `true_mass` the simulated rider.
pub fn draw(path: &Path, es: &[Estimate], masses: &[f64], true_mass: f64) -> Result<()> {
    let true_class = masses
        .iter()
        .position(|&m| (m - true_mass).abs() < 1e-9)
        .map_or(String::new(), |k| format!(", class {}", k + 1));
    let grid = Grid {
        values: masses,
        name: "rider mass",
        unit: "kg",
    };
    let title = format!(
        "Fig. 6: MMAE probabilities, true mass {true_mass} kg{true_class} (lighter = more probable)"
    );
    draw_posterior(path, es, &grid, title)
}

/// The grid of a bank, for the image's row labels.
#[derive(Clone, Copy, Debug)]
pub struct Grid<'a> {
    /// The grid points, increasing.
    pub values: &'a [f64],
    /// The parameter's name.
    pub name: &'a str,
    /// Its unit ("" when it has none).
    pub unit: &'a str,
}

/// The posterior image of `es` over `grid`, rows labelled "k (value unit)".
pub fn draw_posterior(path: &Path, es: &[Estimate], grid: &Grid, title: String) -> Result<()> {
    let cols = columns(es, MAX_COLUMNS);
    let classes = cols.first().map_or(grid.values.len(), |c| c.p.len()).max(1);
    let t_end = cols.last().map_or(1.0, |c| c.t1).max(1e-9);
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE)?;
    let (main, bar) = root.split_horizontally(SIZE.0 - 150);
    let mut chart = ChartBuilder::on(&main)
        .caption(title, (FONT, TITLE_FONT - 2))
        .margin(20)
        .x_label_area_size(55)
        .y_label_area_size(150)
        .build_cartesian_2d(0.0..t_end, 0.5..classes as f64 + 0.5)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_label_formatter(&super::series::ticks_for(0.0, t_end))
        .x_desc("time t (s)")
        .y_desc(format!("class ({})", grid.name))
        .y_labels(0)
        .label_style((FONT, TICK_FONT))
        .axis_desc_style((FONT, AXIS_FONT))
        .draw()?;
    chart.draw_series(cols.iter().flat_map(|c| {
        c.p.iter().enumerate().map(move |(k, &p)| {
            let y = (k + 1) as f64;
            Rectangle::new([(c.t0, y - 0.5), (c.t1, y + 0.5)], grey(p).filled())
        })
    }))?;
    // One label per class, centred on its row (left of the axis); with many
    // classes, every few.
    let style =
        TextStyle::from((FONT, TICK_FONT).into_font()).pos(Pos::new(HPos::Right, VPos::Center));
    let every = classes.div_ceil(24).max(1);
    for k in (1..=classes).filter(|k| (k - 1) % every == 0) {
        let (x, y) = chart.backend_coord(&(0.0, k as f64));
        let label = match grid.values.get(k - 1) {
            // The grid's own numbers, as the user wrote them.
            Some(m) if grid.unit.is_empty() => format!("{k} ({m})"),
            Some(m) => format!("{k} ({m} {})", grid.unit),
            None => format!("{k}"),
        };
        main.draw(&Text::new(label, (x - 8, y), style.clone()))?;
    }
    draw_colour_bar(&bar)?;
    root.present()?;
    Ok(())
}

/// The grey scale from probability 0 (black) to 1 (white).
fn draw_colour_bar<DB: DrawingBackend>(area: &DrawingArea<DB, plotters::coord::Shift>) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let mut chart = ChartBuilder::on(area)
        .margin_top(54)
        .margin_bottom(75)
        .margin_right(30)
        .y_label_area_size(80)
        .build_cartesian_2d(0.0..1.0, 0.0..1.0)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_desc("probability")
        .axis_desc_style((FONT, AXIS_FONT))
        .y_label_formatter(&super::series::ticks_for(0.0, 1.0))
        .y_labels(6)
        .label_style((FONT, TICK_FONT))
        .draw()?;
    chart.draw_series((0..200).map(|i| {
        let (a, b) = (i as f64 / 200.0, (i + 1) as f64 / 200.0);
        Rectangle::new([(0.0, a), (1.0, b)], grey(0.5 * (a + b)).filled())
    }))?;
    chart.draw_series(std::iter::once(Rectangle::new(
        [(0.0, 0.0), (1.0, 1.0)],
        BLACK.stroke_width(1),
    )))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::{HtsIdentificationOut, IdentificationOut};

    fn est(t: f64, p: Vec<f64>) -> Estimate {
        Estimate::unbounded(
            t,
            Some(IdentificationOut::Hts(HtsIdentificationOut {
                probabilities: p,
                mass_mean: 0.0,
                mass_std: 0.0,
                mass_interval: [0.0, 0.0],
                alpha: 0.0,
                beta: 0.0,
                k_alpha: 0.0,
                k_beta: 0.0,
                mmae_centre: vec![],
                mmae_p: vec![],
            })),
        )
    }

    #[test]
    fn columns_tile_time_and_average() {
        let es: Vec<Estimate> = (1..=4)
            .map(|j| est(j as f64 * 0.5, vec![j as f64 / 4.0, 1.0 - j as f64 / 4.0]))
            .collect();
        let one_each = columns(&es, 10);
        assert_eq!(one_each.len(), 4);
        assert_eq!((one_each[0].t0, one_each[0].t1), (0.0, 0.5));
        assert_eq!((one_each[3].t0, one_each[3].t1), (1.5, 2.0));
        let two = columns(&es, 2);
        assert_eq!(two.len(), 2);
        assert_eq!((two[1].t0, two[1].t1), (1.0, 2.0));
        assert!((two[1].p[0] - 0.875).abs() < 1e-12);
    }
}
