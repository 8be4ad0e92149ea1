//! Helpers shared by the unit tests of several modules (compiled for tests only).

use crate::probability::{AgentStep, EgoStep, Footprint, Gate};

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

/// The i-th random (ego step, agent step) pair of the gate and bound sweeps: agents near, beside and
/// far from the ego (by i % 3), with isotropic, near-singular (|rho| -> 1) and tilted covariances
/// (by i % 4), a zero one (i % 50 == 0, replaced by the fallback) and one with a zero variance (i %
/// 50 == 1: infinite separations).
pub(crate) fn random_step_pair(
    rng: &mut Xorshift,
    i: usize,
    fp: &Footprint,
    gate: &Gate,
) -> (EgoStep, AgentStep) {
    let mut next = || 2.0 * rng.uniform() - 1.0;
    let ego = EgoStep::new(
        5.0 * next(),
        5.0 * next(),
        3.2 * next(),
        10.0 * next().abs(),
    );
    let (sx, sy) = (3.0 * next().abs(), 3.0 * next().abs());
    let rho = match i % 4 {
        0 => 0.0,
        1 => 0.999_999_9 * next().signum(),
        _ => next(),
    };
    let cov = match i % 50 {
        0 => [[0.0, 0.0], [0.0, 0.0]],
        1 => [[sx * sx, 0.0], [0.0, 0.0]],
        _ => [[sx * sx, rho * sx * sy], [rho * sx * sy, sy * sy]],
    };
    let spread = [2.0, 8.0, 30.0][i % 3];
    let agent = AgentStep::new(
        [spread * next(), spread * next()],
        3.2 * next(),
        10.0 * next().abs(),
        cov,
        4.0 + next().abs(),
        0.01,
        fp,
        gate,
        None,
    );
    (ego, agent)
}
