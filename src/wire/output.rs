//! An estimator's output at one sample, copied out of it (one allocation of
//! numbers, no text) so that its Estimate can be written later, or only the
//! members a client asked for, or never: what the server holds for each
//! estimate until a reader needs its JSON.

use crate::core::Estimator;
use crate::core::estimator::{Diagnostics, IdentificationView, IdentifiedBounds, SveView};
use crate::core::identification::{NormBounds, ParameterInterval};
use crate::wire::estimate_json::{Parts, Stamp};

/// What identification's view holds besides its numbers.
#[derive(Clone, Debug)]
struct Identified {
    interval: ParameterInterval,
    /// The HTS's bounds; none for a parametric model (its coefficients and
    /// half-widths are among the numbers).
    hts: Option<NormBounds>,
    /// How many filters (probabilities, grid points) and terms.
    filters: usize,
    terms: usize,
}

/// The owned copy of [`Parts`]: the same estimate, written the same way.
#[derive(Clone, Debug)]
pub struct Output {
    stamp: Stamp,
    t: f64,
    rho: f64,
    d: f64,
    verifiable: bool,
    /// The state's dimension.
    n: usize,
    /// centre, P; then with identification the probabilities, the grid,
    /// (a parametric model's) coefficients and half-widths, the MMAE's
    /// centre and P; then the true state.
    numbers: Box<[f64]>,
    identified: Option<Identified>,
    gated: Option<bool>,
    diagnostics: Option<Box<Diagnostics>>,
    truth: Option<usize>,
}

impl Output {
    /// A copy of what [`Parts::of`] would borrow of `est`.
    pub fn of(est: &Estimator, stamp: Stamp, truth: Option<&[f64]>) -> Self {
        let parts = Parts::of(est, stamp, truth);
        let sve = parts.sve;
        let id = parts.identification.as_ref();
        let none: &[f64] = &[];
        let (c, h) = id.map_or((none, none), terms);
        let (probabilities, grid, mmae_centre, mmae_p) = id
            .map_or((none, none, none, none), |id| {
                (id.probabilities, id.grid, id.mmae_centre, id.mmae_p)
            });
        // In the order `parts` takes them back; `concat` sizes the one
        // allocation from the slices it copies.
        let numbers = [
            sve.centre,
            sve.p,
            probabilities,
            grid,
            c,
            h,
            mmae_centre,
            mmae_p,
            truth.unwrap_or(none),
        ]
        .concat();
        let identified = id.map(|id| Identified {
            interval: *id.interval,
            hts: match id.bounds {
                IdentifiedBounds::Hts(b) => Some(*b),
                IdentifiedBounds::Parametric { .. } => None,
            },
            filters: id.probabilities.len(),
            terms: c.len(),
        });
        Self {
            stamp,
            t: parts.t,
            rho: sve.rho,
            d: sve.d,
            verifiable: sve.verifiable,
            n: sve.centre.len(),
            numbers: numbers.into_boxed_slice(),
            identified,
            gated: parts.gated,
            diagnostics: parts.diagnostics.map(|d| Box::new(d.clone())),
            truth: truth.map(<[f64]>::len),
        }
    }

    /// How many numbers the copy holds for a state of dimension `n`,
    /// `filters` MMAE filters (0: no identification), `coefficients`
    /// identified coefficients (0 for the HTS) and a true state or not.
    pub const fn count(n: usize, filters: usize, coefficients: usize, truth: bool) -> usize {
        let identified = if filters > 0 {
            2 * filters + 2 * coefficients + n + n * n
        } else {
            0
        };
        n + n * n + identified + if truth { n } else { 0 }
    }

    /// Its stamp.
    pub fn stamp(&self) -> Stamp {
        self.stamp
    }

    /// The parts to write it from, borrowed from the copy.
    pub fn parts(&self) -> Parts<'_> {
        let n = self.n;
        let (centre, rest) = self.numbers.split_at(n);
        let (p, mut rest) = rest.split_at(n * n);
        let mut take = |len: usize| {
            let (head, tail) = rest.split_at(len);
            rest = tail;
            head
        };
        let identification = self.identified.as_ref().map(|id| {
            let probabilities = take(id.filters);
            let grid = take(id.filters);
            let coefficients = take(id.terms);
            let half_widths = take(id.terms);
            IdentificationView {
                probabilities,
                grid,
                interval: &id.interval,
                bounds: match &id.hts {
                    Some(b) => IdentifiedBounds::Hts(b),
                    None => IdentifiedBounds::Parametric {
                        coefficients,
                        half_widths,
                    },
                },
                mmae_centre: take(n),
                mmae_p: take(n * n),
            }
        });
        let truth = self.truth.map(&mut take);
        Parts {
            stamp: self.stamp,
            t: self.t,
            sve: SveView {
                centre,
                p,
                rho: self.rho,
                d: self.d,
                verifiable: self.verifiable,
            },
            identification,
            gated: self.gated,
            diagnostics: self.diagnostics.as_deref(),
            truth,
        }
    }
}

/// A parametric model's coefficients and half-widths (none for the HTS).
fn terms<'a>(id: &IdentificationView<'a>) -> (&'a [f64], &'a [f64]) {
    match id.bounds {
        IdentifiedBounds::Hts(_) => (&[], &[]),
        IdentifiedBounds::Parametric {
            coefficients,
            half_widths,
        } => (coefficients, half_widths),
    }
}

#[cfg(test)]
mod tests {
    use super::Output;
    use crate::wire::cbor::{json_to_cbor, write_cbor};
    use crate::wire::estimate_json::{Parts, write_parts, write_stamped};
    use crate::wire::fields::tests::estimator_runs;
    use crate::wire::fields::{Fields, select};

    #[test]
    fn a_copy_writes_what_the_estimator_writes_for_every_selection_in_either_encoding() {
        let mut some = vec![Fields::ALL, Fields::NONE];
        some.extend((0..17).map(|i| Fields::from_bits(1 << i)));
        some.push(Fields::parse("t,centre,bounds,realizable,verifiable").expect("parses"));
        some.extend((1..40u32).map(|k| Fields::from_bits(k.wrapping_mul(0x9e37_79b9) >> 7)));
        let mut count = 0;
        estimator_runs(|est, stamp, truth| {
            let copy = Output::of(est, stamp, truth);
            assert_eq!(copy.stamp(), stamp);
            let (filters, coefficients) =
                (copy.identified.as_ref()).map_or((0, 0), |id| (id.filters, id.terms));
            let held = Output::count(copy.n, filters, coefficients, truth.is_some());
            assert_eq!(copy.numbers.len(), held);
            let mut whole = String::new();
            write_stamped(est, stamp, truth, &mut whole);
            for &f in &some {
                let (mut direct, mut copied, mut cut) =
                    (String::new(), String::new(), String::new());
                let a = write_parts(&Parts::of(est, stamp, truth), f, &mut direct);
                let b = write_parts(&copy.parts(), f, &mut copied);
                // Written alone, the members are those cut from the whole
                // (which the select tests hold to serde's of the subset).
                select(&whole, f, &mut cut);
                assert_eq!(direct, cut, "{f}");
                assert_eq!(copied, direct, "{f}");
                assert_eq!(a, b);
                // Its CBOR, written from either, is the transcoded JSON's.
                let (mut transcoded, mut from_est, mut from_copy) = (vec![], vec![], vec![]);
                json_to_cbor(&direct, &mut transcoded).expect("the writer's JSON");
                write_cbor(&Parts::of(est, stamp, truth), f, &mut from_est);
                write_cbor(&copy.parts(), f, &mut from_copy);
                assert_eq!(from_est, transcoded, "{f}");
                assert_eq!(from_copy, transcoded, "{f}");
            }
            count += 1;
        });
        assert!(count > 100, "{count} estimates");
    }
}
