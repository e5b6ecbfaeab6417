//! Dispatches around the net: RGB8 normalisation before it, softmax and argmax after it.

use super::kernels::{grid_1d, PipelineFactory};
use super::layers::{bind, Dispatch};
use crate::model::{ColorOrder, ModelMeta, Normalize};
use crate::net::Plan;

/// Buffers and dispatches that turn uploaded RGB8 frames into the net's f32 input.
pub struct FrameInput {
    /// Packed frames, 4 bytes per u32, written by the host each run.
    pub upload: wgpu::Buffer,
    /// Per frame `[255 - min, max]`, cleared before the range pass.
    pub ranges: wgpu::Buffer,
    /// Per-frame min/max (only for `minmax-frame` models).
    pub range_pass: Option<Dispatch>,
    /// Normalisation into the input tensor.
    pub normalize: Dispatch,
}

impl FrameInput {
    /// Builds the input stage writing into `input` (the plan's f32 input tensor).
    pub fn new(
        f: &mut PipelineFactory<'_>,
        plan: &Plan,
        meta: &ModelMeta,
        input: &wgpu::Buffer,
        input_bytes: u64,
        max_groups: u32,
    ) -> crate::Result<Self> {
        let c = plan.config;
        let pixels = (c.batch * c.height * c.width) as u64;
        let device = f.device();
        let upload = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("rgb8 upload"),
            size: (pixels * 3).div_ceil(4) * 4,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let ranges = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("frame ranges"),
            size: 8 * c.batch as u64,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let (gx, gy, row_inv) = grid_1d(pixels, max_groups);
        let b = |v: bool| if v { 1.0 } else { 0.0 };
        let minmax = meta.normalize == Normalize::MinMaxFrame;
        let constants = [
            ("WIDTH", c.width as f64),
            ("HEIGHT", c.height as f64),
            ("CHANNELS", c.in_channels as f64),
            ("PIXELS", pixels as f64),
            ("BGR", b(meta.color_order == ColorOrder::Bgr)),
            ("MINMAX", b(minmax)),
            ("GRAY", b(meta.gray_input())),
            ("ROW_INVOCATIONS", row_inv as f64),
        ];
        let contract = &super::contract::FRAME;
        let constants = contract.constants(&constants)?;
        let source = contract.instantiate(contract.source, &[])?;
        let bindings = &contract.read_only(false);
        let input_binding =
            || wgpu::BindingResource::Buffer(wgpu::BufferBinding { buffer: input, offset: 0, size: wgpu::BufferSize::new(input_bytes) });
        let mut make = |entry: &str| {
            let pipeline = f.pipeline(entry, &source, entry, bindings, constants);
            let bind_group = bind(f, bindings, entry, [upload.as_entire_binding(), ranges.as_entire_binding(), input_binding()]);
            Dispatch::single(entry, entry, pipeline, bind_group, (gx, gy, 1))
        };
        let range_pass = minmax.then(|| make("frame_range"));
        let normalize = make("normalize");
        Ok(FrameInput { upload, ranges, range_pass, normalize })
    }
}

/// Softmax (at the model's temperature) in place over the output logits, and argmax into a
/// packed u8 class map.
pub struct HeadPost {
    /// Softmax (when the engine returns probabilities).
    pub softmax: Option<Dispatch>,
    /// Argmax into `classes`.
    pub argmax: Dispatch,
    /// Class map, 4 pixels per u32.
    pub classes: wgpu::Buffer,
}

impl HeadPost {
    /// Builds the post-processing of `output` (the plan's f32 output tensor); argmax counts pixels
    /// with non-finite logits into `faults`.
    pub fn new(
        f: &mut PipelineFactory<'_>,
        plan: &Plan,
        (output, output_bytes): (&wgpu::Buffer, u64),
        faults: &wgpu::Buffer,
        (softmax, temperature): (bool, f32),
        max_groups: u32,
    ) -> crate::Result<Self> {
        let c = plan.config;
        let pixels = (c.batch * c.height * c.width) as u64;
        let classes = f.device().create_buffer(&wgpu::BufferDescriptor {
            label: Some("class map"),
            size: pixels.div_ceil(4) * 4,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let contract = &super::contract::HEAD;
        let source = contract.instantiate(contract.source, &[])?;
        let bindings = &contract.read_only(false);
        let out_binding =
            || wgpu::BindingResource::Buffer(wgpu::BufferBinding { buffer: output, offset: 0, size: wgpu::BufferSize::new(output_bytes) });
        let mut make = |entry: &str, items: u64| {
            let (gx, gy, row_inv) = grid_1d(items, max_groups);
            let constants = [
                ("PIXELS", pixels as f64),
                ("CLASSES", c.out_channels as f64),
                ("ROW_INVOCATIONS", row_inv as f64),
                ("INV_TEMPERATURE", 1.0 / temperature as f64),
            ];
            let pipeline = f.pipeline(entry, &source, entry, bindings, contract.constants(&constants)?);
            let bind_group = bind(f, bindings, entry, [out_binding(), classes.as_entire_binding(), faults.as_entire_binding()]);
            Ok::<_, crate::Error>(Dispatch::single(entry, entry, pipeline, bind_group, (gx, gy, 1)))
        };
        let softmax = if softmax { Some(make("softmax", pixels)?) } else { None };
        let argmax = make("argmax", pixels.div_ceil(4))?;
        Ok(HeadPost { softmax, argmax, classes })
    }
}
