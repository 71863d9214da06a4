"""The hand rig (handcapture.blender.rig): bones from the model, limits from the constraint table.

Runs under bpy 5.0.1 and 4.2.23.  Every test starts from an empty factory scene.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from handcapture import coords  # noqa: E402
from handcapture.blender import keying as K  # noqa: E402
from handcapture.blender import rig as R  # noqa: E402
from handcapture.blender import scene as S  # noqa: E402
from handcapture.hand import constraints as C  # noqa: E402
from handcapture.hand import poses  # noqa: E402
from handcapture.hand.model import (  # noqa: E402
    ANGLE_INDEX,
    JOINT_INDEX,
    JOINT_NAMES,
    Pose,
    forward,
    subject_from_size,
)
from handcapture.io.files import TrackTake, track_dict  # noqa: E402


@pytest.fixture(autouse=True)
def empty_scene():
    S.reset_scene()
    yield


def take_of(subject, pose: Pose, frames=None, status=None, fps=30.0) -> TrackTake:
    kin = forward(subject, pose)
    n = len(pose)
    frames = np.arange(1, n + 1) if frames is None else np.asarray(frames)
    d = track_dict(subject, pose, kin, frames=frames, fps=fps, status=status)
    return TrackTake(frames, pose, list(status or ["ok"] * n), fps, subject.summary(), d)


def evaluated(obj):
    return obj.evaluated_get(bpy.context.evaluated_depsgraph_get())


def local_euler_deg(obj, bone: str) -> np.ndarray:
    """A bone's evaluated rotation relative to its rest in its parent (degrees, XYZ)."""
    ev = evaluated(obj)
    pb = ev.pose.bones[bone]
    b = obj.data.bones[bone]
    m = np.array(pb.matrix)
    rest = np.array(b.matrix_local)
    if b.parent is not None:
        pm = np.array(ev.pose.bones[b.parent.name].matrix)
        prest = np.array(b.parent.matrix_local)
        basis = np.linalg.inv(rest) @ prest @ np.linalg.inv(pm) @ m
    else:
        basis = np.linalg.inv(rest) @ m
    r = basis[:3, :3]
    y = math.asin(max(-1.0, min(1.0, -r[2, 0])))
    return np.degrees([math.atan2(r[2, 1], r[2, 2]), y, math.atan2(r[1, 0], r[0, 0])])


def key_one(obj, subject, angles: dict, **kw) -> None:
    pose = Pose.from_dicts([angles], subject=subject, **kw)
    K.key_take(obj, take_of(subject, pose), check=False)
    bpy.context.scene.frame_set(1)


# The bone whose head (and, for the last of a digit, tail) is each model joint.
def joint_bones(side: str) -> dict[str, tuple[str, str]]:
    sfx = R.side_suffix(side)
    out = {"wrist": (f"hand{sfx}", "head")}
    for d, b in (
        ("index", "f_index"),
        ("middle", "f_middle"),
        ("ring", "f_ring"),
        ("little", "f_pinky"),
    ):
        for k, j in enumerate(("mp", "pip", "dip")):
            out[f"{d}_{j}"] = (f"{b}.0{k + 1}{sfx}", "head")
        out[f"{d}_tip"] = (f"{b}.03{sfx}", "tail")
    for k, j in enumerate(("cmc", "mp", "ip")):
        out[f"thumb_{j}"] = (f"thumb.0{k + 1}{sfx}", "head")
    out["thumb_tip"] = (f"thumb.03{sfx}", "tail")
    assert set(out) == set(JOINT_NAMES)
    return out


@pytest.mark.parametrize("side", ["right", "left"])
def test_bones_names_lengths_and_frames_follow_the_subject(side):
    subj = subject_from_size(172.0, 79.0, side)
    obj = R.build_rig(subj, display=False)
    sfx = R.side_suffix(side)
    names = {b.name for b in obj.data.bones}
    rigify = {f"hand{sfx}", *(f"palm.0{i}{sfx}" for i in range(1, 5))}
    for b in ("thumb", "f_index", "f_middle", "f_ring", "f_pinky"):
        rigify |= {f"{b}.0{i}{sfx}" for i in (1, 2, 3)}
    assert rigify | {f"root{sfx}"} == names
    assert obj.data.bones[f"f_index.01{sfx}"].parent.name == f"palm.01{sfx}"
    assert obj.data.bones[f"hand{sfx}"].parent.name == f"root{sfx}"
    # lengths = the subject's segments (mm -> m)
    for digit, bname in (("thumb", "thumb"), ("index", "f_index"), ("little", "f_pinky")):
        for k in range(3):
            got = obj.data.bones[f"{bname}.0{k + 1}{sfx}"].length * 1000.0
            assert got == pytest.approx(subj.digits[digit].lengths[k], abs=1e-3)
    # rest heads = the rest-pose joints through coords.to_blender; rest frames = model frames
    kin = forward(subj, Pose.zeros(1, subj))
    for joint, (bone, end) in joint_bones(side).items():
        b = obj.data.bones[bone]
        p = np.array(b.head_local if end == "head" else b.tail_local)
        assert np.abs(p - coords.to_blender(kin.joints[0, JOINT_INDEX[joint]])).max() < 1e-6
        if end == "head" and joint != "wrist":
            frame = coords.rotation_to_blender(kin.frames[0, JOINT_INDEX[joint]])
            assert np.abs(np.array(b.matrix_local)[:3, :3] - frame).max() < 1e-5, bone
    for pb in obj.pose.bones:
        assert pb.rotation_mode == "XYZ"
    # constraint 4: the middle MP does not abduct (locked, limited to [0, 0])
    mid = obj.pose.bones[f"f_middle.01{sfx}"]
    assert mid.lock_rotation[2] and mid.lock_ik_z
    lim = mid.constraints[R.LIMITS]
    assert lim.use_limit_z and lim.min_z == 0.0 and lim.max_z == 0.0
    assert lim.owner_space == "LOCAL" and lim.use_transform_limit
    # IK limits mirror the static ones (index PIP flexion [0, 100])
    pip = obj.pose.bones[f"f_index.02{sfx}"]
    assert pip.use_ik_limit_x and pip.lock_ik_y and pip.lock_ik_z
    assert math.degrees(pip.ik_max_x) == pytest.approx(C.default_table().pip_range("index")[1])


@pytest.mark.parametrize("side", ["right", "left"])
def test_keyed_pose_reproduces_the_model_joints(side):
    """Evaluated bones of a keyed named pose = forward kinematics (coords.py) within 0.5 mm."""
    subj = subject_from_size(189.0, 84.0, side)
    obj = R.build_rig(subj, display=False)
    pose = poses.pose("asl-F", subj)
    pose.position[:] = (35.0, -80.0, 420.0)
    pose.orientation[:] = (-15.6, 26.9, 9.5)
    pose.angles[:, ANGLE_INDEX["wrist"]] = (12.0, -8.0, 25.0)
    assert C.is_feasible(pose.angles, None, subj)[0]
    K.key_take(obj, take_of(subj, pose))
    bpy.context.scene.frame_set(1)
    ev = evaluated(obj)
    want = coords.to_blender(forward(subj, pose).joints[0])
    worst = 0.0
    for joint, (bone, end) in joint_bones(side).items():
        pb = ev.pose.bones[bone]
        p = np.array(obj.matrix_world @ (pb.head if end == "head" else pb.tail))
        worst = max(worst, float(np.linalg.norm(p - want[JOINT_INDEX[joint]])))
    assert worst * 1000.0 < 0.5
    # and the raw channels are the track's angles exactly (left: twist and abduction mirrored)
    pb = obj.pose.bones[f"f_index.01{R.side_suffix(side)}"]
    want_deg = pose.angles[0, ANGLE_INDEX["index.MP"]] * R.channel_signs(side, "index.MP")
    assert np.degrees(np.array(pb.rotation_euler)) == pytest.approx(want_deg, abs=1e-4)


def test_static_limits_clamp_out_of_range_rotations():
    subj = subject_from_size()
    obj = R.build_rig(subj, display=False)
    t = C.default_table()
    key_one(
        obj,
        subj,
        {
            "index.PIP": (150.0, 0.0, 0.0),  # above smax 100
            "ring.PIP": (-30.0, 0.0, 0.0),  # below smin 0
            "middle.MP": (20.0, 0.0, 15.0),  # constraint 4: abduction 0
            "little.PIP": (40.0, 10.0, 0.0),  # constraint 1: a PIP only flexes
        },
    )
    assert local_euler_deg(obj, "f_index.02.R")[0] == pytest.approx(
        t.pip_range("index")[1], abs=0.05
    )
    assert local_euler_deg(obj, "f_ring.02.R")[0] == pytest.approx(0.0, abs=0.05)
    assert local_euler_deg(obj, "f_middle.01.R")[2] == pytest.approx(0.0, abs=0.05)
    e = local_euler_deg(obj, "f_pinky.02.R")
    assert e[0] == pytest.approx(40.0, abs=0.05) and e[1] == pytest.approx(0.0, abs=0.05)
    # the keyed (raw) value is untouched: limits act on the evaluated pose only
    assert math.degrees(obj.pose.bones["f_index.02.R"].rotation_euler[0]) == pytest.approx(150.0)


def test_dip_follows_pip_by_constraint_2_and_thumb_couplings():
    subj = subject_from_size()
    obj = R.build_rig(subj, display=False)
    t = C.default_table()
    key_one(
        obj,
        subj,
        {
            "index.PIP": (60.0, 0.0, 0.0),
            "index.DIP": (5.0, 0.0, 0.0),  # overridden by constraint 2
            "ring.PIP": (130.0, 0.0, 0.0),  # clamped first: DIP follows the constrained PIP
            "thumb.W1": (50.0, 0.0, -20.0),
            "thumb.MP": (0.0, 0.0, 0.0),  # follows W1 by the couplings
        },
    )
    assert local_euler_deg(obj, "f_index.03.R")[0] == pytest.approx(t.dip_ratio * 60.0, abs=0.05)
    ring_pip = t.pip_range("ring")[1]
    assert local_euler_deg(obj, "f_ring.03.R")[0] == pytest.approx(t.dip_ratio * ring_pip, abs=0.05)
    mp = local_euler_deg(obj, "thumb.02.R")
    assert mp[0] == pytest.approx(t.thumb_gain_x * (50.0 - t.thumb_offset_x), abs=0.05)
    assert mp[1] == pytest.approx(t.thumb_gain_y * -20.0, abs=0.05)
    # the ratio is the rig's property: change it and the DIP follows
    obj[R.DIP_RATIO_PROP] = 0.75
    obj.update_tag()
    bpy.context.scene.frame_set(1)
    assert local_euler_deg(obj, "f_index.03.R")[0] == pytest.approx(45.0, abs=0.05)


def test_constraint_3_and_5_drivers_move_the_limits():
    subj = subject_from_size()
    obj = R.build_rig(subj, display=False)
    t = C.default_table()
    tree = R.constraint3_tree(t)
    assert tree["index"][0] == "middle" and tree["little"][0] == "ring"
    # constraint 3: index - middle in [-54, 25], ring - middle in [-20, 45], little - ring [-48, 44]
    key_one(
        obj,
        subj,
        {
            "middle.MP": (80.0, 0.0, 0.0),
            "index.MP": (0.0, 0.0, 0.0),  # below middle - 54
            "ring.MP": (5.0, 0.0, 0.0),  # below middle - 20
            "little.MP": (90.0, 0.0, 0.0),  # fine against the ring as constrained (60 + 44 > 90)
        },
    )
    assert local_euler_deg(obj, "f_index.01.R")[0] == pytest.approx(80.0 - 54.0, abs=0.05)
    assert local_euler_deg(obj, "f_ring.01.R")[0] == pytest.approx(80.0 - 20.0, abs=0.05)
    assert local_euler_deg(obj, "f_pinky.01.R")[0] == pytest.approx(90.0, abs=0.05)
    lim = evaluated(obj).pose.bones["f_index.01.R"].constraints[R.LIMITS]
    assert math.degrees(lim.min_x) == pytest.approx(26.0, abs=1e-3)
    # a straight middle finger lets the index straighten again: the limit moved back
    key_one(obj, subj, {"middle.MP": (0.0, 0.0, 0.0), "index.MP": (0.0, 0.0, 0.0)})
    assert local_euler_deg(obj, "f_index.01.R")[0] == pytest.approx(0.0, abs=0.05)
    # constraint 5: at index MP flexion 45 (k = 1 - 45/90 = 0.5) abduction is within 0.5 [-42, 25]
    i = ANGLE_INDEX["index.MP"]
    key_one(obj, subj, {"middle.MP": (40.0, 0.0, 0.0), "index.MP": (45.0, 0.0, -40.0)})
    k = float(C.abduction_scale(45.0, t.hi[i, 0]))
    e = local_euler_deg(obj, "f_index.01.R")
    assert e[0] == pytest.approx(45.0, abs=0.05)
    assert e[2] == pytest.approx(k * t.lo[i, 2], abs=0.05)
    key_one(obj, subj, {"middle.MP": (0.0, 0.0, 0.0), "index.MP": (0.0, 0.0, -40.0)})
    assert local_euler_deg(obj, "f_index.01.R")[2] == pytest.approx(-40.0, abs=0.05)


def test_every_driver_is_a_simple_expression_without_cycles(capfd):
    obj = R.build_rig(subject_from_size(), display=False)
    key_one(obj, subject_from_size(), {"index.MP": (10.0, 0.0, 5.0)})
    out, err = capfd.readouterr()
    assert "cycle" not in (out + err).lower()  # Blender reports dependency cycles
    drivers = R.drivers(obj)
    # constraint 2 (4 fingers x 2), thumb (4), constraint 3 (3 fingers x 2), constraint 5 (3 x 2)
    assert len(drivers) == 24
    for fc in drivers:
        assert fc.driver.type == "SCRIPTED"
        assert fc.driver.is_simple_expression, fc.driver.expression
        assert fc.driver.is_valid


def test_display_mesh_is_skinned_and_carries_the_glove_colours():
    subj = subject_from_size()
    obj = R.build_rig(subj)
    mesh = next(c for c in obj.children if c.type == "MESH")
    assert mesh.modifiers["Armature"].object == obj
    deform = {b.name for b in obj.data.bones if b.use_deform}
    assert deform <= {g.name for g in mesh.vertex_groups}
    colours, _area, _src = R.marker_colours()
    mats = {m.name: m for m in mesh.data.materials}
    red = np.array(mats["handcapture marker thumb_tip.R"].diffuse_color[:3])
    want = R.srgb_to_linear(np.array(colours["thumb_tip"]))
    assert np.abs(red - want).max() < 1e-6
    assert red[0] > 0.5 and red[1] < 0.1  # the paper's red thumb

    # the mesh follows the bones: flex the index and its tip marker moves
    def verts() -> np.ndarray:
        ev = evaluated(mesh)
        v = np.array([x.co[:] for x in ev.to_mesh().vertices])
        ev.to_mesh_clear()
        return v

    v0 = verts()
    key_one(obj, subj, {"index.MP": (60.0, 0.0, 0.0)})
    v1 = verts()
    assert np.abs(v1 - v0).max() > 0.02  # metres


def test_coords_is_the_documented_transform_and_its_inverse():
    p = np.array([[10.0, -20.0, 300.0], [1.0, 2.0, 3.0]])  # calibration mm: x right, y down, z fwd
    b = coords.to_blender(p)
    assert b[0] == pytest.approx([0.010, 0.300, 0.020])  # x_b = x, y_b = z, z_b = -y (metres)
    assert coords.from_blender(b) == pytest.approx(p)
    r = coords.BLENDER_FROM_WORLD
    assert np.linalg.det(r) == pytest.approx(1.0) and r @ r.T == pytest.approx(np.eye(3))
    m = coords.matrix_to_blender(np.eye(3), p[0])
    assert m[:3, 3] == pytest.approx(b[0]) and coords.rotation_from_blender(
        m[:3, :3]
    ) == pytest.approx(np.eye(3))
