//! Small statistics shared by the crates: order statistics of a sample.

/// The `q` quantile of `values` (linear interpolation between order statistics, `q`
/// clamped to `[0, 1]`); sorts `values`. `None` for an empty sample.
pub fn quantile(values: &mut [f64], q: f64) -> Option<f64> {
    values.sort_by(f64::total_cmp);
    quantile_of_sorted(values, q)
}

/// [`quantile`] of values already sorted in ascending order.
pub fn quantile_of_sorted(sorted: &[f64], q: f64) -> Option<f64> {
    let last = sorted.len().checked_sub(1)?;
    let pos = q.clamp(0.0, 1.0) * last as f64;
    let lo = pos.floor() as usize;
    let hi = (lo + 1).min(last);
    let (a, b) = (*sorted.get(lo)?, *sorted.get(hi)?);
    Some(a + (b - a) * (pos - lo as f64))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_interpolate() {
        assert_eq!(quantile(&mut [], 0.5), None);
        assert_eq!(quantile(&mut [3.0, 1.0], 0.5), Some(2.0));
        assert_eq!(quantile(&mut [5.0, 1.0, 3.0], 0.5), Some(3.0));
        let mut v: Vec<f64> = (0..=10).map(f64::from).collect();
        assert_eq!(quantile(&mut v, 0.9), Some(9.0));
        assert_eq!(quantile(&mut v, 1.0), Some(10.0));
        let w: Vec<f64> = (0..=100).map(f64::from).collect();
        assert_eq!(quantile_of_sorted(&w, 0.025), Some(2.5));
    }
}
