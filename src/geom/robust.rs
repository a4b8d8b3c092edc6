//! The robust loss of the fit: Tukey's biweight (Huber's in the first iterations), its IRLS
//! weights and derivative, and the robust scale of the residuals.

/// 1.4826 × the median absolute residual: the noise's sigma, robust to outliers.
pub(crate) fn robust_scale(r: &[f32]) -> f64 {
    // f32, as the residuals are held: 4 bytes a sample at the fit's peak.
    let mut a: Vec<f32> = r
        .iter()
        .filter(|x| x.is_finite())
        .map(|x| x.abs())
        .collect();
    if a.is_empty() {
        return 1.0;
    }
    let mid = a.len() / 2;
    let (_, median, _) = a.select_nth_unstable_by(mid, f32::total_cmp);
    (1.4826 * *median as f64).max(1e-6)
}

/// Tukey's biweight constant (95% efficient at Gaussian noise), and Huber's.
const TUKEY: f64 = 4.685;
const HUBER: f64 = 1.345;

/// The IRLS weight of residual `r` at scale `s`.
pub(crate) fn weight(r: f64, s: f64, huber: bool) -> f64 {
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
pub(crate) fn psi_prime(u: f64) -> f64 {
    if u.abs() < TUKEY {
        let t = (u / TUKEY).powi(2);
        (1.0 - t) * (1.0 - 5.0 * t)
    } else {
        0.0
    }
}

/// The robust loss of `r` at scale `s`.
pub(crate) fn rho(r: f64, s: f64, huber: bool) -> f64 {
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The numeric derivative of `f` at `x`.
    fn derivative(f: impl Fn(f64) -> f64, x: f64) -> f64 {
        let h = 1e-6;
        (f(x + h) - f(x - h)) / (2.0 * h)
    }

    #[test]
    fn the_weights_are_the_loss_derivative_over_the_residual() {
        // IRLS is right only if w(u) = ρ′(u)/u for the loss the cost is measured with.
        let s = 0.01;
        for huber in [false, true] {
            for k in -700..=700 {
                let u = k as f64 / 100.0 + 0.003; // off the kinks at ±1.345 and ±4.685
                let d = derivative(|u| rho(u * s, s, huber), u);
                let want = u * weight(u * s, s, huber);
                assert!(
                    (d - want).abs() < 1e-6,
                    "huber {huber}, u {u}: {d} vs {want}"
                );
            }
        }
    }

    #[test]
    fn psi_prime_is_the_derivative_of_tukeys_psi() {
        let s = 1.0;
        for k in -600..=600 {
            let u = k as f64 / 100.0 + 0.003;
            let psi = |u: f64| u * weight(u * s, s, false);
            let d = derivative(psi, u);
            assert!(
                (d - psi_prime(u)).abs() < 1e-6,
                "u {u}: {d} vs {}",
                psi_prime(u)
            );
        }
    }

    #[test]
    fn the_robust_scale_of_gaussian_noise_is_its_sigma() {
        // Residuals at the quantiles of a standard normal scaled by 3 mm, and outliers.
        // Residuals at the quantiles of a normal of 3 mm, and outliers the scale ignores.
        let mut r: Vec<f32> = (1..2000)
            .map(|i| {
                let p = i as f64 / 2000.0;
                (0.003 * (p - 0.5).signum() * inverse_half_normal((2.0 * p - 1.0).abs())) as f32
            })
            .collect();
        r.extend([1.0, -2.0, f32::NAN, f32::INFINITY]);
        let s = robust_scale(&r);
        assert!((s - 0.003).abs() < 0.00005, "{s}");
    }

    /// The `q`-quantile of |N(0, 1)|, by bisection on erf.
    fn inverse_half_normal(q: f64) -> f64 {
        let (mut lo, mut hi) = (0.0f64, 10.0f64);
        for _ in 0..100 {
            let mid = 0.5 * (lo + hi);
            if erf(mid / std::f64::consts::SQRT_2) < q {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        lo
    }

    /// erf by its series (|x| < 6 here; converges).
    fn erf(x: f64) -> f64 {
        let mut sum = 0.0;
        let mut term = x;
        for n in 0..200 {
            sum += term / (2 * n + 1) as f64;
            term *= -x * x / (n + 1) as f64;
        }
        2.0 / std::f64::consts::PI.sqrt() * sum
    }
}
