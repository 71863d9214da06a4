"""Benchmark of the `fast` fitting method: accuracy, speed, a generic solver, where the time goes.

    .venv/bin/python bench/bench_fit.py          # prints the tables, writes docs/bench/fit.md

Accuracy on points made by the model itself (noise-free, then 1 mm Gaussian noise on every
coordinate of every point), speed in batch (all frames together) and one frame at a time with
warm start (FastFitter, as the live tracker uses it), and scipy.optimize.least_squares over the same
reduced parameters and bounds, one frame at a time, from the same analytic start.  Needs scipy
(the [bench] extra).  Timings are the best of a few repeats and depend on the machine's load.
"""

from __future__ import annotations

import cProfile
import io
import os
import pstats
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from run_all import machine  # noqa: E402

from handcapture.fit import fast as F  # noqa: E402
from handcapture.fit.common import er  # noqa: E402
from handcapture.fit.metrics import angle_errors, point_errors  # noqa: E402
from handcapture.hand import constraints as C  # noqa: E402
from handcapture.hand import poses as P  # noqa: E402
from handcapture.hand.model import (  # noqa: E402
    ANGLE_INDEX,
    FINGERS,
    JOINT_INDEX,
    POINT_INDEX,
    Pose,
    forward,
    rotvec_matrix,
    subject_from_size,
)

T = C.default_table()
SUBJECT = subject_from_size()
RNG = np.random.default_rng(20240611)


def random_poses(n: int) -> Pose:
    a = C.sample_feasible(n, RNG, T, SUBJECT)
    ori = np.degrees(
        np.stack(
            [
                RNG.uniform(-np.pi, np.pi, n),
                np.arcsin(RNG.uniform(-1, 1, n)),
                RNG.uniform(-np.pi, np.pi, n),
            ],
            1,
        )
    )
    pos = RNG.normal(size=(n, 3))
    pos *= 500.0 / np.linalg.norm(pos, axis=1, keepdims=True)
    return Pose(pos, ori, a)


def named_poses() -> tuple[list[str], Pose]:
    names = [n for n in P.names() if n not in P.MOTIONS and n != "figure11-N"]
    p = Pose.concat([P.pose(n, SUBJECT, T) for n in names])
    p.position[:] += [30.0, -40.0, 450.0]
    return names, p


def spelled(word: str) -> Pose:
    p = P.spell(word, SUBJECT)
    p.position[:] += [0.0, 0.0, 500.0]
    return p


def twin_band_deg() -> dict[str, float]:
    """PIP (deg) below which a finger's tip marker is reached by two (MP, PIP) pairs."""
    pip = np.linspace(0.0, 60.0, 1201)
    out = {}
    for f in FINGERS:
        p = Pose.zeros(len(pip), SUBJECT)
        p.angles[:, ANGLE_INDEX[f"{f}.PIP"], 0] = pip
        p.angles[:, ANGLE_INDEX[f"{f}.DIP"], 0] = T.dip_ratio * pip
        k = forward(SUBJECT, p)
        d = np.linalg.norm(
            k.points[:, POINT_INDEX[f"{f}_tip"]] - k.joints[:, JOINT_INDEX[f"{f}_mp"]], axis=1
        )
        out[f] = float(pip[np.nonzero(d >= d[0] - 1e-9)[0].max()])
    return out


def best_of(fn, repeats: int = 3) -> float:
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return min(ts)


def accuracy_row(label: str, true: Pose, goals: np.ndarray, fit: Pose) -> list[str]:
    e = er(SUBJECT, forward(SUBJECT, fit).points, goals)
    ae = angle_errors(true, fit, T)
    return [
        label,
        str(len(true)),
        f"{np.mean(e <= 1e-4):.3f}",
        f"{np.median(e):.2g}",
        f"{np.median(ae['fingers']):.2g} / {ae['fingers'].max():.2f}",
        f"{np.median(ae['thumb']):.2g} / {ae['thumb'].max():.2f}",
        f"{np.median(ae['global']):.2g} / {ae['global'].max():.2f}",
    ]


def table(head: list[str], rows: list[list[str]]) -> str:
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out)


# --------------------------------------------------------------------------------------------------
# A generic solver over the same reduced parameters


def scipy_fit(model: F._Model, goals: np.ndarray, start: F._State) -> tuple[F._State, int]:
    """scipy.optimize.least_squares ('trf', box bounds, 2-point Jacobian) on one frame; the
    rotation as a rotation vector about the start's.  Constraint 3 is not a box: projected after."""
    from scipy.optimize import least_squares

    prob = F._problem(model, goals[None])
    r0 = start.R[0]
    lo, hi = model.lo.copy(), model.hi.copy()
    x0 = start.x[0].copy()
    x0[:3] = start.p[0]

    def state(v: np.ndarray) -> F._State:
        x = v[None].copy()
        p = x[:, :3].copy()
        rot = rotvec_matrix(x[:, 3:6]) @ r0
        x[:, :6] = 0.0
        return F._State(p, rot, x)

    def fun(v: np.ndarray) -> np.ndarray:
        r, _ = model.residuals(state(v), prob, jac=False)
        return r[0]

    x0 = np.clip(x0, lo + 1e-12, hi - 1e-12)
    res = least_squares(fun, x0, bounds=(lo, hi), method="trf", x_scale="jac", xtol=1e-12)
    s = state(res.x)
    s.x = model.clip(s.x)
    return s, int(res.nfev)


def main() -> int:
    t_start = time.time()
    load = os.getloadavg()
    lines = [
        "## Fit (`fast`)\n",
        f"Machine: {machine()} (`nproc` {os.cpu_count()}); load average at start "
        f"{load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f}. Script: `bench/bench_fit.py`. "
        "Points are made by the model (default subject, 189 x 84 mm, right hand); noise is "
        "Gaussian on every coordinate of every point. Angle errors in degrees over each digit's "
        "DOF axes (`fit/metrics.py`); global = angle of the rotation between true and fitted hand.\n",
    ]
    # ---- accuracy, noise-free and 1 mm
    rnd = random_poses(1000)
    names, nam = named_poses()
    rows = []
    fits = {}
    for label, true in (("random feasible", rnd), ("named poses", nam)):
        g = forward(SUBJECT, true).points
        fit, _ = F.solve(SUBJECT, g, T)
        fits[label] = (true, g, fit)
        rows.append(accuracy_row(label + ", noise-free", true, g, fit))
    for label, true in (("random feasible", rnd), ("named poses", nam)):
        g = forward(SUBJECT, true).points + RNG.normal(scale=1.0, size=(len(true), 7, 3))
        fit, _ = F.solve(SUBJECT, g, T)
        rows.append(accuracy_row(label + ", 1 mm noise", true, g, fit))
    lines.append("### Accuracy (batch)\n")
    lines.append(
        table(
            [
                "points",
                "frames",
                "ER <= 1e-4",
                "median ER",
                "fingers II-V median / max",
                "thumb median / max",
                "global median / max",
            ],
            rows,
        )
    )
    # twins: why noise-free angle errors are not all zero
    true, g, fit = fits["random feasible"]
    ae = angle_errors(true, fit, T)
    band = twin_band_deg()
    in_band = np.stack(
        [true.angles[:, ANGLE_INDEX[f"{f}.PIP"], 0] <= band[f] + 0.5 for f in FINGERS], 1
    )
    fing = np.stack([ae[f] for f in FINGERS], 1)
    bad_f = fing > 0.5
    tip = point_errors(forward(SUBJECT, fit).points, g)[:, POINT_INDEX["thumb_tip"]]
    bad_t = ae["thumb"] > 3.0
    lines.append(
        "\nNoise-free errors come from twin solutions, not from the solver: every frame is "
        "reproduced (ER column), but the seven points do not always determine the angles. "
        "(1) The tip markers sit 5 mm dorsal of the bone, so a finger whose PIP is below about "
        + ", ".join(f"{band[f]:.1f}" for f in FINGERS)
        + " deg (index, middle, ring, little) reaches the same marker position with a second "
        f"(MP, PIP) pair: of the random poses' fingers with error > 0.5 deg, "
        f"{np.mean(in_band[bad_f]) if bad_f.any() else 1:.0%} are in that band, and outside it "
        f"the largest finger error is {fing[~in_band].max():.2g} deg; the fit prefers the "
        "straighter twin (the warm start keeps the previous one). (2) The thumb tip is often "
        f"reached by two thumb configurations (with or without marker offsets): "
        f"{bad_t.mean():.1%} of random poses have thumb error > 3 deg, all with the thumb tip "
        f"reproduced to {tip[bad_t].max() if bad_t.any() else 0:.1g} mm.\n"
    )
    # ---- speed
    take = spelled("HANDCAPTUREBLENDER")
    take = Pose.concat([take] * int(np.ceil(1000 / len(take))))[:1000]
    g_take = forward(SUBJECT, take).points + RNG.normal(scale=1.0, size=(1000, 7, 3))
    g_take0 = forward(SUBJECT, take).points
    g_rnd = forward(SUBJECT, rnd).points
    sp = []
    for label, gg in (
        ("1,000 random poses, noise-free", g_rnd),
        ("1,000-frame spelled take, noise-free", g_take0),
        ("1,000-frame spelled take, 1 mm noise", g_take),
    ):
        sec = best_of(lambda gg=gg: F.solve(SUBJECT, gg, T))
        sp.append([f"batch `solve`, {label}", f"{1000 / sec:,.0f} frames/s", f"{sec * 1e3:.0f} ms"])
    seq_take = spelled("LOVE")  # hold 8, move 10 frames at 30 fps
    for label, noise in (("noise-free", 0.0), ("1 mm noise", 1.0)):
        gg = forward(SUBJECT, seq_take).points + RNG.normal(scale=noise, size=(len(seq_take), 7, 3))

        def seq(gg=gg):
            ff = F.FastFitter(SUBJECT, T)
            return [ff.step(x) for x in gg]

        sec = best_of(seq, 3)
        # count the LM runs per frame (1: the warm start was kept alone, see FastFitter.step)
        runs, lm1 = [], F._lm1

        def counted(*a, runs=runs, lm1=lm1, **k):
            runs[-1] += 1
            return lm1(*a, **k)

        ff = F.FastFitter(SUBJECT, T)
        its = []
        F._lm1 = counted
        try:
            for x in gg:
                runs.append(0)
                its.append(ff.step(x)[1]["iterations"])
        finally:
            F._lm1 = lm1
        warm_only = np.mean(np.array(runs[1:]) == 1)
        sp.append(
            [
                f"FastFitter one frame at a time (warm start), spelled LOVE {len(gg)} frames, {label}",
                f"{sec / len(gg) * 1e3:.1f} ms/frame",
                f"median {np.median(its):.0f} LM iterations; warm start kept alone on "
                f"{warm_only:.0%} of frames",
            ]
        )
    lines.append("### Speed\n")
    lines.append(table(["run", "rate", "notes"], sp))
    # ---- generic solver
    n_cmp = 60
    sub = random_poses(n_cmp)
    g = forward(SUBJECT, sub).points + RNG.normal(scale=1.0, size=(n_cmp, 7, 3))
    model = F._Model(SUBJECT, T, None)
    rest = model.from_pose(F._rest_pose(SUBJECT, T))
    cost = lambda s, gg: 0.5 * (model.residuals(s, F._problem(model, gg), jac=False)[0] ** 2).sum(1)  # noqa: E731
    t0 = time.perf_counter()
    ours_s = [
        F._best(model, g[i : i + 1], F._analytic(model, g[i : i + 1], rest.x[:1]), 100, 1e-8)[0]
        for i in range(n_cmp)
    ]
    t_ours = (time.perf_counter() - t0) / n_cmp
    ours = [model.to_pose(s) for s in ours_s]
    c_ours = cost(model.from_pose(Pose.concat(ours)), g)
    starts = F._analytic(model, g, np.tile(rest.x, (n_cmp, 1)))[0][1]
    t0 = time.perf_counter()
    sc = [scipy_fit(model, g[i], starts.take([i])) for i in range(n_cmp)]
    t_sc = (time.perf_counter() - t0) / n_cmp
    s_sc = F._State.concat([s for s, _ in sc])
    c_sc = cost(s_sc, g)
    a_ours = angle_errors(sub, Pose.concat(ours), T)
    a_sc = angle_errors(sub, model.to_pose(s_sc), T)
    cmp_rows = [
        [
            "`fast`: analytic starts + batched LM, one frame",
            f"{t_ours * 1e3:.1f}",
            f"{np.median(c_ours):.3g}",
            f"{np.median(a_ours['fingers']):.2f} / {np.median(a_ours['thumb']):.2f}",
            "-",
        ],
        [
            "scipy least_squares trf, same start",
            f"{t_sc * 1e3:.1f}",
            f"{np.median(c_sc):.3g}",
            f"{np.median(a_sc['fingers']):.2f} / {np.median(a_sc['thumb']):.2f}",
            f"median {np.median([n for _, n in sc]):.0f} iterations (nfev)",
        ],
    ]
    lines.append(
        f"\n### Against a generic solver ({n_cmp} random poses, 1 mm noise, one frame at a time)\n"
    )
    lines.append(
        table(
            ["solver", "ms/frame", "median cost", "median error fingers / thumb", "notes"], cmp_rows
        )
    )
    worse = np.mean(c_sc > c_ours * (1 + 1e-6) + 1e-9)
    lines.append(
        f"\nscipy ends with a higher cost than `fast` on {worse:.0%} of the frames (it has the "
        "box bounds but not constraint 3's coupled limits, which are projected after; `fast` "
        "also tries its extra starts; ER against noisy goals is not 0 for either).\n"
    )
    # ---- profile
    pr = cProfile.Profile()
    pr.enable()
    F.solve(SUBJECT, g_take, T)
    pr.disable()
    st = pstats.Stats(pr, stream=io.StringIO())
    total = max(v[3] for k, v in st.stats.items() if k[2] == "solve")
    parts = {
        "analytic starts (palm, finger IK, thumb search)": "_analytic",
        "  of which the thumb search": "thumb_ik",
        "LM iterations": "_lm",
        "  residuals + Jacobian": "residuals",
        "  damped step (active set, elimination)": "_damped_step",
        "  Cholesky solve": "_spd_solve",
        "  box + constraint-3 projection": "clip",
        "pose output (Euler, projection check)": "to_pose",
    }
    prow = []
    for label, fn in parts.items():
        cum = sum(v[3] for k, v in st.stats.items() if k[2] == fn and "fast.py" in k[0])
        prow.append([label, f"{cum / total:.0%}"])
    lines.append("\n### Where the time goes (cProfile, batch, 1,000-frame take with 1 mm noise)\n")
    lines.append(table(["part", "share of `solve`"], prow))
    lines.append(
        "\nThe LM works on all frames at once; a frame leaves the batch when it converges, so the "
        "last iterations run on few frames and cost mostly numpy call overhead (about 1 ms per "
        "LM iteration whatever the row count). FastFitter.step therefore has its own one-frame "
        "path: the same LM on 1-D arrays with a fused residual + Jacobian (`_lm1`, "
        "`residuals1`, about 0.2 ms per iteration), the warm start fitted first and kept alone "
        "when it converges with every seen point within `warm_accept_mm` (0.05 mm) of its goal "
        "and the same points seen as before; otherwise the analytic start is fitted too and the "
        "lower cost wins, as before. With noisy goals the residuals cannot tell a wrong basin "
        "from noise (with 1 mm noise the frames where the analytic start ends lower have the "
        "same 1-4 mm residuals as the others, and a warm start always kept drifts onto other "
        "minima and stays there: mean finger error 2.1 -> 3.2 deg, thumb 3.4 -> 6.1 deg on a "
        "fast spelled take), so noisy frames take the full path, whose cost is now mostly the "
        "analytic start (palm, finger IK: about 2 ms one frame at a time).\n"
    )
    text = "\n".join(lines) + f"\n(bench ran in {time.time() - t_start:.0f} s)\n"
    print(text)
    out = ROOT / "docs" / "bench" / "fit.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
