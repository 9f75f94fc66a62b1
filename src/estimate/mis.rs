//! Multiple importance sampling weights (Veach 1997, chapter 9), shared by the surface and
//! medium estimators.

/// Power heuristic weight of strategy `a` against `b` (Veach 1997, eq. 9.13, beta = 2).
#[inline]
pub fn power_heuristic(a: f32, b: f32) -> f32 {
    power_heuristic_of(a, &[a, b])
}

/// Power heuristic weight `a^2 / sum_i pdfs_i^2` of the strategy with density `a` among all
/// `pdfs` (which include `a`), densities in one measure. Squared in f64, so any finite f32
/// density is safe; an infinite `a` (a delta among finite densities) gets 1, a zero or
/// non-finite sum otherwise 0.
#[inline]
pub fn power_heuristic_of(a: f32, pdfs: &[f32]) -> f32 {
    let sum: f64 = pdfs.iter().map(|&p| p as f64 * p as f64).sum();
    if sum > 0.0 && sum.is_finite() {
        (a as f64 * a as f64 / sum) as f32
    } else if a.is_infinite() {
        1.0
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_sum_to_one_and_stay_finite() {
        for pdfs in [[0.3f32, 2.0, 0.01], [1e-30, 1e-30, 0.0], [1e20, 3.0, 0.5]] {
            let sum: f32 = pdfs.iter().map(|&p| power_heuristic_of(p, &pdfs)).sum();
            assert!((sum - 1.0).abs() < 1e-6, "{pdfs:?}: {sum}");
        }
        assert_eq!(power_heuristic(f32::INFINITY, 1.0), 1.0);
        assert_eq!(power_heuristic(0.0, 0.0), 0.0);
        assert_eq!(power_heuristic(2.0, 0.0), 1.0);
    }
}
