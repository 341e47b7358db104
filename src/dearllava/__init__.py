"""dearllava: a depth-aware vision-language agent for closed-loop robot navigation.

Layers (imports point one way): ``cli -> agent/eval/train -> models/sim/data -> losses/costmap -> geometry``.
"""

from dearllava.errors import DearLlavaError

__version__ = "0.1.0"
__all__ = ["DearLlavaError", "__version__"]
