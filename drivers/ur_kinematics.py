"""Universal Robots e-Series arms as kinematic models: forward and inverse kinematics from the published DH
parameters, every analytic IK solution, joint limits and the singularities that matter to a trial. The
rehearsal arm (`kinematic`), the simulated UR and the ur-rtde driver's pre-checks all use it, so a dry run
refuses what the real arm would refuse.

DH (Universal Robots' own table, standard convention): link i is Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i), with
a = (0, a2, a3, 0, 0, 0), d = (d1, 0, 0, d4, d5, d6), alpha = (pi/2, 0, 0, pi/2, -pi/2, 0). The chain ends at
the tool flange; the TCP is the flange times the tool's offset (`T_flange_tcp`). The analytic solution is
the usual one for this geometry (three intersecting wrist axes are not needed: the UR wrist is solved in
closed form from the flange pose), giving up to eight (shoulder left/right, wrist up/down, elbow up/down).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

JOINTS = ("base", "shoulder", "elbow", "wrist 1", "wrist 2", "wrist 3")
TWO_PI = 2.0 * math.pi
# A UR's home turned to face +x (the side of the base the cells' workspaces lie on): upper arm up, forearm
# forward, the tool pointing straight down.
HOME_JOINTS = (3.14159, -1.5708, 1.5708, -1.5708, -1.5708, 0.0)


@dataclass(frozen=True)
class URModel:
    """One UR model: DH lengths (m), joint limits (rad), joint speed limits (rad/s), its reach (m)."""

    name: str
    d1: float
    a2: float
    a3: float
    d4: float
    d5: float
    d6: float
    reach: float
    max_joint_speed: tuple[float, ...]
    lower: tuple[float, ...] = (-TWO_PI,) * 6
    upper: tuple[float, ...] = (TWO_PI,) * 6
    # the elbow cannot fold through the upper arm: +-pi (the controller's own limit is +-2 pi)
    elbow_limit: float = math.pi
    # home: upper arm up, forearm forward, the tool pointing straight down
    home: tuple[float, ...] = field(default=(0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0))

    @property
    def dh(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(a, d, alpha) of the six links."""
        a = np.array([0.0, self.a2, self.a3, 0.0, 0.0, 0.0])
        d = np.array([self.d1, 0.0, 0.0, self.d4, self.d5, self.d6])
        alpha = np.array([math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0])
        return a, d, alpha

    def limits(self) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = np.array(self.lower, float), np.array(self.upper, float)
        lo[2], hi[2] = max(lo[2], -self.elbow_limit), min(hi[2], self.elbow_limit)
        return lo, hi


_DEG = math.pi / 180.0
# Universal Robots' published DH parameters (m), reach (m) and joint speeds (deg/s) of the e-Series.
UR_MODELS: dict[str, URModel] = {
    "ur3e": URModel("ur3e", 0.15185, -0.24355, -0.2132, 0.13105, 0.08535, 0.0921, 0.50, (180, 180, 180, 360, 360, 360)),
    "ur5e": URModel("ur5e", 0.1625, -0.425, -0.3922, 0.1333, 0.0997, 0.0996, 0.85, (180,) * 6),
    "ur10e": URModel(
        "ur10e", 0.1807, -0.6127, -0.57155, 0.17415, 0.11985, 0.11655, 1.30, (120, 120, 180, 180, 180, 180)
    ),
    "ur16e": URModel("ur16e", 0.1807, -0.4784, -0.36, 0.17415, 0.11985, 0.11655, 0.90, (120, 120, 180, 180, 180, 180)),
}
UR_MODELS = {
    k: URModel(**{**vars(m), "max_joint_speed": tuple(v * _DEG for v in m.max_joint_speed)})
    for k, m in UR_MODELS.items()
}


def _link(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
    return np.array(
        [[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0.0, sa, ca, d], [0.0, 0.0, 0.0, 1.0]]
    )


def link_frames(model: URModel, q) -> list[np.ndarray]:
    """T_base_link_i for i = 1..6 (the last is the flange)."""
    a, d, alpha = model.dh
    T = np.eye(4)
    out = []
    for i in range(6):
        T = T @ _link(float(q[i]), d[i], a[i], alpha[i])
        out.append(T)
    return out


def forward(model: URModel, q) -> np.ndarray:
    """T_base_flange at joint angles q (rad)."""
    return link_frames(model, q)[-1]


def inverse(model: URModel, T_base_flange: np.ndarray) -> np.ndarray:
    """Every analytic solution (k, 6) for the flange pose, each angle in (-pi, pi]; (0, 6) when the pose is out
    of reach. Solutions at a wrist singularity (sin q5 = 0) keep q6 = 0."""
    a, d, _ = model.dh
    T = np.asarray(T_base_flange, float)
    p05 = T[:3, 3] - d[5] * T[:3, 2]  # the wrist centre
    r = math.hypot(p05[0], p05[1])
    if r < abs(d[3]) - 1e-12:  # the wrist centre inside the cylinder the shoulder offset sweeps
        return np.zeros((0, 6))
    psi = math.atan2(p05[1], p05[0])
    phi = math.acos(min(1.0, d[3] / r)) if r > 0 else 0.0
    out = []
    for q1 in (psi + phi + math.pi / 2, psi - phi + math.pi / 2):
        s1, c1 = math.sin(q1), math.cos(q1)
        c5 = (T[0, 3] * s1 - T[1, 3] * c1 - d[3]) / d[5]
        if abs(c5) > 1.0 + 1e-9:
            continue
        base5 = math.acos(max(-1.0, min(1.0, c5)))
        for q5 in (base5, -base5):
            s5 = math.sin(q5)
            # the sixth joint from the flange's x and y axes seen along the shoulder's axis; (xs, ys) shrink
            # with sin q5, their angle does not (only at the singularity itself is q6 free: taken as 0)
            xs, ys = T[0, 0] * s1 - T[1, 0] * c1, T[0, 1] * s1 - T[1, 1] * c1
            sign = 1.0 if s5 >= 0 else -1.0
            q6 = 0.0 if math.hypot(xs, ys) < 1e-12 else math.atan2(-ys * sign, xs * sign)
            T01 = _link(q1, d[0], a[0], math.pi / 2)
            T45 = _link(q5, d[4], a[4], -math.pi / 2)
            T56 = _link(q6, d[5], a[5], 0.0)
            T14 = np.linalg.inv(T01) @ T @ np.linalg.inv(T45 @ T56)
            px, py = T14[0, 3], T14[1, 3]
            c3 = (px * px + py * py - a[1] ** 2 - a[2] ** 2) / (2 * a[1] * a[2])
            if abs(c3) > 1.0 + 1e-9:
                continue
            base3 = math.acos(max(-1.0, min(1.0, c3)))
            for q3 in (base3, -base3):
                q2 = math.atan2(py, px) - math.atan2(a[2] * math.sin(q3), a[1] + a[2] * math.cos(q3))
                T13 = _link(q2, d[1], a[1], 0.0) @ _link(q3, d[2], a[2], 0.0)
                T34 = np.linalg.inv(T13) @ T14
                q4 = math.atan2(T34[1, 0], T34[0, 0])
                out.append([q1, q2, q3, q4, q5, q6])
    if not out:
        return np.zeros((0, 6))
    sols = np.array(out)
    sols = (sols + math.pi) % TWO_PI - math.pi
    sols[np.isclose(sols, -math.pi)] = math.pi
    keep = [s for s in sols if np.allclose(forward(model, s), T, atol=1e-6)]
    return np.array(keep).reshape(-1, 6)


@dataclass(frozen=True)
class Solution:
    """A chosen joint vector, or why there is none (`why`, naming the joint and the limit)."""

    q: np.ndarray | None
    why: str = ""


def wrap_near(q: np.ndarray, ref: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray | None, int]:
    """`q` with each angle moved by whole turns to lie nearest `ref` within [lo, hi], and -1; or (None, the
    first joint that no turn brings within its limits)."""
    out = np.empty(6)
    for i in range(6):
        k = np.round((ref[i] - q[i]) / TWO_PI)
        cands = [q[i] + (k + j) * TWO_PI for j in (-1, 0, 1)]
        cands = [c for c in cands if lo[i] - 1e-9 <= c <= hi[i] + 1e-9]
        if not cands:
            return None, i
        out[i] = min(cands, key=lambda c: abs(c - ref[i]))
    return out, -1


def singularity(model: URModel, q, wrist_margin: float, shoulder_margin: float, elbow_margin: float) -> str:
    """Why joint vector q is too near a singularity ("" if it is not): the wrist (sin q5 near 0: wrists 1 and
    3 aligned), the shoulder (the wrist centre near the base's axis) or the elbow (the arm stretched out)."""
    if abs(math.sin(q[4])) < math.sin(wrist_margin):
        return f"wrist 2 at {math.degrees(q[4]):.1f} deg, within {math.degrees(wrist_margin):.0f} deg of the wrist singularity"
    if abs(math.sin(q[2])) < math.sin(elbow_margin):
        return f"elbow at {math.degrees(q[2]):.1f} deg, within {math.degrees(elbow_margin):.0f} deg of the arm stretched out"
    a, d, _ = model.dh
    wrist = link_frames(model, q)[3][:3, 3]
    if math.hypot(wrist[0], wrist[1]) < shoulder_margin:
        return f"the wrist within {shoulder_margin:.2f} m of the base's axis (shoulder singularity)"
    return ""


def solve(
    model: URModel,
    T_base_flange: np.ndarray,
    q_ref,
    wrist_margin: float = math.radians(5.0),
    shoulder_margin: float = 0.05,
    elbow_margin: float = math.radians(3.0),
) -> Solution:
    """The IK solution nearest `q_ref` (the arm's current joints) within the joint limits and clear of the
    singularities; else the reason, naming the joint and the limit that refused the best candidate."""
    T = np.asarray(T_base_flange, float)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        return Solution(None, "the pose is not a finite 4x4 matrix")
    sols = inverse(model, T)
    if len(sols) == 0:
        wrist = T[:3, 3] - model.d6 * T[:3, 2]
        r = math.hypot(wrist[0], wrist[1])
        if r < model.d4:
            return Solution(
                None,
                f"too near the base's axis: the wrist {r:.3f} m from it, within the {model.name}'s shoulder offset "
                f"({model.d4:.3f} m)",
            )
        dist = float(np.linalg.norm(T[:3, 3] - [0.0, 0.0, model.d1]))
        return Solution(
            None,
            f"out of the {model.name}'s reach (the flange {dist:.3f} m from the shoulder, the tool turned this "
            f"way; its published reach is {model.reach:.2f} m)",
        )
    ref = np.asarray(q_ref, float)
    lo, hi = model.limits()
    # nearest first (each angle's distance to the reference modulo a turn): the first refusal is the one of
    # the motion the arm would have made
    sols = sols[np.argsort([np.abs((s - ref + math.pi) % TWO_PI - math.pi).max() for s in sols], kind="stable")]
    best, reasons = None, []
    for s in sols:
        q, i = wrap_near(s, ref, lo, hi)
        if q is None:
            reasons.append(
                f"{JOINTS[i]} at {math.degrees(s[i]):.1f} deg, beyond its limits "
                f"[{math.degrees(lo[i]):.0f}, {math.degrees(hi[i]):.0f}] deg"
            )
            continue
        why = singularity(model, q, wrist_margin, shoulder_margin, elbow_margin)
        if why:
            reasons.append(why)
            continue
        if best is None or np.abs(q - ref).max() < np.abs(best - ref).max():
            best = q
    if best is None:
        return Solution(None, reasons[0] if reasons else "no solution")
    return Solution(best)


def solve_tcp(
    model: URModel, T_flange_tcp: np.ndarray, T_base_tcp: np.ndarray, q_ref, wrist_margin: float = math.radians(5.0)
) -> Solution:
    """`solve` for a TCP pose: the flange where the tool's offset puts the TCP at `T_base_tcp`."""
    return solve(model, np.asarray(T_base_tcp, float) @ np.linalg.inv(T_flange_tcp), q_ref, wrist_margin)


def beyond_limits(model: URModel, q) -> str:
    """The first joint of `q` beyond the model's limits, named with the limits ("" when all are within)."""
    lo, hi = model.limits()
    for i, v in enumerate(q):
        if not lo[i] <= v <= hi[i]:
            return (
                f"{JOINTS[i]} {math.degrees(v):.1f} deg is beyond its limits "
                f"[{math.degrees(lo[i]):.0f}, {math.degrees(hi[i]):.0f}] deg"
            )
    return ""


def check_line(
    model: URModel,
    T_flange_tcp: np.ndarray,
    q0: np.ndarray,
    T1: np.ndarray,
    wrist_margin: float = math.radians(5.0),
    step: float = 0.01,
    step_angle: float = math.radians(2.0),
    max_jump: float = math.radians(30.0),
) -> tuple[np.ndarray | None, str, list[np.ndarray]]:
    """A straight TCP line from FK(q0) to T1, solved every `step` m (and `step_angle`), each solution near the
    last: (the joints at its end, "", the TCP positions along it), or (None, why, []) where a step leaves the
    reach or the limits or needs a joint to swing more than `max_jump` (a singularity on the line, where the
    real arm would flip)."""
    from scipy.spatial.transform import Rotation, Slerp

    T_tcp_flange = np.linalg.inv(T_flange_tcp)
    T0 = forward(model, q0) @ T_flange_tcp
    T1 = np.asarray(T1, float)
    angle = Rotation.from_matrix(T0[:3, :3] @ T1[:3, :3].T).magnitude()
    n = int(max(1, math.ceil(np.linalg.norm(T1[:3, 3] - T0[:3, 3]) / step), math.ceil(angle / step_angle)))
    slerp = Slerp([0.0, 1.0], Rotation.from_matrix([T0[:3, :3], T1[:3, :3]]))
    q, path = np.asarray(q0, float).copy(), []
    for k in range(1, n + 1):
        s = k / n
        T = np.eye(4)
        T[:3, :3] = slerp([s]).as_matrix()[0]
        T[:3, 3] = (1 - s) * T0[:3, 3] + s * T1[:3, 3]
        sol = solve(model, T @ T_tcp_flange, q, wrist_margin)
        if sol.q is None:
            return None, f"the line leaves the arm's range {100 * s:.0f}% of the way: {sol.why}", []
        if np.abs(sol.q - q).max() > max_jump:
            j = int(np.argmax(np.abs(sol.q - q)))
            return (
                None,
                f"the line needs a {JOINTS[j]} swing of {math.degrees(abs(sol.q[j] - q[j])):.0f} deg "
                f"{100 * s:.0f}% of the way (a singularity on the line)",
                [],
            )
        q = sol.q
        path.append(T[:3, 3].copy())
    return q, "", path


def check_sequence(
    model: URModel,
    T_flange_tcp: np.ndarray,
    q0: np.ndarray,
    motions,
    home: np.ndarray | None,
    wrist_margin: float = math.radians(5.0),
) -> str:
    """Follow the joints from q0 through `motions` (targo.drivers.base.Motion): a joint move takes the IK
    solution nearest the joints before it, a straight line is checked along its length (`check_line`), home
    goes to `home`. "stage: why" for the first that the arm cannot make, "" when it can make them all."""
    T_tcp_flange = np.linalg.inv(T_flange_tcp)
    q = np.asarray(q0, float)
    for m in motions:
        if m.kind == "home":
            if home is None:
                return f"{m.stage}: the arm has no home joints"
            q = np.asarray(home, float)
            continue
        if m.kind in ("line", "line-or-joint"):
            q_end, why, _ = check_line(model, T_flange_tcp, q, m.T, wrist_margin)
            if q_end is not None:
                q = q_end
                continue
            if m.kind == "line":
                return f"{m.stage}: {why}"
        sol = solve(model, np.asarray(m.T, float) @ T_tcp_flange, q, wrist_margin)
        if sol.q is None:
            return f"{m.stage}: {sol.why}"
        q = sol.q
    return ""


def urdf(
    model: URModel, T_flange_tcp: np.ndarray | None = None, radius: float = 0.045, tool: str = "", extra: str = ""
) -> str:
    """A URDF of the arm from its DH table: one revolute joint about each link's z, capsule-like cylinder
    links along each DH offset (collisions and inertia, not looks), and a fixed `tcp` link. `tool`: collision
    elements of the tcp link (a hand's palm, in the TCP frame); `extra`: more links and joints (its fingers)."""
    a, d, alpha = model.dh
    lo, hi = model.limits()
    links = [
        '<link name="base"><inertial><mass value="4"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>'
    ]
    joints = []
    parent, origin = "base", np.eye(4)
    for i in range(6):
        name = f"link{i + 1}"
        xyz, rpy = _xyz_rpy(origin)
        joints.append(
            f'<joint name="joint{i + 1}" type="revolute"><parent link="{parent}"/><child link="{name}"/>'
            f'<origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="0 0 1"/>'
            f'<limit lower="{lo[i]:.6f}" upper="{hi[i]:.6f}" effort="150" velocity="{model.max_joint_speed[i]:.4f}"/></joint>'
        )
        # the link's body: from the joint along its constant part Tz(d) Tx(a) (in the joint's own frame)
        geom = ""
        for seg_start, seg_end in (((0, 0, 0), (0, 0, d[i])), ((0, 0, d[i]), (a[i], 0, d[i]))):
            length = float(np.linalg.norm(np.subtract(seg_end, seg_start)))
            if length < 1e-6:
                continue
            mid = (np.add(seg_start, seg_end)) / 2
            axis = np.subtract(seg_end, seg_start) / length
            seg_rpy = "0 0 0" if abs(axis[2]) > 0.5 else "0 1.5707963 0"
            geom += (
                f'<collision><origin xyz="{mid[0]:.6f} {mid[1]:.6f} {mid[2]:.6f}" rpy="{seg_rpy}"/>'
                f'<geometry><cylinder radius="{radius * (0.8 if i >= 3 else 1.0):.4f}" length="{length:.6f}"/></geometry></collision>'
            )
        links.append(
            f'<link name="{name}"><inertial><mass value="{max(0.5, 3.0 - 0.5 * i):.2f}"/>'
            '<inertia ixx="0.005" iyy="0.005" izz="0.005" ixy="0" ixz="0" iyz="0"/></inertial>' + geom + "</link>"
        )
        parent = name
        c_alpha, s_alpha = math.cos(alpha[i]), math.sin(alpha[i])
        origin = np.array([[1, 0, 0, a[i]], [0, c_alpha, -s_alpha, 0], [0, s_alpha, c_alpha, d[i]], [0, 0, 0, 1.0]])
    xyz, rpy = _xyz_rpy(origin)
    links.append(
        '<link name="flange"><inertial><mass value="0.01"/><inertia ixx="1e-5" iyy="1e-5" izz="1e-5" ixy="0" ixz="0" iyz="0"/></inertial></link>'
    )
    joints.append(
        f'<joint name="flange" type="fixed"><parent link="link6"/><child link="flange"/><origin xyz="{xyz}" rpy="{rpy}"/></joint>'
    )
    xyz, rpy = _xyz_rpy(np.eye(4) if T_flange_tcp is None else T_flange_tcp)
    links.append(
        '<link name="tcp"><inertial><mass value="0.3"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>'
        + tool
        + "</link>"
    )
    joints.append(
        f'<joint name="tcp" type="fixed"><parent link="flange"/><child link="tcp"/><origin xyz="{xyz}" rpy="{rpy}"/></joint>'
    )
    return f'<robot name="{model.name}">' + "".join(links) + "".join(joints) + extra + "</robot>"


def _xyz_rpy(T: np.ndarray) -> tuple[str, str]:
    from scipy.spatial.transform import Rotation

    x, y, z = T[:3, 3]
    r, p, yw = Rotation.from_matrix(T[:3, :3]).as_euler("xyz")
    return f"{x:.6f} {y:.6f} {z:.6f}", f"{r:.9f} {p:.9f} {yw:.9f}"
