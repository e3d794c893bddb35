"""resdob: safe RL on real robots with residual-model + disturbance-observer CBFs.

Subpackages (each its own folder in the repository): ``core`` (interfaces),
``dynamics``, ``estimation``, ``learning``, ``safety``, ``sim``, ``hil``,
``firmware_bridge``, ``verification`` and ``app`` (composition and CLI).
This module imports none of them, so ``import resdob.core`` stays light.
"""

__version__ = "0.1.0"
