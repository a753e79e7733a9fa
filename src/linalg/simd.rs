//! Which SIMD path a hand-written kernel takes, chosen at run time. Every kernel with an
//! AVX2 + FMA version keeps its portable one (any CPU, and the reference the tests compare the
//! fast path with), so the choice is one small enum shared by all of them.

/// The instruction set a kernel uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SimdKernel {
    /// Plain Rust, any CPU.
    Portable,
    /// x86-64 AVX2 and FMA.
    Avx2Fma,
}

impl SimdKernel {
    /// The fastest kernel this CPU runs.
    pub fn best() -> Self {
        if Self::Avx2Fma.is_available() {
            Self::Avx2Fma
        } else {
            Self::Portable
        }
    }

    /// The faster kernel for the matrix-free products, whose AVX2 paths gather x and the
    /// positions by neighbour index (`vgatherdpd`): AVX2 + FMA, except on AMD cores without
    /// AVX-512 (Zen 1–3), which run the gathers as microcode. There the portable code wins:
    /// on the AMD EPYC (family 0x19, model 1: Zen 3) of docs/performance.md, session 9, the
    /// 3D product of A takes 525 ns per row portable against 675 with the gathers, the
    /// cycle's Â 184 against 202, in two sessions running. A fixed rule, not a timing at
    /// start-up: the kernel decides the last bits of every product, and the same case on the
    /// same machine must give the same bits.
    pub fn best_for_gathers() -> Self {
        match Self::best() {
            Self::Avx2Fma if slow_gathers() => Self::Portable,
            k => k,
        }
    }

    /// Whether this CPU can run the kernel.
    pub fn is_available(self) -> bool {
        match self {
            Self::Portable => true,
            #[cfg(target_arch = "x86_64")]
            Self::Avx2Fma => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(not(target_arch = "x86_64"))]
            Self::Avx2Fma => false,
        }
    }
}

/// AMD's vendor string and no AVX-512: the Zen generations whose gathers are microcoded.
#[cfg(target_arch = "x86_64")]
fn slow_gathers() -> bool {
    // SAFETY: CPUID leaf 0 exists on every x86-64 CPU (`unused_unsafe`: newer toolchains
    // declare the intrinsic safe).
    #[allow(unused_unsafe)]
    let leaf0 = unsafe { std::arch::x86_64::__cpuid(0) };
    // "AuthenticAMD" in EBX, EDX, ECX.
    let amd = leaf0.ebx == u32::from_le_bytes(*b"Auth")
        && leaf0.edx == u32::from_le_bytes(*b"enti")
        && leaf0.ecx == u32::from_le_bytes(*b"cAMD");
    amd && !std::arch::is_x86_feature_detected!("avx512f")
}

#[cfg(not(target_arch = "x86_64"))]
fn slow_gathers() -> bool {
    false
}
