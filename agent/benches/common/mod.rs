//! What the agent's benches share: one thread unless told otherwise, the
//! iteration count from `BENCH_ITERS`, wall-clock and on-CPU timing, and
//! their square RGB frames.

use std::time::Instant;

use agent::nets::ImageShape;

/// A `side` x `side` RGB frame.
pub const fn rgb(side: usize) -> ImageShape {
    ImageShape {
        height: side,
        width: side,
        channels: 3,
    }
}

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

/// The first command-line word that is not a flag: run only the cases
/// whose name contains it.
pub fn only() -> Option<String> {
    std::env::args().skip(1).find(|a| !a.starts_with('-'))
}

/// One line per case: wall-clock and on-CPU p50 and mean per call, and the wall p90.
pub fn report(name: &str, (wall, cpu): (Vec<f64>, Vec<f64>)) {
    let stats = |mut ms: Vec<f64>| {
        ms.sort_by(f64::total_cmp);
        let p = |q: f64| ms[((ms.len() - 1) as f64 * q) as usize];
        (p(0.5), ms.iter().sum::<f64>() / ms.len() as f64, p(0.9))
    };
    let n = wall.len();
    let ((p50, mean, p90), (c50, cmean, _)) = (stats(wall), stats(cpu));
    println!(
        "{name:<36} p50 {p50:>8.2} ms  mean {mean:>8.2} ms  p90 {p90:>8.2} ms  \
         cpu p50 {c50:>8.2} ms  cpu mean {cmean:>8.2} ms  (n = {n})"
    );
}

/// Nanoseconds the process's threads have spent on a CPU.
fn cpu_ns() -> f64 {
    let tasks = std::fs::read_dir("/proc/self/task").expect("/proc/self/task");
    tasks
        .map(|task| {
            let path = task.expect("task").path().join("schedstat");
            let s = std::fs::read_to_string(path).expect("schedstat");
            let ns: u64 = s
                .split_whitespace()
                .next()
                .and_then(|v| v.parse().ok())
                .expect("schedstat field");
            ns as f64
        })
        .sum()
}

/// Wall-clock and on-CPU milliseconds of each call after a warm-up.
pub fn time(iters: usize, mut f: impl FnMut(usize)) -> (Vec<f64>, Vec<f64>) {
    let warmup = iters / 10 + 3;
    let (mut wall, mut cpu) = (Vec::with_capacity(iters), Vec::with_capacity(iters));
    for i in 0..warmup + iters {
        let (t, c) = (Instant::now(), cpu_ns());
        f(i);
        if i >= warmup {
            wall.push(t.elapsed().as_secs_f64() * 1e3);
            cpu.push((cpu_ns() - c) * 1e-6);
        }
    }
    (wall, cpu)
}
