"""armservo: Lyapunov-based visual servo tracking control of robot arms.

Implements the controllers of G. Hu, *Visual servo tracking control via a
Lyapunov-based approach* (2007), resolved on real robot models with a QP.
"""

__version__ = "0.1.0"

__all__ = ["load_signals", "__version__"]


def load_signals(path):
    """Every signal of a run folder, one row per tick (see
    :func:`armservo.sim.record.load_signals`)."""
    from armservo.sim.record import load_signals as _load

    return _load(path)
