//! Lifetime-based buffer reuse: tensors whose uses do not overlap share one buffer.

use crate::net::Plan;

/// Which buffer holds each plan tensor, and how big each buffer is.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MemoryPlan {
    /// Bytes of each buffer.
    pub buffers: Vec<u64>,
    /// Buffer of each tensor.
    pub buffer_of: Vec<usize>,
}

impl MemoryPlan {
    /// Total activation bytes.
    pub fn total(&self) -> u64 {
        self.buffers.iter().sum()
    }
}

/// `(first, last)` layer that touches each tensor; the input is live from before the first layer
/// and the output until after the last.
pub fn lifetimes(plan: &Plan) -> Vec<(usize, usize)> {
    let mut life = vec![(usize::MAX, 0); plan.tensors.len()];
    for (i, l) in plan.layers.iter().enumerate() {
        let used = [Some(l.input), Some(l.output), l.epilogue.add, l.epilogue.sum_into.map(|s| s.dst)];
        for s in used.into_iter().flatten() {
            let (f, e) = &mut life[s.tensor];
            *f = (*f).min(i);
            *e = (*e).max(i);
        }
    }
    life[plan.input].0 = 0;
    life[plan.output].1 = plan.layers.len();
    life
}

/// Greedy assignment in order of first use: a tensor takes the best-fitting buffer whose last
/// occupant is dead, growing the largest free one if none fits, or a new buffer.
pub fn plan_memory(plan: &Plan, bytes: impl Fn(usize) -> u64) -> MemoryPlan {
    let life = lifetimes(plan);
    let mut order: Vec<usize> = (0..plan.tensors.len()).collect();
    order.sort_by_key(|&t| (life[t].0, std::cmp::Reverse(bytes(t))));
    let mut buffers: Vec<u64> = Vec::new();
    let mut busy_until: Vec<usize> = Vec::new();
    let mut buffer_of = vec![0; plan.tensors.len()];
    for t in order {
        let (first, last) = life[t];
        let need = bytes(t);
        let free: Vec<usize> = (0..buffers.len()).filter(|&b| busy_until[b] < first).collect();
        let fit = free.iter().copied().filter(|&b| buffers[b] >= need).min_by_key(|&b| buffers[b]);
        let chosen = fit.or_else(|| free.iter().copied().max_by_key(|&b| buffers[b]));
        let b = match chosen {
            Some(b) => b,
            None => {
                buffers.push(0);
                busy_until.push(0);
                buffers.len() - 1
            }
        };
        buffers[b] = buffers[b].max(need);
        busy_until[b] = last;
        buffer_of[t] = b;
    }
    MemoryPlan { buffers, buffer_of }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::net::{Arch, NetConfig};

    #[test]
    fn tensors_alive_together_never_share_a_buffer() {
        for arch in [Arch::Large, Arch::Small] {
            let plan = Plan::new(NetConfig::new(arch, 4, 3)).unwrap();
            let bytes = |t: usize| plan.tensors[t].image_len() as u64 * 4;
            let m = plan_memory(&plan, bytes);
            let life = lifetimes(&plan);
            for a in 0..plan.tensors.len() {
                assert!(m.buffers[m.buffer_of[a]] >= bytes(a));
                for b in a + 1..plan.tensors.len() {
                    let overlap = life[a].0 <= life[b].1 && life[b].0 <= life[a].1;
                    assert!(
                        !(overlap && m.buffer_of[a] == m.buffer_of[b]),
                        "{arch}: {} and {}",
                        plan.tensors[a].name,
                        plan.tensors[b].name
                    );
                }
            }
            let naive: u64 = (0..plan.tensors.len()).map(bytes).sum();
            assert!(m.total() < naive * 3 / 4, "{arch}: {} of {naive}", m.total());
        }
    }
}
