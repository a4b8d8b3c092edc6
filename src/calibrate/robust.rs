//! The robust loss of the fit: Tukey's biweight (Huber's in the first iterations), its IRLS
//! weights and derivative, and the robust scale of the residuals.

/// 1.4826 × the median absolute residual: the noise's sigma, robust to outliers.
pub(super) fn robust_scale(r: &[f64]) -> f64 {
    let mut a: Vec<f64> = r
        .iter()
        .filter(|x| x.is_finite())
        .map(|x| x.abs())
        .collect();
    if a.is_empty() {
        return 1.0;
    }
    let mid = a.len() / 2;
    let (_, median, _) = a.select_nth_unstable_by(mid, f64::total_cmp);
    (1.4826 * *median).max(1e-6)
}

/// Tukey's biweight constant (95% efficient at Gaussian noise), and Huber's.
const TUKEY: f64 = 4.685;
const HUBER: f64 = 1.345;

/// The IRLS weight of residual `r` at scale `s`.
pub(super) fn weight(r: f64, s: f64, huber: bool) -> f64 {
    if !r.is_finite() {
        return 0.0;
    }
    let u = r.abs() / s;
    if huber {
        if u <= HUBER {
            1.0
        } else {
            HUBER / u
        }
    } else if u < TUKEY {
        let t = 1.0 - (u / TUKEY).powi(2);
        t * t
    } else {
        0.0
    }
}

/// ψ′ at `u` (residual over scale) of the loss the weights come from (Tukey's).
pub(super) fn psi_prime(u: f64) -> f64 {
    if u.abs() < TUKEY {
        let t = (u / TUKEY).powi(2);
        (1.0 - t) * (1.0 - 5.0 * t)
    } else {
        0.0
    }
}

/// The robust loss of `r` at scale `s`.
pub(super) fn rho(r: f64, s: f64, huber: bool) -> f64 {
    let u = r.abs() / s;
    if huber {
        if u <= HUBER {
            0.5 * u * u
        } else {
            HUBER * u - 0.5 * HUBER * HUBER
        }
    } else if u < TUKEY {
        let t = 1.0 - (u / TUKEY).powi(2);
        TUKEY * TUKEY / 6.0 * (1.0 - t * t * t)
    } else {
        TUKEY * TUKEY / 6.0
    }
}
