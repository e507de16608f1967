"""Frames of a robot model: finding one by name (and type), adding an operational frame
(the camera mount, a patch on the tool)."""

from __future__ import annotations

import pinocchio

from armservo.errors import AmbiguousFrameError, UnknownFrameError
from armservo.robot.specs import frame_type

__all__ = ["add_op_frame", "find_frame"]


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


def add_op_frame(model: pinocchio.Model, name: str, parent_id: int,
                 placement: pinocchio.SE3) -> int:
    """Add an operational frame fixed to frame ``parent_id``, at ``placement`` in it.

    Parameters
    ----------
    model : pinocchio.Model
    name : str
        The new frame's name.
    parent_id : int
        The frame it is attached to.
    placement : pinocchio.SE3
        Its pose in the parent frame (parent -> new).

    Returns
    -------
    int
        The new frame's id (frames are appended: other ids stay valid).
    """
    parent = model.frames[parent_id]
    # the parent frame's placement (in its joint) * the placement in the parent frame
    frame = pinocchio.Frame(name, parent.parentJoint, parent_id, parent.placement * placement,
                            pinocchio.FrameType.OP_FRAME)
    return int(model.addFrame(frame, False))
