//! SafeUAV-Net-Small ("unet_tiny_sum"), row by row as in nets.md.
//!
//! Skips are added, not concatenated: each transposed conv's store is `relu(convT) (zero in the padded
//! last row and column) + y`. The six dilated convs run serially and each store also feeds the sum
//! that the first transposed conv reads.

use super::{Builder, SumInto};

pub(crate) fn build(b: &mut Builder) {
    let mut x = b.input();
    let mut skips = Vec::new();
    for (i, (ch, scale)) in [(16, 1), (32, 2), (64, 4)].into_iter().enumerate() {
        let n = i + 1;
        let y = b.tensor(&format!("y{n} = down{n} out"), ch, scale);
        b.conv(&format!("down{n}"), x, y, 1, 1);
        let pooled = b.tensor(&format!("down{n}pool out"), ch, scale * 2);
        b.conv(&format!("down{n}pool"), y, pooled, 2, 1);
        skips.push(y);
        x = pooled;
    }

    let sum = b.tensor("sum of dilate1..6", 128, 8);
    for i in 0..6 {
        let out = b.tensor(&format!("dilate{} out", i + 1), 128, 8);
        b.conv_summed(&format!("dilate{}", i + 1), x, out, 1 << i, SumInto { dst: sum, first: i == 0 });
        x = out;
    }

    let mut x = sum;
    for (n, ch, scale) in [(3, 64, 4), (2, 32, 2), (1, 16, 1)] {
        let up = b.tensor(&format!("up{n}_tr out + y{n}"), ch, scale);
        b.conv_t(&format!("up{n}_tr"), x, up, 1, Some(skips[n - 1]));
        let out = b.tensor(&format!("up{n} out"), ch, scale);
        b.conv(&format!("up{n}"), up, out, 1, 1);
        x = out;
    }
    b.head("finalConv", x);
}
