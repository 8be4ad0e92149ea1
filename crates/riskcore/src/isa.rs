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
//! Which level is fastest is the CPU's business. On the 2-vCPU Xeon of our benchmarks a 512-bit
//! build of the whole loop was 7-19 % slower than the AVX2 one, and the AVX-512 series batch is
//! 12-13 % faster on the dense workload but 1-5 % slower on the recorded planning cycles (their
//! integrals need few terms, so the batch saves little and the side-by-side walk costs), so the
//! default stops at AVX2: `IRPRED_ISA=avx512` selects the batch, `baseline|avx2` cap the choice (for
//! benchmarks and debugging).

use std::sync::OnceLock;

/// An instruction-set level of the hot loops.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Isa {
    /// The target's baseline (SSE2 on x86-64).
    Baseline,
    /// AVX2 with FMA (x86-64-v3).
    Avx2,
    /// AVX-512 F/VL/DQ (x86-64-v4): the AVX2 loop with the series integrals of eight candidates
    /// batched in 512-bit lanes.
    Avx512,
}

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
                    out.push(Isa::Avx512);
                }
            }
        }
        out
    }

    /// The best level this CPU can run (detected once per process).
    pub fn best() -> Isa {
        static BEST: OnceLock<Isa> = OnceLock::new();
        *BEST.get_or_init(|| *Isa::available().last().unwrap_or(&Isa::Baseline))
    }

    /// The level the scoring calls use: [`Isa::best`] up to [`Isa::Avx2`] (see the module docs),
    /// or up to the level `IRPRED_ISA` names when it is set (read once per process).
    pub fn detected() -> Isa {
        static CHOICE: OnceLock<Isa> = OnceLock::new();
        *CHOICE.get_or_init(|| {
            Isa::best().min(Isa::cap_from(std::env::var("IRPRED_ISA").ok().as_deref()))
        })
    }

    /// The cap an `IRPRED_ISA` value sets: `baseline`, `avx2` or `avx512`; [`Isa::Avx2`] when unset
    /// or unknown.
    pub fn cap_from(value: Option<&str>) -> Isa {
        match value {
            Some("baseline") => Isa::Baseline,
            Some("avx512") => Isa::Avx512,
            _ => Isa::Avx2,
        }
    }

    /// The level's name (`baseline`, `avx2`, `avx512`).
    pub fn name(self) -> &'static str {
        match self {
            Isa::Baseline => "baseline",
            Isa::Avx2 => "avx2",
            Isa::Avx512 => "avx512",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_stops_at_avx2_and_the_variable_names_each_level() {
        assert_eq!(Isa::cap_from(None), Isa::Avx2);
        assert_eq!(Isa::cap_from(Some("nonsense")), Isa::Avx2);
        assert_eq!(Isa::cap_from(Some("baseline")), Isa::Baseline);
        assert_eq!(Isa::cap_from(Some("avx512")), Isa::Avx512);
        assert!(Isa::detected() <= Isa::best());
    }
}
