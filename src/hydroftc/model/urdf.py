"""A serial chain of revolute joints from a URDF file, as a standard-DH `SerialArm`.

The chain runs from ``base_link`` (default: the tree's root) to ``tip_link`` (default: the
only leaf; the end effector point of (15) is the origin of that link's frame). Fixed joints
merge their child's inertia into the moving body above them; ``revolute`` and
``continuous`` joints are the chain's joints; any other joint type on the chain, or a
moving joint off it, is refused. The conversion is exact, not an approximation:

1. the world pose of every link at ``q = 0`` (URDF ``origin``: ``Rz(yaw) Ry(pitch) Rx(roll)``
   then the translation), and each joint's axis line (point, unit direction);
2. standard DH frames along the axis lines: ``z_k`` is joint k's axis (its positive
   direction, so the angles keep the URDF's sign), ``x_k`` the common normal from axis
   k-1 to axis k (its cross product where the axes intersect; through the previous origin
   where they are parallel, so that ``d_k = 0``), the last frame at the tip point with
   ``alpha = 0``; the first frame is the base frame of `ArmData` (on joint 1's axis);
3. DH parameters from consecutive frames, theta offsets so that ``q = 0`` is the URDF's
   zero configuration, and each body's mass, centre of mass and inertia moved into its DH
   frame.

Refused, with a message naming the joint or link: a joint type other than ``revolute``,
``continuous`` or ``fixed`` on the chain (prismatic, floating, planar), and a ``<mimic>``
joint on it; a link with mass
below a moving joint off the chain (a moving branch); a body moved by a chain joint without
mass (no ``<inertial>`` on it or on the links fixed to it); and on such a body a link with
``<inertial>`` but no ``<mass>``, a mass without ``<inertia>``, a zero inertia tensor with
a mass, a negative mass, or an inertia tensor that is no rigid body's (a negative principal
moment, the triangle inequality violated). A link without ``<inertial>`` is a massless
frame (e.g. a tool point), allowed where its body has mass from other links.

The result is checked: the DH chain's frame origins at ``q = 0`` must reproduce the axis
lines. ``tests/test_machines.py`` compares M, G and the tip position with pinocchio's own
URDF parser.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .arm import SerialArm

__all__ = ["UrdfChain", "load_urdf_chain"]

_EPS = 1e-9


@dataclass(frozen=True)
class UrdfChain:
    """A chain read from URDF: the arm (all joints active), joint names and limits (rad)."""

    arm: SerialArm
    joint_names: tuple[str, ...]
    lower: np.ndarray  # (N,) rad, -inf where the URDF gives none (continuous)
    upper: np.ndarray


def _floats(text: str | None, n: int, default: float = 0.0) -> np.ndarray:
    if text is None:
        return np.full(n, default)
    vals = np.array([float(v) for v in text.split()])
    if vals.shape != (n,):
        raise ValueError(f"expected {n} numbers, got {text!r}")
    return vals


def _rpy(r: float, p: float, y: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    Ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return Rz @ Ry @ Rx


def _origin(el) -> tuple[np.ndarray, np.ndarray]:
    o = el.find("origin") if el is not None else None
    if o is None:
        return np.eye(3), np.zeros(3)
    return _rpy(*_floats(o.get("rpy"), 3)), _floats(o.get("xyz"), 3)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _perp(v: np.ndarray) -> np.ndarray:
    """A unit vector perpendicular to v."""
    e = np.eye(3)[int(np.argmin(np.abs(v)))]
    return _unit(np.cross(v, e))


def _link_inertial(name: str, inertial, check: bool) -> tuple[float, np.ndarray]:
    """Mass and inertia tensor (about the COM, in the inertial frame) of a link's
    ``<inertial>``; with ``check`` (a link that moves with the chain) a missing ``<mass>``
    or ``<inertia>``, a zero inertia tensor with mass, and a tensor that is no rigid body's
    (negative principal moment, triangle inequality) are refused, naming the link."""
    el_m = inertial.find("mass")
    Ri = inertial.find("inertia")
    if el_m is None or el_m.get("value") is None:
        raise ValueError(f"urdf: link {name!r} has <inertial> without <mass value=...>")
    try:
        m = float(el_m.get("value"))
        vals = {k: float(Ri.get(k, 0.0)) if Ri is not None else 0.0
                for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")}
    except ValueError:
        raise ValueError(f"urdf: link {name!r}: <mass> and <inertia> must be numbers") from None
    Ic = np.array([[vals["ixx"], vals["ixy"], vals["ixz"]],
                   [vals["ixy"], vals["iyy"], vals["iyz"]],
                   [vals["ixz"], vals["iyz"], vals["izz"]]])
    if not (np.isfinite(m) and np.all(np.isfinite(Ic))):
        raise ValueError(f"urdf: link {name!r}: mass and inertia must be finite")
    if not check:
        return m, Ic
    if m < 0.0:
        raise ValueError(f"urdf: link {name!r} has a negative mass {m:g}")
    if m > 0.0 and Ri is None:
        raise ValueError(f"urdf: link {name!r} has a mass but no <inertia>: give its inertia "
                         "tensor (a link without one would see zero inertial torques)")
    if m > 0.0 and not np.any(Ic):
        raise ValueError(f"urdf: link {name!r} has a zero inertia tensor (mass {m:g} kg): give "
                         "its inertia (other tools silently take zero rotational inertia)")
    if m == 0.0 and np.any(Ic):
        raise ValueError(f"urdf: link {name!r} has an inertia tensor but zero mass")
    if m > 0.0:
        ev = np.linalg.eigvalsh(Ic)
        tol = 1e-12 * max(1.0, float(np.max(np.abs(ev))))
        if ev[0] < -tol:
            raise ValueError(f"urdf: link {name!r}: the inertia tensor is not positive "
                             f"semidefinite (principal moments {np.round(ev, 9).tolist()})")
        if ev[0] + ev[1] < ev[2] - tol:
            raise ValueError(f"urdf: link {name!r}: principal moments "
                             f"{np.round(ev, 9).tolist()} violate the triangle inequality "
                             "(not a rigid body)")
    return m, Ic


def load_urdf_chain(path: str | Path | None = None, *, text: str | None = None,
                    base_link: str | None = None, tip_link: str | None = None,
                    gravity=(0.0, 0.0, -9.81)) -> UrdfChain:
    """Read the chain ``base_link`` -> ``tip_link`` of a URDF file (or its ``text``)."""
    if text is None:
        try:
            text = Path(path).read_text()
        except OSError as err:
            raise ValueError(f"urdf: cannot read {str(path)!r} ({err.strerror})") from None
    try:
        root = ET.fromstring(text)
    except ET.ParseError as err:
        raise ValueError(f"urdf: not valid XML ({err})") from None
    links = {el.get("name"): el for el in root.findall("link")}
    joints = {}
    parent_joint = {}  # child link -> joint element
    for el in root.findall("joint"):
        name = el.get("name")
        child = el.find("child").get("link")
        joints[name] = el
        parent_joint[child] = el
    roots = [k for k in links if k not in parent_joint]
    base = base_link or (roots[0] if len(roots) == 1 else None)
    if base is None or base not in links:
        raise ValueError(f"urdf: base_link {base_link!r} not found (roots: {roots})")
    parents = {el.find("parent").get("link") for el in joints.values()}
    leaves = [k for k in links if k not in parents and k != base]
    tip = tip_link or (leaves[0] if len(leaves) == 1 else None)
    if tip is None or tip not in links:
        raise ValueError(f"urdf: tip_link {tip_link!r} not found or ambiguous "
                         f"(leaves: {sorted(leaves)}); name it")
    # the path base -> tip
    path_joints = []
    link = tip
    while link != base:
        if link not in parent_joint:
            raise ValueError(f"urdf: tip_link {tip!r} is not below base_link {base!r}")
        el = parent_joint[link]
        path_joints.append(el)
        link = el.find("parent").get("link")
    path_joints.reverse()
    chain = [el for el in path_joints if el.get("type") != "fixed"]
    for el in chain:
        if el.get("type") not in ("revolute", "continuous"):
            raise ValueError(f"urdf: joint {el.get('name')!r} is {el.get('type')!r}; only "
                             "revolute, continuous and fixed joints are supported")
    for el in chain:
        if el.find("mimic") is not None:
            raise ValueError(f"urdf: joint {el.get('name')!r} mimics another joint (no "
                             "independent DOF); mimic joints are not supported")
    if not chain:
        raise ValueError("urdf: no revolute joint between base_link and tip_link")
    chain_names = [el.get("name") for el in chain]

    # world poses at q = 0, and which moving body each link belongs to
    pose = {base: (np.eye(3), np.zeros(3))}
    body_of = {base: -1}
    order = [base]
    children: dict[str, list] = {}
    for el in joints.values():
        children.setdefault(el.find("parent").get("link"), []).append(el)
    k = 0
    while k < len(order):
        lk = order[k]
        k += 1
        for el in children.get(lk, []):
            child = el.find("child").get("link")
            R0, p0 = pose[lk]
            Rj, pj = _origin(el)
            pose[child] = (R0 @ Rj, R0 @ pj + p0)
            if el.get("type") == "fixed":
                body_of[child] = body_of[lk]
            elif el.get("name") in chain_names:
                body_of[child] = chain_names.index(el.get("name"))
            else:
                body_of[child] = None  # below a joint that is not part of the chain
            order.append(child)
    N = len(chain)
    axis_pt, axis_dir = [], []
    for el in chain:
        R0, p0 = pose[el.find("parent").get("link")]
        Rj, pj = _origin(el)
        ax = el.find("axis")
        a = _floats(ax.get("xyz") if ax is not None else None, 3)
        if ax is None:
            a = np.array([1.0, 0.0, 0.0])
        if np.linalg.norm(a) < _EPS:
            raise ValueError(f"urdf: joint {el.get('name')!r} has a zero axis")
        axis_pt.append(R0 @ pj + p0)
        axis_dir.append(_unit(R0 @ Rj @ a))
    tip_pt = pose[tip][1]

    # DH frames 0..N (frame k's z on joint k's axis)
    z = [None] * (N + 1)
    x = [None] * (N + 1)
    o = [None] * (N + 1)
    z[0], o[0] = axis_dir[0], axis_pt[0]
    for i in range(1, N + 1):
        za, oa = z[i - 1], o[i - 1]
        if i < N:
            zb, pb = axis_dir[i], axis_pt[i]
        else:
            zb, pb = za, tip_pt
        cr = np.cross(za, zb)
        if i < N and np.linalg.norm(cr) > 1e-9:
            # closest points of the two lines
            w = oa - pb
            b = za @ zb
            den = 1.0 - b * b
            t = (b * (zb @ w) - (za @ w)) / den
            s = ((zb @ w) - b * (za @ w)) / den
            pa, pbb = oa + t * za, pb + s * zb
            if np.linalg.norm(pbb - pa) > 1e-9:
                xi = _unit(pbb - pa)
            else:
                xi = _unit(cr)
            oi = pbb
        else:  # parallel axes (or the tip): through the previous origin, d = 0
            oi = pb + ((oa - pb) @ zb) * zb if i < N else pb
            r = oi - oa
            r = r - (r @ za) * za
            if np.linalg.norm(r) > 1e-9:
                xi = _unit(r)
            else:
                xi = x[i - 1] if x[i - 1] is not None else _perp(za)
        z[i], x[i], o[i] = zb, xi, oi
        if i == 1:
            x[0] = xi
    a = np.zeros(N)
    alpha = np.zeros(N)
    d = np.zeros(N)
    off = np.zeros(N)
    for i in range(N):
        za, xa, xb, zb = z[i], x[i], x[i + 1], z[i + 1]
        off[i] = np.arctan2(np.cross(xa, xb) @ za, xa @ xb)
        d[i] = (o[i + 1] - o[i]) @ za
        a[i] = (o[i + 1] - o[i]) @ xb
        alpha[i] = np.arctan2(np.cross(za, zb) @ xb, za @ zb)

    # mass properties per body, in the body's DH frame (link i carries frame i + 1)
    mass = np.zeros(N)
    msum = np.zeros((N, 3))
    Iw = np.zeros((N, 3, 3))
    parts: list[list] = [[] for _ in range(N)]
    for name, el in links.items():
        if name not in body_of:
            continue
        inertial = el.find("inertial")
        if inertial is None:
            continue  # a massless frame (allowed if its body has mass, checked below)
        bk = body_of[name]
        m, Ic = _link_inertial(name, inertial, check=bk is not None and bk >= 0)
        if m == 0.0:
            continue
        if bk is None:
            raise ValueError(f"urdf: link {name!r} hangs below a moving joint that is not "
                             "on the chain base_link -> tip_link")
        if bk < 0:
            continue  # fixed to the base: no dynamics
        RL, pL = pose[name]
        Ro, po = _origin(inertial)
        Rc = RL @ Ro
        parts[bk].append((m, RL @ po + pL, Rc @ Ic @ Rc.T))
        mass[bk] += m
        msum[bk] += m * (RL @ po + pL)
    com_local = np.zeros((N, 3))
    inertia = np.zeros((N, 3, 3))
    for i in range(N):
        if mass[i] <= 0.0:
            child = chain[i].find("child").get("link")
            fixed = [k for k in links if body_of.get(k) == i and k != child]
            raise ValueError(
                f"urdf: link {child!r} (moved by joint {chain_names[i]!r}"
                + (f", with the links fixed to it {fixed}" if fixed else "")
                + ") has no <inertial> mass and inertia: its joint would see zero torques; "
                "give it <inertial> with <mass> and <inertia>")
        c = msum[i] / mass[i]
        for m, ci, Ii in parts[i]:
            r = ci - c
            Iw[i] += Ii + m * ((r @ r) * np.eye(3) - np.outer(r, r))
        R = np.column_stack([x[i + 1], np.cross(z[i + 1], x[i + 1]), z[i + 1]])
        com_local[i] = R.T @ (c - o[i + 1])
        inertia[i] = R.T @ Iw[i] @ R
        inertia[i] = 0.5 * (inertia[i] + inertia[i].T)
    arm = SerialArm.from_dh(a=a, alpha=alpha, d=d, theta_offset=off, mass=mass,
                            com=com_local, inertia=inertia, gravity=gravity)
    R0 = np.column_stack([x[0], np.cross(z[0], x[0]), z[0]])
    arm = SerialArm(arm.data._replace(base=np.concatenate([R0.ravel(), o[0]])))
    # the DH chain must reproduce the frames it was built from
    tip_dh = arm.fk(np.zeros(N))
    if np.linalg.norm(tip_dh - tip_pt) > 1e-8 * max(1.0, np.linalg.norm(tip_pt)):
        raise ValueError("urdf: internal error, the DH chain does not reproduce the tip")
    lower = np.full(N, -np.inf)
    upper = np.full(N, np.inf)
    for i, el in enumerate(chain):
        lim = el.find("limit")
        if el.get("type") == "revolute" and lim is not None:
            lower[i] = float(lim.get("lower", "-inf"))
            upper[i] = float(lim.get("upper", "inf"))
    return UrdfChain(arm, tuple(chain_names), lower, upper)
