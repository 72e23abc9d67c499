//! The prompts of a task drawn into camera images: where each goes
//! ([`layout_prompts`], seeded per draw, camera and prompt) and drawing that
//! layout at the image's own size or scaled to another ([`draw_geometry`]).
//! The generator, the loader and `--no-images` records share it, so their
//! pictures agree pixel for pixel.

use serde::{Deserialize, Serialize};

use super::{Arrow, ArrowStyle, MASK_RGB, draw_arrow, fill_box, layout_arrow, pixel_rect};
use crate::geometry::Rect;
use crate::scene::CameraChannel;
use crate::tasks::{Prompt, TaskId, TaskInput};

/// What was drawn, in pixels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum PromptGeometry {
    /// An arrow from `tail` to `tip` (pixels, x right, y down), the tip in the
    /// target's box.
    Arrow {
        /// Tail point `[x, y]`.
        tail: [f64; 2],
        /// Tip point `[x, y]`.
        tip: [f64; 2],
    },
    /// The target's 2D box filled grey.
    Mask {
        /// The box `[x1, y1, x2, y2]` in pixels.
        box_2d: [f64; 4],
        /// The pixels filled: columns `x0..x1`, rows `y0..y1` as `[x0, y0, x1, y1]`.
        pixels: [u32; 4],
    },
}

/// Draw a camera's prompts into its decoded image; `None` when an arrow does
/// not fit. Arrow layouts are seeded by (draw, camera, prompt index), so the
/// loader's in-memory images equal the generator's before JPEG encoding.
pub fn draw_prompts(
    img: &mut image::RgbImage,
    camera: CameraChannel,
    prompts: &[&Prompt],
    task: TaskId,
    input: &TaskInput,
) -> Option<Vec<PromptGeometry>> {
    let geometry = layout_prompts(img.width(), img.height(), camera, prompts, task, input)?;
    draw_at_own_size(img, &geometry);
    Some(geometry)
}

/// Draw prompts laid out at `img`'s own size into it (arrows in the style
/// of its width).
pub fn draw_at_own_size<C>(
    img: &mut image::ImageBuffer<image::Rgb<u8>, C>,
    geometry: &[PromptGeometry],
) where
    C: std::ops::Deref<Target = [u8]> + std::ops::DerefMut,
{
    let style = ArrowStyle::for_width(img.width());
    draw_geometry(img, geometry, (1.0, 1.0), &style);
}

/// Draw prompts laid out at some image size into `img`, their coordinates
/// multiplied by `scale` = (x, y) (1, 1 when `img` is that size), arrows in `style`.
pub fn draw_geometry<C>(
    img: &mut image::ImageBuffer<image::Rgb<u8>, C>,
    geometry: &[PromptGeometry],
    scale: (f64, f64),
    style: &ArrowStyle,
) where
    C: std::ops::Deref<Target = [u8]> + std::ops::DerefMut,
{
    let (sx, sy) = scale;
    for g in geometry {
        match g {
            PromptGeometry::Arrow { tail, tip } => draw_arrow(
                img,
                &Arrow {
                    tail: [tail[0] * sx, tail[1] * sy],
                    tip: [tip[0] * sx, tip[1] * sy],
                    style: *style,
                },
            ),
            PromptGeometry::Mask { box_2d, .. } => {
                let [x1, y1, x2, y2] = *box_2d;
                let r = Rect {
                    x1: x1 * sx,
                    y1: y1 * sy,
                    x2: x2 * sx,
                    y2: y2 * sy,
                };
                fill_box(img, &r, MASK_RGB);
            }
        }
    }
}

/// Where a camera's prompts go in a `width_px` x `height_px` image, without
/// drawing them (what `--no-images` records); `None` when an arrow does not fit.
pub fn layout_prompts(
    width_px: u32,
    height_px: u32,
    camera: CameraChannel,
    prompts: &[&Prompt],
    task: TaskId,
    input: &TaskInput,
) -> Option<Vec<PromptGeometry>> {
    let mut geometry = Vec::new();
    for (i, p) in prompts.iter().enumerate() {
        match p {
            Prompt::Arrow { box_2d, .. } => {
                let mut rng = input.rng(task, &format!("arrow-{}-{i}", camera.name()));
                let arrow = layout_arrow(box_2d, width_px, height_px, &mut rng)?;
                geometry.push(PromptGeometry::Arrow {
                    tail: arrow.tail,
                    tip: arrow.tip,
                });
            }
            Prompt::Mask { box_2d, .. } => {
                let px = pixel_rect(box_2d, width_px, height_px);
                geometry.push(PromptGeometry::Mask {
                    box_2d: rect_array(box_2d),
                    pixels: [px.x0, px.y0, px.x1, px.y1],
                });
            }
        }
    }
    Some(geometry)
}

fn rect_array(r: &Rect) -> [f64; 4] {
    r.to_array()
}
