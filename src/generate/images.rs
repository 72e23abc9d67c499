//! The images of a run: the prompted cameras rendered, the blank images of a
//! `blind` run, and the bytes a shard sample packs.

use std::collections::BTreeMap;
use std::path::PathBuf;

use super::config::GenerateConfig;
use super::error::GenerateError;
use super::record::{ImageRef, QaRecord};
use crate::render::{draw_prompts, encode_jpeg, layout_prompts};
use crate::scene::Keyframe;
use crate::tasks::{Pair, Prompt, Skip, TaskInput};

/// The shared blank image of a `blind` run for cameras of `w` x `h` pixels, under `images/`.
pub fn blind_image_name(w: u32, h: u32) -> String {
    format!("blind_{w}x{h}.jpg")
}

/// A rendered image's path in a record (relative to the run's folder): `images/<name>`.
fn rendered_path(name: &str) -> String {
    format!("images/{name}")
}

/// The blank camera images of a `blind` run, encoded once per camera size and
/// shared by every sample (written once under `images/`, or into each shard sample).
pub(super) struct BlankImages {
    quality: u8,
    /// The JPEGs made so far, by camera size.
    made: std::sync::Mutex<BTreeMap<(u32, u32), Jpeg>>,
}

/// An encoded image shared by every place that holds it.
type Jpeg = std::sync::Arc<[u8]>;

impl BlankImages {
    pub(super) fn new(quality: u8) -> BlankImages {
        BlankImages {
            quality,
            made: Default::default(),
        }
    }

    /// The JPEG of the blank image for cameras of `w` x `h` pixels.
    pub(super) fn get(&self, w: u32, h: u32) -> Result<Jpeg, GenerateError> {
        let made = || self.made.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(bytes) = made().get(&(w, h)) {
            return Ok(bytes.clone());
        }
        // Encoded outside the lock; the bytes are the same whoever encodes them.
        let bytes: Jpeg = encode_jpeg(&crate::render::blank_image(w, h), self.quality)
            .map_err(|message| GenerateError::Image {
                path: PathBuf::from(blind_image_name(w, h)),
                message,
            })?
            .into();
        Ok(made().entry((w, h)).or_insert(bytes).clone())
    }
}

/// The bytes of a sample's images for its shard samples: each original read
/// once per sample, by path.
#[derive(Default)]
pub(super) struct ShardFiles {
    originals: std::collections::HashMap<String, std::sync::Arc<[u8]>>,
}

impl ShardFiles {
    /// The bytes of each of `record`'s images, taking the rendered ones from `rendered`.
    pub(super) fn images(
        &mut self,
        scene: &Keyframe,
        record: &QaRecord,
        rendered: Vec<(String, Vec<u8>)>,
        blanks: &BlankImages,
    ) -> Result<Vec<std::sync::Arc<[u8]>>, GenerateError> {
        let mut rendered: BTreeMap<String, Vec<u8>> = rendered
            .into_iter()
            .map(|(name, bytes)| (rendered_path(&name), bytes))
            .collect();
        let mut out = Vec::with_capacity(record.images.len());
        for img in &record.images {
            if let Some(bytes) = rendered.remove(&img.path) {
                out.push(std::sync::Arc::from(bytes));
                continue;
            }
            let camera = scene
                .cameras
                .iter()
                .find(|c| c.channel == img.camera)
                .expect("a record's cameras are its scene's");
            if img.rendered {
                // The only rendered image not made for this record: the blank one.
                out.push(blanks.get(camera.pinhole.width_px, camera.pinhole.height_px)?);
                continue;
            }
            if let Some(bytes) = self.originals.get(&img.path) {
                out.push(bytes.clone());
                continue;
            }
            // Packed as they are, so checked as a rendered camera's are read:
            // a whole image of the camera's size.
            let image_err = |e: crate::render::CameraImageError| GenerateError::Image {
                path: e.path,
                message: e.message,
            };
            let bytes = crate::render::read_regular_file(&camera.image_path).map_err(image_err)?;
            crate::render::check_camera_bytes(
                &camera.image_path,
                &bytes,
                camera.pinhole.width_px,
                camera.pinhole.height_px,
            )
            .map_err(image_err)?;
            let bytes: std::sync::Arc<[u8]> = bytes.into();
            self.originals.insert(img.path.clone(), bytes.clone());
            out.push(bytes);
        }
        Ok(out)
    }
}

/// A pair's six image references, the images rendered for it, and the
/// camera sizes whose shared blank image it refers to (`blind`).
type Rendered = (Vec<ImageRef>, Vec<(String, Vec<u8>)>, Vec<(u32, u32)>);

/// The six image references of a pair, rendering the prompted cameras.
pub(super) fn render_images(
    scene: &Keyframe,
    pair: &Pair,
    input: &TaskInput,
    record_id: &str,
    config: &GenerateConfig,
) -> Result<Result<Rendered, Skip>, GenerateError> {
    let mut refs = Vec::new();
    let mut files = Vec::new();
    let mut blanks = Vec::new();
    for camera in &scene.cameras {
        let prompts: Vec<&Prompt> = pair
            .prompts
            .iter()
            .filter(|p| p.camera() == camera.channel)
            .collect();
        let dataroot_rel = camera.image_file.clone();
        if prompts.is_empty() && config.blind {
            let (w, h) = (camera.pinhole.width_px, camera.pinhole.height_px);
            blanks.push((w, h));
            refs.push(ImageRef {
                camera: camera.channel,
                path: rendered_path(&blind_image_name(w, h)),
                rendered: true,
                prompts: Vec::new(),
            });
            continue;
        }
        if prompts.is_empty() {
            refs.push(ImageRef {
                camera: camera.channel,
                path: dataroot_rel,
                rendered: false,
                prompts: Vec::new(),
            });
            continue;
        }
        if !config.images {
            let (w, h) = (camera.pinhole.width_px, camera.pinhole.height_px);
            let Some(geometry) = layout_prompts(w, h, camera.channel, &prompts, pair.task, input)
            else {
                return Ok(Err(Skip::ArrowDoesNotFit));
            };
            refs.push(ImageRef {
                camera: camera.channel,
                path: dataroot_rel,
                rendered: false,
                prompts: geometry,
            });
            continue;
        }
        let mut img = if config.blind {
            crate::render::blank_image(camera.pinhole.width_px, camera.pinhole.height_px)
        } else {
            crate::render::read_camera_image(
                &camera.image_path,
                camera.pinhole.width_px,
                camera.pinhole.height_px,
            )
            .map_err(|e| GenerateError::Image {
                path: camera.image_path.clone(),
                message: e.message,
            })?
        };
        let Some(geometry) = draw_prompts(&mut img, camera.channel, &prompts, pair.task, input)
        else {
            return Ok(Err(Skip::ArrowDoesNotFit));
        };
        let name = format!("{record_id}_{}.jpg", camera.channel.name());
        let bytes =
            encode_jpeg(&img, config.jpeg_quality).map_err(|message| GenerateError::Image {
                path: PathBuf::from(&name),
                message,
            })?;
        files.push((name.clone(), bytes));
        refs.push(ImageRef {
            camera: camera.channel,
            path: rendered_path(&name),
            rendered: true,
            prompts: geometry,
        });
    }
    Ok(Ok((refs, files, blanks)))
}
