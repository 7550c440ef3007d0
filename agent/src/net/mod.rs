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

/// The gradients of `sum(y * r)`: a loss with its own weight on every output.
#[cfg(test)]
pub(crate) fn weighted_grads(
    y: &candle_core::Tensor,
    r: &candle_core::Tensor,
) -> candle_core::backprop::GradStore {
    y.mul(r).unwrap().sum_all().unwrap().backward().unwrap()
}
