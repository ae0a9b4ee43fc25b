#!/usr/bin/env python3
"""Render shapecomp's ground-truth scene suite with Blender Cycles.

Eleven scenes at 384x288, each rendered twice from the same scene, camera, seed and sample
count:

* ``passes.exr`` -- the scene as modelled;
* ``bumped.exr`` -- the same scene with a shader-level 3D bump (Cycles Bump node fed by a
  procedural texture in object coordinates) on some objects. Geometry is unchanged, so
  IndexOB, Depth, Position, AO and Alpha are passes.exr's and not stored again; its Normal
  pass is the modified normal buffer, its Combined the ground truth of a reshading;

plus ``camera.json`` (format of tests/data/sample/camera.json) per scene and one
``README.md`` for the suite.

Scenes (IndexOB in brackets; the ground or table is always the last index):

==========  ================================================================================
sphere      glossy white-blue dielectric sphere [1, bumped] on a grey checker ground [2]
suzanne     subdivided red plastic Suzanne [1, bumped], ground [2]
vase        lathe vase (revolved profile), glazed green ceramic [1, bumped with rings], ground [2]
tabletop    gold sphere [1, bumped], red bevelled cube [2], glossy teal cylinder [3, bumped],
            matte cream torus [4], glossy table top [5]: objects reflect each other
textured    sphere with a spatially varying albedo (brick texture) [1, bumped], ground [2]
mirror      near-mirror silver torus (metallic, roughness 0.03) [1, bumped], ground [2]
small       the red Suzanne at about 500 pixels [1, bumped], ground [2]
flat        thin glossy disc (radius 1, depth 0.02) seen from 35 degrees up: its flat-shaded
            top face is one normal [1, bumped]; a 2.2 x 2.2 ground tile [2]
roughmetal  rough copper torus (metallic, roughness 0.45) [1, bumped], ground [2]
coated      the lathe vase with a clear coat (weight 1, roughness 0.05) over a rough red base
            [1, bumped: Normal and Coat Normal], ground [2]
glints      sharp dark-blue dielectric sphere (roughness 0.05) [1, bumped with Voronoi
            dimples about 7 px across: sun glints on the dents], ground [2]
==========  ================================================================================

The five newer scenes look from low down and slightly upwards (most of the frame is sky):
the bytes of the files are the Monte Carlo noise of the surfaces' passes.

Lighting (all scenes): a procedural HDR world built here from shader nodes -- a Nishita
single-scattering sky (sun disc off, strength 0.15) plus a ring of bright rectangular
"softbox" panels (a 3D checker on the direction, masked to elevations 8-40 degrees,
radiance 1.2) -- and a sun lamp (2 W/m^2, 3 degrees wide) for a sharp shadow and highlight.
Reflections of the panels give the glossy and mirror objects sharp structure.

Passes: those of tools/render_sample.py (same render settings, same channel names
``ViewLayer.<pass>.<channel>``), rewritten after Blender with OpenImageIO into one
single-part EXR per file, lossless (ZIP level 9, or ZIPS/PIZ if smaller), keeping only the
channels the harness reads (see PASSES_CHANNELS, BUMPED_CHANNELS): the light passes and
Combined half as Blender writes them, Normal and Object Index float32, AO (R), Alpha,
ReflOcc, ReflVis, Depth and Position half (Depth on the sky is clamped from 1e10 to 65504,
the largest half). The Environment pass is dropped (0 wherever Alpha = 1).

Combined is DENOISED in both files (as a production beauty is): Cycles' OpenImageDenoise
on the final image (denoiser OPENIMAGEDENOISE, albedo + normal guiding, prefilter ACCURATE,
quality HIGH, CPU), Blender's defaults with ``use_denoising`` on. Every other pass (light
passes, Normal, Object Index, AO, Depth, Position, the AOVs) stays the noisy per-sample
average: Cycles denoises Combined only (checked on ``small``: all other passes bit-identical
to a render without denoising, same seed). So Combined is no longer exactly the sum of the
light passes: the identity Combined = (DiffDir+DiffInd)*DiffCol + (GlossDir+GlossInd)*GlossCol
+ Env holds for Blender's noisy Combined (its "Noisy Image" pass, measured on Blender's own
file, then dropped), and README.md reports the mean absolute and relative difference
|denoised Combined - sum of passes| per file instead. ``--no-denoise`` gives the old noisy
Combined. The custom channels:

* ``Alpha.X`` -- surface coverage (1 on surfaces, 0 on sky, fractional at silhouettes);
* ``ReflOcc.X`` -- reflection occlusion "AO about R": 1 = reflected rays escape to the
  environment, 0 = they hit the scene, 0 on sky. An Ambient Occlusion shader node (distance
  50, 8 samples, only-local off) whose normal is the mirror reflection vector of the shading
  normal (so it follows the bump): it integrates a cosine hemisphere around r, not the
  glossy lobe, and so approximates the escaping fraction (a lone sphere reads about 0.75
  where r points up, 0.5 where r grazes the horizon);
* ``ReflVis.X`` (passes.exr only) -- reflection occlusion "lobe visibility": the fraction of
  the glossy lobe whose rays escape to the environment. From a second render of the same
  scene and camera (REFLVIS_SAMPLES samples, seed 0) with the world a constant white of
  radiance 1, no lamp, one bounce and only the Glossy passes: the first glossy bounce's
  world hits (and the world's light samples) go to Glossy Direct, its hits on the scene to
  Glossy Indirect, so sum(GlossDir * GlossCol) / sum(GlossCol) over RGB is the escaping
  fraction; clipped to [0, 1] (the estimate is noisy: about +-0.05 per pixel where the
  lobe escapes whole), 1 where GlossCol < 1e-4 (sky, no glossy lobe).

Run (22 renders plus 11 ReflVis renders, about 24 minutes on a 2-core machine)::

    /work/venv-bpy/bin/python tools/scenes.py --out tests/data/scenes [--samples 256]
        [--reflvis-samples 128] [--only sphere,vase [--readme] [--stats /tmp/stats.json]]
        [--preview-dir /tmp/scene_previews] [--no-denoise]

(the bpy venv also needs ``openimageio``; bpy 5.0.1 wants numpy < 2, so install
``numpy==1.26.4`` after ``openimageio==3.2.2.0``).

Deterministic: fixed seed 0, no adaptive sampling, fixed sample count, OIDN on the CPU
(deterministic), no random numbers in the scene construction, no date in the EXR headers. Reruns give the same
pixels up to last-bit float differences in a few pixels (Cycles/Embree scene build).
"""

import argparse
import math
import os
import sys
import time

import bpy
from mathutils import Vector

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import render_sample as rs  # noqa: E402  (render settings and camera JSON are shared)

WIDTH, HEIGHT = 384, 288
DEFAULT_SAMPLES = 256
REFLVIS_SAMPLES = 128
SMALL_DISTANCE = 6.8
FLAT_TILE = 2.2  # the flat disc lies on a 2.2 x 2.2 ground tile (the world below the horizon around it)
AOVS = True  # False while building the lobe-visibility (ReflVis) render
DENOISE = True  # OIDN on Combined of passes.exr and bumped.exr (not the ReflVis render); --no-denoise
LENS_MM = 40.0
SENSOR_WIDTH_MM = 36.0
SUN_ELEV_DEG = 42.0
SUN_AZ_DEG = 235.0
SUN_STRENGTH = 2.0
SUN_ANGLE_DEG = 3.0
SKY_STRENGTH = 0.15
PANEL_RADIANCE = 1.2


# ----------------------------------------------------------------------------
# materials
# ----------------------------------------------------------------------------

def make_material(name, base, metallic, roughness, spec_level=0.5, albedo=None, bump=None, coat=None):
    """Principled BSDF with the Alpha and ReflOcc AOVs.

    albedo: None, ("checker", c1, c2, scale) or ("brick", c1, c2, mortar, scale): a
    procedural base colour in object coordinates.
    bump: None or dict(kind="noise"|"wave"|"dimples", scale, strength, distance[, detail]): a
    procedural height in object coordinates through a Bump node into the BSDF normal (and
    the coat normal, and the reflection vector of ReflOcc). "dimples": the squared Voronoi F1
    distance, a paraboloid dent around every feature point.
    coat: None or dict(roughness[, ior]): a clear coat of weight 1 over the base.
    Without AOVS (the lobe-visibility render) the AOV outputs are left out.
    """
    mat = bpy.data.materials.new(name)
    nt = mat.node_tree
    nodes, links = nt.nodes, nt.links
    p = nodes["Principled BSDF"]
    out = nodes["Material Output"]
    p.inputs["Base Color"].default_value = (*base, 1.0)
    p.inputs["Metallic"].default_value = metallic
    p.inputs["Roughness"].default_value = roughness
    p.inputs["IOR"].default_value = 1.5
    p.inputs["Specular IOR Level"].default_value = spec_level
    p.inputs["Emission Strength"].default_value = 0.0
    for w in ("Transmission Weight", "Subsurface Weight", "Coat Weight", "Sheen Weight"):
        p.inputs[w].default_value = 0.0
    if coat is not None:
        p.inputs["Coat Weight"].default_value = 1.0
        p.inputs["Coat Roughness"].default_value = coat["roughness"]
        p.inputs["Coat IOR"].default_value = coat.get("ior", 1.5)
        p.inputs["Coat Tint"].default_value = (1.0, 1.0, 1.0, 1.0)
    texco = nodes.new("ShaderNodeTexCoord")
    geom = nodes.new("ShaderNodeNewGeometry")

    if albedo is not None:
        if albedo[0] == "checker":
            _, c1, c2, scale = albedo
            tex = nodes.new("ShaderNodeTexChecker")
            tex.inputs["Color1"].default_value = (*c1, 1.0)
            tex.inputs["Color2"].default_value = (*c2, 1.0)
            tex.inputs["Scale"].default_value = scale
        else:
            _, c1, c2, mortar, scale = albedo
            tex = nodes.new("ShaderNodeTexBrick")
            tex.inputs["Color1"].default_value = (*c1, 1.0)
            tex.inputs["Color2"].default_value = (*c2, 1.0)
            tex.inputs["Mortar"].default_value = (*mortar, 1.0)
            tex.inputs["Scale"].default_value = scale
            tex.inputs["Mortar Size"].default_value = 0.03
        links.new(texco.outputs["Object"], tex.inputs["Vector"])
        links.new(tex.outputs["Color"], p.inputs["Base Color"])

    normal_socket = geom.outputs["Normal"]
    if bump is not None:
        if bump["kind"] == "noise":
            h = nodes.new("ShaderNodeTexNoise")
            h.noise_dimensions = "3D"
            h.inputs["Scale"].default_value = bump["scale"]
            h.inputs["Detail"].default_value = bump.get("detail", 2.0)
            h.inputs["Roughness"].default_value = 0.5
            h.inputs["Distortion"].default_value = 0.0
            height = h.outputs["Factor"]
        elif bump["kind"] == "dimples":
            # Small dents: the squared distance to the nearest Voronoi feature point.
            v = nodes.new("ShaderNodeTexVoronoi")
            v.voronoi_dimensions = "3D"
            v.feature = "F1"
            v.distance = "EUCLIDEAN"
            v.inputs["Scale"].default_value = bump["scale"]
            v.inputs["Randomness"].default_value = 1.0
            h = nodes.new("ShaderNodeMath")
            h.operation = "MULTIPLY"
            links.new(v.outputs["Distance"], h.inputs[0])
            links.new(v.outputs["Distance"], h.inputs[1])
            height = h.outputs["Value"]
            h = v  # its Vector input takes the object coordinates below
        else:
            # Rings along the object's z axis: sharp, regular structure.
            h = nodes.new("ShaderNodeTexWave")
            h.wave_type = "BANDS"
            h.bands_direction = "Z"
            h.wave_profile = "SIN"
            h.inputs["Scale"].default_value = bump["scale"]
            h.inputs["Distortion"].default_value = 0.0
            h.inputs["Detail"].default_value = 0.0
            height = h.outputs["Fac"]
        links.new(texco.outputs["Object"], h.inputs["Vector"])
        bn = nodes.new("ShaderNodeBump")
        bn.inputs["Strength"].default_value = bump["strength"]
        bn.inputs["Distance"].default_value = bump["distance"]
        links.new(height, bn.inputs["Height"])
        links.new(bn.outputs["Normal"], p.inputs["Normal"])
        if coat is not None:
            links.new(bn.outputs["Normal"], p.inputs["Coat Normal"])
        normal_socket = bn.outputs["Normal"]
    links.new(p.outputs["BSDF"], out.inputs["Surface"])
    if not AOVS:
        return mat

    # ReflOcc: AO around r = reflect(-I, N) (Geometry.Incoming points to the eye).
    neg_i = nodes.new("ShaderNodeVectorMath")
    neg_i.operation = "SCALE"
    neg_i.inputs["Scale"].default_value = -1.0
    links.new(geom.outputs["Incoming"], neg_i.inputs[0])
    refl = nodes.new("ShaderNodeVectorMath")
    refl.operation = "REFLECT"
    links.new(neg_i.outputs["Vector"], refl.inputs[0])
    links.new(normal_socket, refl.inputs[1])
    ao = nodes.new("ShaderNodeAmbientOcclusion")
    ao.samples = 8
    ao.only_local = False
    ao.inside = False
    ao.inputs["Distance"].default_value = 50.0
    links.new(refl.outputs["Vector"], ao.inputs["Normal"])
    aov_r = nodes.new("ShaderNodeOutputAOV")
    aov_r.aov_name = "ReflOcc"
    links.new(ao.outputs["AO"], aov_r.inputs["Value"])
    aov_a = nodes.new("ShaderNodeOutputAOV")
    aov_a.aov_name = "Alpha"
    aov_a.inputs["Value"].default_value = 1.0
    return mat


# ----------------------------------------------------------------------------
# geometry
# ----------------------------------------------------------------------------

def finish(obj, name, index, mat, smooth=True):
    obj.name = name
    obj.pass_index = index
    if smooth:
        for poly in obj.data.polygons:
            poly.use_smooth = True
    obj.data.materials.append(mat)
    return obj


def add_sphere(name, index, mat, radius, loc):
    bpy.ops.mesh.primitive_uv_sphere_add(segments=96, ring_count=48, radius=radius, location=loc)
    return finish(bpy.context.active_object, name, index, mat)


def add_ground(index, mat, z=0.0, size=400.0):
    bpy.ops.mesh.primitive_plane_add(size=size, location=(0.0, 0.0, z))
    return finish(bpy.context.active_object, "Ground", index, mat, smooth=False)


def add_vase(name, index, mat, loc, segments=96, rings=64):
    """A closed-bottom lathe: the profile r(t), t in [0, 1] from foot to lip, revolved."""
    height = 1.6

    def radius(t):
        return 0.30 + 0.22 * math.sin(math.pi * (0.15 + 0.95 * t)) ** 2 - 0.12 * t + 0.10 * t ** 6

    verts, faces = [], []
    for j in range(rings + 1):
        t = j / rings
        r = radius(t)
        for i in range(segments):
            a = 2 * math.pi * i / segments
            verts.append((r * math.cos(a), r * math.sin(a), height * t))
    for j in range(rings):
        for i in range(segments):
            a, b = j * segments + i, j * segments + (i + 1) % segments
            faces.append((a, b, b + segments, a + segments))
    centre = len(verts)
    verts.append((0.0, 0.0, 0.0))
    faces.extend((centre, (i + 1) % segments, i) for i in range(segments))
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts, [], faces)
    mesh.update()
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    obj.location = loc
    return finish(obj, name, index, mat)


def ground_material(bump=None):
    return make_material("GroundChecker", (0.4, 0.4, 0.4), 0.0, 0.40, spec_level=0.3,
                         albedo=("checker", (0.20, 0.20, 0.20), (0.45, 0.45, 0.45), 1.0), bump=bump)


# Per scene: build(bumped) adds the objects and returns (camera target, distance, azimuth
# deg, elevation deg); OBJECTS lists (IndexOB, name, material, bumped) for the README.

def scene_sphere(bumped):
    b = dict(kind="noise", scale=5.0, strength=0.35, distance=0.1) if bumped else None
    add_sphere("Sphere", 1, make_material("GlossyBlue", (0.25, 0.35, 0.60), 0.0, 0.12, 0.6, bump=b),
               0.9, (0, 0, 0.9))
    add_ground(2, ground_material())
    return (0, 0, 0.8), 5.2, -60.0, 14.0


def add_red_suzanne(size, bumped):
    """A subdivided red plastic Suzanne of `size` (IndexOB 1) standing on the ground."""
    b = dict(kind="noise", scale=6.0, strength=0.4, distance=0.1) if bumped else None
    bpy.ops.mesh.primitive_monkey_add(size=size, location=(0, 0, size / 2),
                                      rotation=(math.radians(-8), 0, math.radians(-70)))
    suz = bpy.context.active_object
    mod = suz.modifiers.new("Subsurf", "SUBSURF")
    mod.levels = mod.render_levels = 2
    finish(suz, "Suzanne", 1, make_material("RedPlastic", (0.70, 0.06, 0.04), 0.0, 0.28, 0.5, bump=b))


def scene_suzanne(bumped):
    add_red_suzanne(1.8, bumped)
    add_ground(2, ground_material())
    return (0, 0, 0.85), 4.6, -70.0, 12.0


def scene_vase(bumped):
    b = dict(kind="wave", scale=1.0, strength=0.3, distance=0.45) if bumped else None
    add_vase("Vase", 1, make_material("GreenGlaze", (0.12, 0.45, 0.25), 0.0, 0.15, 0.6, bump=b), (0, 0, 0))
    add_ground(2, ground_material())
    return (0, 0, 0.8), 4.6, -55.0, 16.0


def scene_tabletop(bumped):
    bs = dict(kind="noise", scale=5.0, strength=0.35, distance=0.1) if bumped else None
    bc = dict(kind="noise", scale=8.0, strength=0.4, distance=0.1) if bumped else None
    add_sphere("GoldSphere", 1, make_material("Gold", (0.90, 0.66, 0.32), 1.0, 0.15, bump=bs),
               0.55, (-0.75, -0.2, 0.55))
    bpy.ops.mesh.primitive_cube_add(size=0.8, location=(0.55, -0.65, 0.4), rotation=(0, 0, math.radians(25)))
    cube = bpy.context.active_object
    bev = cube.modifiers.new("Bevel", "BEVEL")
    bev.width = 0.08
    bev.segments = 4
    finish(cube, "Cube", 2, make_material("RedPlastic", (0.65, 0.08, 0.05), 0.0, 0.3, 0.5))
    bpy.ops.mesh.primitive_cylinder_add(vertices=96, radius=0.35, depth=1.1, location=(0.55, 0.75, 0.55))
    cyl = bpy.context.active_object
    finish(cyl, "Cylinder", 3, make_material("TealGloss", (0.05, 0.35, 0.40), 0.0, 0.1, 0.7, bump=bc))
    cyl.data.polygons.foreach_set("use_smooth", [len(p.vertices) == 4 for p in cyl.data.polygons])
    bpy.ops.mesh.primitive_torus_add(major_segments=96, minor_segments=32, major_radius=0.38, minor_radius=0.13,
                                     location=(-0.55, 0.95, 0.13))
    finish(bpy.context.active_object, "Torus", 4, make_material("CreamMatte", (0.80, 0.72, 0.55), 0.0, 0.6, 0.2))
    add_ground(5, make_material("Table", (0.35, 0.22, 0.12), 0.0, 0.15, 0.5,
                                albedo=("checker", (0.30, 0.18, 0.09), (0.42, 0.28, 0.15), 2.0)))
    return (0, 0.1, 0.45), 4.8, -62.0, 22.0


def scene_textured(bumped):
    b = dict(kind="noise", scale=4.0, strength=0.4, distance=0.1, detail=3.0) if bumped else None
    add_sphere("BrickSphere", 1, make_material(
        "Brick", (0.6, 0.3, 0.2), 0.0, 0.35, 0.4,
        albedo=("brick", (0.62, 0.22, 0.12), (0.35, 0.30, 0.55), (0.85, 0.82, 0.75), 2.5), bump=b),
        0.9, (0, 0, 0.9))
    add_ground(2, ground_material())
    return (0, 0, 0.8), 5.2, -40.0, 18.0


def scene_mirror(bumped):
    b = dict(kind="noise", scale=4.0, strength=0.2, distance=0.1) if bumped else None
    bpy.ops.mesh.primitive_torus_add(major_segments=128, minor_segments=48, major_radius=0.7, minor_radius=0.3,
                                     location=(0, 0, 0.95), rotation=(math.radians(70), 0, math.radians(-30)))
    finish(bpy.context.active_object, "MirrorTorus", 1, make_material("Silver", (0.95, 0.95, 0.95), 1.0, 0.03,
                                                                      bump=b))
    add_ground(2, ground_material())
    return (0, 0, 0.9), 5.0, -65.0, 12.0


# The new scenes look from low down, slightly upwards, so that most of the frame is sky: the
# Monte Carlo noise of the ground's passes is what the files' bytes are made of.

def low_view(obj, horizontal, az_deg, height, pitch_up_deg):
    """(target, distance, azimuth, elevation) of a camera `horizontal` units from `obj` (in
    azimuth az_deg), at height `height`, looking `pitch_up_deg` above the horizontal."""
    t = horizontal * math.tan(math.radians(pitch_up_deg))
    return ((obj[0], obj[1], height + t), horizontal / math.cos(math.radians(pitch_up_deg)), az_deg,
            -pitch_up_deg)


def scene_small(bumped):
    # A Suzanne of about 500 pixels: the bump lives on very few pixels.
    add_red_suzanne(0.5, bumped)
    add_ground(2, ground_material())
    return low_view((0, 0, 0.25), SMALL_DISTANCE, -70.0, 0.6, 9.0)


def scene_flat(bumped):
    # A thin disc whose flat-shaded top face has one normal, seen from 35 degrees up.
    b = dict(kind="noise", scale=3.0, strength=0.35, distance=0.1) if bumped else None
    bpy.ops.mesh.primitive_cylinder_add(vertices=128, radius=1.0, depth=0.02, location=(0, 0, 0.01))
    disc = bpy.context.active_object
    finish(disc, "Disc", 1, make_material("OrangeGloss", (0.75, 0.30, 0.05), 0.0, 0.15, 0.6, bump=b))
    disc.data.polygons.foreach_set("use_smooth", [len(p.vertices) == 4 for p in disc.data.polygons])
    add_ground(2, ground_material(), size=FLAT_TILE)
    return (0, 0, 0.0), 4.0, -60.0, 35.0


def scene_roughmetal(bumped):
    b = dict(kind="noise", scale=5.0, strength=0.3, distance=0.1) if bumped else None
    tilt = math.radians(40)
    bpy.ops.mesh.primitive_torus_add(major_segments=128, minor_segments=48, major_radius=0.7, minor_radius=0.3,
                                     location=(0, 0, 0.7 * math.sin(tilt) + 0.3),
                                     rotation=(tilt, 0, math.radians(-20)))
    finish(bpy.context.active_object, "CopperTorus", 1, make_material("RoughCopper", (0.95, 0.64, 0.54), 1.0,
                                                                      0.45, bump=b))
    add_ground(2, ground_material())
    return low_view((0, 0, 0.6), 5.0, -60.0, 0.8, 7.0)


def scene_coated(bumped):
    b = dict(kind="noise", scale=6.0, strength=0.3, distance=0.1) if bumped else None
    add_vase("CoatedVase", 1, make_material("CoatedRed", (0.55, 0.10, 0.08), 0.0, 0.5, 0.5, bump=b,
                                            coat=dict(roughness=0.05)), (0, 0, 0))
    add_ground(2, ground_material())
    return low_view((0, 0, 0.8), 5.0, -55.0, 0.8, 7.0)


def scene_glints(bumped):
    # Small dents (about 7 px across) on a sharp dielectric: sun glints on the dimples.
    b = dict(kind="dimples", scale=12.0, strength=1.0, distance=0.02) if bumped else None
    add_sphere("DimpledSphere", 1, make_material("DarkGloss", (0.05, 0.08, 0.22), 0.0, 0.05, 0.5, bump=b),
               0.9, (0, 0, 0.9))
    add_ground(2, ground_material())
    return low_view((0, 0, 0.9), 5.6, -60.0, 0.8, 8.0)


SCENES = {
    "sphere": (scene_sphere, [(1, "Sphere", "glossy dielectric, roughness 0.12", True),
                              (2, "Ground", "grey checker, roughness 0.4", False)]),
    "suzanne": (scene_suzanne, [(1, "Suzanne", "red plastic, roughness 0.28", True),
                                (2, "Ground", "grey checker", False)]),
    "vase": (scene_vase, [(1, "Vase", "green glaze, roughness 0.15 (wave-ring bump)", True),
                          (2, "Ground", "grey checker", False)]),
    "tabletop": (scene_tabletop, [(1, "GoldSphere", "metal, roughness 0.15", True),
                                  (2, "Cube", "red plastic, bevelled", False),
                                  (3, "Cylinder", "teal gloss, roughness 0.1", True),
                                  (4, "Torus", "cream matte", False),
                                  (5, "Table", "glossy brown checker, roughness 0.15", False)]),
    "textured": (scene_textured, [(1, "BrickSphere", "brick albedo texture, roughness 0.35", True),
                                  (2, "Ground", "grey checker", False)]),
    "mirror": (scene_mirror, [(1, "MirrorTorus", "silver metal, roughness 0.03", True),
                              (2, "Ground", "grey checker", False)]),
    "small": (scene_small, [(1, "Suzanne", "red plastic, roughness 0.28, about 500 pixels", True),
                            (2, "Ground", "grey checker", False)]),
    "flat": (scene_flat, [(1, "Disc", "orange gloss, roughness 0.15; flat top face (one normal)", True),
                          (2, "Ground", "grey checker tile, 2.2 x 2.2", False)]),
    "roughmetal": (scene_roughmetal, [(1, "CopperTorus", "copper metal, roughness 0.45", True),
                                      (2, "Ground", "grey checker", False)]),
    "coated": (scene_coated, [(1, "CoatedVase", "clear coat (weight 1, roughness 0.05) over red base, "
                                                "roughness 0.5", True),
                              (2, "Ground", "grey checker", False)]),
    "glints": (scene_glints, [(1, "DimpledSphere", "dark blue dielectric, roughness 0.05 (Voronoi dimples)", True),
                              (2, "Ground", "grey checker", False)]),
}


# ----------------------------------------------------------------------------
# world, lights, camera
# ----------------------------------------------------------------------------

def build_white_world(scene):
    """The lobe-visibility render's world: constant white radiance 1, no lamp."""
    world = bpy.data.worlds.new("White")
    scene.world = world
    bg = world.node_tree.nodes["Background"]
    bg.inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0)
    bg.inputs["Strength"].default_value = 1.0


def build_world(scene):
    world = bpy.data.worlds.new("Studio")
    scene.world = world
    nt = world.node_tree
    nodes, links = nt.nodes, nt.links
    bg = nodes["Background"]
    out = nodes["World Output"]
    sky = nodes.new("ShaderNodeTexSky")
    sky.sky_type = "SINGLE_SCATTERING"
    sky.sun_disc = False
    sky.sun_elevation = math.radians(SUN_ELEV_DEG)
    sky.sun_rotation = (math.pi / 2 - math.radians(SUN_AZ_DEG)) % (2 * math.pi)
    links.new(sky.outputs["Color"], bg.inputs["Color"])
    bg.inputs["Strength"].default_value = SKY_STRENGTH

    # Panels: a 3D checker on the (unit) view direction, masked to an elevation band.
    texco = nodes.new("ShaderNodeTexCoord")
    ck = nodes.new("ShaderNodeTexChecker")
    ck.inputs["Scale"].default_value = 3.0
    ck.inputs["Color1"].default_value = (1.0, 1.0, 1.0, 1.0)
    ck.inputs["Color2"].default_value = (0.0, 0.0, 0.0, 1.0)
    links.new(texco.outputs["Generated"], ck.inputs["Vector"])
    sep = nodes.new("ShaderNodeSeparateXYZ")
    links.new(texco.outputs["Generated"], sep.inputs["Vector"])
    lo = nodes.new("ShaderNodeMath")
    lo.operation = "GREATER_THAN"
    lo.inputs[1].default_value = math.sin(math.radians(8))
    links.new(sep.outputs["Z"], lo.inputs[0])
    hi = nodes.new("ShaderNodeMath")
    hi.operation = "LESS_THAN"
    hi.inputs[1].default_value = math.sin(math.radians(40))
    links.new(sep.outputs["Z"], hi.inputs[0])
    band = nodes.new("ShaderNodeMath")
    band.operation = "MULTIPLY"
    links.new(lo.outputs[0], band.inputs[0])
    links.new(hi.outputs[0], band.inputs[1])
    mask = nodes.new("ShaderNodeMath")
    mask.operation = "MULTIPLY"
    links.new(band.outputs[0], mask.inputs[0])
    links.new(ck.outputs["Fac"], mask.inputs[1])
    panel = nodes.new("ShaderNodeBackground")
    panel.inputs["Color"].default_value = (1.0, 0.95, 0.85, 1.0)
    gain = nodes.new("ShaderNodeMath")
    gain.operation = "MULTIPLY"
    gain.inputs[1].default_value = PANEL_RADIANCE
    links.new(mask.outputs[0], gain.inputs[0])
    links.new(gain.outputs[0], panel.inputs["Strength"])
    add = nodes.new("ShaderNodeAddShader")
    links.new(bg.outputs["Background"], add.inputs[0])
    links.new(panel.outputs["Background"], add.inputs[1])
    links.new(add.outputs["Shader"], out.inputs["Surface"])
    world.light_settings.distance = 1.5  # AO pass distance

    sun_data = bpy.data.lights.new("Sun", "SUN")
    sun_data.energy = SUN_STRENGTH
    sun_data.angle = math.radians(SUN_ANGLE_DEG)
    sun = bpy.data.objects.new("Sun", sun_data)
    scene.collection.objects.link(sun)
    e, a = math.radians(SUN_ELEV_DEG), math.radians(SUN_AZ_DEG)
    d = Vector((math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)))
    sun.rotation_euler = d.to_track_quat("Z", "Y").to_euler()


def build_camera(scene, target, distance, az_deg, el_deg):
    cam_data = bpy.data.cameras.new("Camera")
    cam_data.type = "PERSP"
    cam_data.lens_unit = "MILLIMETERS"
    cam_data.lens = LENS_MM
    cam_data.sensor_fit = "HORIZONTAL"
    cam_data.sensor_width = SENSOR_WIDTH_MM
    cam_data.clip_start = 0.05
    cam_data.clip_end = 1000.0
    cam = bpy.data.objects.new("Camera", cam_data)
    scene.collection.objects.link(cam)
    a, e = math.radians(az_deg), math.radians(el_deg)
    cam.location = Vector(target) + distance * Vector((math.cos(e) * math.cos(a), math.cos(e) * math.sin(a),
                                                       math.sin(e)))
    cam.rotation_euler = (Vector(target) - cam.location).to_track_quat("-Z", "Y").to_euler()
    scene.camera = cam
    return cam


# ----------------------------------------------------------------------------
# rendering and the stored files
# ----------------------------------------------------------------------------

def _rgb(p):
    return [f"{p}.{c}" for c in "RGB"]


LIGHT = (["Combined.R", "Combined.G", "Combined.B", "Combined.A"] + _rgb("Diffuse Color") + _rgb("Diffuse Direct")
         + _rgb("Diffuse Indirect") + _rgb("Glossy Color") + _rgb("Glossy Direct") + _rgb("Glossy Indirect"))
NORMAL = ["Normal.X", "Normal.Y", "Normal.Z"]
# (pass.channel, stored type) of each file; Blender writes the colour passes as half, the
# data passes as float32. Normal must stay float32 in both files (edited pixels are found by
# exact inequality), Object Index too; the [0, 1] AOVs, AO, Depth and Position are stored
# half (Depth on the sky clamped to the largest half, 65504).
PASSES_CHANNELS = ([(c, "half") for c in LIGHT] + [(c, "float") for c in NORMAL]
                   + [("Object Index.X", "float"), ("Ambient Occlusion.R", "half"), ("Alpha.X", "half"),
                      ("ReflOcc.X", "half"), ("ReflVis.X", "half"), ("Depth.Z", "half"),
                      ("Position.X", "half"), ("Position.Y", "half"), ("Position.Z", "half")])
BUMPED_CHANNELS = [(c, "half") for c in LIGHT] + [(c, "float") for c in NORMAL]
COMPRESSIONS = ("zip:9", "zips:9", "piz")  # lossless (zlib level 9 reads as plain ZIP); the smallest is kept
HALF_MAX = 65504.0
RAW_REFLVIS = {}  # (scene, bumped) -> unclipped lobe visibility (NaN without a lobe), for checks


def setup(name, bumped, samples, reflvis):
    """A fresh scene: objects, world, camera, render settings. reflvis: the lobe-visibility
    variant (white world, no lamp, only the Glossy passes, one bounce)."""
    global AOVS
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    build, _ = SCENES[name]
    AOVS = not reflvis
    try:
        view = build(bumped)
    finally:
        AOVS = True
    if reflvis:
        build_white_world(scene)
    else:
        build_world(scene)
    cam = build_camera(scene, *view)
    rs.WIDTH, rs.HEIGHT, rs.SEED = WIDTH, HEIGHT, 0
    rs.configure_render(scene, samples)
    if DENOISE and not reflvis:
        # OpenImageDenoise on the final image, guided by its albedo and normal (prefiltered):
        # Blender's defaults with use_denoising on. Cycles denoises Combined only; the light
        # passes, Normal, AO and the AOVs stay the noisy per-sample averages (checked: bit-
        # identical to a render without denoising, same seed). No denoising data passes stored.
        c = scene.cycles
        c.use_denoising = True
        c.denoiser = "OPENIMAGEDENOISE"
        c.denoising_input_passes = "RGB_ALBEDO_NORMAL"
        c.denoising_prefilter = "ACCURATE"
        c.denoising_quality = "HIGH"
        c.denoising_use_gpu = False
        scene.view_layers[0].cycles.use_denoising = True
        scene.view_layers[0].cycles.denoising_store_passes = False
    if reflvis:
        vl = scene.view_layers[0]
        for p in ("z", "normal", "position", "object_index", "ambient_occlusion", "environment",
                  "diffuse_direct", "diffuse_indirect", "diffuse_color", "glossy_indirect"):
            setattr(vl, f"use_pass_{p}", False)
        while len(vl.aovs):
            vl.aovs.remove(vl.aovs[0])
        c = scene.cycles
        # Glossy Direct holds the world seen by the first glossy bounce (and the world's
        # next-event estimate); deeper bounces feed only Glossy Indirect, not needed here.
        c.max_bounces, c.diffuse_bounces, c.glossy_bounces = 1, 0, 1
    bpy.context.view_layer.update()
    return scene, cam


def blender_render(scene, path):
    scene.render.filepath = path
    t0 = time.perf_counter()
    bpy.ops.render.render(write_still=True)
    return time.perf_counter() - t0


def read_channels(path):
    import OpenImageIO as oiio
    buf = oiio.ImageBuf(path)
    if buf.has_error:
        raise RuntimeError(f"{path}: {buf.geterror()}")
    px = buf.get_pixels(oiio.FLOAT)
    return {n.removeprefix("ViewLayer."): px[:, :, i] for i, n in enumerate(buf.spec().channelnames)}


def lobe_visibility(ch):
    """ReflVis from the white-world render: the colour-weighted escaping fraction of the
    glossy lobe, (GlossDir * GlossCol) / GlossCol summed over RGB; 1 where GlossCol < 1e-4
    (no glossy lobe: sky, or a purely diffuse surface)."""
    import numpy as np
    gd = np.stack([ch[c] for c in _rgb("Glossy Direct")], -1).astype(np.float64)
    gc = np.stack([ch[c] for c in _rgb("Glossy Color")], -1).astype(np.float64)
    w = gc.mean(-1)
    raw = (gd * gc).mean(-1) / np.maximum(w, 1e-12)
    vis = np.where(w < 1e-4, 1.0, np.clip(raw, 0.0, 1.0))
    return vis.astype(np.float32), np.where(w < 1e-4, np.nan, raw)


def sum_of_passes(ch):
    import numpy as np

    def g(p):
        return np.stack([ch[c] for c in _rgb(p)], -1).astype(np.float64)
    return ((g("Diffuse Direct") + g("Diffuse Indirect")) * g("Diffuse Color")
            + (g("Glossy Direct") + g("Glossy Indirect")) * g("Glossy Color") + g("Environment"))


def identity_residual(ch, combined="Combined"):
    """mean / max over pixels and RGB of |combined - sum of passes|, and the mean of combined;
    `combined` is "Noisy Image" (Blender's undenoised Combined) when denoising is on."""
    import numpy as np
    c = np.stack([ch[k] for k in _rgb(combined)], -1).astype(np.float64)
    err = np.abs(sum_of_passes(ch) - c)
    return float(err.mean()), float(err.max()), float(c.mean())


def denoised_difference(ch):
    """mean |denoised Combined - sum of passes| over pixels and RGB, and that mean relative to
    the mean of the sum of passes."""
    import numpy as np
    rec = sum_of_passes(ch)
    err = np.abs(np.stack([ch[k] for k in _rgb("Combined")], -1).astype(np.float64) - rec)
    return float(err.mean()), float(err.mean() / max(np.abs(rec).mean(), 1e-12))


def write_exr(path, ch, channels):
    """One single-part EXR of `channels` ((name, "half"|"float"), written in alphabetical
    order as OpenEXR stores them), losslessly compressed with the smallest of COMPRESSIONS."""
    import numpy as np
    import OpenImageIO as oiio
    channels = sorted(channels)
    h, w = ch[channels[0][0]].shape
    data = np.ascontiguousarray(np.stack([ch[n] for n, _ in channels], -1).astype(np.float32))
    best = None
    for comp in COMPRESSIONS:
        spec = oiio.ImageSpec(w, h, len(channels), oiio.HALF)
        spec.channelnames = tuple(f"ViewLayer.{n}" for n, _ in channels)
        spec.channelformats = tuple(oiio.HALF if t == "half" else oiio.FLOAT for _, t in channels)
        spec.attribute("compression", comp)
        spec.attribute("DateTime", "")  # no capDate: the file depends on the pixels only
        tmp = f"{path}.{comp}.tmp"
        out = oiio.ImageOutput.create("openexr")
        if out is None or not out.open(tmp, spec):
            raise RuntimeError(f"{tmp}: {oiio.geterror()}")
        if not out.write_image(data):
            raise RuntimeError(f"{tmp}: {out.geterror()}")
        out.close()
        size = os.path.getsize(tmp)
        if best is None or size < best[1]:
            if best is not None:
                os.remove(best[2])
            best = (comp, size, tmp)
        else:
            os.remove(tmp)
    os.replace(best[2], path)
    # the stored values must be the intended ones: half-exact passes and float32 Normal
    back = read_channels(path)
    for i, (n, t) in enumerate(channels):
        want = data[:, :, i].astype(np.float16).astype(np.float32) if t == "half" else data[:, :, i]
        if not np.array_equal(back[n], want, equal_nan=True):
            raise RuntimeError(f"{path}: channel {n} did not round-trip")
    return best[0], best[1]


def render(out_dir, name, bumped, samples, reflvis_samples, tmp_dir):
    """Renders one file (passes.exr or bumped.exr) of one scene; returns (camera json, stats)."""
    fname = "bumped.exr" if bumped else "passes.exr"
    raw = os.path.join(tmp_dir, f"{name}_{fname}")
    scene, cam = setup(name, bumped, samples, reflvis=False)
    cam_json = rs.camera_json(cam, scene)
    stats = {"render_s": blender_render(scene, raw)}
    ch = read_channels(raw)
    os.remove(raw)
    denoised = "Noisy Image.R" in ch
    stats["denoised"] = denoised
    stats["identity"] = identity_residual(ch, "Noisy Image" if denoised else "Combined")
    stats["denoised_diff"] = denoised_difference(ch)
    import numpy as np
    d = ch["Depth.Z"]
    ch["Depth.Z"] = np.where(d > HALF_MAX, HALF_MAX, d).astype(np.float32)
    channels = BUMPED_CHANNELS if bumped else PASSES_CHANNELS
    if not bumped and reflvis_samples > 0:
        scene, _ = setup(name, bumped, reflvis_samples, reflvis=True)
        vraw = os.path.join(tmp_dir, f"{name}_reflvis_{fname}")
        stats["reflvis_s"] = blender_render(scene, vraw)
        ch["ReflVis.X"], RAW_REFLVIS[(name, bumped)] = lobe_visibility(read_channels(vraw))
        os.remove(vraw)
    else:
        channels = [c for c in channels if c[0] != "ReflVis.X"]
    path = os.path.join(out_dir, name, fname)
    stats["compression"], stats["bytes"] = write_exr(path, ch, channels)
    print(f"[scenes] {path}: render {stats['render_s']:.1f} s, ReflVis {stats.get('reflvis_s', 0):.1f} s, "
          f"{stats['bytes']} bytes ({stats['compression']}); |{'noisy ' if denoised else ''}Combined - sum of "
          f"passes| mean {stats['identity'][0]:.2e} max {stats['identity'][1]:.2e}; |stored Combined - sum| "
          f"mean {stats['denoised_diff'][0]:.2e} (rel {stats['denoised_diff'][1]:.2e})", flush=True)
    return cam_json, stats


def write_readme(out_dir, samples, reflvis_samples, stats):
    chan_lines = []
    for fname in ("passes.exr", "bumped.exr"):
        info = rs.list_channels(os.path.join(out_dir, next(iter(SCENES)), fname))
        if info:
            groups = {}  # pass -> ([channel letters], type), in file order
            for n, f in info[1]:
                layer, comp = n.removeprefix("ViewLayer.").rsplit(".", 1)
                groups.setdefault(layer, ([], f))[0].append(comp)
            chan_lines.append(f"* `{fname}` ({info[0]} part, {info[2]}): " + ", ".join(
                f"`{k}.{''.join(v[0]) if len(v[0]) == 1 else '{' + ','.join(v[0]) + '}'}` {v[1]}"
                for k, v in groups.items()) + ".")
    lines = ["# Ground-truth scene suite (Blender Cycles)", "",
             f"Rendered by `tools/scenes.py` with Blender {bpy.app.version_string} (PyPI `bpy`), see its "
             "docstring for the scenes, lights and pass conventions. Every scene directory holds:", "",
             "| file | content |", "| --- | --- |",
             "| `passes.exr` | the scene: single-part EXR, losslessly compressed (ZIP, ZIPS or PIZ, whichever is "
             "smallest), channels `ViewLayer.<pass>.<channel>` as in tests/data/sample |",
             "| `bumped.exr` | the same scene, camera, seed and samples with a 3D bump (Bump node on a "
             "procedural texture) on the objects marked below: Normal = modified normals, Combined = ground "
             "truth; geometry is unchanged, so Object Index, Depth, Position, AO and Alpha are those of "
             "passes.exr and not stored again |",
             "| `camera.json` | perspective camera, format of tests/data/sample/camera.json |", "",
             f"Resolution {WIDTH}x{HEIGHT}, {samples} samples per pixel, seed 0, adaptive sampling off, indirect "
             "clamp 10, Blackman-Harris 1.5 px filter, film opaque; "
             + ("Combined denoised (OpenImageDenoise, albedo + normal guiding, prefilter ACCURATE, quality "
                "HIGH, CPU), every other pass noisy (not denoised)." if DENOISE else "no denoising."), "",
             "Channels (file order, as stored; `half` passes keep Blender's half values exactly):", ""]
    lines += chan_lines
    lines += ["",
              "Passes: Combined (A = 1), Diffuse Direct/Indirect/Color, Glossy Direct/Indirect/Color, Normal "
              "(world space, averaged over samples, float32 in both files: edited pixels are those where it "
              "differs), Object Index (float32), Ambient Occlusion (distance 1.5; R only), Depth (planar "
              "camera depth; 65504, the largest half, on the sky), Position (world space, 0 on sky) and the "
              "AOVs `Alpha.X` (coverage) and two reflection-occlusion conventions, 1 = reflected light comes "
              "from the environment, 0 = from the scene:", "",
              "* `ReflOcc.X`, \"AO about R\": an AO node (distance 50, 8 samples) about the mirror reflection "
              "vector of the shading normal: a cosine hemisphere around r, not the glossy lobe (on the lone "
              "glints sphere it reads 0.75 where r points up, 0.49 where r is within 12 deg above the horizon, "
              "0.39 just below it); 0 on sky.",
              f"* `ReflVis.X`, \"lobe visibility\": the fraction of the glossy lobe whose rays escape to the "
              f"environment, from a second render ({reflvis_samples} samples, same seed and camera) with the "
              "world a constant white of radiance 1 and no lamp: (GlossDir * GlossCol) / GlossCol summed over "
              "RGB, clipped to [0, 1] (first-bounce world hits and the world's light samples go to Glossy "
              "Direct, hits on the scene to Glossy Indirect); 1 where GlossCol < 1e-4 (sky, no glossy lobe). "
              "On the glints sphere (passes.exr, roughness 0.05) it reads 0.99 where r points up, 0.97 where r is "
              "within 12 deg above the horizon, 0.02 just below it (the lobe sees the floor); the flat disc's top "
              "reads 0.98. Per-pixel noise about +-0.05 where the lobe escapes whole, so clipping at 1 costs "
              "0.01-0.03 there.",
              "",
              ("Combined is denoised, the light passes are not: Combined is the ground-truth beauty a production "
               "render would give (denoised), the light passes, Normal, AO and AOVs are the noisy per-sample "
               "averages (Cycles denoises Combined only: on `small`, every other pass is bit-identical to a render "
               "without denoising, same seed). So Combined is no longer exactly the sum of the light passes; the "
               "identity Combined = (DiffDir+DiffInd)*DiffCol + (GlossDir+GlossInd)*GlossCol + Env holds for "
               "Blender's noisy Combined (its Noisy Image pass, not stored), and the table below gives the "
               "difference of the stored, denoised Combined from that sum. The Environment pass is not stored "
               "(Env = 0 where Alpha = 1)." if DENOISE else
               "The Environment pass is not stored: Combined = (DiffDir+DiffInd)*DiffCol + (GlossDir+GlossInd)*"
               "GlossCol + Env, with Env = 0 where Alpha = 1 (measured on Blender's own files before the "
               "rewrite, with Env, in the table below)."), "",
              "Lighting: procedural HDR world (sky at 0.15 plus a ring of bright checker panels at elevations "
              "8-40 deg, radiance 1.2) and a 2 W/m^2 sun lamp, 3 deg wide.", "",
              "Re-render (needs the `bpy` 5.0.1 wheel on Python 3.11, and OpenImageIO for the rewrite; not "
              "needed by the tests):", "",
              "```", "python3.11 -m venv /work/venv-bpy && /work/venv-bpy/bin/pip install bpy==5.0.1",
              "/work/venv-bpy/bin/pip install openimageio==3.2.2.0 && /work/venv-bpy/bin/pip install numpy==1.26.4",
              f"/work/venv-bpy/bin/python tools/scenes.py --out tests/data/scenes --samples {samples}", "```", "",
              "## Scenes", "", "| scene | IndexOB | object | material | bumped |", "| --- | --- | --- | --- | --- |"]
    for name, (_, objs) in SCENES.items():
        for idx, obj, mat, bumped in objs:
            lines.append(f"| {name} | {idx} | {obj} | {mat} | {'yes' if bumped else 'no'} |")
    ids = [st["identity"] for t in stats.values() for st in t.values()]
    worst = (f" (largest mean residual {max(i[0] for i in ids):.1e}, largest max {max(i[1] for i in ids):.1e} "
             "over the files rendered here)") if ids else ""
    if DENOISE:
        note = ("Times: main render (with the denoiser) + ReflVis render (passes.exr only). Combined - sum: mean "
                "over pixels and RGB of |Combined - ((DiffDir+DiffInd)*DiffCol + (GlossDir+GlossInd)*GlossCol + "
                "Env)| with the stored, denoised Combined, and that mean relative to the mean of the sum: the "
                "noise the denoiser removed from the beauty (and its bias), not kept in the light passes. On "
                "Blender's noisy Combined (Noisy Image) the identity holds to half rounding in every file"
                + worst + "; the max is at bright highlights, e.g. the sun in the mirror torus at Combined ~500. "
                "In `coated` the clear coat is part of the Glossy passes (one Glossy term mixes the coat's sharp "
                "lobe and the base's rough one).")
        head = "Combined - sum passes (mean / rel) | Combined - sum bumped (mean / rel)"
    else:
        note = ("Times: main render + ReflVis render (passes.exr only). Residual: mean / max over pixels and RGB of "
                "|Combined - ((DiffDir+DiffInd)*DiffCol + (GlossDir+GlossInd)*GlossCol + Env)| on Blender's file: "
                "half rounding (the max is at bright highlights, e.g. the sun in the mirror torus at Combined "
                "~500). In `coated` the clear coat is part of the Glossy passes and the identity holds as well: "
                "one Glossy term mixes the coat's sharp lobe and the base's rough one.")
        head = "residual passes | residual bumped"
    lines += ["", "## Last render (2 CPU threads, shared machine)", "", note, "",
              f"| scene | passes.exr time | bumped.exr time | passes.exr bytes | bumped.exr bytes | {head} | "
              "bytes on disk |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    total = 0
    for name in SCENES:
        d = os.path.join(out_dir, name)
        size = sum(os.path.getsize(os.path.join(d, f)) for f in os.listdir(d))
        total += size
        t = stats.get(name, {})
        cells = []
        for b in (False, True):
            st = t.get(b)
            cells.append(("-" if not st else f"{st['render_s']:.0f} + {st['reflvis_s']:.0f} s" if "reflvis_s" in st
                          else f"{st['render_s']:.0f} s"))
        for f in ("passes.exr", "bumped.exr"):
            cells.append(str(os.path.getsize(os.path.join(d, f))))
        for b in (False, True):
            st = t.get(b)
            if not st:
                cells.append("-")
            elif DENOISE:
                cells.append(f"{st['denoised_diff'][0]:.1e} / {st['denoised_diff'][1]:.1e}")
            else:
                cells.append(f"{st['identity'][0]:.1e} / {st['identity'][1]:.1e}")
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {size} |")
    lines += ["", f"Total {total} bytes.", ""]
    with open(os.path.join(out_dir, "README.md"), "w") as f:
        f.write("\n".join(lines))


def main(argv):
    import json
    import shutil
    import tempfile
    if "--" in argv:
        argv = argv[argv.index("--") + 1:]
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--samples", type=int, default=DEFAULT_SAMPLES)
    ap.add_argument("--reflvis-samples", type=int, default=REFLVIS_SAMPLES,
                    help="samples of the lobe-visibility render (0: no ReflVis channel)")
    ap.add_argument("--only", default=None, help="comma-separated scene names")
    ap.add_argument("--preview-dir", default=None)
    ap.add_argument("--stats", default=None, help="JSON file (outside the suite) that keeps the render times "
                    "and residuals across --only runs")
    ap.add_argument("--readme", action="store_true", help="write README.md after an --only run too")
    ap.add_argument("--no-denoise", action="store_true", help="store the noisy Combined (no OIDN)")
    args = ap.parse_args(argv)
    global DENOISE
    DENOISE = not args.no_denoise
    out_dir = os.path.abspath(args.out)
    names = args.only.split(",") if args.only else list(SCENES)
    stats = {}
    tmp_dir = tempfile.mkdtemp(prefix="scenes_")
    try:
        for name in names:
            os.makedirs(os.path.join(out_dir, name), exist_ok=True)
            for bumped in (False, True):
                cam, st = render(out_dir, name, bumped, args.samples, args.reflvis_samples, tmp_dir)
                stats.setdefault(name, {})[bumped] = st
                if args.preview_dir:
                    os.makedirs(args.preview_dir, exist_ok=True)
                    rs.write_preview(os.path.join(out_dir, name, "bumped.exr" if bumped else "passes.exr"),
                                     os.path.join(args.preview_dir, f"{name}_{'bumped' if bumped else 'passes'}.png"))
            with open(os.path.join(out_dir, name, "camera.json"), "w") as f:
                json.dump(cam, f, indent=2)
                f.write("\n")
    finally:
        shutil.rmtree(tmp_dir, ignore_errors=True)
    if args.stats:
        if os.path.exists(args.stats):
            with open(args.stats) as f:
                old = {n: {b == "true": st for b, st in v.items()} for n, v in json.load(f).items()}
            for n, v in stats.items():
                old.setdefault(n, {}).update(v)
            stats = old
        with open(args.stats, "w") as f:
            json.dump({n: {str(b).lower(): st for b, st in v.items()} for n, v in stats.items()}, f)
    if not args.only or args.readme:
        write_readme(out_dir, args.samples, args.reflvis_samples, stats)


if __name__ == "__main__":
    main(sys.argv[1:])
