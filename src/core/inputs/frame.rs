//! The frame model: one rendered frame's passes as validated, strided views.
//!
//! All buffers are linear, scene-referred `f32` and cover the same `width × height` pixels
//! (row 0 at the top, see [`super::image`]). Normals may be world or camera space; they are
//! rotated into camera space (x right, y up, camera looking down −z) and renormalized when
//! read, because antialiased edge pixels hold pixel-averaged, shorter normals.
//!
//! Validation is one step, [`FrameInputs::validate`]: sizes and channel counts must agree,
//! a world-space normal buffer needs a camera. Bad *values* do not fail the frame: a pixel
//! whose normal is zero, NaN or infinite, or whose shading or id is not finite, is masked —
//! left exactly as rendered — and counted in a [`MaskReport`], never silently used.

use super::camera::{Camera, ViewVectors};
use super::image::ImageView;
use crate::core::error::{Error, Result};
use glam::{Mat3, Vec3};

/// Space the normal buffers are expressed in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum NormalSpace {
    /// Already camera space (x right, y up, z toward the viewer).
    #[default]
    Camera,
    /// World space; the camera's pose rotates them into camera space.
    World,
}

/// A shading term (diffuse or reflection) as the renderer gave it.
#[derive(Debug, Clone, Copy)]
pub enum ShadingInput<'a> {
    /// The term's total contribution to the beauty (for example D0), optionally with the
    /// colour (albedo, specular colour) it includes: lighting is then reconstructed on
    /// `shading / colour` and multiplied back.
    Total { shading: ImageView<'a>, color: Option<ImageView<'a>> },
    /// Light and colour given separately (Cycles: DiffDir+DiffInd and DiffCol): the term is
    /// `light · colour` and lighting is reconstructed on `light` directly, with no division.
    Split { light: ImageView<'a>, color: ImageView<'a> },
}

/// Colours below this (per channel) carry no information about the lighting: such pixels
/// are left out of the fit when the lighting must be found by division.
pub const MIN_COLOR_FOR_DIVISION: f32 = 1e-3;

impl<'a> ShadingInput<'a> {
    /// Whether the term comes with its colour (albedo, specular colour).
    pub fn has_color(&self) -> bool {
        !matches!(self, ShadingInput::Total { color: None, .. })
    }

    /// Row `y` of the term, for per-pixel loops.
    #[inline]
    pub fn row(&self, y: usize) -> ShadingRow<'a> {
        match self {
            ShadingInput::Total { shading, color } => ShadingRow {
                first: Channels::of(shading, y),
                color: color.as_ref().map(|c| Channels::of(c, y)),
                split: false,
            },
            ShadingInput::Split { light, color } => {
                ShadingRow { first: Channels::of(light, y), color: Some(Channels::of(color, y)), split: true }
            }
        }
    }

    /// The term's contribution to the beauty at `(x, y)` (RGB).
    #[inline]
    pub fn total_at(&self, x: usize, y: usize) -> Vec3 {
        self.row(y).total(x)
    }

    /// The colour the lighting is multiplied by at `(x, y)` (white when none is given).
    #[inline]
    pub fn color_at(&self, x: usize, y: usize) -> Vec3 {
        self.row(y).color(x)
    }

    /// The albedo-free lighting at `(x, y)`, or `None` where it cannot be known (a colour
    /// too dark to divide by, or a non-finite value).
    #[inline]
    pub fn light_at(&self, x: usize, y: usize) -> Option<Vec3> {
        self.row(y).light(x)
    }

    fn views(&self) -> Vec<(&'static str, &ImageView<'a>)> {
        match self {
            ShadingInput::Total { shading, color } => {
                let mut v = vec![("shading", shading)];
                if let Some(c) = color {
                    v.push(("colour", c));
                }
                v
            }
            ShadingInput::Split { light, color } => vec![("light", light), ("colour", color)],
        }
    }
}

/// One row of one buffer, with its channel count.
#[derive(Debug, Clone, Copy)]
pub struct Channels<'a> {
    row: &'a [f32],
    channels: usize,
}

impl<'a> Channels<'a> {
    #[inline]
    pub fn of(view: &ImageView<'a>, y: usize) -> Self {
        Channels { row: view.row(y), channels: view.channels() }
    }

    /// The first three channels of pixel `x`.
    #[inline(always)]
    pub fn rgb(&self, x: usize) -> Vec3 {
        let i = x * self.channels;
        Vec3::new(self.row[i], self.row[i + 1], self.row[i + 2])
    }

    /// The first three channels of pixel `x`, as stored.
    #[inline(always)]
    pub fn xyz(&self, x: usize) -> &'a [f32] {
        let i = x * self.channels;
        &self.row[i..i + 3]
    }

    /// The first channel of pixel `x`.
    #[inline(always)]
    pub fn first(&self, x: usize) -> f32 {
        self.row[x * self.channels]
    }

    /// Channel `c` of pixel `x`.
    #[inline(always)]
    pub fn get(&self, x: usize, c: usize) -> f32 {
        self.row[x * self.channels + c]
    }

    /// Channel `c` of the `out.len()` pixels from `x0`, into `out`.
    #[inline(always)]
    pub fn channel_into(&self, c: usize, x0: usize, out: &mut [f32]) {
        /// Fixed strides, so that the copy is unrolled without bounds checks.
        #[inline(always)]
        fn strided<const C: usize>(src: &[f32], c: usize, out: &mut [f32]) {
            for (o, p) in out.iter_mut().zip(src.chunks_exact(C)) {
                *o = p[c];
            }
        }
        let ch = self.channels;
        let src = &self.row[x0 * ch..(x0 + out.len()) * ch];
        match ch {
            1 => out.copy_from_slice(src),
            3 => strided::<3>(src, c, out),
            4 => strided::<4>(src, c, out),
            _ => {
                for (o, p) in out.iter_mut().zip(src.chunks_exact(ch)) {
                    *o = p[c];
                }
            }
        }
    }

    /// The first three channels of the `n` pixels from `x0`, channel by channel into `out`.
    #[inline(always)]
    pub fn rgb_into<const N: usize>(&self, x0: usize, n: usize, out: &mut [[f32; N]; 3]) {
        /// One pass over the pixels with a fixed stride, over slices cut to length, so that
        /// the loop runs without bounds checks and vectorizes.
        #[inline(always)]
        fn strided<const C: usize, const N: usize>(src: &[f32], out: &mut [[f32; N]; 3], n: usize) {
            let src = &src[..n * C];
            let [r, g, b] = out;
            let (r, g, b) = (&mut r[..n], &mut g[..n], &mut b[..n]);
            for k in 0..n {
                let p = &src[k * C..k * C + 3];
                (r[k], g[k], b[k]) = (p[0], p[1], p[2]);
            }
        }
        let n = n.min(N);
        let src = &self.row[x0 * self.channels..(x0 + n) * self.channels];
        match self.channels {
            3 => strided::<3, N>(src, out, n),
            4 => strided::<4, N>(src, out, n),
            _ => {
                for (c, lane) in out.iter_mut().enumerate() {
                    self.channel_into(c, x0, &mut lane[..n]);
                }
            }
        }
    }

    /// Where pixel `x` of the row would be stored and the floats `n` pixels take, for cache
    /// hints: the address is never read through, and may lie past the row.
    #[inline(always)]
    pub fn span_hint(&self, x: usize, n: usize) -> (*const f32, usize) {
        (self.row.as_ptr().wrapping_add(x * self.channels), n * self.channels)
    }

    /// All channels of pixels `x0..x1`.
    #[inline(always)]
    pub fn pixels(&self, x0: usize, x1: usize) -> &'a [f32] {
        &self.row[x0 * self.channels..x1 * self.channels]
    }

    /// All channels of pixel `x`.
    #[inline(always)]
    pub fn pixel(&self, x: usize) -> &'a [f32] {
        let i = x * self.channels;
        &self.row[i..i + self.channels]
    }
}

/// One row of a shading term (see [`ShadingInput`]).
#[derive(Debug, Clone, Copy)]
pub struct ShadingRow<'a> {
    /// The shading (total form) or the light (split form).
    first: Channels<'a>,
    color: Option<Channels<'a>>,
    split: bool,
}

impl<'a> ShadingRow<'a> {
    /// The row's buffers: the shading or light, and the colour if given.
    #[inline(always)]
    pub fn buffers(&self) -> [Option<Channels<'a>>; 2] {
        [Some(self.first), self.color]
    }

    /// The term's contribution to the beauty at pixel `x`.
    #[inline(always)]
    pub fn total(&self, x: usize) -> Vec3 {
        match (&self.color, self.split) {
            (Some(c), true) => self.first.rgb(x) * c.rgb(x),
            _ => self.first.rgb(x),
        }
    }

    /// The colour the lighting is multiplied by at pixel `x` (white when none is given).
    #[inline(always)]
    pub fn color(&self, x: usize) -> Vec3 {
        self.color.map_or(Vec3::ONE, |c| c.rgb(x))
    }

    /// [`Self::total`] and [`Self::color`] of the `n` pixels from `x0`, channel by channel,
    /// operation for operation.
    #[inline(always)]
    pub fn lanes_into<const N: usize>(
        &self,
        x0: usize,
        n: usize,
        total: &mut [[f32; N]; 3],
        color: &mut [[f32; N]; 3],
    ) {
        self.first.rgb_into(x0, n, total);
        match &self.color {
            Some(c) => {
                c.rgb_into(x0, n, color);
                if self.split {
                    for (t, c) in total.iter_mut().zip(color.iter()) {
                        for (t, c) in t[..n].iter_mut().zip(&c[..n]) {
                            *t *= *c;
                        }
                    }
                }
            }
            None => color.iter_mut().for_each(|c| c[..n].fill(1.0)),
        }
    }

    /// The albedo-free lighting at pixel `x`, or `None` where it cannot be known.
    #[inline]
    pub fn light(&self, x: usize) -> Option<Vec3> {
        let l = match (&self.color, self.split) {
            (Some(c), false) => {
                let c = c.rgb(x);
                if c.min_element() < MIN_COLOR_FOR_DIVISION {
                    return None;
                }
                self.first.rgb(x) / c
            }
            _ => self.first.rgb(x),
        };
        l.is_finite().then_some(l)
    }

    /// [`Self::light`] of the `n` pixels from `x0`, channel by channel into `light`, and
    /// whether it is known into `known`, operation for operation (in loops that vectorize;
    /// `light` is unspecified where `known` is false).
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // lanes are indexed alike in every array
    pub fn light_into<const N: usize>(
        &self,
        x0: usize,
        n: usize,
        light: &mut [[f32; N]; 3],
        known: &mut [bool; N],
        color: &mut [[f32; N]; 3],
    ) {
        let n = n.min(N);
        self.first.rgb_into(x0, n, light);
        known[..n].fill(true);
        if let (Some(c), false) = (&self.color, self.split) {
            c.rgb_into(x0, n, color);
            for k in 0..n {
                // `Vec3::min_element`.
                let min = |a: f32, b: f32| if a < b { a } else { b };
                let darkest = min(min(color[0][k], color[1][k]), color[2][k]);
                // A NaN here comes from a NaN colour, whose light is not finite either.
                known[k] = darkest >= MIN_COLOR_FOR_DIVISION;
            }
            for (l, c) in light.iter_mut().zip(color.iter()) {
                for k in 0..n {
                    l[k] /= c[k];
                }
            }
        }
        for k in 0..n {
            known[k] &= light[0][k].is_finite() & light[1][k].is_finite() & light[2][k].is_finite();
        }
    }
}

/// One row of an optional scalar buffer (occlusion, coverage), read from one of its
/// channels: 1 where absent.
#[derive(Debug, Clone, Copy)]
pub struct WeightRow<'a> {
    row: Option<Channels<'a>>,
    channel: usize,
}

impl<'a> WeightRow<'a> {
    /// The row's buffer, if given.
    #[inline(always)]
    pub fn buffer(&self) -> Option<Channels<'a>> {
        self.row
    }

    /// Row `y` of `view`, its first channel.
    #[inline]
    pub fn of(view: &Option<ImageView<'a>>, y: usize) -> Self {
        Self::of_channel(view, y, 0)
    }

    /// Row `y` of `view`, its channel `channel` (which [`FrameInputs::validate`] checks).
    #[inline]
    pub fn of_channel(view: &Option<ImageView<'a>>, y: usize, channel: usize) -> Self {
        WeightRow { row: view.as_ref().map(|v| Channels::of(v, y)), channel }
    }

    /// The value at pixel `x` clamped to [0, 1]; 1 when the buffer is absent, 0 when the
    /// value is not finite.
    #[inline(always)]
    pub fn at(&self, x: usize) -> f32 {
        match &self.row {
            None => 1.0,
            Some(c) => {
                let a = c.get(x, self.channel);
                if a.is_finite() {
                    a.clamp(0.0, 1.0)
                } else {
                    0.0
                }
            }
        }
    }

    /// [`Self::at`] of the `out.len()` pixels from `x0`, into `out`.
    #[inline(always)]
    pub fn lanes_into(&self, x0: usize, out: &mut [f32]) {
        match &self.row {
            None => out.fill(1.0),
            Some(c) => {
                c.channel_into(self.channel, x0, out);
                for a in out.iter_mut() {
                    *a = if a.is_finite() { a.clamp(0.0, 1.0) } else { 0.0 };
                }
            }
        }
    }
}

/// One row of the id buffer: canonical ids (see [`canonical_id`]), 0 where absent.
#[derive(Debug, Clone, Copy)]
pub struct IdRow<'a>(Option<Channels<'a>>);

impl<'a> IdRow<'a> {
    /// The row's buffer, if given.
    #[inline(always)]
    pub fn buffer(&self) -> Option<Channels<'a>> {
        self.0
    }

    #[inline(always)]
    pub fn at(&self, x: usize) -> Option<f32> {
        match &self.0 {
            None => Some(0.0),
            Some(c) => canonical_id(c.first(x)),
        }
    }

    /// The id of the `n` pixels from `x0` if they all have the same one; `None` if they do
    /// not, or if it is not finite.
    #[inline(always)]
    pub fn uniform(&self, x0: usize, n: usize) -> Option<f32> {
        match &self.0 {
            None => Some(0.0),
            Some(c) => {
                let first = canonical_id(c.first(x0))?;
                // `==` also matches −0 with 0, as the canonical id does.
                (x0..x0 + n).fold(true, |same, x| same & (c.first(x) == first)).then_some(first)
            }
        }
    }
}

/// One frame's passes. Optional buffers default as docs/conventions.md says: no ids = one object
/// (id 0), no AO / reflection occlusion = 1 (unoccluded), no alpha = 1 on every valid pixel,
/// no reflection pass = no reflection term.
#[derive(Debug, Clone, Copy)]
pub struct FrameInputs<'a> {
    /// The image to edit, RGB or RGBA (channels beyond RGB are passed through).
    pub beauty: ImageView<'a>,
    pub diffuse: ShadingInput<'a>,
    pub reflection: Option<ShadingInput<'a>>,
    /// Normals n, xyz in the first three channels.
    pub normal: ImageView<'a>,
    pub normal_space: NormalSpace,
    /// Surface ids, first channel; one reconstruction per distinct value.
    pub id: Option<ImageView<'a>>,
    /// Ambient occlusion αD, first channel (1 = unoccluded).
    pub ao: Option<ImageView<'a>>,
    /// Reflection occlusion αR, first channel (1 = reflected rays reach the environment).
    pub reflection_occlusion: Option<ImageView<'a>>,
    /// Coverage α, in channel [`Self::alpha_channel`].
    pub alpha: Option<ImageView<'a>>,
    /// The channel of `alpha` that holds the coverage: 0 unless set, 3 to read the alpha
    /// of an RGBA image (the beauty's, say) in place.
    pub alpha_channel: usize,
    /// Camera depth (distance along the view axis), first channel: splits reflection
    /// patches at occluding contours. Without it, patches split at normal steps only.
    pub depth: Option<ImageView<'a>>,
    /// The camera; `None` means orthographic with normals taken as camera space.
    pub camera: Option<Camera>,
}

impl<'a> FrameInputs<'a> {
    /// A frame with only the required buffers; set the optional fields afterwards.
    pub fn new(beauty: ImageView<'a>, diffuse: ShadingInput<'a>, normal: ImageView<'a>) -> Self {
        FrameInputs {
            beauty,
            diffuse,
            reflection: None,
            normal,
            normal_space: NormalSpace::Camera,
            id: None,
            ao: None,
            reflection_occlusion: None,
            alpha: None,
            alpha_channel: 0,
            depth: None,
            camera: None,
        }
    }

    /// A 64-bit hash of everything the frame holds: every buffer's samples
    /// ([`crate::core::image::hash_view`]), which buffers are given and in which form, the
    /// normal space, the alpha channel and the camera. Two frames with the same hash
    /// reconstruct the same environments (with the same options); not cryptographic.
    pub fn content_hash(&self) -> u64 {
        use crate::core::image::hash_view;
        let mut h: u64 = 0xCBF2_9CE4_8422_2325;
        let mut add = |x: u64| h = (h ^ x).wrapping_mul(0x1000_0000_01B3).rotate_left(27);
        let mut view = |tag: u64, v: Option<&ImageView>| {
            add(tag);
            if let Some(v) = v {
                add(hash_view(v));
            }
        };
        let shading = |s: Option<&ShadingInput<'a>>| match s {
            None => (0, None, None),
            Some(ShadingInput::Total { shading, color }) => (1, Some(*shading), *color),
            Some(ShadingInput::Split { light, color }) => (2, Some(*light), Some(*color)),
        };
        let (df, d0, d1) = shading(Some(&self.diffuse));
        let (rf, r0, r1) = shading(self.reflection.as_ref());
        view(1, Some(&self.beauty));
        view(2 + df, d0.as_ref());
        view(5, d1.as_ref());
        view(6 + rf, r0.as_ref());
        view(9, r1.as_ref());
        view(10, Some(&self.normal));
        view(11, self.id.as_ref());
        view(12, self.ao.as_ref());
        view(13, self.reflection_occlusion.as_ref());
        view(14, self.alpha.as_ref());
        view(15, self.depth.as_ref());
        let settings = format!("{:?} {} {:?}", self.normal_space, self.alpha_channel, self.camera);
        settings.bytes().for_each(|b| add(u64::from(b)));
        h
    }

    pub fn width(&self) -> usize {
        self.beauty.width()
    }
    pub fn height(&self) -> usize {
        self.beauty.height()
    }

    /// Checks that an edited normal buffer covers the frame with at least three channels
    /// (its values are checked per pixel, as the frame's normals are).
    pub fn check_modified(&self, modified: &ImageView) -> Result<()> {
        self.check_covers("modified normal", (modified.width(), modified.height()), modified.channels(), 3)
    }

    /// Checks that a buffer of `size` pixels and `channels` channels covers the frame with at
    /// least `needed` channels; the error names the buffer.
    pub fn check_covers(&self, name: &str, size: (usize, usize), channels: usize, needed: usize) -> Result<()> {
        let expected = (self.width(), self.height());
        if size != expected {
            return Err(Error::SizeMismatch { buffer: name.to_string(), expected, found: size });
        }
        if channels < needed {
            return Err(Error::TooFewChannels { buffer: name.to_string(), needed, found: channels });
        }
        Ok(())
    }

    /// Checks that every buffer covers the frame with enough channels and that the camera
    /// can serve the normal space. Values are checked per pixel later (and masked).
    pub fn validate(&self) -> Result<()> {
        let (w, h) = (self.width(), self.height());
        let check = |name: &str, view: &ImageView, needed: usize| -> Result<()> {
            self.check_covers(name, (view.width(), view.height()), view.channels(), needed)
        };
        check("beauty", &self.beauty, 3)?;
        check("normal", &self.normal, 3)?;
        for (part, view) in self.diffuse.views() {
            check(&format!("diffuse {part}"), view, 3)?;
        }
        if let Some(r) = &self.reflection {
            for (part, view) in r.views() {
                check(&format!("reflection {part}"), view, 3)?;
            }
        }
        for (name, view, channels) in [
            ("id", &self.id, 1),
            ("ao", &self.ao, 1),
            ("reflection occlusion", &self.reflection_occlusion, 1),
            ("alpha", &self.alpha, self.alpha_channel.saturating_add(1)),
            ("depth", &self.depth, 1),
        ] {
            if let Some(v) = view {
                check(name, v, channels)?;
            }
        }
        match (&self.camera, self.normal_space) {
            (None, NormalSpace::World) => {
                return Err(Error::Camera(
                    "world-space normals need a camera (its pose rotates them into camera space)".into(),
                ))
            }
            (Some(c), _) => {
                let frame_aspect = w as f64 / h as f64;
                let cam_aspect = c.width as f64 / c.height as f64;
                if (frame_aspect / cam_aspect - 1.0).abs() > 0.01 {
                    return Err(Error::Camera(format!(
                        "camera is {}x{} but the frame is {w}x{h}: aspect ratios differ",
                        c.width, c.height
                    )));
                }
            }
            _ => {}
        }
        Ok(())
    }

    /// Reads normals into camera space (see [`NormalDecoder`]).
    pub fn normal_decoder(&self) -> NormalDecoder {
        let rotation = match (self.normal_space, &self.camera) {
            (NormalSpace::World, Some(c)) if !c.is_identity_rotation() => Some(c.world_to_camera()),
            _ => None,
        };
        NormalDecoder { rotation }
    }

    /// Per-pixel view vectors of this frame's camera (orthographic when there is none).
    pub fn view_vectors(&self) -> ViewVectors {
        match &self.camera {
            Some(c) => c.view_vectors(self.width(), self.height()),
            None => ViewVectors::Constant,
        }
    }

    /// Row `y` of the id buffer.
    #[inline]
    pub fn id_row(&self, y: usize) -> IdRow<'a> {
        IdRow(self.id.as_ref().map(|v| Channels::of(v, y)))
    }

    /// The surface id at `(x, y)` as a lookup key, or `None` if it is not finite.
    #[inline]
    pub fn id_at(&self, x: usize, y: usize) -> Option<f32> {
        self.id_row(y).at(x)
    }
}

/// Maps an id value to the key used to group pixels: `-0` and `0` are the same surface;
/// non-finite ids are no surface.
#[inline]
pub fn canonical_id(v: f32) -> Option<f32> {
    if v.is_finite() {
        Some(if v == 0.0 { 0.0 } else { v })
    } else {
        None
    }
}

/// Turns stored normals into unit camera-space normals.
#[derive(Debug, Clone, Copy)]
pub struct NormalDecoder {
    rotation: Option<Mat3>,
}

/// Squared length below which a stored normal counts as "no normal" (background).
pub const MIN_NORMAL_LENGTH_SQUARED: f32 = 1e-8;

/// Why a pixel's normal could not be used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NormalDefect {
    /// Zero length: no surface (the background in most renderers).
    Zero,
    /// A NaN or infinite component.
    NonFinite,
}

/// The squared length of a stored normal `(x, y, z)` and whether the normal is usable:
/// finite and longer than [`MIN_NORMAL_LENGTH_SQUARED`] allows. Without branches, so that it
/// runs over lanes; [`NormalDecoder::length_squared`] is the same test.
#[inline(always)]
pub fn usable_length_squared(x: f32, y: f32, z: f32) -> (f32, bool) {
    let finite = x.is_finite() & y.is_finite() & z.is_finite();
    // `Vec3::length_squared`, operation for operation.
    let len2 = (x * x + y * y) + z * z;
    // Written so that a NaN length also counts as "no normal".
    (len2, finite & !(len2.is_nan() | (len2 <= MIN_NORMAL_LENGTH_SQUARED)))
}

/// `(r * d).normalize()` for the directions `d` in lanes `..np`, operation for operation.
#[allow(clippy::needless_range_loop)]
#[inline(always)]
pub fn rotate_lanes<const N: usize>(d: &mut [[f32; N]; 3], r: Mat3, np: usize) {
    let np = np.min(N);
    let (a, b, c) = (r.x_axis, r.y_axis, r.z_axis);
    for k in 0..np {
        let (x, y, z) = (d[0][k], d[1][k], d[2][k]);
        let o = [(a.x * x + b.x * y) + c.x * z, (a.y * x + b.y * y) + c.y * z, (a.z * x + b.z * y) + c.z * z];
        let s = 1.0 / ((o[0] * o[0] + o[1] * o[1]) + o[2] * o[2]).sqrt();
        (d[0][k], d[1][k], d[2][k]) = (o[0] * s, o[1] * s, o[2] * s);
    }
}

impl NormalDecoder {
    /// The rotation applied after normalizing (world → camera), if any.
    #[inline]
    pub fn rotation(&self) -> Option<Mat3> {
        self.rotation
    }

    /// The squared stored length of a usable normal (what [`Self::decode`] checks, without
    /// normalizing).
    #[inline(always)]
    pub fn length_squared(&self, p: &[f32]) -> std::result::Result<f32, NormalDefect> {
        let n = Vec3::new(p[0], p[1], p[2]);
        if !n.is_finite() {
            return Err(NormalDefect::NonFinite);
        }
        let (len2, usable) = usable_length_squared(n.x, n.y, n.z);
        if !usable {
            return Err(NormalDefect::Zero);
        }
        Ok(len2)
    }

    /// The unit camera-space normal and the stored length (coverage at antialiased edges).
    #[inline(always)]
    pub fn decode(&self, p: &[f32]) -> std::result::Result<(Vec3, f32), NormalDefect> {
        let len2 = self.length_squared(p)?;
        let n = Vec3::new(p[0], p[1], p[2]);
        let len = len2.sqrt();
        let n = match self.rotation {
            // Normalizing once, after the rotation, gives the same direction.
            Some(m) => (m * n).normalize(),
            None => n * (1.0 / len),
        };
        Ok((n, len))
    }
}

/// Pixels left out of an operation, by reason. Masked pixels are output exactly as rendered.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MaskReport {
    /// Pixels in the frame.
    pub pixels: usize,
    /// Pixels with a zero-length normal (no surface).
    pub no_surface: usize,
    pub nonfinite_normal: usize,
    pub nonfinite_id: usize,
    /// Pixels whose shading is not finite, or whose colour is too dark to divide by.
    pub unusable_shading: usize,
    /// Antialiased edge pixels (stored normal shorter than the fit threshold): recomposited,
    /// but not used to fit environments.
    pub edge_pixels_not_fitted: usize,
}

impl MaskReport {
    pub fn merge(&mut self, o: &MaskReport) {
        self.pixels += o.pixels;
        self.no_surface += o.no_surface;
        self.nonfinite_normal += o.nonfinite_normal;
        self.nonfinite_id += o.nonfinite_id;
        self.unusable_shading += o.unusable_shading;
        self.edge_pixels_not_fitted += o.edge_pixels_not_fitted;
    }

    /// Pixels masked because a value was bad (not merely background or edge).
    pub fn bad_values(&self) -> usize {
        self.nonfinite_normal + self.nonfinite_id + self.unusable_shading
    }
}

impl std::fmt::Display for MaskReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} pixels: {} without surface, {} with non-finite normal, {} with non-finite id, {} with unusable shading, {} edge pixels not fitted",
            self.pixels, self.no_surface, self.nonfinite_normal, self.nonfinite_id, self.unusable_shading, self.edge_pixels_not_fitted
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::camera::Camera;
    use crate::core::image::Image;
    use glam::DMat4;

    #[test]
    fn the_content_hash_tells_frames_apart_by_any_sample_buffer_form_or_camera() {
        let (w, h) = (6, 5);
        let img = |c: usize, v: f32| Image::filled(w, h, c, v);
        let (beauty, light, colour, normal, id, occ) =
            (img(4, 0.5), img(3, 0.2), img(3, 0.7), img(3, 0.1), img(1, 1.0), img(1, 0.9));
        let frame = || {
            let mut f = FrameInputs::new(
                beauty.view(),
                ShadingInput::Split { light: light.view(), color: colour.view() },
                normal.view(),
            );
            f.reflection = Some(ShadingInput::Split { light: light.view(), color: colour.view() });
            f.id = Some(id.view());
            f
        };
        let base = frame().content_hash();
        assert_eq!(frame().content_hash(), base);
        let one_thread = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        assert_eq!(one_thread.install(|| frame().content_hash()), base);
        // One sample of one buffer.
        let mut changed = normal.clone();
        changed.pixel_mut(3, 4)[2] = 0.1000001;
        let mut f = frame();
        f.normal = changed.view();
        assert_ne!(f.content_hash(), base);
        // A buffer more, the same buffer in another role, another form, another camera.
        let mut f = frame();
        f.reflection_occlusion = Some(occ.view());
        assert_ne!(f.content_hash(), base);
        let mut f = frame();
        (f.id, f.ao) = (None, Some(id.view()));
        assert_ne!(f.content_hash(), base);
        let mut f = frame();
        f.diffuse = ShadingInput::Total { shading: light.view(), color: Some(colour.view()) };
        assert_ne!(f.content_hash(), base);
        let mut f = frame();
        f.camera = Some(
            Camera::new(crate::core::camera::Projection::Perspective { fov_x: 0.8 }, DMat4::IDENTITY, w, h).unwrap(),
        );
        assert_ne!(f.content_hash(), base);
        f.camera = Some(
            Camera::new(crate::core::camera::Projection::Perspective { fov_x: 0.81 }, DMat4::IDENTITY, w, h).unwrap(),
        );
        let other = f.content_hash();
        f.camera = Some(
            Camera::new(crate::core::camera::Projection::Perspective { fov_x: 0.8 }, DMat4::IDENTITY, w, h).unwrap(),
        );
        assert_ne!(f.content_hash(), other);
    }

    fn frame_images(w: usize, h: usize) -> (Image, Image, Image) {
        (Image::filled(w, h, 4, 0.5), Image::filled(w, h, 3, 0.25), Image::filled(w, h, 3, 0.0))
    }

    #[test]
    fn size_and_channel_mismatches_name_the_buffer() {
        let (beauty, diffuse, normal) = frame_images(4, 3);
        let small = Image::filled(4, 2, 3, 0.0);
        let f =
            FrameInputs::new(beauty.view(), ShadingInput::Total { shading: diffuse.view(), color: None }, small.view());
        let e = f.validate().unwrap_err();
        assert!(e.to_string().contains("'normal' is 4x2 but the frame is 4x3"), "{e}");
        let one = Image::filled(4, 3, 1, 0.0);
        let mut f = FrameInputs::new(
            beauty.view(),
            ShadingInput::Total { shading: diffuse.view(), color: None },
            normal.view(),
        );
        f.alpha = Some(one.view());
        f.validate().unwrap();
        f.normal = one.view();
        let e = f.validate().unwrap_err();
        assert!(e.to_string().contains("'normal' has 1 channel(s), needs at least 3"), "{e}");
    }

    #[test]
    fn world_normals_need_a_camera_and_are_rotated() {
        let (beauty, diffuse, normal) = frame_images(2, 2);
        let mut f = FrameInputs::new(
            beauty.view(),
            ShadingInput::Total { shading: diffuse.view(), color: None },
            normal.view(),
        );
        f.normal_space = NormalSpace::World;
        assert!(matches!(f.validate(), Err(Error::Camera(_))));
        // Camera looking along world +y with world +z up.
        let pose =
            DMat4::from_cols_array(&[1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -5.0, 1.0, 1.0]);
        f.camera = Some(Camera::new(super::super::camera::Projection::Perspective { fov_x: 1.0 }, pose, 2, 2).unwrap());
        f.validate().unwrap();
        let d = f.normal_decoder();
        // A world normal facing the camera (world −y), stored at half length (edge pixel).
        let (n, len) = d.decode(&[0.0, -0.5, 0.0]).unwrap();
        assert!((n - Vec3::Z).length() < 1e-6, "{n}");
        assert!((len - 0.5).abs() < 1e-6);
        assert_eq!(d.decode(&[0.0, 0.0, 0.0]), Err(NormalDefect::Zero));
        assert_eq!(d.decode(&[f32::NAN, 0.0, 1.0]), Err(NormalDefect::NonFinite));
        assert_eq!(d.decode(&[f32::INFINITY, 0.0, 1.0]), Err(NormalDefect::NonFinite));
    }

    #[test]
    fn shading_forms_agree_and_dark_colours_are_not_divided() {
        let mut light = Image::filled(1, 1, 3, 0.0);
        light.pixel_mut(0, 0).copy_from_slice(&[2.0, 1.0, 0.5]);
        let mut col = Image::filled(1, 1, 3, 0.0);
        col.pixel_mut(0, 0).copy_from_slice(&[0.5, 0.25, 0.8]);
        let split = ShadingInput::Split { light: light.view(), color: col.view() };
        let total_img = Image::from_vec("d", split.total_at(0, 0).to_array().to_vec(), 1, 1, 3).unwrap();
        let total = ShadingInput::Total { shading: total_img.view(), color: Some(col.view()) };
        assert_eq!(split.total_at(0, 0), Vec3::new(1.0, 0.25, 0.4));
        assert!((total.light_at(0, 0).unwrap() - Vec3::new(2.0, 1.0, 0.5)).length() < 1e-6);
        let black = Image::filled(1, 1, 3, 0.0);
        let t = ShadingInput::Total { shading: total_img.view(), color: Some(black.view()) };
        assert_eq!(t.light_at(0, 0), None);
    }

    #[test]
    fn ids_are_canonical() {
        assert_eq!(canonical_id(-0.0).map(f32::to_bits), Some(0));
        assert_eq!(canonical_id(f32::NAN), None);
        assert_eq!(canonical_id(3.0), Some(3.0));
    }
}
