"""Tests of the Python package: the declarations read from the header against the compiler
and the library, the numpy API on analytic inputs and on the repository's sample render
(tests/data/sample, read through OpenImageIO), and, when ``SHAPECOMP_CLI`` names the
shapecomp binary, the same frame recomposited by the CLI, compared byte for byte.

Run: ``python -m unittest discover -s python/tests`` (the package installed with [exr]).
"""

import ctypes as C
import os
import re
import subprocess
import tempfile
import unittest

import numpy as np

import shapecomp
from shapecomp import abi, exr

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SAMPLE = os.path.join(REPO, "tests", "data", "sample")


def bits(a):
    return np.ascontiguousarray(a, dtype=np.float32).view(np.uint32)


def srgb(x):
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def sphere_normals(w=33, h=25):
    """Camera-space normals of a sphere, background zero."""
    u = (np.arange(w) + 0.5) / w * 2 - 1
    v = 1 - (np.arange(h) + 0.5) / h * 2
    uu, vv = np.meshgrid(u, v)
    r2 = uu ** 2 + vv ** 2
    n = np.stack([uu, vv, np.sqrt(np.maximum(1 - r2, 0))], -1)
    n[r2 >= 0.9] = 0
    return n.astype(np.float32)


class Header(unittest.TestCase):
    def test_every_prototype_and_constant_of_the_header_is_declared(self):
        with open(abi.HEADER_PATH) as f:
            text = f.read()
        prototypes = set(re.findall(r"\b(shapecomp_\w+)\(", re.sub(r"/\*.*?\*/", "", text, flags=re.S)))
        self.assertEqual(prototypes, set(abi.functions()))
        self.assertGreaterEqual(len(prototypes), 30)
        defines = re.findall(r"^#define SHAPECOMP_(\w+) (\d+)$", text, flags=re.M)
        self.assertTrue(defines)
        for name, value in defines:
            self.assertEqual(getattr(abi, name), int(value), name)
        self.assertEqual(abi.HEADER.functions["shapecomp_status_name"][0], C.c_char_p)

    def test_struct_layouts_match_the_compiler_and_the_library(self):
        what = abi.check_layout(shapecomp.library())
        self.assertIn("sizes/offsets against the header", what)

    def test_the_packaged_header_is_the_repository_s(self):
        with open(abi.HEADER_PATH) as a, open(os.path.join(REPO, "include", "shapecomp.h")) as b:
            self.assertEqual(a.read(), b.read(), "reinstall the package: its header is not the repository's")

    def test_a_declaration_the_parser_does_not_know_fails_loudly(self):
        from shapecomp import _header
        with self.assertRaisesRegex(_header.HeaderError, "unknown type.*Widget"):
            _header.parse("typedef struct ShapecompX {\n    struct Widget w;\n} ShapecompX;\n")


class Edits(unittest.TestCase):
    def test_emboss_of_one_keeps_the_normals_and_smaller_beta_tilts_them(self):
        n = sphere_normals()
        np.testing.assert_array_equal(bits(shapecomp.emboss(n, 1.0)), bits(n))
        e = shapecomp.emboss(n, 0.5)
        surface = np.linalg.norm(n, axis=-1) > 0
        self.assertTrue(np.all(e[surface][:, 2] <= n[surface][:, 2] + 1e-6))
        np.testing.assert_allclose(np.linalg.norm(e[surface], axis=-1), 1.0, atol=1e-6)
        np.testing.assert_array_equal(e[~surface], 0.0)

    def test_bump_of_a_ramp_tilts_a_facing_plane_by_its_slope(self):
        h, w = 9, 12
        plane = np.zeros((h, w, 3), np.float32)
        plane[..., 2] = 1
        ramp = np.tile(np.arange(w, dtype=np.float32) * 0.25, (h, 1))
        out = shapecomp.bump(plane, ramp, 2.0)
        want = np.array([-0.5, 0.0, 1.0]) / np.sqrt(1.25)  # n - s * (dh/dx, -dh/dy, 0), normalized
        np.testing.assert_allclose(out, np.broadcast_to(want, out.shape), atol=1e-6)
        mask = np.zeros((h, w), np.float32)
        np.testing.assert_array_equal(bits(shapecomp.bump(plane, ramp, 2.0, mask=mask)), bits(plane))

    def test_smooth_keeps_a_constant_field(self):
        n = np.zeros((10, 10, 3), np.float32)
        n[...] = np.array([0.6, 0.0, 0.8], np.float32)
        out = shapecomp.smooth(n, np.full((10, 10), 3.0, np.float32), radius=2)
        np.testing.assert_allclose(out, n, atol=1e-6)

    def test_bad_parameters_raise_naming_them(self):
        n = sphere_normals()
        with self.assertRaisesRegex(shapecomp.ShapecompError, "beta"):
            shapecomp.emboss(n, 1.5)
        with self.assertRaisesRegex(shapecomp.ShapecompError, "height"):
            shapecomp.bump(n, np.zeros((3, 3), np.float32), 1.0)
        with self.assertRaisesRegex(shapecomp.ShapecompError, "sigma_depth"):
            shapecomp.smooth(n, np.ones(n.shape[:2], np.float32), sigma_depth=0.0)
        with self.assertRaisesRegex(shapecomp.ShapecompError, "normal: needs at least 3"):
            shapecomp.emboss(n[..., :2], 0.5)


class SampleScene(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.camera = shapecomp.Camera.from_json(os.path.join(SAMPLE, "camera.json"))
        cls.passes = exr.read_blender(os.path.join(SAMPLE, "passes.exr"), camera=cls.camera)
        cls.bumped = exr.read_blender(os.path.join(SAMPLE, "bumped.exr"), camera=cls.camera)
        cls.edited = np.any(cls.passes.normal != cls.bumped.normal, axis=-1)

    def test_the_reshaded_edit_is_closer_to_the_re_render_than_the_render_and_the_rest_is_untouched(self):
        with shapecomp.reconstruct(self.passes, self.bumped.normal) as envs:
            self.assertEqual(envs.ids(), [1.0, 3.0])  # the sphere and the torus were bumped
            out, report = shapecomp.recomposite(envs, self.passes, self.bumped.normal)
        self.assertGreater(report["reshaded"], 7000)
        self.assertTrue(np.isfinite(out).all())
        beauty = self.passes.beauty
        np.testing.assert_array_equal(bits(out[~self.edited]), bits(beauty[~self.edited]))
        e = self.edited
        truth = self.bumped.beauty[..., :3]
        rmse = lambda a: float(np.sqrt(np.mean((srgb(a[..., :3][e]) - srgb(truth[e])) ** 2)))  # noqa: E731
        ours, before = rmse(out), rmse(beauty)
        self.assertLess(ours, 0.6 * before, f"RMSE ours {ours:.4f}, doing nothing {before:.4f}")

    def test_identity_edits_return_the_beauty_bit_for_bit(self):
        with shapecomp.reconstruct(self.passes, self.bumped.normal) as envs:
            same, report = shapecomp.recomposite(envs, self.passes, self.passes.normal)
            relit, _ = shapecomp.relight(envs, self.passes, self.bumped.normal)
            plain, _ = shapecomp.recomposite(envs, self.passes, self.bumped.normal)
        np.testing.assert_array_equal(bits(same), bits(self.passes.beauty))
        self.assertEqual(report["reshaded"], 0)
        np.testing.assert_array_equal(bits(relit), bits(plain))

    def test_relighting_changes_only_the_reconstructed_objects(self):
        ids = self.passes.id[..., 0]
        with shapecomp.reconstruct(self.passes, ids=[1]) as envs:
            turned, _ = shapecomp.relight(envs, self.passes, rotation=(0.0, 0.2588, 0.0, 0.9659),
                                          reflection_tint=(1.0, 0.5, 0.5))
        np.testing.assert_array_equal(bits(turned[ids != 1]), bits(self.passes.beauty[ids != 1]))
        self.assertGreater(float(np.abs(turned[ids == 1] - self.passes.beauty[ids == 1]).mean()), 1e-3)

    def test_options_and_params_by_name(self):
        with shapecomp.reconstruct(self.passes, self.bumped.normal, map_size=64, diffuse_fit="upper_envelope") as envs:
            self.assertEqual(envs.map_size(1.0), 64)
            a, _ = shapecomp.recomposite(envs, self.passes, self.bumped.normal, reflection_occlusion="blend",
                                         k_reflection=0.5)
            b, _ = shapecomp.recomposite(envs, self.passes, self.bumped.normal)
            self.assertGreater(float(np.abs(a - b).max()), 0.0)
            with self.assertRaisesRegex(TypeError, "no option 'k_refl'.*k_reflection"):
                shapecomp.recomposite(envs, self.passes, self.bumped.normal, k_refl=0.5)
            with self.assertRaisesRegex(shapecomp.ShapecompError, "'sideways' is not one of.*residual_fit"):
                shapecomp.recomposite(envs, self.passes, self.bumped.normal, reflection_occlusion="sideways")
            for kind, shape in (("diffuse", (64, 64, 4)), ("combined", (64, 64, 4)), ("map", (64, 128, 4))):
                p = shapecomp.preview(envs, 1.0, kind, 64)
                self.assertEqual(p.shape, shape)
                self.assertTrue(np.isfinite(p).all() and p[..., :3].max() > 0, kind)

    def test_bad_buffers_raise_naming_the_buffer(self):
        broken = shapecomp.Passes(**{**self.passes.__dict__, "id": self.passes.id[:10]})
        with self.assertRaisesRegex(shapecomp.ShapecompError, "'id'"):
            shapecomp.reconstruct(broken, self.bumped.normal)
        with self.assertRaisesRegex(shapecomp.ShapecompError, "modified_normal"):
            shapecomp.reconstruct(self.passes, self.bumped.normal[:, :5])
        nan = self.bumped.normal.copy()
        with shapecomp.reconstruct(self.passes, nan) as envs:
            nan[120, 150] = np.nan
            out, report = shapecomp.recomposite(envs, self.passes, nan)
            self.assertTrue(np.isfinite(out).all())

    @unittest.skipUnless(os.environ.get("SHAPECOMP_CLI"), "SHAPECOMP_CLI names no shapecomp binary")
    def test_the_cli_gives_the_same_bytes(self):
        with tempfile.TemporaryDirectory() as d:
            out = os.path.join(d, "out.exr")
            subprocess.run([os.environ["SHAPECOMP_CLI"], "recomposite", os.path.join(SAMPLE, "passes.exr"),
                            "--modified", os.path.join(SAMPLE, "bumped.exr"),
                            "--camera", os.path.join(SAMPLE, "camera.json"), "-o", out],
                           check=True, capture_output=True)
            ch = exr.read_channels(out)
        cli = exr.stack(ch, ["R", "G", "B", "A"])
        with shapecomp.reconstruct(self.passes, self.bumped.normal) as envs:
            ours, _ = shapecomp.recomposite(envs, self.passes, self.bumped.normal)
        np.testing.assert_array_equal(bits(ours), bits(cli))


if __name__ == "__main__":
    unittest.main()
