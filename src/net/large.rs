//! SafeUAV-Net-Large ("unet_big_concatenate"), row by row as in nets.md.
//!
//! Each skip concat `[d, u]` is one tensor: the down block's second conv writes channels `0..c`, the
//! transposed conv writes `c..2c`, and the pool reads `0..c`. The six dilated convs write their slices
//! of the 3072-channel bottleneck tensor, each reading the slice before.

use super::Builder;

pub(crate) fn build(b: &mut Builder) {
    let input = b.input();
    // Encoder: (block, channels, scale of its input map).
    let cat1 = b.tensor("cat1 = [d1, u1]", 128, 1);
    let cat2 = b.tensor("cat2 = [d2, u2]", 256, 2);
    let cat3 = b.tensor("cat3 = [d3, u3]", 512, 4);
    let mut x = input;
    for (i, (cat, ch, scale)) in [(cat1, 64, 1), (cat2, 128, 2), (cat3, 256, 4)].into_iter().enumerate() {
        let n = i + 1;
        let mid = b.tensor(&format!("downBlock{n}.conv1 out"), ch, scale);
        b.conv(&format!("downBlock{n}.conv1"), x, mid, 1, 1);
        let skip = cat.sub(0, ch);
        b.conv(&format!("downBlock{n}.conv2"), mid, skip, 1, 1);
        let pooled = b.tensor(&format!("pool{n} out"), ch, scale * 2);
        b.pool(&format!("pool{n}"), skip, pooled);
        x = pooled;
    }

    // Bottleneck: serial dilated convs, all six outputs concatenated.
    let bneck = b.tensor("bottleneck concat [b0..b5]", 3072, 8);
    for i in 0..6 {
        let out = bneck.sub(512 * i, 512);
        b.conv(&format!("bottleneck.dilateLayers.{i}"), x, out, 1, 1 << i);
        x = out;
    }
    b.conv_t("bottleneck.finalLayer.convt.upSampleLayer.upSample", bneck, cat3.sub(256, 256), 0, None);

    // Decoder: (up-conv name before the block, concat it writes, block, channels, scale).
    let mut x = cat3;
    for (up, cat, n, ch, scale) in [(None, cat3, 3, 256, 4), (Some("up2"), cat2, 2, 128, 2), (Some("up1"), cat1, 1, 64, 1)] {
        if let Some(up) = up {
            b.conv_t(&format!("{up}.convt.upSampleLayer.upSample"), x, cat.sub(ch, ch), 0, None);
        }
        let mid = b.tensor(&format!("upBlock{n}.conv1 out"), ch, scale);
        b.conv(&format!("upBlock{n}.conv1"), cat, mid, 1, 1);
        let out = b.tensor(&format!("upBlock{n}.conv2 out"), ch, scale);
        b.conv(&format!("upBlock{n}.conv2"), mid, out, 1, 1);
        x = out;
    }
    b.head("finalConv", x);
}
