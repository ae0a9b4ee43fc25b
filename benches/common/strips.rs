//! The frame both recompositing benches reshade (`benches/reflection.rs` against the
//! library, `benches/ofx.rs` through the OpenFX node): 1920 × 1080, four objects that
//! each get a reflection map of the default size.
#![allow(dead_code)]

use crate::common::Rng;
use crate::scenes::{heightfield_rect, Lens, Scene, Shape};
use glam::DVec3;
use shapecomp::core::frame::FrameInputs;
use shapecomp::core::image::Image;

pub const W: usize = 1920;
pub const H: usize = 1080;

/// The recompositing frame: four bumpy heightfield strips (ids 1–4) covering every pixel,
/// with AO, reflection occlusion and alpha like `benches/recomposite.rs`, and every pixel
/// embossed.
pub struct StripFrame {
    pub scene: Scene,
    pub modified: Image,
    pub ao: Image,
    pub refl_occ: Image,
    pub alpha: Image,
}

/// Four bumpy heightfield strips (ids 1–4) side by side, covering every pixel of a
/// `width × height` orthographic frame.
pub fn strip_scene(width: usize, height: usize) -> Scene {
    let pixel = 2.0 / height as f64;
    let half_w = width as f64 * 0.5 * pixel;
    let strip = 2.0 * half_w / 4.0;
    let objects: Vec<(f32, Shape)> = (0..4)
        .map(|k| {
            let cx = -half_w + strip * (k as f64 + 0.5);
            ((k + 1) as f32, heightfield_rect(-2.0, DVec3::new(cx, 0.0, 0.0), 0.5 * strip, 1.0))
        })
        .collect();
    Scene::render(width, height, Lens::Orthographic { pixel }, &objects, DVec3::splat(0.3))
}

pub fn strip_frame() -> StripFrame {
    let scene = strip_scene(W, H);
    let modified = scene.embossed(0.7);
    let mut rng = Rng(0x5eed);
    let mut img = |lo: f32, hi: f32| {
        let mut i = Image::filled(W, H, 1, 0.0);
        i.data.iter_mut().for_each(|v| *v = lo + (hi - lo) * rng.next_f32());
        i
    };
    let (ao, refl_occ) = (img(0.5, 1.0), img(0.5, 1.0));
    StripFrame { scene, modified, ao, refl_occ, alpha: Image::filled(W, H, 1, 1.0) }
}

impl StripFrame {
    /// The frame's passes as recompositing reads them.
    pub fn inputs(&self) -> FrameInputs<'_> {
        let mut frame = self.scene.frame(true);
        frame.ao = Some(self.ao.view());
        frame.reflection_occlusion = Some(self.refl_occ.view());
        frame.alpha = Some(self.alpha.view());
        frame
    }

    /// Every buffer recompositing may read, for the streaming floor.
    pub fn floor_inputs(&self) -> [&Image; 11] {
        let s = &self.scene;
        [
            &s.beauty,
            &s.diffuse_light,
            &s.albedo,
            &s.reflection,
            &s.white,
            &s.normal,
            &self.modified,
            &s.id,
            &self.ao,
            &self.refl_occ,
            &self.alpha,
        ]
    }
}
