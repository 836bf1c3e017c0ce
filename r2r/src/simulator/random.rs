//! The random draws of upstream's `newRandomEpisode`, reproduced: C++'s `minstd_rand0`
//! (the `std::default_random_engine` of libstdc++) and libstdc++'s uniform integer and
//! canonical real distributions over it, so that a seeded random episode starts where the
//! simulator's does.

const MODULUS: u64 = 2_147_483_647;
const MULTIPLIER: u64 = 16_807;
/// The engine's smallest and largest outputs.
const MIN: u64 = 1;
const MAX: u64 = MODULUS - 1;

/// `std::minstd_rand0`: x ← 16807·x mod (2³¹ − 1).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MinStd {
    state: u64,
}

impl MinStd {
    /// Seeded as the C++ engine seeds itself from upstream's `int` seed: converted to its
    /// 64-bit unsigned state type (a negative seed wraps to 2⁶⁴ + seed), reduced mod
    /// 2³¹ − 1, and 0 becomes 1.
    pub fn new(seed: i64) -> Self {
        let s = (seed as u64) % MODULUS;
        MinStd {
            state: if s == 0 { 1 } else { s },
        }
    }

    /// The next output, in `1..=2³¹ − 2`.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state * MULTIPLIER % MODULUS;
        self.state
    }

    /// `std::uniform_int_distribution<int>(0, n - 1)` by libstdc++'s rejection of the
    /// engine's top values and division into equal buckets; 0 for `n` of 0 or 1.
    pub fn below(&mut self, n: u64) -> u64 {
        if n <= 1 {
            return 0;
        }
        let engine_range = MAX - MIN;
        let range = n - 1;
        if range >= engine_range {
            // Never on the data: scans have fewer than 2³¹ viewpoints.
            return (self.next_u64() - MIN) % n;
        }
        let scaling = engine_range / n;
        let past = n * scaling;
        loop {
            let r = self.next_u64() - MIN;
            if r < past {
                return r / scaling;
            }
        }
    }

    /// `std::generate_canonical<double, 53>`: two outputs make a double in `[0, 1)`.
    pub fn canonical(&mut self) -> f64 {
        let r = (MAX - MIN + 1) as f64;
        let mut sum = 0.0f64;
        let mut scale = 1.0f64;
        for _ in 0..2 {
            sum += (self.next_u64() - MIN) as f64 * scale;
            scale *= r;
        }
        let x = sum / scale;
        if x >= 1.0 {
            // The largest double below 1.
            1.0 - f64::EPSILON / 2.0
        } else {
            x
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_engine_matches_the_cxx_standard() {
        // The standard requires the 10,000th output of a default-seeded minstd_rand0.
        let mut e = MinStd::new(1);
        let mut last = 0;
        for _ in 0..10_000 {
            last = e.next_u64();
        }
        assert_eq!(last, 1_043_618_065);
        assert_eq!(MinStd::new(0), MinStd::new(1));
        // Upstream (a 64-bit state): -1 seeds as 2^64 - 1, which is 3 mod 2^31 - 1.
        assert_eq!(MinStd::new(-1), MinStd::new(3));
        assert_eq!(MinStd::new(-4), MinStd::new(1));
    }

    #[test]
    fn the_first_random_heading_is_upstreams() {
        // Upstream's agent 0 always gets 0.826476 rad from a fresh default engine.
        let h = MinStd::new(1).canonical() * std::f64::consts::TAU;
        assert!((h - 0.826476).abs() < 1e-6, "{h}");
    }

    #[test]
    fn uniform_integers_stay_in_range() {
        let mut e = MinStd::new(7);
        for n in [1u64, 2, 3, 117, 10_000] {
            for _ in 0..200 {
                assert!(e.below(n) < n.max(1));
            }
        }
    }
}
