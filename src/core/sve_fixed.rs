//! The dynamic-size SVE of a linear or parametric model, run on fixed-size
//! matrices when it is small. The flow and the jump are the generic ones of
//! [`super::sve`], instantiated for n = 1..=6 states: the state, the flow's
//! matrices and the jump's terms are copied onto the stack, the step runs
//! unrolled, and the result is copied back. For n = 2 this is about seven
//! times fewer instructions per flow derivative than the same code on
//! dynamic matrices (callgrind, `cargo bench --bench parametric`).

use nalgebra::{Const, DVector, Dyn, OMatrix, OVector};

use super::inspection::Inspection;
use super::sve::{Integrator, IntervalInput, JumpTerms, Sve, SveError, SveParams, SveWork};

/// Largest state dimension run on fixed-size matrices.
pub const MAX_FIXED: usize = 6;

/// The estimator's per-sample SVE work for a dynamic-size SVE: propagate
/// over `dt`, then the jump of `terms` (looked at first with `look`);
/// returns the RK4 steps taken. On an error `sve` is unchanged.
#[allow(clippy::too_many_arguments)]
pub fn propagate_and_jump(
    sve: &mut Sve<Dyn>,
    params: &SveParams<Dyn>,
    input: &IntervalInput<Dyn>,
    dt: f64,
    integrator: &Integrator,
    terms: &JumpTerms<Dyn>,
    look: Option<&mut Inspection<Dyn>>,
    work: &mut SveWork<Dyn>,
) -> Result<u32, SveError> {
    macro_rules! fixed {
        ($($n:literal)*) => {
            match sve.xhat.len() {
                $($n => on_stack::<$n>(sve, params, input, dt, integrator, terms, look),)*
                _ => {
                    let steps = sve.propagate(params, input, dt, integrator, work)?;
                    match look {
                        Some(look) => sve.inspect_and_jump(terms, look, work),
                        None => sve.jump(terms, work),
                    }
                    Ok(steps)
                }
            }
        };
    }
    fixed!(1 2 3 4 5 6)
}

fn on_stack<const N: usize>(
    sve: &mut Sve<Dyn>,
    params: &SveParams<Dyn>,
    input: &IntervalInput<Dyn>,
    dt: f64,
    integrator: &Integrator,
    terms: &JumpTerms<Dyn>,
    look: Option<&mut Inspection<Dyn>>,
) -> Result<u32, SveError> {
    let mat = |m: &OMatrix<f64, Dyn, Dyn>| {
        OMatrix::<f64, Const<N>, Const<N>>::from_column_slice(m.as_slice())
    };
    let vec = |v: &DVector<f64>| OVector::<f64, Const<N>>::from_column_slice(v.as_slice());
    let mut fixed = Sve {
        p: mat(&sve.p),
        xhat: vec(&sve.xhat),
        rho: sve.rho,
        d: sve.d,
        verifiable: sve.verifiable,
    };
    let params = SveParams::new(mat(&params.a), mat(&params.s), mat(&params.t))
        .with_forgetting(params.lambda);
    let input = IntervalInput {
        b: vec(&input.b),
        kg: vec(&input.kg),
        gg: input.gg,
    };
    let fix = |t: &JumpTerms<Dyn>| JumpTerms {
        h_mat: mat(&t.h_mat),
        h_vec: vec(&t.h_vec),
        c: t.c,
    };
    let terms = fix(terms);
    let mut work = SveWork::for_sve(&fixed);
    let steps = fixed.propagate(&params, &input, dt, integrator, &mut work)?;
    match look {
        Some(look) => {
            let mut on = Inspection {
                measurement: fix(&look.measurement),
                without: fix(&look.without),
                measured: look.measured,
                gate: look.gate,
                xhat_minus: OVector::<f64, Const<N>>::zeros(),
                energy: None,
                budget: 0.0,
                gated: false,
            };
            fixed.inspect_and_jump(&terms, &mut on, &mut work);
            look.xhat_minus.copy_from_slice(on.xhat_minus.as_slice());
            look.energy = on.energy;
            look.budget = on.budget;
            look.gated = on.gated;
        }
        None => fixed.jump(&terms, &mut work),
    }
    sve.p.copy_from_slice(fixed.p.as_slice());
    sve.xhat.copy_from_slice(fixed.xhat.as_slice());
    sve.rho = fixed.rho;
    sve.verifiable = fixed.verifiable;
    Ok(steps)
}
