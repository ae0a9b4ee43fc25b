#!/usr/bin/env python3
"""Ground-truth harness: reshades the scenes of tests/data/scenes through libshapecomp's C
interface (ctypes, see shapecomp_ctypes.py) and compares four methods with the bumped
render's Combined pass:

(a) nothing    -- the unbumped beauty as rendered;
(b) naive      -- a plain lookup on the edited pixels: rho * D(n~) + S * R(r~), no residual
                  D0 - rho * D(n), no occlusion, no Eq. 5.4 blending. The reflection part
                  comes from the library (shapecomp_recomposite with kD = 0, no occlusion
                  buffers and epsilon = 1e-6 rad, so nu = 1 wherever the normal changed:
                  R~ = S * R(r~) up to the library's confidence falloff, which falls back to
                  the rendered reflection far from every direction the object showed); the
                  diffuse part rho * D(n~) is evaluated here from the SH coefficients the
                  library returns (shapecomp_environments_diffuse_sh, order 2, the basis of
                  src/core/sh.rs in camera space). Unedited pixels keep the beauty;
(c) thesis     -- Eq. 5.5 as in the thesis: shading passes in total form without colour
                  buffers (lighting fitted on D0 and R0 themselves, albedo included), the
                  beauty display-encoded with gamma 2.2, SHAPECOMP_COMPOSITION_GAMMA; its
                  output is decoded with gamma 2.2 before comparison;
(d) ours       -- the library's defaults: split light/colour passes, AO, reflection
                  occlusion, coverage, SHAPECOMP_COMPOSITION_LINEAR.

Metrics, on display values (linear RGB clamped to [0, 1] then sRGB-encoded), over the whole
image and over the edited pixels (normal differs between the two renders):

* FLIP: flip_evaluator, LDR, sRGB inputs, 67 pixels per degree (its default);
* PSNR: 10 log10(1 / MSE) over the RGB channels;
* SSIM: on luma Y' = 0.2126 R' + 0.7152 G' + 0.0722 B' of the display values, 11x11
  Gaussian window with sigma 1.5, K1 = 0.01, K2 = 0.03, L = 1, reflect padding; the mean
  of the SSIM map over the image or over the edited pixels.

Asserted (on error only): (d) leaves every unedited pixel bit-identical to the beauty, and
on every scene beats (a) and (b) on the edited pixels by the margins in MARGINS below
(EXCEPTIONS: where it does not, and what is asserted there instead).

Usage: run.py [--scenes DIR] [--out DIR] [--lib PATH] [--report BENCHMARKS.md]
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

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import shapecomp_ctypes as sc  # noqa: E402

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
METHODS = ("nothing", "naive", "thesis", "ours")
PPD = 67.0

# Asserted on the edited pixels of every scene, chosen from the measured table in
# BENCHMARKS.md ("Ground-truth scenes"): ours must have a FLIP at most `flip` times the
# baseline's and a PSNR at least `psnr_db` dB above it. Measured worst cases: against doing
# nothing FLIP ratio 0.97 (mirror) and +0.9 dB (suzanne); against the naive lookup FLIP
# ratio 0.61 and +2.5 dB (tabletop). The margins leave room for render noise and small
# changes of the library's defaults.
MARGINS = {"nothing": {"flip": 0.99, "psnr_db": 0.3},
           "naive": {"flip": 0.8, "psnr_db": 2.0}}
# Where the margin does not hold, what is asserted instead: (scene, baseline) -> margins.
# None today. The scenes' bumps are resolved by the pixel grid (the vase's rings repeat
# every ~13 pixels): a bump finer than a pixel is averaged away by the Normal pass (the
# vase's first rings, ~1 pixel apart, left the bumped normals a sub-pixel spread of 18.5
# deg and ours at FLIP 1.01x of doing nothing) and reads as a change of roughness, which
# no reshading of the normal buffer can reproduce.
EXCEPTIONS = {}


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
        self.alpha = scalar(a, "Alpha", "X")
        self.depth = scalar(a, "Depth", "Z")
        self.modified = stack(b, "Normal", "XYZ")
        self.truth = stack(b, "Combined", rgb)
        self.edited = np.any(self.normal != self.modified, axis=-1)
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

    def frame(self, lib, camera, form="split", occlusion=True, beauty=None):
        """A ShapecompFrame over this scene's arrays (and the arrays it needs kept alive)."""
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
            put("reflection", self.glight)
            put("reflection_color", self.gcol)
        else:
            f.diffuse_form = f.reflection_form = sc.SHADING_FORM_TOTAL
            put("diffuse", np.ascontiguousarray(self.dlight * self.dcol))
            put("reflection", np.ascontiguousarray(self.glight * self.gcol))
        put("normal", self.normal)
        put("id", self.id)
        if occlusion:
            put("ao", self.ao)
            put("reflection_occlusion", self.reflocc)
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
    """Order-2 real SH (src/core/sh.rs convention) of unit directions d (..., 3)."""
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

    # (b) naive lookup
    frame_b, keep_b = s.frame(lib, cam, occlusion=False)
    pb = lib.recomposite_params_default()
    pb.k_diffuse = 0.0
    pb.epsilon = 1e-6
    no_diffuse, _ = recomposite(lib, envs, frame_b, mod, pb, s.beauty.shape)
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
        naive[m] = no_diffuse[m][:, :3] + s.alpha[m] * s.dcol[m] * d_new
        reconstructed.append(oid)
    results["naive"] = naive.astype(np.float32)
    info["ids"] = reconstructed
    envs.close()

    # (c) the thesis' form
    gamma = 2.2
    enc = s.beauty.copy()
    enc[..., :3] = np.power(np.maximum(enc[..., :3], 0.0), 1.0 / gamma)
    frame_c, keep_c = s.frame(lib, cam, form="total", beauty=np.ascontiguousarray(enc))
    with lib.reconstruct(frame_c, mod) as envs_c:
        pc = lib.recomposite_params_default()
        pc.composition = sc.COMPOSITION_GAMMA
        pc.gamma = gamma
        thesis, _ = recomposite(lib, envs_c, frame_c, mod, pc, s.beauty.shape)
    results["thesis"] = np.power(np.maximum(thesis[..., :3], 0.0), gamma)
    del keep, keep_b, keep_c
    return results, info


# ----------------------------------------------------------------------------
# metrics
# ----------------------------------------------------------------------------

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


def metrics(test, truth, edited):
    import flip_evaluator as flip
    t, r = display(test), display(truth)
    errmap, mean, _ = flip.evaluate(np.ascontiguousarray(r.astype(np.float32)),
                                    np.ascontiguousarray(t.astype(np.float32)), "LDR",
                                    inputsRGB=True, applyMagma=False, computeMeanError=True,
                                    parameters={"ppd": PPD})
    errmap = np.asarray(errmap)
    if errmap.ndim == 3:
        errmap = errmap[..., 0]
    smap = ssim_map(luma(t), luma(r))
    return {"flip": float(mean), "flip_e": float(errmap[edited].mean()),
            "psnr": psnr(t, r), "psnr_e": psnr(t, r, edited),
            "ssim": float(smap.mean()), "ssim_e": float(smap[edited].mean())}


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


def write_report(path, sections, version, wall):
    head = "## Ground-truth scenes"
    body = [head, "",
            "The scenes of tests/data/scenes (tools/scenes.py: Cycles renders and twins with a 3D bump), "
            "reshaded through the C ABI by tests/harness/run.py and compared with the bumped render's "
            "Combined pass. Display values (clamp to [0, 1], sRGB); FLIP LDR at 67 pixels per degree; PSNR "
            "over RGB; SSIM on luma, 11x11 Gaussian window (sigma 1.5). \"edited\" = pixels whose normal differs "
            "between the two renders. Methods: (a) the unbumped beauty; (b) naive lookup rho*D(n~) + S*R(r~) on "
            "the edited pixels (no residual, no occlusion, no Eq. 5.4 blending; the reflection lookup keeps the "
            "library's confidence fallback); (c) the thesis' Eq. 5.5 (total passes without colour buffers, gamma "
            "2.2 composition on the display-encoded beauty); (d) the library's defaults.", "",
            f"Machine: 2 cores (shared), shapecomp {version}, release build. Command: `bash tools/harness.sh` "
            f"(`tests/harness/run.py --report BENCHMARKS.md`); whole run {wall:.1f} s after the build. "
            "Asserted on every scene (edited pixels): FLIP(d) <= "
            f"{MARGINS['nothing']['flip']} x FLIP(a) and <= {MARGINS['naive']['flip']} x FLIP(b); PSNR(d) >= "
            f"PSNR(a) + {MARGINS['nothing']['psnr_db']} dB and >= PSNR(b) + {MARGINS['naive']['psnr_db']} dB; "
            "unedited pixels bit-identical to the beauty. The naive lookup is far worse than doing nothing because the library fits D as an "
            "upper bound of the rendered diffuse light (shadowed pixels lie below it) and (b) drops the "
            "residual that carries the shadows.", ""]
    for sec in sections:
        body.extend(sec)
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


def default_lib():
    target = os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target"))
    return os.path.join(target, "release", "libshapecomp.so")


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", default=os.path.join(ROOT, "tests", "data", "scenes"))
    ap.add_argument("--out", default=None, help="result images (default: <target>/harness-out)")
    ap.add_argument("--lib", default=default_lib())
    ap.add_argument("--report", default=None, help="write the 'Ground-truth scenes' section of this file")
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
    failures, sections = [], []
    for name in names:
        s = Scene(os.path.join(args.scenes, name))
        images, info = run_methods(lib, s)
        res = {m: metrics(images[m], s.truth, s.edited) for m in METHODS}
        for m in METHODS:
            write_png(os.path.join(out_dir, f"{name}_{m}.png"), images[m])
        write_png(os.path.join(out_dir, f"{name}_truth.png"), s.truth)
        write_exr(os.path.join(out_dir, f"{name}_ours.exr"), info["ours_rgba"])
        sections.append(table(name, res, s, info))
        print("\n".join(sections[-1]), flush=True)
        print(f"[harness] {name}: report {info['report']}", flush=True)

        # Unedited pixels must come back bit for bit (all four channels).
        ours = info["ours_rgba"]
        same = np.array_equal(ours[~s.edited].view(np.uint32), s.beauty[~s.edited].view(np.uint32))
        if not same:
            failures.append(f"{name}: unedited pixels differ from the beauty")
        if s.edited.sum() == 0:
            failures.append(f"{name}: no edited pixel")
        d = res["ours"]
        for base in ("nothing", "naive"):
            b = res[base]
            mg = EXCEPTIONS.get((name, base), MARGINS[base])
            if not d["flip_e"] <= mg["flip"] * b["flip_e"]:
                failures.append(f"{name}: FLIP edited ours {d['flip_e']:.4f} vs {base} {b['flip_e']:.4f} "
                                f"(margin x{mg['flip']})")
            if not d["psnr_e"] >= b["psnr_e"] + mg["psnr_db"]:
                failures.append(f"{name}: PSNR edited ours {d['psnr_e']:.2f} vs {base} {b['psnr_e']:.2f} "
                                f"(margin {mg['psnr_db']:+} dB)")
    wall = time.perf_counter() - t_start
    if args.report:
        write_report(args.report, sections, lib.version(), wall)
        print(f"[harness] wrote section 'Ground-truth scenes' of {args.report}")
    print(f"[harness] {len(names)} scenes in {wall:.1f} s; images in {out_dir}")
    if failures:
        print("[harness] FAILED:\n  " + "\n  ".join(failures), file=sys.stderr)
        return 1
    print("[harness] all assertions hold")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
