//! BatchNorm2d with PyTorch's semantics (`torch.nn.BatchNorm2d`, eps 1e-5,
//! momentum 0.1), on channels-last activations `[.., C]`.
//!
//! - [`Mode::Train`]: normalise with the batch's per-channel mean and biased
//!   variance, and move the running statistics towards the batch's
//!   (`running <- (1 - momentum) running + momentum batch`, the variance
//!   unbiased there, as PyTorch does).
//! - [`Mode::Eval`]: normalise with the running statistics; nothing changes.
//!
//! Online nets use `Train` in their updates and `Eval` for acting; target
//! nets always `Eval`. gamma and beta are trained (`named_vars`); the running
//! statistics are buffers (`named_buffers`): `Var`s too, so that checkpoints
//! and target updates treat them like parameters, but Adam never sees them.
//!
//! The normalisation is one custom op with a hand-written backward: as
//! candle tensor ops, the per-channel reductions over the leading dims of a
//! channels-last tensor are strided passes, several per layer and step.
//! [`BatchNorm2d::with_relu`] fuses the ReLU that follows it in the conv
//! nets into the same op (one buffer and one graph node fewer per layer;
//! candle's ReLU backward alone makes five passes).

use candle_core::{CpuStorage, CustomOp3, DType, Device, Layout, Shape, Tensor, Var};

use crate::nets::host::with_f32;
use crate::nets::inplace;
use crate::{Error, Result};

/// Which statistics a forward pass normalises with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Batch statistics; the running statistics are updated.
    Train,
    /// Running statistics.
    Eval,
}

#[derive(Clone)]
pub struct BatchNorm2d {
    channels: usize,
    eps: f64,
    momentum: f64,
    /// gamma (PyTorch's `weight`) and beta (`bias`).
    gamma: Var,
    beta: Var,
    running_mean: Var,
    running_var: Var,
    /// `relu(bn(x))` as one op.
    relu: bool,
}

impl BatchNorm2d {
    /// PyTorch's defaults: gamma 1, beta 0, running mean 0 and variance 1,
    /// eps 1e-5, momentum 0.1.
    pub fn new(channels: usize) -> Result<BatchNorm2d> {
        BatchNorm2d::with_params(channels, 1e-5, 0.1)
    }

    pub fn with_params(channels: usize, eps: f64, momentum: f64) -> Result<BatchNorm2d> {
        if channels == 0 || !(eps.is_finite() && eps > 0.0) || !(0.0..=1.0).contains(&momentum) {
            return Err(Error::Config(format!(
                "BatchNorm2d needs channels > 0, eps > 0 and momentum in [0, 1]; \
                 got {channels}, {eps}, {momentum}"
            )));
        }
        let (ones, zeros) = (
            || Var::ones(channels, DType::F32, &Device::Cpu),
            || Var::zeros(channels, DType::F32, &Device::Cpu),
        );
        Ok(BatchNorm2d {
            channels,
            eps,
            momentum,
            gamma: ones()?,
            beta: zeros()?,
            running_mean: zeros()?,
            running_var: ones()?,
            relu: false,
        })
    }

    /// The same layer with the ReLU after it fused in: `relu(bn(x))`.
    pub fn with_relu(mut self) -> BatchNorm2d {
        self.relu = true;
        self
    }

    pub fn channels(&self) -> usize {
        self.channels
    }

    /// The trained parameters: `("weight", gamma)`, `("bias", beta)`.
    pub fn named_vars(&self) -> [(&'static str, &Var); 2] {
        [("weight", &self.gamma), ("bias", &self.beta)]
    }

    /// The running statistics: `("running_mean", ..)`, `("running_var", ..)`.
    pub fn named_buffers(&self) -> [(&'static str, &Var); 2] {
        [
            ("running_mean", &self.running_mean),
            ("running_var", &self.running_var),
        ]
    }

    /// Normalises `x [.., C]` (channels last; then the ReLU if fused),
    /// recorded for backprop through `x`, gamma and beta. In [`Mode::Train`]
    /// the running statistics move.
    pub fn forward(&self, x: &Tensor, mode: Mode) -> Result<Tensor> {
        self.run(x, mode, self.gamma.as_tensor(), self.beta.as_tensor())
    }

    /// [`Mode::Eval`] with gamma and beta detached: no graph unless `x` has one.
    pub fn forward_no_grad(&self, x: &Tensor) -> Result<Tensor> {
        self.run(
            x,
            Mode::Eval,
            &self.gamma.as_tensor().detach(),
            &self.beta.as_tensor().detach(),
        )
    }

    fn run(&self, x: &Tensor, mode: Mode, gamma: &Tensor, beta: &Tensor) -> Result<Tensor> {
        let c = self.channels;
        if x.dims().last() != Some(&c) || x.dtype() != DType::F32 {
            return Err(Error::Shape(format!(
                "BatchNorm2d of {c} channels (f32, channels last) given {:?} {:?}",
                x.dims(),
                x.dtype()
            )));
        }
        let x = x.contiguous()?;
        let rows = x.elem_count() / c;
        let (mean, var) = match mode {
            Mode::Train => {
                if rows < 2 {
                    return Err(Error::Shape(format!(
                        "BatchNorm2d in training mode needs more than one value per channel, got {:?}",
                        x.dims()
                    )));
                }
                let (mean, var) = with_f32(&x, |v| batch_stats(v, c))?;
                self.update_running(&mean, &var, rows)?;
                (mean, var)
            }
            Mode::Eval => (
                self.running_mean
                    .as_tensor()
                    .to_vec1::<f32>()?
                    .into_iter()
                    .map(f64::from)
                    .collect(),
                self.running_var
                    .as_tensor()
                    .to_vec1::<f32>()?
                    .into_iter()
                    .map(f64::from)
                    .collect(),
            ),
        };
        let op = Normalize {
            mean: mean.iter().map(|&m| m as f32).collect(),
            inv_std: var
                .iter()
                .map(|&v| (1.0 / (v + self.eps).sqrt()) as f32)
                .collect(),
            batch_stats: mode == Mode::Train,
            relu: self.relu,
        };
        Ok(x.apply_op3(gamma, beta, op)?)
    }

    fn update_running(&self, mean: &[f64], var: &[f64], rows: usize) -> Result<()> {
        let m = self.momentum;
        let unbias = rows as f64 / (rows - 1) as f64;
        let blend = |running: &Var, batch: &mut dyn Iterator<Item = f64>| -> Result<()> {
            let old = running.as_tensor().to_vec1::<f32>()?;
            let new: Vec<f32> = old
                .iter()
                .zip(batch)
                .map(|(&r, b)| ((1.0 - m) * r as f64 + m * b) as f32)
                .collect();
            Ok(running.set(&Tensor::from_vec(new, self.channels, &Device::Cpu)?)?)
        };
        blend(&self.running_mean, &mut mean.iter().copied())?;
        blend(&self.running_var, &mut var.iter().map(|v| v * unbias))
    }
}

/// Per-channel mean and biased variance of `x [rows, c]`, accumulated in f64.
fn batch_stats(x: &[f32], c: usize) -> (Vec<f64>, Vec<f64>) {
    let rows = x.len() / c;
    let mut mean = vec![0f64; c];
    for row in x.chunks_exact(c) {
        for (m, &v) in mean.iter_mut().zip(row) {
            *m += v as f64;
        }
    }
    mean.iter_mut().for_each(|m| *m /= rows as f64);
    let mut var = vec![0f64; c];
    for row in x.chunks_exact(c) {
        for ((s, &v), &m) in var.iter_mut().zip(row).zip(&mean) {
            let d = v as f64 - m;
            *s += d * d;
        }
    }
    var.iter_mut().for_each(|s| *s /= rows as f64);
    (mean, var)
}

/// `y = (x - mean) * inv_std * gamma + beta` per channel, then `max(y, 0)`
/// if `relu`.
struct Normalize {
    mean: Vec<f32>,
    inv_std: Vec<f32>,
    /// The statistics came from this batch, so they depend on `x` (backward).
    batch_stats: bool,
    relu: bool,
}

impl CustomOp3 for Normalize {
    fn name(&self) -> &'static str {
        "batch-norm"
    }

    fn cpu_fwd(
        &self,
        x: &CpuStorage,
        x_l: &Layout,
        gamma: &CpuStorage,
        gamma_l: &Layout,
        beta: &CpuStorage,
        beta_l: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let x = inplace::f32_slice(x, x_l)?;
        let gamma = inplace::f32_slice(gamma, gamma_l)?;
        let beta = inplace::f32_slice(beta, beta_l)?;
        let c = self.mean.len();
        inplace::same_len(self.name(), c, gamma.len())?;
        inplace::same_len(self.name(), c, beta.len())?;
        let scale: Vec<f32> = self.inv_std.iter().zip(gamma).map(|(s, g)| s * g).collect();
        let shift: Vec<f32> = (0..c).map(|i| beta[i] - self.mean[i] * scale[i]).collect();
        let floor = if self.relu { 0.0 } else { f32::NEG_INFINITY };
        let mut y = vec![0f32; x.len()];
        for (yr, xr) in y.chunks_exact_mut(c).zip(x.chunks_exact(c)) {
            for i in 0..c {
                yr[i] = (xr[i] * scale[i] + shift[i]).max(floor);
            }
        }
        Ok((CpuStorage::F32(y), x_l.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        gamma: &Tensor,
        beta: &Tensor,
        y: &Tensor,
        grad_y: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let c = self.mean.len();
        let mut dy = grad_y.contiguous()?;
        if self.relu {
            // Through the ReLU first: no gradient where it clamped (PyTorch's `y > 0`).
            let masked = with_f32(&dy, |d| {
                with_f32(y, |y| {
                    d.iter()
                        .zip(y)
                        .map(|(&d, &y)| if y > 0.0 { d } else { 0.0 })
                        .collect::<Vec<f32>>()
                })
            })??;
            dy = Tensor::from_vec(masked, y.shape(), &Device::Cpu)?;
        }
        let rows = x.elem_count() / c;
        // dbeta = sum(dy), dgamma = sum(dy * xhat), per channel.
        let (dbeta, dgamma) = with_f32(&dy, |dy| {
            with_f32(x, |x| {
                let (mut db, mut dg) = (vec![0f32; c], vec![0f32; c]);
                for (dr, xr) in dy.chunks_exact(c).zip(x.chunks_exact(c)) {
                    for i in 0..c {
                        db[i] += dr[i];
                        dg[i] += dr[i] * (xr[i] - self.mean[i]) * self.inv_std[i];
                    }
                }
                (db, dg)
            })
        })??;
        let dx = if x.track_op() {
            let gamma = gamma.to_vec1::<f32>()?;
            let k: Vec<f32> = (0..c).map(|i| gamma[i] * self.inv_std[i]).collect();
            let n = rows as f32;
            let dx = with_f32(&dy, |dy| {
                with_f32(x, |x| {
                    let mut dx = vec![0f32; x.len()];
                    let rows = dx.chunks_exact_mut(c).zip(dy.chunks_exact(c));
                    if self.batch_stats {
                        // The batch's mean and variance depend on x too.
                        let mean_db: Vec<f32> = dbeta.iter().map(|d| d / n).collect();
                        let mean_dg: Vec<f32> = dgamma.iter().map(|d| d / n).collect();
                        for ((o, dr), xr) in rows.zip(x.chunks_exact(c)) {
                            for i in 0..c {
                                let xhat = (xr[i] - self.mean[i]) * self.inv_std[i];
                                o[i] = k[i] * (dr[i] - mean_db[i] - xhat * mean_dg[i]);
                            }
                        }
                    } else {
                        for (o, dr) in rows {
                            for i in 0..c {
                                o[i] = k[i] * dr[i];
                            }
                        }
                    }
                    dx
                })
            })??;
            Some(Tensor::from_vec(dx, x.shape(), &Device::Cpu)?)
        } else {
            None
        };
        let grad = |t: &Tensor, v: Vec<f32>| -> candle_core::Result<Option<Tensor>> {
            if t.track_op() {
                Ok(Some(Tensor::from_vec(v, c, &Device::Cpu)?))
            } else {
                Ok(None)
            }
        };
        Ok((dx, grad(gamma, dgamma)?, grad(beta, dbeta)?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nets::weighted_grads;

    fn t(v: &[f32], rows: usize, c: usize) -> Tensor {
        Tensor::from_slice(v, (rows, c), &Device::Cpu).unwrap()
    }

    fn vals(t: &Tensor) -> Vec<f32> {
        t.flatten_all().unwrap().to_vec1().unwrap()
    }

    fn close(a: &[f32], b: &[f32], tol: f32) {
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(b) {
            assert!((x - y).abs() <= tol, "{a:?} vs {b:?}");
        }
    }

    /// Two channels, four rows: channel 0 is 1, 2, 3, 4 (mean 2.5, biased
    /// variance 1.25, unbiased 5/3), channel 1 is 0, 0, 2, 2 (mean 1,
    /// variance 1, unbiased 4/3).
    const X: [f32; 8] = [1.0, 0.0, 2.0, 0.0, 3.0, 2.0, 4.0, 2.0];

    #[test]
    fn train_mode_uses_batch_stats_and_moves_running_stats_by_momentum() {
        let bn = BatchNorm2d::new(2).unwrap();
        let y = bn.forward(&t(&X, 4, 2), Mode::Train).unwrap();
        let (s0, s1) = (1.0 / (1.25f32 + 1e-5).sqrt(), 1.0 / (1.0f32 + 1e-5).sqrt());
        let want = [-1.5 * s0, -s1, -0.5 * s0, -s1, 0.5 * s0, s1, 1.5 * s0, s1];
        close(&vals(&y), &want, 1e-6);
        let [(_, rm), (_, rv)] = bn.named_buffers();
        close(&vals(rm.as_tensor()), &[0.25, 0.1], 1e-7);
        close(
            &vals(rv.as_tensor()),
            &[0.9 + 0.1 * 5.0 / 3.0, 0.9 + 0.1 * 4.0 / 3.0],
            1e-6,
        );
        // A second step compounds: running <- 0.9 running + 0.1 batch.
        bn.forward(&t(&X, 4, 2), Mode::Train).unwrap();
        close(
            &vals(rm.as_tensor()),
            &[0.9 * 0.25 + 0.25, 0.9 * 0.1 + 0.1],
            1e-6,
        );
    }

    #[test]
    fn eval_mode_uses_running_stats_and_changes_nothing() {
        let bn = BatchNorm2d::new(2).unwrap();
        bn.forward(&t(&X, 4, 2), Mode::Train).unwrap();
        let (rm, rv) = (
            [0.25f32, 0.1],
            [0.9 + 0.1 * 5.0 / 3.0f32, 0.9 + 0.1 * 4.0 / 3.0],
        );
        for y in [
            bn.forward(&t(&X, 4, 2), Mode::Eval).unwrap(),
            bn.forward_no_grad(&t(&X, 4, 2)).unwrap(),
        ] {
            let want: Vec<f32> = X
                .iter()
                .enumerate()
                .map(|(i, x)| (x - rm[i % 2]) / (rv[i % 2] + 1e-5).sqrt())
                .collect();
            close(&vals(&y), &want, 1e-6);
        }
        let [(_, m), (_, v)] = bn.named_buffers();
        close(&vals(m.as_tensor()), &rm, 1e-7);
        close(&vals(v.as_tensor()), &rv, 1e-6);
        // One row is enough in evaluation mode, not in training mode.
        assert!(bn.forward(&t(&[1.0, 2.0], 1, 2), Mode::Eval).is_ok());
        assert!(bn.forward(&t(&[1.0, 2.0], 1, 2), Mode::Train).is_err());
        assert!(
            bn.forward(&t(&X, 2, 4), Mode::Eval).is_err(),
            "wrong channel count"
        );
    }

    /// The hand-written backward against candle's autograd of the written-out
    /// formula, in both modes, with and without the fused ReLU, with gamma and
    /// beta away from 1 and 0 (gamma < 0 on one channel, so the ReLU clamps).
    #[test]
    fn gradients_match_autograd_of_the_formula() {
        let (rows, c) = (6, 3);
        let xs: Vec<f32> = (0..rows * c)
            .map(|i| ((i * 7 % 11) as f32 - 5.0) * 0.3)
            .collect();
        let r: Vec<f32> = (0..rows * c)
            .map(|i| ((i * 5 % 7) as f32 - 3.0) * 0.5)
            .collect();
        let r = t(&r, rows, c);
        for (mode, relu) in [
            (Mode::Train, false),
            (Mode::Eval, false),
            (Mode::Train, true),
            (Mode::Eval, true),
        ] {
            let bn = match relu {
                false => BatchNorm2d::new(c).unwrap(),
                true => BatchNorm2d::new(c).unwrap().with_relu(),
            };
            bn.gamma
                .set(&Tensor::new(&[1.5f32, -0.5, 2.0], &Device::Cpu).unwrap())
                .unwrap();
            bn.beta
                .set(&Tensor::new(&[0.1f32, 0.2, -0.3], &Device::Cpu).unwrap())
                .unwrap();
            bn.running_mean
                .set(&Tensor::new(&[0.2f32, -0.1, 0.0], &Device::Cpu).unwrap())
                .unwrap();
            bn.running_var
                .set(&Tensor::new(&[0.5f32, 2.0, 1.0], &Device::Cpu).unwrap())
                .unwrap();
            let x = Var::from_tensor(&t(&xs, rows, c)).unwrap();
            // The formula's statistics, read before `forward` moves them.
            let (mean, var) = match mode {
                Mode::Train => {
                    let mean = x.mean_keepdim(0).unwrap();
                    let var = x
                        .broadcast_sub(&mean)
                        .unwrap()
                        .sqr()
                        .unwrap()
                        .mean_keepdim(0)
                        .unwrap();
                    (mean, var)
                }
                Mode::Eval => (
                    bn.running_mean
                        .as_tensor()
                        .copy()
                        .unwrap()
                        .unsqueeze(0)
                        .unwrap(),
                    bn.running_var
                        .as_tensor()
                        .copy()
                        .unwrap()
                        .unsqueeze(0)
                        .unwrap(),
                ),
            };
            let ours = bn.forward(&x, mode).unwrap();
            let formula = x
                .broadcast_sub(&mean)
                .unwrap()
                .broadcast_div(&(var + 1e-5).unwrap().sqrt().unwrap())
                .unwrap()
                .broadcast_mul(bn.gamma.as_tensor())
                .unwrap()
                .broadcast_add(bn.beta.as_tensor())
                .unwrap();
            let formula = if relu {
                formula.relu().unwrap()
            } else {
                formula
            };
            close(&vals(&ours), &vals(&formula), 1e-5);
            let (g1, g2) = (weighted_grads(&ours, &r), weighted_grads(&formula, &r));
            for v in [x.as_tensor(), bn.gamma.as_tensor(), bn.beta.as_tensor()] {
                close(&vals(g1.get(v).unwrap()), &vals(g2.get(v).unwrap()), 1e-5);
            }
        }
        // Detached parameters get no gradient.
        let bn = BatchNorm2d::new(c).unwrap();
        let x = Var::from_tensor(&t(&xs, rows, c)).unwrap();
        let g = bn
            .forward_no_grad(&x)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        assert!(g.get(x.as_tensor()).is_some());
        assert!(g.get(bn.gamma.as_tensor()).is_none());
    }

    #[test]
    fn rejects_bad_params() {
        assert!(BatchNorm2d::new(0).is_err());
        assert!(BatchNorm2d::with_params(2, 0.0, 0.1).is_err());
        assert!(BatchNorm2d::with_params(2, 1e-5, 1.5).is_err());
    }
}
