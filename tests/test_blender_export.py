"""Export (handcapture.blender.export) through Blender's own exporters, re-imported and compared with
the track; the Figure 11 CSV; the `bake` command.  Runs under bpy 5.0.1 and 4.2.23."""

from __future__ import annotations

import csv
import json
import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from handcapture.blender import export as E  # noqa: E402
from handcapture.blender import keying as K  # noqa: E402
from handcapture.blender import rig as R  # noqa: E402
from handcapture.blender import scene as S  # noqa: E402
from handcapture.errors import InputError  # noqa: E402
from handcapture.hand import poses  # noqa: E402
from handcapture.hand.model import (  # noqa: E402
    ANGLE_INDEX,
    ANGLE_NAMES,
    Pose,
    euler_matrix,
    forward,
    subject_from_size,
)
from handcapture.io import figure11  # noqa: E402
from handcapture.io.files import read_track, track_dict, write_track  # noqa: E402


@pytest.fixture(autouse=True)
def empty_scene():
    S.reset_scene()
    yield


def motion_track(path, subject, n=10):
    """A short feasible motion (fingerspelling) with a moving, turning hand and a bent wrist."""
    pose = poses.spell("CAB", subject)
    pose = pose[np.linspace(0, len(pose) - 1, n).round().astype(int)]
    pose.position[:] = np.linspace([0, -50, 300], [40, -80, 350], n)
    pose.orientation[:] = np.linspace([0, 0, 0], [25, -35, 50], n)
    pose.angles[:, ANGLE_INDEX["wrist"]] = np.linspace([0, 0, 0], [20, 10, -15], n)
    write_track(path, track_dict(subject, pose, forward(subject, pose), fps=24.0))
    return read_track(path)


def _rot(m) -> np.ndarray:
    r = np.array(m)[:3, :3]
    return r / np.linalg.norm(r, axis=0)  # drop any scale


def _similarity(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Rotation G with dst ~ s G src + t (Umeyama), from (N, 3) point sets."""
    a, b = src - src.mean(0), dst - dst.mean(0)
    u, _s, vt = np.linalg.svd(b.T @ a)
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1, 1, d]) @ vt


def reimported_angles(subject, path, n):
    """Import `path` into an empty scene; per frame, each channel bone's rotation as a matrix in the
    ORIGINAL rig's bone frame (importers may re-orient bones and the whole armature), plus the
    frame count of the imported animation."""
    S.reset_scene()
    ext = path.suffix.lower()
    if ext == ".fbx":
        bpy.ops.import_scene.fbx(filepath=str(path))
    elif ext == ".bvh":
        bpy.ops.import_anim.bvh(filepath=str(path), rotate_mode="NATIVE")
    else:
        bpy.ops.import_scene.gltf(filepath=str(path))
    arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    first, last = (round(x) for x in arm.animation_data.action.frame_range)
    layout = {b.name: b for b in R.rest_layout(subject)}
    names = [n for n in layout if n in arm.data.bones]
    assert len(names) == len(layout)
    mw = np.array(arm.matrix_world)
    q = {b: mw[:3, :3] @ _rot(arm.data.bones[b].matrix_local) for b in names}  # imported rest
    heads = np.array(
        [mw[:3, :3] @ np.array(arm.data.bones[b].head_local) + mw[:3, 3] for b in names]
    )
    g = _similarity(np.array([layout[b].head for b in names]), heads)
    out = np.zeros((last - first + 1, len(ANGLE_NAMES) + 1, 3, 3))  # + the root's orientation
    for k, f in enumerate(range(first, last + 1)):
        bpy.context.scene.frame_set(f)
        ev = arm.evaluated_get(bpy.context.evaluated_depsgraph_get())
        delta = {b: mw[:3, :3] @ _rot(ev.pose.bones[b].matrix) @ q[b].T for b in names}
        for b in names:
            ch, parent = layout[b].channel, layout[b].parent
            if not ch:
                continue
            # world delta relative to the parent's (the root: to the world)
            rel = delta[b] if parent is None else delta[parent].T @ delta[b]
            fb = layout[b].frame
            out[k, ANGLE_INDEX.get(ch, -1)] = fb.T @ g.T @ rel @ g @ fb  # in the bone's own frame
    return out, last - first + 1


@pytest.mark.parametrize("ext", ["fbx", "bvh", "glb"])
def test_export_reimport_matches_the_track_angles(tmp_path, ext):
    subj = subject_from_size()
    take = motion_track(tmp_path / "take.json", subj)
    obj, _action, _notes = K.bake(take, subj, name="take")
    out = E.export(tmp_path / f"take.{ext}", obj)
    assert out.is_file() and out.stat().st_size > 1000
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temp left
    got, frames = reimported_angles(subj, out, len(take.frames))
    assert frames == len(take.frames)
    want = euler_matrix(np.radians(take.pose.angles))
    want = np.concatenate([want, euler_matrix(np.radians(take.pose.orientation))[:, None]], axis=1)
    worst = 0.0
    for ch in (*ANGLE_NAMES, "orientation"):
        if ch == "thumb.W":
            continue
        i = ANGLE_INDEX.get(ch, -1)
        rel = np.einsum("fji,fjk->fik", want[:, i], got[:, i])
        ang = np.degrees(np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1)))
        worst = max(worst, float(ang.max()))
    assert worst < 0.5, f"{ext}: worst bone rotation off by {worst:.3f} deg"


def test_figure11_csv_reproduces_the_printed_numbers(tmp_path):
    n = poses.FIGURE11_N
    pose = Pose.from_dicts([n["angles"]], [n["position"]], [n["orientation"]])
    subj = subject_from_size()
    p = tmp_path / "n.csv"
    figure11.write_figure11(p, [1], pose, subject=subj)
    rows = list(csv.DictReader(p.open(encoding="utf-8")))
    assert len(rows) == 1
    r = rows[0]
    for j, a in enumerate("xyz"):
        assert float(r[f"position.{a} (mm)"]) == pytest.approx(n["position"][j], abs=1e-6)
        assert float(r[f"orientation.{a} (deg)"]) == pytest.approx(n["orientation"][j], abs=1e-6)
        for ch, v in n["angles"].items():
            assert float(r[f"angle({ch}).{a} (deg)"]) == pytest.approx(v[j], abs=1e-6)
    tip = figure11.tips_of(subj, pose)[0, 1]  # index tip by FK
    assert [float(r[f"loc(index.tip).{a} (mm)"]) for a in "xyz"] == pytest.approx(tip, abs=1e-5)
    assert list(r) == figure11.header()


def test_track_and_csv_exports_from_the_rig(tmp_path):
    subj = subject_from_size()
    take = motion_track(tmp_path / "take.json", subj)
    obj, _a, _n = K.bake(take, subj)
    E.export(tmp_path / "copy.json", obj, take=take)
    assert json.loads((tmp_path / "copy.json").read_text()) == take.raw
    E.export(tmp_path / "fromrig.json", obj)  # read back from the keys
    back = read_track(tmp_path / "fromrig.json")
    assert back.pose.angles == pytest.approx(take.pose.angles, abs=1e-3)
    assert back.pose.position == pytest.approx(take.pose.position, abs=1e-3)
    E.export(tmp_path / "take.csv", obj)
    rows = list(csv.reader((tmp_path / "take.csv").open(encoding="utf-8")))
    assert len(rows) == 1 + len(take.frames)


def test_bad_export_paths_fail_before_any_work(tmp_path):
    subj = subject_from_size()
    take = motion_track(tmp_path / "take.json", subj)
    obj, _a, _n = K.bake(take, subj)
    n_objects, n_actions = len(bpy.data.objects), len(bpy.data.actions)
    with pytest.raises(InputError, match="folder does not exist"):
        E.export(tmp_path / "nope" / "x.fbx", obj)
    ro = tmp_path / "ro"
    ro.mkdir()
    os.chmod(ro, 0o500)
    try:
        if not os.access(ro, os.W_OK):  # root can write anyway
            with pytest.raises(InputError, match="not writable"):
                E.export(ro / "x.glb", obj)
    finally:
        os.chmod(ro, 0o700)
    with pytest.raises(InputError, match="unknown export format"):
        E.export(tmp_path / "x.obj", obj)
    assert list(ro.iterdir()) == []
    assert (len(bpy.data.objects), len(bpy.data.actions)) == (n_objects, n_actions)


def test_bake_command_writes_blend_and_exports_atomically(tmp_path, cli):
    subj = subject_from_size(180.0, 80.0, "left")
    motion_track(tmp_path / "take.json", subj)
    blend, fbx, bvh = tmp_path / "out.blend", tmp_path / "out.fbx", tmp_path / "out.bvh"
    st, _out, err = cli(
        "bake", tmp_path / "take.json", "-o", blend, "--export", fbx, "--export", bvh
    )
    assert st == 0, err
    assert blend.is_file() and fbx.is_file() and bvh.is_file()
    assert "10 frames" in err and "HandRig.L" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "out.blend",
        "out.bvh",
        "out.fbx",
        "take.json",
    ]
    # never clobber without --force: exit 2, nothing changed
    stamp = blend.stat().st_mtime_ns
    st, _out, err = cli("bake", tmp_path / "take.json", "-o", blend)
    assert st == 2 and "already exists" in err and blend.stat().st_mtime_ns == stamp
    # an unwritable export: exit 2 before any work, no .blend written
    st, _out, err = cli(
        "bake",
        tmp_path / "take.json",
        "-o",
        tmp_path / "b.blend",
        "--export",
        tmp_path / "no" / "x.glb",
    )
    assert st == 2 and "does not exist" in err and not (tmp_path / "b.blend").exists()
    # a subject of the other side: refused with one line
    st, _out, err = cli(
        "bake", tmp_path / "take.json", "-o", tmp_path / "c.blend", "--side", "right"
    )
    assert st == 2 and "left hand" in err and not (tmp_path / "c.blend").exists()
    # the saved file holds the rig, its mesh and the take
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    rig = bpy.data.objects["HandRig.L"]
    assert rig.animation_data.action.name == "take"
    assert "HandMesh.L" in bpy.data.objects
    assert len(R.drivers(rig)) == 24
    st, _out, err = cli("bake", tmp_path / "take.json", "-o", blend, "--force", "--no-mesh")
    assert st == 0, err
