"""Many takes × many rigs as resumable jobs (issue 20), on one machine or a Dask cluster.

- :mod:`solver.jobs.manifest` — the job manifest (JSON or CSV, one entry per take): schema,
  parsing, validation up front (one error line naming the take and the field)
- :mod:`solver.jobs.runner` — one job: content-hash fingerprint, skip / resume, staging folder,
  atomic outputs, the stamp beside them, failures recorded; the pool that runs them (the standard
  library's thread pool, each thread waiting on one fresh job process) and the summary report
- :mod:`solver.jobs.dask_runner` — the same jobs on a Dask ``distributed`` cluster
  (``--scheduler tcp://HOST:8786``; ``distributed`` is imported only there)

What solves a take is not here: ``python -m solver run-manifest`` (:mod:`solver.commands.manifest_cmd`,
weights and Live Link outputs through :class:`solver.session.CaptureSession`) and
``python -m facecap_addon.batch --manifest`` (Blender outputs) hand the runner a function that solves
one job in the job's own process.
"""
