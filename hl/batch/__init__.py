"""``hl batch``: many meshes and prompts, on local worker processes or a Ray cluster.

A JOBS file (CSV or JSONL, one job per row) goes in; one ordinary run
directory (or ``hl-segment`` folder) per job comes out under ``ROOT/<id>/``,
with a results table beside them. The pieces, one concept per module:

* :mod:`hl.batch.jobs`: read and validate the JOBS file into :class:`~hl.batch.jobs.Job` objects;
* :mod:`hl.batch.kinds`: what a job kind is (``highlight``, ``regions``, ...) and how kinds are
  found (the entry-point group ``hl.batch_jobs``, so ``segmentation`` registers ``regions``
  without ``hl`` importing it); :mod:`hl.batch.highlight_job` is the built-in ``highlight`` kind;
* :mod:`hl.batch.worker`: what runs in a worker: bytes in (mesh, config, an interrupted run's
  files), one job in a private temporary folder, bytes out (the folder's files);
* :mod:`hl.batch.local` and :mod:`hl.batch.ray_engine`: the two engines that run workers;
* :mod:`hl.batch.store`: the ROOT folder: each job's record, atomic installation of its files;
* :mod:`hl.batch.scoring`: IoU against ground-truth part labels;
* :mod:`hl.batch.results`: ``results.csv`` / ``results.jsonl`` and the per-region means;
* :mod:`hl.batch.runner`: the driver loop (scheduling, progress, Ctrl-C, exit codes);
* :mod:`hl.batch.cli`: the ``hl batch`` command.

Nothing here imports torch or Ray at module level.
"""
