//! The nets and what trains and keeps them: the Table I MLP and the
//! convolutional nets of Tables II, VI and VII (`conv`) with their parts,
//! BatchNorm (`batch_norm`) and the im2col convolution (`im2col`); the
//! actor and critic builders (`policy`); online nets with their targets
//! (`target_net`); Adam (`adam`); tensors by name in checkpoint files
//! (`checkpoint`); reading tensors back to the host (`host`).

pub mod adam;
pub mod batch_norm;
pub mod checkpoint;
pub mod conv;
pub(crate) mod host;
pub mod im2col;
pub(crate) mod inplace;
pub mod mlp;
pub mod policy;
pub mod target_net;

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
