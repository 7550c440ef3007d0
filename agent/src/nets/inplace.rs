//! In-place element-wise kernels on parameter buffers (Adam, target-network
//! blending), as candle in-place ops so that they write into the `Var`s'
//! storage without allocating.
//!
//! Each kernel is also compiled for AVX2 and picked at run time: the crate
//! targets baseline x86-64 (SSE2), and these loops are memory-bound passes
//! over every parameter that run twice as wide with AVX2. No FMA contraction
//! happens (Rust never fuses `a * b + c`), so both versions give bit-identical
//! results.

use candle_core::{CpuStorage, Layout};

/// Defines `fn $name(args)` that runs `$body` built for AVX2 when the CPU has
/// it, and the baseline build otherwise.
macro_rules! kernel {
    ($(#[$doc:meta])* fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $body:block) => {
        $(#[$doc])*
        pub(crate) fn $name($($arg: $ty),*) {
            #[inline(always)]
            fn body($($arg: $ty),*) $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2")]
                fn avx2($($arg: $ty),*) {
                    body($($arg),*)
                }
                if std::arch::is_x86_feature_detected!("avx2") {
                    // SAFETY: the CPU supports AVX2, checked just above.
                    return unsafe { avx2($($arg),*) };
                }
            }
            body($($arg),*)
        }
    };
}

kernel! {
    /// Adam's first moment: `m <- m + w (s g - m)` (PyTorch's `lerp_`, `w = 1 - beta1`).
    fn first_moment(m: &mut [f32], g: &[f32], w: f32, s: f32) {
        for (m, &g) in m.iter_mut().zip(g) {
            *m += w * (s * g - *m);
        }
    }
}

kernel! {
    /// Adam's second moment: `v <- beta v + w (s g)^2` (`w = 1 - beta2`).
    fn second_moment(v: &mut [f32], g: &[f32], beta: f32, w: f32, s: f32) {
        for (v, &g) in v.iter_mut().zip(g) {
            let g = s * g;
            *v = beta * *v + w * g * g;
        }
    }
}

kernel! {
    /// Adam's parameter step: `p <- p - lr m / (sqrt(v) / bc + eps)`.
    fn adam_step(p: &mut [f32], m: &[f32], v: &[f32], lr: f32, bc: f32, eps: f32) {
        for ((p, &m), &v) in p.iter_mut().zip(m).zip(v) {
            *p -= lr * m / (v.sqrt() / bc + eps);
        }
    }
}

kernel! {
    /// `d <- eta s + keep d` (`keep = 1 - eta`).
    fn blend(d: &mut [f32], s: &[f32], eta: f32, keep: f32) {
        for (d, &s) in d.iter_mut().zip(s) {
            *d = eta * s + keep * *d;
        }
    }
}

kernel! {
    /// Adds the sum of squares of `x` to `out` (eight f32 lanes so that the
    /// loop vectorises; lanes are combined in f64).
    fn sum_sq(x: &[f32], out: &mut f64) {
        let mut lanes = [0f32; 8];
        let chunks = x.chunks_exact(8);
        let rest = chunks.remainder();
        for c in chunks {
            for (l, &v) in lanes.iter_mut().zip(c) {
                *l += v * v;
            }
        }
        *out += lanes.iter().map(|&l| l as f64).sum::<f64>()
            + rest.iter().map(|&v| (v as f64) * (v as f64)).sum::<f64>();
    }
}

/// The contiguous `f32` values a layout selects (the kernels only take
/// contiguous buffers).
pub(crate) fn f32_slice<'a>(s: &'a CpuStorage, l: &Layout) -> candle_core::Result<&'a [f32]> {
    let Some((a, b)) = l.contiguous_offsets() else {
        candle_core::bail!("expected a contiguous tensor");
    };
    match s {
        CpuStorage::F32(v) => Ok(&v[a..b]),
        _ => candle_core::bail!("expected f32 values"),
    }
}

pub(crate) fn f32_slice_mut<'a>(
    s: &'a mut CpuStorage,
    l: &Layout,
) -> candle_core::Result<&'a mut [f32]> {
    let Some((a, b)) = l.contiguous_offsets() else {
        candle_core::bail!("expected a contiguous tensor");
    };
    match s {
        CpuStorage::F32(v) => Ok(&mut v[a..b]),
        _ => candle_core::bail!("expected f32 values"),
    }
}

/// Fails unless `a` and `b` hold the same number of values.
pub(crate) fn same_len(op: &str, a: usize, b: usize) -> candle_core::Result<()> {
    if a != b {
        candle_core::bail!("{op}: {b} values for a buffer of {a}");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernels_match_scalar_formulas() {
        let g: Vec<f32> = (0..19).map(|i| (i as f32 - 9.0) * 0.37).collect();
        let mut m: Vec<f32> = (0..19).map(|i| i as f32 * 0.1).collect();
        let m0 = m.clone();
        first_moment(&mut m, &g, 0.1, 0.5);
        for i in 0..19 {
            assert_eq!(m[i], m0[i] + 0.1 * (0.5 * g[i] - m0[i]));
        }
        let mut v = m0.clone();
        second_moment(&mut v, &g, 0.999, 0.001, 2.0);
        for i in 0..19 {
            assert_eq!(v[i], 0.999 * m0[i] + 0.001 * (2.0 * g[i]) * (2.0 * g[i]));
        }
        let mut p = g.clone();
        adam_step(&mut p, &m, &v, 0.01, 0.5, 1e-8);
        for i in 0..19 {
            assert_eq!(p[i], g[i] - 0.01 * m[i] / (v[i].sqrt() / 0.5 + 1e-8));
        }
        let mut d = m0.clone();
        blend(&mut d, &g, 0.25, 0.75);
        for i in 0..19 {
            assert_eq!(d[i], 0.25 * g[i] + 0.75 * m0[i]);
        }
        let mut s = 1.0;
        sum_sq(&g, &mut s);
        let want: f64 = 1.0 + g.iter().map(|&x| (x as f64).powi(2)).sum::<f64>();
        assert!((s - want).abs() < 1e-4, "{s} vs {want}");
    }
}
