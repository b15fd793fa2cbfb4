//! The Estimate of an estimator written straight to JSON, without building
//! an [`Estimate`](super::Estimate): the per-sample path of the server and of
//! `sved replay`. The output is byte for byte what serde_json writes for
//! `Estimate::of` (the readable reference, kept for the tests and the
//! simulator); `tests` below holds the two together. It writes from
//! [`Parts`], borrowed from the estimator or from a copy of its output, any
//! subset of the top-level members (`?fields=`) and notes where each lies.
//! The same code writes CBOR ([`Sink`]: `wire::cbor::estimate`).

use crate::core::Estimator;
use crate::core::ellipsoid;
use crate::core::estimator::{Diagnostics, IdentificationView, IdentifiedBounds, SveView};
use crate::wire::fields::{Field, Fields, Members};

mod sink;

use sink::Json;
pub use sink::Sink;

fn finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// Appends the Estimate of `est`'s current state (docs/estimator.md section 6) to
/// `out`, with `truth` as its `truth` field if given: the same bytes as
/// `serde_json::to_writer(&Estimate::of(est))` with that truth.
pub fn write_estimate(est: &Estimator, truth: Option<&[f64]>, out: &mut String) {
    write_stamped(est, Stamp::default(), truth, out);
}

/// Where an estimate stands in its session's stream: its `seq`, and the seq
/// of the estimate it revises (a late sample re-applied the later ones).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Stamp {
    /// 1, 2, ... gapless per session; none outside a session.
    pub seq: Option<u64>,
    /// The seq of the estimate this one replaces.
    pub revises: Option<u64>,
}

impl Stamp {
    /// The stamp of estimate `seq` of a session.
    pub fn seq(seq: u64) -> Self {
        Self {
            seq: Some(seq),
            revises: None,
        }
    }
}

/// What an Estimate is written from: an estimator's state as it stands, or
/// a copy of it kept for later ([`Output`](super::output::Output)), and the
/// estimate's stamp and true state.
#[derive(Clone, Copy, Debug)]
pub struct Parts<'a> {
    /// Its seq and the seq it revises.
    pub stamp: Stamp,
    /// The sample's time.
    pub t: f64,
    /// The set.
    pub sve: SveView<'a>,
    /// Identification, if the model has it.
    pub identification: Option<IdentificationView<'a>>,
    /// Whether the gate set the sample aside, if the model has a gate.
    pub gated: Option<bool>,
    /// Diagnostics, if the session asked for them.
    pub diagnostics: Option<&'a Diagnostics>,
    /// The true state (a simulation's).
    pub truth: Option<&'a [f64]>,
}

impl<'a> Parts<'a> {
    /// The parts of `est`'s estimate as it stands.
    pub fn of(est: &'a Estimator, stamp: Stamp, truth: Option<&'a [f64]>) -> Self {
        Self {
            stamp,
            t: est.t(),
            sve: est.sve_view(),
            identification: est.identification(),
            gated: est.has_gate().then(|| est.gated()),
            diagnostics: est.diagnostics(),
            truth,
        }
    }
}

/// [`write_estimate`] with the estimate's `seq` and `revises` first, as
/// serde writes an [`Estimate`](super::Estimate) that has them; where each
/// of its members lies in the text appended.
pub fn write_stamped(
    est: &Estimator,
    stamp: Stamp,
    truth: Option<&[f64]>,
    out: &mut String,
) -> Members {
    write_parts(&Parts::of(est, stamp, truth), Fields::ALL, out)
}

/// Appends the members `fields` of the Estimate of `parts` to `out`, the
/// others never written: the same bytes as [`select`](super::fields::select)
/// of the whole Estimate, as serde writes that subset. Where each member
/// lies in what was appended.
pub fn write_parts(parts: &Parts, fields: Fields, out: &mut String) -> Members {
    let mut w = Json::new(out, fields);
    write_to(&mut w, parts);
    w.members
}

/// Writes the Estimate of `parts` to `w`, the members `w.fields()` only.
pub fn write_to<S: Sink>(w: &mut S, parts: &Parts) {
    let sve = parts.sve;
    let n = sve.centre.len();
    w.begin();
    if let Some(seq) = parts.stamp.seq
        && w.member(Field::Seq)
    {
        w.int(seq);
    }
    if let Some(revises) = parts.stamp.revises
        && w.member(Field::Revises)
    {
        w.int(revises);
    }
    if w.member(Field::T) {
        w.num(parts.t);
    }
    if sve.verifiable && finite(sve.centre) && finite(sve.p) {
        write_set(w, &sve, n);
    } else {
        use Field::*;
        w.nulls(&[Centre, P, Rho, Shape, Bounds, SemiAxes, Axes, Volume]);
        w.literal(Realizable, false);
        w.literal(Verifiable, false);
    }
    if let Some(id) = &parts.identification {
        write_identification(w, id, n);
    }
    if let Some(gated) = parts.gated {
        w.literal(Field::Gated, gated);
    }
    if let Some(d) = parts.diagnostics
        && w.member(Field::Diagnostics)
    {
        write_diagnostics(w, d);
    }
    if let Some(x) = parts.truth
        && w.member(Field::Truth)
    {
        w.list(x.len(), |i| x[i]);
    }
    w.end();
}

/// The members of a bounded set, `centre` to `verifiable`.
fn write_set<S: Sink>(w: &mut S, sve: &SveView, n: usize) {
    let (c, p) = (sve.centre, sve.p);
    let scale = sve.d + sve.rho;
    let half = scale.max(0.0);
    if w.member(Field::Centre) {
        w.list(n, |i| c[i]);
    }
    if w.member(Field::P) {
        w.rows(n, |i, j| p[i + j * n]);
    }
    if w.member(Field::Rho) {
        w.num(sve.rho);
    }
    let shape_finite = p.iter().all(|v| (v * scale).is_finite());
    w.field(
        Field::Shape,
        shape_finite.then_some(|w: &mut S| w.rows(n, |i, j| p[i + j * n] * scale)),
    );
    if w.fields().has(Field::Bounds) {
        let bound = |i: usize, side: f64| c[i] + side * (half * p[i * n + i]).sqrt();
        let bounds_finite = (0..n).all(|i| bound(i, -1.0).is_finite() && bound(i, 1.0).is_finite());
        w.field(
            Field::Bounds,
            bounds_finite.then_some(|w: &mut S| {
                w.array(n);
                for i in 0..n {
                    w.item(i);
                    w.list(2, |k| bound(i, if k == 0 { -1.0 } else { 1.0 }));
                }
                w.end_array();
            }),
        );
    }
    let fields = w.fields();
    if fields.has(Field::SemiAxes) || fields.has(Field::Axes) || fields.has(Field::Volume) {
        write_axes(w, p, scale, n, shape_finite);
    }
    w.literal(Field::Realizable, sve.realizable());
    w.literal(Field::Verifiable, true);
}

/// `semi_axes`, `axes` and `volume` of the set with shape `scale * p`
/// (n x n, column-major); all null when the shape overflowed.
fn write_axes<S: Sink>(w: &mut S, p: &[f64], scale: f64, n: usize, shape_finite: bool) {
    if !shape_finite {
        w.nulls(&[Field::SemiAxes, Field::Axes, Field::Volume]);
    } else if n == 2 {
        let (semi, dirs, volume) =
            ellipsoid::axes2([p[0] * scale, p[1] * scale, p[2] * scale, p[3] * scale]);
        w.field(
            Field::SemiAxes,
            finite(&semi).then_some(|w: &mut S| w.list(2, |i| semi[i])),
        );
        w.field(
            Field::Axes,
            (finite(&dirs[0]) && finite(&dirs[1]))
                .then_some(|w: &mut S| w.rows(2, |i, j| dirs[i][j])),
        );
        if w.member(Field::Volume) {
            w.num(volume);
        }
    } else {
        let shape: Vec<f64> = p.iter().map(|v| v * scale).collect();
        let (semi, dirs, volume) = ellipsoid::axes(n, &shape);
        w.field(
            Field::SemiAxes,
            finite(&semi).then_some(|w: &mut S| w.list(semi.len(), |i| semi[i])),
        );
        w.field(
            Field::Axes,
            (!dirs.is_empty() && dirs.iter().all(|d| finite(d))).then_some(|w: &mut S| {
                w.rows(dirs.len(), |i, j| dirs[i][j]);
            }),
        );
        if w.member(Field::Volume) {
            w.num(volume);
        }
    }
}

/// Member `identification` of either kind, in the field order of
/// [`IdentificationOut`](super::IdentificationOut)'s variants; left out
/// rather than sent with nulls when anything overflowed.
fn write_identification<S: Sink>(w: &mut S, id: &IdentificationView, n: usize) {
    if !w.fields().has(Field::Identification) {
        return;
    }
    let iv = id.interval;
    let interval = [iv.interval.0, iv.interval.1];
    let bounds_finite = match id.bounds {
        IdentifiedBounds::Hts(b) => finite(&[b.alpha, b.beta, b.k_alpha, b.k_beta]),
        IdentifiedBounds::Parametric {
            coefficients,
            half_widths,
        } => finite(coefficients) && finite(half_widths),
    };
    if !(finite(id.probabilities)
        && finite(&[iv.mean, iv.std])
        && finite(&interval)
        && bounds_finite
        && finite(id.mmae_centre)
        && finite(id.mmae_p))
    {
        return;
    }
    let probabilities = id.probabilities;
    if !w.member(Field::Identification) {
        return;
    }
    let (names, entries) = match id.bounds {
        IdentifiedBounds::Hts(_) => (["mass_mean", "mass_std", "mass_interval"], 10),
        IdentifiedBounds::Parametric { .. } => {
            (["parameter_mean", "parameter_std", "parameter_interval"], 8)
        }
    };
    w.object(entries);
    w.key(0, "probabilities");
    w.list(probabilities.len(), |i| probabilities[i]);
    w.key(1, names[0]);
    w.num(iv.mean);
    w.key(2, names[1]);
    w.num(iv.std);
    w.key(3, names[2]);
    w.list(2, |i| interval[i]);
    match id.bounds {
        IdentifiedBounds::Hts(b) => {
            let named = [
                ("alpha", b.alpha),
                ("beta", b.beta),
                ("k_alpha", b.k_alpha),
                ("k_beta", b.k_beta),
            ];
            for (i, (name, v)) in named.into_iter().enumerate() {
                w.key(4 + i, name);
                w.num(v);
            }
        }
        IdentifiedBounds::Parametric {
            coefficients,
            half_widths,
        } => {
            w.key(4, "coefficients");
            w.list(coefficients.len(), |i| coefficients[i]);
            w.key(5, "half_widths");
            w.list(half_widths.len(), |i| half_widths[i]);
        }
    }
    let (mc, mp) = (id.mmae_centre, id.mmae_p);
    w.key(entries - 2, "mmae_centre");
    w.list(mc.len(), |i| mc[i]);
    w.key(entries - 1, "mmae_p");
    w.rows(n, |i, j| mp[i + j * n]);
    w.end_object();
}

/// The value of member `diagnostics`, in the field order of
/// [`DiagnosticsOut`](super::DiagnosticsOut).
fn write_diagnostics<S: Sink>(w: &mut S, d: &Diagnostics) {
    w.object(5);
    w.key(0, "innovation");
    w.list(d.innovation.len(), |i| d.innovation[i].unwrap_or(f64::NAN));
    w.key(1, "energy");
    w.num(d.energy.unwrap_or(f64::NAN));
    w.key(2, "budget");
    w.num(d.budget);
    w.key(3, "budget_share");
    w.num(d.budget_share().unwrap_or(f64::NAN));
    w.key(4, "log_likelihoods");
    match d.log_likelihoods() {
        Some(ll) => w.list(ll.len(), |i| ll[i]),
        None => w.null(),
    }
    w.end_object();
}

#[cfg(test)]
pub(crate) mod tests {
    use super::{Stamp, write_stamped};
    use crate::core::{Estimator, Measurement};
    use crate::wire::fields::{ESTIMATE_FIELDS, Fields, select};
    use crate::wire::{Estimate, ModelSpec};

    /// Numbers at the edges of their formats: zeros, subnormals, extremes,
    /// the longest digits, and what JSON writes as null.
    pub(crate) const EDGE_NUMBERS: [f64; 14] = [
        0.0,
        -0.0,
        1.0,
        -1.5,
        5e-324,
        f64::MIN_POSITIVE,
        f64::MAX,
        f64::MIN,
        -1.2345678901234567e-308,
        123456789012345680.0,
        0.1 + 0.2,
        f64::NAN,
        f64::INFINITY,
        f64::NEG_INFINITY,
    ];

    fn estimator(model: &str) -> Estimator {
        Estimator::new(&ModelSpec::from_json(model).expect("model"))
    }

    /// The direct writer against serde_json on the reference Estimate.
    fn same(est: &Estimator) {
        let truth = [0.25, -1e-300];
        for t in [None, Some(&truth[..])] {
            let mut e = Estimate::of(est);
            e.truth = t.map(<[f64]>::to_vec);
            let mut fast = String::new();
            let members = write_stamped(est, Stamp::default(), t, &mut fast);
            assert_eq!(fast, serde_json::to_string(&e).unwrap());
            // Each member where the writer says it is: as a scan finds it.
            for i in 0..ESTIMATE_FIELDS.len() {
                let f = Fields::from_bits(1 << i | 1 << (i * 7 % ESTIMATE_FIELDS.len()));
                let (mut by_members, mut by_scan) = (String::new(), String::new());
                members.select(&fast, f, &mut by_members);
                select(&fast, f, &mut by_scan);
                assert_eq!(by_members, by_scan, "{f}");
            }
        }
    }

    #[test]
    fn matches_serde_on_ordinary_runs() {
        let hts = r#"{"kind":"hts"}"#;
        let hts_id = r#"{"kind":"hts","identification":{}}"#;
        let linear3 = r#"{"kind":"linear","a":[[0,1,0],[0,0,1],[-1,-2,-3]],
            "b1":[[0],[0],[1]],"c":[[1,0,0]],"q":[[1]],"r":[[1]],
            "p0":[[1,0,0],[0,1,0],[0,0,1]],"x0":[0,0,0]}"#;
        let gated = r#"{"kind":"hts","identification":{},"gate":{"budget_share":0.01}}"#;
        let sensors = r#"{"kind":"linear","a":[[0,1],[-1,0]],"b1":[[0],[1]],"c":[[1,0]],
            "q":[[1]],"r":[[1]],"p0":[[1,0],[0,1]],"x0":[0,0],"gate":{"budget_share":0.5},
            "sensors":[{"name":"v","c":[[0,1]],"r":[[4]]}]}"#;
        for (model, ny, u, diagnostics) in [
            (hts, 2, Some(&[0.1][..]), false),
            (hts_id, 2, Some(&[0.1][..]), false),
            (linear3, 1, None, false),
            (hts_id, 2, Some(&[0.1][..]), true),
            (gated, 2, Some(&[0.1][..]), true),
            (sensors, 2, None, true),
            (linear3, 1, None, true),
        ] {
            let mut est = estimator(model);
            est.set_diagnostics(diagnostics);
            same(&est);
            for k in 1..=300 {
                let t = 0.01 * k as f64;
                let y: Vec<Option<f64>> =
                    (0..ny).map(|i| Some(0.1 * (t + i as f64).sin())).collect();
                est.step(&Measurement { t, y: &y, u }).expect("step");
                same(&est);
            }
        }
    }

    use super::Sink;

    fn written(write: impl FnOnce(&mut super::Json)) -> String {
        let mut out = String::from("x");
        let mut w = super::Json::new(&mut out, crate::wire::fields::Fields::ALL);
        write(&mut w);
        out
    }

    #[test]
    fn numbers_of_every_length_as_serde_writes_them() {
        for v in EDGE_NUMBERS {
            let expected = format!("x{}", serde_json::to_string(&v).unwrap());
            assert_eq!(written(|w| w.num(v)), expected, "{v:e}");
        }
    }

    proptest::proptest! {
        #[test]
        fn any_number_as_serde_writes_it(bits in proptest::prelude::any::<u64>()) {
            let v = f64::from_bits(bits);
            let expected = format!("x{}", serde_json::to_string(&v).unwrap());
            proptest::prop_assert_eq!(written(|w| w.num(v)), expected);
        }

        #[test]
        fn matrices_as_serde_writes_them(
            n in 1usize..6,
            entries in proptest::collection::vec(-1e3f64..1e3, 36),
            symmetric in proptest::prelude::any::<bool>(),
        ) {
            let at = |i: usize, j: usize| {
                let (i, j) = if symmetric && j < i { (j, i) } else { (i, j) };
                entries[i * 6 + j]
            };
            let rows: Vec<Vec<f64>> = (0..n).map(|i| (0..n).map(|j| at(i, j)).collect()).collect();
            let expected = format!("x{}", serde_json::to_string(&rows).unwrap());
            proptest::prop_assert_eq!(written(|w| w.rows(n, at)), expected);
        }
    }

    #[test]
    fn matches_serde_on_an_escaped_set() {
        // p' = 1 + 100 p^2 escapes in finite time: every set number is null.
        let mut est = estimator(
            r#"{"kind":"linear","a":[[0]],"b1":[[1]],"k":[[10]],"c":[[1]],"q":[[1]],
                "r":[[1]],"p0":[[1]],"x0":[0.5],"d":1}"#,
        );
        for k in 1..=20 {
            est.step(&Measurement {
                t: 0.01 * k as f64,
                y: &[],
                u: None,
            })
            .expect("step");
            same(&est);
        }
        assert!(!est.sve_view().verifiable);
    }
}
