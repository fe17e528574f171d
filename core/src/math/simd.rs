//! Which vector instructions the numeric kernels run with, chosen once at run time: AVX-512
//! where the CPU has it, else AVX2 + FMA, else the portable build. Every kernel is one generic
//! loop compiled three times (`#[target_feature]`), so the three paths compute the same thing.
//!
//! `MTPILCO_SIMD=portable|avx2|avx512` asks for a lower path than the CPU's best (to measure
//! what a path is worth, or to compare results); a path above the CPU's is refused with a
//! message naming what the CPU has, and the best it has is used.

use std::sync::OnceLock;

/// A build of the kernels, lowest first.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Level {
    /// Whatever the compile target allows (SSE2 on x86-64), plain multiply-adds.
    Portable,
    /// 4 lanes of f64 and fused multiply-adds.
    Avx2Fma,
    /// 8 lanes of f64, fused multiply-adds, gathers.
    Avx512,
}

impl Level {
    /// The name `MTPILCO_SIMD` takes and the benches print.
    pub fn name(self) -> &'static str {
        match self {
            Level::Portable => "portable",
            Level::Avx2Fma => "avx2",
            Level::Avx512 => "avx512",
        }
    }

    fn parse(name: &str) -> Option<Level> {
        [Level::Portable, Level::Avx2Fma, Level::Avx512].into_iter().find(|l| l.name() == name)
    }
}

/// The best build the running CPU supports.
pub fn best_supported() -> Level {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::is_x86_feature_detected as has;
        if has!("avx512f") && has!("fma") {
            return Level::Avx512;
        }
        if has!("avx2") && has!("fma") {
            return Level::Avx2Fma;
        }
    }
    Level::Portable
}

/// Whether the running CPU can run `level`'s build.
pub fn supported(level: Level) -> bool {
    level <= best_supported()
}

/// The builds the running CPU can run, lowest first: what the tests compare. Says on standard
/// error which builds this CPU cannot check.
pub fn runnable() -> Vec<Level> {
    let all = [Level::Portable, Level::Avx2Fma, Level::Avx512];
    let missing: Vec<&str> = all.iter().filter(|l| !supported(**l)).map(|l| l.name()).collect();
    if !missing.is_empty() {
        eprintln!("this CPU cannot run the {} build of the kernels: not checked here", missing.join(", "));
    }
    all.into_iter().filter(|l| supported(*l)).collect()
}

/// The build every kernel uses in this process (cached on first use).
pub fn level() -> Level {
    static LEVEL: OnceLock<Level> = OnceLock::new();
    *LEVEL.get_or_init(|| {
        let best = best_supported();
        let Ok(asked) = std::env::var("MTPILCO_SIMD") else { return best };
        match Level::parse(asked.trim()) {
            Some(l) if l <= best => l,
            Some(l) => {
                eprintln!("MTPILCO_SIMD={}: this CPU has at most {}; using {}", l.name(), best.name(), best.name());
                best
            }
            None => {
                eprintln!("MTPILCO_SIMD={asked}: not one of portable, avx2, avx512; using {}", best.name());
                best
            }
        }
    })
}

/// Runs one generic body compiled for `level`. A macro rather than a function because a
/// `#[target_feature]` build needs its own function item around the inlined body.
///
/// `dispatch!(level, fn name<FMA>(args: Types) -> Ret { body })` expands to the three builds
/// and the `match` that picks one; `FMA` is a `const bool` the body may read (true where the
/// build has fused multiply-adds: in software they are slow). `level` must be [`supported`]
/// (asserted).
macro_rules! dispatch {
    ($level:expr, fn $name:ident<$fma:ident>($($arg:ident : $ty:ty),* $(,)?) -> $ret:ty $body:block) => {{
        #[inline(always)]
        fn $name<const $fma: bool>($($arg: $ty),*) -> $ret $body
        let level: $crate::math::simd::Level = $level;
        assert!($crate::math::simd::supported(level), "the CPU cannot run the {} kernels", level.name());
        match level {
            #[cfg(target_arch = "x86_64")]
            $crate::math::simd::Level::Avx512 => {
                #[inline(never)]
                #[target_feature(enable = "avx512f,avx2,fma")]
                fn wide($($arg: $ty),*) -> $ret {
                    $name::<true>($($arg),*)
                }
                // SAFETY: the CPU has AVX-512F and FMA (asserted just above).
                #[allow(unsafe_code)]
                let out = unsafe { wide($($arg),*) };
                out
            }
            #[cfg(target_arch = "x86_64")]
            $crate::math::simd::Level::Avx2Fma => {
                #[inline(never)]
                #[target_feature(enable = "avx2,fma")]
                fn narrow($($arg: $ty),*) -> $ret {
                    $name::<true>($($arg),*)
                }
                // SAFETY: the CPU has AVX2 and FMA (asserted just above).
                #[allow(unsafe_code)]
                let out = unsafe { narrow($($arg),*) };
                out
            }
            _ => $name::<false>($($arg),*),
        }
    }};
}
pub(crate) use dispatch;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_are_ordered_and_named_for_the_environment_variable() {
        assert!(Level::Portable < Level::Avx2Fma && Level::Avx2Fma < Level::Avx512);
        for l in [Level::Portable, Level::Avx2Fma, Level::Avx512] {
            assert_eq!(Level::parse(l.name()), Some(l));
        }
        assert_eq!(Level::parse("sse9"), None);
        assert!(supported(Level::Portable));
        assert!(supported(level()));
    }
}
