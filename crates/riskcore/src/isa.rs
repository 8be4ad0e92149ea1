//! The instruction set the hot loops run on, chosen at run time.
//!
//! Entry points: [`Isa`] and [`Isa::detected`]. The scoring loop of one candidate is compiled three
//! times (AVX-512, AVX2 + FMA, and the x86-64 baseline or the target's default elsewhere) from one
//! body whose callees are all `#[inline(always)]`, so that the small fixed-size lane arrays of
//! [`crate::fastmath`] and [`crate::bvn`] become full-width vector code. No `mul_add` is used and
//! Rust never contracts `a * b + c`, so the three builds give bit-identical results (tested).
//! `IRPRED_ISA=baseline|avx2|avx512` caps the choice (for benchmarks and debugging).

use std::sync::OnceLock;

/// An instruction-set level of the hot loops.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Isa {
    /// The target's baseline (SSE2 on x86-64).
    Baseline,
    /// AVX2 with FMA (x86-64-v3).
    Avx2,
    /// AVX-512 F/VL/DQ (x86-64-v4).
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

    /// The level the scoring calls use: [`Isa::best`], capped by `IRPRED_ISA` when set (read once
    /// per process).
    pub fn detected() -> Isa {
        static CHOICE: OnceLock<Isa> = OnceLock::new();
        *CHOICE.get_or_init(|| {
            let best = Isa::best();
            let cap = match std::env::var("IRPRED_ISA").ok().as_deref() {
                Some("baseline") => Isa::Baseline,
                Some("avx2") => Isa::Avx2,
                _ => Isa::Avx512,
            };
            best.min(cap)
        })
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
