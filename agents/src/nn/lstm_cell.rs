//! The LSTM cell's elementwise part in one pass over plain slices, for inference: what
//! [`Lstm::step`](super::Lstm::step) computes with a dozen tensor operations (each one an
//! allocation and a sweep over the batch), operation for operation, so the same floats.
//! Scoring 64 candidate trajectories runs some sixty steps per call, and their small tensor
//! operations cost as much as the matrix products.

use super::sigmoid::sigmoid_into;
use super::tanh::tanh_into;

/// The new state `(h, c)` of every row from its gates' pre-activations (`[rows, 4·hidden]`,
/// input, forget, cell, output) and the old state (`[rows, hidden]` each). With `mask`
/// (one number per row), a row's new state is `old + (new − old) · mask`, as
/// [`Lstm::masked_step`](super::Lstm::masked_step) blends it. `None` if the lengths do not
/// fit together.
pub(super) fn cell(
    gates: &[f32],
    h: &[f32],
    c: &[f32],
    mask: Option<&[f32]>,
    hidden: usize,
) -> Option<(Vec<f32>, Vec<f32>)> {
    let rows = h.len().checked_div(hidden)?;
    if h.len() != rows * hidden || c.len() != h.len() || gates.len() != 4 * h.len() {
        return None;
    }
    if mask.is_some_and(|m| m.len() != rows) {
        return None;
    }
    let mut h_new = vec![0.0f32; h.len()];
    let mut c_new = vec![0.0f32; c.len()];
    let mut act = vec![0.0f32; 4 * hidden];
    let mut tanh_c = vec![0.0f32; hidden];
    let old = h.chunks_exact(hidden).zip(c.chunks_exact(hidden));
    let new = h_new
        .chunks_exact_mut(hidden)
        .zip(c_new.chunks_exact_mut(hidden));
    for (r, ((gate_row, (hp, cp)), (ho, co))) in
        gates.chunks_exact(4 * hidden).zip(old).zip(new).enumerate()
    {
        let (if_in, rest) = gate_row.split_at(2 * hidden);
        let (g_in, o_in) = rest.split_at(hidden);
        let (if_act, rest) = act.split_at_mut(2 * hidden);
        let (g_act, o_act) = rest.split_at_mut(hidden);
        sigmoid_into(if_act, if_in);
        tanh_into(g_act, g_in);
        sigmoid_into(o_act, o_in);
        let (i, f) = if_act.split_at(hidden);
        // c' = f·c + i·g, each product rounded, then the sum (as the tensor ops do it).
        for (((cn, &fv), &cv), (&iv, &gv)) in
            co.iter_mut().zip(f).zip(cp).zip(i.iter().zip(&*g_act))
        {
            *cn = fv * cv + iv * gv;
        }
        tanh_into(&mut tanh_c, co);
        for ((hn, &ov), &tv) in ho.iter_mut().zip(&*o_act).zip(&tanh_c) {
            *hn = ov * tv;
        }
        if let Some(m) = mask.and_then(|m| m.get(r)).copied() {
            for (hn, &hv) in ho.iter_mut().zip(hp) {
                *hn = hv + (*hn - hv) * m;
            }
            for (cn, &cv) in co.iter_mut().zip(cp) {
                *cn = cv + (*cn - cv) * m;
            }
        }
    }
    Some((h_new, c_new))
}
