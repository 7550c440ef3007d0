//! Exploration noise for DDPG and TD3, in units of half the action range
//! (the caller scales it to the box): Gaussian, or Ornstein-Uhlenbeck with
//! one state per actor, reset when that actor's episode ends.
//!
//! The sigma is an argument of every draw rather than a field, so the loop
//! can anneal it (`noise_sigma` -> `noise_sigma_final`).

use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

use crate::algo::schedule::linear;
use crate::{Error, Result};

/// Exploration noise of DDPG and TD3.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NoiseKind {
    /// Independent `N(0, sigma^2)` per step.
    Gaussian,
    /// Ornstein-Uhlenbeck, temporally correlated, reset at each episode start.
    Ou,
}

/// The exploration noise and its schedule (the config's `noise*` and `ou_*`
/// fields).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NoiseConfig {
    /// `gaussian` or `ou`.
    pub noise: NoiseKind,
    /// Noise std (Gaussian) or diffusion (OU) at the start, in units of half
    /// the action range.
    pub noise_sigma: f64,
    /// The sigma the noise anneals to (linearly).
    pub noise_sigma_final: f64,
    /// Fraction of the run over which sigma anneals.
    pub noise_fraction: f64,
    /// OU mean reversion rate theta.
    pub ou_theta: f64,
    /// OU time step dt.
    pub ou_dt: f64,
}

impl Default for NoiseConfig {
    fn default() -> Self {
        NoiseConfig {
            noise: NoiseKind::Gaussian,
            noise_sigma: 0.1,
            noise_sigma_final: 0.1,
            noise_fraction: 1.0,
            ou_theta: 0.15,
            ou_dt: 1e-2,
        }
    }
}

impl NoiseConfig {
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Config(m));
        for (name, v) in [
            ("noise_sigma", self.noise_sigma),
            ("noise_sigma_final", self.noise_sigma_final),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return bad(format!("{name} must be >= 0, got {v}"));
            }
        }
        if !(self.noise_fraction > 0.0 && self.noise_fraction <= 1.0) {
            return bad(format!(
                "noise_fraction must be in (0, 1], got {}",
                self.noise_fraction
            ));
        }
        if !(self.ou_theta > 0.0 && self.ou_dt > 0.0 && self.ou_theta * self.ou_dt <= 1.0) {
            return bad(format!(
                "ou_theta and ou_dt must be > 0 with theta * dt <= 1, got {} and {}",
                self.ou_theta, self.ou_dt
            ));
        }
        Ok(())
    }

    /// The noise's sigma at `progress` in [0, 1] of the run.
    pub fn sigma_at(&self, progress: f64) -> f64 {
        linear(
            self.noise_sigma,
            self.noise_sigma_final,
            progress / self.noise_fraction,
        )
    }
}

pub struct Noise {
    cfg: NoiseConfig,
    dim: usize,
    /// OU: `[actors * dim]`, grown as actors appear; unused by Gaussian noise.
    state: Vec<f32>,
}

impl Noise {
    pub fn new(cfg: NoiseConfig, dim: usize) -> Noise {
        Noise {
            cfg,
            dim,
            state: Vec::new(),
        }
    }

    /// Writes actor `actor`'s next noise vector (`dim` values) into `out`.
    /// OU: `x <- x - theta x dt + sigma sqrt(dt) N(0, 1)`, mean 0.
    pub fn sample(&mut self, actor: usize, sigma: f64, rng: &mut dyn Rng, out: &mut [f32]) {
        match self.cfg.noise {
            NoiseKind::Gaussian => {
                for o in out.iter_mut() {
                    *o = (sigma * standard_normal(rng)) as f32;
                }
            }
            NoiseKind::Ou => {
                let need = (actor + 1) * self.dim;
                if self.state.len() < need {
                    self.state.resize(need, 0.0);
                }
                let (theta, dt) = (self.cfg.ou_theta, self.cfg.ou_dt);
                let x = &mut self.state[actor * self.dim..need];
                for (xi, o) in x.iter_mut().zip(out.iter_mut()) {
                    let next =
                        *xi as f64 * (1.0 - theta * dt) + sigma * dt.sqrt() * standard_normal(rng);
                    *xi = next as f32;
                    *o = *xi;
                }
            }
        }
    }

    /// Restarts actor `actor`'s OU process at 0 (its episode ended).
    pub fn reset(&mut self, actor: usize) {
        if let Some(x) = self.state.get_mut(actor * self.dim..(actor + 1) * self.dim) {
            x.fill(0.0);
        }
    }
}

/// A standard normal draw (Box-Muller; two uniforms per draw, the second
/// value is not kept so that the stream stays a function of the draw count).
pub fn standard_normal(rng: &mut dyn Rng) -> f64 {
    // 1 - u is in (0, 1], so the log is finite.
    let u1 = 1.0 - rng.random::<f64>();
    let u2 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_pcg::Pcg64;

    fn mean_var(xs: &[f64]) -> (f64, f64) {
        let n = xs.len() as f64;
        let m = xs.iter().sum::<f64>() / n;
        (m, xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n)
    }

    #[test]
    fn standard_normal_moments() {
        let mut rng = Pcg64::seed_from_u64(1);
        let xs: Vec<f64> = (0..100_000).map(|_| standard_normal(&mut rng)).collect();
        let (m, v) = mean_var(&xs);
        // Standard errors: 0.003 for the mean, 0.0045 for the variance.
        assert!(m.abs() < 0.015, "mean {m}");
        assert!((v - 1.0).abs() < 0.025, "variance {v}");
    }

    #[test]
    fn gaussian_noise_has_sigma() {
        let cfg = NoiseConfig::default();
        let mut noise = Noise::new(cfg, 2);
        let mut rng = Pcg64::seed_from_u64(2);
        let mut xs = Vec::new();
        let mut out = [0f32; 2];
        for _ in 0..20_000 {
            noise.sample(0, 0.3, &mut rng, &mut out);
            xs.extend(out.iter().map(|&x| x as f64));
        }
        let (m, v) = mean_var(&xs);
        assert!(m.abs() < 0.01, "mean {m}");
        assert!((v.sqrt() - 0.3).abs() < 0.01, "std {}", v.sqrt());
    }

    /// OU from x0 = 1 over n steps: `E[x_n] = x0 rho^n` and `Var[x_n] =
    /// sigma^2 dt (1 - rho^2n) / (1 - rho^2)` with `rho = 1 - theta dt`,
    /// checked over 4000 independent actors. Tolerances: 0.02 on the mean
    /// (4.5 standard errors of 0.0045) and 10% on the variance (4.5 of 2.2%).
    #[test]
    fn ou_reverts_to_zero_with_the_predicted_spread() {
        let (theta, dt, sigma, n, actors) = (0.5, 0.1, 0.3, 20, 4000);
        let cfg = NoiseConfig {
            noise: NoiseKind::Ou,
            ou_theta: theta,
            ou_dt: dt,
            ..NoiseConfig::default()
        };
        let mut noise = Noise::new(cfg, 1);
        let mut rng = Pcg64::seed_from_u64(3);
        let mut out = [0f32; 1];
        let mut last = Vec::with_capacity(actors);
        for a in 0..actors {
            noise.sample(a, 0.0, &mut rng, &mut out);
            noise.state[a] = 1.0;
            for _ in 0..n {
                noise.sample(a, sigma, &mut rng, &mut out);
            }
            last.push(out[0] as f64);
        }
        let rho: f64 = 1.0 - theta * dt;
        let want_mean = rho.powi(n);
        let want_var = sigma * sigma * dt * (1.0 - rho.powi(2 * n)) / (1.0 - rho * rho);
        let (m, v) = mean_var(&last);
        assert!((m - want_mean).abs() < 0.02, "mean {m} vs {want_mean}");
        assert!((v / want_var - 1.0).abs() < 0.1, "var {v} vs {want_var}");
        // Without diffusion it decays exactly geometrically, and reset zeroes it.
        noise.state[0] = 1.0;
        noise.sample(0, 0.0, &mut rng, &mut out);
        assert!((out[0] as f64 - rho).abs() < 1e-7);
        noise.reset(0);
        noise.sample(0, 0.0, &mut rng, &mut out);
        assert_eq!(out[0], 0.0);
    }
}
