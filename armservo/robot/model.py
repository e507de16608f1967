"""Pinocchio robot models built from a :class:`~armservo.robot.config.RobotConfig`."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pinocchio

from armservo.errors import (
    AmbiguousFrameError,
    ConfigError,
    InvalidRobotInputError,
    JointLimitError,
    UnderactuatedRobotError,
    UnknownFrameError,
)
from armservo.robot.conditioning import check_home_conditioning
from armservo.robot.config import (
    RobotConfig,
    example_robot_data_share,
    frame_type,
    load_robot_config,
)
from armservo.robot.inputs import check_vector, describe
from armservo.robot.limits import limit_violation
from armservo.robot.messages import capture_stderr, first_error_line, one_line
from armservo.robot.singularity import SINGULARITY_THRESHOLD

__all__ = ["CAMERA_FRAME_NAME", "LIMIT_INFINITY", "UNIT_NORM_TOL", "Robot", "find_frame",
           "load_robot"]

CAMERA_FRAME_NAME = "armservo_camera"
# position (and velocity) limits at or beyond this (or inf) mean "no limit"
LIMIT_INFINITY = 1e10
# a home (cos, sin) pair whose norm is off 1 by more than this is an error; less is normalized
UNIT_NORM_TOL = 1e-6


_LOADED: dict[tuple, tuple] = {}  # per process: a parsed model, copied for every robot


def _load_models(cfg: RobotConfig) -> tuple:
    """Copies of the full model, visual and collision geometry of ``cfg``'s source: parsed
    once per process (a URDF with its meshes takes 0.4-1 s; a copy 50 us). A URDF file
    is parsed again when it changes."""
    if cfg.source == "example-robot-data":
        key: tuple = ("erd", cfg.erd_name)
    else:
        urdf = Path(cfg.urdf)  # type: ignore[arg-type]
        stamp = urdf.stat().st_mtime_ns if urdf.is_file() else None
        key = ("urdf", str(urdf.resolve()), stamp, tuple(map(str, cfg.package_dirs)))
    if key not in _LOADED:
        rw = _load_wrapper(cfg)
        _LOADED[key] = (rw.model, rw.visual_model, rw.collision_model)
    return tuple(m.copy() for m in _LOADED[key])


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
    rw, failure = None, None
    with capture_stderr() as printed:  # urdfdom prints its parse errors on fd 2
        try:
            rw = pinocchio.RobotWrapper.BuildFromURDF(str(urdf), package_dirs=dirs)
        except (ValueError, RuntimeError) as exc:
            failure = exc
    if rw is not None:
        if printed and printed[0]:
            sys.stderr.write(printed[0])  # the parser's warnings, as before
        return rw
    detail = first_error_line(printed[0] if printed else "")
    raise ConfigError(one_line(f"{cfg.path or cfg.name}: cannot load URDF {urdf}: {failure}"
                               + (f" ({detail})" if detail else ""))) from None


def _reference_configuration(model: pinocchio.Model) -> np.ndarray:
    if "default" in model.referenceConfigurations:
        return np.array(model.referenceConfigurations["default"], dtype=float)
    return pinocchio.neutral(model)


def _frame_names(model: pinocchio.Model) -> list[str]:
    return list(dict.fromkeys(f.name for f in model.frames))  # unique, in model order


def find_frame(
    model: pinocchio.Model,
    name: str,
    ftype: str | pinocchio.FrameType | None = None,
    *,
    type_key: str = "frame_type",
    where: str = "",
) -> int:
    """Return the id of the frame called ``name`` (of type ``ftype``, if given).

    Parameters
    ----------
    model : pinocchio.Model
        The model.
    name : str
        Frame name.
    ftype : str or pinocchio.FrameType or None
        Frame type (``"BODY"``, ``"FIXED_JOINT"``, ``"OP_FRAME"``, ``"JOINT"``,
        ``"SENSOR"``); needed only when several frames share the name.
    type_key : str
        What picks the type (a config key or an argument), named in the messages.
    where : str
        Prefix of the messages (e.g. ``"<file>: model.end_effector_frame: "``).

    Returns
    -------
    int

    Raises
    ------
    UnknownFrameError
        If no frame has that name (and type); the message lists the frames.
    AmbiguousFrameError
        If several frames match; the message lists them with their types, ids and parent
        joints, and names ``type_key``.
    """
    named = [i for i, f in enumerate(model.frames) if f.name == name]
    if not named:
        raise UnknownFrameError(f"{where}no frame {name!r} in the model; frames: "
                                f"{_frame_names(model)}")
    cand = named
    if ftype is not None:
        t = frame_type(ftype)
        cand = [i for i in named if model.frames[i].type == t]
        if not cand:
            have = sorted({str(model.frames[i].type.name) for i in named})
            raise UnknownFrameError(
                f"{where}no frame {name!r} of type {t.name}; the frames of that name have"
                f" type(s) {have} ({type_key})"
            )
    if len(cand) > 1:
        listed = "; ".join(
            f"id {i}: type {model.frames[i].type.name}, parent joint"
            f" {model.names[model.frames[i].parentJoint]!r}"
            for i in cand
        )
        types = sorted({str(model.frames[i].type.name) for i in cand})
        hint = (
            f"set {type_key} to one of {types}"
            if len(types) == len(cand)
            else "rename the frames in the URDF (they also share a type)"
        )
        raise AmbiguousFrameError(
            f"{where}frame name {name!r} matches {len(cand)} frames ({listed}); {hint}"
        )
    return int(cand[0])


# joint types whose configuration holds a unit vector: (start, stop) inside the joint's q
_UNIT_PARTS = {
    "JointModelFreeFlyer": (3, 7),  # quaternion
    "JointModelSpherical": (0, 4),
    "JointModelPlanar": (2, 4),  # (cos, sin)
}


def _numeric(x: object) -> bool:
    """Whether ``x`` converts to an array of real numbers (not a string or booleans)."""
    if x is None or isinstance(x, str | bytes):
        return False
    try:
        return np.asarray(x).dtype.kind in "iuf"
    except (TypeError, ValueError):
        return False


def _unit_part(jm: pinocchio.JointModel) -> tuple[int, int] | None:
    if jm.nq == 2 and jm.nv == 1:  # continuous (revolute unbounded): (cos, sin)
        return (0, 2)
    return _UNIT_PARTS.get(jm.shortname())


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
    joint_names : list of str
        Joints of the reduced model, in order.
    v_names : list of str
        Joint name of each velocity index.
    default_velocity_joints : list of str
        Joints whose model velocity limit was not finite and positive (inf, NaN, <= 0 or
        beyond ``LIMIT_INFINITY``) and got ``config.default_velocity_limit`` instead.
    """

    def __init__(
        self,
        config: RobotConfig,
        model: pinocchio.Model,
        visual_model: pinocchio.GeometryModel,
        collision_model: pinocchio.GeometryModel,
        singularity_threshold: float = SINGULARITY_THRESHOLD,
    ) -> None:
        self.config = config
        where = str(config.path or config.name)

        # frames named in the config
        ee_id = find_frame(
            model, config.end_effector_frame, config.end_effector_frame_type,
            type_key="model.end_effector_frame_type",
            where=f"{where}: model.end_effector_frame: ",
        )
        parent_id = find_frame(
            model, config.camera_mount.parent_frame, config.camera_mount.parent_frame_type,
            type_key="camera_mount.parent_frame_type",
            where=f"{where}: camera_mount.parent_frame: ",
        )
        if model.existFrame(CAMERA_FRAME_NAME):
            raise ConfigError(f"{where}: the model already has a frame named {CAMERA_FRAME_NAME!r}")

        # camera frame: parent frame placement (in its joint) * mount placement
        parent = model.frames[parent_id]
        cam = pinocchio.Frame(
            CAMERA_FRAME_NAME,
            parent.parentJoint,
            parent_id,
            parent.placement * config.camera_mount.placement,
            pinocchio.FrameType.OP_FRAME,
        )
        self.camera_frame_id: int = int(model.addFrame(cam, False))
        self.ee_frame_id: int = ee_id  # frames are appended: ids stay valid

        self.model = model
        self.data = model.createData()
        self.visual_model = visual_model
        self.collision_model = collision_model
        self.nq: int = int(model.nq)
        self.nv: int = int(model.nv)

        # limits
        self.q_min = np.array(model.lowerPositionLimit, dtype=float)
        self.q_max = np.array(model.upperPositionLimit, dtype=float)
        self.joint_names: list[str] = list(model.names)[1:]
        # velocity limits: no finite positive model limit -> config.default_velocity_limit
        v_max = np.array(model.velocityLimit, dtype=float)
        self.default_velocity_joints: list[str] = []
        for j in range(1, model.njoints):
            sl = slice(model.joints[j].idx_v, model.joints[j].idx_v + model.joints[j].nv)
            v = v_max[sl]
            if np.all(np.isfinite(v) & (v > 0.0) & (v < LIMIT_INFINITY)):
                continue
            if config.default_velocity_limit is None:
                raise ConfigError(
                    f"{where}: joint {model.names[j]!r} has no finite positive velocity limit"
                    f" in the model ({v.tolist()}); give it one in the URDF or set"
                    " model.default_velocity_limit"
                )
            v_max[sl] = config.default_velocity_limit
            self.default_velocity_joints.append(model.names[j])
        self.v_max = v_max * config.velocity_limit_scale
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
        bounded = np.zeros(self.nq)
        bounded[self.bounded_q_idx] = 1.0
        self.q_lim = np.vstack((self.q_min, self.q_max, bounded))  # see robot.limits
        # joint name of each velocity index, for messages
        self.v_names: list[str] = [""] * self.nv
        for j in range(1, model.njoints):
            jm = model.joints[j]
            for k in range(jm.idx_v, jm.idx_v + jm.nv):
                self.v_names[k] = model.names[j]

        # home: one angle per joint, or a full q
        home = self._home_configuration(np.array(config.home, dtype=float), where)
        if self.limit_violation(home) > 0.0:
            out = [
                f"{model.names[j]} (q[{i}] = {home[i]:.6g}, limits [{self.q_min[i]:.6g},"
                f" {self.q_max[i]:.6g}])"
                for j in range(1, model.njoints)
                for i in [model.joints[j].idx_q]
                if i in self.bounded_q_idx and not self.q_min[i] <= home[i] <= self.q_max[i]
            ]
            raise JointLimitError(f"{where}: model.home is outside the position limits: {out}")
        self.q_home = home
        self.forward(self.q_home)
        check_home_conditioning(self, singularity_threshold)  # SingularConfigurationError

    # --- construction ------------------------------------------------------------
    @classmethod
    def from_config(cls, cfg: RobotConfig,
                    singularity_threshold: float = SINGULARITY_THRESHOLD) -> Robot:
        """Load and reduce the model described by a config.

        Parameters
        ----------
        cfg : RobotConfig
            The robot config.
        singularity_threshold : float
            A home where ``sigma_min`` of the camera frame's or the end effector's body
            Jacobian is below this is refused (0: not checked); default the resolver's.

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
        AmbiguousFrameError
            If the end-effector or camera parent frame name matches several frames and no
            ``*_frame_type`` key picks one.
        ConfigError
            If a joint has no finite positive velocity limit and
            ``config.default_velocity_limit`` is None.
        JointLimitError
            If ``home`` has the wrong length, a (cos, sin) pair off the unit circle by more
            than ``UNIT_NORM_TOL``, or lies outside the position limits.
        SingularConfigurationError
            If ``home`` is singular (:func:`~armservo.robot.conditioning.check_home_conditioning`:
            ``sigma_min``, the threshold and the joints involved).
        """
        model, visual, collision = _load_models(cfg)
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
        return cls(cfg, model, visual, collision, singularity_threshold)

    # --- configurations --------------------------------------------------------------
    def _home_configuration(self, home: np.ndarray, where: str) -> np.ndarray:
        """Turn ``config.home`` (per-joint angles or a full q) into a q of length nq."""
        n_joints = len(self.joint_names)
        if home.shape == (self.nq,):
            return self._normalized(home, f"{where}: model.home")
        if home.shape == (n_joints,):
            try:
                return self.q_from_angles(home)
            except JointLimitError as exc:
                raise JointLimitError(f"{where}: model.home: {exc}") from None
        raise JointLimitError(
            f"{where}: model.home has {home.size} values; give one angle per joint"
            f" ({n_joints}) or a full configuration (nq = {self.nq})"
            f" (joints: {self.joint_names})"
        )

    def _normalized(self, q: np.ndarray, what: str) -> np.ndarray:
        """Check the unit-norm parts of q (within UNIT_NORM_TOL) and normalize them."""
        q = np.array(q, dtype=float)
        for j in range(1, self.model.njoints):
            jm = self.model.joints[j]
            part = _unit_part(jm)
            if part is None:
                continue
            sl = slice(jm.idx_q + part[0], jm.idx_q + part[1])
            norm = float(np.linalg.norm(q[sl]))
            if not abs(norm - 1.0) <= UNIT_NORM_TOL:  # also catches NaN
                kind = "(cos, sin) pair" if jm.nq == 2 else "unit part"
                raise JointLimitError(
                    f"{what}: joint {self.model.names[j]!r} (q[{sl.start}:{sl.stop}] ="
                    f" {q[sl].tolist()}): its {kind} has norm {norm:.9g}, not 1"
                    f" (tolerance {UNIT_NORM_TOL:g})"
                )
            q[sl] /= norm
        if not pinocchio.isNormalized(self.model, q, 1e-12):
            raise JointLimitError(f"{what}: not a valid configuration of the model")
        return q

    def q_from_angles(self, angles: np.ndarray) -> np.ndarray:
        """Return the configuration with one angle per joint (a continuous joint's angle
        becomes its (cos, sin) pair).

        Parameters
        ----------
        angles : numpy.ndarray
            One value per joint of the reduced model (``len(joint_names)``), rad (m for a
            prismatic joint).

        Returns
        -------
        numpy.ndarray
            q, length nq.

        Raises
        ------
        InvalidRobotInputError
            If ``angles`` is not finite numbers.
        JointLimitError
            If the length is wrong, or a joint has more than one degree of freedom (a
            free-flyer or spherical joint needs a full q).
        """
        if not _numeric(angles):
            raise InvalidRobotInputError(f"angles must be {len(self.joint_names)} finite"
                                         f" numbers, got {describe(angles)}")
        a = np.asarray(angles, dtype=float).reshape(-1)
        if a.size != len(self.joint_names):
            raise JointLimitError(
                f"expected {len(self.joint_names)} joint angles, got {a.size}"
            )
        a = check_vector(a, a.size, "angles")
        q = np.zeros(self.nq)
        for j in range(1, self.model.njoints):
            jm, x = self.model.joints[j], float(a[j - 1])
            if jm.nq == 1 and jm.nv == 1:
                q[jm.idx_q] = x
            elif jm.nq == 2 and jm.nv == 1:  # continuous
                q[jm.idx_q : jm.idx_q + 2] = (math.cos(x), math.sin(x))
            else:
                raise JointLimitError(
                    f"joint {self.model.names[j]!r} ({jm.shortname()}, nq = {jm.nq}) has no"
                    f" single angle; give a full configuration (nq = {self.nq})"
                )
        return q

    def joint_angles(self, q: np.ndarray) -> np.ndarray:
        """Return one angle per joint: the inverse of :meth:`q_from_angles`.

        Parameters
        ----------
        q : numpy.ndarray
            Configuration, length nq.

        Returns
        -------
        numpy.ndarray
            One value per joint (a continuous joint's ``atan2(sin, cos)`` in (-pi, pi]).

        Raises
        ------
        JointLimitError
            If a joint has more than one degree of freedom.
        """
        q = check_vector(q, self.nq, "q")
        out = np.zeros(len(self.joint_names))
        for j in range(1, self.model.njoints):
            jm = self.model.joints[j]
            if jm.nq == 1 and jm.nv == 1:
                out[j - 1] = q[jm.idx_q]
            elif jm.nq == 2 and jm.nv == 1:
                out[j - 1] = math.atan2(q[jm.idx_q + 1], q[jm.idx_q])
            else:
                raise JointLimitError(
                    f"joint {self.model.names[j]!r} ({jm.shortname()}) has no single angle"
                )
        return out

    # --- queries ---------------------------------------------------------------------
    @property
    def dof(self) -> int:
        """Number of degrees of freedom (= nv)."""
        return self.nv

    def require_full_twist(self) -> None:
        """Check that the robot can realize any 6-DoF body twist (nv >= 6).

        Raises
        ------
        UnderactuatedRobotError
            If nv < 6 (the message names the robot, its nv and its joints).
        """
        if self.nv < 6:
            raise UnderactuatedRobotError(
                f"robot {self.config.name!r} has nv = {self.nv} (joints {self.v_names}); a"
                " 6-DoF body twist of the camera (3 linear + 3 angular velocities) needs at"
                f" least 6 joints, so {6 - self.nv} twist direction(s) cannot be realized."
                " Use a robot with 6 or more joints (or a controller that only needs"
                f" {self.nv} DoF)"
            )

    def frame_id(self, name: str, frame_type: str | pinocchio.FrameType | None = None) -> int:
        """Return the id of a frame.

        Parameters
        ----------
        name : str
            Frame name.
        frame_type : str or pinocchio.FrameType, optional
            Frame type (``"BODY"``, ``"FIXED_JOINT"``, ``"OP_FRAME"``, ``"JOINT"``,
            ``"SENSOR"``), to pick among frames of the same name.

        Returns
        -------
        int

        Raises
        ------
        UnknownFrameError
            If there is no such frame (the message lists the frames).
        AmbiguousFrameError
            If several frames have that name (and no ``frame_type`` picks one); the message
            lists them with their types.
        """
        return find_frame(self.model, name, frame_type, type_key="frame_type")

    def forward(self, q: np.ndarray) -> None:
        """Compute the kinematics at ``q``: joint placements, joint Jacobians, frames.

        Call it before :meth:`frame_pose`, :meth:`body_jacobian` and :meth:`camera_pose`.

        Parameters
        ----------
        q : numpy.ndarray
            Configuration, length nq.

        Raises
        ------
        InvalidRobotInputError
            If ``q`` is not nq finite numbers (the data are then left as they were).
        """
        q = check_vector(q, self.nq, "q")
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

        Raises
        ------
        UnknownFrameError
            If ``frame_id`` is not a frame id of the model.
        """
        return pinocchio.SE3(self.data.oMf[self._frame_index(frame_id)])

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
        J = pinocchio.getFrameJacobian(self.model, self.data, self._frame_index(frame_id),
                                       pinocchio.LOCAL)
        if out is None:
            return J
        if not (isinstance(out, np.ndarray) and out.shape == J.shape and out.flags.writeable):
            raise InvalidRobotInputError(
                f"out must be a writeable array of shape {J.shape}, got {describe(out)}")
        out[...] = J
        return out

    def _frame_index(self, frame_id: object) -> int:
        """``frame_id`` as an int in range, or UnknownFrameError."""
        if isinstance(frame_id, bool) or not isinstance(frame_id, int | np.integer) \
                or not 0 <= frame_id < self.model.nframes:
            raise UnknownFrameError(f"frame id {describe(frame_id)} is not one of the model's"
                                    f" [0, {self.model.nframes})")
        return int(frame_id)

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
        q = check_vector(q, self.nq, "q")
        return float(limit_violation(np.ascontiguousarray(q), self.q_lim))

    def __repr__(self) -> str:
        return (
            f"Robot({self.config.name!r}, nq={self.nq}, nv={self.nv},"
            f" ee={self.config.end_effector_frame!r})"
        )


def load_robot(name_or_path: str | Path,
               singularity_threshold: float = SINGULARITY_THRESHOLD) -> Robot:
    """Load a robot from a shipped config name (e.g. ``"ur5"``) or a TOML file.

    Loading is the full validation of a robot option: the TOML (readable, UTF-8, every
    key known and typed, ``[camera]`` present, the URDF file there), the model (the
    URDF or example-robot-data robot parses, the locked joints and the frames exist),
    the home (its length, within the limits, not singular). Every failure is a
    :class:`~armservo.errors.ConfigError` (one line) and nothing is written.

    Parameters
    ----------
    name_or_path : str or pathlib.Path
        See :func:`armservo.robot.config.load_robot_config`.
    singularity_threshold : float
        See :meth:`Robot.from_config`.

    Returns
    -------
    Robot

    Raises
    ------
    UnknownRobotError, ConfigError, CameraParameterError, UnknownFrameError,
    AmbiguousFrameError, JointLimitError, SingularConfigurationError
        See :func:`~armservo.robot.config.load_robot_config` and :meth:`Robot.from_config`.
    """
    return Robot.from_config(load_robot_config(name_or_path), singularity_threshold)
