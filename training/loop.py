"""The training-loop toolkit every loop uses (stage 1 ``train_style``, stage 2
``train_character``, the ``sinmdm`` baseline): each loop keeps only its data and its loss.

- :func:`config_from_dict`: the one way a config dataclass is read back from JSON
  (unknown keys refused, missing ones named; no silent backfill);
- :class:`Noiser`: forward noising of a batch with the runtime's schedule
  (``motions_runtime.diffusion.q_sample``, DDPM Eq. 4, in torch);
- :func:`warmup_cosine` and :class:`Stepper`: the LR schedule, gradient clipping, the
  optimiser step and the EMA of the weights;
- :class:`TimeBudget`: the wall-clock budget (``max_minutes``), agreed by every rank;
- :class:`RunWriter`: the run directory's log (jsonl: step, time, cpu, values), weights,
  optimiser state and config, saved atomically (``motions_runtime.fileio.atomic_path``),
  only on rank 0;
- :class:`Dist`: ``torchrun`` / DistributedDataParallel (gloo on CPU, NCCL on GPU). Every
  rank draws the *global* batch from the same seeded generators and trains on its share
  (:meth:`Dist.share`), so a run on W processes equals the single-process run with the
  same global batch up to float rounding of the gradient all-reduce; the model's own
  randomness (dropout, stochastic depth) is seeded per rank (``seed + rank``).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping, TypeVar

import numpy as np
import torch

from motions_runtime.diffusion import Schedule
from motions_runtime.errors import MotionsError
from motions_runtime.fileio import atomic_path

log = logging.getLogger(__name__)

#: the format tag of a run directory's config.json
RUN_FORMAT = "motions-run/1"
#: the gradient norm every loop clips to
CLIP_NORM = 1.0

C = TypeVar("C")


class ConfigError(MotionsError):
    """A saved config does not match its dataclass (unknown or missing fields)."""


# ----------------------------------------------------------------------------- configs
def config_from_dict(cls: type[C], d: Mapping[str, Any], where: str = "config",
                     legacy: Mapping[str, Any] | None = None) -> C:
    """``cls(**d)`` for a frozen config dataclass, refusing what does not fit: unknown keys
    and missing keys are named (every field must be present: a config read back is the
    config that was saved, never one with silently filled-in defaults). ``legacy`` names
    fields added after configs were first saved, with the value that reproduces how a run
    saved before the field existed was trained (not the field's default): such a missing
    field is filled with it, and a warning names what was filled."""
    if not isinstance(d, Mapping):
        raise ConfigError(f"{where}: {cls.__name__} must be an object, got {type(d).__name__}")
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(d) - set(names))
    filled = {n: legacy[n] for n in names if n not in d and legacy and n in legacy}
    missing = [n for n in names if n not in d and n not in filled]
    if unknown or missing:
        raise ConfigError(f"{where}: {cls.__name__} has unknown keys {unknown} and lacks keys {missing}")
    if filled:
        log.warning("%s: saved before %s existed; read as it was trained: %s", where, ", ".join(filled),
                    ", ".join(f"{k}={v!r}" for k, v in filled.items()))
    return cls(**(dict(d) | filled))


# ----------------------------------------------------------------------------- noising
class Noiser:
    """``x_t = sqrt(ᾱ_t) x0 + sqrt(1 − ᾱ_t) ε`` (DDPM Eq. 4) for torch batches, with the
    coefficients of the runtime's :class:`~motions_runtime.diffusion.Schedule` (float32);
    equals ``diffusion.q_sample`` to float32 rounding (tests/test_loop.py)."""

    def __init__(self, schedule: Schedule):
        self.schedule = schedule
        self.num_steps = schedule.num_steps
        self.sqrt_ab = torch.tensor(np.sqrt(schedule.alphas_cumprod), dtype=torch.float32)
        self.sqrt_1m = torch.tensor(np.sqrt(1 - schedule.alphas_cumprod), dtype=torch.float32)

    def timesteps(self, rng: np.random.Generator, b: int) -> torch.Tensor:
        """(b,) int64 uniform timesteps in [0, T)."""
        return torch.from_numpy(rng.integers(0, self.num_steps, size=b))

    def __call__(self, x0: torch.Tensor, t: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """x0, noise (B, ...) and t (B,) → x_t (B, ...)."""
        shape = (-1,) + (1,) * (x0.dim() - 1)
        return self.sqrt_ab[t].view(shape) * x0 + self.sqrt_1m[t].view(shape) * noise


# ----------------------------------------------------------------------------- optimisation
def warmup_cosine(step: int, steps: int, lr: float, warmup: int) -> float:
    """Learning rate at ``step``: linear warm-up over ``warmup`` steps, then a cosine decay
    to 10 % of ``lr`` at ``steps`` (every loop uses it)."""
    if step < warmup:
        return lr * (step + 1) / warmup
    t = (step - warmup) / max(1, steps - warmup)
    return lr * (0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * min(1.0, t))))


@torch.no_grad()
def ema_update(ema: dict[str, torch.Tensor], model: torch.nn.Module, decay: float) -> None:
    """One EMA step of ``model``'s state into ``ema`` (floating tensors blended with
    ``decay``, the rest copied)."""
    for k, v in model.state_dict().items():
        if v.dtype.is_floating_point:
            ema[k].mul_(decay).add_(v, alpha=1 - decay)
        else:
            ema[k].copy_(v)


class Stepper:
    """AdamW over ``params`` with the :func:`warmup_cosine` schedule, gradient clipping to
    :data:`CLIP_NORM` and (``ema`` not None) an EMA of ``model``'s state.

    ``update(loss, step)``: zero the gradients, backpropagate ``loss``, clip, step with the
    learning rate of ``step`` (0-based), then blend the EMA."""

    def __init__(self, model: torch.nn.Module, params: Iterable[torch.nn.Parameter], *, lr: float,
                 weight_decay: float, warmup: int, steps: int, ema: float | None = None):
        self.model = model
        self.params = list(params)
        self.lr, self.warmup, self.steps, self.decay = lr, warmup, steps, ema
        self.opt = torch.optim.AdamW(self.params, lr=lr, weight_decay=weight_decay)
        self.ema = {k: v.detach().clone() for k, v in model.state_dict().items()} if ema is not None else None

    def lr_at(self, step: int) -> float:
        return warmup_cosine(step, self.steps, self.lr, self.warmup)

    def update(self, loss: torch.Tensor, step: int) -> None:
        for g in self.opt.param_groups:
            g["lr"] = self.lr_at(step)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.params, CLIP_NORM)
        self.opt.step()
        if self.ema is not None:
            ema_update(self.ema, self.model, self.decay)

    def load(self, optimizer: Path | None, ema: Path | None = None) -> None:
        """Resume: the optimiser state (``torch.save`` file) and EMA weights (safetensors),
        each when the file exists."""
        if optimizer is not None and optimizer.exists():
            self.opt.load_state_dict(torch.load(optimizer, weights_only=True))
        if ema is not None and self.ema is not None and ema.exists():
            from safetensors.torch import load_file

            self.ema.update(load_file(str(ema)))


class TimeBudget:
    """The wall-clock budget of a run (``max_minutes`` None: none). :meth:`spent` is the
    same on every rank (rank 0's clock decides)."""

    def __init__(self, max_minutes: float | None, dist: "Dist"):
        self.max_minutes, self.dist = max_minutes, dist
        self.t0 = time.perf_counter()

    def spent(self) -> bool:
        if self.max_minutes is None:
            return False
        out = time.perf_counter() - self.t0 > 60 * self.max_minutes
        return self.dist.agree(out)


# ----------------------------------------------------------------------------- distributed
@dataclass(frozen=True)
class Dist:
    """This process's place in a ``torchrun`` job (rank 0 of 1 without one)."""

    rank: int = 0
    world: int = 1

    @classmethod
    def from_env(cls) -> "Dist":
        """Join the process group ``torchrun`` describes (``WORLD_SIZE``, ``RANK``; gloo on
        CPU, NCCL when CUDA is available), or a single process when it describes none."""
        world = int(os.environ.get("WORLD_SIZE", "1"))
        if world <= 1:
            return cls()
        import torch.distributed as td

        if not td.is_initialized():
            td.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
        return cls(td.get_rank(), td.get_world_size())

    @property
    def main(self) -> bool:
        """True on the rank that writes the run directory."""
        return self.rank == 0

    def share(self, batch: int) -> slice:
        """This rank's rows of a global batch of ``batch`` (equal shares)."""
        if batch % self.world:
            raise MotionsError(f"the global batch {batch} does not split evenly over {self.world} processes")
        n = batch // self.world
        return slice(self.rank * n, (self.rank + 1) * n)

    def wrap(self, module: torch.nn.Module) -> torch.nn.Module:
        """``module`` as DistributedDataParallel (itself on one process)."""
        if self.world == 1:
            return module
        from torch.nn.parallel import DistributedDataParallel

        return DistributedDataParallel(module, find_unused_parameters=True)

    def mean(self, vals: dict[str, float]) -> dict[str, float]:
        """Per-rank loss values → their mean over the ranks (the global batch's values)."""
        if self.world == 1:
            return vals
        import torch.distributed as td

        keys = sorted(vals)
        t = torch.tensor([vals[k] for k in keys], dtype=torch.float64)
        td.all_reduce(t)
        return {k: float(v) / self.world for k, v in zip(keys, t.tolist())}

    def barrier(self) -> None:
        """Wait for every rank (e.g. until rank 0 has written a file the others read)."""
        if self.world > 1:
            import torch.distributed as td

            td.barrier()

    def agree(self, flag: bool) -> bool:
        """Rank 0's ``flag`` on every rank."""
        if self.world == 1:
            return flag
        import torch.distributed as td

        t = torch.tensor([1 if flag else 0])
        td.broadcast(t, 0)
        return bool(t.item())


class Method(torch.nn.Module):
    """Calls ``model.<name>(*args)`` through ``forward`` so that DistributedDataParallel
    (which synchronises gradients of what runs through ``forward``) can wrap any entry
    point of a model (``TSDModel.denoise``)."""

    def __init__(self, model: torch.nn.Module):
        super().__init__()
        self.model = model

    def forward(self, name: str, *args):
        return getattr(self.model, name)(*args)


# ----------------------------------------------------------------------------- run directory
class RunWriter:
    """A run directory's writer: only rank 0 writes (the others' calls do nothing).

    ``log.jsonl`` gets one object per logged step: ``step``, ``time`` (s since the writer
    was made), ``cpu`` (process CPU s) and the values rounded to 6 decimals; every file is
    replaced atomically (``atomic_path``)."""

    def __init__(self, run: Path, dist: Dist = Dist(), *, log: bool = True):
        self.run, self.dist = Path(run), dist
        self.t0 = time.perf_counter()
        self.cpu0 = time.process_time()
        self._log = None
        if dist.main:
            self.run.mkdir(parents=True, exist_ok=True)
            if log:
                self._log = open(self.run / "log.jsonl", "a", encoding="utf-8")

    def log(self, step: int, vals: Mapping[str, float], **cols: Any) -> None:
        if self._log is None:
            return
        self._log.write(json.dumps({"step": step, "time": round(time.perf_counter() - self.t0, 2),
                                    "cpu": round(time.process_time() - self.cpu0, 2), **cols,
                                    **{k: round(v, 6) for k, v in vals.items()}}) + "\n")
        self._log.flush()

    def close(self) -> None:
        if self._log is not None:
            self._log.close()
            self._log = None

    def save_tensors(self, name: str, tensors: Mapping[str, torch.Tensor], meta: Mapping[str, str]) -> None:
        """A safetensors file ``name`` (tensors made contiguous, string metadata)."""
        if not self.dist.main:
            return
        from safetensors.torch import save_file

        with atomic_path(self.run / name) as tmp:
            save_file({k: v.detach().contiguous() for k, v in tensors.items()}, str(tmp), metadata=dict(meta))

    def save_optimizer(self, opt: torch.optim.Optimizer, name: str = "optimizer.pt") -> None:
        if not self.dist.main:
            return
        with atomic_path(self.run / name) as tmp:
            torch.save(opt.state_dict(), tmp)

    def write_config(self, info: Mapping[str, Any], name: str = "config.json") -> None:
        """config.json: ``info`` with the run format tag first."""
        if not self.dist.main:
            return
        with atomic_path(self.run / name) as tmp:
            tmp.write_text(json.dumps({"format": RUN_FORMAT, **info}, indent=2) + "\n", encoding="utf-8")


def checkpoint_meta(fmt: str, config: Mapping[str, Any], extra: Mapping[str, Any]) -> dict[str, str]:
    """The safetensors header of a checkpoint: the format tag, the model config and the
    run's metadata, as JSON strings."""
    return {"format": fmt, "config": json.dumps(dict(config)), "extra": json.dumps(dict(extra))}
