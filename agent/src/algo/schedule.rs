//! Linear schedules over the run (epsilon, exploration noise).

/// `start + (end - start) * clamp(t, 0, 1)`.
pub fn linear(start: f64, end: f64, t: f64) -> f64 {
    start + (end - start) * t.clamp(0.0, 1.0)
}
