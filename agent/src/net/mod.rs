//! Function approximators for the learners: the Table I MLP, and the
//! convolutional nets of Tables II, VI and VII (`conv`) with their parts,
//! BatchNorm (`batch_norm`) and the im2col convolution (`im2col`).

pub mod batch_norm;
pub mod conv;
pub mod im2col;
pub mod mlp;

pub use batch_norm::{BatchNorm2d, Mode};
pub use conv::{
    images, ConvKernel, ConvLayer, ConvNet, ConvStack, Features, HeadShape, ImageShape, Output,
    TABLE_VII,
};
pub use mlp::{FirstHidden, Mlp};

use candle_core::{Storage, Tensor};

use crate::inplace;

/// Runs `f` on the values of a contiguous f32 CPU tensor (custom ops' backward
/// passes read their tensors this way).
pub(crate) fn with_f32<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> R) -> candle_core::Result<R> {
    let (storage, layout) = t.storage_and_layout();
    let Storage::Cpu(cpu) = &*storage else {
        candle_core::bail!("the conv nets run on the CPU only");
    };
    Ok(f(inplace::f32_slice(cpu, layout)?))
}

/// The gradients of `sum(y * r)`: a loss with its own weight on every output.
#[cfg(test)]
pub(crate) fn weighted_grads(y: &Tensor, r: &Tensor) -> candle_core::backprop::GradStore {
    y.mul(r).unwrap().sum_all().unwrap().backward().unwrap()
}
