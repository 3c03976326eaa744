"""Blender baseline for bench/render.py (the paper's renderer). Runs in Blender's OWN Python.

Not a pipeline dependency. Make its venv (Python 3.11, about 400 MB):

    python3.11 -m venv /tmp/bpyvenv && /tmp/bpyvenv/bin/pip install 'numpy<2' 'bpy==4.2.0'

Usage (bench/render.py calls it when it finds that venv, or BPY_PYTHON=/path/to/python):

    /tmp/bpyvenv/bin/python bench/blender_render.py JOB.json

JOB.json: {"ply": mesh.ply, "poses": [[x, y, z, yaw], ...], "width": W, "height": H,
"fov_deg": F, "threads": T, "engine": "CYCLES" | "DEFAULT", "out_dir": dir}. Prints one JSON
line: {"engine", "frames", "load_s", "first_s", "per_frame_s" (median after the first), "error"}.
The camera follows indoornav's convention (yaw CCW from +x, pitch and roll 0, horizontal FOV).
"""

from __future__ import annotations

import json
import math
import os
import sys
import time


def main(job_path: str) -> None:
    job = json.load(open(job_path))
    res = {"engine": job["engine"], "frames": 0, "error": None}
    try:
        import bpy

        t0 = time.perf_counter()
        bpy.ops.wm.read_factory_settings(use_empty=True)
        scene = bpy.context.scene
        bpy.ops.wm.ply_import(filepath=job["ply"])
        obj = bpy.context.selected_objects[0]
        mat = bpy.data.materials.new("vcol")
        mat.use_nodes = True
        nt = mat.node_tree
        # Vertex colours as emission: the building is closed (ceiling), so no outside light
        # gets in; emission shows the colours as our renderer does, without light transport.
        for node in list(nt.nodes):
            if node.type != "OUTPUT_MATERIAL":
                nt.nodes.remove(node)
        out = next(nd for nd in nt.nodes if nd.type == "OUTPUT_MATERIAL")
        emit = nt.nodes.new("ShaderNodeEmission")
        attr = nt.nodes.new("ShaderNodeVertexColor")
        if obj.data.color_attributes:
            attr.layer_name = obj.data.color_attributes[0].name
        nt.links.new(attr.outputs["Color"], emit.inputs["Color"])
        nt.links.new(emit.outputs["Emission"], out.inputs["Surface"])
        scene.view_settings.view_transform = "Standard"
        obj.data.materials.append(mat)
        sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))
        sun.rotation_euler = (0.6, 0.3, 0.0)
        scene.collection.objects.link(sun)
        cam_data = bpy.data.cameras.new("cam")
        cam_data.sensor_fit = "HORIZONTAL"
        cam_data.angle = math.radians(job["fov_deg"])
        cam_data.clip_start = 0.01
        cam = bpy.data.objects.new("cam", cam_data)
        scene.collection.objects.link(cam)
        scene.camera = cam
        r = scene.render
        r.resolution_x, r.resolution_y, r.resolution_percentage = job["width"], job["height"], 100
        r.image_settings.file_format = "PNG"
        r.threads_mode = "FIXED"
        r.threads = int(job["threads"])
        if job["engine"] == "CYCLES":
            r.engine = "CYCLES"
            scene.cycles.device = "CPU"
            scene.cycles.samples = 1
            scene.cycles.use_denoising = False
            scene.cycles.use_adaptive_sampling = False
            r.use_persistent_data = True
        else:
            res["engine"] = f"DEFAULT ({r.engine})"
        res["load_s"] = time.perf_counter() - t0
        times = []
        for i, (x, y, z, yaw) in enumerate(job["poses"]):
            cam.location = (x, y, z)
            # Blender cameras look along local -Z with +Y up: tilt up 90 deg, then yaw - 90 deg.
            cam.rotation_euler = (math.pi / 2, 0.0, yaw - math.pi / 2)
            r.filepath = os.path.join(job["out_dir"], f"{res['engine'][:6]}_{i:04d}.png")
            t = time.perf_counter()
            bpy.ops.render.render(write_still=True)
            times.append(time.perf_counter() - t)
            res["frames"] = i + 1
        res["first_s"] = times[0]
        rest = sorted(times[1:]) or times
        res["per_frame_s"] = rest[len(rest) // 2]
    except Exception as e:  # report, never crash the caller
        res["error"] = f"{type(e).__name__}: {e}"
    sys.stdout.flush()
    print("BLENDER_RESULT " + json.dumps(res), flush=True)


if __name__ == "__main__":
    main(sys.argv[1])
