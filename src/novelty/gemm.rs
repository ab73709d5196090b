//! Leaf helpers of the fast paths (inference and the training convolutions): one
//! single-threaded matrix product over strided slices, and per-channel image statistics.

/// dst (m × n, row-major) = lhs (m × k) · rhs (k × n), strides as (column, row), single-threaded.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub fn matmul(
    m: usize,
    n: usize,
    k: usize,
    dst: &mut [f32],
    lhs: &[f32],
    lhs_cs: isize,
    lhs_rs: isize,
    rhs: &[f32],
    rhs_cs: isize,
    rhs_rs: isize,
) {
    assert!(dst.len() >= m * n);
    assert!(m == 0 || k == 0 || lhs.len() as isize > (m as isize - 1) * lhs_rs + (k as isize - 1) * lhs_cs);
    assert!(n == 0 || k == 0 || rhs.len() as isize > (k as isize - 1) * rhs_rs + (n as isize - 1) * rhs_cs);
    // SAFETY: the assertions above bound every element the strides address.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            false,
            lhs.as_ptr(),
            lhs_cs,
            lhs_rs,
            rhs.as_ptr(),
            rhs_cs,
            rhs_rs,
            0.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// Per-channel (mean, standard deviation floored at [`super::config::NORM_MIN_SD`]) of a planar
/// 3-channel image: what a standardising model and the critic's input divide by.
pub fn channel_stats(x: &[f32]) -> [(f32, f32); 3] {
    let plane = x.len() / 3;
    let mut st = [(0.0f32, 0.0f32); 3];
    for (c, p) in x.chunks_exact(plane).enumerate() {
        let mean = (p.iter().map(|&v| v as f64).sum::<f64>() / plane as f64) as f32;
        let var = p.iter().map(|&v| ((v - mean) as f64).powi(2)).sum::<f64>() / plane as f64;
        st[c] = (mean, (var.sqrt() as f32).max(super::config::NORM_MIN_SD));
    }
    st
}
