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
