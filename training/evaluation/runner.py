"""The jobs of an evaluation and the process pool that runs them (resumable: a job whose
samples exist is skipped, a trained model is reused)."""

from __future__ import annotations

import logging
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Callable

from motions_training.evaluation.data import sample_path
from motions_training.evaluation.methods import Job, job_kind, run_job
from motions_training.evaluation.protocol import METHODS, PROBE_METHOD, EvalConfig, Prompt, probe_prompts


def plan_jobs(cfg: EvalConfig, prompts: list[Prompt], info: dict | None = None) -> list[Job]:
    """One job per trained model (or training-free generation). SinMDM and GenMM take one
    style motion per job: prompts whose style motion is the same (two texts retrieving one
    bank window) share it. Then the probe study: per species one default-preset TSD model,
    per committed bundle one sampling job, on :func:`probe_prompts`. The long trainings
    come first, so the workers finish together."""
    info = info or {}
    by_motion: dict[str, list[str]] = {}
    for p in prompts:
        ident = p.key if info.get(p.key, {}).get("style_motion", "prompt") == "prompt" else info[p.key]["style_motion"]
        by_motion.setdefault(ident, []).append(p.key)
    jobs = []
    for s in cfg.sources:
        for meth in cfg.methods:
            if METHODS[meth]["kind"] in ("sinmdm", "genmm"):
                jobs += [Job(s, meth, tuple(keys), keys[0].replace("/", "-")) for keys in by_motion.values()]
            else:
                jobs.append(Job(s, meth, tuple(p.key for p in prompts), "model"))
    probe_keys = tuple(p.key for p in probe_prompts(cfg))
    jobs += [Job(s, PROBE_METHOD, probe_keys, "model") for s in cfg.probe_species]
    jobs += [Job(b, "bundle", probe_keys, "bundle") for b in cfg.probe_bundles]
    order = {PROBE_METHOD: 0}
    return sorted(jobs, key=lambda j: order.get(j.method, 1 if job_kind(j.method) == "tsd" else 2))


def pending(jobs: list[Job], out: Path) -> list[Job]:
    """The jobs some of whose samples are missing."""
    return [j for j in jobs if not all(sample_path(out, j.source, j.method, p).exists() for p in j.prompts)]


#: seconds between a worker's checks that the evaluation that started it is still alive
PARENT_POLL_SECONDS = 1.0


def _exit_with_parent(parent: int) -> None:
    """Stop this worker process when ``parent`` is gone. A killed evaluation (SIGTERM,
    SIGKILL) does not stop its spawned workers; left alone they would finish their jobs and
    write samples into the work folder of a run nobody is running any more. Every sample
    file is written atomically, so exiting at any moment leaves no half-written file."""
    import threading
    import time

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL_SECONDS)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def _worker_init(threads: int, parent: int | None = None) -> None:
    os.environ["OMP_NUM_THREADS"] = str(threads)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    if parent is not None:
        _exit_with_parent(parent)


def run_jobs(jobs: list[Job], cfg: EvalConfig, out: Path, style_model: Path,
             progress: Callable[[int, int, dict], None] | None = None) -> list[dict]:
    """Every pending job, ``cfg.workers`` at a time (spawned processes, ``cfg.threads``
    torch threads each); returns their log entries in the order they finished."""
    todo = pending(jobs, out)
    done: list[dict] = []
    if not todo:
        return done
    if cfg.workers <= 1:
        for j in todo:
            done.append(run_job(j, cfg, out, style_model))
            if progress:
                progress(len(done), len(todo), done[-1])
        return done
    import multiprocessing as mp

    with ProcessPoolExecutor(cfg.workers, mp_context=mp.get_context("spawn"), initializer=_worker_init,
                             initargs=(cfg.threads, os.getpid())) as ex:
        futs = [ex.submit(run_job, j, cfg, out, style_model) for j in todo]
        for f in as_completed(futs):
            done.append(f.result())
            if progress:
                progress(len(done), len(todo), done[-1])
    return done
