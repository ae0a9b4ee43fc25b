#!/usr/bin/env python3
"""Render shapecomp's ground-truth scene suite with Blender Cycles.

Six small scenes, each rendered twice from the same scene, camera, seed and sample count:

* ``passes.exr`` -- the scene as modelled;
* ``bumped.exr`` -- the same scene with a shader-level 3D bump (Cycles Bump node fed by a
  procedural texture in object coordinates) on some objects. Geometry is unchanged, so
  IndexOB, Depth and Position equal passes.exr's; its Normal pass is the modified normal
  buffer and its Combined the ground truth of a reshading;

plus ``camera.json`` (format of tests/data/sample/camera.json) per scene and one
``README.md`` for the suite.

Scenes (IndexOB in brackets; the ground or table is always the last index):

=========  =================================================================================
sphere     glossy white-blue dielectric sphere [1, bumped] on a grey checker ground [2]
suzanne    subdivided red plastic Suzanne [1, bumped], ground [2]
vase       lathe vase (revolved profile), glazed green ceramic [1, bumped with rings], ground [2]
tabletop   gold sphere [1, bumped], red bevelled cube [2], glossy teal cylinder [3, bumped],
           matte cream torus [4], glossy table top [5]: objects reflect each other
textured   sphere with a spatially varying albedo (brick texture) [1, bumped], ground [2]
mirror     near-mirror silver torus (metallic, roughness 0.03) [1, bumped], ground [2]
=========  =================================================================================

Lighting (all scenes): a procedural HDR world built here from shader nodes -- a Nishita
single-scattering sky (sun disc off, strength 0.15) plus a ring of bright rectangular
"softbox" panels (a 3D checker on the direction, masked to elevations 8-40 degrees,
radiance 1.2) -- and a sun lamp (2 W/m^2, 3 degrees wide) for a sharp shadow and highlight.
Reflections of the panels give the glossy and mirror objects sharp structure.

Passes: those of tools/render_sample.py (same render settings, same channel names
``ViewLayer.<pass>.<channel>``, single-part multilayer EXR, ZIP, half colour passes and
float32 data passes), including the two custom AOVs:

* ``Alpha.X`` -- surface coverage (1 on surfaces, 0 on sky, fractional at silhouettes);
* ``ReflOcc.X`` -- reflection occlusion, 1 = reflected rays escape to the environment, 0 =
  they hit the scene, 0 on sky. An Ambient Occlusion shader node (distance 50, 8 samples,
  only-local off) whose normal is the mirror reflection vector of the shading normal (so it
  follows the bump): it integrates a cosine hemisphere around r, not the glossy lobe, and so
  approximates the escaping fraction (a lone convex object reads about 0.85 at grazing).

Run (the twelve renders take about 80 s of CPU time; 7 minutes wall time on a busy 2-core machine)::

    /work/venv-bpy/bin/python tools/scenes.py --out tests/data/scenes [--samples 32]
        [--only sphere,vase] [--preview-dir /tmp/scene_previews]

Deterministic: fixed seed 0, no adaptive sampling, no denoising, fixed sample count, no
random numbers in the scene construction. Reruns give the same pixels up to last-bit float
differences in a few pixels (Cycles/Embree scene build).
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

WIDTH, HEIGHT = 160, 120
DEFAULT_SAMPLES = 32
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

def make_material(name, base, metallic, roughness, spec_level=0.5, albedo=None, bump=None):
    """Principled BSDF with the Alpha and ReflOcc AOVs.

    albedo: None, ("checker", c1, c2, scale) or ("brick", c1, c2, mortar, scale): a
    procedural base colour in object coordinates.
    bump: None or dict(kind="noise"|"wave", scale, strength, distance[, detail]): a
    procedural height in object coordinates through a Bump node into the BSDF normal (and
    into the reflection vector of ReflOcc).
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
        normal_socket = bn.outputs["Normal"]
    links.new(p.outputs["BSDF"], out.inputs["Surface"])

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


def add_ground(index, mat, z=0.0):
    bpy.ops.mesh.primitive_plane_add(size=400.0, location=(0.0, 0.0, z))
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


def scene_suzanne(bumped):
    b = dict(kind="noise", scale=6.0, strength=0.4, distance=0.1) if bumped else None
    bpy.ops.mesh.primitive_monkey_add(size=1.8, location=(0, 0, 0.9),
                                      rotation=(math.radians(-8), 0, math.radians(-70)))
    suz = bpy.context.active_object
    mod = suz.modifiers.new("Subsurf", "SUBSURF")
    mod.levels = mod.render_levels = 2
    finish(suz, "Suzanne", 1, make_material("RedPlastic", (0.70, 0.06, 0.04), 0.0, 0.28, 0.5, bump=b))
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
}


# ----------------------------------------------------------------------------
# world, lights, camera
# ----------------------------------------------------------------------------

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


def render(out_dir, name, bumped, samples):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    build, _ = SCENES[name]
    view = build(bumped)
    build_world(scene)
    cam = build_camera(scene, *view)
    rs.WIDTH, rs.HEIGHT, rs.SEED = WIDTH, HEIGHT, 0
    rs.configure_render(scene, samples)
    bpy.context.view_layer.update()
    path = os.path.join(out_dir, name, "bumped.exr" if bumped else "passes.exr")
    scene.render.filepath = path
    t0 = time.perf_counter()
    bpy.ops.render.render(write_still=True)
    dt = time.perf_counter() - t0
    print(f"[scenes] {path}: {dt:.1f} s", flush=True)
    return rs.camera_json(cam, scene), dt


def write_readme(out_dir, samples, times):
    lines = ["# Ground-truth scene suite (Blender Cycles)", "",
             f"Rendered by `tools/scenes.py` with Blender {bpy.app.version_string} (PyPI `bpy`), see its "
             "docstring for the scenes, lights and pass conventions. Every scene directory holds:", "",
             "| file | content |", "| --- | --- |",
             "| `passes.exr` | the scene: single-part multilayer EXR (ZIP; colour passes half, Normal, Position, "
             "Depth, Object Index and the AOVs float32), channels `ViewLayer.<pass>.<channel>` as in "
             "tests/data/sample |",
             "| `bumped.exr` | the same scene, camera, seed and samples with a 3D bump (Bump node on a "
             "procedural texture) on the objects marked below: Normal = modified normals, Combined = ground truth |",
             "| `camera.json` | perspective camera, format of tests/data/sample/camera.json |", "",
             f"Resolution {WIDTH}x{HEIGHT}, {samples} samples per pixel, seed 0, adaptive sampling and denoising "
             "off, indirect clamp 10, Blackman-Harris 1.5 px filter, film opaque.", "",
             "Passes: Combined, Diffuse Direct/Indirect/Color, Glossy Direct/Indirect/Color, Environment, Normal "
             "(world space, averaged over samples), Object Index, Ambient Occlusion (distance 1.5), Depth, "
             "Position, and the AOVs `Alpha.X` (coverage) and `ReflOcc.X` (reflection occlusion: 1 = reflected "
             "rays escape, 0 = they hit the scene, 0 on sky; an AO node around the reflection vector, so an "
             "approximation). Combined = (DiffDir+DiffInd)*DiffCol + (GlossDir+GlossInd)*GlossCol + Env.", "",
             "Lighting: procedural HDR world (sky at 0.15 plus a ring of bright checker panels at elevations "
             "8-40 deg, radiance 1.2) and a 2 W/m^2 sun lamp, 3 deg wide.", "",
             "Re-render (needs the `bpy` 5.0.1 wheel on Python 3.11, not needed by the tests):", "",
             "```", "python3.11 -m venv /work/venv-bpy && /work/venv-bpy/bin/pip install bpy==5.0.1",
             f"/work/venv-bpy/bin/python tools/scenes.py --out tests/data/scenes --samples {samples}", "```", "",
             "## Scenes", "", "| scene | IndexOB | object | material | bumped |", "| --- | --- | --- | --- | --- |"]
    for name, (_, objs) in SCENES.items():
        for idx, obj, mat, bumped in objs:
            lines.append(f"| {name} | {idx} | {obj} | {mat} | {'yes' if bumped else 'no'} |")
    lines += ["", "## Last render (2 CPU threads)", "", "| scene | passes.exr | bumped.exr | bytes on disk |",
              "| --- | --- | --- | --- |"]
    total = 0
    for name in SCENES:
        d = os.path.join(out_dir, name)
        size = sum(os.path.getsize(os.path.join(d, f)) for f in os.listdir(d))
        total += size
        t = times.get(name, {})
        lines.append(f"| {name} | {t.get(False, float('nan')):.1f} s | {t.get(True, float('nan')):.1f} s | {size} |")
    lines += ["", f"Total {total} bytes.", ""]
    with open(os.path.join(out_dir, "README.md"), "w") as f:
        f.write("\n".join(lines))


def main(argv):
    import json
    if "--" in argv:
        argv = argv[argv.index("--") + 1:]
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--samples", type=int, default=DEFAULT_SAMPLES)
    ap.add_argument("--only", default=None, help="comma-separated scene names")
    ap.add_argument("--preview-dir", default=None)
    args = ap.parse_args(argv)
    out_dir = os.path.abspath(args.out)
    names = args.only.split(",") if args.only else list(SCENES)
    times = {}
    for name in names:
        os.makedirs(os.path.join(out_dir, name), exist_ok=True)
        for bumped in (False, True):
            cam, dt = render(out_dir, name, bumped, args.samples)
            times.setdefault(name, {})[bumped] = dt
            if args.preview_dir:
                os.makedirs(args.preview_dir, exist_ok=True)
                rs.write_preview(os.path.join(out_dir, name, "bumped.exr" if bumped else "passes.exr"),
                                 os.path.join(args.preview_dir, f"{name}_{'bumped' if bumped else 'passes'}.png"))
        with open(os.path.join(out_dir, name, "camera.json"), "w") as f:
            json.dump(cam, f, indent=2)
            f.write("\n")
    if not args.only:
        write_readme(out_dir, args.samples, times)


if __name__ == "__main__":
    main(sys.argv[1:])
