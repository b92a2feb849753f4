//! Seeded noise for the emulator and the simulation test beds: a splitmix64 generator with
//! uniform and Gaussian (Box–Muller) samples. Every figure the emulator produces must be
//! reproducible from a seed across platforms and crate versions, which a generator whose stream
//! is fixed here guarantees and `rand`'s `StdRng` (whose algorithm may change between releases)
//! does not; nothing here needs more than this.

use std::f64::consts::PI;

/// splitmix64 (Steele, Lea, Flood 2014): a 64-bit state, one add and three xor-shift-multiplies
/// per sample.
#[derive(Clone, Debug)]
pub struct SplitMix64(pub u64);

impl SplitMix64 {
    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }
    /// A standard normal sample.
    pub fn gauss(&mut self) -> f64 {
        let u1 = ((self.next_u64() >> 11) as f64 + 1.0) / (1u64 << 53) as f64;
        let u2 = (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_have_the_moments_of_their_distributions() {
        let mut r = SplitMix64(7);
        let n = 200_000;
        let (mut s1, mut s2, mut u1) = (0.0, 0.0, 0.0);
        for _ in 0..n {
            let g = r.gauss();
            s1 += g;
            s2 += g * g;
            u1 += r.uniform();
        }
        let n = n as f64;
        assert!((s1 / n).abs() < 0.01, "gauss mean {}", s1 / n);
        assert!((s2 / n - 1.0).abs() < 0.01, "gauss variance {}", s2 / n);
        assert!((u1 / n - 0.5).abs() < 0.005, "uniform mean {}", u1 / n);
    }
}
