"""Draw the pictures of docs/conventions.md and docs/model.md from the hand model, with OpenCV.

    .venv/bin/python tools/figures.py            # writes docs/img/*.png
    .venv/bin/python tools/figures.py --out DIR  # somewhere else

Everything is drawn from `handcapture.hand` (subject_from_size(189, 84), forward kinematics, the
named poses), so the pictures follow the code.  Orthographic views; lengths in the model are mm.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from handcapture.hand import constraints as C  # noqa: E402
from handcapture.hand import poses as P  # noqa: E402
from handcapture.hand.model import (  # noqa: E402
    ANGLE_INDEX,
    FINGERS,
    JOINT_INDEX,
    JOINT_NAMES,
    POINT_INDEX,
    POINT_NAMES,
    Pose,
    euler_matrix,
    forward,
    subject_from_size,
)

# BGR colours
WHITE, BLACK, GREY, LIGHT = (255, 255, 255), (30, 30, 30), (150, 150, 150), (225, 225, 225)
AXIS = {"x": (40, 40, 220), "y": (40, 170, 40), "z": (220, 90, 30)}  # x red, y green, z blue
BONE = (70, 70, 70)
PALM = (222, 232, 240)
#: The paper's glove (CONTRACT.md): red thumb, blue index, green middle and wrist, magenta ring,
#: cyan little, yellow little MP.
GLOVE = {
    "thumb_tip": (40, 40, 230),
    "index_tip": (220, 60, 30),
    "middle_tip": (40, 170, 40),
    "ring_tip": (200, 40, 200),
    "little_tip": (210, 190, 20),
    "little_mp": (20, 200, 230),
    "wrist": (40, 170, 40),
}
FONT = cv2.FONT_HERSHEY_SIMPLEX

SUBJECT = subject_from_size(189.0, 84.0)
CHAINS = {
    "thumb": ["wrist", "thumb_cmc", "thumb_mp", "thumb_ip", "thumb_tip"],
    **{f: ["wrist", f"{f}_mp", f"{f}_pip", f"{f}_dip", f"{f}_tip"] for f in FINGERS},
}
PALM_OUTLINE = ["wrist", "thumb_cmc", "index_mp", "middle_mp", "ring_mp", "little_mp"]


# --------------------------------------------------------------------------------------------------
# An orthographic camera


class View:
    """Orthographic view: `rot` rows are the screen's right, up and towards-the-viewer axes in the
    drawn frame; `scale` px per mm; `centre` the pixel the point `at` (mm) lands on."""

    def __init__(
        self, yaw: float, pitch: float, scale: float, centre, at=(0.0, 0.0, 0.0), roll=0.0
    ):
        # start looking at the palm (+z towards the viewer, +y up), then turn the hand
        r = euler_matrix(np.radians([pitch, yaw, roll]))
        self.rot = r.T  # rows: the hand's view axes
        self.scale = scale
        self.centre = np.asarray(centre, dtype=float)
        self.at = np.asarray(at, dtype=float)

    def px(self, p) -> np.ndarray:
        q = (np.asarray(p, dtype=float) - self.at) @ self.rot.T
        return np.stack(
            [self.centre[0] + self.scale * q[..., 0], self.centre[1] - self.scale * q[..., 1]], -1
        )

    def depth(self, p) -> np.ndarray:
        return (np.asarray(p, dtype=float) - self.at) @ self.rot[2]

    def ipx(self, p) -> tuple[int, int]:
        u = self.px(p)
        return int(round(u[0])), int(round(u[1]))


def canvas(w: int, h: int) -> np.ndarray:
    return np.full((h, w, 3), 255, np.uint8)


def text(img, s: str, org, size=0.5, colour=BLACK, thick=1, anchor="left", bg=False) -> None:
    (tw, th), _ = cv2.getTextSize(s, FONT, size, thick)
    x, y = int(org[0]), int(org[1])
    if anchor == "centre":
        x -= tw // 2
    elif anchor == "right":
        x -= tw
    if bg:
        cv2.rectangle(img, (x - 2, y - th - 3), (x + tw + 2, y + 4), WHITE, -1)
    cv2.putText(img, s, (x, y), FONT, size, colour, thick, cv2.LINE_AA)


def arrow(img, a, b, colour, thick=2, tip=0.12) -> None:
    cv2.arrowedLine(
        img,
        tuple(map(int, np.round(a))),
        tuple(map(int, np.round(b))),
        colour,
        thick,
        cv2.LINE_AA,
        tipLength=tip,
    )


def arc_arrow(
    img, view: View, centre, axis, start, angle_deg: float, radius: float, colour, thick=2
) -> None:
    """A curved arrow for a positive rotation of `angle_deg` about `axis` (right-hand rule), drawn
    around `centre` from the direction `start` (mm vectors in the drawn frame)."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    s = np.asarray(start, float)
    s = s - axis * (s @ axis)
    s = s / np.linalg.norm(s) * radius
    pts = []
    for t in np.linspace(0.0, math.radians(angle_deg), 24):
        # Rodrigues: rotate s about axis by t
        v = (
            s * math.cos(t)
            + np.cross(axis, s) * math.sin(t)
            + axis * (axis @ s) * (1 - math.cos(t))
        )
        pts.append(view.px(np.asarray(centre) + v))
    pts = np.array(pts)
    cv2.polylines(img, [np.round(pts[:-2]).astype(np.int32)], False, colour, thick, cv2.LINE_AA)
    arrow(img, pts[-4], pts[-1], colour, thick, tip=0.9)


def draw_hand(
    img,
    view: View,
    joints: np.ndarray,
    points: np.ndarray | None = None,
    *,
    faint: bool = False,
    joint_dots: bool = True,
    width: int = 3,
) -> None:
    """Palm polygon, bones far-to-near, joint dots, and (optionally) the glove markers."""
    j = {n: joints[i] for i, n in enumerate(JOINT_NAMES)}
    poly = np.round(view.px(np.array([j[n] for n in PALM_OUTLINE]))).astype(np.int32)
    overlay = img.copy()
    cv2.fillPoly(overlay, [poly], LIGHT if faint else PALM, cv2.LINE_AA)
    cv2.addWeighted(overlay, 0.8, img, 0.2, 0, img)
    cv2.polylines(img, [poly], True, LIGHT if faint else (200, 200, 200), 1, cv2.LINE_AA)
    # metacarpals (wrist -> MP) thin and grey, then each digit as one polyline, far digits first
    for d, chain in CHAINS.items():
        if d != "thumb":
            cv2.line(
                img,
                view.ipx(j[chain[0]]),
                view.ipx(j[chain[1]]),
                LIGHT if faint else GREY,
                1,
                cv2.LINE_AA,
            )
    digits = []
    for d, chain in CHAINS.items():
        names = chain if d == "thumb" else chain[1:]
        pts = np.array([j[n] for n in names])
        digits.append((float(view.depth(pts).mean()), pts))
    for _, pts in sorted(digits, key=lambda t: t[0]):
        poly = np.round(view.px(pts)).astype(np.int32)
        if not faint:
            cv2.polylines(img, [poly], False, WHITE, width + 4, cv2.LINE_AA)
        cv2.polylines(img, [poly], False, LIGHT if faint else BONE, width, cv2.LINE_AA)
    if joint_dots:
        for i in np.argsort(view.depth(joints)):
            cv2.circle(
                img,
                view.ipx(joints[i]),
                3 if not faint else 2,
                LIGHT if faint else BLACK,
                -1,
                cv2.LINE_AA,
            )
    if points is not None:
        for name in POINT_NAMES:
            p = points[POINT_INDEX[name]]
            r = 8 if name == "wrist" else 5  # the wrist patch is the larger green blob
            cv2.circle(img, view.ipx(p), r, GLOVE[name], -1, cv2.LINE_AA)
            cv2.circle(img, view.ipx(p), r, BLACK, 1, cv2.LINE_AA)


def triad(img, view: View, origin, rot, length: float, thick=2, labels=True, size=0.45) -> None:
    """A frame's x, y, z axes (columns of rot) as arrows of `length` mm, far ones first."""
    o = np.asarray(origin, float)
    order = np.argsort([view.depth(o + rot[:, k]) for k in range(3)])
    for k in order:
        a = "xyz"[k]
        e = o + rot[:, k] * length
        arrow(img, view.px(o), view.px(e), AXIS[a], thick, tip=0.18)
        if labels:
            d = view.px(e) - view.px(o)
            n = d / (np.linalg.norm(d) + 1e-9)
            text(img, a, view.px(e) + n * 10 + (-4, 5), size, AXIS[a], 2)


def kin(pose: Pose, subject=SUBJECT):
    return forward(subject, pose)


def pose_with(changes: dict[str, Sequence[float]], subject=SUBJECT) -> Pose:
    p = Pose.zeros(1, subject)
    for k, v in changes.items():
        p.angles[0, ANGLE_INDEX[k]] = v
    return p


# --------------------------------------------------------------------------------------------------
# Figures


def fig_frames() -> np.ndarray:
    """The hand frame H on the rest (right) hand, from the palm side and from the thumb side."""
    img = canvas(1000, 640)
    k = kin(Pose.zeros(1))
    j, pts = k.joints[0], k.points[0]
    eye = np.eye(3)
    # palm side, turned a little so that z shows
    v1 = View(yaw=-22, pitch=12, scale=2.2, centre=(230, 470))
    draw_hand(img, v1, j, pts)
    triad(img, v1, (0, 0, 0), eye, 70, 3)
    text(img, "right hand, palm side", (250, 34), 0.7, BLACK, 2, "centre")
    # from the radial (thumb) side: +z (palmar) points to the viewer's left
    v2 = View(yaw=80, pitch=8, scale=2.2, centre=(760, 470))
    draw_hand(img, v2, j, pts)
    triad(img, v2, (0, 0, 0), eye, 70, 3)
    text(img, "the same hand from the thumb side", (750, 34), 0.7, BLACK, 2, "centre")
    y = 555
    text(img, "H: origin at the wrist joint centre, right-handed", (30, y), 0.5)
    text(img, "x radial (towards the thumb)", (30, y + 22), 0.5, AXIS["x"], 1)
    text(img, "y distal (along the middle metacarpal M(III))", (30, y + 44), 0.5, AXIS["y"], 1)
    text(
        img,
        "z palmar (out of the palm); the palm is the plane z = 0",
        (30, y + 66),
        0.5,
        AXIS["z"],
        1,
    )
    text(img, "coloured dots: the glove's 7 markers, on the back", (560, y), 0.5, GREY)
    text(img, "of the hand (-z): a point = joint + marker offset", (560, y + 22), 0.5, GREY)
    text(img, "big green: wrist patch; grey lines: metacarpals", (560, y + 44), 0.5, GREY)
    return img


def fig_joint_axes() -> np.ndarray:
    """Every joint's local frame on a gently flexed hand, plus positive flexion and abduction."""
    img = canvas(1240, 600)
    # (a) local axes at every joint
    p = pose_with(
        {
            "index.MP": (25, 0, -8),
            "index.PIP": (30, 0, 0),
            "index.DIP": (20, 0, 0),
            "middle.MP": (20, 0, 0),
            "middle.PIP": (35, 0, 0),
            "middle.DIP": (23, 0, 0),
            "ring.MP": (25, 0, 6),
            "ring.PIP": (40, 0, 0),
            "ring.DIP": (27, 0, 0),
            "little.MP": (30, 0, 14),
            "little.PIP": (40, 0, 0),
            "little.DIP": (27, 0, 0),
            "thumb.W1": (40, 0, -20),
            "thumb.MP": (20, -28, 0),
            "thumb.DIP": (15, 0, 0),
        }
    )
    k = kin(p)
    v = View(yaw=50, pitch=15, scale=2.5, centre=(270, 545))
    draw_hand(img, v, k.joints[0], joint_dots=False, width=2)
    for name in JOINT_NAMES:
        if name.endswith("tip"):
            continue
        i = JOINT_INDEX[name]
        triad(img, v, k.joints[0, i], k.frames[0, i], 13, 2, labels=False)
    triad(img, v, (0, 0, 0), np.eye(3), 30, 2)
    text(img, "(a) each joint's local frame", (250, 30), 0.6, BLACK, 2, "centre")
    text(
        img,
        "x flexion axis, y along the bone, z abduction axis;",
        (250, 54),
        0.45,
        GREY,
        1,
        "centre",
    )
    text(
        img,
        "at rest = the parent's frame, turned by E = Rz Ry Rx",
        (250, 74),
        0.45,
        GREY,
        1,
        "centre",
    )

    # (b) positive flexion: the index finger seen from the thumb side (+z palmar to the left)
    rest = kin(Pose.zeros(1)).joints[0]
    vs = View(yaw=90, pitch=0, scale=2.0, centre=(660, 330), at=(0, 90, 0))
    flex = kin(
        pose_with({"index.MP": (30, 0, 0), "index.PIP": (40, 0, 0), "index.DIP": (27, 0, 0)})
    ).joints[0]
    ch = [JOINT_INDEX[n] for n in CHAINS["index"]]
    for joints_, faint in ((rest, True), (flex, False)):
        pts = np.round(vs.px(joints_[ch])).astype(np.int32)
        cv2.polylines(img, [pts], False, LIGHT if faint else BONE, 3, cv2.LINE_AA)
        for q in pts:
            cv2.circle(img, tuple(int(c) for c in q), 3, LIGHT if faint else BLACK, -1, cv2.LINE_AA)
    mp = rest[JOINT_INDEX["index_mp"]]
    arc_arrow(img, vs, mp, (1, 0, 0), (0, 1, 0), 30, 55, AXIS["x"], 3)
    text(img, "+x at the MP", vs.px(mp + (0, 55, 0)) + (10, -6), 0.5, AXIS["x"], 2)
    fr = kin(pose_with({"index.MP": (30, 0, 0)})).frames[0, JOINT_INDEX["index_pip"]]
    pip = flex[JOINT_INDEX["index_pip"]]
    arc_arrow(img, vs, pip, fr[:, 0], fr[:, 1], 40, 22, AXIS["x"], 3)
    text(img, "+x at the PIP", vs.px(pip) + (-150, -52), 0.5, AXIS["x"], 2)
    text(img, "(b) +x = flexion, towards the palm", (660, 30), 0.6, BLACK, 2, "centre")
    text(img, "index finger seen from the thumb side;", (660, 54), 0.45, GREY, 1, "centre")
    text(img, "grey: rest, black: MP 30, PIP 40, DIP 27", (660, 74), 0.45, GREY, 1, "centre")
    text(img, "palmar (+z)", (500, 470), 0.45, AXIS["z"], 1)
    text(img, "dorsal (-z)", (720, 470), 0.45, GREY, 1)

    # (c) positive abduction: palm view, +z turns the fingers ulnar-wards
    va = View(yaw=0, pitch=0, scale=1.9, centre=(1045, 320), at=(0, 100, 0))
    abd = kin(
        pose_with({"index.MP": (0, 0, 15), "ring.MP": (0, 0, 15), "little.MP": (0, 0, 15)})
    ).joints[0]
    for joints_, faint in ((rest, True), (abd, False)):
        for f in FINGERS:
            pts = np.round(va.px(joints_[[JOINT_INDEX[n] for n in CHAINS[f][1:]]])).astype(np.int32)
            cv2.polylines(img, [pts], False, LIGHT if faint else BONE, 3, cv2.LINE_AA)
        pts = np.round(va.px(joints_[[JOINT_INDEX[n] for n in CHAINS["thumb"]]])).astype(np.int32)
        cv2.polylines(img, [pts], False, LIGHT, 3, cv2.LINE_AA)
    r0 = kin(Pose.zeros(1)).frames[0]
    for f in ("index", "ring", "little"):
        m = rest[JOINT_INDEX[f"{f}_mp"]]
        arc_arrow(
            img,
            va,
            m,
            r0[JOINT_INDEX[f"{f}_mp"], :, 2],
            r0[JOINT_INDEX[f"{f}_mp"], :, 1],
            15,
            95,
            AXIS["z"],
            3,
        )
    text(
        img, "+z", va.px(rest[JOINT_INDEX["index_mp"]] + (0, 100, 0)) + (8, -6), 0.55, AXIS["z"], 2
    )
    text(img, "(c) +z = abduction, ulnar-wards", (1045, 30), 0.6, BLACK, 2, "centre")
    text(
        img,
        "right hand, palm side; grey: rest, black: MP z = 15",
        (1045, 54),
        0.45,
        GREY,
        1,
        "centre",
    )
    text(img, "(the middle finger: constraint 4, z = 0)", (1045, 74), 0.45, GREY, 1, "centre")
    text(img, "ulnar", (880, 520), 0.45, GREY, 1)
    text(img, "radial (thumb)", (1090, 520), 0.45, GREY, 1)
    return img


def fig_names() -> np.ndarray:
    """The 21 joints and the 7 characteristic points, labelled, on the open right hand."""
    img = canvas(1000, 820)
    p = pose_with(
        {
            "index.MP": (0, 0, -14),
            "ring.MP": (0, 0, 10),
            "little.MP": (0, 0, 24),
            "thumb.W1": (30, 0, -45),
            "thumb.MP": (0, -63, 0),
        }
    )
    k = kin(p)
    j = k.joints[0]
    v = View(yaw=0, pitch=0, scale=3.4, centre=(430, 770), at=(0, 0, 0))
    draw_hand(img, v, j, None, width=3)
    left_side = {"little_mp", "little_pip", "little_dip", "little_tip", "ring_tip"}
    for i, n in enumerate(JOINT_NAMES):
        q = v.px(j[i])
        if n == "wrist":
            text(img, n, q + (14, 22), 0.5, BLACK, 1, bg=True)
        elif n == "index_mp":
            text(img, n, q + (10, 20), 0.45, BLACK, 1, bg=True)
        elif n in left_side or n.startswith("ring"):
            text(img, n, q + (-10, 5), 0.45, BLACK, 1, "right", bg=True)
        else:
            text(img, n, q + (10, 5), 0.45, BLACK, 1, bg=True)
    # the glove's 7 markers, in a legend
    x0, y0 = 720, 90
    text(img, "7 characteristic points", (x0, y0), 0.6, BLACK, 2)
    text(img, "(Postulate 4; the glove's markers)", (x0, y0 + 22), 0.45, GREY)
    for r, name in enumerate(POINT_NAMES):
        y = y0 + 55 + 30 * r
        cv2.circle(img, (x0 + 10, y - 5), 9 if name == "wrist" else 7, GLOVE[name], -1, cv2.LINE_AA)
        cv2.circle(img, (x0 + 10, y - 5), 9 if name == "wrist" else 7, BLACK, 1, cv2.LINE_AA)
        text(img, name, (x0 + 28, y), 0.5)
    for name in POINT_NAMES:
        q = v.px(j[JOINT_INDEX[name]])
        rad = 11 if name == "wrist" else 8
        cv2.circle(img, tuple(np.round(q).astype(int)), rad, GLOVE[name], 2, cv2.LINE_AA)
    text(img, "21 joints (CONTRACT.md names)", (20, 35), 0.7, BLACK, 2)
    text(img, "right hand, palm side; circles = characteristic points", (20, 60), 0.5, GREY)
    return img


def fig_sides() -> np.ndarray:
    """Left and right hands with the same angles: mirror images with the same anatomy."""
    img = canvas(1000, 560)
    angles = P.pose("asl-L").angles
    for col, side in enumerate(("left", "right")):
        s = subject_from_size(side=side)
        p = Pose(np.zeros((1, 3)), np.zeros((1, 3)), angles.copy())
        p.angles[:, ANGLE_INDEX["thumb.W"]] = s.thumb_mount
        k = forward(s, p)
        v = View(yaw=0, pitch=0, scale=2.1, centre=(250 + 500 * col, 480))
        draw_hand(img, v, k.joints[0], k.points[0])
        mir = np.diag([s.mirror, 1.0, 1.0])
        triad(img, v, (0, 0, 0), mir, 60, 3)
        text(img, f"{side} hand (asl-L), palm side", (250 + 500 * col, 40), 0.7, BLACK, 2, "centre")
        text(
            img,
            "x radial: " + ("to the viewer's left" if side == "left" else "to the viewer's right"),
            (250 + 500 * col, 68),
            0.5,
            AXIS["x"],
            1,
            "centre",
        )
    text(
        img,
        "Same angle numbers on both hands = same anatomy. A left hand's hand frame has its x mirrored",
        (20, 530),
        0.5,
        GREY,
    )
    text(
        img,
        "(world = p + R M q, M = diag(-1, 1, 1)); z is palmar and y distal on both.",
        (20, 550),
        0.5,
        GREY,
    )
    return img


def fig_poses() -> np.ndarray:
    """Contact sheet of every named pose (right hand, drawn from the model)."""
    names = P.names()
    cols, cw, ch = 6, 190, 215
    rows = math.ceil(len(names) / cols)
    img = canvas(cols * cw, rows * ch + 40)
    text(
        img,
        "Named poses (`handcapture poses`), right hand, palm-side 3/4 view; the hand's orientation applied",
        (10, 26),
        0.5,
        BLACK,
        1,
    )
    for i, name in enumerate(names):
        r, c = divmod(i, cols)
        ox, oy = c * cw, 40 + r * ch
        if name in P.MOTIONS:
            pose = P.motion(name, 24)
        else:
            pose = P.pose(name)
        # the hand's own rotation, shown about its wrist; the world position dropped
        k = forward(SUBJECT, Pose(np.zeros_like(pose.position), pose.orientation, pose.angles))
        j0 = k.joints[0]
        view = View(yaw=40, pitch=15, scale=0.78, centre=(0, 0))
        uv = view.px(j0)
        mid = (uv.max(0) + uv.min(0)) / 2
        view.centre = np.array([ox + cw / 2, oy + ch / 2 + 5]) - (mid - view.centre)
        draw_hand(img, view, j0, k.points[0], width=2, joint_dots=False)
        if name in P.MOTIONS:
            tip = "little_tip" if name == "asl-J" else "index_tip"
            # the tip's path in the world, from the drawn (first) frame's wrist
            traj = forward(SUBJECT, pose).joints[:, JOINT_INDEX[tip]] - pose.position[:1]
            pts = np.round(view.px(traj)).astype(np.int32)
            cv2.polylines(img, [pts], False, (0, 120, 255), 2, cv2.LINE_AA)
            arrow(img, pts[-3], pts[-1], (0, 120, 255), 2, tip=0.8)
        feas = name == "figure11-N" or C.is_feasible(pose.angles).all()
        text(
            img, name, (ox + cw / 2, oy + ch - 8), 0.5, BLACK if feas else (0, 0, 200), 1, "centre"
        )
        cv2.rectangle(img, (ox + 2, oy + 2), (ox + cw - 3, oy + ch - 3), LIGHT, 1)
    return img


def fig_constraints() -> np.ndarray:
    """Constraint 5 (abduction range vs MP flexion) and constraint 3 (index vs middle MP flexion)."""
    t = C.default_table()
    img = canvas(1000, 480)

    def plot_box(x0, y0, w, h, xr, yr, xlabel, ylabel, title):
        cv2.rectangle(img, (x0, y0), (x0 + w, y0 + h), GREY, 1)

        def to(xv, yv):
            return (
                x0 + (xv - xr[0]) / (xr[1] - xr[0]) * w,
                y0 + h - (yv - yr[0]) / (yr[1] - yr[0]) * h,
            )

        for xv in np.arange(xr[0], xr[1] + 1e-9, 30):
            u, _ = to(xv, yr[0])
            text(img, f"{xv:g}", (u, y0 + h + 18), 0.4, GREY, 1, "centre")
        for yv in np.arange(math.ceil(yr[0] / 20) * 20, yr[1] + 1e-9, 20):
            _, vv = to(xr[0], yv)
            text(img, f"{yv:g}", (x0 - 6, vv + 4), 0.4, GREY, 1, "right")
            cv2.line(img, (x0, int(vv)), (x0 + 4, int(vv)), GREY, 1)
        text(img, xlabel, (x0 + w / 2, y0 + h + 38), 0.45, BLACK, 1, "centre")
        text(img, ylabel, (x0, y0 - 10), 0.45, BLACK, 1)
        text(img, title, (x0 + w / 2, y0 - 32), 0.55, BLACK, 2, "centre")
        return to

    to = plot_box(
        80,
        70,
        380,
        290,
        (0, 90),
        (-45, 35),
        "MP flexion x (deg)",
        "MP abduction z (deg)",
        "constraint 5: k = 1 - x / smax(x)",
    )
    colours = {
        "index": GLOVE["index_tip"],
        "ring": GLOVE["ring_tip"],
        "little": GLOVE["little_tip"],
    }
    for f in t.c5_fingers:
        i = ANGLE_INDEX[f"{f}.MP"]
        xs = np.linspace(0, t.hi[i, 0], 50)
        k = C.abduction_scale(xs, t.hi[i, 0])
        hi = np.array([to(x, kk * t.hi[i, 2]) for x, kk in zip(xs, k)])
        lo = np.array([to(x, kk * t.lo[i, 2]) for x, kk in zip(xs, k)])
        poly = np.round(np.vstack([hi, lo[::-1]])).astype(np.int32)
        ov = img.copy()
        cv2.fillPoly(ov, [poly], colours[f], cv2.LINE_AA)
        cv2.addWeighted(ov, 0.15, img, 0.85, 0, img)
        cv2.polylines(img, [poly], True, colours[f], 2, cv2.LINE_AA)
    for r, f in enumerate(t.c5_fingers):
        text(img, f, (380, 100 + 20 * r), 0.45, colours[f], 2)
    u0, v0 = to(0, 0)
    u1, _ = to(90, 0)
    cv2.line(img, (int(u0), int(v0)), (int(u1), int(v0)), GLOVE["middle_tip"], 2, cv2.LINE_AA)
    text(img, "middle", (380, 160), 0.45, GLOVE["middle_tip"], 2)
    text(
        img,
        "middle: 0 at any flexion (constraint 4); range = k x static range",
        (270, 440),
        0.45,
        BLACK,
        1,
        "centre",
    )
    text(
        img, "(k = 1 for a straight finger, 0 at full flexion)", (270, 462), 0.4, GREY, 1, "centre"
    )

    to = plot_box(
        600,
        70,
        290,
        290,
        (0, 90),
        (0, 90),
        "middle MP flexion (deg)",
        "index MP flexion (deg)",
        "constraint 3: index - middle",
    )
    xs = np.linspace(0, 90, 91)
    (a, b, lo_, hi_) = t.c3_pairs[0]
    top = np.minimum(xs + hi_, 90)
    bot = np.maximum(xs + lo_, 0)
    poly = np.round(
        np.vstack(
            [[to(x, y) for x, y in zip(xs, top)], [to(x, y) for x, y in zip(xs[::-1], bot[::-1])]]
        )
    ).astype(np.int32)
    ov = img.copy()
    cv2.fillPoly(ov, [poly], GLOVE["index_tip"], cv2.LINE_AA)
    cv2.addWeighted(ov, 0.15, img, 0.85, 0, img)
    cv2.polylines(img, [poly], True, GLOVE["index_tip"], 2, cv2.LINE_AA)
    text(
        img,
        f"feasible: {lo_:g} <= index - middle <= {hi_:g} (and static 0..90)",
        (745, 440),
        0.45,
        BLACK,
        1,
        "centre",
    )
    text(
        img,
        "middle - ring, ring - little: the same kind of band",
        (745, 462),
        0.4,
        GREY,
        1,
        "centre",
    )
    return img


FIGURES = {
    "frames.png": fig_frames,
    "joint_axes.png": fig_joint_axes,
    "names.png": fig_names,
    "sides.png": fig_sides,
    "poses.png": fig_poses,
    "constraints.png": fig_constraints,
}


def main(argv: Iterable[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "img"))
    ap.add_argument("names", nargs="*", help="only these figures")
    args = ap.parse_args(list(argv) if argv is not None else None)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for name, fn in FIGURES.items():
        if args.names and name not in args.names and name.removesuffix(".png") not in args.names:
            continue
        img = fn()
        cv2.imwrite(str(out / name), img, [cv2.IMWRITE_PNG_COMPRESSION, 9])
        print(f"wrote {out / name} ({img.shape[1]}x{img.shape[0]})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
