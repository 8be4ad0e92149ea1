//! The instruction set the hot loops run on, chosen at run time.
//!
//! Entry points: [`Isa`] and [`Isa::detected`]. The branch and bound of one candidate is compiled
//! twice (AVX2 + FMA, and the x86-64 baseline or the target's default elsewhere) from one body
//! whose callees are all `#[inline(always)]`, so that the small fixed-size lane arrays of
//! [`crate::fastmath`] and [`crate::bvn`] become full-width vector code. [`Isa::Avx512`] runs that
//! AVX2 body for eight candidates side by side with their tetrachoric-series integrals in the
//! eight lanes of one AVX-512 kernel ([`crate::risk::group_risk_on`]). The polynomials of
//! [`crate::fastmath`] (exp, the normal tails) use `mul_add`: one FMA instruction in the AVX2 and
//! AVX-512 builds, libm's `fma` in the baseline build, and both are the correctly rounded a * b + c,
//! while Rust never contracts a plain `a * b + c`; so every level gives bit-identical results
//! (tested). The price is the baseline's speed: a libm call per polynomial step made it 1.5-2.4x
//! slower on the recorded planning cycles, and it only runs on CPUs without AVX2 and FMA (x86-64
//! before 2013-2015) or under `IRPRED_ISA=baseline`; the AVX2 build gained 5-7 % on those cycles and
//! 10-11 % on the stress and multi-modal workloads (session 11, benches/README.md).
//!
//! Which level is fastest is the CPU's business, and the workload's. On the 2-vCPU Xeon of our
//! benchmarks a 512-bit build of the whole loop was 7-19 % slower than the AVX2 one, and the AVX-512
//! series batch 12-13 % faster on the dense workload but 1-5 % slower on the recorded planning
//! cycles (their integrals need few terms, so the batch saves little and the side-by-side walk
//! costs); on session 25's AMD host (CPU family 26) the batch made dense 28 % faster and the cycles
//! between 5 % slower and 3 % faster. So the default on AVX-512 CPUs, [`Isa::Avx512Auto`], decides per
//! group of candidates: the AVX2 loop, and the side-by-side walk for the next group of the same task
//! when a group's candidates needed at least [`WIDE_MIN_EXACT`] exact integrals each (neighbouring
//! candidates meet the same agents). Which path a group takes never changes a bit, so the choice
//! depends on nothing but speed. `IRPRED_ISA=avx512` batches every group, `avx512-auto` is the
//! default, `baseline|avx2` cap the choice (for benchmarks and debugging).
//!
//! Where the compiler vectorises a lane loop badly, the bodies take the operation from a `Lanes`
//! type parameter: `Portable` (the lane loops of [`crate::fastmath`]) in every build, `Avx2Lanes`
//! (intrinsics) in the AVX2 builds only. Today that is the bound's `exp4_exact`, whose four lanes the
//! compiler had split into 128-bit halves (session 26, benches/README.md), and the frame and fine
//! gates of four steps at once (`past_coarse4`: the steps of a track that pass the coarse gate, one
//! per lane; session 27).

use std::sync::atomic::{AtomicU8, Ordering};

use crate::probability::{AgentStep, EgoStep, Footprint, Gate, Prepared};

/// How a build of the hot loops computes the lane operations that the compiler vectorises poorly:
/// [`Portable`] leaves them to the compiler (every build), [`Avx2Lanes`] uses AVX2 intrinsics. The
/// bodies of [`crate::risk`] are generic over it, and each instruction-set build instantiates the
/// one it may run. Both give the same bits.
pub(crate) trait Lanes {
    /// [`crate::fastmath::exp4_exact`].
    fn exp4_exact(x: [f64; 4]) -> [f64; 4];

    /// [`Prepared::past_coarse`] of four (ego step, agent step) pairs, the steps `t`: each one that
    /// keeps a point pushed onto `prepared`, its step onto `steps`, in lane order.
    fn past_coarse4(
        ego: [&EgoStep; 4],
        agent: [&AgentStep; 4],
        t: [u32; 4],
        fp: &Footprint,
        gate: &Gate,
        out: (&mut Vec<Prepared>, &mut Vec<u32>),
    );
}

/// The portable lane code (the compiler's vectorisation).
pub(crate) struct Portable;

impl Lanes for Portable {
    #[inline(always)]
    fn exp4_exact(x: [f64; 4]) -> [f64; 4] {
        crate::fastmath::exp4_exact(x)
    }

    #[inline(always)]
    fn past_coarse4(
        ego: [&EgoStep; 4],
        agent: [&AgentStep; 4],
        t: [u32; 4],
        fp: &Footprint,
        gate: &Gate,
        (prepared, steps): (&mut Vec<Prepared>, &mut Vec<u32>),
    ) {
        for l in 0..4 {
            if let Some(p) = Prepared::past_coarse(ego[l], fp, agent[l], gate) {
                prepared.push(p);
                steps.push(t[l]);
            }
        }
    }
}

/// AVX2 intrinsics. Only the `#[target_feature(enable = "avx2,fma")]` builds of [`crate::risk`]
/// instantiate code with it, and they run only on CPUs that have both features ([`Isa::available`]);
/// its methods are `#[inline(always)]` and call `#[target_feature(enable = "avx2,fma")]` kernels,
/// which LLVM inlines into those builds (`exp4_exact_avx2`) or keeps as an AVX2 function of their
/// own (`past_coarse4_avx2`, measured faster out of line).
#[cfg(target_arch = "x86_64")]
pub(crate) struct Avx2Lanes;

#[cfg(target_arch = "x86_64")]
impl Lanes for Avx2Lanes {
    #[inline(always)]
    fn exp4_exact(x: [f64; 4]) -> [f64; 4] {
        // SAFETY: see `Avx2Lanes`: only reached from the AVX2 + FMA builds, after the CPU check.
        unsafe { crate::fastmath::exp4_exact_avx2(x) }
    }

    #[inline(always)]
    fn past_coarse4(
        ego: [&EgoStep; 4],
        agent: [&AgentStep; 4],
        t: [u32; 4],
        fp: &Footprint,
        gate: &Gate,
        out: (&mut Vec<Prepared>, &mut Vec<u32>),
    ) {
        // SAFETY: as above.
        unsafe { crate::probability::past_coarse4_avx2(ego, agent, t, fp, gate, out) }
    }
}

/// An instruction-set level of the hot loops.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Isa {
    /// The target's baseline (SSE2 on x86-64).
    Baseline,
    /// AVX2 with FMA (x86-64-v3).
    Avx2,
    /// AVX-512 F/VL/DQ CPUs, the default there: the AVX2 loop, and for each group of candidates
    /// after one whose candidates needed at least [`WIDE_MIN_EXACT`] exact integrals each, the
    /// [`Isa::Avx512`] walk (see the module docs).
    Avx512Auto,
    /// AVX-512 F/VL/DQ (x86-64-v4): the AVX2 loop with the series integrals of eight candidates
    /// batched in 512-bit lanes, for every group.
    Avx512,
}

/// [`cached`]'s "not computed yet".
const UNSET: u8 = u8::MAX;

/// `slot`'s level, computed by `compute` on first use. Not a `OnceLock`: a `fork()` while another
/// thread runs a `OnceLock`'s initialiser leaves the child's lock "running" for good, and its first
/// call would wait forever. Two threads may both compute the level; they store the same value.
fn cached(slot: &AtomicU8, compute: impl FnOnce() -> Isa) -> Isa {
    // In declaration order, so that `isa as u8` indexes it.
    const LEVELS: [Isa; 4] = [Isa::Baseline, Isa::Avx2, Isa::Avx512Auto, Isa::Avx512];
    match LEVELS.get(usize::from(slot.load(Ordering::Relaxed))) {
        Some(&isa) => isa,
        None => {
            let isa = compute();
            slot.store(isa as u8, Ordering::Relaxed);
            isa
        }
    }
}

/// Exact integrals per candidate, in a group of [`crate::risk::GROUP`], from which
/// [`Isa::Avx512Auto`] scores the next group of the same task side by side with the AVX-512 series
/// batch. The batch pays where most live steps need their integral (the dense workload: 755 per
/// candidate, 28 % faster side by side on session 25's AMD host) and loses a few per cent where few
/// do (the recorded planning cycles `cycle_00` / `01`: 18 / 11 per candidate: 5 % slower in session
/// 25, 1-2 % with session 30's faster batch). With that batch `cycle_02` (33 per candidate) gains too
/// (3 % in 15 of 16 alternated rounds; no difference in session 25), so the threshold lies between
/// 18 and 33. At 25 instead of 48, `cycle_00` / `01` / `02` ran 1.3 / 1.1 / 6.2 % faster by the median
/// of eight alternated rounds' changes (some of the first two's groups need more than their
/// averages), the workloads within the noise (benches/README.md, "Session 30").
pub const WIDE_MIN_EXACT: u64 = 25;

impl Isa {
    /// Every level this CPU can run, lowest first.
    pub fn available() -> Vec<Isa> {
        let mut out = vec![Isa::Baseline];
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                out.push(Isa::Avx2);
                if std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("avx512vl")
                    && std::arch::is_x86_feature_detected!("avx512dq")
                {
                    out.push(Isa::Avx512Auto);
                    out.push(Isa::Avx512);
                }
            }
        }
        out
    }

    /// The best level this CPU can run (detected once per process).
    pub fn best() -> Isa {
        static BEST: AtomicU8 = AtomicU8::new(UNSET);
        cached(&BEST, || *Isa::available().last().unwrap_or(&Isa::Baseline))
    }

    /// The level the scoring calls use: [`Isa::best`] up to [`Isa::Avx512Auto`] (see the module
    /// docs), or up to the level `IRPRED_ISA` names when it is set (read once per process).
    pub fn detected() -> Isa {
        static CHOICE: AtomicU8 = AtomicU8::new(UNSET);
        cached(&CHOICE, || {
            Isa::best().min(Isa::cap_from(std::env::var("IRPRED_ISA").ok().as_deref()))
        })
    }

    /// The cap an `IRPRED_ISA` value sets: `baseline`, `avx2`, `avx512-auto` or `avx512`;
    /// [`Isa::Avx512Auto`] when unset or unknown.
    pub fn cap_from(value: Option<&str>) -> Isa {
        match value {
            Some("baseline") => Isa::Baseline,
            Some("avx2") => Isa::Avx2,
            Some("avx512") => Isa::Avx512,
            _ => Isa::Avx512Auto,
        }
    }

    /// The level's name (`baseline`, `avx2`, `avx512`).
    pub fn name(self) -> &'static str {
        match self {
            Isa::Baseline => "baseline",
            Isa::Avx2 => "avx2",
            Isa::Avx512Auto => "avx512-auto",
            Isa::Avx512 => "avx512",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_stops_at_avx512_auto_and_the_variable_names_each_level() {
        assert_eq!(Isa::cap_from(None), Isa::Avx512Auto);
        assert_eq!(Isa::cap_from(Some("nonsense")), Isa::Avx512Auto);
        for isa in [Isa::Baseline, Isa::Avx2, Isa::Avx512Auto, Isa::Avx512] {
            assert_eq!(Isa::cap_from(Some(isa.name())), isa);
        }
        assert!(Isa::detected() <= Isa::best());
        // the two AVX-512 levels come together, the adaptive one first
        let all = Isa::available();
        assert_eq!(all.contains(&Isa::Avx512Auto), all.contains(&Isa::Avx512));
    }

    #[test]
    fn the_cached_level_is_the_computed_one_for_every_level() {
        for isa in [Isa::Baseline, Isa::Avx2, Isa::Avx512Auto, Isa::Avx512] {
            let slot = AtomicU8::new(UNSET);
            assert_eq!(cached(&slot, || isa), isa);
            // the second call reads the slot, not the closure
            assert_eq!(cached(&slot, || unreachable!()), isa);
        }
    }
}
