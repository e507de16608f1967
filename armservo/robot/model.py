"""Pinocchio robot models built from a :class:`~armservo.robot.config.RobotConfig`."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pinocchio

from armservo.errors import ConfigError, JointLimitError, UnknownFrameError
from armservo.robot.config import RobotConfig, example_robot_data_share, load_robot_config

__all__ = ["CAMERA_FRAME_NAME", "LIMIT_INFINITY", "Robot", "load_robot"]

CAMERA_FRAME_NAME = "armservo_camera"
# position limits at or beyond this (or inf) mean "no limit"
LIMIT_INFINITY = 1e10


def _load_wrapper(cfg: RobotConfig) -> pinocchio.RobotWrapper:
    """Load the full (unreduced) model, visual and collision geometry."""
    if cfg.source == "example-robot-data":
        import example_robot_data

        known = sorted(getattr(example_robot_data, "ROBOTS", {}))
        if known and cfg.erd_name not in known:
            raise ConfigError(
                f"{cfg.path or cfg.name}: model.name {cfg.erd_name!r} is not an"
                f" example-robot-data robot (known: {known})"
            )
        return example_robot_data.load(cfg.erd_name)
    urdf = Path(cfg.urdf)  # type: ignore[arg-type]
    if not urdf.is_file():
        raise ConfigError(f"{cfg.path or cfg.name}: model.urdf: file not found: {urdf}")
    dirs = [str(p) for p in cfg.package_dirs] or [str(example_robot_data_share())]
    try:
        return pinocchio.RobotWrapper.BuildFromURDF(str(urdf), package_dirs=dirs)
    except (ValueError, RuntimeError) as exc:
        raise ConfigError(f"{cfg.path or cfg.name}: cannot load URDF {urdf}: {exc}") from exc


def _reference_configuration(model: pinocchio.Model) -> np.ndarray:
    if "default" in model.referenceConfigurations:
        return np.array(model.referenceConfigurations["default"], dtype=float)
    return pinocchio.neutral(model)


def _frame_names(model: pinocchio.Model) -> list[str]:
    return [f.name for f in model.frames]


class Robot:
    """A robot arm: reduced Pinocchio model, limits and the camera frame.

    Build it with :meth:`Robot.from_config` or :func:`load_robot`.

    Attributes
    ----------
    config : RobotConfig
        The config it was built from.
    model, data : pinocchio.Model, pinocchio.Data
        Reduced kinematic model (locked joints removed) and its data.
    visual_model, collision_model : pinocchio.GeometryModel
        Reduced geometry models.
    camera_frame_id, ee_frame_id : int
        Ids of the added ``"armservo_camera"`` frame and of the end-effector frame.
    q_home : numpy.ndarray
        Home configuration (a copy), length nq.
    nq, nv : int
        Sizes of the configuration and of the velocity.
    q_min, q_max : numpy.ndarray
        Position limits, length nq.
    v_max : numpy.ndarray
        Velocity limits times ``config.velocity_limit_scale``, length nv.
    bounded_q_idx, bounded_v_idx : numpy.ndarray
        Indices (into q and into v) of the one-dof joints (revolute, prismatic) with
        finite position limits. Continuous joints (nq != nv) and limits beyond
        ``LIMIT_INFINITY`` get no position bound.
    """

    def __init__(
        self,
        config: RobotConfig,
        model: pinocchio.Model,
        visual_model: pinocchio.GeometryModel,
        collision_model: pinocchio.GeometryModel,
    ) -> None:
        self.config = config
        where = str(config.path or config.name)

        # frames named in the config
        for key, fname in (
            ("model.end_effector_frame", config.end_effector_frame),
            ("camera_mount.parent_frame", config.camera_mount.parent_frame),
        ):
            if not model.existFrame(fname):
                raise UnknownFrameError(
                    f"{where}: {key}: no frame {fname!r} in the model;"
                    f" frames: {_frame_names(model)}"
                )
        if model.existFrame(CAMERA_FRAME_NAME):
            raise ConfigError(f"{where}: the model already has a frame named {CAMERA_FRAME_NAME!r}")

        # camera frame: parent frame placement (in its joint) * mount placement
        parent_id = model.getFrameId(config.camera_mount.parent_frame)
        parent = model.frames[parent_id]
        cam = pinocchio.Frame(
            CAMERA_FRAME_NAME,
            parent.parentJoint,
            parent_id,
            parent.placement * config.camera_mount.placement,
            pinocchio.FrameType.OP_FRAME,
        )
        self.camera_frame_id: int = int(model.addFrame(cam, False))
        self.ee_frame_id: int = int(model.getFrameId(config.end_effector_frame))

        self.model = model
        self.data = model.createData()
        self.visual_model = visual_model
        self.collision_model = collision_model
        self.nq: int = int(model.nq)
        self.nv: int = int(model.nv)

        # limits
        self.q_min = np.array(model.lowerPositionLimit, dtype=float)
        self.q_max = np.array(model.upperPositionLimit, dtype=float)
        v_max = np.array(model.velocityLimit, dtype=float) * config.velocity_limit_scale
        bad = [
            model.names[j]
            for j in range(1, model.njoints)
            if not np.all(
                v_max[model.joints[j].idx_v : model.joints[j].idx_v + model.joints[j].nv] > 0
            )
        ]
        if bad:
            raise ConfigError(
                f"{where}: joints {bad} have no positive velocity limit in the model;"
                " give them one in the URDF"
            )
        self.v_max = v_max
        q_idx: list[int] = []
        v_idx: list[int] = []
        for j in range(1, model.njoints):
            jm = model.joints[j]
            if jm.nq != 1 or jm.nv != 1:
                continue  # continuous, spherical, free... joints: no position bound
            lo, hi = self.q_min[jm.idx_q], self.q_max[jm.idx_q]
            if np.isfinite(lo) and np.isfinite(hi) and max(abs(lo), abs(hi)) < LIMIT_INFINITY:
                q_idx.append(jm.idx_q)
                v_idx.append(jm.idx_v)
        self.bounded_q_idx = np.array(q_idx, dtype=np.intp)
        self.bounded_v_idx = np.array(v_idx, dtype=np.intp)
        self._bq_min = self.q_min[self.bounded_q_idx]
        self._bq_max = self.q_max[self.bounded_q_idx]
        self._bq_min_list = self._bq_min.tolist()
        self._bq_max_list = self._bq_max.tolist()
        # joint name of each velocity index, for messages
        self.v_names: list[str] = [""] * self.nv
        for j in range(1, model.njoints):
            jm = model.joints[j]
            for k in range(jm.idx_v, jm.idx_v + jm.nv):
                self.v_names[k] = model.names[j]

        # home
        home = np.array(config.home, dtype=float)
        if home.shape != (self.nq,):
            raise JointLimitError(
                f"{where}: model.home has {home.size} values, the (reduced) model has"
                f" nq = {self.nq}"
                f" (joints: {list(model.names)[1:]})"
            )
        if not pinocchio.isNormalized(model, home, 1e-9):
            raise JointLimitError(
                f"{where}: model.home is not a valid configuration (the (cos, sin) pair of"
                " a continuous joint must have norm 1)"
            )
        if self.limit_violation(home) > 0.0:
            out = [
                f"{model.names[j]} (home[{i}] = {home[i]:.6g}, limits [{self.q_min[i]:.6g},"
                f" {self.q_max[i]:.6g}])"
                for j in range(1, model.njoints)
                for i in [model.joints[j].idx_q]
                if i in self.bounded_q_idx and not self.q_min[i] <= home[i] <= self.q_max[i]
            ]
            raise JointLimitError(f"{where}: model.home is outside the position limits: {out}")
        self.q_home = home
        self.forward(self.q_home)

    # --- construction ------------------------------------------------------------
    @classmethod
    def from_config(cls, cfg: RobotConfig) -> Robot:
        """Load and reduce the model described by a config.

        Parameters
        ----------
        cfg : RobotConfig
            The robot config.

        Returns
        -------
        Robot

        Raises
        ------
        ConfigError
            If the model cannot be loaded.
        UnknownFrameError
            If a locked joint, the end-effector frame or the camera parent frame does not
            exist (the message lists the valid names).
        JointLimitError
            If ``home`` has the wrong length or lies outside the position limits.
        """
        rw = _load_wrapper(cfg)
        model, visual, collision = rw.model, rw.visual_model, rw.collision_model
        if cfg.locked_joints:
            ids = []
            for jname in cfg.locked_joints:
                if not model.existJointName(jname):
                    raise UnknownFrameError(
                        f"{cfg.path or cfg.name}: model.locked_joints: no joint {jname!r};"
                        f" joints: {list(model.names)[1:]}"
                    )
                ids.append(model.getJointId(jname))
            q_ref = _reference_configuration(model)
            model, (visual, collision) = pinocchio.buildReducedModel(
                model, [visual, collision], ids, q_ref
            )
        return cls(cfg, model, visual, collision)

    # --- queries ---------------------------------------------------------------------
    def frame_id(self, name: str) -> int:
        """Return the id of a frame.

        Parameters
        ----------
        name : str
            Frame name.

        Returns
        -------
        int

        Raises
        ------
        UnknownFrameError
            If there is no such frame (the message lists the frames).
        """
        if not self.model.existFrame(name):
            raise UnknownFrameError(f"no frame {name!r}; frames: {_frame_names(self.model)}")
        return int(self.model.getFrameId(name))

    def forward(self, q: np.ndarray) -> None:
        """Compute the kinematics at ``q``: joint placements, joint Jacobians, frames.

        Call it before :meth:`frame_pose`, :meth:`body_jacobian` and :meth:`camera_pose`.

        Parameters
        ----------
        q : numpy.ndarray
            Configuration, length nq.
        """
        pinocchio.computeJointJacobians(self.model, self.data, q)
        pinocchio.updateFramePlacements(self.model, self.data)

    def frame_pose(self, frame_id: int) -> pinocchio.SE3:
        """Return the world pose of a frame (a copy), as of the last :meth:`forward`.

        Parameters
        ----------
        frame_id : int
            Frame id.

        Returns
        -------
        pinocchio.SE3
            world -> frame.
        """
        return pinocchio.SE3(self.data.oMf[frame_id])

    def camera_pose(self) -> pinocchio.SE3:
        """Return the world pose of the camera frame, as of the last :meth:`forward`.

        Returns
        -------
        pinocchio.SE3
            world -> camera.
        """
        return pinocchio.SE3(self.data.oMf[self.camera_frame_id])

    def body_jacobian(self, frame_id: int, out: np.ndarray | None = None) -> np.ndarray:
        """Return the body Jacobian of a frame, as of the last :meth:`forward`.

        Parameters
        ----------
        frame_id : int
            Frame id.
        out : numpy.ndarray, optional
            6 x nv array to write into.

        Returns
        -------
        numpy.ndarray
            6 x nv matrix J with ``(v, w) = J qd``, the frame's twist expressed in the
            frame itself (``pinocchio.LOCAL``), linear part first.
        """
        if not 0 <= frame_id < self.model.nframes:
            raise UnknownFrameError(f"frame id {frame_id} out of range [0, {self.model.nframes})")
        J = pinocchio.getFrameJacobian(self.model, self.data, frame_id, pinocchio.LOCAL)
        if out is None:
            return J
        out[...] = J
        return out

    def add_frame(self, name: str, parent_frame: str | int, placement: pinocchio.SE3) -> int:
        """Add an operational frame fixed to ``parent_frame`` (e.g. a patch on the tool).

        Parameters
        ----------
        name : str
            New frame name; an existing frame of that name is returned as is.
        parent_frame : str or int
            Name or id of the frame it is attached to.
        placement : pinocchio.SE3
            Pose of the new frame in the parent frame.

        Returns
        -------
        int
            The frame id, usable by :class:`VelocityResolver` and :meth:`frame_pose`.
        """
        model = self.model
        if model.existFrame(name):
            return int(model.getFrameId(name))
        pid = self.frame_id(parent_frame) if isinstance(parent_frame, str) else int(parent_frame)
        parent = model.frames[pid]
        frame = pinocchio.Frame(name, parent.parentJoint, pid, parent.placement * placement,
                                pinocchio.FrameType.OP_FRAME)
        fid = int(model.addFrame(frame, False))
        self.data = model.createData()
        return fid

    def limit_violation(self, q: np.ndarray) -> float:
        """Return by how much ``q`` exceeds the position limits.

        Parameters
        ----------
        q : numpy.ndarray
            Configuration, length nq.

        Returns
        -------
        float
            Largest excess over the bounded joints, rad (or m); 0.0 if within limits.
        """
        q = np.asarray(q, dtype=float)
        if q.shape != (self.nq,):
            raise ValueError(f"q must have shape ({self.nq},), got {q.shape}")
        if self.bounded_q_idx.size == 0:
            return 0.0
        worst = 0.0
        for x, lo, hi in zip(q[self.bounded_q_idx].tolist(), self._bq_min_list,
                             self._bq_max_list, strict=True):
            if not lo - worst <= x <= hi + worst:  # also true for NaN
                worst = max(lo - x, x - hi) if x == x else math.inf
        return float(worst)

    def __repr__(self) -> str:
        return (
            f"Robot({self.config.name!r}, nq={self.nq}, nv={self.nv},"
            f" ee={self.config.end_effector_frame!r})"
        )


def load_robot(name_or_path: str | Path) -> Robot:
    """Load a robot from a shipped config name (e.g. ``"ur5"``) or a TOML file.

    Parameters
    ----------
    name_or_path : str or pathlib.Path
        See :func:`armservo.robot.config.load_robot_config`.

    Returns
    -------
    Robot
    """
    return Robot.from_config(load_robot_config(name_or_path))
