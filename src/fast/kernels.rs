//! Register-blocked micro-kernels of the fast CPU engine, one set per instruction set, picked at
//! run time.
//!
//! A tile is `mr` output pixels of one row by `nb` output channels (one block of the packed
//! weights). It accumulates, over the taps that reach the input, `Σ_ci in[pixel][ci] * w[tap][ci][..nb]`:
//! per input channel, `nv` weight vectors are loaded once and every pixel's input value is broadcast
//! against them, so `mr * nv` accumulators stay in registers for the whole reduction. Each pixel of
//! each tap has its own source pointer: padding and the off-grid taps of a transposed conv point at
//! a zero row, so edges need no branch in the inner loop. After the first chunk of input channels
//! the accumulators start from what `acc` holds, so a caller can split the reduction into
//! cache-sized chunks (see `conv.rs`).
//!
//! The bodies are written once as a macro and expanded per instruction set with that set's vector
//! type and intrinsics inside a `#[target_feature]` function, so every accumulator is a named
//! register-sized value the compiler keeps in registers (no reliance on auto-vectorisation).

/// The largest tile width of any kernel set, in pixels.
pub const MAX_MR: usize = 12;

/// One tap of a tile: where its `[cin][nb]` weight panel starts, and each pixel's input row.
#[derive(Clone, Copy)]
pub struct Tap {
    /// Weights `[cin][nb]` of this tap for the current channel block.
    pub w: *const f32,
    /// Input channels of each tile pixel (`cin` values), or the zero row.
    pub src: [*const f32; MAX_MR],
}

/// A kernel: sums `taps` over input channels `ci0..ci0 + kc` into `acc`, `[mr][nb]` row-major,
/// adding to what `acc` holds, or (`ci0 == 0`) overwriting it: the first chunk of a reduction
/// needs no zeroed buffer.
///
/// # Safety
/// Every source pointer of `taps` must be readable for `ci0 + kc` values (`w`: `(ci0 + kc) * nb`),
/// and `acc` readable and writable for `mr * nb`.
pub type KernelFn = unsafe fn(taps: &[Tap], ci0: usize, kc: usize, acc: *mut f32);

/// The kernels of one instruction set.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    /// x86-64 AVX-512F: 16 lanes, tiles up to 12 pixels x 32 channels.
    Avx512,
    /// x86-64 AVX2 + FMA: 8 lanes, tiles up to 6 pixels x 16 channels.
    Avx2,
    /// aarch64 NEON: 4 lanes, tiles up to 12 pixels x 8 channels.
    Neon,
    /// Plain Rust for any other CPU.
    Portable,
}

impl Isa {
    /// The best set this CPU runs (a lower one: [`crate::EngineConfig::cpu_isa`]).
    pub fn detect() -> Isa {
        Self::best()
    }

    fn best() -> Isa {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                return Isa::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                return Isa::Avx2;
            }
        }
        #[cfg(target_arch = "aarch64")]
        {
            return Isa::Neon;
        }
        #[allow(unreachable_code)]
        Isa::Portable
    }

    /// Whether this CPU can run the set.
    pub fn supported(self) -> bool {
        match self {
            Isa::Portable => true,
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => std::arch::is_x86_feature_detected!("avx512f"),
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma"),
            #[cfg(target_arch = "aarch64")]
            Isa::Neon => true,
            #[allow(unreachable_patterns)]
            _ => false,
        }
    }

    /// Every set this CPU runs, best first.
    pub fn all_supported() -> Vec<Isa> {
        [Isa::Avx512, Isa::Avx2, Isa::Neon, Isa::Portable].into_iter().filter(|i| i.supported()).collect()
    }

    /// `avx512`, `avx2`, `neon`, `portable`.
    pub fn name(self) -> &'static str {
        match self {
            Isa::Avx512 => "avx512",
            Isa::Avx2 => "avx2",
            Isa::Neon => "neon",
            Isa::Portable => "portable",
        }
    }

    /// `avx512`, `avx2`, `neon` or `portable` (`SAFEUAV_CPU_ISA`).
    pub fn from_name(s: &str) -> Option<Isa> {
        [Isa::Avx512, Isa::Avx2, Isa::Neon, Isa::Portable].into_iter().find(|i| i.name() == s)
    }

    /// Lanes of one vector.
    pub fn lanes(self) -> usize {
        match self {
            Isa::Avx512 => 16,
            Isa::Avx2 | Isa::Portable => 8,
            Isa::Neon => 4,
        }
    }

    /// The kernels for channel blocks of `nv` vectors (1 or 2), widest tile first.
    pub fn kernels(self, nv: usize) -> Kernels {
        match (self, nv) {
            #[cfg(target_arch = "x86_64")]
            (Isa::Avx512, 1) => Kernels { mr: [12, 8, 4], f: [avx512::nv1_12, avx512::nv1_8, avx512::nv1_4] },
            #[cfg(target_arch = "x86_64")]
            (Isa::Avx512, _) => Kernels { mr: [12, 8, 4], f: [avx512::nv2_12, avx512::nv2_8, avx512::nv2_4] },
            #[cfg(target_arch = "x86_64")]
            (Isa::Avx2, 1) => Kernels { mr: [8, 4, 2], f: [avx2::nv1_8, avx2::nv1_4, avx2::nv1_2] },
            #[cfg(target_arch = "x86_64")]
            (Isa::Avx2, _) => Kernels { mr: [6, 4, 2], f: [avx2::nv2_6, avx2::nv2_4, avx2::nv2_2] },
            #[cfg(target_arch = "aarch64")]
            (Isa::Neon, 1) => Kernels { mr: [12, 8, 4], f: [neon::nv1_12, neon::nv1_8, neon::nv1_4] },
            #[cfg(target_arch = "aarch64")]
            (Isa::Neon, _) => Kernels { mr: [12, 8, 4], f: [neon::nv2_12, neon::nv2_8, neon::nv2_4] },
            (_, 1) => Kernels { mr: [4, 2, 1], f: [portable::nv1_4, portable::nv1_2, portable::nv1_1] },
            _ => Kernels { mr: [4, 2, 1], f: [portable::nv2_4, portable::nv2_2, portable::nv2_1] },
        }
    }
}

/// Three tile widths of one channel-block width, widest first.
#[derive(Clone, Copy)]
pub struct Kernels {
    /// Pixels per tile of each kernel.
    pub mr: [usize; 3],
    /// The kernels.
    pub f: [KernelFn; 3],
}

impl Kernels {
    /// The kernel for a run of `left` pixels: the narrowest that covers it, else the widest.
    pub fn for_run(&self, left: usize) -> (usize, KernelFn) {
        for i in (0..3).rev() {
            if left <= self.mr[i] {
                return (self.mr[i], self.f[i]);
            }
        }
        (self.mr[0], self.f[0])
    }
}

/// Expands to one kernel per `(name, nv, mr)`, given the vector type and its four operations.
macro_rules! kernels {
    ($feature:literal, $lanes:expr, $v:ty, $zero:expr, $load:path, $splat:path, $fma:path, $store:path;
     $($name:ident: $nv:literal x $mr:literal),* $(,)?) => {$(
        /// # Safety
        /// As [`super::KernelFn`]; the CPU must have the instruction set.
        #[target_feature(enable = $feature)]
        pub unsafe fn $name(taps: &[super::Tap], ci0: usize, kc: usize, acc: *mut f32) {
            const NB: usize = $nv * $lanes;
            let mut a: [[$v; $nv]; $mr] = [[$zero; $nv]; $mr];
            if ci0 > 0 {
                for p in 0..$mr {
                    for v in 0..$nv {
                        a[p][v] = $load(acc.add(p * NB + v * $lanes));
                    }
                }
            }
            for tap in taps {
                let mut w = tap.w.add(ci0 * NB);
                let src = tap.src;
                for ci in ci0..ci0 + kc {
                    let mut wv: [$v; $nv] = [$zero; $nv];
                    for v in 0..$nv {
                        wv[v] = $load(w.add(v * $lanes));
                    }
                    for p in 0..$mr {
                        let x = $splat(*src[p].add(ci));
                        for v in 0..$nv {
                            a[p][v] = $fma(x, wv[v], a[p][v]);
                        }
                    }
                    w = w.add(NB);
                }
            }
            for p in 0..$mr {
                for v in 0..$nv {
                    $store(acc.add(p * NB + v * $lanes), a[p][v]);
                }
            }
        }
    )*};
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;
    #[inline(always)]
    unsafe fn fma(a: __m512, b: __m512, c: __m512) -> __m512 {
        _mm512_fmadd_ps(a, b, c)
    }
    kernels!("avx512f", 16, __m512, _mm512_setzero_ps(), _mm512_loadu_ps, _mm512_set1_ps, fma, _mm512_storeu_ps;
        nv1_12: 1 x 12, nv1_8: 1 x 8, nv1_4: 1 x 4, nv2_12: 2 x 12, nv2_8: 2 x 8, nv2_4: 2 x 4);
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;
    #[inline(always)]
    unsafe fn fma(a: __m256, b: __m256, c: __m256) -> __m256 {
        _mm256_fmadd_ps(a, b, c)
    }
    kernels!("avx2,fma", 8, __m256, _mm256_setzero_ps(), _mm256_loadu_ps, _mm256_set1_ps, fma, _mm256_storeu_ps;
        nv1_8: 1 x 8, nv1_4: 1 x 4, nv1_2: 1 x 2, nv2_6: 2 x 6, nv2_4: 2 x 4, nv2_2: 2 x 2);
}

#[cfg(target_arch = "aarch64")]
mod neon {
    use std::arch::aarch64::*;
    #[inline(always)]
    unsafe fn fma(a: float32x4_t, b: float32x4_t, c: float32x4_t) -> float32x4_t {
        vfmaq_f32(c, a, b)
    }
    kernels!("neon", 4, float32x4_t, vdupq_n_f32(0.0), vld1q_f32, vdupq_n_f32, fma, vst1q_f32;
        nv1_12: 1 x 12, nv1_8: 1 x 8, nv1_4: 1 x 4, nv2_12: 2 x 12, nv2_8: 2 x 8, nv2_4: 2 x 4);
}

/// Plain Rust: an eight-lane array the compiler vectorises for whatever the target has.
mod portable {
    #[derive(Clone, Copy)]
    pub struct V([f32; 8]);
    const ZERO: V = V([0.0; 8]);
    #[inline(always)]
    unsafe fn load(p: *const f32) -> V {
        V(std::ptr::read_unaligned(p as *const [f32; 8]))
    }
    #[inline(always)]
    fn splat(x: f32) -> V {
        V([x; 8])
    }
    /// Multiply then add, not `mul_add`: without a hardware FMA that would be a libm call.
    #[inline(always)]
    fn fma(a: V, b: V, c: V) -> V {
        let mut r = c.0;
        for ((r, a), b) in r.iter_mut().zip(a.0).zip(b.0) {
            *r += a * b;
        }
        V(r)
    }
    #[inline(always)]
    unsafe fn store(p: *mut f32, v: V) {
        std::ptr::write_unaligned(p as *mut [f32; 8], v.0)
    }
    // The same body as `kernels!`, without `#[target_feature]`: it runs on the target's baseline.
    macro_rules! portable_kernels {
        ($($name:ident: $nv:literal x $mr:literal),*) => {$(
            /// # Safety
            /// As [`super::KernelFn`].
            pub unsafe fn $name(taps: &[super::Tap], ci0: usize, kc: usize, acc: *mut f32) {
                const NB: usize = $nv * 8;
                let mut a: [[V; $nv]; $mr] = [[ZERO; $nv]; $mr];
                if ci0 > 0 {
                    for p in 0..$mr {
                        for v in 0..$nv {
                            a[p][v] = load(acc.add(p * NB + v * 8));
                        }
                    }
                }
                for tap in taps {
                    let mut w = tap.w.add(ci0 * NB);
                    for ci in ci0..ci0 + kc {
                        let mut wv = [ZERO; $nv];
                        for v in 0..$nv {
                            wv[v] = load(w.add(v * 8));
                        }
                        for p in 0..$mr {
                            let x = splat(*tap.src[p].add(ci));
                            for v in 0..$nv {
                                a[p][v] = fma(x, wv[v], a[p][v]);
                            }
                        }
                        w = w.add(NB);
                    }
                }
                for p in 0..$mr {
                    for v in 0..$nv {
                        store(acc.add(p * NB + v * 8), a[p][v]);
                    }
                }
            }
        )*};
    }
    portable_kernels!(nv1_4: 1 x 4, nv1_2: 1 x 2, nv1_1: 1 x 1, nv2_4: 2 x 4, nv2_2: 2 x 2, nv2_1: 2 x 1);
}
