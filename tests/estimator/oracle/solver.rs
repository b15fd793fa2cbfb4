//! The oracle itself: w piecewise constant on a grid holding every sample
//! instant, the state and the integral of |Kx + Gu|^2 exact on each step
//! (matrix exponentials, Van Loan), one dense KKT solve for the minimum.

use super::*;

// ------------------------------------------------------------ the oracle

/// Accumulates J(z) = z'Hz - 2 g'z + c from terms (Lz + l)'W(Lz + l).
struct Cost {
    h: DMatrix<f64>,
    g: DVector<f64>,
    c: f64,
}

impl Cost {
    /// Adds (L z + l)'W(L z + l), L restricted to its first `active` columns
    /// (all later columns of L are zero).
    fn add(&mut self, l_mat: &DMatrix<f64>, l_vec: &DVector<f64>, w: &DMatrix<f64>, active: usize) {
        let la = l_mat.columns(0, active);
        let wl = w * la;
        let mut hv = self.h.view_mut((0, 0), (active, active));
        hv += la.transpose() * &wl;
        let wlv = w * l_vec;
        let mut gv = self.g.rows_mut(0, active);
        gv -= la.transpose() * &wlv;
        self.c += l_vec.dot(&wlv);
    }
}

/// Exact one-step maps for step h with u, w held: x+ = Phi x + Gu u + Gw w,
/// and S with int_0^h e^{lambda t} |K x + G u|^2 dt = [x; u; w]' S [x; u; w]
/// (the discounted IQC of docs/estimator.md section 7 weighs the step by
/// e^{-lambda (s - t_k)} e^{lambda t}; lambda = 0 is the plain integral).
struct StepMaps {
    phi: DMatrix<f64>,
    gu: DMatrix<f64>,
    gw: DMatrix<f64>,
    s: DMatrix<f64>,
}

fn step_maps(sys: &LinearSystem, h: f64, lambda: f64) -> StepMaps {
    let n = sys.states();
    let m = sys.controls();
    let r = sys.b1.ncols();
    let q = sys.k.nrows();
    let na = n + m + r;
    // Augmented generator of xi = (x, u, w) with u' = w' = 0.
    let mut at = DMatrix::<f64>::zeros(na, na);
    at.view_mut((0, 0), (n, n)).copy_from(&sys.a);
    at.view_mut((0, n), (n, m)).copy_from(&sys.b2);
    at.view_mut((0, n + m), (n, r)).copy_from(&sys.b1);
    // z = Hz xi, Hz = [K, G, 0].
    let mut hz = DMatrix::<f64>::zeros(q, na);
    if q > 0 {
        hz.view_mut((0, 0), (q, n)).copy_from(&sys.k);
        hz.view_mut((0, n), (q, m)).copy_from(&sys.g);
    }
    let hh = hz.transpose() * &hz;
    // Van Loan with Al = At + lambda/2 I (then e^{lambda t} xi'H xi = zeta'H zeta,
    // zeta = e^{lambda t / 2} xi, zeta' = Al zeta):
    // exp([[-Al', Hz'Hz], [0, Al]] h) = [[., F12], [0, F22]],
    // F22 = exp(Al h) = e^{lambda h / 2} exp(At h), int_0^h exp(Al' t) Hz'Hz exp(Al t) dt = F22' F12.
    let al = &at + DMatrix::<f64>::identity(na, na) * (0.5 * lambda);
    let mut vl = DMatrix::<f64>::zeros(2 * na, 2 * na);
    vl.view_mut((0, 0), (na, na))
        .copy_from(&(-al.transpose() * h));
    vl.view_mut((0, na), (na, na)).copy_from(&(&hh * h));
    vl.view_mut((na, na), (na, na)).copy_from(&(&al * h));
    let f = expm(&vl);
    let f12 = f.view((0, na), (na, na)).into_owned();
    let f22 = f.view((na, na), (na, na)).into_owned();
    let s = f22.transpose() * f12;
    let f22 = f22 * (-0.5 * lambda * h).exp();
    StepMaps {
        phi: f22.view((0, 0), (n, n)).into_owned(),
        gu: f22.view((0, n), (n, m)).into_owned(),
        gw: f22.view((0, n + m), (n, r)).into_owned(),
        s: (&s + s.transpose()) * 0.5,
    }
}

/// Grid steps of each interval (t_{j-1}, t_j]: base(j) * refine, base(j) from h_base.
fn grid_steps(case: &Case, h_base: f64, refine: usize) -> Vec<usize> {
    let mut last = case.sys.t0;
    case.events
        .iter()
        .map(|ev| {
            let dt = ev.t - last;
            last = ev.t;
            if dt <= 0.0 {
                0
            } else {
                ((dt / h_base).round() as usize).max(1) * refine
            }
        })
        .collect()
}

/// The discretised value function at the last sample, via one KKT solve.
/// With forgetting, every term of the cost is discounted to the last sample
/// time s by e^{-lambda (s - t)} (docs/estimator.md section 7), exactly: the
/// initial term and the samples by their own times, each grid step's
/// integrals by the Van Loan weight of [`step_maps`] and the closed form
/// int_0^h e^{lambda t} dt of its w'Qw.
pub(super) fn oracle(case: &Case, h_base: f64, refine: usize) -> Quadratic {
    let sys = &case.sys;
    let lambda = sys.forgetting;
    let horizon = case.events.last().map_or(sys.t0, |ev| ev.t);
    let discount = |t: f64| (-lambda * (horizon - t)).exp();
    let n = sys.states();
    let m = sys.controls();
    let r = sys.b1.ncols();
    let p = sys.outputs();
    let steps = grid_steps(case, h_base, refine);
    let total_steps: usize = steps.iter().sum();
    let missing: usize = case
        .events
        .iter()
        .map(|ev| {
            if ev.y.is_empty() {
                0
            } else {
                ev.y.iter().filter(|v| v.is_none()).count()
            }
        })
        .sum();
    let dim = n + r * total_steps + missing;
    let mut cost = Cost {
        h: DMatrix::zeros(dim, dim),
        g: DVector::zeros(dim),
        c: 0.0,
    };
    // x_k = X z + xc.
    let mut xm = DMatrix::<f64>::zeros(n, dim);
    xm.view_mut((0, 0), (n, n)).fill_with_identity();
    let mut xc = DVector::<f64>::zeros(n);
    let mut active = n;

    // Initial term (x(0) - x0)'N(x(0) - x0).
    let nmat = spd_inverse(&sys.p0) * discount(sys.t0);
    cost.add(&xm, &(-&sys.x0), &nmat, active);

    let kd = sys.kd.clone();
    let gd = sys.gd.clone();
    let na = n + m + r;
    let mut u = DVector::<f64>::zeros(m);
    let mut last = sys.t0;
    for (j, ev) in case.events.iter().enumerate() {
        // Flow over (last, t_j] with the held control.
        let k_j = steps[j];
        if k_j > 0 {
            let h = (ev.t - last) / k_j as f64;
            let maps = step_maps(sys, h, lambda);
            // int_0^h e^{lambda t} dt.
            let w_int = if lambda > 0.0 {
                (lambda * h).exp_m1() / lambda
            } else {
                h
            };
            for step in 0..k_j {
                let weight = discount(last + step as f64 * h);
                let neg_s = &maps.s * -weight;
                let wq = &sys.q * (w_int * weight);
                let wcol = active;
                active += r;
                // xi = (x_k, u, w_k) = L z + l.
                let mut l_mat = DMatrix::<f64>::zeros(na, dim);
                l_mat
                    .view_mut((0, 0), (n, active))
                    .copy_from(&xm.columns(0, active));
                for i in 0..r {
                    l_mat[(n + m + i, wcol + i)] = 1.0;
                }
                let mut l_vec = DVector::<f64>::zeros(na);
                l_vec.rows_mut(0, n).copy_from(&xc);
                l_vec.rows_mut(n, m).copy_from(&u);
                cost.add(&l_mat, &l_vec, &neg_s, active);
                // h w_k'Q w_k.
                let wsel = l_mat.rows(n + m, r).into_owned();
                cost.add(&wsel, &DVector::zeros(r), &wq, active);
                // x_{k+1} = Phi x_k + Gu u + Gw w_k.
                let mut next = &maps.phi * &xm;
                for i in 0..r {
                    let mut col = next.column_mut(wcol + i);
                    col += maps.gw.column(i);
                }
                xm = next;
                xc = &maps.phi * &xc + &maps.gu * &u;
            }
        }
        last = ev.t;
        u = ev.u.clone();
        // Measurement term: v_i = y_i - C_i x for observed i, free for missing i.
        if !ev.y.is_empty() {
            let mut l_mat = DMatrix::<f64>::zeros(p, dim);
            let mut l_vec = DVector::<f64>::zeros(p);
            for (i, yi) in ev.y.iter().enumerate() {
                match yi {
                    Some(y) => {
                        let row = -(sys.c.row(i) * &xm);
                        l_mat.row_mut(i).copy_from(&row);
                        l_vec[i] = y - (sys.c.row(i) * &xc)[0];
                    }
                    None => {
                        l_mat[(i, active)] = 1.0;
                        active += 1;
                    }
                }
            }
            cost.add(&l_mat, &l_vec, &(&sys.r * discount(ev.t)), active);
        }
        // Discrete uncertainty output: -|Kd x + Gd u_j|^2.
        if let (Some(kd), Some(gd)) = (&kd, &gd) {
            let qd = kd.nrows();
            let l_mat = kd * &xm;
            let l_vec = kd * &xc + gd * &u;
            let weight = -discount(ev.t);
            cost.add(
                &l_mat,
                &l_vec,
                &(DMatrix::<f64>::identity(qd, qd) * weight),
                active,
            );
        }
    }
    assert_eq!(active, dim, "{}: oracle bookkeeping", case.name);
    let hmat = (&cost.h + cost.h.transpose()) * 0.5;
    let g = cost.g;

    // KKT: [[H, E'], [E, 0]] [z; mu] = [g; x - xc], E = X_K.
    let mut kkt = DMatrix::<f64>::zeros(dim + n, dim + n);
    kkt.view_mut((0, 0), (dim, dim)).copy_from(&hmat);
    kkt.view_mut((0, dim), (dim, n)).copy_from(&xm.transpose());
    kkt.view_mut((dim, 0), (n, dim)).copy_from(&xm);
    let mut rhs = DMatrix::<f64>::zeros(dim + n, 1 + n);
    rhs.view_mut((0, 0), (dim, 1)).copy_from(&g);
    rhs.view_mut((dim, 0), (n, 1)).copy_from(&(-&xc));
    rhs.view_mut((dim, 1), (n, n)).fill_with_identity();
    let sol = kkt
        .lu()
        .solve(&rhs)
        .unwrap_or_else(|| panic!("{}: singular KKT matrix", case.name));
    let z0 = sol.view((0, 0), (dim, 1)).column(0).into_owned();
    let zx = sol.view((0, 1), (dim, n)).into_owned();
    // V(x) = J(z0 + Z x) = x'Z'HZx + 2x'Z'(Hz0 - g) + J(z0).
    let mmat = zx.transpose() * &hmat * &zx;
    let mmat = (&mmat + mmat.transpose()) * 0.5;
    let hz0 = &hmat * &z0;
    let lin = zx.transpose() * (&g - &hz0);
    let j0 = z0.dot(&hz0) - 2.0 * g.dot(&z0) + cost.c;
    let pmat = spd_inverse(&mmat);
    let xhat = &pmat * lin;
    let rho = xhat.dot(&(&mmat * &xhat)) - j0;
    Quadratic {
        m: mmat,
        p: pmat,
        xhat,
        rho,
    }
}
