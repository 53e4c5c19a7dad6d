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
Run: python3 tools/joint_axes_search.py [--top N] [--radius M] [--criterion position|alignment]
     [--origin cm|paf+|paf-|all] [--offsets]
"""

from __future__ import annotations

import argparse
import itertools
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from dualarm_hil.robot.params import BASE_A0, BASE_B0, HANDLE_POSITIONS, LINKS, MOUNT_POSITION_B_DUAL, THETA0_DEG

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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--top", type=int, default=10, help="rows to print per family")
    ap.add_argument("--radius", type=float, default=0.06, help="keep candidates whose EE-a is this close [m]")
    ap.add_argument("--criterion", choices=("position", "alignment"), default="position",
                    help="position: the 2026-12 ranking (PUMA axes, then EE distances); alignment: issue 14's")
    ap.add_argument("--origin", choices=(*ORIGINS, "all"), default="cm",
                    help="Σ_B's origin for --criterion alignment: the base CM, or ±a_0 from it [cm]")
    ap.add_argument("--offsets", action="store_true",
                    help="with --criterion alignment: PUMA chains with 90° joint offsets, arm-a alone (slow)")
    args = ap.parse_args()
    theta = np.deg2rad(THETA0_DEG)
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
