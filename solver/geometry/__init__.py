"""Stage 0, shared geometry: cameras (:mod:`.camera`), rigid/similarity alignment (:mod:`.align`),
rotations (:mod:`.rotations`), triangle meshes (:mod:`.meshes`) and piecewise-affine warps (:mod:`.warp`).

Imports nothing eagerly: import the module you need, e.g. ``from solver.geometry.camera import Camera``.
"""
