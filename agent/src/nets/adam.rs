//! Adam with PyTorch's semantics (`torch.optim.Adam`, no weight decay), its
//! moments kept as candle `Var`s so that a checkpoint can name and save them
//! (candle-nn's `AdamW` keeps them private).
//!
//! The step runs in place on the parameter and moment buffers: three passes
//! over each parameter and no allocation, which matters for the small MLPs
//! here, where the optimizer is a sizeable part of an update.

use candle_core::backprop::GradStore;
use candle_core::{CpuStorage, InplaceOp2, InplaceOp3, Layout, Tensor, Var};

use crate::nets::inplace;
use crate::{Error, Result};

/// Adam's hyperparameters; the defaults are PyTorch's.
#[derive(Debug, Clone, PartialEq)]
pub struct AdamConfig {
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    /// Rescale all gradients together so that their global L2 norm is at
    /// most this (PyTorch's `clip_grad_norm_`); `None` leaves them alone.
    pub max_grad_norm: Option<f64>,
}

impl Default for AdamConfig {
    fn default() -> Self {
        AdamConfig {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            max_grad_norm: None,
        }
    }
}

/// Adam over a fixed list of parameters.
pub struct Adam {
    cfg: AdamConfig,
    params: Vec<Var>,
    /// First moments, one per parameter, same shape.
    m: Vec<Var>,
    /// Second (uncentred) moments.
    v: Vec<Var>,
    steps: u64,
}

impl Adam {
    pub fn new(params: Vec<Var>, cfg: AdamConfig) -> Result<Adam> {
        let non_negative = |x: f64| x.is_finite() && x >= 0.0;
        let valid = non_negative(cfg.lr)
            && (0.0..1.0).contains(&cfg.beta1)
            && (0.0..1.0).contains(&cfg.beta2)
            && non_negative(cfg.eps)
            && cfg.max_grad_norm.is_none_or(|c| c.is_finite() && c > 0.0);
        if !valid {
            return Err(Error::Config(format!("bad Adam config {cfg:?}")));
        }
        let zeros = |p: &Var| Var::zeros(p.shape(), p.dtype(), p.device());
        let m = params
            .iter()
            .map(zeros)
            .collect::<candle_core::Result<_>>()?;
        let v = params
            .iter()
            .map(zeros)
            .collect::<candle_core::Result<_>>()?;
        Ok(Adam {
            cfg,
            params,
            m,
            v,
            steps: 0,
        })
    }

    pub fn config(&self) -> &AdamConfig {
        &self.cfg
    }

    pub fn params(&self) -> &[Var] {
        &self.params
    }

    /// First moments, in the order of [`Adam::params`].
    pub fn first_moments(&self) -> &[Var] {
        &self.m
    }

    /// Second moments, in the order of [`Adam::params`].
    pub fn second_moments(&self) -> &[Var] {
        &self.v
    }

    /// Steps taken so far (PyTorch's `state["step"]`, shared by all params).
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Restores the step count (bias correction depends on it).
    pub fn set_steps(&mut self, steps: u64) {
        self.steps = steps;
    }

    /// One step from the gradients of a `backward()`. Parameters without a
    /// gradient are left alone. Returns the global gradient norm before
    /// clipping when clipping is on (it is not computed otherwise).
    pub fn step(&mut self, grads: &GradStore) -> Result<Option<f64>> {
        let grads: Vec<Option<Tensor>> = self
            .params
            .iter()
            .map(|p| grads.get(p.as_tensor()).cloned())
            .collect();
        self.step_with(&grads)
    }

    /// One step from explicit gradients, `grads[i]` for `params()[i]`.
    pub fn step_with(&mut self, grads: &[Option<Tensor>]) -> Result<Option<f64>> {
        let _t = crate::run::timing::span(crate::run::timing::Part::Optimizer);
        if grads.len() != self.params.len() {
            return Err(Error::Shape(format!(
                "{} gradients for {} parameters",
                grads.len(),
                self.params.len()
            )));
        }
        let grads: Vec<Option<Tensor>> = grads
            .iter()
            .map(|g| g.as_ref().map(Tensor::contiguous).transpose())
            .collect::<candle_core::Result<_>>()?;
        // The norm costs a pass over every gradient: only taken when clipping.
        let norm = match self.cfg.max_grad_norm {
            Some(_) => {
                let mut sq = 0f64;
                for g in grads.iter().flatten() {
                    sum_sq(g, &mut sq)?;
                }
                Some(sq.sqrt())
            }
            None => None,
        };
        let scale = match (self.cfg.max_grad_norm, norm) {
            // PyTorch: clip_coef = max_norm / (total_norm + 1e-6), applied when < 1.
            (Some(c), Some(n)) => (c / (n + 1e-6)).min(1.0) as f32,
            _ => 1.0,
        };

        self.steps += 1;
        let t = self.steps as i32;
        let bc1 = 1.0 - self.cfg.beta1.powi(t);
        let bc2 = 1.0 - self.cfg.beta2.powi(t);
        let update = ParamUpdate {
            step_size: (self.cfg.lr / bc1) as f32,
            bc2_sqrt: bc2.sqrt() as f32,
            eps: self.cfg.eps as f32,
        };
        let first = Moment {
            beta: self.cfg.beta1 as f32,
            w: (1.0 - self.cfg.beta1) as f32,
            scale,
            second: false,
        };
        let second = Moment {
            beta: self.cfg.beta2 as f32,
            w: (1.0 - self.cfg.beta2) as f32,
            scale,
            second: true,
        };
        for (i, g) in grads.iter().enumerate() {
            let Some(g) = g else { continue };
            let (p, m, v) = (&self.params[i], &self.m[i], &self.v[i]);
            if g.shape() != p.shape() {
                return Err(Error::Shape(format!(
                    "gradient {:?} for parameter {:?}",
                    g.shape(),
                    p.shape()
                )));
            }
            m.as_tensor().inplace_op2(g, &first)?;
            v.as_tensor().inplace_op2(g, &second)?;
            p.as_tensor()
                .inplace_op3(m.as_tensor(), v.as_tensor(), &update)?;
        }
        Ok(norm)
    }
}

fn sum_sq(t: &Tensor, out: &mut f64) -> Result<()> {
    let (storage, layout) = t.storage_and_layout();
    let candle_core::Storage::Cpu(cpu) = &*storage else {
        return Err(Error::Shape("Adam runs on the CPU only".into()));
    };
    inplace::sum_sq(inplace::f32_slice(cpu, layout)?, out);
    Ok(())
}

/// One of Adam's moment updates, in place, from the gradient scaled by `scale`.
struct Moment {
    beta: f32,
    /// `1 - beta`, rounded from f64 as PyTorch does with its Python scalars.
    w: f32,
    scale: f32,
    second: bool,
}

impl InplaceOp2 for Moment {
    fn name(&self) -> &'static str {
        "adam-moment"
    }

    fn cpu_fwd(
        &self,
        dst: &mut CpuStorage,
        dst_l: &Layout,
        g: &CpuStorage,
        g_l: &Layout,
    ) -> candle_core::Result<()> {
        let d = inplace::f32_slice_mut(dst, dst_l)?;
        let g = inplace::f32_slice(g, g_l)?;
        inplace::same_len(self.name(), d.len(), g.len())?;
        if self.second {
            inplace::second_moment(d, g, self.beta, self.w, self.scale);
        } else {
            inplace::first_moment(d, g, self.w, self.scale);
        }
        Ok(())
    }
}

/// `p <- p - step_size * m / (sqrt(v) / sqrt(bc2) + eps)`, in place.
struct ParamUpdate {
    step_size: f32,
    bc2_sqrt: f32,
    eps: f32,
}

impl InplaceOp3 for ParamUpdate {
    fn name(&self) -> &'static str {
        "adam-param"
    }

    fn cpu_fwd(
        &self,
        dst: &mut CpuStorage,
        dst_l: &Layout,
        m: &CpuStorage,
        m_l: &Layout,
        v: &CpuStorage,
        v_l: &Layout,
    ) -> candle_core::Result<()> {
        let p = inplace::f32_slice_mut(dst, dst_l)?;
        let m = inplace::f32_slice(m, m_l)?;
        let v = inplace::f32_slice(v, v_l)?;
        inplace::same_len(self.name(), p.len(), m.len())?;
        inplace::same_len(self.name(), p.len(), v.len())?;
        inplace::adam_step(p, m, v, self.step_size, self.bc2_sqrt, self.eps);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    fn var(x: &[f32]) -> Var {
        Var::from_slice(x, x.len(), &Device::Cpu).unwrap()
    }

    fn vals(v: &Var) -> Vec<f32> {
        v.as_tensor().to_vec1().unwrap()
    }

    fn grad(x: &[f32]) -> Option<Tensor> {
        Some(Tensor::from_slice(x, x.len(), &Device::Cpu).unwrap())
    }

    /// Two steps on a two-element parameter against the formulas worked by hand.
    #[test]
    fn matches_hand_computed_steps() {
        let p = var(&[1.0, -2.0]);
        let cfg = AdamConfig {
            lr: 0.1,
            ..Default::default()
        };
        let mut adam = Adam::new(vec![p.clone()], cfg).unwrap();
        // Step 1, g = (0.5, -1): m = 0.1 g, v = 0.001 g^2, m_hat = g, v_hat = g^2,
        // so the step is lr * g / (|g| + eps) = 0.1 * sign(g) (up to eps).
        assert_eq!(adam.step_with(&[grad(&[0.5, -1.0])]).unwrap(), None);
        let want = [
            1.0 - 0.1 * 0.5 / (0.5 + 1e-8),
            -2.0 + 0.1 * 1.0 / (1.0 + 1e-8),
        ];
        for (g, w) in vals(&p).iter().zip(want) {
            assert!((*g as f64 - w).abs() < 1e-6, "{g} vs {w}");
        }
        assert!((vals(&adam.first_moments()[0])[0] - 0.05).abs() < 1e-7);
        assert_eq!(vals(&adam.second_moments()[0])[1], 0.001);
        // Step 2, g = (1, 0): m = (0.9*0.05 + 0.1, 0.9*-0.1) = (0.145, -0.09),
        // v = (0.999*0.00025 + 0.001, 0.999*0.001) ; bias corrections 0.19, 0.001999.
        adam.step_with(&[grad(&[1.0, 0.0])]).unwrap();
        let (bc1, bc2) = (1.0 - 0.9f64 * 0.9, 1.0 - 0.999f64 * 0.999);
        let m = [0.145f64, -0.09];
        let v = [0.999 * 0.00025 + 0.001, 0.999 * 0.001f64];
        let before = [want[0], want[1]];
        for i in 0..2 {
            let w = before[i] - 0.1 * (m[i] / bc1) / ((v[i] / bc2).sqrt() + 1e-8);
            assert!(
                (vals(&p)[i] as f64 - w).abs() < 1e-5,
                "{} vs {w}",
                vals(&p)[i]
            );
        }
        assert_eq!(adam.steps(), 2);
    }

    #[test]
    fn clips_the_global_norm() {
        let (a, b) = (var(&[0.0]), var(&[0.0, 0.0]));
        let cfg = AdamConfig {
            lr: 1.0,
            max_grad_norm: Some(1.0),
            ..Default::default()
        };
        let mut adam = Adam::new(vec![a.clone(), b.clone()], cfg).unwrap();
        // Global norm 5 (3, 4 and 0): scaled by 1/5 before the moments see it.
        let n = adam.step_with(&[grad(&[3.0]), grad(&[0.0, 4.0])]).unwrap();
        assert!((n.unwrap() - 5.0).abs() < 1e-9);
        let m_a = vals(&adam.first_moments()[0])[0];
        let m_b = vals(&adam.first_moments()[1])[1];
        assert!((m_a - 0.1 * 0.6).abs() < 1e-6, "{m_a}");
        assert!((m_b - 0.1 * 0.8).abs() < 1e-6, "{m_b}");
        // A parameter without a gradient does not move.
        adam.step_with(&[None, grad(&[1.0, 1.0])]).unwrap();
        assert!((vals(&a)[0] + 1.0).abs() < 1e-5, "moved only by step 1");
    }

    #[test]
    fn rejects_bad_configs_and_shapes() {
        let p = var(&[1.0]);
        for cfg in [
            AdamConfig {
                lr: -1.0,
                ..Default::default()
            },
            AdamConfig {
                beta1: 1.0,
                ..Default::default()
            },
            AdamConfig {
                max_grad_norm: Some(0.0),
                ..Default::default()
            },
        ] {
            assert!(Adam::new(vec![p.clone()], cfg).is_err());
        }
        let mut adam = Adam::new(vec![p], AdamConfig::default()).unwrap();
        assert!(adam.step_with(&[]).is_err());
        assert!(adam.step_with(&[grad(&[1.0, 2.0])]).is_err());
    }
}
