//! PNG figures of `sved simulate`, reproducing figures 4-13 of the paper.
//!
//! Text is drawn with DejaVu Sans, embedded in the binary (the `dejavu`
//! crate) and rendered by plotters' `ab_glyph` feature: no system fonts or
//! fontconfig are needed.

pub mod ellipse;
pub mod image;
pub mod series;
pub mod states;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use anyhow::{Result, bail};
use plotters::chart::{ChartContext, SeriesLabelPosition};
use plotters::coord::CoordTranslate;
use plotters::prelude::{BLACK, Color, DrawingBackend, WHITE};
use plotters::style::FontStyle;

use crate::wire::Estimate;

/// Font family name the figures use (registered by [`register_font`]).
pub const FONT: &str = "sans-serif";
/// Size in pixels of the time-series figures and figure 6.
pub const SIZE: (u32, u32) = (1200, 700);
/// Title font size.
pub const TITLE_FONT: u32 = 26;
/// Axis description font size.
pub const AXIS_FONT: u32 = 20;
/// Tick and legend font size.
pub const TICK_FONT: u32 = 17;

/// Most samples a figure needs; longer runs are thinned by [`thin`].
pub const MAX_POINTS: usize = 4000;

/// The file names [`write_figures`] writes, in order.
pub const FIGURES: [&str; 10] = [
    "fig04_theta.png",
    "fig05_theta_dot.png",
    "fig06_mmae_probabilities.png",
    "fig07_k_alpha.png",
    "fig08_k_beta.png",
    "fig09_theta_id.png",
    "fig10_theta_dot_id.png",
    "fig11_theta_mass50.png",
    "fig12_theta_mass100.png",
    "fig13_ellipses.png",
];

/// Registers the embedded DejaVu Sans as [`FONT`]; safe to call repeatedly.
pub fn register_font() -> Result<()> {
    static DONE: OnceLock<bool> = OnceLock::new();
    let ok = *DONE.get_or_init(|| {
        [
            (FontStyle::Normal, dejavu::sans::regular()),
            (FontStyle::Bold, dejavu::sans::bold()),
        ]
        .into_iter()
        .all(|(style, bytes)| plotters::style::register_font(FONT, style, bytes).is_ok())
    });
    if !ok {
        bail!("the embedded DejaVu Sans font could not be loaded");
    }
    Ok(())
}

/// Draws the series legend at `position` in the style all figures share (set once, here).
pub fn draw_legend<'a, DB, CT>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
) -> Result<()>
where
    DB: DrawingBackend + 'a,
    DB::ErrorType: 'static,
    CT: CoordTranslate,
{
    chart
        .configure_series_labels()
        .position(position)
        .legend_area_size(40)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT, TICK_FONT))
        .draw()?;
    Ok(())
}

/// The estimates of one run with its rider mass.
#[derive(Clone, Copy, Debug)]
pub struct RunRef<'a> {
    /// True rider mass, kg.
    pub mass: f64,
    /// Estimates with `truth` set, in time order.
    pub estimates: &'a [Estimate],
}

/// What the figures are drawn from.
#[derive(Clone, Copy, Debug)]
pub struct FigureInput<'a> {
    /// The run without identification (figures 4, 5, 13).
    pub constant: RunRef<'a>,
    /// The same samples with identification (figures 6-10, 13).
    pub identification: RunRef<'a>,
    /// A light rider with identification (figure 11).
    pub light: RunRef<'a>,
    /// A heavy rider with identification (figure 12).
    pub heavy: RunRef<'a>,
    /// The MMAE's mass grid, kg (class k is `masses[k - 1]`).
    pub masses: &'a [f64],
}

/// Every `k`-th estimate and the last, k chosen so that at most about
/// `max_points` remain: the figures need no more than a pixel's worth.
pub fn thin(estimates: Vec<Estimate>, max_points: usize) -> Vec<Estimate> {
    let n = estimates.len();
    let k = n.div_ceil(max_points.max(1)).max(1);
    if k == 1 {
        return estimates;
    }
    estimates
        .into_iter()
        .enumerate()
        .filter(|(i, _)| i % k == 0 || i + 1 == n)
        .map(|(_, e)| e)
        .collect()
}

/// Writes figures 4-13 into `dir`; returns the paths written.
pub fn write_figures(dir: &Path, input: &FigureInput) -> Result<Vec<PathBuf>> {
    register_font()?;
    std::fs::create_dir_all(dir)?;
    let path = |name: &str| dir.join(name);
    let (c, id) = (input.constant, input.identification);
    let m = c.mass;
    let state_figs = [
        (
            FIGURES[0],
            c,
            0,
            false,
            "Fig. 4: angular position, constant norm bounds",
        ),
        (
            FIGURES[1],
            c,
            1,
            false,
            "Fig. 5: angular velocity, constant norm bounds",
        ),
        (
            FIGURES[5],
            id,
            0,
            true,
            "Fig. 9: angular position, online identification",
        ),
        (
            FIGURES[6],
            id,
            1,
            true,
            "Fig. 10: angular velocity, online identification",
        ),
    ];
    for (name, run, state, mmae, title) in state_figs {
        let title = format!("{title} (M₂ = {m} kg)");
        let fig = states::state_figure(run.estimates, state, title, mmae);
        series::draw(&path(name), &fig)?;
    }
    image::draw(&path(FIGURES[2]), id.estimates, input.masses, id.mass)?;
    for (name, beta, title) in [
        (FIGURES[3], false, "Fig. 7: norm bound k_α from the MMAE"),
        (FIGURES[4], true, "Fig. 8: norm bound k_β from the MMAE"),
    ] {
        let fig = states::norm_bound_figure(id.estimates, beta, format!("{title} (M₂ = {m} kg)"));
        series::draw(&path(name), &fig)?;
    }
    for (name, fig_no, run) in [(FIGURES[7], 11, input.light), (FIGURES[8], 12, input.heavy)] {
        let title = format!(
            "Fig. {fig_no}: angular position and set bounds, M₂ = {} kg, online identification",
            run.mass
        );
        series::draw(&path(name), &states::bounds_figure(run.estimates, title))?;
    }
    ellipse::draw(&path(FIGURES[9]), c.estimates, id.estimates, m)?;
    Ok(FIGURES.iter().map(|n| path(n)).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thin_keeps_first_last_and_at_most_about_max() {
        let es: Vec<Estimate> = (0..10_001)
            .map(|j| Estimate::unbounded(j as f64, None))
            .collect();
        let kept = thin(es.clone(), 4000);
        assert!(kept.len() <= 4001, "{}", kept.len());
        assert_eq!(kept.first().unwrap().t, 0.0);
        assert_eq!(kept.last().unwrap().t, 10_000.0);
        assert_eq!(thin(es[..100].to_vec(), 4000).len(), 100);
    }
}
