"""One highlighter run per class: the probabilities the graph cut starts from.

Per-class runs are independent. :func:`highlight_classes` runs them one
after another (each with its own progress bar) or, with ``jobs > 1``, in
that many worker processes, each limited to its share of the CPU threads.
With ``run_root`` every class gets its own run directory
``run_root/<name>/`` so that ``hl-segment --runs`` can reuse it later
without optimising again.
"""

from __future__ import annotations

import copy
import logging
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

from hl.errors import InputError

log = logging.getLogger("segmentation")


def run_dirs_for(run_root: str | os.PathLike, names) -> list:
    """``run_root/<safe name>`` per class (same safe names as the part files)."""
    from .export import part_filenames

    return [Path(run_root) / Path(f).stem for f in part_filenames(names)]


def _run_one(mesh, object: str, region: str, config, run_dir, progress: bool, overwrite: bool,
             threads: int | None = None) -> np.ndarray:
    import hl

    if threads:
        import torch

        torch.set_num_threads(threads)
    result = hl.highlight(mesh, object=object, region=region, config=config, run_dir=run_dir,
                          progress=progress, overwrite=overwrite)
    return np.asarray(result.probabilities, dtype=np.float32)


def highlight_classes(mesh, object: str, regions, config=None, names=None, jobs: int = 1,
                      run_root: str | os.PathLike | None = None, progress: bool = True,
                      overwrite: bool = False) -> tuple[np.ndarray, list]:
    """Localise every region on ``mesh`` with the highlighter, independently.

    Parameters
    ----------
    mesh : hl.Mesh (or anything ``hl.highlight`` takes)
    object : str
        Fills ``{object}`` of the prompt for every class.
    regions : sequence of str
        One prompt region per class.
    config : HighlightConfig, optional
        Shared by all runs (default: the paper preset).
    names : sequence of str, optional
        Class names (default: the regions); name the run directories.
    jobs : int
        Worker processes (1 = one after another in this process).
    run_root : path, optional
        Write each run to ``run_root/<name>/``.
    progress : bool or {'bar', 'lines', 'none'}
        A progress display per class (sequential) or one bar for all classes (parallel).
    overwrite : bool
        Allow replacing existing run directories.

    Returns
    -------
    P : (n, K) float32
        Class probabilities per vertex, columns in ``regions`` order.
    run_dirs : list of Path or None
    """
    from hl.config import preset

    regions = [str(r) for r in regions]
    if not regions:
        raise InputError("no regions given")
    if not object or not str(object).strip():
        raise InputError("--object is required to highlight regions (it fills the prompt)")
    names = list(names) if names is not None else regions
    if len(names) != len(regions):
        raise InputError(f"{len(names)} names for {len(regions)} regions")
    if jobs < 1:
        raise InputError(f"--jobs must be at least 1, got {jobs}")
    config = copy.deepcopy(config) if config is not None else preset("paper")
    dirs = run_dirs_for(run_root, names) if run_root is not None else [None] * len(regions)
    if run_root is not None:
        Path(run_root).mkdir(exist_ok=True)
        for d in dirs:  # fail before any optimisation, not after the first class
            if d.is_dir() and any(d.iterdir()) and not overwrite:
                raise InputError(f"{d}: run directory is not empty (reuse it with --runs, or pass --overwrite)")

    columns: list = [None] * len(regions)
    if jobs == 1 or len(regions) == 1:
        for k, (region, d) in enumerate(zip(regions, dirs)):
            log.info("class %d/%d: %s", k + 1, len(regions), region)
            columns[k] = _run_one(mesh, object, region, config, d, progress, overwrite)
    else:
        import multiprocessing

        workers = min(jobs, len(regions))
        threads = max(1, (os.cpu_count() or 1) // workers)
        log.info("highlighting %d classes in %d processes (%d threads each)", len(regions), workers, threads)
        from tqdm.auto import tqdm

        from hl.loop import progress_mode

        bar = tqdm(total=len(regions), desc="classes", unit="class", disable=progress_mode(progress) != "bar",
                   dynamic_ncols=True)
        # spawn: a forked torch process can deadlock on its thread pools.
        with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = {pool.submit(_run_one, mesh, object, region, config, d, False, overwrite, threads): k
                       for k, (region, d) in enumerate(zip(regions, dirs))}
            for future in as_completed(futures):
                k = futures[future]
                columns[k] = future.result()
                bar.update(1)
                bar.set_postfix_str(regions[k], refresh=True)
        bar.close()
    return np.stack(columns, axis=1).astype(np.float32), dirs
