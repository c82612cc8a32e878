//! Blade sections (DESIGN §5.1): NACA 66 (mod) thickness with the NACA a = 0.8 mean line, scaled to
//! the section's t_max and f_max. The SVA offsets of the PPTC are not public, so this family (the
//! usual one for marine propellers) stands in for them; [`Section`] is a trait so that tabulated
//! user offsets can replace it.
//!
//! * Thickness: the NACA 66 (mod) half-thickness y_t/t_max tabulated by Brockett (1966, DTMB report
//!   1780) at 26 stations (maximum 0.5 at x/c = 0.45, trailing edge 0.0333), interpolated by a
//!   monotone cubic (Fritsch–Carlson) and, near the leading edge, by its √x behaviour.
//! * Camber: the a-series mean line of Abbott & von Doenhoff (1959, eq. 4.26) with a = 0.8,
//!   y_c/c = C/(2π(a+1)) [ (½(a−x)² ln|a−x| − ½(1−x)² ln(1−x) + ¼(1−x)² − ¼(a−x)²)/(1−a) − x ln x
//!   + g − h x ], normalised so that its maximum is f_max/c.

/// A section shape: half thickness and camber as fractions of the chord at x/c ∈ [0, 1].
pub trait Section: Sync {
    /// Half thickness y_t/c at x/c for a section of thickness ratio `t_c`.
    fn half_thickness(&self, x: f64, t_c: f64) -> f64;
    /// Camber y_c/c at x/c for a section of camber ratio `f_c`.
    fn camber(&self, x: f64, f_c: f64) -> f64;
}

/// NACA 66 (mod) thickness and the a = 0.8 mean line (module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Naca66a08;

const X66: [f64; 26] = [
    0.0, 0.005, 0.0075, 0.0125, 0.025, 0.05, 0.075, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55, 0.6, 0.65,
    0.7, 0.75, 0.8, 0.85, 0.9, 0.95, 1.0,
];
const Y66: [f64; 26] = [
    0.0, 0.0665, 0.0812, 0.1044, 0.1466, 0.2066, 0.2525, 0.2907, 0.3521, 0.4, 0.4363, 0.4637, 0.4832, 0.4952, 0.5,
    0.4962, 0.4846, 0.4653, 0.4383, 0.4035, 0.3612, 0.311, 0.2532, 0.1877, 0.1143, 0.0333,
];

impl Section for Naca66a08 {
    fn half_thickness(&self, x: f64, t_c: f64) -> f64 {
        let x = x.clamp(0.0, 1.0);
        let y = if x < X66[1] {
            // Round leading edge: y ∝ √x below the first station.
            Y66[1] * (x / X66[1]).sqrt()
        } else {
            pchip(&X66[1..], &Y66[1..], x)
        };
        y * t_c
    }

    fn camber(&self, x: f64, f_c: f64) -> f64 {
        f_c * a_mean_line(x, 0.8) / A08_MAX.with(|m| *m)
    }
}

thread_local! {
    /// The maximum of the unit a = 0.8 mean line (found once per thread by golden-section search).
    static A08_MAX: f64 = {
        let (mut lo, mut hi) = (0.2, 0.8);
        let g = 0.5 * (5f64.sqrt() - 1.0);
        for _ in 0..100 {
            let (a, b) = (hi - g * (hi - lo), lo + g * (hi - lo));
            if a_mean_line(a, 0.8) > a_mean_line(b, 0.8) { hi = b } else { lo = a }
        }
        a_mean_line(0.5 * (lo + hi), 0.8)
    };
}

/// The a-series mean line y_c/c at x/c for C_li = 1 (module docs).
pub fn a_mean_line(x: f64, a: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    let xlnx = |u: f64| if u > 0.0 { u * u.ln() } else { 0.0 };
    let sq_ln = |u: f64| if u.abs() > 0.0 { 0.5 * u * u * u.abs().ln() } else { 0.0 };
    let g = -(a * a * (0.5 * a.ln() - 0.25) + 0.25) / (1.0 - a);
    let h = (0.5 * (1.0 - a).powi(2) * (1.0 - a).ln() - 0.25 * (1.0 - a).powi(2)) / (1.0 - a) + g;
    let bracket =
        (sq_ln(a - x) - sq_ln(1.0 - x) + 0.25 * (1.0 - x).powi(2) - 0.25 * (a - x).powi(2)) / (1.0 - a) - xlnx(x) + g
            - h * x;
    bracket / (std::f64::consts::TAU * (a + 1.0))
}

/// Monotone piecewise-cubic interpolation (Fritsch & Carlson 1980) of (xs, ys) at x.
pub fn pchip(xs: &[f64], ys: &[f64], x: f64) -> f64 {
    let n = xs.len();
    if x <= xs[0] {
        return ys[0];
    }
    if x >= xs[n - 1] {
        return ys[n - 1];
    }
    let k = xs.partition_point(|&v| v <= x) - 1;
    let slope = |i: usize| (ys[i + 1] - ys[i]) / (xs[i + 1] - xs[i]);
    let tangent = |i: usize| -> f64 {
        if i == 0 {
            slope(0)
        } else if i == n - 1 {
            slope(n - 2)
        } else {
            let (d0, d1) = (slope(i - 1), slope(i));
            if d0 * d1 <= 0.0 {
                0.0
            } else {
                let (h0, h1) = (xs[i] - xs[i - 1], xs[i + 1] - xs[i]);
                let (w1, w2) = (2.0 * h1 + h0, h1 + 2.0 * h0);
                (w1 + w2) / (w1 / d0 + w2 / d1)
            }
        }
    };
    let h = xs[k + 1] - xs[k];
    let t = (x - xs[k]) / h;
    let (m0, m1) = (tangent(k) * h, tangent(k + 1) * h);
    let (t2, t3) = (t * t, t * t * t);
    ys[k] * (2.0 * t3 - 3.0 * t2 + 1.0) + m0 * (t3 - 2.0 * t2 + t) + ys[k + 1] * (-2.0 * t3 + 3.0 * t2) + m1 * (t3 - t2)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thickness_passes_through_the_table_with_its_maximum_at_45_percent() {
        let s = Naca66a08;
        for (x, y) in X66.iter().zip(&Y66) {
            assert!((s.half_thickness(*x, 1.0) - y).abs() < 1e-15, "x = {x}");
        }
        let max = (0..=1000)
            .map(|i| s.half_thickness(i as f64 / 1000.0, 0.1))
            .fold(0.0, f64::max);
        assert!((max - 0.05).abs() < 1e-6, "{max}");
    }

    #[test]
    fn a08_mean_line_has_its_textbook_shape() {
        let s = Naca66a08;
        // Zero at both ends; maximum f/c; for C_li = 1 Abbott & von Doenhoff tabulate the maximum
        // y_c/c = 0.0679 (the usual f/c = 0.0679 C_li of propeller design).
        assert!(s.camber(0.0, 0.02).abs() < 1e-15 && s.camber(1.0, 0.02).abs() < 1e-15);
        let max = (0..=2000)
            .map(|i| s.camber(i as f64 / 2000.0, 0.02))
            .fold(0.0, f64::max);
        assert!((max - 0.02).abs() < 1e-7, "{max}");
        let unit_max = A08_MAX.with(|m| *m);
        assert!((unit_max - 0.0679).abs() < 5e-4, "{unit_max}");
    }

    #[test]
    fn pchip_is_monotone_between_monotone_data() {
        let xs = [0.0, 1.0, 2.0, 3.0];
        let ys = [0.0, 0.1, 1.0, 1.05];
        let vals: Vec<f64> = (0..=300).map(|i| pchip(&xs, &ys, i as f64 / 100.0)).collect();
        assert!(vals.windows(2).all(|w| w[1] >= w[0] - 1e-15));
    }
}
