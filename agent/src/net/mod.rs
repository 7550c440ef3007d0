//! Function approximators for the learners. Only the Table I MLP so far.

pub mod mlp;

pub use mlp::Mlp;
