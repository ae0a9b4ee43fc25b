#!/usr/bin/env python3
"""Render shapecomp's small embedded sample scene with Blender Cycles.

What it renders
---------------
A 320x240 perspective view of three objects on a large (400 x 400 unit) ground
plane, lit by a procedural sky (Nishita "single scattering" Sky Texture, sun disc
off, strength 0.1), a sun lamp (2.5 W/m^2, 4 deg wide, elevation 38 deg, in the
direction of the sky's sun) and one 2.5 x 1.2 rectangular area light (300 W):

=======  =======  ==============  ==========================================================
IndexOB  object   material        Principled BSDF (no emission/transmission/SSS/coat/volume)
=======  =======  ==============  ==========================================================
0        --       --              no surface: the sky (world) seen above the horizon
1        Sphere   ChromeGold      metallic 1.0, roughness 0.20: glossy metal (no diffuse)
2        Suzanne  RedPlastic      dielectric red, roughness 0.30, specular level 0.5
                                  (diffuse + glossy); Subdivision modifier level 2, smooth
3        Torus    BlueMatte       dielectric blue, roughness 0.50, specular level 0.25
                                  (mostly diffuse)
4        Ground   GroundChecker   dielectric grey checker (0.20 / 0.45, 1-unit squares),
                                  roughness 0.40, specular level 0.3
=======  =======  ==============  ==========================================================

The ground has its own pass_index (4); IndexOB 0 means "no surface" (sky).

Two renders are made from the same scene, camera, seed and sample count:

* ``passes.exr`` -- the unbumped scene.
* ``bumped.exr`` -- the same scene with a shader-level 3D bump (Cycles Bump node
  driven by a 3D Noise texture in object coordinates, feeding the BSDF normal) on
  the Sphere (1) and the Torus (3); Suzanne and the ground are unchanged.
  Geometry is unchanged, so IndexOB, Depth and Position equal passes.exr's; its
  Normal pass is the "modified normal buffer" and its Combined the ground truth.

plus ``camera.json`` ({"type": "perspective", "width", "height", "fov_x_deg",
"camera_to_world": Blender's camera matrix_world, 16 numbers row-major}; the
camera looks down its local -Z with +Y up, sensor_fit HORIZONTAL, so
fov_x = 2 atan(sensor_width / (2 lens)) = 2 atan(36 / 80) = 48.46 deg) and
``README.md`` (files, channels, objects, render times of the last run).

Install / run
-------------
bpy 5.0.x is built for Python 3.11::

    python3.11 -m venv /work/venv-bpy        # outside the repository
    /work/venv-bpy/bin/pip install bpy==5.0.1 openimageio
    /work/venv-bpy/bin/python tools/render_sample.py --out tests/data/sample \\
        [--samples 512] [--only passes|bumped] [--preview-dir /tmp/sample_previews]

``openimageio`` is optional: it is used only for the sRGB PNG previews
(``--preview-dir``) and for the channel listing in README.md.

Render settings
---------------
Resolution 320x240 (100 %), Cycles on the CPU with 2 threads, 512 samples per
pixel (``--samples``), Tabulated-Sobol pattern, seed 0 (not animated), adaptive
sampling OFF, denoising OFF, direct clamping off, indirect clamping 10 (applied
before the passes are written, so the pass identity holds), light tree on, max
bounces 8 (diffuse 4, glossy 4), filter glossy 1.0, reflective/refractive
caustics off, Blackman-Harris pixel filter 1.5 px. Film is not transparent: the sky is visible behind the
objects. Re-running gives the same pixels up to last-bit float differences in a
few hundred pixels (Cycles/Embree scene build); the EXR header also holds the
render/synchronisation times (``cycles.ViewLayer.render_time`` ...), so the files
are not byte-identical from run to run.

Output file format
------------------
Each EXR is ONE single-part (``use_exr_interleave = True``) multilayer OpenEXR,
ZIP compressed, colour depth "16" (half). Blender writes the colour passes as
half and the data passes (Normal, Position, Depth, Object Index, custom value
AOVs) as float32 regardless. Channel names are exactly the ones Blender 5.0
writes for the render result, ``ViewLayer.<pass name>.<channel>`` with long pass
names (listed here in file order, which is alphabetical):

=====================================  =====  ===========================================
channels                               type   meaning
=====================================  =====  ===========================================
ViewLayer.Alpha.X                      float  custom value AOV: surface coverage, averaged
                                              over the pixel's samples (1 on objects and
                                              ground, 0 on sky, fractional at silhouettes
                                              against the sky). Combined.A is all 1.
ViewLayer.Ambient Occlusion.{R,G,B}    half   Cycles AO pass, world AO distance 1.5
                                              (1 = unoccluded; R = G = B)
ViewLayer.Combined.{R,G,B,A}           half   beauty, linear Rec.709; A = 1 (film opaque)
ViewLayer.Depth.Z                      float  planar camera depth (-z in camera space),
                                              pixel-centre ray; 1e10 on the sky
ViewLayer.Diffuse Color.{R,G,B}        half   DiffCol (0 on the metal sphere)
ViewLayer.Diffuse Direct.{R,G,B}       half   DiffDir (albedo-free)
ViewLayer.Diffuse Indirect.{R,G,B}     half   DiffInd (albedo-free)
ViewLayer.Environment.{R,G,B}          half   Env: the world seen directly by camera rays
ViewLayer.Glossy Color.{R,G,B}         half   GlossCol (incl. Fresnel/metallic weighting)
ViewLayer.Glossy Direct.{R,G,B}        half   GlossDir
ViewLayer.Glossy Indirect.{R,G,B}      half   GlossInd
ViewLayer.Normal.{X,Y,Z}               float  world-space shading normal (bumped in
                                              bumped.exr), averaged over the samples, so
                                              shorter than unit at silhouettes; 0 on sky
ViewLayer.Object Index.X               float  IndexOB (object pass_index), pixel-centre ray
ViewLayer.Position.{X,Y,Z}             float  world-space position, pixel-centre ray
                                              (reprojects through camera.json onto pixel
                                              centre (i+0.5, j+0.5), row 0 = top, to
                                              < 0.01 px); 0 on sky
ViewLayer.ReflOcc.X                    float  custom value AOV: reflection occlusion
=====================================  =====  ===========================================

Identity (every pixel, up to half-float rounding; there is no emission)::

    Combined.rgb = (DiffDir + DiffInd) * DiffCol + (GlossDir + GlossInd) * GlossCol + Env

ReflOcc convention
------------------
1 = reflected rays escape to the environment, 0 = they hit the scene; 0 on the
sky (no surface). Approximated with an Ambient Occlusion shader node whose Normal
input is the mirror reflection vector r = reflect(-I, N) of the shading normal N
that the BSDF uses (so it follows the bump in bumped.exr): distance 50 scene
units, "only local" off, "inside" off, 8 AO samples per evaluation, averaged over
the pixel's samples. The node integrates a cosine-weighted hemisphere around r
rather than the narrow glossy lobe, so it is only an approximation and it
follows the height of r more than the actual mirror ray: in this scene it reads
about 0.75 where r points up (r_z > 0.5), about 0.4 where r grazes the horizon
(half of the hemisphere sees the ground plane although the mirror ray escapes)
and about 0.1-0.2 where r points into the ground; the ground itself reads ~0.9.
"""

import argparse
import json
import math
import os
import sys
import time

import bpy
from mathutils import Vector

WIDTH, HEIGHT = 320, 240
SEED = 0
LENS_MM = 40.0
SENSOR_WIDTH_MM = 36.0
CAMERA_TARGET = (0.0, 0.1, 0.72)
CAMERA_DISTANCE = 7.8
CAMERA_AZIMUTH_DEG = -43.0    # of the camera position around the target, ccw from +X
CAMERA_ELEVATION_DEG = 12.5
SUN_ELEV_DEG = 38.0
SUN_AZ_DEG = 250.0            # direction towards the sun, ccw from +X
SUN_STRENGTH = 2.5
SUN_ANGLE_DEG = 4.0
WORLD_STRENGTH = 0.1
AREA_LOCATION = (5.5, 0.5, 3.6)

# pass_index, name, material name, short description
OBJECTS = [
    (1, "Sphere", "ChromeGold", "metallic 1.0, roughness 0.20, base (0.90, 0.66, 0.32)"),
    (2, "Suzanne", "RedPlastic", "dielectric, roughness 0.30, base (0.70, 0.06, 0.04), specular level 0.5"),
    (3, "Torus", "BlueMatte", "dielectric, roughness 0.50, base (0.10, 0.25, 0.70), specular level 0.25"),
    (4, "Ground", "GroundChecker", "dielectric, roughness 0.40, specular level 0.3, checker (0.20 / 0.45 grey, 1-unit squares)"),
]
BUMPED = ("Sphere", "Torus")


# ----------------------------------------------------------------------------
# scene construction
# ----------------------------------------------------------------------------

def reset_scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.name = "Sample"
    return scene


def link_new(nt, a, b):
    nt.links.new(a, b)


def make_material(name, base, metallic, roughness, spec_level=0.5, checker=None, bump=None):
    """Principled material with the two AOV outputs (Alpha coverage, ReflOcc).

    checker: (color1, color2, scale) for a checker base colour (ground).
    bump: None or dict(scale=, strength=, distance=, detail=) for a Noise-driven
    Bump node feeding the BSDF normal (and the ReflOcc reflection vector).
    """
    mat = bpy.data.materials.new(name)
    nt = mat.node_tree
    nodes = nt.nodes
    p = nodes["Principled BSDF"]
    out = nodes["Material Output"]
    p.inputs["Base Color"].default_value = (*base, 1.0)
    p.inputs["Metallic"].default_value = metallic
    p.inputs["Roughness"].default_value = roughness
    p.inputs["IOR"].default_value = 1.5
    p.inputs["Specular IOR Level"].default_value = spec_level
    p.inputs["Emission Strength"].default_value = 0.0
    p.inputs["Transmission Weight"].default_value = 0.0
    p.inputs["Subsurface Weight"].default_value = 0.0
    p.inputs["Coat Weight"].default_value = 0.0
    p.inputs["Sheen Weight"].default_value = 0.0

    texco = nodes.new("ShaderNodeTexCoord")
    geom = nodes.new("ShaderNodeNewGeometry")

    if checker is not None:
        c1, c2, scale = checker
        ck = nodes.new("ShaderNodeTexChecker")
        ck.inputs["Color1"].default_value = (*c1, 1.0)
        ck.inputs["Color2"].default_value = (*c2, 1.0)
        ck.inputs["Scale"].default_value = scale
        link_new(nt, texco.outputs["Object"], ck.inputs["Vector"])
        link_new(nt, ck.outputs["Color"], p.inputs["Base Color"])

    normal_socket = geom.outputs["Normal"]
    if bump is not None:
        noise = nodes.new("ShaderNodeTexNoise")
        noise.noise_dimensions = "3D"
        noise.inputs["Scale"].default_value = bump["scale"]
        noise.inputs["Detail"].default_value = bump["detail"]
        noise.inputs["Roughness"].default_value = 0.5
        noise.inputs["Distortion"].default_value = 0.0
        link_new(nt, texco.outputs["Object"], noise.inputs["Vector"])
        bn = nodes.new("ShaderNodeBump")
        bn.inputs["Strength"].default_value = bump["strength"]
        bn.inputs["Distance"].default_value = bump["distance"]
        link_new(nt, noise.outputs["Factor"], bn.inputs["Height"])
        link_new(nt, bn.outputs["Normal"], p.inputs["Normal"])
        normal_socket = bn.outputs["Normal"]

    link_new(nt, p.outputs["BSDF"], out.inputs["Surface"])

    # Reflection vector r = reflect(-I, N); Geometry.Incoming points to the eye.
    neg_i = nodes.new("ShaderNodeVectorMath")
    neg_i.operation = "SCALE"
    neg_i.inputs["Scale"].default_value = -1.0
    link_new(nt, geom.outputs["Incoming"], neg_i.inputs[0])
    refl = nodes.new("ShaderNodeVectorMath")
    refl.operation = "REFLECT"
    link_new(nt, neg_i.outputs["Vector"], refl.inputs[0])
    link_new(nt, normal_socket, refl.inputs[1])
    ao = nodes.new("ShaderNodeAmbientOcclusion")
    ao.samples = 8
    ao.only_local = False
    ao.inside = False
    ao.inputs["Distance"].default_value = 50.0
    link_new(nt, refl.outputs["Vector"], ao.inputs["Normal"])
    aov_r = nodes.new("ShaderNodeOutputAOV")
    aov_r.aov_name = "ReflOcc"
    link_new(nt, ao.outputs["AO"], aov_r.inputs["Value"])

    aov_a = nodes.new("ShaderNodeOutputAOV")
    aov_a.aov_name = "Alpha"
    aov_a.inputs["Value"].default_value = 1.0
    return mat


def shade_smooth(obj):
    for poly in obj.data.polygons:
        poly.use_smooth = True


def build_scene(scene, bumped):
    bump_cfg = {
        "Sphere": dict(scale=5.0, detail=2.0, strength=0.35, distance=0.1),
        "Torus": dict(scale=7.0, detail=2.0, strength=0.45, distance=0.1),
    }

    def bump_for(name):
        return bump_cfg[name] if (bumped and name in BUMPED) else None

    # --- Sphere (1): glossy metal
    bpy.ops.mesh.primitive_uv_sphere_add(segments=96, ring_count=48, radius=0.85,
                                         location=(-1.56, -0.94, 0.85))
    sphere = bpy.context.active_object
    sphere.name = "Sphere"
    shade_smooth(sphere)
    sphere.pass_index = 1
    sphere.data.materials.append(make_material(
        "ChromeGold", (0.90, 0.66, 0.32), 1.0, 0.20, bump=bump_for("Sphere")))

    # --- Suzanne (2): red plastic, subdivided, facing the camera
    bpy.ops.mesh.primitive_monkey_add(size=1.6, location=(0.62, -0.51, 0.78),
                                      rotation=(math.radians(-8), 0.0, math.radians(40)))
    suz = bpy.context.active_object
    suz.name = "Suzanne"
    mod = suz.modifiers.new("Subsurf", "SUBSURF")
    mod.levels = 2
    mod.render_levels = 2
    shade_smooth(suz)
    suz.pass_index = 2
    suz.data.materials.append(make_material(
        "RedPlastic", (0.70, 0.06, 0.04), 0.0, 0.30, spec_level=0.5))

    # --- Torus (3): blue, mostly diffuse, tilted up
    tilt = math.radians(65)
    major, minor = 0.62, 0.24
    bpy.ops.mesh.primitive_torus_add(major_segments=128, minor_segments=48,
                                     major_radius=major, minor_radius=minor,
                                     location=(0.90, 1.69, major * math.sin(tilt) + minor),
                                     rotation=(tilt, 0.0, math.radians(20)))
    torus = bpy.context.active_object
    torus.name = "Torus"
    shade_smooth(torus)
    torus.pass_index = 3
    torus.data.materials.append(make_material(
        "BlueMatte", (0.10, 0.25, 0.70), 0.0, 0.50, spec_level=0.25, bump=bump_for("Torus")))

    # --- Ground (4)
    bpy.ops.mesh.primitive_plane_add(size=400.0, location=(0.0, 0.0, 0.0))
    ground = bpy.context.active_object
    ground.name = "Ground"
    ground.pass_index = 4
    ground.data.materials.append(make_material(
        "GroundChecker", (0.4, 0.4, 0.4), 0.0, 0.40, spec_level=0.3,
        checker=((0.20, 0.20, 0.20), (0.45, 0.45, 0.45), 1.0)))  # 1-unit squares

    # --- World: procedural sky, sun disc off (the sun lamp carries the sun)
    world = bpy.data.worlds.new("Sky")
    scene.world = world
    wnt = world.node_tree
    bg = wnt.nodes["Background"]
    sky = wnt.nodes.new("ShaderNodeTexSky")
    sky.sky_type = "SINGLE_SCATTERING"
    sky.sun_disc = False
    # Sun direction: elevation SUN_ELEV_DEG, azimuth SUN_AZ_DEG (counter-clockwise
    # from +X). The sky node measures its rotation from +Y towards +X, so
    # sun_rotation = 90 deg - azimuth (checked by rendering the sky with the disc on).
    sun_elev = math.radians(SUN_ELEV_DEG)
    az = math.radians(SUN_AZ_DEG)
    sky.sun_elevation = sun_elev
    sky.sun_rotation = (math.pi / 2 - az) % (2 * math.pi)
    sky.altitude = 0.0
    sky.air_density = 1.0
    sky.aerosol_density = 1.0
    sky.ozone_density = 1.0
    wnt.links.new(sky.outputs["Color"], bg.inputs["Color"])
    bg.inputs["Strength"].default_value = WORLD_STRENGTH
    world.light_settings.distance = 1.5  # AO pass distance

    # --- Sun lamp, aligned with the sky's (invisible) sun.
    sun_data = bpy.data.lights.new("Sun", "SUN")
    sun_data.energy = SUN_STRENGTH
    sun_data.angle = math.radians(SUN_ANGLE_DEG)
    sun = bpy.data.objects.new("Sun", sun_data)
    scene.collection.objects.link(sun)
    # direction *towards* the sun
    d = Vector((math.cos(sun_elev) * math.cos(az), math.cos(sun_elev) * math.sin(az), math.sin(sun_elev)))
    sun.rotation_euler = d.to_track_quat("Z", "Y").to_euler()  # lamp shines along -Z

    # --- Area light: rectangular key/highlight from camera-left
    area_data = bpy.data.lights.new("Area", "AREA")
    area_data.shape = "RECTANGLE"
    area_data.size = 2.5
    area_data.size_y = 1.2
    area_data.energy = 300.0
    area = bpy.data.objects.new("Area", area_data)
    scene.collection.objects.link(area)
    area.location = AREA_LOCATION
    to_target = Vector((0.0, 0.0, 0.8)) - area.location
    area.rotation_euler = (-to_target).to_track_quat("Z", "Y").to_euler()

    # --- Camera
    cam_data = bpy.data.cameras.new("Camera")
    cam_data.type = "PERSP"
    cam_data.lens_unit = "MILLIMETERS"
    cam_data.lens = LENS_MM
    cam_data.sensor_fit = "HORIZONTAL"
    cam_data.sensor_width = SENSOR_WIDTH_MM
    cam_data.shift_x = 0.0
    cam_data.shift_y = 0.0
    cam_data.clip_start = 0.05
    cam_data.clip_end = 1000.0
    cam = bpy.data.objects.new("Camera", cam_data)
    scene.collection.objects.link(cam)
    ca, ce = math.radians(CAMERA_AZIMUTH_DEG), math.radians(CAMERA_ELEVATION_DEG)
    cam.location = Vector(CAMERA_TARGET) + CAMERA_DISTANCE * Vector(
        (math.cos(ce) * math.cos(ca), math.cos(ce) * math.sin(ca), math.sin(ce)))
    look = Vector(CAMERA_TARGET) - cam.location
    cam.rotation_euler = look.to_track_quat("-Z", "Y").to_euler()
    scene.camera = cam
    return cam


def configure_render(scene, samples):
    r = scene.render
    r.engine = "CYCLES"
    r.resolution_x = WIDTH
    r.resolution_y = HEIGHT
    r.resolution_percentage = 100
    r.pixel_aspect_x = 1.0
    r.pixel_aspect_y = 1.0
    r.film_transparent = False
    r.use_border = False
    r.use_persistent_data = False
    r.threads_mode = "FIXED"
    r.threads = 2
    r.use_compositing = False
    r.use_sequencer = False

    c = scene.cycles
    c.device = "CPU"
    c.samples = samples
    c.seed = SEED
    c.use_animated_seed = False
    c.sampling_pattern = "TABULATED_SOBOL"
    c.use_adaptive_sampling = False
    c.use_denoising = False
    c.use_light_tree = True
    c.sample_clamp_direct = 0.0
    # Clamps single indirect samples (the sun/area light seen via the metal sphere
    # in the glossy ground). Clamping is applied before the passes are written,
    # so the light-pass identity still holds exactly.
    c.sample_clamp_indirect = 10.0
    c.max_bounces = 8
    c.diffuse_bounces = 4
    c.glossy_bounces = 4
    c.transmission_bounces = 0
    c.volume_bounces = 0
    c.transparent_max_bounces = 8
    c.caustics_reflective = False
    c.caustics_refractive = False
    c.blur_glossy = 1.0
    c.pixel_filter_type = "BLACKMAN_HARRIS"
    c.filter_width = 1.5

    vl = scene.view_layers[0]
    vl.name = "ViewLayer"
    vl.use_pass_combined = True
    vl.use_pass_z = True
    vl.use_pass_normal = True
    vl.use_pass_position = True
    vl.use_pass_object_index = True
    vl.use_pass_ambient_occlusion = True
    vl.use_pass_environment = True
    vl.use_pass_diffuse_direct = True
    vl.use_pass_diffuse_indirect = True
    vl.use_pass_diffuse_color = True
    vl.use_pass_glossy_direct = True
    vl.use_pass_glossy_indirect = True
    vl.use_pass_glossy_color = True
    vl.cycles.denoising_store_passes = False
    for name in ("Alpha", "ReflOcc"):
        aov = vl.aovs.add()
        aov.name = name
        aov.type = "VALUE"
        if not aov.is_valid:
            raise RuntimeError(f"AOV name {name!r} conflicts with a built-in pass")

    im = r.image_settings
    im.media_type = "MULTI_LAYER_IMAGE"
    im.file_format = "OPEN_EXR_MULTILAYER"
    im.color_depth = "16"
    im.exr_codec = "ZIP"
    im.use_exr_interleave = True
    im.use_preview = False
    r.use_file_extension = False
    # No metadata stamps (date, render time, ...) in the EXR header: keeps the
    # files byte-reproducible.
    for prop in r.bl_rna.properties:
        if prop.identifier.startswith("use_stamp"):
            setattr(r, prop.identifier, False)


def camera_json(cam, scene):
    data = cam.data
    # With sensor_fit HORIZONTAL the sensor width spans the image width.
    fov_x = 2.0 * math.degrees(math.atan(0.5 * data.sensor_width / data.lens))
    # cross-check with Blender's own angle_x
    assert abs(math.degrees(data.angle_x) - fov_x) < 1e-4, (data.angle_x, fov_x)
    mw = cam.matrix_world
    flat = [float(mw[i][j]) for i in range(4) for j in range(4)]
    return {
        "type": "perspective",
        "width": scene.render.resolution_x,
        "height": scene.render.resolution_y,
        "fov_x_deg": fov_x,
        "camera_to_world": flat,
    }


def render_one(out_dir, name, bumped, samples):
    scene = reset_scene()
    cam = build_scene(scene, bumped)
    configure_render(scene, samples)
    bpy.context.view_layer.update()
    path = os.path.join(out_dir, name)
    scene.render.filepath = path
    t0 = time.perf_counter()
    bpy.ops.render.render(write_still=True)
    dt = time.perf_counter() - t0
    print(f"[render_sample] wrote {path} in {dt:.1f} s", flush=True)
    return scene, cam, dt


# ----------------------------------------------------------------------------
# optional helpers (need openimageio)
# ----------------------------------------------------------------------------

def list_channels(path):
    try:
        import OpenImageIO as oiio
    except ImportError:
        return None
    inp = oiio.ImageInput.open(path)
    spec = inp.spec()
    nparts = 1
    while inp.seek_subimage(nparts, 0):
        nparts += 1
    inp.close()
    fmts = [str(spec.channelformat(i)) for i in range(spec.nchannels)]
    return nparts, list(zip(spec.channelnames, fmts)), str(spec.getattribute("compression"))


def write_preview(exr, png):
    try:
        import numpy as np
        import OpenImageIO as oiio
    except ImportError:
        print("[render_sample] openimageio not available: no preview", flush=True)
        return
    buf = oiio.ImageBuf(exr)
    names = list(buf.spec().channelnames)
    idx = [names.index(f"ViewLayer.Combined.{c}") for c in "RGB"]
    px = buf.get_pixels(oiio.FLOAT)[:, :, idx].astype(np.float64)
    px = np.clip(px, 0.0, 1.0)
    srgb = np.where(px <= 0.0031308, 12.92 * px, 1.055 * np.power(px, 1 / 2.4) - 0.055)
    out = oiio.ImageOutput.create(png)
    out.open(png, oiio.ImageSpec(px.shape[1], px.shape[0], 3, oiio.UINT8))
    out.write_image(np.ascontiguousarray(np.round(srgb * 255).astype(np.uint8)))
    out.close()
    print(f"[render_sample] preview {png}", flush=True)


def measure(out_dir):
    """Checks on the written files (needs openimageio); returns README lines."""
    try:
        import numpy as np
        import OpenImageIO as oiio
    except ImportError:
        return []

    def load(name):
        path = os.path.join(out_dir, name)
        if not os.path.exists(path):
            return None
        buf = oiio.ImageBuf(path)
        px = buf.get_pixels(oiio.FLOAT).astype(np.float64)
        return {n: px[:, :, i] for i, n in enumerate(buf.spec().channelnames)}

    def rgb(c, p):
        return np.stack([c[f"ViewLayer.{p}.{k}"] for k in "RGB"], -1)

    lines = ["## Measured on these files\n"]
    files = {n: load(n) for n in ("passes.exr", "bumped.exr")}
    for name, c in files.items():
        if c is None:
            continue
        rec = ((rgb(c, "Diffuse Direct") + rgb(c, "Diffuse Indirect")) * rgb(c, "Diffuse Color")
               + (rgb(c, "Glossy Direct") + rgb(c, "Glossy Indirect")) * rgb(c, "Glossy Color")
               + rgb(c, "Environment"))
        comb = rgb(c, "Combined")
        err = np.abs(rec - comb)
        rel = err / np.maximum(np.abs(comb), 1e-3)
        lines.append(f"- `{name}`: |Combined.rgb - ((DiffDir+DiffInd)*DiffCol + (GlossDir+GlossInd)*GlossCol + Env)| "
                     f"mean {err.mean():.2e}, max {err.max():.2e} (mean Combined {comb.mean():.3f}; "
                     f"max relative {rel.max():.1e}, i.e. half-float rounding).")
    a, b = files["passes.exr"], files["bumped.exr"]
    if a is not None and b is not None:
        ob = a["ViewLayer.Object Index.X"]
        same = all(np.array_equal(a[f"ViewLayer.{p}"], b[f"ViewLayer.{p}"])
                   for p in ("Object Index.X", "Depth.Z", "Position.X", "Position.Y", "Position.Z"))
        na = np.stack([a[f"ViewLayer.Normal.{k}"] for k in "XYZ"], -1)
        nb = np.stack([b[f"ViewLayer.Normal.{k}"] for k in "XYZ"], -1)
        diff = np.abs(na - nb).max(-1) > 0
        ids, counts = np.unique(ob[diff], return_counts=True)
        per_id = ", ".join(f"IndexOB {int(i)}: {n}" for i, n in zip(ids, counts))
        lines.append(f"- IndexOB, Depth, Position identical in both files: {same}.")
        # how far from a bumped object do the differences on unbumped ids reach?
        bumped_ids = [i for i, n, _, _ in OBJECTS if n in BUMPED]
        near = np.isin(ob, bumped_ids)
        other = diff & ~near
        reach = 0
        while (other & ~near).any() and reach < 10:
            reach += 1
            grown = near.copy()
            grown[1:, :] |= near[:-1, :]
            grown[:-1, :] |= near[1:, :]
            grown[:, 1:] |= near[:, :-1]
            grown[:, :-1] |= near[:, 1:]
            grown[1:, 1:] |= near[:-1, :-1]
            grown[:-1, :-1] |= near[1:, 1:]
            grown[1:, :-1] |= near[:-1, 1:]
            grown[:-1, 1:] |= near[1:, :-1]
            near = grown
        lines.append(f"- Normal differs between the files on {int(diff.sum())} of {ob.size} pixels ({per_id}); "
                     f"the {int(other.sum())} on unbumped ids are all within {reach} px (Chebyshev) of a bumped "
                     "object's pixels: silhouette pixels, since Normal is averaged over the pixel filter "
                     "footprint while IndexOB is the centre ray.")
        for k in (1, 3):
            m = ob == k
            ua = na[m] / np.maximum(np.linalg.norm(na[m], axis=1, keepdims=True), 1e-12)
            ub = nb[m] / np.maximum(np.linalg.norm(nb[m], axis=1, keepdims=True), 1e-12)
            ang = np.degrees(np.arccos(np.clip((ua * ub).sum(1), -1, 1)))
            lines.append(f"- bump on IndexOB {k}: normal tilt mean {ang.mean():.1f} deg, 95th percentile "
                         f"{np.quantile(ang, 0.95):.1f} deg, max {ang.max():.1f} deg.")
    lines.append("")
    return lines


def write_readme(out_dir, times, samples, cam_info):
    lines = []
    lines.append("# shapecomp sample render (Blender Cycles)\n")
    lines.append(f"Generated by `tools/render_sample.py` with Blender {bpy.app.version_string} "
                 f"(PyPI `bpy=={bpy.app.version_string}`, Python {sys.version.split()[0]}). "
                 "See the script's docstring for all settings.\n")
    lines.append("## Files\n")
    lines.append("| file | content |\n| --- | --- |")
    lines.append("| `passes.exr` | unbumped scene: single-part multilayer EXR, ZIP, half colour / float32 data passes |")
    lines.append("| `bumped.exr` | same scene, camera, seed, samples; Sphere and Torus with a Noise-driven Bump node (same passes) |")
    lines.append("| `camera.json` | perspective camera: width, height, horizontal FOV, camera_to_world (row-major 4x4, Blender matrix_world; camera looks down local -Z, +Y up) |")
    lines.append("")
    lines.append(f"Resolution {WIDTH}x{HEIGHT}, {samples} samples/pixel, seed {SEED}, adaptive sampling off, "
                 "denoising off, indirect clamp 10, film opaque (sky visible). "
                 f"Camera: lens {LENS_MM} mm, sensor width {SENSOR_WIDTH_MM} mm (fit HORIZONTAL), "
                 f"fov_x = {cam_info['fov_x_deg']:.4f} deg.\n")
    lines.append("## Objects\n")
    lines.append("| IndexOB | object | material | bumped in bumped.exr |\n| --- | --- | --- | --- |")
    lines.append("| 0 | (sky / no surface) | world: Nishita single-scattering sky, sun disc off | - |")
    for idx, name, mat, desc in OBJECTS:
        b = "yes (Noise -> Bump)" if name in BUMPED else "no"
        lines.append(f"| {idx} | {name} | {mat}: {desc} | {b} |")
    lines.append("")
    lines.append("Lights: sun lamp (2.5 W/m², 4° angle, elevation 38°, azimuth 250°) and a 2.5 x 1.2 m area light (300 W); "
                 "world strength 0.1. Principled BSDF only: no emission, transmission, subsurface, volume.\n")
    lines.append("Bump (bumped.exr only): Noise texture in object coordinates -> Bump node -> BSDF normal. "
                 "Sphere: scale 5, detail 2, strength 0.35, distance 0.1. "
                 "Torus: scale 7, detail 2, strength 0.45, distance 0.1. Geometry is unchanged, so IndexOB, "
                 "Depth and Position match passes.exr.\n")
    lines.append("## Channels\n")
    for fname in ("passes.exr", "bumped.exr"):
        info = list_channels(os.path.join(out_dir, fname))
        if info is None:
            continue
        nparts, chans, comp = info
        lines.append(f"`{fname}` ({nparts} part, compression {comp}, "
                     f"{os.path.getsize(os.path.join(out_dir, fname))} bytes):\n")
        lines.append("```")
        for n, f in chans:
            lines.append(f"{n}  {f}")
        lines.append("```\n")
    lines.append("Conventions: Combined.A is 1 everywhere (film opaque); `Alpha.X` is a custom AOV holding "
                 "surface coverage (1 on objects and ground, 0 on sky, fractional at silhouettes against the sky). "
                 "`ReflOcc.X`: 1 = reflected rays escape to the environment, 0 = they hit the scene "
                 "(Ambient Occlusion node fed with the reflection vector of the shading normal, distance 50, "
                 "only-local off; a hemisphere around r, so it is an approximation); 0 on sky. "
                 "Normal is world space and averaged over samples (shorter than unit at silhouettes); "
                 "IndexOB, Depth (planar camera depth) and Position come from the pixel-centre ray. "
                 "Depth on sky is 1e10, Position and Normal on sky are 0.\n")
    lines.append("Identity: `Combined.rgb = (DiffDir+DiffInd)*DiffCol + (GlossDir+GlossInd)*GlossCol + Env` "
                 "up to half-float rounding.\n")
    lines.extend(measure(out_dir))
    lines.append("## Render times (2 CPU threads, shared machine)\n")
    for k, v in times.items():
        lines.append(f"- `{k}`: {v:.1f} s")
    lines.append("")
    with open(os.path.join(out_dir, "README.md"), "w") as f:
        f.write("\n".join(lines))


def main(argv):
    if "--" in argv:
        argv = argv[argv.index("--") + 1:]
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, help="output directory (e.g. tests/data/sample)")
    ap.add_argument("--samples", type=int, default=512)
    ap.add_argument("--only", choices=("passes", "bumped"), default=None)
    ap.add_argument("--preview-dir", default=None, help="write sRGB PNG previews of Combined here")
    ap.add_argument("--no-readme", action="store_true")
    args = ap.parse_args(argv)
    out_dir = os.path.abspath(args.out)
    os.makedirs(out_dir, exist_ok=True)

    times = {}
    cam_info = None
    jobs = [("passes.exr", False), ("bumped.exr", True)]
    if args.only:
        jobs = [j for j in jobs if j[0].startswith(args.only)]
    for name, bumped in jobs:
        scene, cam, dt = render_one(out_dir, name, bumped, args.samples)
        times[name] = dt
        cam_info = camera_json(cam, scene)
        if args.preview_dir:
            os.makedirs(args.preview_dir, exist_ok=True)
            write_preview(os.path.join(out_dir, name),
                          os.path.join(args.preview_dir, name.replace(".exr", ".png")))

    with open(os.path.join(out_dir, "camera.json"), "w") as f:
        json.dump(cam_info, f, indent=2)
        f.write("\n")
    if not args.no_readme:
        write_readme(out_dir, times, args.samples, cam_info)
    for name, _ in jobs:
        info = list_channels(os.path.join(out_dir, name))
        if info:
            print(f"[render_sample] {name}: {info[0]} part(s), {info[2]}")
            for n, f in info[1]:
                print(f"    {n} {f}")


if __name__ == "__main__":
    main(sys.argv[1:])
