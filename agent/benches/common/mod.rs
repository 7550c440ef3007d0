//! What the agent's benches share: one thread unless told otherwise, and the
//! iteration count from `BENCH_ITERS`.

/// Sets `RAYON_NUM_THREADS=1` when unset (to compare with
/// `torch.set_num_threads(1)`) and returns `BENCH_ITERS` or `default_iters`.
pub fn setup(default_iters: usize) -> usize {
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        // SAFETY: single-threaded here, before candle reads it.
        unsafe { std::env::set_var("RAYON_NUM_THREADS", "1") };
    }
    std::env::var("BENCH_ITERS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default_iters)
}
