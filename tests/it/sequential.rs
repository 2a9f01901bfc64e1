//! Anytime-valid bounds looked at after every run, against fixed-n Clopper–Pearson bounds
//! looked at as often, on simulated Bernoulli streams (no flights).

use adaptmc::sequential::{Prior, ln_mixture_above, ln_mixture_below};
use adaptmc::stats::{binomial_tails, clopper_pearson_lower};

/// For each look n (1..=runs), the failure counts at which a bound excludes `rate`: at or
/// below `below[n]` an upper bound under `rate`, at or above `above[n]` a lower bound over
/// it (-1 and n + 1 for none).
struct Excluding {
    below: Vec<i64>,
    above: Vec<i64>,
}

impl Excluding {
    /// From `from_above(s, n)`: whether s failures in n runs put the upper bound below
    /// `rate` (true for s up to a threshold that never falls with n), and `from_below`
    /// likewise for the lower bound (true from a threshold on).
    fn new(
        runs: u64,
        from_above: impl Fn(u64, u64) -> bool,
        from_below: impl Fn(u64, u64) -> bool,
    ) -> Excluding {
        let (mut below, mut above) = (
            vec![-1i64; runs as usize + 1],
            vec![0i64; runs as usize + 1],
        );
        let (mut b, mut a) = (-1i64, 0i64);
        for n in 1..=runs {
            while b < n as i64 && from_above((b + 1) as u64, n) {
                b += 1;
            }
            while a <= n as i64 && !from_below(a as u64, n) {
                a += 1;
            }
            below[n as usize] = b;
            above[n as usize] = a;
        }
        above[0] = 1;
        Excluding { below, above }
    }
}

/// How many of `streams` Bernoulli(`rate`) streams of `runs` runs have some look that
/// excludes `rate`, from above and from below, for each of `bounds`.
fn peeking(rate: f64, runs: u64, streams: u64, bounds: &[&Excluding]) -> Vec<[u64; 2]> {
    use rand::{Rng, SeedableRng};
    use rayon::prelude::*;
    let threshold = (rate * 2f64.powi(64)) as u64;
    (0..streams)
        .into_par_iter()
        .map(|stream| {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(stream);
            let mut hit = vec![[0u64; 2]; bounds.len()];
            let mut s = 0i64;
            for n in 1..=runs as usize {
                s += i64::from(rng.next_u64() < threshold);
                for (h, e) in hit.iter_mut().zip(bounds) {
                    h[0] |= u64::from(s <= e.below[n]);
                    h[1] |= u64::from(s >= e.above[n]);
                }
            }
            hit
        })
        .reduce(
            || vec![[0u64; 2]; bounds.len()],
            |mut a, b| {
                for (x, y) in a.iter_mut().zip(b) {
                    x[0] += y[0];
                    x[1] += y[1];
                }
                a
            },
        )
}

/// Looked at after every one of 10,000 runs, the anytime-valid bounds exclude the true rate
/// (on either side) in at most α of 10,000 streams; fixed-n Clopper–Pearson bounds looked
/// at as often do so far more often. The shares are estimates: a side fails the test when
/// its 99.9 % lower bound is above α for the sequential bounds, or below α for the worse
/// side of Clopper–Pearson. With `--nocapture` it prints the table the README shows.
#[test]
fn peeking_at_every_run_keeps_the_sequential_bounds_within_alpha() {
    let (limit, runs, streams) = (0.05, 10_000u64, 10_000u64);
    println!(
        "| true rate | confidence | sequential: upper bound below the rate | lower bound above it | Clopper-Pearson at every look: upper below | lower above |"
    );
    println!("|---|---|---|---|---|---|");
    for rate in [0.025, 0.05, 0.1] {
        for confidence in [0.9f64, 0.95, 0.99] {
            let alpha = 1.0 - confidence;
            let prior = Prior::matched(limit);
            let threshold = -alpha.ln();
            let sequential = Excluding::new(
                runs,
                |s, n| ln_mixture_below(s, n, rate, prior) >= threshold,
                |s, n| ln_mixture_above(s, n, rate, prior) >= threshold,
            );
            let fixed = Excluding::new(
                runs,
                |s, n| binomial_tails(s, n, rate).0 < alpha,
                |s, n| s > 0 && binomial_tails(s - 1, n, rate).1 < alpha,
            );
            let hits = peeking(rate, runs, streams, &[&sequential, &fixed]);
            let share = |k: u64| k as f64 / streams as f64;
            println!(
                "| {rate} | {confidence} | {:.4} | {:.4} | {:.4} | {:.4} |",
                share(hits[0][0]),
                share(hits[0][1]),
                share(hits[1][0]),
                share(hits[1][1])
            );
            let lower = |k| clopper_pearson_lower(k, streams, 0.999).unwrap();
            for k in hits[0] {
                assert!(
                    lower(k) <= alpha,
                    "rate {rate}, confidence {confidence}: {hits:?}"
                );
            }
            let worst = hits[1][0].max(hits[1][1]);
            assert!(
                lower(worst) > alpha,
                "rate {rate}, confidence {confidence}: {hits:?}"
            );
        }
    }
}
