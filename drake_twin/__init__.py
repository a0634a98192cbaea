"""drake_twin: zero-shot open-world pick-and-place by explicit digital twins in Drake.

From one RGB-D view and one sentence, drake_twin builds physically parameterised
digital twins of the task's objects, emits them as SDFormat, and uses Drake to
sample, simulate, judge and rank placement strategies before the robot moves.
"""

from drake_twin.errors import DrakeTwinError

__version__ = "0.1.0"
__all__ = ["DrakeTwinError", "__version__"]
