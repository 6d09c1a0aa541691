"""Warp kernels (CPU, and CUDA where present). Imported as ``lfplay.kernels`` only.

Users never call ``wp.launch``: the typed wrappers in ``lfplay`` check shapes and launch.
"""

import warp as _wp

# lfplay prints its own progress: Warp's banner, per-module load lines and the missing-CUDA
# notice on CPU machines are noise here (errors still show).
_wp.config.log_level = _wp.LOG_ERROR
