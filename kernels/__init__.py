"""Warp kernels (CPU, and CUDA where present). Imported as ``lfplay.kernels`` only.

Users never call ``wp.launch``: the typed wrappers in ``lfplay`` check shapes and launch.
"""
