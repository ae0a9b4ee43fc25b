//! Structure-of-arrays lanes of a chunk's reshaded pixels, and the arithmetic that runs
//! over them (decoding, reflected directions, the diffuse and reflection terms,
//! composition).

use super::*;
use crate::core::sh::{eval_basis_f32, eval_order2, NUM_COEFFS_MAX};

/// The constants of a map's bilinear footprints (see [`MapGeometry::footprint`]).
#[derive(Debug, Clone, Copy)]
pub(super) struct GridConstants {
    /// Texel spacing in (u, v).
    pub(super) h: f32,
    /// Texel coordinate of (u, v) = 0.
    pub(super) c: f32,
    /// Largest top-left texel coordinate, `size − 2`.
    pub(super) max: f32,
    pub(super) size: i32,
}

impl GridConstants {
    pub(super) fn of(g: &MapGeometry) -> Self {
        GridConstants {
            h: g.spacing(),
            c: g.size() as f32 * 0.5 - 0.5,
            max: (g.size() - 2) as f32,
            size: g.size() as i32,
        }
    }
}

/// Footprints of one lookup per lane.
pub(super) struct FootprintLanes {
    pub(super) base: [i32; CHUNK],
    pub(super) fx: [f32; CHUNK],
    pub(super) fy: [f32; CHUNK],
}

impl FootprintLanes {
    pub(super) fn new() -> Self {
        FootprintLanes { base: [0; CHUNK], fx: [0.0; CHUNK], fy: [0.0; CHUNK] }
    }

    /// The footprints of unit directions `d` in lanes `k0..k1`, all in a map of grid `g`:
    /// [`MapGeometry::locate`] then [`MapGeometry::footprint`], operation for operation.
    // Lanes are indexed together across arrays: index loops are the form that vectorizes.
    #[allow(clippy::needless_range_loop)]
    #[inline(always)]
    pub(super) fn locate(&mut self, d: &[[f32; CHUNK]; 3], k0: usize, k1: usize, g: GridConstants) {
        let k1 = k1.min(CHUNK);
        let GridConstants { h, c, max, size } = g;
        for k in k0.min(k1)..k1 {
            let (x, y, z) = (d[0][k], d[1][k], d[2][k]);
            let front = z >= 0.0;
            let sign = if front { 1.0 } else { -1.0 };
            let s = 1.0 + sign * z;
            let (u, v) = (x / s, y / s);
            let (tx, ty) = (u / h + c, c - v / h);
            let (fi, fj) = (floor_in(tx, max), floor_in(ty, max));
            self.fx[k] = clamp(tx - fi, 0.0, 1.0);
            self.fy[k] = clamp(ty - fj, 0.0, 1.0);
            self.base[k] = if front { 0 } else { size * size } + small_int(fj) * size + small_int(fi);
        }
    }

    #[inline(always)]
    pub(super) fn get(&self, k: usize) -> Footprint {
        Footprint { base: self.base[k] as usize, fx: self.fx[k], fy: self.fy[k] }
    }
}

/// Structure-of-arrays lanes of a chunk's reshaded pixels.
pub(super) struct Lanes {
    /// Stored, then unit camera-space, normals and modified normals.
    pub(super) n: [[f32; CHUNK]; 3],
    pub(super) m: [[f32; CHUNK]; 3],
    /// Stored length of n; squared stored length of m.
    pub(super) n_len: [f32; CHUNK],
    pub(super) m_len2: [f32; CHUNK],
    /// Pixel column.
    pub(super) px: [f32; CHUNK],
    /// View vectors, then reflected directions r~.
    pub(super) v: [[f32; CHUNK]; 3],
    /// n·v and ñ·v (unit n, ñ, v), where the reflection is reshaded.
    pub(super) mu_n: [f32; CHUNK],
    pub(super) mu_m: [f32; CHUNK],
    pub(super) nu: [f32; CHUNK],
    /// D0, the diffuse colour ρ and the ambient occlusion αD.
    pub(super) d0: [[f32; CHUNK]; 3],
    pub(super) rho: [[f32; CHUNK]; 3],
    pub(super) ao: [f32; CHUNK],
    /// The diffuse confidence cD, then D~; D(n) where the fit's visibility is read.
    pub(super) c_d: [f32; CHUNK],
    pub(super) d_tilde: [[f32; CHUNK]; 3],
    pub(super) d_lit: [[f32; CHUNK]; 3],
    /// The directional light's `[max(0, n·s), lobe at ñ, Z(n·s), Z(ñ·s)]`
    /// ([`LightLanes::lobes`]).
    pub(super) lobes: [[f32; CHUNK]; 4],
    /// `1 − c` of the bump shadowing ([`super::formulas::bump_loss`]).
    pub(super) bump: [f32; CHUNK],
    /// The SH basis at ñ and at n, coefficient by coefficient (orders other than 2).
    pub(super) basis_m: [[f32; CHUNK]; NUM_COEFFS_MAX],
    pub(super) basis_n: [[f32; CHUNK]; NUM_COEFFS_MAX],
    /// The beauty I and the coverage α.
    pub(super) beauty: [[f32; CHUNK]; 3],
    pub(super) alpha: [f32; CHUNK],
    /// R0 (0 without a reflection pass), the specular colour S and the reflection
    /// occlusion αR.
    pub(super) r0: [[f32; CHUNK]; 3],
    pub(super) spec: [[f32; CHUNK]; 3],
    pub(super) refl_occ: [f32; CHUNK],
    /// The looked-up reflection texel: R in 0..3, the distance to covered directions in 3.
    pub(super) r_env: [[f32; CHUNK]; 4],
    /// The rendered reflected directions r, and R(r) where the residual form reads it.
    pub(super) r_dir: [[f32; CHUNK]; 3],
    pub(super) r_env_rendered: [[f32; CHUNK]; 3],
    /// Whether the pixel's object has a reflection map (and the frame a reflection pass).
    pub(super) has_map: [bool; CHUNK],
    /// Where the reflection is reshaded (blend > 0), and R~ there.
    pub(super) blend_r: [bool; CHUNK],
    pub(super) r_tilde: [[f32; CHUNK]; 3],
    /// The composited result.
    pub(super) out: [[f32; CHUNK]; 3],
    pub(super) normal_distance: FootprintLanes,
    pub(super) reflection: FootprintLanes,
    pub(super) rendered_reflection: FootprintLanes,
}

impl Lanes {
    pub(super) fn new() -> Box<Lanes> {
        Box::new(Lanes {
            n: [[0.0; CHUNK]; 3],
            m: [[0.0; CHUNK]; 3],
            n_len: [1.0; CHUNK],
            m_len2: [1.0; CHUNK],
            px: [0.0; CHUNK],
            v: [[0.0; CHUNK]; 3],
            mu_n: [0.0; CHUNK],
            mu_m: [0.0; CHUNK],
            nu: [0.0; CHUNK],
            d0: [[0.0; CHUNK]; 3],
            rho: [[0.0; CHUNK]; 3],
            ao: [0.0; CHUNK],
            c_d: [0.0; CHUNK],
            d_tilde: [[0.0; CHUNK]; 3],
            d_lit: [[0.0; CHUNK]; 3],
            lobes: [[0.0; CHUNK]; 4],
            bump: [0.0; CHUNK],
            basis_m: [[0.0; CHUNK]; NUM_COEFFS_MAX],
            basis_n: [[0.0; CHUNK]; NUM_COEFFS_MAX],
            beauty: [[0.0; CHUNK]; 3],
            alpha: [0.0; CHUNK],
            r0: [[0.0; CHUNK]; 3],
            spec: [[0.0; CHUNK]; 3],
            refl_occ: [0.0; CHUNK],
            r_env: [[0.0; CHUNK]; 4],
            r_dir: [[0.0; CHUNK]; 3],
            r_env_rendered: [[0.0; CHUNK]; 3],
            has_map: [false; CHUNK],
            blend_r: [false; CHUNK],
            r_tilde: [[0.0; CHUNK]; 3],
            out: [[0.0; CHUNK]; 3],
            normal_distance: FootprintLanes::new(),
            reflection: FootprintLanes::new(),
            rendered_reflection: FootprintLanes::new(),
        })
    }

    #[inline(always)]
    pub(super) fn n(&self, k: usize) -> Vec3 {
        Vec3::new(self.n[0][k], self.n[1][k], self.n[2][k])
    }

    #[inline(always)]
    pub(super) fn m(&self, k: usize) -> Vec3 {
        Vec3::new(self.m[0][k], self.m[1][k], self.m[2][k])
    }

    /// [`NormalDecoder::decode`] of n and m in lanes `..np`, operation for operation.
    #[inline(always)]
    pub(super) fn decode(&mut self, np: usize, rotation: Option<Mat3>) {
        let np = np.min(CHUNK);
        match rotation {
            Some(r) => {
                rotate_lanes(&mut self.n, r, np);
                rotate_lanes(&mut self.m, r, np);
            }
            None => {
                for k in 0..np {
                    let (rn, rm) = (1.0 / self.n_len[k], 1.0 / self.m_len2[k].sqrt());
                    for c in 0..3 {
                        self.n[c][k] *= rn;
                        self.m[c][k] *= rm;
                    }
                }
            }
        }
    }

    /// cD and D~ of lanes `k0..k1`, all of one object with diffuse environment `sh`; `nd` is
    /// the normal-distance texel of each lane, `None` where the object has no such map; the
    /// diffuse confidence's falloff, the diffuse form and the bump shadowing from `params`.
    /// Operation for operation the per-pixel `D(ñ) − D(n)` ([`ShRgb::eval_difference`]),
    /// less `(1 − c)·D(ñ)` with `bump_shadowing` ([`super::formulas::bump_loss`]), `ρ·` and
    /// the Eq. 5.3 blend, channel by channel.
    #[allow(clippy::needless_range_loop)]
    #[inline(always)]
    pub(super) fn diffuse(
        &mut self,
        k0: usize,
        k1: usize,
        sh: &ShRgb,
        light: Option<&LightLanes>,
        nd: Option<&[f32; CHUNK]>,
        params: &RecompositeParams,
    ) {
        let (falloff, occlusion, bump_shadowing) =
            (params.confidence.diffuse, params.diffuse_occlusion, params.bump_shadowing);
        let light = light.filter(|_| occlusion == DiffuseOcclusion::FitVisibility);
        let k1 = k1.min(CHUNK);
        let k0 = k0.min(k1);
        match nd {
            Some(nd) => {
                for k in k0..k1 {
                    self.c_d[k] = falloff.at(nd[k]);
                }
            }
            None => self.c_d[k0..k1].fill(1.0),
        }
        let visibility = occlusion == DiffuseOcclusion::FitVisibility;
        if bump_shadowing {
            for k in k0..k1 {
                // `bump_loss`, operation for operation.
                let (dx, dy, dz) =
                    (self.m[0][k] - self.n[0][k], self.m[1][k] - self.n[1][k], self.m[2][k] - self.n[2][k]);
                self.bump[k] = 0.25 * (dx * dx + dy * dy + dz * dz);
            }
        }
        if let Some(light) = light {
            self.directional(k0, k1, sh, light, bump_shadowing);
            return;
        }
        match sh.order2_premultiplied() {
            Some(p) => {
                let (a, b) = (&self.m, &self.n);
                for c in 0..3 {
                    let q: [f32; 9] = std::array::from_fn(|i| p[i][c]);
                    let out = &mut self.d_tilde[c];
                    for k in k0..k1 {
                        let (ax, ay, az) = (a[0][k], a[1][k], a[2][k]);
                        let (bx, by, bz) = (b[0][k], b[1][k], b[2][k]);
                        out[k] = q[1] * (ay - by)
                            + q[2] * (az - bz)
                            + q[3] * (ax - bx)
                            + q[4] * (ax * ay - bx * by)
                            + q[5] * (ay * az - by * bz)
                            + q[6] * (3.0 * (az * az - bz * bz))
                            + q[7] * (ax * az - bx * bz)
                            + q[8] * ((ax * ax - ay * ay) - (bx * bx - by * by));
                    }
                    if bump_shadowing {
                        for k in k0..k1 {
                            out[k] -= self.bump[k] * eval_order2(&q, a[0][k], a[1][k], a[2][k]);
                        }
                    }
                    if visibility {
                        let lit = &mut self.d_lit[c];
                        for k in k0..k1 {
                            lit[k] = eval_order2(&q, b[0][k], b[1][k], b[2][k]);
                        }
                    }
                }
            }
            None => {
                // Other orders: the basis of each lane at ñ and n once, then per channel the
                // sums of `ShRgb::eval_difference` and `ShRgb::eval`, term for term.
                let coeffs = sh.coeffs();
                self.bases(k0, k1, sh);
                let (ym, yn) = (&self.basis_m, &self.basis_n);
                for c in 0..3 {
                    let out = &mut self.d_tilde[c];
                    out[k0..k1].fill(0.0);
                    for (i, q) in coeffs.iter().enumerate().skip(1) {
                        let q = q[c];
                        for k in k0..k1 {
                            out[k] += q * (ym[i][k] - yn[i][k]);
                        }
                    }
                    if bump_shadowing {
                        let lit = &mut self.d_lit[c];
                        channel_sum(lit, ym, coeffs, c, k0, k1);
                        for k in k0..k1 {
                            out[k] -= self.bump[k] * lit[k];
                        }
                    }
                    if visibility {
                        channel_sum(&mut self.d_lit[c], yn, coeffs, c, k0, k1);
                    }
                }
            }
        }
        for c in 0..3 {
            for k in k0..k1 {
                let d0 = self.d0[c][k];
                let (weight, scale) = if visibility {
                    (self.c_d[k], visible_colour(d0, self.rho[c][k], self.d_lit[c][k]))
                } else {
                    (self.c_d[k] * self.ao[k], self.rho[c][k])
                };
                let delta = self.d_tilde[c][k] * scale;
                // `Vec3::max`'s select: NaN and −0 give +0.
                let sum = d0 + delta;
                let clamped = if sum > 0.0 { sum } else { 0.0 };
                let blended = d0 + weight * (clamped - d0);
                self.d_tilde[c][k] = if self.c_d[k] > 0.0 { blended } else { d0 };
            }
        }
    }

    /// The SH basis (`sh`'s order) of lanes `k0..k1` at ñ (`basis_m`) and at n (`basis_n`).
    #[inline(always)]
    fn bases(&mut self, k0: usize, k1: usize, sh: &ShRgb) {
        let (order, count) = (sh.order(), sh.coeffs().len());
        let mut y = [0.0f32; NUM_COEFFS_MAX];
        for k in k0..k1 {
            eval_basis_f32(order, self.m(k), &mut y);
            for (i, v) in y.iter().enumerate().take(count) {
                self.basis_m[i][k] = *v;
            }
            eval_basis_f32(order, self.n(k), &mut y);
            for (i, v) in y.iter().enumerate().take(count) {
                self.basis_n[i][k] = *v;
            }
        }
    }

    /// [`Self::diffuse`] of an object with a directional light: the SH of the whole light at
    /// ñ and n per channel (as [`ShRgb::eval`] sums it), then [`directional_change`] and the
    /// confidence blend, operation for operation the reference's.
    #[allow(clippy::needless_range_loop)]
    #[inline(always)]
    fn directional(&mut self, k0: usize, k1: usize, sh: &ShRgb, light: &LightLanes, bump_shadowing: bool) {
        for k in k0..k1 {
            let n = [self.n[0][k], self.n[1][k], self.n[2][k]];
            let m = [self.m[0][k], self.m[1][k], self.m[2][k]];
            let l = light.lobes(n, m, bump_shadowing);
            for (j, v) in l.into_iter().enumerate() {
                self.lobes[j][k] = v;
            }
        }
        match sh.order2_premultiplied() {
            Some(p) => {
                let (a, b) = (&self.m, &self.n);
                for c in 0..3 {
                    let q: [f32; 9] = std::array::from_fn(|i| p[i][c]);
                    for k in k0..k1 {
                        self.d_tilde[c][k] = eval_order2(&q, a[0][k], a[1][k], a[2][k]);
                        self.d_lit[c][k] = eval_order2(&q, b[0][k], b[1][k], b[2][k]);
                    }
                }
            }
            None => {
                let coeffs = sh.coeffs();
                self.bases(k0, k1, sh);
                for c in 0..3 {
                    channel_sum(&mut self.d_tilde[c], &self.basis_m, coeffs, c, k0, k1);
                    channel_sum(&mut self.d_lit[c], &self.basis_n, coeffs, c, k0, k1);
                }
            }
        }
        for c in 0..3 {
            for k in k0..k1 {
                let d0 = self.d0[c][k];
                let keep = if bump_shadowing { 1.0 - self.bump[k] } else { 1.0 };
                let lobes = [self.lobes[0][k], self.lobes[1][k], self.lobes[2][k], self.lobes[3][k]];
                let delta = directional_change(
                    d0,
                    self.rho[c][k],
                    self.d_tilde[c][k],
                    self.d_lit[c][k],
                    light.colour[c],
                    lobes,
                    keep,
                );
                let sum = d0 + delta;
                let clamped = if sum > 0.0 { sum } else { 0.0 };
                let blended = d0 + self.c_d[k] * (clamped - d0);
                self.d_tilde[c][k] = if self.c_d[k] > 0.0 { blended } else { d0 };
            }
        }
    }

    /// R~ of lanes `k0..k1`, all of one object (Eq. 5.4 with the reflection confidence cR
    /// from the looked-up distance, αR as `occlusion` says); returns their per-id counters
    /// [reshaded, diffuse fallback, reflection fallback, reflection reshaded]. Operation for
    /// operation the per-pixel formulas of the module documentation.
    #[allow(clippy::needless_range_loop)]
    #[inline(always)]
    pub(super) fn shade_reflection(
        &mut self,
        k0: usize,
        k1: usize,
        falloff: Falloff,
        occlusion: ReflectionOcclusion,
        drop_share: f32,
    ) -> IdShading {
        let k1 = k1.min(CHUNK);
        let k0 = k0.min(k1);
        let n = k1 - k0;
        let diffuse_fallback = self.c_d[k0..k1].iter().filter(|&&c| c < 1.0).count();
        if !self.has_map[k0] {
            self.blend_r[k0..k1].fill(false);
            return IdShading { reshaded: n, diffuse_fallback, ..IdShading::default() };
        }
        let mut reflection_fallback = 0;
        for k in k0..k1 {
            let c_r = falloff.at(self.r_env[3][k]);
            reflection_fallback += (c_r < 1.0) as usize;
            match occlusion {
                ReflectionOcclusion::Blend | ReflectionOcclusion::Ignore => {
                    let visible = if occlusion == ReflectionOcclusion::Blend { self.refl_occ[k] } else { 1.0 };
                    let blend = self.nu[k] * c_r * visible;
                    self.blend_r[k] = blend > 0.0;
                    for c in 0..3 {
                        let r0 = self.r0[c][k];
                        self.r_tilde[c][k] = r0 + blend * (self.spec[c][k] * self.r_env[c][k] - r0);
                    }
                }
                ReflectionOcclusion::Residual
                | ReflectionOcclusion::ResidualFit
                | ReflectionOcclusion::ResidualVisible => {
                    let blend = c_r;
                    self.blend_r[k] = blend > 0.0;
                    for c in 0..3 {
                        let (r0, spec) = (self.r0[c][k], self.spec[c][k]);
                        let looked_up = spec * self.r_env_rendered[c][k];
                        let visible = match occlusion {
                            ReflectionOcclusion::ResidualFit => reflection_fit_visibility(r0, looked_up),
                            ReflectionOcclusion::ResidualVisible => self.refl_occ[k],
                            _ => 1.0,
                        };
                        let change = visible * (spec * (self.r_env[c][k] - self.r_env_rendered[c][k]));
                        let dropped = drop_share * (r0 - looked_up);
                        let sum = r0 + blend * (change - dropped);
                        // `Vec3::max`'s select: NaN and −0 give +0.
                        self.r_tilde[c][k] = if sum > 0.0 { sum } else { 0.0 };
                    }
                }
            }
        }
        IdShading { reshaded: n, diffuse_fallback, reflection_fallback, reflection_reshaded: n }
    }

    /// R~ = max(0, R0 + S·(T(q) − T(p))) in lanes `..np` whose pixel (of row `y`) has a
    /// transported change (see [`super::transport`]); R0 and S are read there.
    #[inline(always)]
    pub(super) fn transport(&mut self, np: usize, pending: &[Pending], y: usize, t: &Transport) {
        for (k, p) in pending.iter().enumerate().take(np.min(CHUNK)) {
            if let Some(change) = t.at(p.x, y) {
                self.blend_r[k] = true;
                for (c, &d) in change.iter().enumerate() {
                    let sum = self.r0[c][k] + self.spec[c][k] * d;
                    // `Vec3::max`'s select: NaN and −0 give +0.
                    self.r_tilde[c][k] = if sum > 0.0 { sum } else { 0.0 };
                }
            }
        }
    }

    /// R~ and D~ of lanes `k0..k1`, all of one object, scaled by its curves' gains
    /// `curve.gain(n·v, ñ·v)` ([`RecompositeParams::fresnel`]); R~ = R0 where it was not
    /// reshaded. `specular` only where the frame has a reflection pass (R0 and S are then
    /// in the lanes).
    #[inline(always)]
    pub(super) fn scale_colours(
        &mut self,
        k0: usize,
        k1: usize,
        specular: Option<AngleCurve>,
        diffuse: Option<AngleCurve>,
    ) {
        let k1 = k1.min(CHUNK);
        for k in k0.min(k1)..k1 {
            if let Some(curve) = specular {
                let gain = curve.gain(self.mu_n[k], self.mu_m[k]);
                if gain != 1.0 {
                    for c in 0..3 {
                        let r = if self.blend_r[k] { self.r_tilde[c][k] } else { self.r0[c][k] };
                        self.r_tilde[c][k] = gain * r;
                    }
                    self.blend_r[k] = true;
                }
            }
            if let Some(curve) = diffuse {
                let gain = curve.gain(self.mu_n[k], self.mu_m[k]);
                for c in 0..3 {
                    self.d_tilde[c][k] *= gain;
                }
            }
        }
    }

    /// The linear (delta) composition of lanes `..np` ([`compose`]'s linear form, operation
    /// for operation).
    #[allow(clippy::needless_range_loop)]
    #[inline(always)]
    pub(super) fn compose_linear(&mut self, np: usize, k_diffuse: f32, k_reflection: f32) {
        let np = np.min(CHUNK);
        for c in 0..3 {
            for k in 0..np {
                let r0 = self.r0[c][k];
                let r_delta = if self.blend_r[k] {
                    k_reflection * self.r_tilde[c][k] - r0
                } else if k_reflection != 1.0 {
                    (k_reflection - 1.0) * r0
                } else {
                    0.0
                };
                let delta = self.alpha[k] * ((k_diffuse * self.d_tilde[c][k] - self.d0[c][k]) + r_delta);
                let i = self.beauty[c][k];
                self.out[c][k] = if delta == 0.0 { i } else { light_floor(i, i + delta) };
            }
        }
    }

    /// R~ of lanes `k0..k1`, all of one object with a reflection map, scaled by the horizon
    /// gain ([`super::formulas::horizon_gain`]) of r (in `r_dir`) and r~ (in `v`) to the
    /// rendered normal; R~ = R0 where it was not reshaded.
    #[inline(always)]
    pub(super) fn horizon(&mut self, k0: usize, k1: usize) {
        let k1 = k1.min(CHUNK);
        for k in k0.min(k1)..k1 {
            let (nx, ny, nz) = (self.n[0][k], self.n[1][k], self.n[2][k]);
            let n_dot_r = (nx * self.r_dir[0][k] + ny * self.r_dir[1][k]) + nz * self.r_dir[2][k];
            let n_dot_r_new = (nx * self.v[0][k] + ny * self.v[1][k]) + nz * self.v[2][k];
            let gain = horizon_gain(n_dot_r, n_dot_r_new);
            if gain != 1.0 {
                for c in 0..3 {
                    let r = if self.blend_r[k] { self.r_tilde[c][k] } else { self.r0[c][k] };
                    self.r_tilde[c][k] = gain * r;
                }
                self.blend_r[k] = true;
            }
        }
    }

    /// n·v and ñ·v of lanes `..np`, before [`Self::reflect`] overwrites v.
    #[inline(always)]
    pub(super) fn view_cosines(&mut self, np: usize) {
        let np = np.min(CHUNK);
        for k in 0..np {
            let (vx, vy, vz) = (self.v[0][k], self.v[1][k], self.v[2][k]);
            self.mu_n[k] = (self.n[0][k] * vx + self.n[1][k] * vy) + self.n[2][k] * vz;
            self.mu_m[k] = (self.m[0][k] * vx + self.m[1][k] * vy) + self.m[2][k] * vz;
        }
    }

    /// r = reflect(n, v), r~ = reflect(m, v) ([`reflect_view`]); ν of Eq. 5.4 from them
    /// (see [`misalignment`]); r~ replaces v, r goes to `r_dir`.
    #[inline(always)]
    pub(super) fn reflect(&mut self, np: usize, epsilon: f32, cos_epsilon: f32) {
        let np = np.min(CHUNK);
        let reflect = |n: [f32; 3], v: [f32; 3]| {
            let s = 2.0 * ((n[0] * v[0] + n[1] * v[1]) + n[2] * v[2]);
            [s * n[0] - v[0], s * n[1] - v[1], s * n[2] - v[2]]
        };
        if epsilon <= SMALL_EPSILON {
            for k in 0..np {
                let v = [self.v[0][k], self.v[1][k], self.v[2][k]];
                let r = reflect([self.n[0][k], self.n[1][k], self.n[2][k]], v);
                let s = reflect([self.m[0][k], self.m[1][k], self.m[2][k]], v);
                let c = (r[0] * s[0] + r[1] * s[1]) + r[2] * s[2];
                let x = [r[1] * s[2] - s[1] * r[2], r[2] * s[0] - s[2] * r[0], r[0] * s[1] - s[0] * r[1]];
                let len = ((x[0] * x[0] + x[1] * x[1]) + x[2] * x[2]).sqrt();
                self.nu[k] = if c <= cos_epsilon { 1.0 } else { (len / epsilon).min(1.0) };
                (self.v[0][k], self.v[1][k], self.v[2][k]) = (s[0], s[1], s[2]);
                (self.r_dir[0][k], self.r_dir[1][k], self.r_dir[2][k]) = (r[0], r[1], r[2]);
            }
        } else {
            for k in 0..np {
                let v = Vec3::new(self.v[0][k], self.v[1][k], self.v[2][k]);
                let (r, s) = (reflect_view(self.n(k), v), reflect_view(self.m(k), v));
                self.nu[k] = misalignment(r, s, epsilon, cos_epsilon);
                (self.v[0][k], self.v[1][k], self.v[2][k]) = (s.x, s.y, s.z);
                (self.r_dir[0][k], self.r_dir[1][k], self.r_dir[2][k]) = (r.x, r.y, r.z);
            }
        }
    }
}

/// `out[k] = Σ_i coeffs[i][c] · basis[i][k]` over lanes `k0..k1`, summed from `i = 0` up as
/// [`ShRgb::eval`] sums them.
#[inline(always)]
fn channel_sum(
    out: &mut [f32; CHUNK],
    basis: &[[f32; CHUNK]; NUM_COEFFS_MAX],
    coeffs: &[[f32; 3]],
    c: usize,
    k0: usize,
    k1: usize,
) {
    out[k0..k1].fill(0.0);
    for (i, q) in coeffs.iter().enumerate() {
        let q = q[c];
        for k in k0..k1 {
            out[k] += q * basis[i][k];
        }
    }
}

/// One chunk's reshaded pixels: their lanes and where they are.
pub(super) struct Batch {
    pub(super) lanes: Box<Lanes>,
    pub(super) pending: [Pending; CHUNK],
    pub(super) np: usize,
    /// Whether any of them has a reflection map (and the frame a reflection pass).
    pub(super) any_reflection: bool,
    /// The runs of consecutive pending pixels of one object ([`find_runs`]), found once per
    /// chunk: `runs[..n_runs]`.
    pub(super) runs: [(usize, usize, usize); CHUNK],
    pub(super) n_runs: usize,
}

impl Batch {
    pub(super) fn new() -> Self {
        Batch {
            lanes: Lanes::new(),
            pending: [Pending::default(); CHUNK],
            np: 0,
            any_reflection: false,
            runs: [(0, 0, 0); CHUNK],
            n_runs: 0,
        }
    }
}

impl Batch {
    /// Pass 1 of the chunk of pixels `x0..x0 + n` when every one of them is reshaded with the
    /// environments `tables` (index `object`), as inside an edited object: the lanes are filled
    /// straight from the rows, channel by channel, with the values the per-pixel
    /// classification would give them. Returns false, with the lanes' contents unspecified,
    /// when some pixel is not such a pixel (unedited, without a usable normal, an edge pixel,
    /// a non-finite D0): the chunk then goes pixel by pixel.
    // Lanes are indexed together across arrays: index loops are the form that vectorizes.
    #[allow(clippy::needless_range_loop, clippy::too_many_arguments)]
    #[inline(always)]
    pub(super) fn fill_uniform(
        &mut self,
        row: &RowInputs,
        x0: usize,
        n: usize,
        object: usize,
        tables: &ObjectTables,
        min_normal_length: f32,
        needs_r0: bool,
    ) -> bool {
        let n = n.min(CHUNK);
        let lanes = &mut *self.lanes;
        row.normal.rgb_into(x0, n, &mut lanes.n);
        row.modified.rgb_into(x0, n, &mut lanes.m);
        let mut reshaded = true;
        for k in 0..n {
            let (nx, ny, nz) = (lanes.n[0][k], lanes.n[1][k], lanes.n[2][k]);
            let (mx, my, mz) = (lanes.m[0][k], lanes.m[1][k], lanes.m[2][k]);
            let (n_len2, n_usable) = usable_length_squared(nx, ny, nz);
            let (m_len2, m_usable) = usable_length_squared(mx, my, mz);
            let edited = (nx != mx) | (ny != my) | (nz != mz);
            let n_len = n_len2.sqrt();
            (lanes.n_len[k], lanes.m_len2[k]) = (n_len, m_len2);
            // Where n is usable its length is a number: `>=` is `!(<)`, the edge-pixel test.
            reshaded &= n_usable & m_usable & edited & (n_len >= min_normal_length);
        }
        if !reshaded {
            return false;
        }
        row.diffuse.lanes_into(x0, n, &mut lanes.d0, &mut lanes.rho);
        for c in 0..3 {
            for k in 0..n {
                reshaded &= lanes.d0[c][k].is_finite();
            }
        }
        if !reshaded {
            return false;
        }
        row.ao.lanes_into(x0, &mut lanes.ao[..n]);
        row.alpha.lanes_into(x0, &mut lanes.alpha[..n]);
        row.beauty.rgb_into(x0, n, &mut lanes.beauty);
        for k in 0..n {
            // Through u32, whose conversion vectorizes (a row is far shorter than 2³² pixels).
            lanes.px[k] = (x0 + k) as u32 as f32;
            self.pending[k] = Pending { x: x0 + k, object };
        }
        let has_map = tables.reflection.is_some() && row.reflection.is_some();
        lanes.has_map[..n].fill(has_map);
        match &row.reflection {
            Some(r) if has_map || needs_r0 || tables.specular_curve.is_some() => {
                r.lanes_into(x0, n, &mut lanes.r0, &mut lanes.spec);
                if has_map {
                    row.refl_occ.lanes_into(x0, &mut lanes.refl_occ[..n]);
                }
            }
            None if needs_r0 => lanes.r0.iter_mut().for_each(|c| c[..n].fill(0.0)),
            _ => {}
        }
        self.np = n;
        self.any_reflection = has_map;
        true
    }
}
