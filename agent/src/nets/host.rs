//! Tensor values on the host: the one way the learners and the nets' own
//! ops read a CPU tensor.

use candle_core::{Storage, Tensor};

use crate::nets::inplace;

/// Runs `f` on the values of an f32 CPU tensor: in place where it is
/// contiguous, else on a row-major copy (a view's).
pub(crate) fn with_f32<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> R) -> candle_core::Result<R> {
    if !t.is_contiguous() {
        return Ok(f(&t.flatten_all()?.to_vec1::<f32>()?));
    }
    let (storage, layout) = t.storage_and_layout();
    let Storage::Cpu(cpu) = &*storage else {
        candle_core::bail!("the learners run on the CPU only");
    };
    Ok(f(inplace::f32_slice(cpu, layout)?))
}

/// Copies a tensor's values into `out`, reusing its allocation.
pub(crate) fn read_into(t: &Tensor, out: &mut Vec<f32>) -> crate::Result<()> {
    with_f32(t, |values| {
        out.clear();
        out.extend_from_slice(values);
    })?;
    Ok(())
}

/// A tensor's values, row-major.
pub(crate) fn read(t: &Tensor) -> crate::Result<Vec<f32>> {
    Ok(with_f32(t, <[f32]>::to_vec)?)
}
