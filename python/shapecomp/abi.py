"""The C ABI of libshapecomp through ctypes, declared from the header the package ships.

Every ``SHAPECOMP_*`` constant of the header is an attribute of this module without its
prefix (``STATUS_OK``, ``PREVIEW_MAP``), every structure a ctypes class without the
``Shapecomp`` prefix (``Camera``, ``Frame``, ``RecompositeParams``), and :class:`Library`
loads the shared library with every function's argument and result types set from its
prototype. The higher-level functions of :mod:`shapecomp` are built on this module; use it
directly for what they do not cover.

The library is the one the package was built with (``libshapecomp.so`` beside this file),
or the file ``SHAPECOMP_LIB`` names.
"""

from __future__ import annotations

import ctypes as C
import os
import shutil
import subprocess
import sys
import tempfile
from typing import Any, Dict, Iterator, List, Optional, Tuple

import numpy as np

from . import _header

HERE = os.path.dirname(os.path.abspath(__file__))
HEADER_PATH = os.path.join(HERE, "shapecomp.h")
LIBRARY_NAME = {"darwin": "libshapecomp.dylib", "win32": "shapecomp.dll"}.get(sys.platform, "libshapecomp.so")

HEADER = _header.read(HEADER_PATH)
globals().update(HEADER.constants)
globals().update(HEADER.structs)

# For type checkers and readers: the names used below (all set from the header above).
STATUS_OK: int
STATUS_BUFFER_TOO_SMALL: int
FORMAT_F32: int
ABI_VERSION: int
Image: Any
MutImage: Any
Camera: Any
Frame: Any
ReconstructOptions: Any
RecompositeParams: Any
RecompositeReport: Any
LightingEdit: Any
ObjectInfo: Any
DirectionalLight: Any


class ShapecompError(RuntimeError):
    """A call failed: the message holds the function, the status name and the library's
    message (which names the buffer, pixel or parameter)."""

    def __init__(self, message: str, status: int = 0):
        super().__init__(message)
        self.status = status


def default_library_path() -> str:
    return os.environ.get("SHAPECOMP_LIB") or os.path.join(HERE, LIBRARY_NAME)


class Library:
    """The loaded library; ``lib.raw`` is the ctypes CDLL with every prototype declared.

    The methods below cover what most callers need and raise :class:`ShapecompError` on
    any status but ``STATUS_OK``.
    """

    def __init__(self, path: Optional[str] = None):
        path = path or default_library_path()
        if not os.path.exists(path):
            raise ShapecompError(f"libshapecomp not found at {path} (set SHAPECOMP_LIB or reinstall the package)")
        raw = C.CDLL(path)
        missing = []
        for name, (restype, argtypes, _) in HEADER.functions.items():
            f = getattr(raw, name, None)
            if f is None:
                missing.append(name)
                continue
            f.restype = restype
            f.argtypes = argtypes
        if missing:
            raise ShapecompError(f"{path} lacks {', '.join(missing)} that the header declares")
        self.raw = raw
        self.lib = raw  # the name the ground-truth harness reads
        self.path = path
        if raw.shapecomp_abi_version() != ABI_VERSION:
            raise ShapecompError(f"{path}: ABI version {raw.shapecomp_abi_version()}, header {ABI_VERSION}")

    def version(self) -> str:
        return self.raw.shapecomp_version().decode()

    def last_error(self) -> str:
        needed = C.c_size_t(0)
        self.raw.shapecomp_last_error(None, 0, C.byref(needed))
        buf = C.create_string_buffer(max(needed.value, 1))
        self.raw.shapecomp_last_error(buf, len(buf), None)
        return buf.value.decode(errors="replace")

    def check(self, status: int, what: str) -> None:
        if status == STATUS_OK:
            return
        name = self.raw.shapecomp_status_name(status).decode()
        raise ShapecompError(f"{what}: {name}: {self.last_error()}", status)

    def _default(self, fn: str, cls: Any) -> Any:
        s = cls()
        self.check(getattr(self.raw, fn)(C.byref(s)), fn)
        return s

    def camera_default(self) -> Any:
        return self._default("shapecomp_camera_default", Camera)

    def frame_default(self) -> Any:
        return self._default("shapecomp_frame_default", Frame)

    def reconstruct_options_default(self) -> Any:
        return self._default("shapecomp_reconstruct_options_default", ReconstructOptions)

    def recomposite_params_default(self) -> Any:
        return self._default("shapecomp_recomposite_params_default", RecompositeParams)

    def lighting_edit_default(self) -> Any:
        return self._default("shapecomp_lighting_edit_default", LightingEdit)

    def reconstruct(self, frame: Any, modified: Any = None, options: Any = None) -> "Environments":
        h = C.c_void_p()
        self.check(self.raw.shapecomp_reconstruct(C.byref(frame), _ref(modified), _ref(options), C.byref(h)),
                   "shapecomp_reconstruct")
        return Environments(self, h)

    def recomposite(self, envs: "Environments", frame: Any, modified: Any, params: Any, out: Any) -> Any:
        rep = RecompositeReport()
        self.check(self.raw.shapecomp_recomposite(envs.handle, C.byref(frame), C.byref(modified), C.byref(params),
                                                  C.byref(out), C.byref(rep)), "shapecomp_recomposite")
        return rep

    def relight(self, envs: "Environments", frame: Any, modified: Any, params: Any, lighting: Any, out: Any) -> Any:
        """shapecomp_relight; `modified` None relights the frame's own normals."""
        rep = RecompositeReport()
        self.check(self.raw.shapecomp_relight(envs.handle, C.byref(frame), _ref(modified), C.byref(params),
                                              C.byref(lighting), C.byref(out), C.byref(rep)), "shapecomp_relight")
        return rep


def _ref(s: Any) -> Any:
    return C.byref(s) if s is not None else None


class Environments:
    """A reconstruction handle, freed by :meth:`close` (or as a context manager, or when
    garbage-collected)."""

    def __init__(self, lib: Library, handle: C.c_void_p):
        self.lib, self.handle = lib, handle

    def __enter__(self) -> "Environments":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001 (interpreter shutdown)
            pass

    def close(self) -> None:
        if getattr(self, "handle", None):
            self.lib.raw.shapecomp_environments_free(self.handle)
            self.handle = None

    def _live(self) -> C.c_void_p:
        if not self.handle:
            raise ShapecompError("the environments were closed")
        return self.handle

    def count(self) -> int:
        n = C.c_size_t()
        self.lib.check(self.lib.raw.shapecomp_environments_count(self._live(), C.byref(n)), "count")
        return n.value

    def id(self, index: int) -> float:
        v = C.c_float()
        self.lib.check(self.lib.raw.shapecomp_environments_id(self._live(), index, C.byref(v)), "id")
        return v.value

    def ids(self) -> List[float]:
        return [self.id(i) for i in range(self.count())]

    def __iter__(self) -> Iterator[float]:
        return iter(self.ids())

    def __len__(self) -> int:
        return self.count()

    def object_info(self, index: int) -> Any:
        info = ObjectInfo()
        self.lib.check(self.lib.raw.shapecomp_environments_object_info(self._live(), index, C.byref(info)),
                       "object_info")
        return info

    def directional_light(self, index: int) -> Optional[Tuple[Tuple[float, float, float], Tuple[float, float, float]]]:
        """The directional light the diffuse fit separated, as (direction toward the light in
        camera space, RGB colour), or None."""
        light = DirectionalLight()
        self.lib.check(self.lib.raw.shapecomp_environments_directional_light(self._live(), index, C.byref(light)),
                       "directional_light")
        if not light.present:
            return None
        return tuple(light.direction), tuple(light.colour)

    def diffuse_sh(self, index: int) -> List[Tuple[float, float, float]]:
        """SH coefficients as a list of (R, G, B) per SH index i = l(l+1) + m."""
        needed = C.c_size_t()
        st = self.lib.raw.shapecomp_environments_diffuse_sh(self._live(), index, None, 0, C.byref(needed))
        if st not in (STATUS_OK, STATUS_BUFFER_TOO_SMALL):
            self.lib.check(st, "diffuse_sh size")
        buf = (C.c_float * needed.value)()
        self.lib.check(self.lib.raw.shapecomp_environments_diffuse_sh(self._live(), index, buf, needed.value, None),
                       "diffuse_sh")
        return [(buf[3 * i], buf[3 * i + 1], buf[3 * i + 2]) for i in range(needed.value // 3)]

    def map_size(self, object_id: float) -> int:
        """Texels per face side of the object's reflection map, 0 without one."""
        s = C.c_uint32()
        self.lib.check(self.lib.raw.shapecomp_environments_map_size(self._live(), C.c_float(object_id), C.byref(s)),
                       "map_size")
        return s.value


def _checked(array: np.ndarray, name: str) -> np.ndarray:
    if not isinstance(array, np.ndarray) or array.dtype != np.float32 or array.ndim != 3:
        got = getattr(array, "dtype", type(array).__name__), getattr(array, "shape", None)
        raise ShapecompError(f"{name}: needs a float32 array of shape (height, width, channels), got {got}")
    if (array.shape[2] > 1 and array.strides[2] != 4) or array.strides[1] != 4 * array.shape[2]:
        raise ShapecompError(f"{name}: pixels must be interleaved float32 samples (use np.ascontiguousarray)")
    return array


def image(array: np.ndarray, name: str = "image") -> Any:
    """A read-only descriptor of a float32 (h, w, c) array with interleaved pixels (any row
    stride, negative too). The caller keeps the array alive while the descriptor is used."""
    a = _checked(array, name)
    h, w, c = a.shape
    return Image(C.cast(C.c_void_p(a.ctypes.data), C.POINTER(C.c_float)), w, h, a.strides[0], c, FORMAT_F32)


def mut_image(array: np.ndarray, name: str = "out") -> Any:
    """A writable descriptor of a float32 (h, w, c) array (see :func:`image`)."""
    a = _checked(array, name)
    if not a.flags.writeable:
        raise ShapecompError(f"{name}: the array is read-only")
    h, w, c = a.shape
    return MutImage(C.cast(C.c_void_p(a.ctypes.data), C.POINTER(C.c_float)), w, h, a.strides[0], c, FORMAT_F32)


def check_layout(lib: Library, header: Optional[str] = None, cc: Optional[str] = None) -> str:
    """Checks the ctypes structures against the library and, with a C compiler, against
    the header compiled by it (every struct size and field offset). Raises on a mismatch;
    returns what was checked."""
    header = header or HEADER_PATH
    done = []
    versioned = 0
    for short, cls in HEADER.structs.items():
        fn = f"shapecomp_{_snake(short)}_default"
        if hasattr(lib.raw, fn) and any(f == "struct_size" for f, _ in cls._fields_):
            got = lib._default(fn, cls).struct_size
            if got != C.sizeof(cls):
                raise ShapecompError(f"{short}: library struct_size {got}, ctypes {C.sizeof(cls)}")
            versioned += 1
    done.append(f"struct_size of {versioned} versioned structs")
    cc = cc or shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc") or shutil.which("clang")
    if cc is None:
        return done[0] + " (no C compiler: field offsets not checked)"
    lines = ["#include <stdio.h>", "#include <stddef.h>", f'#include "{os.path.abspath(header)}"', "int main(void) {"]
    expected: List[Tuple[str, int]] = []
    for short, cls in HEADER.structs.items():
        cname = HEADER.c_names[short]
        lines.append(f'printf("%zu\\n", sizeof({cname}));')
        expected.append((f"sizeof({cname})", C.sizeof(cls)))
        for fname, _ in cls._fields_:
            lines.append(f'printf("%zu\\n", offsetof({cname}, {fname}));')
            expected.append((f"offsetof({cname}, {fname})", getattr(cls, fname).offset))
    lines += ["return 0;", "}"]
    with tempfile.TemporaryDirectory() as d:
        src, exe = os.path.join(d, "layout.c"), os.path.join(d, "layout")
        with open(src, "w") as f:
            f.write("\n".join(lines))
        subprocess.run([cc, "-std=c99", "-o", exe, src], check=True)
        got = subprocess.run([exe], check=True, capture_output=True, text=True).stdout.split()
    if len(got) != len(expected):
        raise ShapecompError(f"layout program printed {len(got)} values, expected {len(expected)}")
    for (what, want), g in zip(expected, got):
        if int(g) != want:
            raise ShapecompError(f"{what}: header {g}, ctypes {want}")
    return done[0] + f", and {len(expected)} sizes/offsets against the header compiled by {os.path.basename(cc)}"


def _snake(camel: str) -> str:
    out = []
    for i, ch in enumerate(camel):
        if ch.isupper() and i:
            out.append("_")
        out.append(ch.lower())
    return "".join(out)


def functions() -> Dict[str, Tuple[Any, List[Any], List[str]]]:
    """The header's prototypes: name -> (restype, argtypes, argument names)."""
    return dict(HEADER.functions)
