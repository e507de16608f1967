"""armservo: Lyapunov-based visual servo tracking control of robot arms.

Implements the controllers of G. Hu, *Visual servo tracking control via a
Lyapunov-based approach* (2007), resolved on real robot models with a QP.
"""

__version__ = "0.1.0"
