"""Keying a take onto the rig (handcapture.blender.keying): new actions, playback, quality curves,
bad frames, and bad input that leaves the scene alone.  Runs under bpy 5.0.1 and 4.2.23."""

from __future__ import annotations

import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from handcapture import coords  # noqa: E402
from handcapture.blender import keying as K  # noqa: E402
from handcapture.blender import rig as R  # noqa: E402
from handcapture.blender import scene as S  # noqa: E402
from handcapture.errors import InputError  # noqa: E402
from handcapture.hand import constraints as C  # noqa: E402
from handcapture.hand import poses  # noqa: E402
from handcapture.hand.model import (  # noqa: E402
    ANGLE_INDEX,
    JOINT_INDEX,
    POINT_NAMES,
    Pose,
    forward,
    subject_from_size,
)
from handcapture.io.files import TrackTake, read_track, track_dict, write_track  # noqa: E402


@pytest.fixture(autouse=True)
def empty_scene():
    S.reset_scene()
    yield


def random_take(tmp_path, subject, n=24, seed=0, fps=25.0, first=10, name="take.json"):
    """A track file of n random feasible frames, some predicted/failed, with goals and ER."""
    rng = np.random.default_rng(seed)
    pose = Pose.zeros(n, subject)
    pose.angles[:] = C.sample_feasible(n, rng, None, subject)
    pose.position[:] = rng.normal([0, -60, 400], 20, (n, 3))
    pose.orientation[:] = rng.uniform(-50, 50, (n, 3))
    kin = forward(subject, pose)
    status = ["ok"] * n
    goals = kin.points.copy()
    for i in (3, 4, 5):
        status[i] = "predicted"
        goals[i, POINT_NAMES.index("ring_tip")] = np.nan
    status[9] = "failed"
    goals[9] = np.nan
    er = np.full(n, 0.002)
    er[min(20, n - 1)] = 0.05  # one frame with a poor fit
    er[9] = np.nan
    extra = [{"reprojection_px": float(0.5 + i / 10)} for i in range(n)]
    d = track_dict(
        subject,
        pose,
        kin,
        frames=range(first, first + n),
        fps=fps,
        goals=goals,
        status=status,
        er=er,
        extra=extra,
    )
    p = tmp_path / name
    write_track(p, d)
    return read_track(p)


def snapshot():
    """What bad input must leave alone: actions with their keys, scene fps/range, markers."""
    acts = {
        a.name: sorted(
            (fc.data_path, fc.array_index, tuple(tuple(k.co) for k in fc.keyframe_points))
            for fc in _all_fcurves(a)
        )
        for a in bpy.data.actions
    }
    sc = bpy.context.scene
    return (
        acts,
        (sc.render.fps, sc.render.fps_base, sc.frame_start, sc.frame_end),
        sorted(m.name for m in sc.timeline_markers),
    )


def _all_fcurves(action):
    if not K.is_layered(action):  # Blender 4.2
        return list(action.fcurves)
    return [
        fc
        for layer in action.layers
        for strip in layer.strips
        for bag in strip.channelbags
        for fc in bag.fcurves
    ]


def test_keys_play_back_the_track_and_the_scene_follows_the_take(tmp_path):
    subj = subject_from_size()
    take = random_take(tmp_path, subj)
    obj = R.build_rig(subj, display=False)
    action = K.key_take(obj, take, name="take")
    sc = bpy.context.scene
    assert sc.render.fps / sc.render.fps_base == pytest.approx(25.0)
    assert (sc.frame_start, sc.frame_end) == (10, 33)
    assert obj.animation_data.action == action and action.use_fake_user
    fcs = K.action_fcurves(action, obj)
    assert len(fcs) == 54 + 4  # 6 root + 16 channels x 3, status, er, reprojection, seen
    for fc in fcs:
        assert len(fc.keyframe_points) in (24, 23)  # er has no value on the failed frame
        if not fc.data_path.startswith('["'):
            assert {k.interpolation for k in fc.keyframe_points} == {"LINEAR"}
    idx = {"index.MP": "f_index.01.R", "thumb.W1": "thumb.01.R", "wrist": "hand.R"}
    for i in (0, 7, 23):
        sc.frame_set(int(take.frames[i]))
        root = obj.pose.bones["root.R"]
        assert np.array(root.location) * 1000 == pytest.approx(take.pose.position[i], abs=1e-3)
        assert np.degrees(root.rotation_euler) == pytest.approx(take.pose.orientation[i], abs=1e-4)
        for ch, bone in idx.items():
            got = np.degrees(np.array(obj.pose.bones[bone].rotation_euler))
            assert got == pytest.approx(take.pose.angles[i, ANGLE_INDEX[ch]], abs=1e-4)
        assert obj["hc_status"] == pytest.approx(K.STATUS_CODE[take.status[i]])
        assert obj["hc_reprojection_px"] == pytest.approx(0.5 + i / 10, abs=1e-5)
        assert obj["hc_markers_seen"] == pytest.approx(7)
    sc.frame_set(int(take.frames[4]))
    assert obj["hc_markers_seen"] == pytest.approx(6)
    # the action reads back as the take (raw channels)
    back = K.take_from_action(obj)
    assert list(back.frames) == list(take.frames)
    assert back.pose.angles == pytest.approx(take.pose.angles, abs=1e-4)
    assert back.status == take.status


def test_bad_frames_are_marked_and_found(tmp_path):
    subj = subject_from_size()
    take = random_take(tmp_path, subj)
    obj = R.build_rig(subj, display=False)
    K.key_take(obj, take)
    markers = {m.frame: m.name for m in bpy.context.scene.timeline_markers}
    assert markers == {13: "hc predicted 13-15", 19: "hc failed 19"}
    assert K.next_bad_frame(obj, 10) == 13
    assert K.next_bad_frame(obj, 13) == 14
    assert K.next_bad_frame(obj, 15) == 19
    assert K.next_bad_frame(obj, 19) is None
    assert K.next_bad_frame(obj, 19, backwards=True) == 15
    assert K.next_bad_frame(obj, 19, er_above=0.01) == 30  # the poor fit (ER 0.05)
    assert K.next_bad_frame(obj, 30, er_above=0.01) is None
    assert K.next_bad_frame(obj, 12, er_above=0.001) == 13  # every frame's ER is above


def test_each_take_is_a_new_action_and_earlier_ones_stay(tmp_path):
    subj = subject_from_size()
    a = random_take(tmp_path, subj, seed=1, name="a.json")
    b = random_take(tmp_path, subj, seed=2, n=12, first=1, name="b.json")
    obj = R.build_rig(subj, display=False)
    act_a = K.key_take(obj, a, name="take")
    before = snapshot()[0]["take"]
    act_b = K.key_take(obj, b, name="take")
    assert act_a != act_b and act_a.name == "take" and act_b.name != "take"
    assert snapshot()[0]["take"] == before  # untouched
    assert obj.animation_data.action == act_b
    bpy.context.scene.frame_set(1)
    pb = obj.pose.bones["f_ring.02.R"]
    assert math.degrees(pb.rotation_euler[0]) == pytest.approx(
        b.pose.angles[0, ANGLE_INDEX["ring.PIP"]][0], abs=1e-4
    )
    # the first take still plays when assigned back
    obj.animation_data.action = act_a
    if K.is_layered(act_a):
        obj.animation_data.action_slot = act_a.slots[0]
    bpy.context.scene.frame_set(10)
    assert math.degrees(pb.rotation_euler[0]) == pytest.approx(
        a.pose.angles[0, ANGLE_INDEX["ring.PIP"]][0], abs=1e-4
    )


def _expect_refused(obj, take, match):
    before = snapshot()
    prev = obj.animation_data.action if obj.animation_data else None
    with pytest.raises(InputError, match=match):
        K.key_take(obj, take)
    assert snapshot() == before
    assert (obj.animation_data.action if obj.animation_data else None) == prev


def test_bad_input_leaves_scene_and_actions_unchanged(tmp_path):
    subj = subject_from_size()
    obj = R.build_rig(subj, display=False)
    K.key_take(obj, random_take(tmp_path, subj, seed=3, name="first.json"), name="first")
    # a take for a left hand
    left = random_take(tmp_path, subject_from_size(side="left"), name="left.json")
    _expect_refused(obj, left, "left hand")
    # a take of another subject (its size)
    big = random_take(tmp_path, subject_from_size(200.0, 90.0), name="big.json")
    _expect_refused(obj, big, "length_mm")
    # same size on paper, but fitted with other segment lengths: its joints give it away
    import dataclasses

    from handcapture.hand.model import Digit

    d = subj.digits["index"]
    other = dataclasses.replace(
        subj, digits={**subj.digits, "index": Digit(d.base, (50.0, 25.0, 20.0), d.rest)}
    )
    _expect_refused(obj, random_take(tmp_path, other, name="other.json"), "another subject")
    # another thumb mounting
    t = random_take(tmp_path, subj, name="thumb.json")
    t.pose.angles[:, ANGLE_INDEX["thumb.W"]] = (0.0, 0.0, -10.0)
    _expect_refused(obj, t, "thumb mounting")
    # an armature without the expected bones
    good = random_take(tmp_path, subj, name="good.json")
    arm = bpy.data.objects.new("plain", bpy.data.armatures.new("plain"))
    bpy.context.scene.collection.objects.link(arm)
    _expect_refused(arm, good, "has no bone")
    # a rig whose bone was renamed
    obj.data.bones["f_ring.02.R"].name = "ring_renamed"
    _expect_refused(obj, good, "f_ring.02.R")
    # not an armature at all
    empty = bpy.data.objects.new("empty", None)
    with pytest.raises(InputError, match="not an armature"):
        K.key_take(empty, good)


def test_ten_thousand_frames_key_in_bulk(tmp_path):
    """Correctness of a long take (speed is bench/bench_keying.py's job): every frame keyed."""
    subj = subject_from_size()
    n = 10_000
    pose = Pose.zeros(n, subj)
    pose.angles[:, ANGLE_INDEX["index.PIP"], 0] = np.linspace(0, 90, n)
    take = TrackTake(np.arange(1, n + 1), pose, ["ok"] * n, 30.0, subj.summary(), {"frames": []})
    obj = R.build_rig(subj, display=False)
    action = K.key_take(obj, take)
    assert K.frame_count(action) == n
    bpy.context.scene.frame_set(7501)
    got = math.degrees(obj.pose.bones["f_index.02.R"].rotation_euler[0])
    assert got == pytest.approx(90 * 7500 / (n - 1), abs=1e-3)


def test_figure11_n_bakes_to_the_papers_pose(tmp_path):
    """The paper's own numbers (DIP = 0.75 PIP, thumb couplings not followed, wrist 180 deg): bake
    takes the rig's settings from the take, so the evaluated pose is the model's, within 0.5 mm."""
    subj = subject_from_size()
    n = poses.FIGURE11_N
    pose = Pose.from_dicts([n["angles"]], [n["position"]], [n["orientation"]], subject=subj)
    p = tmp_path / "n.json"
    write_track(p, track_dict(subj, pose, forward(subj, pose)))
    obj, _action, notes = K.bake(read_track(p), subj, name="N")
    assert obj[R.DIP_RATIO_PROP] == pytest.approx(0.75, abs=1e-4)
    assert not any(c.name == R.THUMB_COUPLING for c in obj.pose.bones["thumb.02.R"].constraints)
    assert len(notes) == 2  # the two settings; no constraint is violated under them
    bpy.context.scene.frame_set(1)
    ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    want = coords.to_blender(forward(subj, pose).joints[0])
    got = {
        "index_tip": ev.pose.bones["f_index.03.R"].tail,
        "thumb_tip": ev.pose.bones["thumb.03.R"].tail,
        "ring_dip": ev.pose.bones["f_ring.03.R"].head,
        "wrist": ev.pose.bones["hand.R"].head,
    }
    for j, v in got.items():
        assert np.linalg.norm(np.array(v) - want[JOINT_INDEX[j]]) * 1000 < 0.5, j
