#!/usr/bin/env python3
"""Ground-truth harness: reshades the scenes of tests/data/scenes through libshapecomp's C
interface (the Python package of python/, `shapecomp.abi`) and compares four methods with the bumped
render's Combined pass:

(a) nothing    -- the unbumped beauty as rendered;
(b) naive      -- a plain lookup on the edited pixels: rho * D(n~) + S * R(r~), no residual
                  D0 - rho * D(n), no occlusion, no Eq. 5.4 blending. The reflection part
                  comes from the library (shapecomp_recomposite with kD = 0, no occlusion
                  buffers, the `ignore` form and epsilon = 1e-6 rad, so nu = 1 wherever the
                  normal changed:
                  R~ = S * R(r~) up to the library's confidence falloff, which falls back to
                  the rendered reflection far from every direction the object showed); the
                  diffuse part rho * D(n~) is evaluated here from the SH coefficients the
                  library returns (shapecomp_environments_diffuse_sh, order 2, the basis of
                  src/core/diffuse/sh.rs in camera space). Unedited pixels keep the beauty;
(c) thesis     -- Eq. 5.5 as in the thesis: shading passes in total form without colour
                  buffers (lighting fitted on D0 and R0 themselves, albedo included), the
                  beauty display-encoded with gamma 2.2, SHAPECOMP_COMPOSITION_GAMMA, the
                  thesis' diffuse fit (the upper envelope of its QP) and its
                  occlusion handling (polygons with a corner of reflection
                  occlusion below 0.5 dropped, AO in Eq. 5.3, alphaR in Eq. 5.4); its
                  output is decoded with gamma 2.2 before comparison;
(d) ours       -- the library's defaults, given every pass: split light/colour passes, AO
                  and reflection occlusion (which the defaults do not read), coverage,
                  SHAPECOMP_COMPOSITION_LINEAR.

Metrics, on display values (linear RGB clamped to [0, 1] then sRGB-encoded), over the whole
image and over the edited pixels (normal differs between the two renders):

* FLIP: flip_evaluator, LDR, sRGB inputs, 67 pixels per degree (its default);
* PSNR: 10 log10(1 / MSE) over the RGB channels;
* SSIM: on luma Y' = 0.2126 R' + 0.7152 G' + 0.0722 B' of the display values, 11x11
  Gaussian window with sigma 1.5, K1 = 0.01, K2 = 0.03, L = 1, reflect padding; the mean
  of the SSIM map over the image or over the edited pixels.

Asserted (on error only): (d) leaves every unedited pixel bit-identical to the beauty; on the
edited pixels of every scene its FLIP ratio to (a) stays within REGRESSION_MARGIN of the
measured FLIP_RATIO_MEASURED (and the median too), it beats (b) by NAIVE_MARGINS, every
reconstructed id's FLIP and RMSE are at most (a)'s and every other id is left as rendered.

Error attribution (on by default; --no-attribution skips it): for every entry of VARIANTS
(variants of (d) through the C ABI: the defaults, reflection occlusion left out, both occlusion
buffers left out), our output is split into its diffuse change dD = out(no reflection) - I and
its reflection change dR = out - out(no reflection) (the same reconstruction recomposited with a
frame without the reflection passes), and each term is replaced in turn by the bumped render's
own (oracle: D_b - D0, R_b - R0 from its light and colour passes, on the edited pixels); with
both oracle, I + dD_b + dR_b is the floor the passes allow. FLIP on the edited pixels as a
ratio to doing nothing (and absolute), split by region (reflection unoccluded / occluded by the
ReflVis pass, else ReflOcc; edge pixels) and by id. Asserted there: unedited pixels bit-identical in every
variant with and without reflection, I + dD + dR = out, the default variant = (d), turning the
reflection off by absent passes = by kR = 0 plus a R0, and FLIP on the cropped window = FLIP on
the whole image (edited pixels).

Usage: run.py [--scenes DIR] [--out DIR] [--lib PATH] [--report docs/accuracy.md] [--targets BENCHMARKS.md]
              [--attribution-report PATH.md] [--plot PATH.png] [--no-attribution]
"""

import argparse
import ctypes as C
import json
import math
import os
import sys
import time

import numpy as np
import OpenImageIO as oiio

from shapecomp import abi as sc  # the package of python/, installed by tools/harness.sh

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
METHODS = ("nothing", "naive", "thesis", "ours")
PPD = 67.0

# Asserted on the edited pixels of every scene: FLIP(ours) / FLIP(doing nothing) at most
# FLIP_RATIO_LIMITS[scene], each the ratio measured in docs/accuracy.md ("Ground-truth scenes")
# plus REGRESSION_MARGIN, so that a regression of that size fails; and the median of the ratios
# at most the measured median plus the margin. Against the naive lookup, FLIP at most
# NAIVE_MARGINS["flip"] times its and PSNR at least NAIVE_MARGINS["psnr_db"] dB above it.
REGRESSION_MARGIN = 0.05
# Relighting (tests/data/relight, tools/relight_twins.py): FLIP ours / doing nothing on object 1's
# pixels of each twin, as measured; asserted within REGRESSION_MARGIN, and below 1.
RELIGHT_RATIO_MEASURED = {
    "sphere_rough0.3": 0.606,
    "sphere_turn10": 0.237,
    "sphere_turn30": 0.212,
    "suzanne_turn10": 0.381,
    "suzanne_turn30": 0.321,
    "tabletop_turn10": 0.564,
    "tabletop_turn30": 0.604,
}
# The scenes' sun (tools/scenes.py: SUN_ELEV_DEG, SUN_AZ_DEG), world space toward the light. On
# these scenes the diffuse fit of object 1 separates a directional light, asserted within
# SUN_TOLERANCE_DEG of it (the flat disc, whose normals cannot place a terminator, and the metals,
# without diffuse light, keep the SH alone).
SUN_WORLD = (math.cos(math.radians(42.0)) * math.cos(math.radians(235.0)),
             math.cos(math.radians(42.0)) * math.sin(math.radians(235.0)), math.sin(math.radians(42.0)))
SUN_SCENES = ("coated", "glints", "small", "sphere", "suzanne", "textured", "vase")
SUN_TOLERANCE_DEG = 5.0
# Roughness of object 1's material in each scene that has a rough<R> twin (tools/scenes.py).
SCENE_ROUGHNESS = {"sphere": 0.12}
FLIP_RATIO_MEASURED = {
    "coated": 0.552,
    "flat": 0.425,
    "glints": 0.544,
    "mirror": 0.442,
    "roughmetal": 0.306,
    "small": 0.591,
    "sphere": 0.345,
    "suzanne": 0.463,
    "tabletop": 0.395,
    "textured": 0.386,
    "vase": 0.347,
}
FLIP_RATIO_MEDIAN_MEASURED = 0.425
# (The naive lookup is the `ignore` form's reflection with rho * D(n~), colours as rendered. On
# the table-top, whose change is almost all reflection of near geometry and of a lamp's highlight
# on the cylinder's flat cap (which the bump spreads: the cap's glossy light falls 37 %, at
# reflected directions the cap alone never saw), ours is ahead in FLIP, 0.0943 against 0.0974,
# and 1.07 dB behind in PSNR, 27.86 against 28.93 dB: the residual form keeps the highlight the
# map holds blurred where the cap rendered it (the cylinder's MSE 0.00309, against 0.00202 with
# residual_share 0, which costs the mirror torus and the rough metal 0.44 -> 0.51 and
# 0.31 -> 0.47 in FLIP ratio). So PSNR may fall short of the naive lookup's by 0.15 dB, and by
# 1.2 dB on the table-top.)
NAIVE_MARGINS = {"flip": 0.99, "psnr_db": -0.15}
NAIVE_PSNR_MARGIN_DB = {"tabletop": -1.2}
# Per id, on its edited pixels: a reconstructed id's FLIP at most doing nothing's times this, and
# its RMSE of display values at most doing nothing's;
# an id not reconstructed must be left as rendered, bit for bit (FLIP spreads a neighbour's
# error over a few pixels, so its FLIP is not what is compared there).
ID_FLIP_TOLERANCE = 1.0


# ----------------------------------------------------------------------------
# buffers
# ----------------------------------------------------------------------------

def read_exr(path):
    buf = oiio.ImageBuf(path)
    if buf.has_error:
        raise RuntimeError(f"{path}: {buf.geterror()}")
    px = buf.get_pixels(oiio.FLOAT)
    return {n: px[:, :, i] for i, n in enumerate(buf.spec().channelnames)}


def stack(ch, layer, comps):
    return np.ascontiguousarray(np.stack([ch[f"ViewLayer.{layer}.{c}"] for c in comps], -1), dtype=np.float32)


def scalar(ch, layer, comp):
    return np.ascontiguousarray(ch[f"ViewLayer.{layer}.{comp}"][:, :, None], dtype=np.float32)


class Scene:
    def __init__(self, d):
        self.name = os.path.basename(d)
        a, b = read_exr(os.path.join(d, "passes.exr")), read_exr(os.path.join(d, "bumped.exr"))
        rgb = "RGB"
        self.beauty = stack(a, "Combined", "RGBA")
        self.dlight = np.ascontiguousarray(stack(a, "Diffuse Direct", rgb) + stack(a, "Diffuse Indirect", rgb))
        self.dcol = stack(a, "Diffuse Color", rgb)
        self.glight = np.ascontiguousarray(stack(a, "Glossy Direct", rgb) + stack(a, "Glossy Indirect", rgb))
        self.gcol = stack(a, "Glossy Color", rgb)
        self.normal = stack(a, "Normal", "XYZ")
        self.id = scalar(a, "Object Index", "X")
        self.ao = scalar(a, "Ambient Occlusion", "R")
        self.reflocc = scalar(a, "ReflOcc", "X")
        # The lobe-visibility convention of reflection occlusion, where the scene has it.
        self.reflvis = scalar(a, "ReflVis", "X") if "ViewLayer.ReflVis.X" in a else None
        self.alpha = scalar(a, "Alpha", "X")
        self.depth = scalar(a, "Depth", "Z")
        self.modified = stack(b, "Normal", "XYZ")
        self.truth = stack(b, "Combined", rgb)
        self.edited = np.any(self.normal != self.modified, axis=-1)
        # The bumped render's own terms D_b = (DiffDir + DiffInd) * DiffCol and R_b = (GlossDir +
        # GlossInd) * GlossCol: the oracles of the error attribution.
        term = lambda t: (stack(b, f"{t} Direct", rgb) + stack(b, f"{t} Indirect", rgb)) * stack(b, f"{t} Color", rgb)  # noqa
        self.bumped_d, self.bumped_r = term("Diffuse"), term("Glossy")
        with open(os.path.join(d, "camera.json")) as f:
            cam = json.load(f)
        self.cam_json = cam
        self.c2w = np.array(cam["camera_to_world"], dtype=np.float64).reshape(4, 4)

    def camera(self, lib):
        c = lib.camera_default()
        c.projection = sc.PROJECTION_PERSPECTIVE
        c.width, c.height = self.cam_json["width"], self.cam_json["height"]
        c.fov_x_radians = math.radians(self.cam_json["fov_x_deg"])
        for i, v in enumerate(self.cam_json["camera_to_world"]):
            c.camera_to_world[i] = v
        return c

    def frame(self, lib, camera, form="split", occlusion=True, beauty=None, ao=True, reflection_occlusion=True,
              reflection=True):
        """A ShapecompFrame over this scene's arrays (and the arrays it needs kept alive).

        `occlusion=False` leaves out both occlusion buffers; `ao` / `reflection_occlusion` leave
        out one; `reflection=False` leaves out the reflection passes (no reflection term);
        `reflection_occlusion` may also be an array to pass instead of the ReflOcc pass."""
        f = lib.frame_default()
        keep = []

        def put(field, arr):
            keep.append(arr)
            setattr(f, field, sc.image(arr))

        f.normal_space = sc.NORMAL_SPACE_WORLD
        put("beauty", self.beauty if beauty is None else beauty)
        if form == "split":
            f.diffuse_form = f.reflection_form = sc.SHADING_FORM_SPLIT
            put("diffuse", self.dlight)
            put("diffuse_color", self.dcol)
            if reflection:
                put("reflection", self.glight)
                put("reflection_color", self.gcol)
        else:
            f.diffuse_form = f.reflection_form = sc.SHADING_FORM_TOTAL
            put("diffuse", np.ascontiguousarray(self.dlight * self.dcol))
            if reflection:
                put("reflection", np.ascontiguousarray(self.glight * self.gcol))
        put("normal", self.normal)
        put("id", self.id)
        if occlusion and ao:
            put("ao", self.ao)
        if occlusion and reflection_occlusion is not False:
            if reflection_occlusion == "lobe":
                reflection_occlusion = self.reflocc if self.reflvis is None else self.reflvis
            put("reflection_occlusion", self.reflocc if reflection_occlusion is True else reflection_occlusion)
        put("alpha", self.alpha)
        put("depth", self.depth)
        f.camera = C.pointer(camera)
        keep.append(camera)
        return f, keep


# ----------------------------------------------------------------------------
# methods
# ----------------------------------------------------------------------------

SH_K = (0.28209479177387814, 0.4886025119029199, 1.0925484305920792, 0.31539156525252005, 0.5462742152960396)


def sh2_basis(d):
    """Order-2 real SH (src/core/diffuse/sh.rs convention) of unit directions d (..., 3)."""
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    k00, k1, k2n2, k20, k22 = SH_K
    return np.stack([np.full_like(x, k00), k1 * y, k1 * z, k1 * x, k2n2 * x * y, k2n2 * y * z,
                     k20 * (3 * z * z - 1), k2n2 * x * z, k22 * (x * x - y * y)], -1)


def recomposite(lib, envs, frame, modified, params, shape):
    out = np.zeros(shape[:2] + (4,), np.float32)
    rep = lib.recomposite(envs, frame, modified, params, sc.mut_image(out))
    return out, rep


def run_methods(lib, s):
    cam = s.camera(lib)
    mod = sc.image(s.modified)
    results, info = {}, {}
    results["nothing"] = s.beauty[..., :3].copy()

    # (d) ours
    frame, keep = s.frame(lib, cam)
    t0 = time.perf_counter()
    envs = lib.reconstruct(frame, mod)
    t_rec = time.perf_counter() - t0
    params = lib.recomposite_params_default()
    t0 = time.perf_counter()
    ours, rep = recomposite(lib, envs, frame, mod, params, s.beauty.shape)
    info["time_reconstruct_s"], info["time_recomposite_s"] = t_rec, time.perf_counter() - t0
    info["report"] = {k: getattr(rep, k) for k, _ in rep._fields_}
    info["ours_rgba"] = ours
    results["ours"] = ours[..., :3]
    # Each object's directional light: its angle to the scenes' sun (camera space).
    sun_cam = np.linalg.inv(s.c2w[:3, :3]) @ np.array(SUN_WORLD)
    info["lights"] = {}
    for i in range(envs.count()):
        light = envs.directional_light(i)
        if light is not None:
            d = np.array(light[0], np.float64)
            angle = math.degrees(math.acos(np.clip(d @ sun_cam / np.linalg.norm(d), -1, 1)))
            info["lights"][envs.id(i)] = (angle, light[1])

    # (b) naive lookup. Its reflection half comes from a recomposite with kD = 0, whose output
    # I - a D0 + a (R~ - R0) the library floors at 0 (a denoised beauty can lie below its
    # passes); the beauty is lifted by a (D0 + R0) for that call, so that the floor is never
    # reached and the formula stays the formula, and the lift is taken off again.
    lift = (s.alpha * (s.dlight * s.dcol + s.glight * s.gcol)).astype(np.float64)
    lifted = s.beauty.copy()
    lifted[..., :3] = (s.beauty[..., :3] + lift).astype(np.float32)
    frame_b, keep_b = s.frame(lib, cam, occlusion=False, beauty=np.ascontiguousarray(lifted))
    pb = lib.recomposite_params_default()
    pb.k_diffuse = 0.0
    pb.epsilon = 1e-6
    pb.reflection_occlusion = sc.REFLECTION_OCCLUSION_IGNORE
    pb.transport_distance = 0.0
    pb.fresnel = 0
    pb.bump_shadowing = 0
    no_diffuse, _ = recomposite(lib, envs, frame_b, mod, pb, s.beauty.shape)
    no_diffuse = no_diffuse[..., :3].astype(np.float64) - (lifted[..., :3].astype(np.float64) - s.beauty[..., :3])
    rot = s.c2w[:3, :3]
    n_cam = s.modified.reshape(-1, 3).astype(np.float64) @ np.linalg.inv(rot).T
    n_cam /= np.maximum(np.linalg.norm(n_cam, axis=1, keepdims=True), 1e-12)
    basis = sh2_basis(n_cam).reshape(s.beauty.shape[:2] + (9,))
    naive = s.beauty[..., :3].astype(np.float64).copy()
    ids = s.id[..., 0]
    reconstructed = []
    for i in range(envs.count()):
        oid = envs.id(i)
        coeffs = np.array(envs.diffuse_sh(i), np.float64)  # (9, 3)
        if coeffs.shape[0] != 9:
            raise RuntimeError(f"expected order-2 SH, got {coeffs.shape[0]} coefficients")
        m = (ids == oid) & s.edited
        d_new = np.maximum(basis[m] @ coeffs, 0.0)
        naive[m] = no_diffuse[m] + s.alpha[m] * s.dcol[m] * d_new
        reconstructed.append(oid)
    results["naive"] = naive.astype(np.float32)
    info["ids"] = reconstructed
    info["envs"] = envs  # the defaults' reconstruction, reused by the attribution (closed by the caller)

    # (c) the thesis' form
    gamma = 2.2
    enc = s.beauty.copy()
    enc[..., :3] = np.power(np.maximum(enc[..., :3], 0.0), 1.0 / gamma)
    frame_c, keep_c = s.frame(lib, cam, form="total", beauty=np.ascontiguousarray(enc))
    # ... and its occlusion handling: occluded polygons dropped, AO in Eq. 5.3, alphaR in Eq. 5.4.
    opts_c = lib.reconstruct_options_default()
    opts_c.min_reflection_visibility = 0.5
    opts_c.diffuse_fit = sc.DIFFUSE_FIT_UPPER_ENVELOPE
    opts_c.beauty_balance = 0
    with lib.reconstruct(frame_c, mod, opts_c) as envs_c:
        pc = lib.recomposite_params_default()
        pc.composition = sc.COMPOSITION_GAMMA
        pc.gamma = gamma
        pc.reflection_occlusion = sc.REFLECTION_OCCLUSION_BLEND
        pc.diffuse_occlusion = sc.DIFFUSE_OCCLUSION_AMBIENT
        pc.transport_distance = 0.0
        pc.fresnel = 0
        pc.bump_shadowing = 0
        thesis, _ = recomposite(lib, envs_c, frame_c, mod, pc, s.beauty.shape)
    results["thesis"] = np.power(np.maximum(thesis[..., :3], 0.0), gamma)
    del keep, keep_b, keep_c
    return results, info


# ----------------------------------------------------------------------------
# metrics
# ----------------------------------------------------------------------------

def rotation_quaternion(m):
    """The unit quaternion (x, y, z, w) of the rotation matrix m (3x3)."""
    w = math.sqrt(max(0.0, 1.0 + m[0, 0] + m[1, 1] + m[2, 2])) / 2
    x = math.copysign(math.sqrt(max(0.0, 1.0 + m[0, 0] - m[1, 1] - m[2, 2])) / 2, m[2, 1] - m[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1.0 - m[0, 0] + m[1, 1] - m[2, 2])) / 2, m[0, 2] - m[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1.0 - m[0, 0] - m[1, 1] + m[2, 2])) / 2, m[1, 0] - m[0, 1])
    return [x, y, z, w]


def lobe_variance(roughness):
    """Variance (rad^2) of the reflected direction of a GGX lobe of Principled roughness r
    (alpha = r^2): about 2 alpha^2 for small alpha."""
    return 2.0 * roughness ** 4


def relight_twin(lib, scenes_dir, path):
    """Relights the scene of a twin (tools/relight_twins.py) as the twin's change asks -- the
    lighting turned by D degrees about world +z (in camera space: C^T Rz C), or the lobe
    widened from the scene's roughness to the twin's -- through shapecomp_relight, object 1
    reconstructed alone, the frame's own normals; returns (name, pixels, FLIP nothing, FLIP ours)."""
    name = os.path.basename(path)[:-4]
    scene, variant = name.split("_", 1)
    s = Scene(os.path.join(scenes_dir, scene))
    ch = read_exr(path)
    truth = np.stack([ch[c] for c in "RGB"], -1)
    cam = s.camera(lib)
    frame, keep = s.frame(lib, cam)
    opts = lib.reconstruct_options_default()
    ids = (C.c_float * 1)(1.0)
    opts.id_selection, opts.ids, opts.id_count = sc.IDS_LIST, ids, 1
    edit = lib.lighting_edit_default()
    if variant.startswith("turn"):
        t = math.radians(float(variant[4:]))
        rz = np.array([[math.cos(t), -math.sin(t), 0.0], [math.sin(t), math.cos(t), 0.0], [0.0, 0.0, 1.0]])
        for i, v in enumerate(rotation_quaternion(s.c2w[:3, :3].T @ rz @ s.c2w[:3, :3])):
            edit.rotation[i] = v
    elif variant.startswith("rough"):
        edit.rougher = lobe_variance(float(variant[5:])) - lobe_variance(SCENE_ROUGHNESS[scene])
    else:
        raise ValueError(f"{path}: unknown twin {variant}")
    out = np.zeros(s.beauty.shape, np.float32)
    with lib.reconstruct(frame, None, opts) as envs:
        lib.relight(envs, frame, None, lib.recomposite_params_default(), edit, sc.mut_image(out))
    del keep
    m = (s.id[..., 0] == 1) & (s.alpha[..., 0] > 0.999)
    f_nothing = flip_map(s.beauty[..., :3], truth)[0][m].mean()
    f_ours = flip_map(out[..., :3], truth)[0][m].mean()
    return name, int(m.sum()), float(f_nothing), float(f_ours), out


def display(x):
    x = np.clip(x.astype(np.float64), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def gaussian_filter(img, sigma=1.5, radius=5):
    t = np.arange(-radius, radius + 1)
    w = np.exp(-0.5 * (t / sigma) ** 2)
    w /= w.sum()
    p = np.pad(img, radius, mode="reflect")
    h, wd = img.shape
    tmp = sum(w[k] * p[:, k:k + wd] for k in range(2 * radius + 1))
    return sum(w[k] * tmp[k:k + h, :] for k in range(2 * radius + 1))


def ssim_map(a, b):
    c1, c2 = 0.01 ** 2, 0.03 ** 2
    ma, mb = gaussian_filter(a), gaussian_filter(b)
    saa = gaussian_filter(a * a) - ma * ma
    sbb = gaussian_filter(b * b) - mb * mb
    sab = gaussian_filter(a * b) - ma * mb
    return ((2 * ma * mb + c1) * (2 * sab + c2)) / ((ma * ma + mb * mb + c1) * (saa + sbb + c2))


def luma(x):
    return x @ np.array([0.2126, 0.7152, 0.0722])


def psnr(a, b, mask=None):
    d = (a - b) ** 2
    mse = d[mask].mean() if mask is not None else d.mean()
    return 10 * math.log10(1.0 / max(mse, 1e-12))


def flip_map(test, truth, display_values=False):
    """FLIP (LDR, sRGB inputs, PPD pixels per degree) of linear `test` against linear `truth`
    (or of display values when `display_values`): (per-pixel map (h, w), mean)."""
    import flip_evaluator as flip
    t, r = (test, truth) if display_values else (display(test), display(truth))
    errmap, mean, _ = flip.evaluate(np.ascontiguousarray(r.astype(np.float32)),
                                    np.ascontiguousarray(t.astype(np.float32)), "LDR",
                                    inputsRGB=True, applyMagma=False, computeMeanError=True,
                                    parameters={"ppd": PPD})
    errmap = np.asarray(errmap)
    if errmap.ndim == 3:
        errmap = errmap[..., 0]
    return errmap, float(mean)


def metrics(test, truth, edited):
    t, r = display(test), display(truth)
    errmap, mean = flip_map(t, r, display_values=True)
    smap = ssim_map(luma(t), luma(r))
    return {"flip": mean, "flip_e": float(errmap[edited].mean()), "flip_map": errmap,
            "psnr": psnr(t, r), "psnr_e": psnr(t, r, edited),
            "ssim": float(smap.mean()), "ssim_e": float(smap[edited].mean())}


# ----------------------------------------------------------------------------
# error attribution
# ----------------------------------------------------------------------------

# Variants of (d), each computed through the C ABI with one reconstruction per distinct frame:
# (name, frame options, params tweak). Frame options are keywords of Scene.frame, used for the
# reconstruction and the recompositing alike; the params tweak sets fields of
# ShapecompRecompositeParams after the defaults. The first entry is the default ("ours").
# (name, frame options, reconstruction options, recomposite parameters); the first is the defaults.
# The thesis' reconstruction: occluded polygons dropped, the diffuse environment an upper envelope.
THESIS_FIT = {"min_reflection_visibility": 0.5, "diffuse_fit": sc.DIFFUSE_FIT_UPPER_ENVELOPE, "beauty_balance": 0}
VARIANTS = (
    ("ours", {}, {}, {}),
    # The thesis' occlusion handling: polygons with an occluded corner dropped, Eq. 5.3 with AO,
    # Eq. 5.4 with the reflection occlusion.
    ("thesis_occl", {}, THESIS_FIT,
     {"reflection_occlusion": sc.REFLECTION_OCCLUSION_BLEND, "diffuse_occlusion": sc.DIFFUSE_OCCLUSION_AMBIENT,
      "transport_distance": 0.0, "fresnel": 0, "bump_shadowing": 0}),
    # Reflection occlusion left out (the CLI's --map reflection_occlusion=none), the thesis' forms.
    ("occl_off", {"reflection_occlusion": False}, {"diffuse_fit": sc.DIFFUSE_FIT_UPPER_ENVELOPE, "beauty_balance": 0},
     {"reflection_occlusion": sc.REFLECTION_OCCLUSION_BLEND, "diffuse_occlusion": sc.DIFFUSE_OCCLUSION_AMBIENT,
      "transport_distance": 0.0, "fresnel": 0, "bump_shadowing": 0}),
    # One choice of the defaults changed at a time.
    ("no_transport", {}, {}, {"transport_distance": 0.0}),
    # The specular and diffuse colours kept as rendered (the thesis) instead of following the
    # fitted Fresnel curves.
    ("no_fresnel", {}, {}, {"fresnel": 0}),
    # An edited normal's diffuse light taken whole (the thesis), not only from above the
    # rendered surface's tangent plane.
    ("no_bump_shadowing", {}, {}, {"bump_shadowing": 0}),
    # Reflection maps for objects of 1,024 pixels or more (256 by default).
    ("maps_from_1024px", {}, {"min_reflection_pixels": 1024}, {}),
    # The diffuse light fitted by the SH alone (the thesis), without a directional light beside it.
    ("no_directional_light", {}, {"directional_light": sc.DIRECTIONAL_LIGHT_NONE}, {}),
    # Each object's reflection map from its own pixels only (the thesis), the directions it did
    # not see left to hole filling instead of taken from the other reconstructed objects'.
    ("no_shared_reflection", {}, {"shared_reflection": sc.SHARED_REFLECTION_NONE}, {}),
    ("diffuse_envelope", {}, {"diffuse_fit": sc.DIFFUSE_FIT_UPPER_ENVELOPE}, {}),
    ("no_balance", {}, {"beauty_balance": 0}, {}),
    ("refl_residual", {}, {}, {"reflection_occlusion": sc.REFLECTION_OCCLUSION_RESIDUAL}),
    ("refl_blend", {}, {}, {"reflection_occlusion": sc.REFLECTION_OCCLUSION_BLEND}),
    ("refl_ignore", {}, {}, {"reflection_occlusion": sc.REFLECTION_OCCLUSION_IGNORE}),
    ("refl_drop", {}, {"min_reflection_visibility": 0.5}, {}),
    ("diffuse_ao", {}, {}, {"diffuse_occlusion": sc.DIFFUSE_OCCLUSION_AMBIENT}),
    # The share kappa of R0 - S R(r) the residual form keeps (1 by default; 0 = the plain lookup).
    ("kappa_0.75", {}, {}, {"residual_share": 0.75}),
    ("kappa_0.5", {}, {}, {"residual_share": 0.5}),
    ("kappa_0.25", {}, {}, {"residual_share": 0.25}),
    ("kappa_0", {}, {}, {"residual_share": 0.0}),
    # The thesis' occlusion handling with the lobe-visibility convention of reflection occlusion
    # (ReflVis, where the scene has it) instead of AO about r.
    ("thesis_lobe", {"reflection_occlusion": "lobe"}, THESIS_FIT,
     {"reflection_occlusion": sc.REFLECTION_OCCLUSION_BLEND, "diffuse_occlusion": sc.DIFFUSE_OCCLUSION_AMBIENT,
      "transport_distance": 0.0, "fresnel": 0, "bump_shadowing": 0}),
    ("refl_blend_lobe", {"reflection_occlusion": "lobe"}, {}, {"reflection_occlusion": sc.REFLECTION_OCCLUSION_BLEND}),
    # The residual's change weighted by the reflection occlusion, in either convention.
    ("res_visible_lobe", {"reflection_occlusion": "lobe"}, {},
     {"reflection_occlusion": sc.REFLECTION_OCCLUSION_RESIDUAL_VISIBLE}),
    ("res_visible_ao", {}, {}, {"reflection_occlusion": sc.REFLECTION_OCCLUSION_RESIDUAL_VISIBLE}),
)
# Variants drawn by --plot next to the default's four bars.
PLOT_VARIANTS = ("thesis_occl", "occl_off")
# Regions of the edited pixels: edge = stored (sample-averaged) normal shorter than EDGE_NORMAL or
# coverage below EDGE_ALPHA; the other pixels split at REFLOCC_SPLIT by the lobe visibility
# (ReflVis) where the scene has it, else by the ReflOcc pass (AO about r, which reads ~0.75 on an
# unoccluded sphere's top).
EDGE_NORMAL, EDGE_ALPHA, REFLOCC_SPLIT = 0.9, 0.999, 0.9
REGIONS = ("edited", "unoccluded", "occluded", "edge")
# Ids with a smaller share of the edited pixels (silhouette neighbours) are pooled as "other ids";
# regions with a smaller share are left out of the "worse than doing nothing" list.
MIN_ID_SHARE, MIN_WORSE_SHARE = 0.01, 0.02
# FLIP of the attribution runs on the edited pixels' bounding box grown by this margin: FLIP's
# filters reach about 0.14 * PPD pixels (spatial filter 3 sqrt(0.04 / (2 pi^2)) PPD, feature
# filter 3 * 0.041 PPD), so with twice that the cropped maps equal the full-image ones on the
# edited pixels (checked on every scene against (d)'s full map).
CROP_MARGIN = int(math.ceil(0.3 * PPD))


def tweaked(p, tweak):
    fields = {f for f, _ in p._fields_}
    for k, v in tweak.items():
        if k not in fields:  # ctypes would silently add a Python attribute
            raise KeyError(f"{type(p).__name__} has no field {k!r} (the package's header is older than the library's: reinstall python/)")
        setattr(p, k, v)
    return p


def variant_params(lib, tweak):
    return tweaked(lib.recomposite_params_default(), tweak)


def frame_key(opts):
    return tuple(sorted((k, id(v) if isinstance(v, np.ndarray) else v) for k, v in opts.items()))


def fmt_id(v):
    return str(int(v)) if float(v).is_integer() else f"{v:g}"


def regions(s):
    """Ordered {label: mask within the edited pixels}: REGIONS, then one per id (ids under
    MIN_ID_SHARE of the edited pixels pooled as "other ids")."""
    e = s.edited
    edge = e & ((np.linalg.norm(s.normal, axis=-1) < EDGE_NORMAL) | (s.alpha[..., 0] < EDGE_ALPHA))
    inner = e & ~edge
    occ = (s.reflocc if s.reflvis is None else s.reflvis)[..., 0]
    out = {"edited": e, "unoccluded": inner & (occ >= REFLOCC_SPLIT), "occluded": inner & (occ < REFLOCC_SPLIT),
           "edge": edge}
    ids = s.id[..., 0]
    values, counts = np.unique(ids[e], return_counts=True)
    small = np.zeros_like(e)
    for i, c in zip(values, counts):
        if c >= MIN_ID_SHARE * e.sum():
            out[f"id {fmt_id(i)}"] = e & (ids == i)
        else:
            small |= e & (ids == i)
    if small.any():
        out["other ids"] = small
    return out


def edited_window(s):
    ys, xs = np.nonzero(s.edited)
    h, w = s.edited.shape
    return (slice(max(int(ys.min()) - CROP_MARGIN, 0), min(int(ys.max()) + CROP_MARGIN + 1, h)),
            slice(max(int(xs.min()) - CROP_MARGIN, 0), min(int(xs.max()) + CROP_MARGIN + 1, w)))


def attribute(lib, s, cam, mod, envs, ours_rgba, flip_maps, failures):
    """Error attribution of one scene: for every variant, its output, and its output with the
    diffuse change (oracle D) or the reflection change (oracle R) replaced by the bumped render's
    own; plus both terms oracle. `envs`, `ours_rgba` and `flip_maps` ("nothing", "ours") are
    run_methods' and metrics'. Returns {"regions": {label: share of edited}, "rows": [(label,
    {region: (ratio to nothing, mean FLIP) or None})]}, or None without edited pixels."""
    if not s.edited.any():
        return None
    t0 = time.perf_counter()
    win = edited_window(s)
    truth = s.truth[win]
    fmap = lambda img: flip_map(img[win], truth)[0]  # noqa: E731
    shape = s.beauty.shape
    beauty = s.beauty[..., :3].astype(np.float64)
    e = s.edited[..., None]
    d_oracle = np.where(e, s.bumped_d.astype(np.float64) - s.dlight.astype(np.float64) * s.dcol, 0.0)
    r_oracle = np.where(e, s.bumped_r.astype(np.float64) - s.glight.astype(np.float64) * s.gcol, 0.0)
    unedited = ~s.edited
    same = lambda a, b: np.array_equal(a.view(np.uint32), b.view(np.uint32))  # noqa: E731
    cache, owned = {frame_key({}): envs}, []
    maps = [("nothing", flip_maps["nothing"][win])]
    n_rec = 0
    try:
        for name, fopts, ropts, tweak in VARIANTS:
            frame, keep = s.frame(lib, cam, **fopts)
            key = frame_key(fopts) + tuple(sorted(ropts.items()))
            if key not in cache:
                options = tweaked(lib.reconstruct_options_default(), ropts)
                cache[key] = lib.reconstruct(frame, mod, options)
                owned.append(cache[key])
                n_rec += 1
            params = variant_params(lib, tweak)
            full, _ = recomposite(lib, cache[key], frame, mod, params, shape)
            # The reflection term off, the reconstruction unchanged: the same handle and
            # parameters (kR too) with a frame without the reflection passes (R~ = R0).
            frame_nr, keep_nr = s.frame(lib, cam, reflection=False, **fopts)
            no_r, _ = recomposite(lib, cache[key], frame_nr, mod, params, shape)
            d_ours = no_r[..., :3].astype(np.float64) - beauty
            r_ours = full[..., :3].astype(np.float64) - no_r[..., :3]
            for what, img in (("output", full), ("output without reflection", no_r)):
                if not same(img[unedited], s.beauty[unedited]):
                    failures.append(f"{s.name}/{name}: {what}: unedited pixels differ from the beauty")
            err = np.abs(beauty + d_ours + r_ours - full[..., :3]).max()
            if not err <= 1e-6 * max(1.0, float(np.abs(full[..., :3]).max())):
                failures.append(f"{s.name}/{name}: I + dD + dR differs from the output by {err:g}")
            if not fopts and not ropts and not tweak:
                # The default variant is run_methods' (d), and the reflection term off agrees with
                # a second way to turn it off, whatever the reflection occlusion mode: kR = 0 on the
                # full frame gives I + a (D~ - D0 - R0) on the edited pixels of reconstructed ids,
                # floored at min(I, 0) as every reshaded output (a denoised beauty can lie below
                # a R0; where the output without reflection is itself floored, the two differ).
                if not same(full, ours_rgba):
                    failures.append(f"{s.name}/{name}: differs from (d) ours")
                p0 = variant_params(lib, dict(tweak, k_reflection=0.0))
                out0, _ = recomposite(lib, cache[key], frame, mod, p0, shape)
                r0 = s.alpha.astype(np.float64) * s.glight * s.gcol
                rec = [cache[key].id(i) for i in range(cache[key].count())]
                floor = np.minimum(s.beauty[..., :3], 0.0).astype(np.float64)
                m = s.edited & np.isin(s.id[..., 0], np.array(rec, np.float32)) & (no_r[..., :3] > floor).all(-1)
                got = out0[..., :3][m].astype(np.float64)
                want = np.maximum(no_r[..., :3].astype(np.float64) - r0, floor)[m]
                err = float(np.abs(got - want).max())
                scale = max(1.0, float(np.abs(want).max()), float(np.abs(r0).max()))
                if not err <= 1e-5 * scale:
                    failures.append(f"{s.name}/{name}: reflection off by absent passes and by kR = 0 differ by {err:g}")
                full_map = fmap(full[..., :3])
                ref = flip_maps["ours"][win]
                diff = float(np.abs(full_map - ref)[s.edited[win]].max())
                if not diff <= 1e-6:
                    failures.append(f"{s.name}: FLIP on the cropped window differs from the full image's by {diff:g} "
                                    f"on edited pixels (CROP_MARGIN {CROP_MARGIN})")
            else:
                full_map = fmap(full[..., :3])
            maps.append((name, full_map))
            maps.append((f"{name} + oracle D", fmap(beauty + d_oracle + r_ours)))
            maps.append((f"{name} + oracle R", fmap(beauty + d_ours + r_oracle)))
            del keep, keep_nr
        maps.append(("both oracle", fmap(beauty + d_oracle + r_oracle)))
    finally:
        for h in owned:
            h.close()
    regs = {r: mask[win] for r, mask in regions(s).items()}
    n_e = int(s.edited.sum())
    nothing = maps[0][1]
    rows = []
    for label, m in maps:
        cells = {}
        for r, mask in regs.items():
            if not mask.any():
                cells[r] = None
                continue
            a, b = float(m[mask].mean()), float(nothing[mask].mean())
            cells[r] = (a / b if b > 0 else float("nan"), a)
        rows.append((label, cells))
    return {"regions": {r: int(mask.sum()) / n_e for r, mask in regs.items()}, "rows": rows,
            "time_s": time.perf_counter() - t0, "reconstructions": n_rec}


def fmt_ratio(x):
    return "–" if x is None or not math.isfinite(x) else f"{x:.2f}"


def attribution_table(name, att):
    cols = list(att["regions"])
    lines = [f"#### {name}: error attribution", "",
             "| " + " | ".join(["row"] + cols) + " |", "| --- |" + " ---: |" * len(cols)]
    shares = att["rows"][0][1]
    lines.append("| nothing: FLIP, share | " + " | ".join(
        "–" if shares[c] is None else f"{shares[c][1]:.3f}, {att['regions'][c] * 100:.0f}%" for c in cols) + " |")
    for label, cells in att["rows"][1:]:
        lines.append(f"| {label} | " + " | ".join(
            "–" if cells[c] is None else f"{fmt_ratio(cells[c][0])} ({cells[c][1]:.3f})" for c in cols) + " |")
    lines.append("")
    return lines


def attribution_summary(atts, rows=None, region_rows=None):
    """The summary tables of the attribution: per scene (the rows labelled `rows`, all when
    None) and the median by region (the rows `region_rows`, all when None)."""
    names = list(atts)
    all_labels = [label for label, _ in next(iter(atts.values()))["rows"][1:]]
    index = {label: i for i, label in enumerate(all_labels)}
    labels = all_labels if rows is None else [r for r in rows if r in index]
    lines = ["#### Error attribution: summary (FLIP ratio to doing nothing on the edited pixels)", "",
             "| row | " + " | ".join(names) + " | median |", "| --- |" + " ---: |" * (len(names) + 1)]
    for label in labels:
        i = index[label]
        vals = [atts[n]["rows"][i + 1][1]["edited"] for n in names]
        vals = [v[0] if v else None for v in vals]
        fin = [v for v in vals if v is not None and math.isfinite(v)]
        lines.append(f"| {label} | " + " | ".join(fmt_ratio(v) for v in vals)
                     + f" | {fmt_ratio(float(np.median(fin)) if fin else None)} |")
    lines += ["", "Median over the scenes by region (scenes where the region is empty left out; share = median "
              "share of the edited pixels):", "",
              "| row | " + " | ".join(REGIONS) + " |", "| --- |" + " ---: |" * len(REGIONS)]
    med = lambda xs: float(np.median(xs)) if xs else None  # noqa: E731
    lines.append("| share | " + " | ".join(
        f"{med([atts[n]['regions'][r] for n in names]) * 100:.0f}%" for r in REGIONS) + " |")
    for label in all_labels if region_rows is None else [r for r in region_rows if r in index]:
        i = index[label]
        cells = []
        for r in REGIONS:
            v = [atts[n]["rows"][i + 1][1][r] for n in names]
            cells.append(fmt_ratio(med([x[0] for x in v if x is not None and math.isfinite(x[0])])))
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines.append("")
    return lines


def worse_than_nothing(atts):
    """{(scene, variant): [(region, ratio)]} wherever a variant's own output (not its oracle
    rows) has a higher FLIP than doing nothing over a region of at least MIN_WORSE_SHARE."""
    out = {}
    names = {v[0] for v in VARIANTS}
    for n, a in atts.items():
        for label, cells in a["rows"]:
            if label not in names:
                continue
            for r, c in cells.items():
                if c is not None and math.isfinite(c[0]) and c[0] > 1.0 and a["regions"][r] >= MIN_WORSE_SHARE:
                    out.setdefault((n, label), []).append((r, c[0]))
    return out


ID_TABLE_HEAD = ["Per id, on its edited pixels: FLIP (d)/(a) and RMSE of display values. An id whose only edits "
                 "spill over from a neighbour's silhouette is not reconstructed (left as rendered, checked bit for "
                 "bit; its FLIP still carries the neighbour's error, which FLIP spreads over a few pixels).", "",
                 "| scene | id | reconstructed | edited px | FLIP (d)/(a) | RMSE (d) | RMSE (a) |",
                 "| --- | ---: | --- | ---: | ---: | ---: | ---: |"]


def key_rows():
    """The rows of the attribution docs/accuracy.md shows: the defaults with each oracle, every
    variant's own output, both oracle."""
    base = VARIANTS[0][0]
    return [base, f"{base} + oracle D", f"{base} + oracle R"] + [v[0] for v in VARIANTS[1:]] + ["both oracle"]


def key_region_rows():
    base = VARIANTS[0][0]
    return [base, f"{base} + oracle D", f"{base} + oracle R"] + list(PLOT_VARIANTS) + ["both oracle"]


def write_attribution_report(path, atts, version, wall, id_lines=()):
    body = ["# Error attribution on the ground-truth scenes", "",
            f"Written by `tests/harness/run.py --attribution-report` (shapecomp {version}; whole harness run "
            f"{wall:.1f} s). Each term of our output — the diffuse change dD = out(no reflection) - I and the "
            "reflection change dR = out - out(no reflection), the reflection term turned off by recompositing the "
            "same reconstruction with a frame without the reflection passes — is replaced by the bumped render's "
            "own (oracle D: D_b - D0 with D = (DiffDir + DiffInd) * DiffCol; oracle R: R_b - R0 with "
            "R = (GlossDir + GlossInd) * GlossCol; on the edited pixels only) and FLIP (LDR, sRGB display values, "
            f"{PPD:g} pixels per degree) "
            "measured again (on the edited pixels' bounding box). Cells: mean FLIP over the region divided by doing "
            "nothing's (absolute mean FLIP in "
            "parentheses). Regions of the edited pixels: edge = stored normal length < "
            f"{EDGE_NORMAL} or Alpha < {EDGE_ALPHA}; unoccluded / occluded = the rest with ReflVis (else ReflOcc) >= / < "
            f"{REFLOCC_SPLIT}; per Object Index. The gap between a variant and its oracle row is what that term "
            "can still gain; \"both oracle\" (I + dD_b + dR_b) is the floor the passes allow against the beauty. "
            "Variants: " + "; ".join(f"`{n}` frame {fo or 'defaults'} reconstruction {ro or 'defaults'} "
                                     f"params {tw or 'defaults'}" for n, fo, ro, tw in VARIANTS) + ".", ""]
    body += attribution_summary(atts)
    if id_lines:
        body += ID_TABLE_HEAD + list(id_lines) + [""]
    for n, a in atts.items():
        body += attribution_table(n, a)
    with open(path, "w") as f:
        f.write("\n".join(body).rstrip("\n") + "\n")


def plot_attribution(path, atts):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    base = VARIANTS[0][0]
    series = [(base, base), (f"{base} + oracle D", "oracle D + our R"), (f"{base} + oracle R", "our D + oracle R"),
              ("both oracle", "both oracle")] + [(v, v) for v in PLOT_VARIANTS]
    names = list(atts)
    fig, ax = plt.subplots(figsize=(max(6.0, 1.1 * len(names) + 2), 4.0))
    width = 0.8 / len(series)
    x = np.arange(len(names))
    for k, (label, legend) in enumerate(series):
        vals = []
        for n in names:
            c = dict(atts[n]["rows"]).get(label, {}).get("edited")
            vals.append(c[0] if c else np.nan)
        ax.bar(x + (k - (len(series) - 1) / 2) * width, vals, width, label=legend)
    ax.axhline(1.0, color="k", lw=0.8, ls="--")
    ax.set_xticks(x)
    ax.set_xticklabels(names, rotation=30 if len(names) > 6 else 0)
    ax.set_ylabel("FLIP edited / FLIP doing nothing")
    ax.set_title("Error attribution (lower is better; 1 = doing nothing)")
    ax.legend(fontsize=8, ncol=len(series))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ----------------------------------------------------------------------------
# outputs
# ----------------------------------------------------------------------------

def write_png(path, linear):
    px = np.round(display(linear) * 255).astype(np.uint8)
    out = oiio.ImageOutput.create(path)
    out.open(path, oiio.ImageSpec(px.shape[1], px.shape[0], 3, oiio.UINT8))
    out.write_image(np.ascontiguousarray(px))
    out.close()


def write_exr(path, rgba):
    spec = oiio.ImageSpec(rgba.shape[1], rgba.shape[0], rgba.shape[2], oiio.FLOAT)
    spec.attribute("compression", "zip")
    out = oiio.ImageOutput.create(path)
    out.open(path, spec)
    out.write_image(np.ascontiguousarray(rgba))
    out.close()


def table(name, res, s, info):
    lines = [f"### {name}", "",
             f"{s.beauty.shape[1]}x{s.beauty.shape[0]}, {int(s.edited.sum())} edited pixels, reconstructed ids "
             f"{', '.join(str(int(i)) for i in info['ids'])}; reconstruct {info['time_reconstruct_s'] * 1e3:.0f} ms, "
             f"recomposite {info['time_recomposite_s'] * 1e3:.1f} ms.", "",
             "| method | FLIP all | FLIP edited | PSNR all (dB) | PSNR edited (dB) | SSIM all | SSIM edited |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    labels = {"nothing": "(a) nothing", "naive": "(b) naive lookup", "thesis": "(c) thesis (gamma, no albedo)",
              "ours": "(d) ours (default)"}
    for m in METHODS:
        r = res[m]
        lines.append(f"| {labels[m]} | {r['flip']:.4f} | {r['flip_e']:.4f} | {r['psnr']:.2f} | {r['psnr_e']:.2f} "
                     f"| {r['ssim']:.4f} | {r['ssim_e']:.4f} |")
    lines.append("")
    return lines


def write_report(path, rows, atts, plot, attribution_report, version, wall, relight_rows=()):
    head = "## Ground-truth scenes"
    body = [head, "",
            "The scenes of tests/data/scenes (tools/scenes.py: Cycles renders at 384x288 and twins with a 3D bump), "
            "reshaded through the C ABI by tests/harness/run.py and compared with the bumped render's "
            "Combined pass. Display values (clamp to [0, 1], sRGB); FLIP LDR at 67 pixels per degree; PSNR "
            "over RGB. \"edited\" = pixels whose normal differs between the two renders. Methods: (a) the "
            "unbumped beauty (doing nothing); (b) naive lookup rho*D(n~) + S*R(r~) on the edited pixels (no "
            "residual, no occlusion, no Eq. 5.4 blending); (c) the thesis (Eq. 5.5 on total passes without colour "
            "buffers, gamma 2.2, its occlusion handling); (d) the library's defaults.", "",
            f"Machine: 2 cores (shared), shapecomp {version}, release build. Command: `bash tools/harness.sh "
            f"--report docs/accuracy.md --targets BENCHMARKS.md --attribution-report docs/attribution.md --plot docs/attribution.png`; whole "
            f"run {wall:.1f} s after the build. "
            f"Asserted: on every scene FLIP(d)/FLIP(a) on the edited pixels within {REGRESSION_MARGIN} of the "
            "ratio below (and the median), (d) beats (b), every reconstructed id's FLIP and RMSE at most (a)'s, every other "
            "id and every unedited pixel bit-identical to the beauty.", "",
            "| scene | edited px | FLIP (a) | FLIP (b) | FLIP (c) | FLIP (d) | (c)/(a) | **(d)/(a)** | PSNR (a) | "
            "PSNR (d) |",
            "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    body += rows
    ratios = [float(r.split("|")[8].strip().strip("*")) for r in rows]
    thesis = [float(r.split("|")[7].strip()) for r in rows]
    body += [f"| median | | | | | | {np.median(thesis):.3f} | **{np.median(ratios):.3f}** | | |", ""]
    rel = lambda p: os.path.relpath(p, os.path.dirname(os.path.abspath(path)))  # noqa: E731
    if atts:
        body += attribution_summary(atts, key_rows(), key_region_rows())
        if attribution_report:
            body += [f"Every variant with each oracle, the regions of every scene and the per-id table (every "
                     f"reconstructed id at most doing nothing's FLIP and RMSE, asserted): "
                     f"[{rel(attribution_report)}]({rel(attribution_report)}).", ""]
    if plot:
        body += [f"![error attribution]({rel(plot)})", ""]
    if relight_rows:
        body += ["### Relighting", "",
                 "Twins of the scenes under edited lighting (tests/data/relight, tools/relight_twins.py: the whole "
                 "distant lighting turned by D degrees about the world's up axis, or object 1's roughness raised), "
                 "object 1 relit through `shapecomp_relight` (its environments reconstructed from the scene's own "
                 "passes, the lighting turned in camera space, or the maps blurred by the lobe variance "
                 "2*(r'^4 - r^4) of the two roughnesses), compared with the twin's Combined on object 1's pixels. "
                 f"Asserted: each ratio below 1 and within {REGRESSION_MARGIN} of the figure here. The ground and "
                 "the shadows do not turn: only the object's own shading and highlights are relit.", "",
                 "| twin | px | FLIP nothing | FLIP relit | **relit / nothing** |", "| --- | ---: | ---: | ---: | ---: |"]
        body += list(relight_rows) + [""]
    text = open(path).read() if os.path.exists(path) else ""
    start = text.find("\n" + head + "\n")
    if start < 0:
        text = text.rstrip("\n") + "\n\n" + "\n".join(body)
    else:
        end = text.find("\n## ", start + 1)
        rest = text[end:] if end >= 0 else "\n"
        text = text[:start + 1] + "\n".join(body).rstrip("\n") + "\n" + rest
    with open(path, "w") as f:
        f.write(text.rstrip("\n") + "\n")


# The targets table's rows that the harness measures: (first cell, target on the ratios).
MEDIAN_TARGET, SCENE_TARGET = 0.40, 0.75
TARGET_ROWS = (
    (f"ground truth: FLIP ours / doing nothing ≤ {MEDIAN_TARGET:.2f} median (edited pixels)",
     lambda r: (f"{np.median(list(r.values())):.3f}", np.median(list(r.values())) <= MEDIAN_TARGET)),
    (f"ground truth: ≤ {SCENE_TARGET:.2f} on every scene",
     lambda r: (f"{min(r.values()):.3f}–{max(r.values()):.3f}", max(r.values()) <= SCENE_TARGET)),
)


def write_targets(path, ratios):
    """Rewrites the rows of TARGET_ROWS in the targets table of `path` (a row is found by its first
    cell) from the scenes' FLIP ratios {scene: (d)/(a)}; the other rows stay as they are."""
    lines = open(path).read().split("\n")
    for label, measure in TARGET_ROWS:
        now, met = measure(ratios)
        row = f"| {label} | {now} | {'yes' if met else 'no'} | `bash tools/harness.sh` |"
        at = [i for i, line in enumerate(lines) if line.startswith(f"| {label} |")]
        if not at:
            raise SystemExit(f"[harness] {path}: no targets row '{label}' to rewrite")
        lines[at[0]] = row
    with open(path, "w") as f:
        f.write("\n".join(lines))


def per_id(images, res, s):
    """{id: (RMSE ours, RMSE doing nothing, FLIP ours, FLIP doing nothing, edited pixels)} on
    each id's edited pixels (RMSE of display values)."""
    t, a, b = display(s.truth), display(images["ours"]), display(images["nothing"])
    ids = s.id[..., 0]
    out = {}
    for oid in np.unique(ids[s.edited]):
        m = s.edited & (ids == oid)
        rm = lambda x: float(np.sqrt(((x[m] - t[m]) ** 2).mean()))  # noqa: E731
        fl = lambda k: float(res[k]["flip_map"][m].mean())  # noqa: E731
        out[float(oid)] = (rm(a), rm(b), fl("ours"), fl("nothing"), int(m.sum()))
    return out


def default_lib():
    target = os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target"))
    return os.path.join(target, "release", "libshapecomp.so")


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", default=os.path.join(ROOT, "tests", "data", "scenes"))
    ap.add_argument("--out", default=None, help="result images (default: <target>/harness-out)")
    ap.add_argument("--lib", default=default_lib())
    ap.add_argument("--report", default=None, help="write the 'Ground-truth scenes' section of this file")
    ap.add_argument("--targets", default=None, metavar="BENCHMARKS.md",
                    help="rewrite the ground-truth rows of this file's targets table")
    ap.add_argument("--attribution-report", default=None, metavar="PATH.md",
                    help="write the error attribution tables to this (standalone) markdown file")
    ap.add_argument("--plot", default=None, metavar="PATH.png", help="bar plot of the error attribution")
    ap.add_argument("--no-attribution", action="store_true", help="skip the error attribution")
    args = ap.parse_args(argv)
    out_dir = args.out or os.path.join(os.path.dirname(os.path.dirname(args.lib)), "harness-out")
    os.makedirs(out_dir, exist_ok=True)

    t_start = time.perf_counter()
    lib = sc.Library(args.lib)
    print(f"[harness] {args.lib}: shapecomp {lib.version()}; layout: "
          f"{sc.check_layout(lib, os.path.join(ROOT, 'include', 'shapecomp.h'))}", flush=True)
    names = sorted(n for n in os.listdir(args.scenes) if os.path.isfile(os.path.join(args.scenes, n, "passes.exr")))
    if not names:
        print(f"[harness] no scenes under {args.scenes}", file=sys.stderr)
        return 1
    if args.no_attribution and (args.attribution_report or args.plot):
        ap.error("--attribution-report and --plot need the attribution")
    failures, sections, atts = [], [], {}
    rows, id_lines, ratios = [], [], {}
    for name in names:
        s = Scene(os.path.join(args.scenes, name))
        images, info = run_methods(lib, s)
        res = {m: metrics(images[m], s.truth, s.edited) for m in METHODS}
        try:
            if not args.no_attribution:
                att = attribute(lib, s, s.camera(lib), sc.image(s.modified), info["envs"], info["ours_rgba"],
                                {m: res[m]["flip_map"] for m in ("nothing", "ours")}, failures)
                if att is not None:
                    atts[name] = att
        finally:
            info["envs"].close()
        for m in METHODS:
            write_png(os.path.join(out_dir, f"{name}_{m}.png"), images[m])
        write_png(os.path.join(out_dir, f"{name}_truth.png"), s.truth)
        write_exr(os.path.join(out_dir, f"{name}_ours.exr"), info["ours_rgba"])
        sections.append(table(name, res, s, info))
        print("\n".join(sections[-1]), flush=True)
        print(f"[harness] {name}: report {info['report']}", flush=True)
        if name in atts:
            print("\n".join(attribution_table(name, atts[name])), flush=True)
            print(f"[harness] {name}: attribution {atts[name]['time_s']:.2f} s "
                  f"({atts[name]['reconstructions']} more reconstructions)", flush=True)

        lights = info["lights"]
        print(f"[harness] {name}: directional lights " + (", ".join(
            f"id {fmt_id(k)} {a:.1f}° from the sun, colour {c[0]:.3f} {c[1]:.3f} {c[2]:.3f}"
            for k, (a, c) in sorted(lights.items())) or "none"), flush=True)
        if name in SUN_SCENES and not (1.0 in lights and lights[1.0][0] <= SUN_TOLERANCE_DEG):
            failures.append(f"{name}: object 1 has no directional light within {SUN_TOLERANCE_DEG}° of the sun "
                            f"({lights.get(1.0)})")
        # Unedited pixels must come back bit for bit (all four channels).
        ours = info["ours_rgba"]
        same = np.array_equal(ours[~s.edited].view(np.uint32), s.beauty[~s.edited].view(np.uint32))
        if not same:
            failures.append(f"{name}: unedited pixels differ from the beauty")
        if s.edited.sum() == 0:
            failures.append(f"{name}: no edited pixel")
        d = res["ours"]
        ratio = d["flip_e"] / res["nothing"]["flip_e"]
        rows.append(f"| {name} | {int(s.edited.sum())} | " + " | ".join(f"{res[m]['flip_e']:.4f}" for m in METHODS)
                    + f" | {res['thesis']['flip_e'] / res['nothing']['flip_e']:.3f} | **{ratio:.3f}** | "
                    f"{res['nothing']['psnr_e']:.2f} | {d['psnr_e']:.2f} |")
        ratios[name] = ratio
        limit = FLIP_RATIO_MEASURED.get(name)
        if limit is None:
            failures.append(f"{name}: no measured FLIP ratio in FLIP_RATIO_MEASURED (measured now {ratio:.3f})")
        elif not ratio <= limit + REGRESSION_MARGIN:
            failures.append(f"{name}: FLIP edited ours / nothing {ratio:.3f} above {limit:.3f} + {REGRESSION_MARGIN}")
        b = res["naive"]
        if not d["flip_e"] <= NAIVE_MARGINS["flip"] * b["flip_e"]:
            failures.append(f"{name}: FLIP edited ours {d['flip_e']:.4f} vs naive {b['flip_e']:.4f} "
                            f"(margin x{NAIVE_MARGINS['flip']})")
        psnr_margin = NAIVE_PSNR_MARGIN_DB.get(name, NAIVE_MARGINS["psnr_db"])
        if not d["psnr_e"] >= b["psnr_e"] + psnr_margin:
            failures.append(f"{name}: PSNR edited ours {d['psnr_e']:.2f} vs naive {b['psnr_e']:.2f} "
                            f"(margin {psnr_margin:+} dB)")
        for oid, (r_ours, r_nothing, f_ours, f_nothing, count) in per_id(images, res, s).items():
            rec = oid in info["ids"]
            id_lines.append(f"| {name} | {fmt_id(oid)} | {'yes' if rec else 'no'} | {count} | {f_ours / f_nothing:.3f} "
                            f"| {r_ours:.5f} | {r_nothing:.5f} |")
            m = s.edited & (s.id[..., 0] == oid)
            if not rec and not np.array_equal(info["ours_rgba"][m].view(np.uint32), s.beauty[m].view(np.uint32)):
                failures.append(f"{name}: id {fmt_id(oid)} is not reconstructed but its pixels changed")
            if rec and not (f_ours <= ID_FLIP_TOLERANCE * f_nothing and r_ours <= r_nothing):
                failures.append(f"{name}: id {fmt_id(oid)} ({count} edited pixels) FLIP ours {f_ours:.4f}, RMSE "
                                f"{r_ours:.5f} above doing nothing's {f_nothing:.4f}, {r_nothing:.5f}")
    relight_rows = []
    twins_dir = os.path.join(os.path.dirname(args.scenes.rstrip("/")), "relight")
    twins = sorted(f for f in os.listdir(twins_dir) if f.endswith(".exr")) if os.path.isdir(twins_dir) else []
    for f in twins:
        name, px, f_nothing, f_ours, out = relight_twin(lib, args.scenes, os.path.join(twins_dir, f))
        write_png(os.path.join(out_dir, f"relight_{name}.png"), out[..., :3])
        ratio = f_ours / f_nothing
        relight_rows.append(f"| {name} | {px} | {f_nothing:.4f} | {f_ours:.4f} | **{ratio:.3f}** |")
        print(f"[harness] relight {name}: {px} px, FLIP nothing {f_nothing:.4f}, ours {f_ours:.4f}, ratio {ratio:.3f}",
              flush=True)
        limit = RELIGHT_RATIO_MEASURED.get(name)
        if limit is None:
            failures.append(f"relight {name}: no measured ratio in RELIGHT_RATIO_MEASURED (measured now {ratio:.3f})")
        elif not (ratio <= limit + REGRESSION_MARGIN and ratio < 1.0):
            failures.append(f"relight {name}: FLIP ours / nothing {ratio:.3f} above {limit:.3f} + {REGRESSION_MARGIN}")
    med = float(np.median(list(ratios.values())))
    print(f"[harness] FLIP edited ours / nothing: " + ", ".join(f"{n} {r:.3f}" for n, r in ratios.items())
          + f"; median {med:.3f}")
    if FLIP_RATIO_MEDIAN_MEASURED is not None and not med <= FLIP_RATIO_MEDIAN_MEASURED + REGRESSION_MARGIN:
        failures.append(f"median FLIP ratio {med:.3f} above {FLIP_RATIO_MEDIAN_MEASURED:.3f} + {REGRESSION_MARGIN}")
    wall = time.perf_counter() - t_start
    if atts:
        print("\n".join(attribution_summary(atts)))
        worse = worse_than_nothing(atts)
        for (n, label), cells in worse.items():
            print(f"[harness] attribution: {n}/{label} worse than doing nothing on "
                  + ", ".join(f"{r} ({v:.2f})" for r, v in cells))
        t_att = sum(a["time_s"] for a in atts.values())
        print(f"[harness] attribution: {t_att:.1f} s of the run")
    if args.attribution_report and atts:
        write_attribution_report(args.attribution_report, atts, lib.version(), wall, id_lines)
        print(f"[harness] wrote {args.attribution_report}")
    if args.plot and atts:
        plot_attribution(args.plot, atts)
        print(f"[harness] wrote {args.plot}")
    if args.report:
        write_report(args.report, rows, atts, args.plot, args.attribution_report, lib.version(), wall, relight_rows)
        print(f"[harness] wrote section 'Ground-truth scenes' of {args.report}")
    if args.targets:
        write_targets(args.targets, ratios)
        print(f"[harness] wrote the ground-truth rows of {args.targets}")
    print(f"[harness] {len(names)} scenes in {wall:.1f} s; images in {out_dir}")
    if failures:
        print("[harness] FAILED:\n  " + "\n  ".join(failures), file=sys.stderr)
        return 1
    print("[harness] all assertions hold")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
