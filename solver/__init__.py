"""facecap solver: markerless monocular face capture onto blendshape rigs.

Pure NumPy/SciPy/OpenCV; never imports bpy. Every algorithm of facecap lives here and is usable
from plain Python and from the command line (``python -m solver --help``).

The stages, in the order of the pipeline (each a package; none is imported here, since OpenCV and
MediaPipe are slow to load):

- :mod:`solver.geometry` — cameras, alignment, rotations, meshes, warps
- :mod:`solver.landmarks` — video frames → 68 iBUG points (MediaPipe, dlib, AAM), landmark files
- :mod:`solver.tracking` — Kalman filters, PnP head pose, the streaming tracker
- :mod:`solver.fitting` — the bounded blendshape fit
- :mod:`solver.prior` — the 3D spatial prior (KDE, terms, training data, marker captures)
- :mod:`solver.actor` — the actor-specific rig (from the take or from a scan)
- :mod:`solver.evaluation` — ground truth, errors, heat maps, quality report, figures
- :mod:`solver.retarget` — shape mappings, Live Link Face CSV, retargeting
- :mod:`solver.jobs` — many takes × many rigs: the job manifest, resumable jobs, local pool or Dask cluster
- :mod:`solver.commands` — ``python -m solver …``

The spine every stage uses sits at the root: :mod:`~solver.errors`, :mod:`~solver.fileio`,
:mod:`~solver.progress`, :mod:`~solver.settings`, :mod:`~solver.options`, :mod:`~solver.rig`,
:mod:`~solver.names`, :mod:`~solver.validate`, :mod:`~solver.dependencies`, :mod:`~solver.paths`,
and the entry point ``CaptureSession(rig, camera, prior, settings).run(take) -> TakeResult``
(:mod:`~solver.session`, with :mod:`~solver.take` and :mod:`~solver.result`).
"""

__version__ = "0.1.0"
