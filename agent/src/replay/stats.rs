//! Test support: frequency tallies and a chi-square goodness-of-fit check.

pub struct Tally {
    pub counts: Vec<u64>,
}

impl Tally {
    pub fn new(n: usize) -> Self {
        Tally { counts: vec![0; n] }
    }

    pub fn add(&mut self, i: usize) {
        self.counts[i] += 1;
    }
}

/// Wilson-Hilferty approximation of the chi-square quantile with `df`
/// degrees of freedom at upper-tail probability 1e-6 (z = 4.753).
pub fn chi_square_limit(df: usize) -> f64 {
    let k = df as f64;
    let a = 2.0 / (9.0 * k);
    k * (1.0 - a + 4.753 * a.sqrt()).powi(3)
}

/// Asserts that `counts` (from `n` draws) fit `probs`, at significance 1e-6.
/// Cells of expected count below 5 are pooled (the usual validity rule); a
/// cell of probability 0 must never be drawn. Returns (statistic, df).
pub fn chi_square_ok(counts: &[u64], probs: &[f64], n: u64) -> (f64, usize) {
    assert_eq!(counts.len(), probs.len());
    let total_p: f64 = probs.iter().sum();
    assert!(
        (total_p - 1.0).abs() < 1e-9,
        "probabilities sum to {total_p}"
    );
    let (mut stat, mut cells) = (0.0, 0usize);
    let (mut pool_obs, mut pool_exp) = (0.0, 0.0);
    for (&c, &p) in counts.iter().zip(probs) {
        if p == 0.0 {
            assert_eq!(c, 0, "a cell of probability 0 was drawn");
            continue;
        }
        let e = p * n as f64;
        if e < 5.0 {
            pool_obs += c as f64;
            pool_exp += e;
        } else {
            stat += (c as f64 - e).powi(2) / e;
            cells += 1;
        }
    }
    if pool_exp >= 5.0 {
        stat += (pool_obs - pool_exp).powi(2) / pool_exp;
        cells += 1;
    } else {
        // Too few expected to test; only require it to stay small.
        assert!(
            pool_obs <= 5.0 + 5.0 * pool_exp,
            "pooled rare cells: {pool_obs} vs {pool_exp}"
        );
    }
    assert!(cells >= 2, "not enough cells for a test");
    let df = cells - 1;
    let limit = chi_square_limit(df);
    assert!(
        stat <= limit,
        "chi-square {stat:.1} > {limit:.1} at df {df}"
    );
    (stat, df)
}

#[test]
fn limit_is_about_right() {
    // Exact 1e-6 quantiles: df 1 -> 23.93, df 10 -> 46.86, df 100 -> 182.13.
    // Wilson-Hilferty is conservative at df 1 and within 3% from df 10 on.
    let l1 = chi_square_limit(1);
    assert!((23.9..28.0).contains(&l1), "{l1}");
    assert!((chi_square_limit(10) / 46.86 - 1.0).abs() < 0.03);
    assert!((chi_square_limit(100) / 182.13 - 1.0).abs() < 0.01);
}
