//! An exact sum of f64 values: a fixed-point accumulator wide enough for every finite
//! double, rounded once at the end (docs/parallel.md "Global sums").
//!
//! Why: a global reduction over ranks (`MPI_Allreduce`) adds the ranks' partial sums in an
//! order, and a grouping, that depend on the number of ranks; floating-point addition is
//! not associative, so a CG's dot products, and with them its iteration counts, would change
//! with the rank count. Integers are associative: each value is added exactly, as an integer
//! multiple of 2^-1074, into 32-bit limbs held in i64 words; two accumulators merge by adding
//! their words (an `MPI_Allreduce` with `MPI_SUM` on i64 does exactly that), and the result,
//! the exact sum rounded to the nearest double, is the same for any split of the values over
//! ranks, threads or chunks.
//!
//! Cost: a few integer operations per value instead of one addition, beside the ~400 ns per
//! row of the fine product a distributed CG does per iteration.

use rayon::prelude::*;

/// Limb k counts units of 2^(32 k − 1074). A finite double is m 2^e with m < 2^53 and
/// −1074 ≤ e ≤ 971, so m shifted into place spans at most 85 bits from limb (e + 1074)/32:
/// limbs 0 to 65, and one more for carries.
const LIMBS: usize = 67;
const LIMB_BITS: u32 = 32;
const LIMB_MASK: i64 = (1 << LIMB_BITS) - 1;
/// Additions before the limbs are normalised: each adds less than 2^32 to a limb, so an
/// i64 absorbs 2^30 of them with room to spare.
const NORMALISE_EVERY: u32 = 1 << 30;

/// Words of an accumulator on the wire: the limbs, then the counts of NaN, +∞ and −∞.
pub const WORDS: usize = LIMBS + 3;

/// The exact sum of the values added so far.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ExactSum {
    limbs: [i64; LIMBS],
    nan: i64,
    pos_inf: i64,
    neg_inf: i64,
    pending: u32,
}

impl Default for ExactSum {
    fn default() -> Self {
        Self {
            limbs: [0; LIMBS],
            nan: 0,
            pos_inf: 0,
            neg_inf: 0,
            pending: 0,
        }
    }
}

impl ExactSum {
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds `v` exactly.
    #[inline]
    pub fn add(&mut self, v: f64) {
        if !v.is_finite() {
            if v.is_nan() {
                self.nan += 1;
            } else if v > 0.0 {
                self.pos_inf += 1;
            } else {
                self.neg_inf += 1;
            }
            return;
        }
        let bits = v.to_bits();
        let exponent = ((bits >> 52) & 0x7ff) as u32;
        let fraction = bits & ((1u64 << 52) - 1);
        // v = ±m 2^(shift − 1074).
        let (m, shift) = if exponent == 0 {
            (fraction, 0)
        } else {
            (fraction | (1u64 << 52), exponent - 1)
        };
        if m == 0 {
            return;
        }
        let limb = (shift / LIMB_BITS) as usize;
        let wide = (m as u128) << (shift % LIMB_BITS);
        let parts = [
            (wide as i64) & LIMB_MASK,
            ((wide >> LIMB_BITS) as i64) & LIMB_MASK,
            (wide >> (2 * LIMB_BITS)) as i64,
        ];
        if bits >> 63 == 0 {
            for (k, p) in parts.iter().enumerate() {
                self.limbs[limb + k] += p;
            }
        } else {
            for (k, p) in parts.iter().enumerate() {
                self.limbs[limb + k] -= p;
            }
        }
        self.pending += 1;
        if self.pending == NORMALISE_EVERY {
            self.normalise();
        }
    }

    /// Adds every value of `other` (exact: the order of merges does not matter).
    pub fn merge(&mut self, other: &ExactSum) {
        let mut o = other.clone();
        o.normalise();
        self.normalise();
        for (a, b) in self.limbs.iter_mut().zip(&o.limbs) {
            *a += b;
        }
        self.nan += o.nan;
        self.pos_inf += o.pos_inf;
        self.neg_inf += o.neg_inf;
        // Each limb below the top is now below 2^33: the sum stays far from overflow.
        self.pending = 2;
    }

    /// Carries so that every limb but the top lies in [0, 2^32) (the value is unchanged).
    fn normalise(&mut self) {
        for k in 0..LIMBS - 1 {
            let carry = self.limbs[k] >> LIMB_BITS; // floor division, also for negatives
            self.limbs[k] -= carry << LIMB_BITS;
            self.limbs[k + 1] += carry;
        }
        self.pending = 0;
    }

    /// The words to reduce across ranks (summing them word by word merges the sums; a
    /// normalised accumulator's limbs are below 2^32, so 2^31 ranks add without overflow).
    pub fn to_words(&self) -> [i64; WORDS] {
        let mut s = self.clone();
        s.normalise();
        let mut w = [0i64; WORDS];
        w[..LIMBS].copy_from_slice(&s.limbs);
        w[LIMBS] = s.nan;
        w[LIMBS + 1] = s.pos_inf;
        w[LIMBS + 2] = s.neg_inf;
        w
    }

    /// The accumulator of summed words (see [`Self::to_words`]).
    pub fn from_words(w: &[i64; WORDS]) -> Self {
        let mut s = Self::default();
        s.limbs.copy_from_slice(&w[..LIMBS]);
        s.nan = w[LIMBS];
        s.pos_inf = w[LIMBS + 1];
        s.neg_inf = w[LIMBS + 2];
        s.normalise();
        s
    }

    /// The exact sum rounded to the nearest double (ties to even; a subnormal result may be
    /// rounded twice, within one unit of its last place); NaN if a NaN or both infinities
    /// were added, ±∞ if one infinity was.
    pub fn value(&self) -> f64 {
        if self.nan > 0 || (self.pos_inf > 0 && self.neg_inf > 0) {
            return f64::NAN;
        }
        if self.pos_inf > 0 {
            return f64::INFINITY;
        }
        if self.neg_inf > 0 {
            return f64::NEG_INFINITY;
        }
        let mut s = self.clone();
        s.normalise();
        let negative = s.limbs[LIMBS - 1] < 0;
        if negative {
            for l in s.limbs.iter_mut() {
                *l = -*l;
            }
            s.normalise();
        }
        let Some(top) = s.limbs.iter().rposition(|&l| l != 0) else {
            return 0.0;
        };
        // The top three limbs (at least 65 bits below the leading one), and a sticky bit for
        // anything below them, round correctly in one conversion.
        let low = top.saturating_sub(2);
        let mut mantissa = 0u128;
        for k in (low..=top).rev() {
            mantissa = (mantissa << LIMB_BITS) | s.limbs[k] as u128;
        }
        if s.limbs[..low].iter().any(|&l| l != 0) {
            mantissa |= 1;
        }
        let exponent = (LIMB_BITS as i32) * low as i32 - 1074;
        // Two factors, each a normal power of two, so that the scaling is exact unless the
        // result itself leaves the normal range.
        let half = exponent / 2;
        let v = mantissa as f64 * pow2(half) * pow2(exponent - half);
        if negative {
            -v
        } else {
            v
        }
    }
}

/// 2^k for −1022 ≤ k ≤ 1023.
fn pow2(k: i32) -> f64 {
    debug_assert!((-1022..=1023).contains(&k));
    f64::from_bits(((k + 1023) as u64) << 52)
}

/// Σ a_i b_i summed exactly and rounded once: the same bits for any thread count, and for
/// any split of the vectors over ranks when the ranks' accumulators are merged.
pub fn exact_dot(a: &[f64], b: &[f64]) -> ExactSum {
    debug_assert_eq!(a.len(), b.len());
    const CHUNK: usize = 4096;
    a.par_chunks(CHUNK)
        .zip(b.par_chunks(CHUNK))
        .map(|(x, y)| {
            let mut s = ExactSum::new();
            for (p, q) in x.iter().zip(y) {
                s.add(p * q);
            }
            s
        })
        .reduce(ExactSum::new, |mut s, t| {
            s.merge(&t);
            s
        })
}
