#!/usr/bin/env python3
"""Speed against error of the reconstruction tunables on the ground-truth scenes.

For every scene of tests/data/scenes and every setting below, reconstructs through the C
ABI (shapecomp_reconstruct with one option changed from the defaults), recomposites with
the default parameters, and measures in the same run the reconstruction time (median of
`--repeats` calls) and the error against the bumped re-render on the edited pixels (FLIP
and PSNR exactly as run.py computes them). One setting is changed at a time around the
library's defaults (a full factorial would be 10^4 runs); the default configuration is
measured once per scene and shared by every group.

Groups: SH order 1-4; reflection map size (the footprint default, then fixed 128 to 1024
or 2048 texels per face side); hole-filling tolerance at the footprint size and at 512;
seam blur off / default / wider (seam_blur_sigma); eta of the polygon weights; and the
reflection term off (diffuse only) as a reference.

Writes the section "Speed against error on the ground-truth scenes" of docs/accuracy.md
(`--report`), PNG plots under docs/plots/ (`--plots`; time on x, FLIP on y), and can embed
the output of `cargo bench --bench recomposite` and `tools/peak_memory.sh` (files given
with `--recomposite-bench` and `--peak-memory`; tools/sweep.sh runs them).

`--quick` runs a few settings on one scene with one repeat and checks, instead of
reporting, that every option reaches the library: unedited pixels bit-identical in every
setting, the default setting reproducible bit for bit, each changed option changing the
output, every figure finite. tools/harness.sh runs it after run.py.

Usage: sweep.py [--lib PATH] [--scenes DIR] [--report docs/accuracy.md] [--plots DIR]
                [--repeats N] [--max-map-size N] [--quick]
"""

import argparse
import ctypes as C
import datetime
import math
import os
import platform
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import run as H  # noqa: E402
from shapecomp import abi as sc  # noqa: E402

HEAD = "## Speed against error on the ground-truth scenes"
DEFAULT = ("default", "defaults", ())


def settings(max_map):
    """(group, label, ((option, value), ...)) in report order; the first is the default."""
    out = [DEFAULT]
    out += [("SH order", str(k), (("sh_order", k),)) for k in (1, 3, 4)]
    out += [("directional light", "none (the SH alone)", (("directional_light", sc.DIRECTIONAL_LIGHT_NONE),)),
            ("directional light", "none, SH order 4",
             (("directional_light", sc.DIRECTIONAL_LIGHT_NONE), ("sh_order", 4)))]
    sizes = [s for s in (128, 256, 512, 1024, 2048) if s <= max_map]
    out += [("map size", str(s), (("map_size", s),)) for s in sizes]
    out += [("hole-fill tolerance", f"{t:g}", (("hole_fill_tolerance", t),)) for t in (1e-2, 1e-4)]
    if 512 <= max_map:
        out += [("hole-fill tolerance", f"{t:g} at map 512", (("map_size", 512), ("hole_fill_tolerance", t)))
                for t in (1e-2, 1e-4)]
    out += [("seam blur", f"sigma {s:g}", (("seam_blur_sigma", s),)) for s in (0.0, 3.0)]
    out += [("eta", f"{e:g}", (("eta", e),)) for e in (0.0, 25.0, 100.0, 400.0, 1000.0)]
    out += [("shared reflection", "none (each object's own pixels)",
             (("shared_reflection", sc.SHARED_REFLECTION_NONE),))]
    out += [("reflection", "off (diffuse only)", (("reflection", 0),))]
    return out


# (The quick scene's footprint default is 128: the fixed size differs from it.)
QUICK = [DEFAULT, ("SH order", "1", (("sh_order", 1),)),
         ("directional light", "none (the SH alone)", (("directional_light", sc.DIRECTIONAL_LIGHT_NONE),)), ("map size", "256", (("map_size", 256),)),
         ("hole-fill tolerance", "1e-2 at map 256", (("map_size", 256), ("hole_fill_tolerance", 1e-2))),
         ("seam blur", "sigma 0", (("seam_blur_sigma", 0.0),)), ("eta", "25", (("eta", 25.0),))]


def map_sizes(lib, envs):
    out = []
    for i in range(envs.count()):
        s = C.c_uint32()
        lib.check(lib.lib.shapecomp_environments_map_size(envs.handle, C.c_float(envs.id(i)), C.byref(s)),
                  "map_size")
        out.append(int(s.value))
    return out


def map_previews(lib, envs, sizes):
    """The MAP preview (2s x s RGBA) of every object that has a reflection map."""
    out = []
    for i, size in enumerate(sizes):
        if size == 0:
            continue
        img = np.zeros((size, 2 * size, 4), np.float32)
        lib.check(lib.lib.shapecomp_environments_preview(envs.handle, C.c_float(envs.id(i)), sc.PREVIEW_MAP,
                                                         C.byref(sc.mut_image(img))), "preview")
        out.append(img)
    return out


def measure(lib, s, frame, cam, overrides, repeats, previews=False):
    """Reconstructs with `overrides` `repeats` times (median time), recomposites, measures."""
    mod = sc.image(s.modified)
    opts = lib.reconstruct_options_default()
    for k, v in overrides:
        setattr(opts, k, v)
    times, envs = [], None
    for _ in range(repeats):
        if envs is not None:
            envs.close()
        t0 = time.perf_counter()
        envs = lib.reconstruct(frame, mod, opts)
        times.append(time.perf_counter() - t0)
    with envs:
        sizes = map_sizes(lib, envs)
        maps = map_previews(lib, envs, sizes) if previews else []
        params = lib.recomposite_params_default()
        rtimes = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            out, rep = H.recomposite(lib, envs, frame, mod, params, s.beauty.shape)
            rtimes.append(time.perf_counter() - t0)
    m = H.metrics(out[..., :3], s.truth, s.edited)
    return {"t_rec": statistics.median(times) * 1e3, "t_rec_min": min(times) * 1e3,
            "t_comp": statistics.median(rtimes) * 1e3, "flip_e": m["flip_e"], "psnr_e": m["psnr_e"],
            "flip": m["flip"], "maps": sizes, "out": out, "map_images": maps}


def sweep_scene(lib, s, configs, repeats, log, previews=False):
    cam = s.camera(lib)
    frame, keep = s.frame(lib, cam)
    rows = []
    for group, label, overrides in configs:
        r = measure(lib, s, frame, cam, overrides, repeats, previews)
        r.update(group=group, label=label, overrides=overrides)
        rows.append(r)
        log(f"[sweep] {s.name}: {group} {label}: reconstruct {r['t_rec']:.1f} ms, FLIP edited {r['flip_e']:.4f}, "
            f"PSNR edited {r['psnr_e']:.2f} dB, maps {r['maps']}")
    nothing = H.metrics(s.beauty[..., :3], s.truth, s.edited)
    del keep
    return rows, nothing


# ----------------------------------------------------------------------------
# checks of the quick mode
# ----------------------------------------------------------------------------

def check_quick(lib, s, rows):
    failures = []
    beauty_bits = s.beauty[~s.edited].view(np.uint32)
    by_label = {(r["group"], r["label"]): r for r in rows}
    default = by_label[(DEFAULT[0], DEFAULT[1])]
    for r in rows:
        name = f"{r['group']} {r['label']}"
        if not np.array_equal(r["out"][~s.edited].view(np.uint32), beauty_bits):
            failures.append(f"{name}: unedited pixels differ from the beauty")
        if not all(math.isfinite(r[k]) for k in ("t_rec", "t_comp", "flip_e", "psnr_e")):
            failures.append(f"{name}: non-finite figure")
        same_maps = len(r["map_images"]) == len(default["map_images"]) and all(
            a.shape == b.shape and np.array_equal(a.view(np.uint32), b.view(np.uint32))
            for a, b in zip(r["map_images"], default["map_images"]))
        if r is not default and same_maps and np.array_equal(r["out"].view(np.uint32), default["out"].view(np.uint32)):
            failures.append(f"{name}: output and maps are the default's: the option did not reach the library")
    # The tolerance is compared with the same map size without it.
    a, b = by_label[("hole-fill tolerance", "1e-2 at map 256")], by_label[("map size", "256")]
    if all(np.array_equal(x.view(np.uint32), y.view(np.uint32)) for x, y in zip(a["map_images"], b["map_images"])):
        failures.append("hole-fill tolerance 1e-2 at map 256: the maps are those of the default tolerance")
    # The default setting again: the same bytes.
    cam = s.camera(lib)
    frame, keep = s.frame(lib, cam)
    again = measure(lib, s, frame, cam, (), 1, True)
    del keep
    if not np.array_equal(again["out"].view(np.uint32), default["out"].view(np.uint32)):
        failures.append("default: a second run gives other bytes")
    if by_label[("map size", "256")]["maps"] != [256] * len(default["maps"]):
        failures.append(f"map size 256: maps {by_label[('map size', '256')]['maps']}")
    return failures


# ----------------------------------------------------------------------------
# report
# ----------------------------------------------------------------------------

def cpu_model():
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def scene_table(lib, name, s, rows, nothing):
    d = rows[0]
    lines = [f"### {name}", "",
             f"{s.beauty.shape[1]}x{s.beauty.shape[0]}, {int(s.edited.sum())} edited pixels; (a) doing nothing: "
             f"FLIP edited {nothing['flip_e']:.4f}, PSNR edited {nothing['psnr_e']:.2f} dB.", "",
             "| tunable | setting | reconstruct ms (median) | recomposite ms | FLIP edited | FLIP / default | "
             "FLIP / nothing | PSNR edited (dB) | maps (texels per face side) |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | --- |"]
    for r in rows:
        label = r["label"]
        if r is d:
            label = "all defaults"
        maps = ", ".join(str(m) if m else "none" for m in r["maps"])
        lines.append(f"| {r['group']} | {label} | {r['t_rec']:.1f} | {r['t_comp']:.2f} | {r['flip_e']:.4f} | "
                     f"{r['flip_e'] / d['flip_e']:.3f} | {r['flip_e'] / nothing['flip_e']:.3f} | "
                     f"{r['psnr_e']:.2f} | {maps} |")
    lines.append("")
    return lines


def summary_table(results):
    """Per setting: total reconstruct time over the scenes, mean FLIP ratio to the default
    and to doing nothing, mean PSNR change against the default."""
    keys = [(r["group"], r["label"]) for r in results[0][2]]
    lines = ["| tunable | setting | reconstruct ms, all scenes | FLIP edited / default (mean) | "
             "worst scene | FLIP edited / nothing (mean) | PSNR edited - default (mean dB) |",
             "| --- | --- | ---: | ---: | --- | ---: | ---: |"]
    for k in keys:
        t = ratio = vs_nothing = dpsnr = 0.0
        worst = (0.0, "")
        for name, _, rows, nothing in results:
            r = next(x for x in rows if (x["group"], x["label"]) == k)
            d = rows[0]
            t += r["t_rec"]
            q = r["flip_e"] / d["flip_e"]
            ratio += q
            worst = max(worst, (q, name))
            vs_nothing += r["flip_e"] / nothing["flip_e"]
            dpsnr += r["psnr_e"] - d["psnr_e"]
        n = len(results)
        label = "all defaults" if k == (DEFAULT[0], DEFAULT[1]) else k[1]
        lines.append(f"| {k[0]} | {label} | {t:.0f} | {ratio / n:.3f} | {worst[1]} ({worst[0]:.3f}) | "
                     f"{vs_nothing / n:.3f} | {dpsnr / n:+.2f} |")
    lines.append("")
    return lines


def embedded(path, what):
    """The tables of a captured command output: markdown rows as they are, and the
    `NAME max RSS X MB wall Y s` lines of tools/peak_memory.sh as a table."""
    if not path:
        return []
    if not os.path.exists(path) or os.path.getsize(path) == 0:
        return [f"{what}: not measured in this run (the command failed or was skipped).", ""]
    text = open(path).read().splitlines()
    rows = [ln for ln in text if ln.startswith("|") or ln.lower().startswith(("machine", "method"))]
    rss = [ln.split() for ln in text if " max RSS " in ln]
    if rss:
        rows += ["", "| CLI command (1920x1080, 10 objects) | max RSS (MB) | wall |", "| --- | ---: | ---: |"]
        rows += [f"| shapecomp {r[0]} | {r[3]} | {' '.join(r[6:])} |" for r in rss]
    return (rows + [""]) if rows else [f"{what}: no table in its output.", ""]


def write_report(path, lib, results, args, wall, load0, load1, plots):
    d = lib.reconstruct_options_default()
    body = [HEAD, "",
            f"Each tunable of reconstruction changed alone around the defaults, on the {len(results)} scenes of "
            "tests/data/scenes, through the C ABI (tests/harness/sweep.py, ctypes on the cdylib): reconstruction "
            f"time (median of {args.repeats} calls of `shapecomp_reconstruct`, all edited ids of the scene) and, in "
            "the same run, the error of the default recomposite against the bumped re-render on the edited pixels "
            "(FLIP LDR at 67 pixels per degree and PSNR on display values, as in \"Ground-truth scenes\"). "
            "\"FLIP / default\" below 1 is better than the defaults; \"FLIP / nothing\" below 1 beats leaving the "
            f"edit out. Defaults: SH order {d.sh_order}, map size from the footprint, hole-fill tolerance "
            f"{d.hole_fill_tolerance:g}, seam blur sigma {d.seam_blur_sigma:g} texels, eta {d.eta:g}.", "",
            f"Machine: {os.cpu_count()} cores ({cpu_model()}), shared with other work; {platform.system()}, Python "
            f"{platform.python_version()}, shapecomp {lib.version()}, release build. Run of "
            f"{datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC, {wall:.0f} s in all; load average "
            f"(1 min) {load0:.2f} at the start and {load1:.2f} at the end: times are inflated by whatever else "
            "ran, errors are exact. Command: `bash tools/sweep.sh` (writes this section, docs/sweep.md and "
            "docs/plots/).", ""]
    body += [f"Sum of the {len(results)} scenes' reconstruction times and the mean over scenes of the "
             "error ratios (worst scene in the third column).", ""]
    body += summary_table(results)
    if plots:
        body += ["Plots (reconstruction time against FLIP on the edited pixels, one point per setting): "
                 + ", ".join(f"[{os.path.splitext(os.path.basename(p))[0]}]"
                             f"({os.path.relpath(os.path.abspath(p), os.path.dirname(os.path.abspath(path)))})"
                             for p in plots) + ".", ""]
    if args.scene_report:
        rel = os.path.relpath(args.scene_report, os.path.dirname(os.path.abspath(path)))
        body += [f"Every scene's table: [{rel}]({rel}).", ""]
        write_scene_report(args.scene_report, lib, results, args)
    text = open(path).read() if os.path.exists(path) else ""
    start = text.find("\n" + HEAD + "\n")
    new = "\n".join(body).rstrip("\n") + "\n"
    if start < 0:
        text = text.rstrip("\n") + "\n\n" + new
    else:
        end = text.find("\n## ", start + 1)
        rest = text[end:] if end >= 0 else "\n"
        text = text[:start + 1] + new + rest
    with open(path, "w") as f:
        f.write(text.rstrip("\n") + "\n")


def write_scene_report(path, lib, results, args):
    """Every scene's table of the sweep, and the recompositing bench and peak memory measured
    in the same run (tools/sweep.sh), as a standalone markdown file."""
    body = ["# Speed against error of the reconstruction tunables, per scene", "",
            f"Written by `bash tools/sweep.sh` with docs/accuracy.md's section \"{HEAD[3:]}\" (same run, same "
            "columns).", ""]
    for name, s, rows, nothing in results:
        body += scene_table(lib, name, s, rows, nothing)
    rb = embedded(args.recomposite_bench, "Recompositing against the floor")
    pm = embedded(args.peak_memory, "Peak memory")
    if rb or pm:
        body += ["### Recompositing against the memory-streaming floor, and peak memory", "",
                 "Measured in the same run by `cargo bench --bench recomposite` (a 1920x1080 frame, 10 objects, every "
                 "pixel reshaded) and `bash tools/peak_memory.sh`.", ""]
        body += rb + pm
    with open(path, "w") as f:
        f.write("\n".join(body).rstrip("\n") + "\n")


GROUP_STYLE = {"default": ("k", "*"), "SH order": ("tab:blue", "o"), "map size": ("tab:orange", "s"),
               "hole-fill tolerance": ("tab:green", "^"), "seam blur": ("tab:red", "v"),
               "eta": ("tab:purple", "D"), "reflection": ("tab:gray", "X"),
               "directional light": ("tab:brown", "P"), "shared reflection": ("tab:olive", "h")}


def plot(results, out_dir):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    os.makedirs(out_dir, exist_ok=True)
    paths = []
    for name, _, rows, nothing in results:
        fig, ax = plt.subplots(figsize=(7.5, 4.8), dpi=100)
        for group in GROUP_STYLE:
            pts = [r for r in rows if r["group"] == group]
            if not pts:
                continue
            c, m = GROUP_STYLE[group]
            ax.scatter([r["t_rec"] for r in pts], [r["flip_e"] for r in pts], c=c, marker=m, s=46, label=group,
                       zorder=3)
            for r in pts:
                if group != "default":
                    ax.annotate(r["label"].replace(" at map 512", "@512"), (r["t_rec"], r["flip_e"]), fontsize=7,
                                xytext=(3, 3), textcoords="offset points")
        ax.axhline(nothing["flip_e"], color="0.5", ls="--", lw=1, label="(a) doing nothing")
        ax.set_xscale("log")
        ax.set_xlabel("reconstruction time (ms, median, log scale)")
        ax.set_ylabel("FLIP on edited pixels (lower is better)")
        ax.set_title(f"{name}: speed against error of the tunables")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, loc="best")
        fig.tight_layout()
        p = os.path.join(out_dir, f"sweep_{name}.png")
        fig.savefig(p)
        plt.close(fig)
        paths.append(p)
    # All scenes: summed time against the mean FLIP ratio to the defaults.
    fig, ax = plt.subplots(figsize=(7.5, 4.8), dpi=100)
    keys = [(r["group"], r["label"]) for r in results[0][2]]
    for group in GROUP_STYLE:
        ks = [k for k in keys if k[0] == group]
        if not ks:
            continue
        t = [sum(next(x for x in rows if (x["group"], x["label"]) == k)["t_rec"] for _, _, rows, _ in results)
             for k in ks]
        q = [statistics.mean(next(x for x in rows if (x["group"], x["label"]) == k)["flip_e"] / rows[0]["flip_e"]
                             for _, _, rows, _ in results) for k in ks]
        c, m = GROUP_STYLE[group]
        ax.scatter(t, q, c=c, marker=m, s=46, label=group, zorder=3)
        if group != "default":
            for k, x, y in zip(ks, t, q):
                ax.annotate(k[1].replace(" at map 512", "@512"), (x, y), fontsize=7, xytext=(3, 3),
                            textcoords="offset points")
    ax.axhline(1.0, color="0.5", ls=":", lw=1)
    ax.set_xscale("log")
    ax.set_xlabel("reconstruction time, six scenes (ms, sum of medians, log scale)")
    ax.set_ylabel("FLIP on edited pixels / defaults' (mean over scenes)")
    ax.set_title("All ground-truth scenes: speed against error of the tunables")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    p = os.path.join(out_dir, "sweep_all.png")
    fig.savefig(p)
    plt.close(fig)
    return [p] + paths


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", default=os.path.join(H.ROOT, "tests", "data", "scenes"))
    ap.add_argument("--lib", default=H.default_lib())
    ap.add_argument("--report", default=None, help="write the sweep section of this file")
    ap.add_argument("--plots", default=None, help="directory for the PNG plots")
    ap.add_argument("--scene-report", default=None, metavar="PATH.md",
                    help="with --report: write every scene's table (and the embedded benches) to this file")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--max-map-size", type=int, default=1024)
    ap.add_argument("--recomposite-bench", default=None, help="output of `cargo bench --bench recomposite`")
    ap.add_argument("--peak-memory", default=None, help="output of tools/peak_memory.sh")
    ap.add_argument("--quick", action="store_true", help="a few settings on one scene, checked, no report")
    ap.add_argument("--quick-scene", default="suzanne", help="the scene of --quick")
    args = ap.parse_args(argv)

    t_start = time.perf_counter()
    load0 = os.getloadavg()[0]
    lib = sc.Library(args.lib)
    names = sorted(n for n in os.listdir(args.scenes) if os.path.isfile(os.path.join(args.scenes, n, "passes.exr")))
    if args.quick:
        names, configs, repeats = [n for n in names if n == args.quick_scene] or names[:1], QUICK, 1
    else:
        configs, repeats = settings(args.max_map_size), max(1, args.repeats)
    results = []
    for name in names:
        s = H.Scene(os.path.join(args.scenes, name))
        rows, nothing = sweep_scene(lib, s, configs, repeats, lambda m: print(m, flush=True), args.quick)
        results.append((name, s, rows, nothing))
    wall = time.perf_counter() - t_start
    if args.quick:
        failures = check_quick(lib, results[0][1], results[0][2])
        if failures:
            print("[sweep] quick mode FAILED:\n  " + "\n  ".join(failures), file=sys.stderr)
            return 1
        print(f"[sweep] quick mode: {len(configs)} settings on {names[0]}, every option reaches the library "
              f"({wall:.1f} s)")
        return 0
    plots = plot(results, args.plots) if args.plots else []
    if args.report:
        write_report(args.report, lib, results, args, wall, load0, os.getloadavg()[0], plots)
        print(f"[sweep] wrote section '{HEAD[3:]}' of {args.report}")
    print(f"[sweep] {len(names)} scenes x {len(configs)} settings in {wall:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
