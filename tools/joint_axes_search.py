#!/usr/bin/env python3
"""Search the joint-axis reconstruction (the paper gives none): which axes put both EEs on their handles at Θ0.

Two conventions are searched, link vectors of Table II in body frames and Σ_B at the base CM in both:
  S  (SpaceDyn) joint i turns about z of body i; A_i = A_{i-1} C_i Rz(θ_i), C_1 the mount, C_2..C_6 among the ten
     elementary turns {I, Rx/Ry/Rz by ±90°, 180°}, the mount among the 24 axis-aligned rotations.
  P  (aligned bodies) all body frames parallel to the mount frame at Θ = 0; joint i turns about a signed body
     axis k̂_i ∈ {±x, ±y, ±z}; the mount among the 24 axis-aligned rotations.
Each candidate is scored at Θ0 (Eq. 81) by the EE position error to handle a (Eq. 84), whether its axes have the
PUMA pattern the paper names (J1⊥J2, J2∥J3, J3⊥J4, J4⊥J5, J5⊥J6), the smallest singular value of J_m (Eq. 6)
and the relative EE-to-handle angle with the best axis-aligned EE frame C_E; arm-b (case A) gets the best of the
24 mounts at [0.5, 0, −0.712] for the same chain.

``--criterion alignment`` (issue 14, item 1) ranks by how well Θ0 puts both end-effectors at a plausible
ready-capture pose relative to their handles, as the paper's IK-looking Θ0 (88.75°, −218.76°) suggests: with one
axis-aligned EE frame C_E common to both (identical) arms and arm-b's best axis-aligned mount, the larger of the
two EE-to-handle angles (0° = aligned; an axis-aligned offset is absorbed by C_E), then how far the residual
relative attitude's z-y-x angles are from multiples of 5° and the relative position's components in the EE
frame from whole centimetres (round offsets). ``--origin`` puts Σ_B at the base CM (ours), or at the point a_0
(Table II's B_0 column a, [0.6, 0, 0] m) from it, in either direction, so that the handles of Eqs. (84)–(85)
lie at X_h ± a_0 from the CM.
``--offsets`` (with ``--criterion alignment``) also lets θ_i = 0 lie away from the aligned-bodies pose: PUMA
chains of family P only, joints 1–5 offset by multiples of 90° (1024 offsets; J6's is absorbed by C_E), ranked by
arm-a's EE-to-handle angle alone (about 100 s per origin).
``--criterion capture`` (issue 14, the case-A done-when) runs the capture itself for every plausible
reconstruction: PUMA chains of both families (no joint offsets) that put both EEs within ``--radius`` of their
handles with σ_min(J_m) at Θ0 above ``--smin``, for each Σ_B origin of ``--origin``, each arm-b mount (case A)
within ``--radius`` and each of the 24 axis-aligned EE frames C_E (common to both arms). A chain whose k̂_1
differs only in sign from a kept one is left out: θ_1 = 0 at Θ0, so the twin is the same arm with joint 1 counted
the other way. Each candidate becomes a `Frames` and runs case A (dual) and case B (balance) in lockstep with
the default, calibrated gains (K = 0.28) up to ``--t-max``, ranked by the alignment criterion (``--top N``: only
the best N); a line per candidate as it goes, then the table with the done-when bands (case A base attitude
change 4.93° ± 30 % at capture, case A capture 22.5 s ± 10 %, case B capture 15.7 s ± 10 %); ``--json FILE``
writes the rows (after every candidate, so an interrupted search keeps what it ran; ``"complete"`` says
whether it ended), ``--table FILE`` prints such a file's table again.
Run: python3 tools/joint_axes_search.py [--top N] [--radius M] [--criterion position|alignment|capture]
     [--origin cm|paf+|paf-|all] [--offsets] [--smin S] [--t-max S] [--workers N] [--json FILE] [--table FILE]
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from dualarm_hil.robot.params import (
    BASE_A0,
    BASE_B0,
    HANDLE_POSITIONS,
    LINKS,
    MOUNT_POSITION_B_DUAL,
    THETA0_DEG,
    Frames,
)

ELEMENTARY = {
    "I": np.eye(3),
    **{
        f"R{ax}({deg:+d})": Rotation.from_euler(ax, deg, degrees=True).as_matrix()
        for ax in "xyz"
        for deg in (90, -90, 180)
    },
}
ALL24 = [np.round(m) for m in Rotation.create_group("O").as_matrix()]
SIGNED_AXES = {
    "+x": np.array([1.0, 0, 0]),
    "-x": np.array([-1.0, 0, 0]),
    "+y": np.array([0, 1.0, 0]),
    "-y": np.array([0, -1.0, 0]),
    "+z": np.array([0, 0, 1.0]),
    "-z": np.array([0, 0, -1.0]),
}
LINK_VECTORS = [link.a + link.b for link in LINKS]


@dataclass
class Candidate:
    family: str
    mount: np.ndarray
    rotations: list[np.ndarray]  # C_2..C_6
    axes: list[np.ndarray]  # k̂_1..k̂_6 in body frames
    label: str


def chain(mount_pos: np.ndarray, cand: Candidate, theta: np.ndarray):
    """FK of one candidate: EE position, joint positions, axes (Σ_B) and A_6."""
    A_prev = cand.mount
    p = mount_pos.copy()
    ps, ks = [], []
    for i in range(6):
        A_fixed = A_prev if i == 0 else A_prev @ cand.rotations[i - 1]
        ks.append(A_fixed @ cand.axes[i])
        ps.append(p.copy())
        A_prev = A_fixed @ Rotation.from_rotvec(cand.axes[i] * theta[i]).as_matrix()
        p = p + A_prev @ LINK_VECTORS[i]
    return p, np.array(ps), np.array(ks), A_prev


#: Σ_B's origin relative to the base CM: the handles of Eqs. (84)-(85) lie at X_h + offset from the CM.
ORIGINS = {"cm": np.zeros(3), "paf+": BASE_A0, "paf-": -BASE_A0}


def candidates_s(theta: np.ndarray, radius: float, handle: np.ndarray = HANDLE_POSITIONS["a"]
                 ) -> list[tuple[float, Candidate]]:
    """Family S, batched over C_2..C_6 for each mount."""
    names = list(ELEMENTARY)
    combos = list(itertools.product(range(len(names)), repeat=5))
    stack = np.array([[ELEMENTARY[names[j]] for j in c] for c in combos])
    rz = [Rotation.from_euler("z", t).as_matrix() for t in theta]
    out = []
    for mount in ALL24:
        A = np.broadcast_to(mount @ rz[0], (len(combos), 3, 3))
        p = BASE_B0 + A @ LINK_VECTORS[0]
        for i in range(1, 6):
            A = A @ stack[:, i - 1] @ rz[i]
            p = p + A @ LINK_VECTORS[i]
        err = np.linalg.norm(p - handle, axis=1)
        for idx in np.nonzero(err < radius)[0]:
            c = combos[idx]
            out.append((float(err[idx]), Candidate("S", mount, [ELEMENTARY[names[j]] for j in c],
                                                   [SIGNED_AXES["+z"]] * 6, "C2..6=" + ",".join(names[j] for j in c))))
    return out


def candidates_p(theta: np.ndarray, radius: float, handle: np.ndarray = HANDLE_POSITIONS["a"]
                 ) -> list[tuple[float, Candidate]]:
    """Family P, batched over the 6^6 signed-axis choices for each mount."""
    names = list(SIGNED_AXES)
    combos = np.array(list(itertools.product(range(6), repeat=6)))
    rot = [np.array([Rotation.from_rotvec(SIGNED_AXES[n] * t).as_matrix() for n in names]) for t in theta]
    out = []
    for mount in ALL24:
        A = np.broadcast_to(mount, (len(combos), 3, 3))
        p = np.broadcast_to(BASE_B0, (len(combos), 3))
        for i in range(6):
            A = A @ rot[i][combos[:, i]]
            p = p + A @ LINK_VECTORS[i]
        err = np.linalg.norm(p - handle, axis=1)
        for idx in np.nonzero(err < radius)[0]:
            c = combos[idx]
            out.append((float(err[idx]), Candidate("P", mount, [np.eye(3)] * 5, [SIGNED_AXES[names[j]] for j in c],
                                                   "axes=" + ",".join(names[j] for j in c))))
    return out


def best_ee_frame(A6: np.ndarray, target: np.ndarray | None = None) -> tuple[float, np.ndarray]:
    """The axis-aligned C_E minimising the angle between A_6 C_E and the handle attitude (identity)."""
    target = np.eye(3) if target is None else target
    angles = [np.linalg.norm(Rotation.from_matrix(target.T @ A6 @ m).as_rotvec()) for m in ALL24]
    j = int(np.argmin(angles))
    return float(np.rad2deg(angles[j])), ALL24[j]


def score(err: float, cand: Candidate, theta: np.ndarray) -> dict:
    """All the figures of merit of one candidate."""
    pe, ps, ks, A6 = chain(BASE_B0, cand, theta)
    dots = [abs(ks[i] @ ks[i + 1]) for i in range(5)]
    puma = dots[0] < 1e-9 and abs(dots[1] - 1) < 1e-9 and all(d < 1e-9 for d in dots[2:])
    J = np.vstack([np.cross(ks, pe - ps).T, ks.T])
    smin = float(np.linalg.svd(J, compute_uv=False)[-1])
    ang, CE = best_ee_frame(A6)
    b_err, b_mount = min(
        ((float(np.linalg.norm(chain(MOUNT_POSITION_B_DUAL, Candidate(cand.family, m, cand.rotations, cand.axes, ""),
                                     theta)[0] - HANDLE_POSITIONS["b"])), j) for j, m in enumerate(ALL24)),
    )
    mb = ALL24[b_mount]
    pb, _, _, A6b = chain(MOUNT_POSITION_B_DUAL, Candidate(cand.family, mb, cand.rotations, cand.axes, ""), theta)
    ang_b = float(np.rad2deg(np.linalg.norm(Rotation.from_matrix(A6b @ CE).as_rotvec())))
    return dict(err=err, puma=puma, smin=smin, ee_angle=ang, CE=CE, b_err=b_err, b_mount=mb, ee_b=pb,
                ee_a=pe, b_angle=ang_b)


def roundness(rel_R: np.ndarray, r_eh: np.ndarray) -> tuple[float, float]:
    """How far a relative pose is from a round one: the z-y-x angles of ``rel_R`` from multiples of 5° [°] and the
    components of ``r_eh`` from whole centimetres [mm] (largest of each)."""
    eul = Rotation.from_matrix(rel_R).as_euler("ZYX", degrees=True)
    d_ang = float(np.abs(eul - 5.0 * np.round(eul / 5.0)).max())
    cm = r_eh * 100.0
    return d_ang, float(np.abs(cm - np.round(cm)).max() * 10.0)


def score_alignment(cand: Candidate, theta: np.ndarray, origin: np.ndarray, radius: float) -> dict | None:
    """The alignment criterion of one chain with Σ_B's origin at ``origin`` from the CM (None: arm-b reaches no
    handle within ``radius`` with any axis-aligned mount)."""
    handles = {k: v + origin for k, v in HANDLE_POSITIONS.items()}
    pe_a, ps, ks, A6a = chain(BASE_B0, cand, theta)
    dots = [abs(ks[i] @ ks[i + 1]) for i in range(5)]
    puma = dots[0] < 1e-9 and abs(dots[1] - 1) < 1e-9 and all(d < 1e-9 for d in dots[2:])
    J = np.vstack([np.cross(ks, pe_a - ps).T, ks.T])
    smin = float(np.linalg.svd(J, compute_uv=False)[-1])
    mounts_b = []
    for m in ALL24:
        pe_b, _, _, A6b = chain(MOUNT_POSITION_B_DUAL, Candidate(cand.family, m, cand.rotations, cand.axes, ""), theta)
        if np.linalg.norm(pe_b - handles["b"]) < radius:
            mounts_b.append((m, pe_b, A6b))
    if not mounts_b:
        return None
    best = None
    for CE in ALL24:
        ang_a = float(np.linalg.norm(Rotation.from_matrix(A6a @ CE).as_rotvec()))
        for m, pe_b, A6b in mounts_b:
            ang_b = float(np.linalg.norm(Rotation.from_matrix(A6b @ CE).as_rotvec()))
            key = max(ang_a, ang_b)
            if best is None or key < best[0]:
                best = (key, CE, m, pe_b, A6b, ang_a, ang_b)
    assert best is not None
    _, CE, mb, pe_b, A6b, ang_a, ang_b = best
    round_a = roundness((A6a @ CE).T, (A6a @ CE).T @ (handles["a"] - pe_a))
    round_b = roundness((A6b @ CE).T, (A6b @ CE).T @ (handles["b"] - pe_b))
    return dict(puma=puma, smin=smin, CE=CE, b_mount=mb, angle_a=np.rad2deg(ang_a), angle_b=np.rad2deg(ang_b),
                err_a=float(np.linalg.norm(pe_a - handles["a"])), err_b=float(np.linalg.norm(pe_b - handles["b"])),
                off_angle=max(round_a[0], round_b[0]), off_mm=max(round_a[1], round_b[1]))


def alignment_search(theta: np.ndarray, radius: float, origins: list[str], top: int) -> None:
    """Rank every chain of both families, for each Σ_B origin, by the alignment criterion; print the best."""
    rows = []
    for origin in origins:
        handle = HANDLE_POSITIONS["a"] + ORIGINS[origin]
        for gen in (candidates_s, candidates_p):
            for _, c in gen(theta, radius, handle):
                sc = score_alignment(c, theta, ORIGINS[origin], radius)
                if sc is not None:
                    rows.append((origin, sc, c))
    rows.sort(key=lambda r: (not r[1]["puma"], max(r[1]["angle_a"], r[1]["angle_b"])))
    for origin in origins:
        n = sum(1 for o, _, _ in rows if o == origin)
        n_puma = sum(1 for o, s, _ in rows if o == origin and s["puma"])
        print(f"origin {origin}: {n} chains put both EEs within {radius * 100:.0f} cm, {n_puma} with PUMA axes")
    print("best by max(EE-to-handle angle), PUMA chains first:")
    for origin, s, c in rows[:top]:
        print(f"  {origin:5} {c.family} angle_a={s['angle_a']:5.1f}° angle_b={s['angle_b']:5.1f}° "
              f"err_a={s['err_a'] * 100:5.2f}cm err_b={s['err_b'] * 100:5.2f}cm off5°={s['off_angle']:4.1f}° "
              f"offcm={s['off_mm']:3.1f}mm puma={s['puma']!s:5} σmin={s['smin']:.3f} mount_a={fmt_rot(c.mount)} "
              f"mount_b={fmt_rot(s['b_mount'])} {c.label} C_E={fmt_rot(s['CE'])}")
    nonpuma = [r for r in rows if not r[1]["puma"]]
    if nonpuma:
        nonpuma.sort(key=lambda r: max(r[1]["angle_a"], r[1]["angle_b"]))
        origin, s, c = nonpuma[0]
        print(f"best without PUMA axes: {origin} {c.family} angle_a={s['angle_a']:.1f}° angle_b={s['angle_b']:.1f}° "
              f"σmin={s['smin']:.3f} {c.label}")


def offset_search(theta: np.ndarray, radius: float, origins: list[str], top: int) -> None:
    """PUMA chains of family P with joints 1–5 offset by multiples of 90°: arm-a's best EE-to-handle angles."""
    names = list(SIGNED_AXES)
    vec = [SIGNED_AXES[n] for n in names]

    def perp(i: int, j: int) -> bool:
        return abs(vec[i] @ vec[j]) < 1e-9

    combos = np.array([c for c in itertools.product(range(6), repeat=6)
                       if perp(c[0], c[1]) and not perp(c[1], c[2]) and perp(c[2], c[3]) and perp(c[3], c[4])
                       and perp(c[4], c[5])])  # the PUMA pattern (J2 ∥ J3: axis-aligned, so not ⊥ is ∥)
    for origin in origins:
        handle = HANDLE_POSITIONS["a"] + ORIGINS[origin]
        found = []
        for off in itertools.product(range(4), repeat=5):
            th = theta + np.deg2rad(90.0 * np.array([*off, 0]))
            rot = [np.array([Rotation.from_rotvec(v * t).as_matrix() for v in vec])[combos[:, i]]
                   for i, t in enumerate(th)]
            for mount in ALL24:
                A = np.broadcast_to(mount, (len(combos), 3, 3))
                p = np.broadcast_to(BASE_B0, (len(combos), 3))
                for i in range(6):
                    A = A @ rot[i]
                    p = p + A @ LINK_VECTORS[i]
                err = np.linalg.norm(p - handle, axis=1)
                for idx in np.flatnonzero(err < radius):
                    ang = min(np.linalg.norm(Rotation.from_matrix(A[idx] @ m).as_rotvec()) for m in ALL24)
                    found.append((float(np.rad2deg(ang)), float(err[idx]), off, fmt_rot(mount),
                                  ",".join(names[j] for j in combos[idx])))
        found.sort()
        print(f"origin {origin}: {len(combos)} PUMA axis patterns × 24 mounts × 1024 offsets, {len(found)} chains "
              f"with EE-a within {radius * 100:.0f} cm; best by arm-a's angle:")
        for ang, err, off, mount, axes in found[:top]:
            print(f"  angle_a={ang:5.2f}° err_a={err * 100:5.2f}cm offsets J1..J5={[90 * o for o in off]}° "
                  f"mount_a={mount} axes={axes}")


def fmt_rot(m: np.ndarray) -> str:
    return "[" + ";".join(" ".join(f"{int(v):+d}" for v in row) for row in m) + "]"


# ---- --criterion capture -----------------------------------------------------------------------------------

#: The done-when bands of issue 14: case A base attitude change 4.93° ± 30 %, case A capture 22.5 s ± 10 %,
#: case B capture 15.7 s ± 10 % (the paper's Sect. 4.2 and 4.3).
BANDS = {"attitude_a_deg": (4.93 * 0.7, 4.93 * 1.3), "capture_a_s": (22.5 * 0.9, 22.5 * 1.1),
         "capture_b_s": (15.7 * 0.9, 15.7 * 1.1)}
AXIS_NAMES = {tuple(v.astype(int)): n for n, v in SIGNED_AXES.items()}


@dataclass
class FrameCandidate:
    """One whole reconstruction the capture search runs: a chain, Σ_B's origin, arm-b's mount in case A and the
    EE frame C_E, with its figures at Θ0 (EE-to-handle angles [°] and distances [m], σ_min(J_m))."""

    origin: str
    chain: Candidate
    mount_b: np.ndarray
    ee_rotation: np.ndarray
    angle_a: float
    angle_b: float
    err_a: float
    err_b: float
    smin: float

    @property
    def alignment(self) -> float:
        """The alignment criterion: the larger EE-to-handle angle at Θ0 [°] (smaller is better)."""
        return max(self.angle_a, self.angle_b)

    @property
    def axes_label(self) -> str:
        """The joint axes as text, e.g. ``+x,+z,-z,-x,+y,+x``."""
        return ",".join(AXIS_NAMES.get(tuple(np.round(k).astype(int)), "?") for k in self.chain.axes)

    def frames(self) -> Frames:
        """The candidate as the model's `Frames`, which a `RunConfig` (``frames=``) runs."""
        return Frames(tuple(np.array(k, float) for k in self.chain.axes),
                      tuple(np.array(m, float) for m in self.chain.rotations),
                      np.array(self.chain.mount, float), np.array(self.mount_b, float),
                      np.array(self.ee_rotation, float), np.array(ORIGINS[self.origin], float))


def puma_and_smin(cand: Candidate, theta: np.ndarray) -> tuple[bool, float]:
    """Whether a chain has the PUMA axis pattern, and σ_min(J_m) of arm-a at ``theta`` (the same for arm-b: the
    same chain mounted elsewhere is a rigid motion of it)."""
    pe, ps, ks, _ = chain(BASE_B0, cand, theta)
    dots = [abs(ks[i] @ ks[i + 1]) for i in range(5)]
    puma = dots[0] < 1e-9 and abs(dots[1] - 1) < 1e-9 and all(d < 1e-9 for d in dots[2:])
    J = np.vstack([np.cross(ks, pe - ps).T, ks.T])
    return puma, float(np.linalg.svd(J, compute_uv=False)[-1])


def capture_candidates(theta: np.ndarray, radius: float, smin_min: float, origins: list[str]
                       ) -> list[FrameCandidate]:
    """Every plausible reconstruction, best alignment first: PUMA chains of families S and P with both EEs within
    ``radius`` of their handles and σ_min(J_m) > ``smin_min`` at ``theta``, per origin, arm-b mount and C_E; the
    twins that differ only in k̂_1's sign are left out (θ_1 = 0 at Θ0: the same arm)."""
    assert abs(theta[0]) < 1e-12, "the k̂_1 twins are the same arm only where θ_1 = 0"
    out = []
    for origin in origins:
        handles = {k: v + ORIGINS[origin] for k, v in HANDLE_POSITIONS.items()}
        for gen in (candidates_s, candidates_p):
            for err_a, c in gen(theta, radius, handles["a"]):
                if float(np.sum(c.axes[0])) < 0:  # the twin with k̂_1 positive is the one kept
                    continue
                puma, smin = puma_and_smin(c, theta)
                if not puma or smin <= smin_min:
                    continue
                A6a = chain(BASE_B0, c, theta)[3]
                for mb in ALL24:
                    pe_b, _, _, A6b = chain(MOUNT_POSITION_B_DUAL, Candidate(c.family, mb, c.rotations, c.axes, ""),
                                            theta)
                    err_b = float(np.linalg.norm(pe_b - handles["b"]))
                    if err_b >= radius:
                        continue
                    for CE in ALL24:
                        ang_a = float(np.rad2deg(np.linalg.norm(Rotation.from_matrix(A6a @ CE).as_rotvec())))
                        ang_b = float(np.rad2deg(np.linalg.norm(Rotation.from_matrix(A6b @ CE).as_rotvec())))
                        out.append(FrameCandidate(origin, c, mb, CE, ang_a, ang_b, err_a, err_b, smin))
    out.sort(key=lambda fc: (fc.alignment, fc.origin, fc.axes_label))
    return out


def run_cases(frames: Frames, t_max_s: float) -> dict[str, Any]:
    """Case A (dual) and case B (balance) of one reconstruction, lockstep, the default gains, no plots: the
    figures the done-when names (capture times, the critical arm, case A's ``base_attitude_change_deg``: at
    capture, or at the run's end without one) and each run's outcome (``captured``, ``no_capture``, ``fault_stop``)."""
    from dualarm_hil.system.config import RunConfig
    from dualarm_hil.system.lockstep_run import run_capture

    a = run_capture(RunConfig(case="dual", frames=frames, t_max_s=t_max_s), plots=False).summary
    b = run_capture(RunConfig(case="balance", frames=frames, t_max_s=t_max_s), plots=False).summary
    att = a.get("base_attitude_change_deg")
    return {"outcome_a": a["outcome"], "end_a_s": a["sim_time_s"], "capture_a_s": a["capture_time_s"],
            "in_box_a_s": a["capture_analysis"]["in_box_time_by_arm_s"],
            "critical_arm_a": a["capture_analysis"]["critical_arm"],
            "attitude_a_zyx_deg": att, "attitude_a_deg": None if att is None else float(np.linalg.norm(att)),
            "outcome_b": b["outcome"], "end_b_s": b["sim_time_s"], "capture_b_s": b["capture_time_s"]}


def in_band(name: str, value: float | None) -> bool:
    """Whether a figure lies in its done-when band (`BANDS`); a run without capture never does."""
    lo, hi = BANDS[name]
    return value is not None and lo <= value <= hi


def judge(row: dict[str, Any]) -> dict[str, Any]:
    """Set a row's ``meets`` (each band) and ``meets_all``. The attitude band counts only with a case-A capture:
    the done-when's figure is the change at capture, and without one the summary's is the change at t_max."""
    row["meets"] = {k: in_band(k, row[k]) and (k != "attitude_a_deg" or row["capture_a_s"] is not None)
                    for k in BANDS}
    row["meets_all"] = all(row["meets"].values())
    return row


def capture_row(rank: int, fc: FrameCandidate, res: dict[str, Any], named: dict[str, Frames]) -> dict[str, Any]:
    """One row of the capture table: the candidate, its runs and the bands it meets."""
    frames = fc.frames()
    row = {"rank": rank, "origin": fc.origin, "family": fc.chain.family, "axes": fc.axes_label,
           "mount_a": fmt_rot(fc.chain.mount), "mount_b": fmt_rot(fc.mount_b), "ee_rotation": fmt_rot(fc.ee_rotation),
           "label": fc.chain.label, "angle_a_deg": fc.angle_a, "angle_b_deg": fc.angle_b, "err_a_m": fc.err_a,
           "err_b_m": fc.err_b, "smin": fc.smin, "named": next((n for n, f in named.items() if f == frames), None),
           **res}
    return judge(row)


def _fmt_s(v: float | None, outcome: str) -> str:
    """A capture time, or why there is none: ``  none`` (no capture by t_max), ``  stop`` (a fault stop), …"""
    if v is not None:
        return f"{v:6.2f}"
    return {"no_capture": "  none", "fault_stop": "  stop"}.get(outcome, f"{outcome[:6]:>6}")


def fmt_capture_row(row: dict[str, Any]) -> str:
    """A table line: rank, origin, axes, C_E, Θ0 angles, case A capture (critical arm) and attitude, case B capture,
    the bands met (A° A s B s, ✓/✗) and the name where the candidate is a named reconstruction."""
    ok = "".join("✓" if row["meets"][k] else "✗" for k in BANDS)
    att = "  none" if row["attitude_a_deg"] is None else f"{row['attitude_a_deg']:5.2f}°"
    crit = row["critical_arm_a"] or "-"
    name = f"  = {row['named']}" if row["named"] else ""
    return (f"{row['rank']:4d} {row['origin']:5} {row['axes']:17} a{row['mount_a']} b{row['mount_b']} "
            f"C_E={row['ee_rotation']} {row['angle_a_deg']:5.1f}° {row['angle_b_deg']:5.1f}° "
            f"A {_fmt_s(row['capture_a_s'], row['outcome_a'])} s ({crit}) {att}  "
            f"B {_fmt_s(row['capture_b_s'], row['outcome_b'])} s  {ok}{name}")


def capture_search(theta: np.ndarray, radius: float, origins: list[str], top: int | None, smin_min: float,
                   t_max_s: float, workers: int, json_path: str | None) -> list[dict[str, Any]]:
    """Run the capture of every plausible reconstruction (`capture_candidates`), or of the best ``top`` by the
    alignment criterion; print a line per candidate as it finishes, then the table sorted by rank."""
    from dualarm_hil.robot.params import FRAMES

    t0 = time.monotonic()
    cands = capture_candidates(theta, radius, smin_min, origins)
    n_chains = len({(fc.origin, fc.chain.label, fmt_rot(fc.chain.mount)) for fc in cands})
    by_origin = {o: sum(fc.origin == o for fc in cands) for o in origins}
    print(f"{len(cands)} candidates ({n_chains} PUMA chains × arm-b mounts × 24 C_E; σ_min(J_m) > {smin_min}, both "
          f"EEs within {radius * 100:.0f} cm; k̂_1 twins left out) by origin: {by_origin} "
          f"({time.monotonic() - t0:.0f} s)", flush=True)
    run = cands if top is None else cands[:top]
    if top is not None and top < len(cands):
        print(f"running the best {len(run)} by the alignment criterion (max EE-to-handle angle at Θ0 "
              f"≤ {run[-1].alignment:.1f}°)", flush=True)
    print(f"case A and B lockstep, K = default, t_max {t_max_s:g} s, {workers} worker(s); bands: "
          + ", ".join(f"{k} [{lo:.2f}, {hi:.2f}]" for k, (lo, hi) in BANDS.items()), flush=True)
    rows: list[dict[str, Any]] = []
    jobs = [(i + 1, fc) for i, fc in enumerate(run)]

    def save(complete: bool) -> None:
        """The rows so far to ``json_path`` (after every candidate: an interrupted search keeps what it ran)."""
        if json_path:
            with open(json_path, "w") as fh:
                json.dump({"candidates": len(cands), "run": len(rows), "complete": complete,
                           "wall_s": time.monotonic() - t0, "t_max_s": t_max_s, "smin_min": smin_min,
                           "radius_m": radius, "origins": origins, "bands": BANDS,
                           "rows": sorted(rows, key=lambda r: r["rank"])}, fh, indent=1)

    def done(rank: int, fc: FrameCandidate, res: dict[str, Any]) -> None:
        rows.append(capture_row(rank, fc, res, FRAMES))
        print(f"[{len(rows):3d}/{len(jobs)} {time.monotonic() - t0:5.0f} s] {fmt_capture_row(rows[-1])}", flush=True)
        save(complete=False)

    if workers <= 1:
        for rank, fc in jobs:
            done(rank, fc, run_cases(fc.frames(), t_max_s))
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = [(rank, fc, pool.submit(run_cases, fc.frames(), t_max_s)) for rank, fc in jobs]
            for rank, fc, fut in futures:
                done(rank, fc, fut.result())
    rows.sort(key=lambda r: r["rank"])
    wall = time.monotonic() - t0
    print(f"\ncapture search: {len(rows)} candidates run in {wall:.0f} s")
    print_capture_table(rows)
    save(complete=True)
    return rows


#: What `print_capture_table` reads from each row of a ``--json`` file.
ROW_KEYS = ("rank", "origin", "axes", "mount_a", "mount_b", "ee_rotation", "angle_a_deg", "angle_b_deg", "named",
            "capture_a_s", "outcome_a", "critical_arm_a", "attitude_a_deg", "capture_b_s", "outcome_b")


def print_capture_table(rows: list[dict[str, Any]]) -> None:
    """The table of a capture search, by rank, and how many candidates meet each band and all three."""
    print("rank by max EE-to-handle angle at Θ0; case A: capture (critical arm), base attitude change at capture "
          "(at t_max without one); case B: capture; bands met ✓/✗: case A attitude, case A capture, case B capture")
    for row in rows:
        print(fmt_capture_row(judge(row)))
    meets = [r for r in rows if r["meets_all"]]
    print(f"{len(meets)} candidate(s) meet all three bands" + (": ranks " + ", ".join(str(r["rank"]) for r in meets)
                                                              if meets else ""))
    for k in BANDS:
        print(f"  {k}: {sum(r['meets'][k] for r in rows)} in band")
    print(f"  case A captured by t_max: {sum(r['capture_a_s'] is not None for r in rows)}, case B: "
          f"{sum(r['capture_b_s'] is not None for r in rows)}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--top", type=int, default=None,
                    help="rows to print per family (10); with --criterion capture: run only the best N (all)")
    ap.add_argument("--radius", type=float, default=0.06, help="keep candidates whose EE-a is this close [m]")
    ap.add_argument("--criterion", choices=("position", "alignment", "capture"), default="position",
                    help="position: the 2026-12 ranking (PUMA axes, then EE distances); alignment: issue 14's; "
                         "capture: run case A and B for every plausible reconstruction")
    ap.add_argument("--origin", choices=(*ORIGINS, "all"), default="cm",
                    help="Σ_B's origin for --criterion alignment: the base CM, or ±a_0 from it [cm]")
    ap.add_argument("--offsets", action="store_true",
                    help="with --criterion alignment: PUMA chains with 90° joint offsets, arm-a alone (slow)")
    ap.add_argument("--smin", type=float, default=0.05,
                    help="with --criterion capture: keep chains with σ_min(J_m) at Θ0 above this")
    ap.add_argument("--t-max", type=float, default=30.0,
                    help="with --criterion capture: each run's t_max [s] (30: past every done-when band)")
    ap.add_argument("--workers", type=int, default=1, help="with --criterion capture: worker processes")
    ap.add_argument("--json", metavar="FILE", help="with --criterion capture: write the rows to FILE")
    ap.add_argument("--table", metavar="FILE", help="print the table of a --criterion capture --json FILE again "
                                                   "(nothing is run)")
    args = ap.parse_args()
    for name, ok in (("--top", args.top is None or args.top >= 1), ("--radius", args.radius > 0),
                     ("--smin", args.smin >= 0), ("--t-max", 0 < args.t_max <= 86400),
                     ("--workers", args.workers >= 1)):
        if not ok:
            ap.error(f"{name} out of range: {getattr(args, name[2:].replace('-', '_'))!r}")
    if args.table:
        try:
            with open(args.table) as fh:
                rows = json.load(fh)["rows"]
            missing = {k for row in rows for k in ROW_KEYS if k not in row}
            if missing:
                raise KeyError(", ".join(sorted(missing)))
        except (OSError, ValueError, KeyError, TypeError) as exc:
            ap.error(f"--table {args.table!r}: not a capture search's --json file ({type(exc).__name__}: {exc})")
        print_capture_table(rows)
        return
    theta = np.deg2rad(THETA0_DEG)
    origins = list(ORIGINS) if args.origin == "all" else [args.origin]
    if args.criterion == "capture":
        capture_search(theta, args.radius, origins, args.top, args.smin, args.t_max, args.workers, args.json)
        return
    if args.top is None:
        args.top = 10
    if args.criterion == "alignment" and args.offsets:
        offset_search(theta, args.radius, list(ORIGINS) if args.origin == "all" else [args.origin], args.top)
        return
    if args.criterion == "alignment":
        alignment_search(theta, args.radius, list(ORIGINS) if args.origin == "all" else [args.origin], args.top)
        return
    for family, gen in (("S", candidates_s), ("P", candidates_p)):
        cands = gen(theta, args.radius)
        scored = [(score(e, c, theta), c) for e, c in cands]
        scored.sort(key=lambda sc: (not sc[0]["puma"], sc[0]["err"] + sc[0]["b_err"]))
        n_puma = sum(s["puma"] for s, _ in scored)
        print(f"family {family}: {len(cands)} candidates within {args.radius * 100:.0f} cm, {n_puma} with PUMA axes")
        for s, c in scored[: args.top]:
            print(
                f"  err_a={s['err'] * 100:5.2f}cm err_b={s['b_err'] * 100:5.2f}cm puma={s['puma']!s:5} "
                f"σmin(J_m)={s['smin']:.3f} angle_a={s['ee_angle']:5.1f}° angle_b={s['b_angle']:5.1f}° "
                f"mount_a={fmt_rot(c.mount)} mount_b={fmt_rot(s['b_mount'])} {c.label} C_E={fmt_rot(s['CE'])}"
            )


if __name__ == "__main__":
    main()
