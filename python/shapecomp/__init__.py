"""shapecomp: change the shape of a rendered object at the compositing stage.

From a render's shading passes (diffuse, reflection) and auxiliary passes (normals, object
ids, occlusion), :func:`reconstruct` recovers per object the lighting baked into them; then
:func:`recomposite` reshades an edited normal buffer and recombines it with the passes, so
that every pixel not edited comes back bit for bit. :func:`relight` turns, roughens or
recolours the reconstructed lighting; :func:`preview` renders what was reconstructed;
:func:`emboss`, :func:`bump` and :func:`smooth` edit normal buffers. Every array is numpy
float32 ``(height, width, channels)``; :mod:`shapecomp.exr` reads a renderer's multilayer
EXR into :class:`Passes` (needs OpenImageIO).

Everything goes through the library's C ABI (``shapecomp.abi``); errors raise
:class:`ShapecompError` with the library's message, which names the buffer, pixel or
parameter at fault.
"""

from __future__ import annotations

import ctypes as C
import json
import math
from dataclasses import dataclass, fields
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from . import abi
from .abi import Environments, Library, ShapecompError

__all__ = [
    "Camera", "Passes", "Environments", "Library", "ShapecompError", "reconstruct", "recomposite", "relight",
    "preview", "emboss", "bump", "smooth", "library", "version",
]
__version__ = "0.1.0"

_LIBRARY: Optional[Library] = None


def library() -> Library:
    """The library this package loads (once): its own, or ``SHAPECOMP_LIB``'s."""
    global _LIBRARY
    if _LIBRARY is None:
        _LIBRARY = Library()
    return _LIBRARY


def version() -> str:
    """The library's version string."""
    return library().version()


def _float_image(a: Any, name: str, min_channels: int = 1) -> np.ndarray:
    """A float32 (h, w, c) array of `a` (2-D arrays get one channel); copies only when needed."""
    arr = np.asarray(a)
    if arr.ndim == 2:
        arr = arr.reshape(arr.shape + (1,))
    if arr.ndim != 3:
        raise ShapecompError(f"{name}: needs shape (height, width) or (height, width, channels), got {arr.shape}")
    if arr.shape[2] < min_channels:
        raise ShapecompError(f"{name}: needs at least {min_channels} channel(s), got {arr.shape[2]}")
    if arr.dtype != np.float32 or arr.strides[2] != 4 or arr.strides[1] != 4 * arr.shape[2]:
        arr = np.ascontiguousarray(arr, dtype=np.float32)
    return arr


@dataclass
class Camera:
    """A render camera: row-major 4x4 camera-to-world pose (the camera looks down its -Z,
    +Y up), and either a horizontal field of view (perspective) or a view width in world
    units (orthographic)."""

    width: int
    height: int
    camera_to_world: Sequence[float]
    fov_x_degrees: Optional[float] = None
    ortho_scale: Optional[float] = None

    @classmethod
    def from_json(cls, path: str) -> "Camera":
        """Reads the camera file the CLI reads (``type``, ``width``, ``height``,
        ``fov_x_deg`` (or ``focal_mm`` and ``sensor_width_mm``) or ``ortho_scale``, ``camera_to_world``)."""
        with open(path, encoding="utf-8") as f:
            j = json.load(f)
        kind = j.get("type", "perspective")
        if kind not in ("perspective", "orthographic"):
            raise ShapecompError(f"{path}: camera type {kind!r} is neither perspective nor orthographic")
        fov = j.get("fov_x_deg")
        if kind == "perspective" and fov is None and "focal_mm" in j:
            fov = math.degrees(2.0 * math.atan(0.5 * float(j["sensor_width_mm"]) / float(j["focal_mm"])))
        return cls(j["width"], j["height"], j["camera_to_world"],
                   fov_x_degrees=fov if kind == "perspective" else None,
                   ortho_scale=j.get("ortho_scale") if kind == "orthographic" else None)

    def to_c(self, lib: Library) -> Any:
        c = lib.camera_default()
        m = np.asarray(self.camera_to_world, dtype=np.float64).reshape(-1)
        if m.size != 16:
            raise ShapecompError(f"camera_to_world: needs 16 values (a 4x4 matrix), got {m.size}")
        if (self.fov_x_degrees is None) == (self.ortho_scale is None):
            raise ShapecompError("camera: give exactly one of fov_x_degrees (perspective) and ortho_scale")
        c.width, c.height = int(self.width), int(self.height)
        if self.fov_x_degrees is not None:
            c.projection = abi.PROJECTION_PERSPECTIVE
            c.fov_x_radians = math.radians(self.fov_x_degrees)
        else:
            c.projection = abi.PROJECTION_ORTHOGRAPHIC
            c.ortho_scale = float(self.ortho_scale)  # type: ignore[arg-type]
        for i, v in enumerate(m):
            c.camera_to_world[i] = float(v)
        return c


_PASS_FIELDS = ("beauty", "diffuse", "diffuse_color", "reflection", "reflection_color", "normal", "id", "ao",
                "reflection_occlusion", "alpha", "depth")


@dataclass
class Passes:
    """One frame's passes, numpy arrays of the same size (``None`` = not rendered).

    ``beauty`` RGB(A); ``normal`` XYZ in ``normal_space`` (``"world"`` needs the camera);
    ``id`` one channel of object ids; ``diffuse`` / ``reflection`` the lighting: with their
    ``*_color`` passes the split form (lighting times colour), without them the totals.
    ``ao`` and ``reflection_occlusion`` one channel each, ``alpha`` the coverage, ``depth``
    the camera distance.
    """

    beauty: Any
    normal: Any
    id: Any = None
    diffuse: Any = None
    diffuse_color: Any = None
    reflection: Any = None
    reflection_color: Any = None
    ao: Any = None
    reflection_occlusion: Any = None
    alpha: Any = None
    depth: Any = None
    normal_space: str = "camera"
    camera: Optional[Camera] = None

    @property
    def shape(self) -> Tuple[int, int]:
        b = np.asarray(self.beauty)
        return int(b.shape[0]), int(b.shape[1])

    def frame(self, lib: Library) -> Tuple[Any, List[Any]]:
        """The C frame over these arrays and the objects that must stay alive with it."""
        f = lib.frame_default()
        keep: List[Any] = []
        for name in _PASS_FIELDS:
            value = getattr(self, name)
            if value is None:
                continue
            arr = _float_image(value, name)
            keep.append(arr)
            setattr(f, name, abi.image(arr, name))
        f.diffuse_form = abi.SHADING_FORM_SPLIT if self.diffuse_color is not None else abi.SHADING_FORM_TOTAL
        f.reflection_form = abi.SHADING_FORM_SPLIT if self.reflection_color is not None else abi.SHADING_FORM_TOTAL
        spaces = {"camera": abi.NORMAL_SPACE_CAMERA, "world": abi.NORMAL_SPACE_WORLD}
        if self.normal_space not in spaces:
            raise ShapecompError(f"normal_space: {self.normal_space!r} is neither 'camera' nor 'world'")
        f.normal_space = spaces[self.normal_space]
        if self.camera is not None:
            cam = self.camera.to_c(lib)
            keep.append(cam)
            f.camera = C.pointer(cam)
        return f, keep


def _set_fields(struct: Any, values: Dict[str, Any], what: str) -> Any:
    """Sets `values` on a C struct by field name; a string picks the header constant
    ``<FIELD>_<VALUE>`` (``reflection_occlusion="residual_fit"``)."""
    names = [n for n, _ in struct._fields_ if n not in ("struct_size", "reserved")]
    for key, value in values.items():
        if key not in names:
            raise TypeError(f"{what} has no option {key!r}; options: {', '.join(names)}")
        if isinstance(value, str):
            constant = f"{key}_{value}".upper()
            if not hasattr(abi, constant):
                choices = sorted(c[len(key) + 1:].lower() for c in abi.HEADER.constants if c.startswith(key.upper() + "_"))
                raise ShapecompError(f"{what}.{key}: {value!r} is not one of {', '.join(choices) or '(no names)'}")
            value = getattr(abi, constant)
        elif isinstance(value, bool):
            value = int(value)
        setattr(struct, key, value)
    return struct


def _report(rep: Any) -> Dict[str, int]:
    return {name: int(getattr(rep, name)) for name, _ in rep._fields_}


def _reconstruct_options(lib: Library, options: Dict[str, Any], keep: List[Any]) -> Any:
    o = lib.reconstruct_options_default()
    ids = options.pop("ids", None)
    if ids is not None:
        arr = (C.c_float * len(ids))(*[float(i) for i in ids])
        keep.append(arr)
        o.id_selection = abi.IDS_LIST
        o.ids = C.cast(arr, C.POINTER(C.c_float))
        o.id_count = len(ids)
    return _set_fields(o, options, "ReconstructOptions")


def _optional_normals(modified_normal: Any, keep: List[Any]) -> Any:
    """The descriptor of optional modified normals (kept alive in `keep`), or None."""
    if modified_normal is None:
        return None
    m = _float_image(modified_normal, "modified_normal", 3)
    keep.append(m)
    return abi.image(m, "modified_normal")


def reconstruct(passes: Passes, modified_normal: Any = None, **options: Any) -> Environments:
    """Reconstructs the lighting of the objects of `passes` (by default those whose
    `modified_normal` differs from ``passes.normal``; ``ids=[...]`` names them).

    Further keywords set the fields of ``ShapecompReconstructOptions`` (see the header):
    ``map_size``, ``sh_order``, ``diffuse_fit="upper_envelope"``, ...
    """
    lib = library()
    frame, keep = passes.frame(lib)
    mod = _optional_normals(modified_normal, keep)
    opts = _reconstruct_options(lib, dict(options), keep)
    return lib.reconstruct(frame, mod, opts)


def _output(shape: Tuple[int, int], out: Optional[np.ndarray], channels: int = 4) -> np.ndarray:
    if out is None:
        return np.zeros(shape + (channels,), np.float32)
    return out


def recomposite(envs: Environments, passes: Passes, modified_normal: Any, out: Optional[np.ndarray] = None,
                **params: Any) -> Tuple[np.ndarray, Dict[str, int]]:
    """Reshades `modified_normal` with the reconstructed lighting and recombines it with
    `passes`: returns the new beauty (RGBA float32, or written into `out`) and the report
    (pixels recomposited, reshaded, left as rendered and why).

    Keywords set the fields of ``ShapecompRecompositeParams``: ``k_diffuse``,
    ``k_reflection``, ``reflection_occlusion="residual_fit"``, ``transport_distance``, ...
    """
    lib = library()
    frame, keep = passes.frame(lib)
    m = _float_image(modified_normal, "modified_normal", 3)
    result = _output(passes.shape, out)
    p = _set_fields(lib.recomposite_params_default(), params, "RecompositeParams")
    rep = lib.recomposite(envs, frame, abi.image(m, "modified_normal"), p, abi.mut_image(result))
    return result, _report(rep)


def relight(envs: Environments, passes: Passes, modified_normal: Any = None, *,
            rotation: Sequence[float] = (0.0, 0.0, 0.0, 1.0), rougher: float = 0.0,
            diffuse_tint: Sequence[float] = (1.0, 1.0, 1.0), reflection_tint: Sequence[float] = (1.0, 1.0, 1.0),
            out: Optional[np.ndarray] = None, **params: Any) -> Tuple[np.ndarray, Dict[str, int]]:
    """Recomposites under edited lighting: turned by the unit quaternion `rotation`
    (x, y, z, w, camera space), the reflection's lobe widened by `rougher` rad², each term
    tinted. Without `modified_normal`, relights the frame's own normals. With the defaults
    it equals :func:`recomposite` bit for bit."""
    lib = library()
    frame, keep = passes.frame(lib)
    mod = _optional_normals(modified_normal, keep)
    edit = lib.lighting_edit_default()
    for i, v in enumerate(rotation):
        edit.rotation[i] = float(v)
    edit.rougher = float(rougher)
    for i in range(3):
        edit.diffuse_tint[i] = float(diffuse_tint[i])
        edit.reflection_tint[i] = float(reflection_tint[i])
    result = _output(passes.shape, out)
    p = _set_fields(lib.recomposite_params_default(), params, "RecompositeParams")
    rep = lib.relight(envs, frame, mod, p, edit, abi.mut_image(result))
    return result, _report(rep)


def preview(envs: Environments, object_id: float, kind: str = "combined", size: int = 256) -> np.ndarray:
    """A LitSphere (``"diffuse"``, ``"reflection"``, ``"combined"``; `size` pixels square)
    or the raw reflection map (``"map"``; 2s x s) of one reconstructed object, RGBA."""
    lib = library()
    constant = f"PREVIEW_{kind.upper()}"
    if not hasattr(abi, constant):
        raise ShapecompError(f"preview kind {kind!r} is not one of diffuse, reflection, combined, map")
    if kind == "map":
        s = envs.map_size(object_id)
        if s == 0:
            raise ShapecompError(f"object id {object_id:g} has no reflection map")
        out = np.zeros((s, 2 * s, 4), np.float32)
    else:
        out = np.zeros((size, size, 4), np.float32)
    lib.check(lib.raw.shapecomp_environments_preview(envs._live(), C.c_float(object_id), getattr(abi, constant),
                                                      C.byref(abi.mut_image(out))), "shapecomp_environments_preview")
    return out


def _edit_output(normal: np.ndarray) -> np.ndarray:
    return np.zeros(normal.shape[:2] + (max(3, normal.shape[2]),), np.float32)


def _optional(a: Any, name: str, keep: List[Any]) -> Any:
    if a is None:
        return None
    arr = _float_image(a, name)
    keep.append(arr)
    return C.byref(abi.image(arr, name))


def emboss(normal: Any, beta: float, mask: Any = None) -> np.ndarray:
    """Camera-space normals embossed: ``n_z <- beta * n_z`` renormalized, beta in (0, 1]
    (smaller deepens the relief). A mask (0..1) blends the edit in."""
    lib, keep = library(), []
    n = _float_image(normal, "normal", 3)
    out = _edit_output(n)
    lib.check(lib.raw.shapecomp_edit_emboss(C.byref(abi.image(n, "normal")), float(beta), _optional(mask, "mask", keep),
                                            C.byref(abi.mut_image(out))), "shapecomp_edit_emboss")
    return out


def bump(normal: Any, height: Any, strength: float, mask: Any = None) -> np.ndarray:
    """Camera-space normals bumped by the gradient of `height` (pixels x `strength`)."""
    lib, keep = library(), []
    n = _float_image(normal, "normal", 3)
    h = _float_image(height, "height")
    out = _edit_output(n)
    lib.check(lib.raw.shapecomp_edit_bump(C.byref(abi.image(n, "normal")), C.byref(abi.image(h, "height")),
                                          float(strength), _optional(mask, "mask", keep), C.byref(abi.mut_image(out))),
              "shapecomp_edit_bump")
    return out


def smooth(normal: Any, depth: Any, radius: int = 4, sigma_space: float = 2.0, sigma_depth: float = 0.02) -> np.ndarray:
    """Camera-space normals smoothed by a bilateral filter guided by `depth` (pixels across
    a relative depth step of more than about `sigma_depth` do not mix)."""
    lib = library()
    n = _float_image(normal, "normal", 3)
    d = _float_image(depth, "depth")
    out = _edit_output(n)
    lib.check(lib.raw.shapecomp_edit_smooth(C.byref(abi.image(n, "normal")), C.byref(abi.image(d, "depth")),
                                            int(radius), float(sigma_space), float(sigma_depth),
                                            C.byref(abi.mut_image(out))), "shapecomp_edit_smooth")
    return out


# Names the dataclass fields of Passes, for readers of this module.
PASS_NAMES: Tuple[str, ...] = tuple(f.name for f in fields(Passes))
