"""Pictures for docs/quickstart.md from the demo's outputs (run `./dev demo` first).

    .venv/bin/python tools/docs_images.py

Writes docs/img/demo-overlay.png (the fitted hand over a camera frame, from out/demo/overlay.png)
and docs/img/demo-blender.png (the baked rig in out/demo/demo.blend, rendered by Workbench).
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "out" / "demo"
IMG = ROOT / "docs" / "img"


def render_blend(blend: Path, png: Path, frame: int) -> None:
    import bpy
    from mathutils import Vector

    bpy.ops.wm.open_mainfile(filepath=str(blend))
    scene = bpy.context.scene
    scene.frame_set(frame)
    rig = next(o for o in scene.objects if o.type == "ARMATURE")
    meshes = [o for o in scene.objects if o.type == "MESH"]
    dg = bpy.context.evaluated_depsgraph_get()
    pts = [
        o.evaluated_get(dg).matrix_world @ Vector(c)
        for o in meshes
        for c in o.evaluated_get(dg).bound_box
    ] or [rig.matrix_world.translation]
    centre = sum(pts, Vector()) / len(pts)
    size = max((p - centre).length for p in pts)
    cam_data = bpy.data.cameras.new("DocsCamera")
    cam = bpy.data.objects.new("DocsCamera", cam_data)
    scene.collection.objects.link(cam)
    cam.location = centre + Vector((-0.5, -1.0, 0.35)).normalized() * size * 4.2
    cam.rotation_euler = (centre - cam.location).to_track_quat("-Z", "Y").to_euler()
    scene.camera = cam
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.display.shading.light = "STUDIO"
    scene.display.shading.color_type = "MATERIAL"
    scene.display.shading.show_cavity = True
    scene.render.resolution_x, scene.render.resolution_y = 640, 480
    scene.render.film_transparent = False
    scene.render.filepath = str(png)
    scene.render.image_settings.file_format = "PNG"
    bpy.ops.render.render(write_still=True)


def main() -> int:
    if not (OUT / "demo.blend").exists():
        print("run ./dev demo first (out/demo/demo.blend is missing)", file=sys.stderr)
        return 2
    IMG.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(OUT / "overlay.png", IMG / "demo-overlay.png")
    render_blend(OUT / "demo.blend", IMG / "demo-blender.png", frame=31)
    print(f"wrote {IMG / 'demo-overlay.png'} and {IMG / 'demo-blender.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
