"""Pinocchio's configurations and velocities as MuJoCo's and back, by joint name (a
continuous joint: Pinocchio's ``(cos, sin)`` pair, MuJoCo's angle).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from armservo.errors import ConfigError
from armservo.robot.model import Robot

__all__ = ["JointMap"]


class JointMap:
    """Pinocchio's q and v to MuJoCo's qpos and qvel and back, by joint name.

    One-dof joints copy their value; a continuous joint's ``(cos, sin)`` pair is MuJoCo's
    angle ``atan2(sin, cos)``. MuJoCo joints that Pinocchio does not have keep
    ``qpos0`` (none after :func:`build_mujoco`).

    Parameters
    ----------
    robot : Robot
    model : mujoco.MjModel

    Raises
    ------
    ConfigError
        A Pinocchio joint missing from the MuJoCo model, or of another kind.
    """

    def __init__(self, robot: Robot, model: Any) -> None:
        import mujoco

        self.nq, self.nv = robot.nq, robot.nv
        self.mj_nq, self.mj_nv = int(model.nq), int(model.nv)
        self.qpos0 = np.array(model.qpos0, dtype=float)
        s1, d1, sc, dc, vs, vd = [], [], [], [], [], []
        pm = robot.model
        ok_types = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
        for jid in range(1, pm.njoints):
            jm, name = pm.joints[jid], pm.names[jid]
            mid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if mid < 0:
                raise ConfigError(f"{robot.config.name}: no MuJoCo joint {name!r}")
            if int(model.jnt_type[mid]) not in ok_types or jm.nv != 1 or jm.nq not in (1, 2):
                raise ConfigError(f"{robot.config.name}: joint {name!r}: cannot map "
                                  f"{jm.shortname()} to MuJoCo joint type "
                                  f"{int(model.jnt_type[mid])}")
            (s1 if jm.nq == 1 else sc).append(jm.idx_q)
            (d1 if jm.nq == 1 else dc).append(int(model.jnt_qposadr[mid]))
            vs.append(int(model.jnt_dofadr[mid]))
            vd.append(jm.idx_v)
        ix = np.intp
        self._s1, self._d1 = np.array(s1, dtype=ix), np.array(d1, dtype=ix)
        self._sc, self._dc = np.array(sc, dtype=ix), np.array(dc, dtype=ix)
        self._vs, self._vd = np.array(vs, dtype=ix), np.array(vd, dtype=ix)
        self.identity = (self.nq == self.mj_nq == self.nv == self.mj_nv
                         and np.array_equal(self._s1, self._d1)
                         and np.array_equal(self._s1, np.arange(self.nq))
                         and np.array_equal(self._vs, self._vd))

    def qpos(self, q: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """MuJoCo's qpos of Pinocchio's ``q`` (length nq)."""
        out = self.qpos0.copy() if out is None else out
        out[self._d1] = q[self._s1]
        if self._sc.size:
            out[self._dc] = np.arctan2(q[self._sc + 1], q[self._sc])
        return out

    def q(self, qpos: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Pinocchio's q of MuJoCo's ``qpos``."""
        out = np.zeros(self.nq) if out is None else out
        out[self._s1] = qpos[self._d1]
        if self._sc.size:
            a = qpos[self._dc]
            out[self._sc], out[self._sc + 1] = np.cos(a), np.sin(a)
        return out

    def v(self, qvel: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Pinocchio's v of MuJoCo's velocity ``qvel`` (length mj nv)."""
        out = np.zeros(self.nv) if out is None else out
        out[self._vd] = qvel[self._vs]
        return out

    def qvel(self, v: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """MuJoCo's velocity of Pinocchio's ``v`` (zero on unmapped dofs)."""
        out = np.zeros(self.mj_nv) if out is None else out
        out[self._vs] = v[self._vd]
        return out

    def v_names(self, model: Any) -> dict[str, int]:
        """MuJoCo joint name -> Pinocchio velocity index."""
        import mujoco

        return {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT,
                                  int(model.dof_jntid[s])): int(d)
                for s, d in zip(self._vs, self._vd, strict=True)}
