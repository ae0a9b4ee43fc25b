"""Reading and writing EXR files through OpenImageIO (``pip install 'shapecomp[exr]'``).

:func:`read_channels` reads every channel of a (multilayer) EXR by name;
:func:`read_blender` builds :class:`shapecomp.Passes` from the layout Blender's Cycles
writes (``ViewLayer.Combined.R``, ``ViewLayer.Diffuse Direct.R``, ... world-space
normals), the layout of the repository's sample scene. Other renderers' channel names are
mapped by the CLI's presets (``shapecomp recomposite --preset``); from Python, read the
channels and fill :class:`~shapecomp.Passes` with the ones you need.
"""

from __future__ import annotations

from typing import Dict, Optional, Sequence

import numpy as np

from . import Camera, Passes, ShapecompError


def _oiio():  # type: ignore[no-untyped-def]
    try:
        import OpenImageIO as oiio  # noqa: N813
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ShapecompError("shapecomp.exr needs OpenImageIO: pip install 'shapecomp[exr]'") from e
    return oiio


def read_channels(path: str) -> Dict[str, np.ndarray]:
    """Every channel of the EXR's first part as a float32 (height, width) array, by name."""
    oiio = _oiio()
    buf = oiio.ImageBuf(path)
    if buf.has_error:
        raise ShapecompError(f"{path}: {buf.geterror()}")
    px = buf.get_pixels(oiio.FLOAT)
    if px is None or px.ndim != 3:
        raise ShapecompError(f"{path}: could not read the pixels ({buf.geterror()})")
    return {n: np.ascontiguousarray(px[:, :, i]) for i, n in enumerate(buf.spec().channelnames)}


def stack(channels: Dict[str, np.ndarray], names: Sequence[str], path: str = "") -> np.ndarray:
    """The named channels as one float32 (height, width, len(names)) array."""
    missing = [n for n in names if n not in channels]
    if missing:
        raise ShapecompError(f"{path}: no channel {', '.join(missing)} (the file has {len(channels)} channels, "
                             f"e.g. {', '.join(sorted(channels)[:6])})")
    return np.ascontiguousarray(np.stack([channels[n] for n in names], -1), dtype=np.float32)


def _has(ch: Dict[str, np.ndarray], layer: str, comps: str) -> bool:
    return all(f"{layer}.{c}" in ch for c in comps)


def read_blender(path: str, camera: Optional[Camera] = None, view_layer: str = "ViewLayer") -> Passes:
    """The passes of a Blender Cycles multilayer EXR: Combined, Normal (world space),
    Object Index, the diffuse and glossy Direct + Indirect over their Color passes, and,
    where present, Ambient Occlusion, ReflOcc, Alpha and Depth. World-space normals need
    the `camera` (:meth:`shapecomp.Camera.from_json`)."""
    ch = read_channels(path)
    v = view_layer

    def get(layer: str, comps: str) -> np.ndarray:
        return stack(ch, [f"{v}.{layer}.{c}" for c in comps], path)

    def opt(layer: str, comps: str) -> Optional[np.ndarray]:
        return get(layer, comps) if _has(ch, f"{v}.{layer}", comps) else None

    def light(kind: str) -> Optional[np.ndarray]:
        if not _has(ch, f"{v}.{kind} Direct", "RGB"):
            return None
        total = get(f"{kind} Direct", "RGB") + get(f"{kind} Indirect", "RGB")
        return np.ascontiguousarray(total, dtype=np.float32)

    beauty = get("Combined", "RGBA") if _has(ch, f"{v}.Combined", "RGBA") else get("Combined", "RGB")
    ao = opt("Ambient Occlusion", "R")
    return Passes(
        beauty=beauty,
        normal=get("Normal", "XYZ"),
        id=opt("Object Index", "X"),
        diffuse=light("Diffuse"),
        diffuse_color=opt("Diffuse Color", "RGB"),
        reflection=light("Glossy"),
        reflection_color=opt("Glossy Color", "RGB"),
        ao=ao,
        reflection_occlusion=opt("ReflOcc", "X"),
        alpha=opt("Alpha", "X"),
        depth=opt("Depth", "Z"),
        normal_space="world",
        camera=camera,
    )


def write(path: str, image: np.ndarray, channel_names: Sequence[str] = ("R", "G", "B", "A")) -> None:
    """Writes a float32 (height, width, channels) image as a half-float EXR."""
    oiio = _oiio()
    img = np.ascontiguousarray(image, dtype=np.float32)
    h, w, c = img.shape
    spec = oiio.ImageSpec(w, h, c, oiio.HALF)
    spec.channelnames = tuple(channel_names[:c])
    out = oiio.ImageOutput.create(path)
    if out is None:
        raise ShapecompError(f"{path}: {oiio.geterror()}")
    try:
        if not out.open(path, spec) or not out.write_image(img):
            raise ShapecompError(f"{path}: {out.geterror()}")
    finally:
        out.close()
