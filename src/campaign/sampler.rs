//! Uniform points for campaign scenarios, keyed by position.
//!
//! A scenario's point depends only on (kind, seed, samples, dims, scenario index), never on
//! thread count or the order in which scenarios are evaluated, so any scenario of a campaign
//! can be re-run alone and reproduce bit for bit. Coordinates are in `[0, 1)` and are mapped
//! to parameter values by `super::dist::Dist::sample`.
//!
//! Every generator is ChaCha8 with a key derived from the seed and a domain tag, and the
//! scenario index as its stream number, so the domains (point coordinates, LHS permutations,
//! [`stream`]) never share random numbers. Random numbers are turned into floats and
//! integers here rather than through `rand`'s distributions, whose value stability across
//! versions is not promised.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;
use std::fmt;
use std::str::FromStr;

/// Most samples sobol_burley supports.
const SOBOL_MAX_SAMPLES: usize = 1 << 16;
/// Most dimensions sobol_burley supports.
const SOBOL_MAX_DIMS: usize = sobol_burley::NUM_DIMENSIONS as usize;

// Domain tags, so the generators of different uses are independent.
const TAG_POINT: u64 = 0x706f_696e_7400_0001;
const TAG_PERMUTATION: u64 = 0x7065_726d_0000_0002;
const TAG_STREAM: u64 = 0x7374_7265_616d_0003;
const TAG_SOBOL: u64 = 0x736f_626f_6c00_0004;

/// How scenario points cover the unit cube.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SamplerKind {
    /// Independent uniform points (`"random"`); scenario `i` does not depend on `samples`.
    Random,
    /// Latin hypercube (`"lhs"`): each dimension has one point in each of `samples` strata.
    Lhs,
    /// Owen-scrambled Sobol (`"sobol"`): balanced in every power-of-two prefix; at most
    /// 65536 samples and 256 dimensions.
    Sobol,
}

impl SamplerKind {
    /// The name as written in TOML.
    pub fn name(self) -> &'static str {
        match self {
            SamplerKind::Random => "random",
            SamplerKind::Lhs => "lhs",
            SamplerKind::Sobol => "sobol",
        }
    }
}

impl fmt::Display for SamplerKind {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for SamplerKind {
    type Err = SamplerError;

    fn from_str(s: &str) -> Result<Self, SamplerError> {
        [SamplerKind::Random, SamplerKind::Lhs, SamplerKind::Sobol]
            .into_iter()
            .find(|kind| kind.name() == s)
            .ok_or_else(|| SamplerError::UnknownKind { name: s.to_owned() })
    }
}

/// Why a [`Sampler`] cannot be built.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SamplerError {
    /// A sampler name that is not `random`, `lhs` or `sobol`.
    #[error("unknown sampler \"{name}\"; use \"random\", \"lhs\" or \"sobol\"")]
    UnknownKind {
        /// The name given.
        name: String,
    },
    /// `samples = 0`.
    #[error("samples must be at least 1, got 0")]
    NoSamples,
    /// More samples than Sobol supports.
    #[error(
        "sobol supports at most 65536 samples, got {samples}; use sampler = \"lhs\" or \"random\""
    )]
    SobolSamples {
        /// The number of samples asked for.
        samples: usize,
    },
    /// More dimensions than Sobol supports.
    #[error(
        "sobol supports at most 256 sampled parameters, got {dims}; use sampler = \"lhs\" or \"random\""
    )]
    SobolDims {
        /// The number of dimensions asked for.
        dims: usize,
    },
    /// More samples than LHS permutations can index.
    #[error("lhs supports at most 4294967295 samples, got {samples}; use sampler = \"random\"")]
    LhsSamples {
        /// The number of samples asked for.
        samples: usize,
    },
}

/// Produces the uniform point of any scenario of a campaign.
///
/// Cheap to share between threads: [`Sampler::point`] takes `&self`.
#[derive(Debug, Clone)]
pub struct Sampler {
    kind: SamplerKind,
    seed: u64,
    samples: usize,
    dims: usize,
    /// LHS only: `permutations[d][i]` is the stratum of scenario `i` in dimension `d`.
    permutations: Vec<Vec<u32>>,
    /// Sobol only: the 64-bit seed folded to sobol_burley's 32 bits.
    sobol_seed: u32,
}

impl Sampler {
    /// `dims` uniform dimensions for `samples` scenarios from `seed`.
    ///
    /// `Random` points do not depend on `samples`, so raising it keeps the earlier scenarios.
    /// `Lhs` points do by nature (the strata are 1/`samples` wide): changing `samples`
    /// changes every point. `Sobol` points do not depend on `samples`, but the set is only
    /// balanced at powers of two. LHS builds its permutations here, `4 × samples × dims` bytes.
    pub fn new(
        kind: SamplerKind,
        seed: u64,
        samples: usize,
        dims: usize,
    ) -> Result<Sampler, SamplerError> {
        if samples == 0 {
            return Err(SamplerError::NoSamples);
        }
        let mut sampler = Sampler {
            kind,
            seed,
            samples,
            dims,
            permutations: Vec::new(),
            sobol_seed: 0,
        };
        match kind {
            SamplerKind::Random => {}
            SamplerKind::Lhs => {
                let n = u32::try_from(samples).map_err(|_| SamplerError::LhsSamples { samples })?;
                sampler.permutations = (0..dims as u64).map(|d| permutation(seed, d, n)).collect();
            }
            SamplerKind::Sobol => {
                if samples > SOBOL_MAX_SAMPLES {
                    return Err(SamplerError::SobolSamples { samples });
                }
                if dims > SOBOL_MAX_DIMS {
                    return Err(SamplerError::SobolDims { dims });
                }
                let h = mix64(seed ^ TAG_SOBOL);
                sampler.sobol_seed = (h ^ (h >> 32)) as u32;
            }
        }
        Ok(sampler)
    }

    /// The kind of sampler.
    pub fn kind(&self) -> SamplerKind {
        self.kind
    }

    /// The seed it was built from.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The number of scenarios.
    pub fn samples(&self) -> usize {
        self.samples
    }

    /// The number of dimensions of each point.
    pub fn dims(&self) -> usize {
        self.dims
    }

    /// Writes scenario `index`'s point, each coordinate in [0, 1), into `out[..dims]`.
    ///
    /// # Panics
    ///
    /// If `index >= samples` or `out.len() < dims`: both are the caller's bookkeeping, not
    /// user input, which [`Sampler::new`] has already checked.
    pub fn point(&self, index: usize, out: &mut [f64]) {
        assert!(
            index < self.samples,
            "scenario index {index} out of range for {} samples",
            self.samples
        );
        let out = &mut out[..self.dims];
        match self.kind {
            SamplerKind::Random => {
                let mut rng = point_rng(self.seed, index);
                out.iter_mut().for_each(|x| *x = unit_f64(&mut rng));
            }
            SamplerKind::Lhs => {
                // The jitter within each stratum is the scenario's Random point.
                let mut rng = point_rng(self.seed, index);
                for (x, perm) in out.iter_mut().zip(&self.permutations) {
                    *x = in_stratum(perm[index], unit_f64(&mut rng), self.samples);
                }
            }
            SamplerKind::Sobol => {
                for (d, x) in out.iter_mut().enumerate() {
                    // f32 in [0, 1) widens to f64 exactly, so it stays below 1.
                    *x = f64::from(sobol_burley::sample(
                        index as u32,
                        d as u32,
                        self.sobol_seed,
                    ));
                }
            }
        }
    }
}

/// A random stream for the per-scenario randomness that is not a sampled dimension (a pilot's
/// random stick inputs, sensor noise): a ChaCha8 generator keyed by (seed, scenario index, purpose).
///
/// Different purposes (say 0 for stick inputs, 1 for sensor noise) give independent streams,
/// so adding a use of one never shifts the numbers of another.
pub fn stream(seed: u64, index: u64, purpose: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::from_seed(derive_key(seed, TAG_STREAM, purpose));
    rng.set_stream(index);
    rng
}

/// The generator of scenario `index`'s Random coordinates (and LHS jitter).
fn point_rng(seed: u64, index: usize) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::from_seed(derive_key(seed, TAG_POINT, 0));
    rng.set_stream(index as u64);
    rng
}

/// A uniform permutation of `0..n` for LHS dimension `dim`, from (seed, dim) alone.
fn permutation(seed: u64, dim: u64, n: u32) -> Vec<u32> {
    let mut rng = ChaCha8Rng::from_seed(derive_key(seed, TAG_PERMUTATION, dim));
    let mut perm: Vec<u32> = (0..n).collect();
    // Fisher–Yates.
    for i in (1..perm.len()).rev() {
        let j = below(&mut rng, i as u64 + 1) as usize;
        perm.swap(i, j);
    }
    perm
}

/// `(stratum + jitter) / n`, nudged by ulps where rounding would put it on the neighbouring
/// stratum's edge, so that `floor(u * n) == stratum` holds exactly (which also keeps u < 1).
fn in_stratum(stratum: u32, jitter: f64, n: usize) -> f64 {
    let (k, n) = (f64::from(stratum), n as f64);
    let mut u = (k + jitter) / n;
    // floor(u * n) is monotone in u and the stratum holds many floats, so these end quickly.
    while (u * n).floor() > k {
        u = u.next_down();
    }
    while (u * n).floor() < k {
        u = u.next_up();
    }
    u
}

/// Uniform in [0, 1) with 53 random bits.
fn unit_f64(rng: &mut impl Rng) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// Uniform integer in `0..bound` (`bound > 0`), unbiased (Lemire's multiply-and-reject).
fn below(rng: &mut impl Rng, bound: u64) -> u64 {
    let mut m = u128::from(rng.next_u64()) * u128::from(bound);
    if (m as u64) < bound {
        let threshold = bound.wrapping_neg() % bound;
        while (m as u64) < threshold {
            m = u128::from(rng.next_u64()) * u128::from(bound);
        }
    }
    (m >> 64) as u64
}

/// SplitMix64's finalizer: a bijective mix of 64 bits.
fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A 32-byte ChaCha key from (seed, domain tag, sub-key). Chaining a bijective mix keeps
/// keys distinct for distinct sub-keys under one (seed, tag), and unrelated otherwise.
fn derive_key(seed: u64, tag: u64, sub: u64) -> [u8; 32] {
    const GOLDEN: u64 = 0x9e37_79b9_7f4a_7c15;
    let h = [seed, tag, sub]
        .into_iter()
        .fold(0x243f_6a88_85a3_08d3, |h, w| {
            mix64(h ^ w).wrapping_add(GOLDEN)
        });
    let mut key = [0u8; 32];
    for (j, chunk) in key.chunks_exact_mut(8).enumerate() {
        let word = mix64(h.wrapping_add(GOLDEN.wrapping_mul(j as u64 + 1)));
        chunk.copy_from_slice(&word.to_le_bytes());
    }
    key
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const KINDS: [SamplerKind; 3] = [SamplerKind::Random, SamplerKind::Lhs, SamplerKind::Sobol];

    fn points(s: &Sampler, indices: impl Iterator<Item = usize>) -> Vec<(usize, Vec<f64>)> {
        indices
            .map(|i| {
                let mut out = vec![f64::NAN; s.dims()];
                s.point(i, &mut out);
                (i, out)
            })
            .collect()
    }

    fn all_points(s: &Sampler) -> Vec<Vec<f64>> {
        points(s, 0..s.samples())
            .into_iter()
            .map(|(_, p)| p)
            .collect()
    }

    #[test]
    fn coordinates_are_in_unit_interval() {
        for kind in KINDS {
            let s = Sampler::new(kind, 7, 500, 6).unwrap();
            for p in all_points(&s) {
                assert!(p.iter().all(|&x| (0.0..1.0).contains(&x)), "{kind}: {p:?}");
            }
        }
    }

    #[test]
    fn points_do_not_depend_on_order_or_threads() {
        for kind in KINDS {
            let s = Sampler::new(kind, 0xdead_beef, 1000, 5).unwrap();
            let forward = all_points(&s);
            let mut reverse = points(&s, (0..1000).rev());
            reverse.sort_by_key(|(i, _)| *i);
            let parallel: Vec<(usize, Vec<f64>)> = std::thread::scope(|scope| {
                let handles: Vec<_> = (0..4)
                    .map(|t| {
                        let s = &s;
                        scope.spawn(move || points(s, (t..1000).step_by(4)))
                    })
                    .collect();
                handles
                    .into_iter()
                    .flat_map(|h| h.join().unwrap())
                    .collect()
            });
            assert_eq!(parallel.len(), 1000);
            for (i, p) in reverse.iter().chain(&parallel) {
                let same = p
                    .iter()
                    .zip(&forward[*i])
                    .all(|(a, b)| a.to_bits() == b.to_bits());
                assert!(same, "{kind} point {i} differs");
            }
            // A sampler rebuilt from the same inputs agrees too.
            let again = Sampler::new(kind, 0xdead_beef, 1000, 5).unwrap();
            assert_eq!(all_points(&again), forward, "{kind}");
        }
    }

    #[test]
    fn random_points_do_not_depend_on_samples() {
        let small = Sampler::new(SamplerKind::Random, 3, 10, 4).unwrap();
        let large = Sampler::new(SamplerKind::Random, 3, 10_000, 4).unwrap();
        assert_eq!(
            all_points(&small),
            points(&large, 0..10)
                .into_iter()
                .map(|(_, p)| p)
                .collect::<Vec<_>>()
        );
    }

    #[test]
    fn scenarios_and_seeds_differ() {
        for kind in KINDS {
            let a = all_points(&Sampler::new(kind, 1, 64, 3).unwrap());
            let b = all_points(&Sampler::new(kind, 2, 64, 3).unwrap());
            // 2^32 apart: a plain fold of the seed to 32 bits would make these equal for Sobol.
            let c = all_points(&Sampler::new(kind, 1 | 1 << 32, 64, 3).unwrap());
            for i in 0..64 {
                for j in 0..i {
                    assert_ne!(a[i], a[j], "{kind}: scenarios {i} and {j}");
                }
            }
            assert_ne!(a, b, "{kind}: seeds 1 and 2");
            assert_ne!(a, c, "{kind}: seeds 1 and 1 + 2^32");
        }
    }

    fn assert_stratified(points: &[Vec<f64>], dims: usize) {
        let n = points.len();
        for d in 0..dims {
            let mut seen = vec![false; n];
            for p in points {
                let k = (p[d] * n as f64).floor() as usize;
                assert!(!seen[k], "dimension {d}: stratum {k} of {n} hit twice");
                seen[k] = true;
            }
        }
    }

    #[test]
    fn lhs_has_one_point_per_stratum() {
        for (seed, n) in [(0, 1), (1, 2), (5, 3), (9, 1000), (42, 4096)] {
            let s = Sampler::new(SamplerKind::Lhs, seed, n, 7).unwrap();
            assert_stratified(&all_points(&s), 7);
        }
    }

    #[test]
    fn in_stratum_holds_at_the_edges() {
        for n in [1, 3, 7, 49, 1000, 1 << 20, u32::MAX as usize] {
            for k in [0, (n / 2) as u32, (n - 1) as u32] {
                for jitter in [0.0, 0.5, 1.0 - f64::EPSILON / 2.0] {
                    let u = in_stratum(k, jitter, n);
                    assert!(
                        u < 1.0 && (u * n as f64).floor() == f64::from(k),
                        "{n} {k} {jitter}"
                    );
                }
            }
        }
    }

    #[test]
    fn sobol_power_of_two_prefixes_are_balanced() {
        let dims = 16;
        for seed in [0, 1, 0x1234_5678_9abc] {
            let s = Sampler::new(SamplerKind::Sobol, seed, 1 << 12, dims).unwrap();
            let pts = all_points(&s);
            for k in 0..=12 {
                assert_stratified(&pts[..1 << k], dims);
            }
        }
        // The last supported dimension too.
        let s = Sampler::new(SamplerKind::Sobol, 5, 256, 256).unwrap();
        let pts = all_points(&s);
        for k in 0..=8 {
            assert_stratified(&pts[..1 << k], 256);
        }
    }

    /// The first 16 binary digits of dimension `d` of each point, exact for Sobol's f32s.
    fn digits(points: &[Vec<f64>], d: usize) -> Vec<u32> {
        points.iter().map(|p| (p[d] * 65536.0) as u32).collect()
    }

    /// Whether the `2^m` points of `x`, `y` (16-digit coordinates) form a (t, m, 2)-net in
    /// base 2: every box `[i/2^a, (i+1)/2^a) × [j/2^b, (j+1)/2^b)` with `a + b = m - t` holds
    /// exactly `2^t` of them.
    fn is_net(x: &[u32], y: &[u32], m: u32, t: u32) -> bool {
        assert_eq!(x.len(), 1 << m);
        let k = m - t;
        (0..=k).all(|a| {
            let b = k - a;
            let mut count = vec![0_u32; 1 << k];
            for (&xi, &yi) in x.iter().zip(y) {
                // A shift by 16 (a or b = 0) is out of range for u32, so widen first.
                let (i, j) = (u64::from(xi) >> (16 - a), u64::from(yi) >> (16 - b));
                count[((i << b) | j) as usize] += 1;
            }
            count.iter().all(|&c| c == 1 << t)
        })
    }

    /// The smallest t for which the first `2^m` points are a (t, m, 2)-net in dimensions
    /// `d1`, `d2`.
    fn net_t(points: &[Vec<f64>], d1: usize, d2: usize, m: u32) -> u32 {
        let prefix = &points[..1 << m];
        let (x, y) = (digits(prefix, d1), digits(prefix, d2));
        (0..=m).find(|&t| is_net(&x, &y, m, t)).unwrap()
    }

    #[test]
    fn sobol_first_two_dimensions_are_stratified_in_every_elementary_box() {
        // Dimensions 0 and 1 of Sobol's sequence are a (0, 2)-sequence: for every power of two
        // n = 2^m up to the 65536 supported, each of the 2^a × 2^b boxes of area 1/n (a + b =
        // m) holds exactly one of the first n points. Owen scrambling maps such boxes onto
        // such boxes, and the seed's shuffle of the index only permutes the index digits
        // below 2^m among themselves, so every seed keeps this.
        for seed in [0, 1, 20261214, 0x1234_5678_9abc] {
            let s = Sampler::new(SamplerKind::Sobol, seed, 1 << 16, 2).unwrap();
            let pts = all_points(&s);
            for m in 0..=16 {
                assert_eq!(net_t(&pts, 0, 1, m), 0, "seed {seed}, n = 2^{m}");
            }
        }
    }

    #[test]
    fn sobol_pairs_keep_the_t_of_unscrambled_sobol() {
        // No other pair of dimensions is a (0, 2)-sequence (no pair among the first 32 is a
        // (0, m, 2)-net for every m <= 16): a pair's first 2^m points are a (t, m, 2)-net,
        // every box of area 2^(t - m) holding 2^t points, for the t of Joe and Kuo's direction
        // numbers. Scrambling and the seed's shuffle keep that t exactly, so each pair must
        // show the t of scipy's unscrambled Sobol sequence, for m = 0..=16
        // (scripts/reference-values.py, section "sobol_pairs_keep_the_t_of_unscrambled_sobol").
        let expected: [((usize, usize), [u32; 17]); 8] = [
            ((0, 1), [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]),
            ((0, 2), [0, 0, 0, 1, 0, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1]),
            ((1, 2), [0, 0, 1, 0, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1]),
            ((0, 3), [0, 0, 0, 1, 2, 0, 1, 2, 1, 1, 2, 2, 1, 2, 2, 1, 2]),
            ((1, 3), [0, 0, 1, 0, 1, 2, 0, 1, 2, 1, 1, 2, 2, 1, 2, 2, 1]),
            ((2, 3), [0, 0, 1, 2, 0, 1, 1, 1, 1, 1, 1, 2, 2, 2, 2, 1, 2]),
            ((3, 7), [0, 0, 0, 0, 1, 1, 1, 2, 3, 3, 2, 2, 2, 3, 4, 3, 2]),
            ((6, 7), [0, 0, 0, 1, 2, 3, 1, 1, 2, 0, 1, 2, 3, 4, 1, 2, 2]),
        ];
        for seed in [3, 20261214] {
            let s = Sampler::new(SamplerKind::Sobol, seed, 1 << 16, 8).unwrap();
            let pts = all_points(&s);
            for ((d1, d2), ts) in expected {
                let got: Vec<u32> = (0..=16).map(|m| net_t(&pts, d1, d2, m)).collect();
                assert_eq!(got, ts, "seed {seed}, dimensions ({d1}, {d2})");
            }
        }
    }

    /// Pearson's correlation of dimensions `i` and `j` over the points.
    fn correlation(points: &[Vec<f64>], i: usize, j: usize) -> f64 {
        let n = points.len() as f64;
        let mean = |d: usize| points.iter().map(|p| p[d]).sum::<f64>() / n;
        let (mi, mj) = (mean(i), mean(j));
        let (mut sij, mut sii, mut sjj) = (0.0, 0.0, 0.0);
        for p in points {
            let (x, y) = (p[i] - mi, p[j] - mj);
            sij += x * y;
            sii += x * x;
            sjj += y * y;
        }
        sij / (sii * sjj).sqrt()
    }

    #[test]
    fn lhs_is_stratified_and_uncorrelated_in_every_dimension() {
        // Independent permutations make the correlation r of two dimensions' strata have mean
        // 0 and variance exactly 1/(n - 1) (Pearson's r under random permutation); the jitter
        // within strata changes that by O(1/n²). So |r| < 4/√n is a 4σ bound: about 6e-5 to
        // exceed for one pair, 0.3 % for any of the 45 pairs of 10 dimensions, and the fixed
        // seeds make the test deterministic. A permutation shared between dimensions (r = 1) or
        // reversed in another (r = -1) fails by far.
        const N: usize = 1000;
        let bound = 4.0 / (N as f64).sqrt();
        for seed in [0, 1, 20261214] {
            let s = Sampler::new(SamplerKind::Lhs, seed, N, 10).unwrap();
            let pts = all_points(&s);
            assert_stratified(&pts, 10);
            for i in 0..10 {
                for j in 0..i {
                    let r = correlation(&pts, i, j);
                    assert!(r.abs() < bound, "seed {seed}: r({i}, {j}) = {r}");
                }
            }
        }
        // Stratified in every one of many dimensions, beyond Sobol's 256.
        let s = Sampler::new(SamplerKind::Lhs, 7, N, 300).unwrap();
        assert_stratified(&all_points(&s), 300);
    }

    #[test]
    fn sobol_limits_are_errors() {
        assert!(Sampler::new(SamplerKind::Sobol, 0, 65536, 256).is_ok());
        let err = Sampler::new(SamplerKind::Sobol, 0, 65537, 2).unwrap_err();
        assert_eq!(
            err.to_string(),
            "sobol supports at most 65536 samples, got 65537; use sampler = \"lhs\" or \"random\""
        );
        let err = Sampler::new(SamplerKind::Sobol, 0, 10, 257).unwrap_err();
        assert!(err.to_string().contains("at most 256"), "{err}");
        for kind in KINDS {
            assert_eq!(
                Sampler::new(kind, 0, 0, 1).unwrap_err(),
                SamplerError::NoSamples
            );
        }
        // Past Sobol's limits the others work.
        assert!(Sampler::new(SamplerKind::Lhs, 0, 100_000, 300).is_ok());
    }

    #[test]
    fn zero_dims_is_fine() {
        for kind in KINDS {
            let s = Sampler::new(kind, 0, 3, 0).unwrap();
            s.point(2, &mut []);
        }
    }

    #[test]
    fn random_points_look_uniform() {
        let s = Sampler::new(SamplerKind::Random, 11, 20_000, 2).unwrap();
        let pts = all_points(&s);
        for d in 0..2 {
            let mean = pts.iter().map(|p| p[d]).sum::<f64>() / pts.len() as f64;
            // Standard error is 0.002; 5 of them.
            assert!((mean - 0.5).abs() < 0.01, "{mean}");
        }
    }

    #[test]
    fn kind_names() {
        for kind in KINDS {
            assert_eq!(kind.to_string().parse::<SamplerKind>(), Ok(kind));
        }
        let err = "halton".parse::<SamplerKind>().unwrap_err();
        assert_eq!(
            err.to_string(),
            "unknown sampler \"halton\"; use \"random\", \"lhs\" or \"sobol\""
        );
        #[derive(Deserialize)]
        struct Campaign {
            sampler: SamplerKind,
        }
        let c: Campaign = toml::from_str("sampler = \"sobol\"").unwrap();
        assert_eq!(c.sampler, SamplerKind::Sobol);
        let err = toml::from_str::<Campaign>("sampler = \"LHS\"")
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains("lhs") && err.contains("random"), "{err}");
    }

    #[test]
    fn streams_are_deterministic_and_distinct() {
        let draw = |mut rng: ChaCha8Rng| (0..4).map(|_| rng.next_u64()).collect::<Vec<_>>();
        let base = draw(stream(9, 3, 0));
        assert_eq!(base, draw(stream(9, 3, 0)));
        assert_ne!(base, draw(stream(9, 3, 1)), "purpose");
        assert_ne!(base, draw(stream(9, 4, 0)), "index");
        assert_ne!(base, draw(stream(10, 3, 0)), "seed");
        assert_ne!(base, draw(point_rng(9, 3)), "point coordinates");
    }

    #[test]
    fn below_is_in_range() {
        let mut rng = stream(0, 0, 0);
        for bound in [1, 2, 3, 7, 1000, u64::MAX] {
            for _ in 0..100 {
                assert!(below(&mut rng, bound) < bound);
            }
        }
    }

    proptest! {
        #[test]
        fn lhs_stratified_for_any_seed(seed in any::<u64>(), n in 1usize..300, dims in 1usize..4) {
            let s = Sampler::new(SamplerKind::Lhs, seed, n, dims).unwrap();
            assert_stratified(&all_points(&s), dims);
        }
    }
}
