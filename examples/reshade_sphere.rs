//! The smallest complete use of the library: shade a sphere under a known light, edit its
//! normals, reconstruct its diffuse environment from the passes and recomposite.
//!
//! Run: `cargo run --release --example reshade_sphere`

use glam::Vec3;
use shapecomp::core::frame::{FrameInputs, ShadingInput};
use shapecomp::core::image::Image;
use shapecomp::core::recomposite::{recomposite, RecompositeParams};
use shapecomp::core::reconstruct::{reconstruct, ReconstructOptions};

fn main() -> Result<(), shapecomp::Error> {
    let (w, h) = (128, 128);
    // A light from the upper left, and its diffuse shading on an orthographic unit sphere.
    let light_dir = Vec3::new(-0.5, 0.6, 0.6).normalize();
    let mut beauty = Image::filled(w, h, 4, 0.0);
    let mut diffuse = Image::filled(w, h, 3, 0.0);
    let mut normal = Image::filled(w, h, 3, 0.0);
    for y in 0..h {
        for x in 0..w {
            let u = (x as f32 + 0.5) / w as f32 * 2.0 - 1.0;
            let v = 1.0 - (y as f32 + 0.5) / h as f32 * 2.0;
            let d = 1.0 - u * u - v * v;
            if d <= 0.0 {
                continue; // background: zero normal, left untouched
            }
            let n = Vec3::new(u, v, d.sqrt());
            let shade = 0.1 + n.dot(light_dir).max(0.0);
            diffuse.pixel_mut(x, y).copy_from_slice(&[shade, shade, shade]);
            beauty.pixel_mut(x, y).copy_from_slice(&[shade, shade, shade, 1.0]);
            normal.pixel_mut(x, y).copy_from_slice(&n.to_array());
        }
    }
    // The edit: ripples on the right half of the sphere.
    let mut edited = normal.clone();
    for y in 0..h {
        for x in w / 2..w {
            let n = Vec3::from_slice(edited.pixel(x, y));
            if n != Vec3::ZERO {
                let ripple = Vec3::new((y as f32 * 0.5).sin() * 0.3, 0.0, 0.0);
                edited.pixel_mut(x, y).copy_from_slice(&(n + ripple).normalize().to_array());
            }
        }
    }

    let frame =
        FrameInputs::new(beauty.view(), ShadingInput::Total { shading: diffuse.view(), color: None }, normal.view());
    let (envs, report) = reconstruct(&frame, Some(&edited.view()), &ReconstructOptions::default(), &mut |_, _| {})?;
    for o in &report.objects {
        println!("id {}: {} pixels, max violation {:.2e}", o.id, o.pixels, o.stats.max_violation);
    }
    let mut out = Image::filled(w, h, 4, 0.0);
    let done = recomposite(&frame, &edited.view(), &envs, &RecompositeParams::default(), &mut out.view_mut())?;
    println!("{} pixels recomposited, {} reshaded", done.recomposited, done.reshaded);
    let unchanged =
        (0..h).flat_map(|y| (0..w / 2).map(move |x| (x, y))).all(|(x, y)| out.pixel(x, y) == beauty.pixel(x, y));
    println!("left half unchanged bit for bit: {unchanged}");
    Ok(())
}
