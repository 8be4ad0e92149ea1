//! Helpers shared by the unit tests of several modules (compiled for tests only).

/// A reproducible stream of uniform numbers (xorshift64) for the random sweeps of the tests.
pub(crate) struct Xorshift(pub(crate) u64);

impl Xorshift {
    /// The next number, uniform in [0, 1) with 53 random bits.
    pub(crate) fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}
