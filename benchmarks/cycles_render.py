"""Blender Cycles side of benchmarks/datagen_quality.py: renders a scene exported by it.

Runs under a Python that has ``bpy`` (Blender as a module), not the project's venv:
bpy 5.0.1, the newest for Python 3.11, pins numpy < 2, which the project cannot use, so it
lives in its own venv (see benchmarks/README.md, "datagen_quality")::

    python3.11 -m venv .venv-cycles && .venv-cycles/bin/pip install bpy==5.0.1
    .venv-cycles/bin/python benchmarks/cycles_render.py SCENE.npz JOBS.json OUT_DIR

SCENE.npz (written by datagen_quality.export_scene): ``meta`` (a JSON string: image size,
intrinsics K, the OpenCV camera-to-world pose, the environment radiance, the path length,
and per mesh its material) and the arrays ``v{i}`` (n, 3) world vertices in mm, ``f{i}``
(m, 3) triangles, ``uv{i}`` (n, 2) for textured meshes, ``tex{k}`` (H, W, 3) linear RGB.
Materials: principled (base colour, roughness, specular -> Specular IOR Level, metallic),
textured principled (the room), or emission (the light panels, radiance as strength 1
colour). JOBS.json: a list of ``{"name", "spp", "denoise", "seed"}``. For each job it
writes OUT_DIR/NAME.npy, the (H, W, 3) float32 linear RGB render, and OUT_DIR/times.json,
the seconds of each render (``bpy.ops.render.render``, the scene already synchronised by a
1-spp warm-up render with persistent data, so that the BVH is built once per scene, as
Mitsuba builds its scene once).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import bpy
import numpy as np
from mathutils import Matrix


def _material(name: str, m: dict, images: list) -> bpy.types.Material:
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nt = mat.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    if m["type"] == "emission":
        em = nt.nodes.new("ShaderNodeEmission")
        em.inputs["Color"].default_value = (*m["radiance"], 1.0)
        em.inputs["Strength"].default_value = 1.0
        nt.links.new(em.outputs["Emission"], out.inputs["Surface"])
        return mat
    bsdf = nt.nodes.new("ShaderNodeBsdfPrincipled")
    bsdf.inputs["Roughness"].default_value = m["roughness"]
    bsdf.inputs["Metallic"].default_value = m.get("metallic", 0.0)
    bsdf.inputs["Specular IOR Level"].default_value = m.get("specular", 0.5)
    if m["type"] == "textured":
        tex = nt.nodes.new("ShaderNodeTexImage")
        tex.image = images[m["texture"]]
        tex.interpolation = "Linear"
        uv = nt.nodes.new("ShaderNodeUVMap")
        nt.links.new(uv.outputs["UV"], tex.inputs["Vector"])
        nt.links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
    else:
        bsdf.inputs["Base Color"].default_value = (*m["base_color"], 1.0)
    nt.links.new(bsdf.outputs["BSDF"], out.inputs["Surface"])
    return mat


def build(scene_npz: Path) -> dict:
    """Replace Blender's startup scene by the exported one; returns its metadata."""
    data = np.load(scene_npz)
    meta = json.loads(str(data["meta"]))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    images = []
    for k in range(meta["n_textures"]):
        t = data[f"tex{k}"].astype(np.float32)
        h, w = t.shape[:2]
        img = bpy.data.images.new(f"tex{k}", w, h, alpha=False, float_buffer=True)
        img.colorspace_settings.name = "Non-Color"  # raw linear values, as Mitsuba's raw bitmap
        rgba = np.concatenate([t[::-1], np.ones((h, w, 1), np.float32)], axis=2)  # Blender rows bottom-up
        img.pixels.foreach_set(rgba.ravel())
        images.append(img)
    for i, m in enumerate(meta["meshes"]):
        me = bpy.data.meshes.new(f"m{i}")
        v, f = data[f"v{i}"], data[f"f{i}"]
        me.from_pydata(v.tolist(), [], f.tolist())
        if f"uv{i}" in data:
            uv = data[f"uv{i}"]
            layer = me.uv_layers.new(name="UVMap")
            loops = np.empty(len(me.loops), np.int64)
            me.loops.foreach_get("vertex_index", loops)
            layer.data.foreach_set("uv", uv[loops].astype(np.float32).ravel())
        me.materials.append(_material(f"mat{i}", m, images))
        sc.collection.objects.link(bpy.data.objects.new(f"o{i}", me))  # flat shading, as Mitsuba's face normals
    world = bpy.data.worlds.new("world")
    world.use_nodes = True
    bg = world.node_tree.nodes["Background"]
    bg.inputs["Color"].default_value = (*([meta["env_radiance"]] * 3), 1.0)
    bg.inputs["Strength"].default_value = 1.0
    sc.world = world
    W, H, K = meta["width"], meta["height"], np.array(meta["K"])
    cam = bpy.data.cameras.new("cam")
    cam.sensor_fit = "HORIZONTAL"
    cam.sensor_width = 36.0
    cam.lens = K[0, 0] * 36.0 / W
    cam.shift_x = (W / 2 - K[0, 2]) / max(W, H)
    cam.shift_y = (K[1, 2] - H / 2) / max(W, H)
    cam.clip_start, cam.clip_end = 10.0, 20000.0
    obj = bpy.data.objects.new("cam", cam)
    T = np.array(meta["T_world_cam"]) @ np.diag([1.0, -1.0, -1.0, 1.0])  # OpenCV -> Blender camera axes
    obj.matrix_world = Matrix(T.tolist())
    sc.collection.objects.link(obj)
    sc.camera = obj
    r = sc.render
    r.engine = "CYCLES"
    r.resolution_x, r.resolution_y, r.resolution_percentage = W, H, 100
    r.use_persistent_data = True
    r.image_settings.file_format = "OPEN_EXR"
    r.image_settings.color_depth = "32"
    r.image_settings.exr_codec = "NONE"
    sc.view_settings.view_transform = "Standard"
    cy = sc.cycles
    cy.device = "CPU"
    cy.use_adaptive_sampling = False  # equal samples per pixel, as Mitsuba's
    cy.max_bounces = cy.diffuse_bounces = cy.glossy_bounces = meta["max_depth"] - 1
    cy.transparent_max_bounces = cy.transmission_bounces = meta["max_depth"] - 1
    cy.denoiser = "OPENIMAGEDENOISE"
    cy.denoising_input_passes = "RGB_ALBEDO_NORMAL"
    cy.denoising_prefilter = "ACCURATE"
    cy.use_animated_seed = False
    return meta


def render(out: Path, spp: int, denoise: bool, seed: int) -> float:
    """Render the scene to OUT (EXR, linear); returns the seconds of the render itself."""
    sc = bpy.context.scene
    sc.cycles.samples = spp
    sc.cycles.use_denoising = denoise
    sc.cycles.seed = seed
    t0 = time.perf_counter()
    bpy.ops.render.render(write_still=False)
    dt = time.perf_counter() - t0
    bpy.data.images["Render Result"].save_render(str(out))
    return dt


def main() -> None:
    scene_npz, jobs_json, out_dir = (Path(a) for a in sys.argv[1:4])
    out_dir.mkdir(parents=True, exist_ok=True)
    meta = build(scene_npz)
    W, H = meta["width"], meta["height"]
    render(out_dir / "warmup.exr", 1, False, 0)  # sync the scene and build the BVH once
    times = {}
    for job in json.loads(jobs_json.read_text()):
        exr = out_dir / f"{job['name']}.exr"
        times[job["name"]] = render(exr, int(job["spp"]), bool(job["denoise"]), int(job["seed"]))
        img = bpy.data.images.load(str(exr))
        px = np.empty(W * H * 4, np.float32)
        img.pixels.foreach_get(px)
        bpy.data.images.remove(img)
        np.save(out_dir / f"{job['name']}.npy", px.reshape(H, W, 4)[::-1, :, :3].copy())
        exr.unlink()
    (out_dir / "times.json").write_text(json.dumps(times))


if __name__ == "__main__":
    main()
