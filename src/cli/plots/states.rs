//! The time-series figures of the paper built from estimates: the states
//! with the SVE's centre and bounds (figures 4, 5, 9-12) and the identified
//! norm bounds k_alpha, k_beta (figures 7, 8).

use plotters::prelude::*;
use plotters::style::full_palette::GREEN_700;

use super::series::{Line, Stroke, TimeFigure};
use crate::wire::Estimate;

/// Name and unit of each HTS state.
const STATES: [(&str, &str); 2] = [
    ("angular position θ", "rad"),
    ("angular velocity dθ/dt", "rad/s"),
];

/// Polylines of `value` over time; a sample without a value starts a new one.
pub fn pieces(es: &[Estimate], value: impl Fn(&Estimate) -> Option<f64>) -> Vec<Vec<(f64, f64)>> {
    let mut out = Vec::new();
    let mut cur = Vec::new();
    for e in es {
        match value(e).filter(|v| v.is_finite()) {
            Some(v) => cur.push((e.t, v)),
            None if !cur.is_empty() => out.push(std::mem::take(&mut cur)),
            None => {}
        }
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

/// Time before which the bounds do not set the y range: they start wide.
fn settle(es: &[Estimate]) -> f64 {
    let t_end = es.last().map_or(0.0, |e| e.t);
    (0.1 * t_end).min(0.5)
}

fn bounds_line(es: &[Estimate], state: usize) -> Line {
    let bound = |side: usize| {
        move |e: &Estimate| {
            e.bounds
                .as_ref()
                .and_then(|b| b.get(state))
                .map(|b| b[side])
        }
    };
    let mut lines = pieces(es, bound(0));
    lines.extend(pieces(es, bound(1)));
    Line {
        label: "set bounds".into(),
        colour: BLACK,
        stroke: Stroke::Solid,
        width: 2,
        pieces: lines,
        transient: true,
    }
}

fn truth_line(es: &[Estimate], state: usize, colour: RGBColor) -> Line {
    Line {
        label: "true state".into(),
        colour,
        stroke: Stroke::Solid,
        width: 3,
        pieces: pieces(es, |e| e.truth.as_ref()?.get(state).copied()),
        transient: false,
    }
}

/// Figures 4, 5 (`mmae` false) and 9, 10 (`mmae` true): the true state
/// (blue), the SVE centre (red, dashed), the set bounds (black) and, with
/// `mmae`, the MMAE estimate (green).
pub fn state_figure(es: &[Estimate], state: usize, title: String, mmae: bool) -> TimeFigure {
    let (name, unit) = STATES[state];
    labelled_state_figure(es, state, format!("{name} ({unit})"), title, mmae)
}

/// [`state_figure`] for any model's state `state`, its axis labelled `y_label`.
pub fn labelled_state_figure(
    es: &[Estimate],
    state: usize,
    y_label: String,
    title: String,
    mmae: bool,
) -> TimeFigure {
    let mut lines = vec![bounds_line(es, state), truth_line(es, state, BLUE)];
    if mmae {
        lines.push(Line {
            label: "MMAE estimate".into(),
            colour: GREEN_700,
            stroke: Stroke::Solid,
            width: 2,
            pieces: pieces(es, |e| {
                e.identification.as_ref()?.mmae_centre().get(state).copied()
            }),
            transient: false,
        });
    }
    lines.push(Line {
        label: "SVE centre".into(),
        colour: RED,
        stroke: Stroke::Dashed,
        width: 2,
        pieces: pieces(es, |e| e.centre.as_ref()?.get(state).copied()),
        transient: false,
    });
    TimeFigure {
        title,
        y_label,
        lines,
        settle: settle(es),
        legend: SeriesLabelPosition::UpperRight,
    }
}

/// Figures 11, 12: the true angle (blue, as in every figure) and the set bounds (black).
pub fn bounds_figure(es: &[Estimate], title: String) -> TimeFigure {
    let (name, unit) = STATES[0];
    TimeFigure {
        title,
        y_label: format!("{name} ({unit})"),
        lines: vec![bounds_line(es, 0), truth_line(es, 0, BLUE)],
        settle: settle(es),
        legend: SeriesLabelPosition::UpperRight,
    }
}

/// Figures 7 (`beta` false: k_alpha, 1/s^2) and 8 (`beta` true: k_beta,
/// shown in 1e-4 / (kg m)).
pub fn norm_bound_figure(es: &[Estimate], beta: bool, title: String) -> TimeFigure {
    let (label, y_label, scale) = if beta {
        ("k_β", "norm bound k_β (10⁻⁴ /(kg·m))", 1e4)
    } else {
        ("k_α", "norm bound k_α (1/s²)", 1.0)
    };
    let value = move |e: &Estimate| {
        let id = e.identification.as_ref()?.hts()?;
        Some(scale * if beta { id.k_beta } else { id.k_alpha })
    };
    TimeFigure {
        title,
        y_label: y_label.into(),
        lines: vec![Line {
            label: label.into(),
            colour: BLUE,
            stroke: Stroke::Solid,
            width: 2,
            pieces: pieces(es, value),
            transient: false,
        }],
        settle: 0.0,
        legend: SeriesLabelPosition::UpperRight,
    }
}

/// A parametric model's half-widths h_k over time, one line per term (the
/// uncertainty identification leaves on each coefficient).
pub fn half_width_figure(es: &[Estimate], terms: &[String], title: String) -> TimeFigure {
    let colours = [BLUE, RED, GREEN_700, BLACK, MAGENTA, CYAN];
    let lines = terms
        .iter()
        .enumerate()
        .map(|(k, label)| Line {
            label: label.clone(),
            colour: colours[k % colours.len()],
            stroke: if k < colours.len() {
                Stroke::Solid
            } else {
                Stroke::Dashed
            },
            width: 2,
            pieces: pieces(es, |e| {
                e.identification
                    .as_ref()?
                    .parametric()?
                    .half_widths
                    .get(k)
                    .copied()
            }),
            transient: false,
        })
        .collect();
    TimeFigure {
        title,
        y_label: "half-width h_k of the coefficient".into(),
        lines,
        settle: 0.0,
        legend: SeriesLabelPosition::UpperRight,
    }
}
