"""MuJoCo model of a cable robot whose cables wrap around a cylindrical link.

This helper builds, for a robot given as in ``wrapjax.Robot`` (radius ``a``, base points ``P``,
attachment angles ``rA`` and heights ``h``), an MJCF model with

* a body ``link`` on a ball joint at the origin, carrying a cylinder geom of radius ``a``
  whose axis is the link z-axis;
* for each cable ``i`` a site ``base{i}`` at ``P_i`` in the world body, a site ``attach{i}`` at
  ``A_i = (a cos rA_i, a sin rA_i, h_i)`` in the link body and a sidesite ``side{i}`` in the
  link body;
* a spatial tendon ``cable{i}``: ``base{i}`` -> cylinder (with sidesite ``side{i}``) ->
  ``attach{i}``.

MuJoCo wraps a spatial tendon around a cylinder by solving the 2D circle wrap in the
cross-section and interpolating the height along the unrolled 2D length, which is the
unrolled-cylinder helix of the wrapjax model. It has no memory: it wraps only when the
straight segment cuts the cylinder, and the sidesite picks which way round.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

# A site exactly on the cylinder surface can round to "inside" (MuJoCo then drops the wrap), so
# attachment sites sit at radius a * (1 + ATTACH_RADIUS_EPS). A wrapped cable is tangent at A_i,
# so its length moves by O(a * eps^1.5); a free cable's length and Jacobian move by O(a * eps)
# (~1e-12 here, the largest difference the tests see): far below the test tolerances.
ATTACH_RADIUS_EPS = 1e-12

# MuJoCo's wrap ignores the cylinder's half-length, but the geom needs a finite one; make it
# long enough that every leave point of a test pose lies on it.
HALF_LENGTH_FACTOR = 100.0

# Sidesites sit at this multiple of a from the axis: a sidesite inside the cylinder switches
# MuJoCo to its "inside wrap" algorithm, which is a different model.
SIDESITE_RADIUS_FACTOR = 1.5


def build_mjcf(a: float, P: np.ndarray, rA: np.ndarray, h: np.ndarray) -> str:
    """Return the MJCF text of the cable robot.

    Site positions in the text are rounded by printing; ``MujocoCables`` overwrites them with
    the exact values after compiling.

    Args:
        a: Cylinder radius.
        P: Base points in the world frame, shape (m, 3).
        rA: Attachment angles about the link z-axis, shape (m,).
        h: Attachment heights along the link z-axis, shape (m,).

    Returns:
        The MJCF model as a string.
    """
    P = np.asarray(P, dtype=float)
    A = attachment_points(a, rA, h)
    m = P.shape[0]

    def vec(v: np.ndarray) -> str:
        return " ".join(repr(float(c)) for c in v)

    base_sites = "\n".join(f'    <site name="base{i}" pos="{vec(P[i])}"/>' for i in range(m))
    link_sites = "\n".join(
        f'      <site name="attach{i}" pos="{vec(A[i])}"/>\n'
        f'      <site name="side{i}" pos="{vec(sidesite_free(a, rA[i], h[i]))}"/>'
        for i in range(m)
    )
    tendons = "\n".join(
        f'    <spatial name="cable{i}">\n'
        f'      <site site="base{i}"/>\n'
        f'      <geom geom="cylinder" sidesite="side{i}"/>\n'
        f'      <site site="attach{i}"/>\n'
        f"    </spatial>"
        for i in range(m)
    )
    return f"""<mujoco model="wrapjax_crosscheck">
  <compiler angle="radian"/>
  <option gravity="0 0 0"/>
  <worldbody>
{base_sites}
    <body name="link">
      <joint name="ball" type="ball"/>
      <geom name="cylinder" type="cylinder" size="{a!r} {HALF_LENGTH_FACTOR * a!r}"
            contype="0" conaffinity="0"/>
{link_sites}
    </body>
  </worldbody>
  <tendon>
{tendons}
  </tendon>
</mujoco>
"""


def attachment_points(a: float, rA: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Attachment sites in the link frame, just outside the surface.

    Args:
        a: Cylinder radius.
        rA: Attachment angles, shape (m,).
        h: Attachment heights, shape (m,).

    Returns:
        Points of shape (m, 3) at radius ``a * (1 + ATTACH_RADIUS_EPS)``.
    """
    rA = np.asarray(rA, dtype=float)
    r = a * (1.0 + ATTACH_RADIUS_EPS)
    return np.stack([r * np.cos(rA), r * np.sin(rA), np.asarray(h, dtype=float)], axis=-1)


def sidesite_free(a: float, rA: float, h: float) -> np.ndarray:
    """Sidesite for a free (unwrapped) cable: outside the surface, radially beyond ``A_i``.

    Args:
        a: Cylinder radius.
        rA: Attachment angle.
        h: Attachment height.

    Returns:
        Link-frame point of shape (3,).
    """
    return sidesite_wrapped(a, rA, h, 0.0)


def sidesite_wrapped(a: float, rA: float, h: float, angle: float) -> np.ndarray:
    """Sidesite at ``angle`` (about the link z-axis, from ``A_i``) in the frame of cable ``i``.

    For a wrap with direction ``lam``, wrap angle ``w`` and tangent half-angle ``beta``, use
    ``angle = lam * (w + beta) / 2``: the middle of the angular span from ``A_i`` to ``P_i``
    on the wrap side. MuJoCo 4.0 wraps the way round the polyline ``P_i -> sidesite -> A_i``
    goes: in the cross-section, a sidesite anywhere in the open sector from the ray opposite
    ``P_i`` to the ray opposite ``A_i`` (the sector holding the wrap arc) picks that side
    (checked by ``test_sidesite_sector_rule``). This angle bisects the sector, so it is as far
    as possible from both switching rays.

    Args:
        a: Cylinder radius.
        rA: Attachment angle.
        h: Attachment height (the sidesite's height does not matter to MuJoCo).
        angle: Signed angle from ``A_i`` about the link z-axis.

    Returns:
        Link-frame point of shape (3,).
    """
    r = SIDESITE_RADIUS_FACTOR * a
    return np.array([r * np.cos(rA + angle), r * np.sin(rA + angle), h])


def rotation_to_quat(R: np.ndarray) -> np.ndarray:
    """MuJoCo quaternion (w, x, y, z) of a rotation matrix.

    Args:
        R: Rotation matrix of shape (3, 3).

    Returns:
        Unit quaternion of shape (4,).
    """
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(R, dtype=float).reshape(9))
    return quat


@dataclass
class MujocoResult:
    """MuJoCo's tendon quantities at one pose.

    Attributes:
        length: Tendon lengths, shape (m,).
        jacobian_local: d length / d (ball-joint dofs), i.e. w.r.t. the link's angular velocity
            in the link (child) frame, shape (m, 3).
        jacobian_world: d length / d omega for the world-frame angular velocity,
            ``jacobian_local @ R^T``, shape (m, 3).
        wrapped: Whether MuJoCo wrapped each cable, shape (m,).
        leave_point: First wrap point (the leave point B_i on the base side) in the world
            frame, NaN where not wrapped, shape (m, 3).
        xmat: The link rotation MuJoCo used (from the quaternion), shape (3, 3).
    """

    length: np.ndarray
    jacobian_local: np.ndarray
    jacobian_world: np.ndarray
    wrapped: np.ndarray
    leave_point: np.ndarray
    xmat: np.ndarray


class MujocoCables:
    """Compiled MuJoCo model of the robot, evaluated pose by pose.

    Args:
        a: Cylinder radius.
        P: Base points in the world frame, shape (m, 3).
        rA: Attachment angles, shape (m,).
        h: Attachment heights, shape (m,).
    """

    def __init__(self, a: float, P: np.ndarray, rA: np.ndarray, h: np.ndarray):
        """Build and compile the model (arguments as in the class docstring)."""
        self.a = float(a)
        self.P = np.asarray(P, dtype=float)
        self.rA = np.asarray(rA, dtype=float)
        self.h = np.asarray(h, dtype=float)
        self.m = self.P.shape[0]
        self.xml = build_mjcf(self.a, self.P, self.rA, self.h)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        site = self._ids(mujoco.mjtObj.mjOBJ_SITE)
        self._base = site("base")
        self._attach = site("attach")
        self._side = site("side")
        self._tendon = self._ids(mujoco.mjtObj.mjOBJ_TENDON)("cable")
        self._link = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "link")
        joint = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, "ball")
        self._qadr = self.model.jnt_qposadr[joint]
        self._dadr = self.model.jnt_dofadr[joint]
        # Exact positions (the XML text went through printing and parsing).
        self.model.site_pos[self._base] = self.P
        self.model.site_pos[self._attach] = attachment_points(self.a, self.rA, self.h)

    def _ids(self, obj: mujoco.mjtObj):
        def lookup(prefix: str) -> np.ndarray:
            return np.array(
                [mujoco.mj_name2id(self.model, obj, f"{prefix}{i}") for i in range(self.m)]
            )

        return lookup

    def set_sidesites(self, angles: np.ndarray) -> None:
        """Place each cable's sidesite at a signed angle from its attachment point.

        Args:
            angles: Angles as in ``sidesite_wrapped``, shape (m,).
        """
        for i in range(self.m):
            self.model.site_pos[self._side[i]] = sidesite_wrapped(
                self.a, self.rA[i], self.h[i], float(angles[i])
            )

    def evaluate(self, R: np.ndarray) -> MujocoResult:
        """Run MuJoCo's position stage at link pose ``R`` and read the tendons.

        Args:
            R: Link-to-world rotation, shape (3, 3).

        Returns:
            The tendon quantities.
        """
        d = self.data
        d.qpos[self._qadr : self._qadr + 4] = rotation_to_quat(R)
        mujoco.mj_fwdPosition(self.model, d)
        nv = self.model.nv
        # ten_J is sparse (CSR, structure in mjModel) since MuJoCo 3.6.
        dense = np.zeros((self.model.ntendon, nv))
        for t in range(self.model.ntendon):
            adr, nnz = self.model.ten_J_rowadr[t], self.model.ten_J_rownnz[t]
            cols = self.model.ten_J_colind[adr : adr + nnz]
            dense[t, cols] = d.ten_J[adr : adr + nnz]
        jac_local = dense[self._tendon][:, self._dadr : self._dadr + 3]
        xmat = d.xmat[self._link].reshape(3, 3).copy()
        leave = np.full((self.m, 3), np.nan)
        wrapped = np.zeros(self.m, dtype=bool)
        path = d.wrap_xpos.reshape(-1, 3)  # tendon path points, ten_wrapadr-indexed
        for i, t in enumerate(self._tendon):
            adr, num = d.ten_wrapadr[t], d.ten_wrapnum[t]
            # Path points: base site, then (if wrapped) two wrap points, then attachment site.
            wrapped[i] = num == 4
            if wrapped[i]:
                leave[i] = path[adr + 1]
        return MujocoResult(
            length=d.ten_length[self._tendon].copy(),
            jacobian_local=jac_local,
            jacobian_world=jac_local @ xmat.T,
            wrapped=wrapped,
            leave_point=leave,
            xmat=xmat,
        )
