#!/usr/bin/env python3
"""Per-term diagnosis of the ground-truth scenes: how well the library's diffuse and glossy
changes follow the bumped render's own passes, and how much of the bump the Normal pass
loses by averaging within a pixel.

For the interior edited pixels of the bumped object (id 1, |n| > 0.9, full coverage):

* diffuse: ours = recomposite without the reflection passes (R~ = R0) minus the beauty; truth = the
  bumped render's (DiffDir + DiffInd) * DiffCol minus the unbumped one's;
* glossy: ours = the default recomposite minus the diffuse-only one; truth likewise from the
  Glossy passes;
* rms of each, correlation and the least-squares slope of the truth on ours (linear RGB,
  all channels);
* the sub-pixel spread of the normals, sqrt(2 (1 - |n|)) in degrees (|n| is the length of
  the stored, sample-averaged normal), for the unbumped and the bumped Normal pass, and the
  pixel-mean tilt between them.

Usage: decompose.py [--lib PATH] [--scenes DIR]   (the harness venv: see tools/harness.sh)
"""

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import run as H  # noqa: E402
from shapecomp import abi as sc  # noqa: E402


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", default=os.path.join(H.ROOT, "tests", "data", "scenes"))
    ap.add_argument("--lib", default=H.default_lib())
    args = ap.parse_args(argv)
    lib = sc.Library(args.lib)
    rms = lambda a: float(np.sqrt((a ** 2).mean()))  # noqa: E731
    print("| scene | px | diffuse rms truth / ours | diffuse corr / slope | glossy rms truth / ours | glossy corr / slope | "
          "sub-pixel spread unbumped / bumped (deg) | pixel-mean tilt (deg) |")
    print("| --- | ---: | --- | ---: | --- | ---: | --- | ---: |")
    for name in sorted(os.listdir(args.scenes)):
        d = os.path.join(args.scenes, name)
        if not os.path.isfile(os.path.join(d, "passes.exr")):
            continue
        s = H.Scene(d)
        b = H.read_exr(os.path.join(d, "bumped.exr"))
        light = lambda ch, t: H.stack(ch, f"{t} Direct", "RGB") + H.stack(ch, f"{t} Indirect", "RGB")  # noqa: E731
        true_d = light(b, "Diffuse") * H.stack(b, "Diffuse Color", "RGB") - s.dlight * s.dcol
        true_r = light(b, "Glossy") * H.stack(b, "Glossy Color", "RGB") - s.glight * s.gcol
        cam = s.camera(lib)
        frame, keep = s.frame(lib, cam)
        mod = sc.image(s.modified)
        # The reflection term off with the reconstruction unchanged, as the harness' attribution
        # does it: the same environments and parameters with a frame without the reflection
        # passes (R~ = R0), so that the diffuse and glossy changes sum to the default output's.
        frame_nr, keep_nr = s.frame(lib, cam, reflection=False)
        params = lib.recomposite_params_default()
        with lib.reconstruct(frame, mod) as envs:
            full, _ = H.recomposite(lib, envs, frame, mod, params, s.beauty.shape)
            no_r, _ = H.recomposite(lib, envs, frame_nr, mod, params, s.beauty.shape)
        del keep, keep_nr
        ours_d = no_r[..., :3] - s.beauty[..., :3]
        ours_r = full[..., :3] - no_r[..., :3]
        nl, ml = np.linalg.norm(s.normal, axis=-1), np.linalg.norm(s.modified, axis=-1)
        m = s.edited & (s.id[..., 0] == 1) & (nl > 0.9) & (s.alpha[..., 0] > 0.99)
        def corr(a, t):
            a, t = a[m].ravel(), t[m].ravel()
            if not (a.std() > 0 and t.std() > 1e-6):
                return "- / -"
            # The least-squares slope of the truth on ours: 1 when our change has the truth's
            # scale, whatever noise the truth carries (noise uncorrelated with ours).
            slope = float((a.astype(np.float64) * t).sum() / (a.astype(np.float64) ** 2).sum())
            return f"{np.corrcoef(a, t)[0, 1]:.2f} / {slope:.2f}"

        spread = lambda length: float(np.degrees(np.sqrt(2 * np.maximum(1 - length[m], 0))).mean())  # noqa: E731
        cos = (s.normal[m] * s.modified[m]).sum(-1) / (nl[m] * ml[m])
        tilt = float(np.degrees(np.arccos(np.clip(cos, -1, 1))).mean())
        print(f"| {name} | {int(m.sum())} | {rms(true_d[m]):.4f} / {rms(ours_d[m]):.4f} | {corr(ours_d, true_d)} | "
              f"{rms(true_r[m]):.4f} / {rms(ours_r[m]):.4f} | {corr(ours_r, true_r)} | "
              f"{spread(nl):.1f} / {spread(ml):.1f} | {tilt:.2f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
