"""What the evaluation runs: methods, metrics, sources, prompts and the configuration
(the protocol itself is described in the package docstring, ``evaluation/__init__.py``)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

from motions_runtime import diffusion as dif
from motions_runtime import paths
from motions_runtime.errors import MotionsError

#: the repository root (sources and the bundled data are named relative to it)
REPO = paths.project_root()

#: method name → kind (how it is trained and sampled) and TSD ablation switches
METHODS: dict[str, dict] = {
    "motions": {"kind": "tsd"},
    "sinmdm": {"kind": "sinmdm"},
    "sinmdm_star": {"kind": "sinmdm_star"},
    "genmm": {"kind": "genmm"},
    "genmm_star": {"kind": "genmm_star"},
    "motions_clip": {"kind": "tsd", "clip_style": True},
    "motions_no_tet": {"kind": "tsd", "use_tet": False},
    "motions_no_gcl": {"kind": "tsd", "use_gcl": False},
}

#: ours and the baselines: the set ranked in ``mean_rank_vs_baselines``
BASELINE_SET: tuple[str, ...] = ("motions", "sinmdm", "sinmdm_star", "genmm", "genmm_star")

#: the method of the probe study: our TSD model trained with the default preset
#: (``CharacterTrainConfig()``), as a user gets it from ``motions-train character``
PROBE_METHOD = "motions_default"

#: metric → +1 (higher is better) or −1 (lower is better), the metrics of ``mean_rank``
RANKED: dict[str, int] = {"content_fmd": -1, "style_fmd": -1, "glo_d": +1, "loc_d": +1, "style_acc": +1,
                          "content_acc": +1, "foot_skating": -1}
#: every metric written per row (the ranked ones, then the rest)
METRICS = tuple(RANKED) + ("coverage", "jitter")


class EvalError(MotionsError):
    """The evaluation protocol cannot run."""


@dataclass(frozen=True)
class Source:
    """One source clip: ``human`` sources are retargeted to the canonical skeleton."""

    key: str
    file: str                  # relative to the repository
    animation: str | None
    human: bool
    action: str


FULL_SOURCES = (
    Source("human_walk", "data/human/deepmimic/humanoid3d_walk.txt", None, True, "walk"),
    Source("human_run", "data/human/deepmimic/humanoid3d_run.txt", None, True, "run"),
    Source("human_jump", "data/human/deepmimic/humanoid3d_jump.txt", None, True, "jump"),
    Source("human_idle", "data/characters/zeroad/human_male_spearman.glb", "idle", True, "idle"),
    Source("wuson_walk", "data/characters/wuson/Testwuson.glb", "Wuson_Walk", False, "walk"),
    Source("horse_walk", "data/characters/zeroad/horse.glb", "walk", False, "walk"),
    Source("chicken_walk", "data/characters/zeroad/chicken.glb", "walk", False, "walk"),
    Source("deer_walk", "data/characters/zeroad/deer.glb", "walk", False, "walk"),
)
#: further characters the probe study can train (not in the Table-1 protocol)
EXTRA_SOURCES = (
    Source("wolf_walk", "data/characters/zeroad/wolf.glb", "walk", False, "walk"),
    Source("fox_walk", "data/characters/zeroad/fox.glb", "walk", False, "walk"),
    Source("camel_walk", "data/characters/zeroad/camel.glb", "walk", False, "walk"),
    Source("tiger_walk", "data/characters/zeroad/tiger.glb", "walk", False, "walk"),
)
SOURCES = {s.key: s for s in FULL_SOURCES + EXTRA_SOURCES}

#: the committed default bundles (``models/bundles``) the probe measures as shipped
DEFAULT_BUNDLES = ("wuson-walk", "horse-walk", "spearman-walk")


@dataclass(frozen=True)
class EvalConfig:
    """What ``motions-eval`` runs (defaults = the full protocol)."""

    sources: tuple[str, ...] = tuple(s.key for s in FULL_SOURCES)
    methods: tuple[str, ...] = tuple(METHODS)
    styles: tuple[str, ...] = ("old", "zombie")
    prompt_kinds: tuple[str, ...] = ("motion", "text", "text_unseen")
    model: str = "cpu"                     # TSD preset (and SinMDM's QnA sizes)
    steps: int = 1000                      # training budget per model (all methods; 1/6 of the default preset's 6000)
    batch: int = 8
    max_minutes: float | None = 20.0       # per model (a safety cap: 1000 steps take 2.5-7 CPU min)
    samples: int = 10                      # N per (source, prompt)
    sample_steps: int = dif.DEFAULT_DDIM_STEPS  # DDIM steps
    alpha: float = dif.DEFAULT_ALPHA       # the TSD's content (0) to stylised (1) blend: the bundles' default
    length_factor: float = 2.0             # samples are this × the source length
    ilvr_factor: int = 8                   # SinMDM harmonisation low-pass (frames)
    seed: int = 0
    workers: int = 2
    threads: int = 1
    # 0 A.D. clips per action in the classifiers' library: 20 by a 5-split cross-validation
    # (benchmarks/classifier_cv.py; at 6 the action classifier called the idle source "walk")
    classifier_cap: int = 20
    classifier_styles: tuple[str, ...] | None = None   # None = every operator
    include_zeroad: bool = True            # 0 A.D. bipeds (shared data) in the classifiers' library
    # the probe study (docs/evaluation.md "The motion probe"): the committed bundles as
    # shipped, and further species trained with the default preset, on the text prompts
    probe_bundles: tuple[str, ...] = DEFAULT_BUNDLES
    probe_species: tuple[str, ...] = ("chicken_walk", "wolf_walk", "tiger_walk")
    probe_steps: int | None = None         # None = the default preset's steps
    probe_minutes: float | None = 15.0     # wall-clock cap per probe-study model
    # reuse a species' committed run (models/characters/<species>-walk) when it was trained
    # with the default preset on the same clip, instead of training it again
    probe_reuse: bool = True

    def to_dict(self) -> dict:
        return asdict(self)

    def validate(self) -> None:
        """Raise :class:`EvalError` naming the first unknown source, method or bundle."""
        for s in self.sources + self.probe_species:
            if s not in SOURCES:
                raise EvalError(f"unknown source {s!r}; known: {sorted(SOURCES)}")
        for m in self.methods:
            if m not in METHODS:
                raise EvalError(f"unknown method {m!r}; known: {sorted(METHODS)}")
        for b in self.probe_bundles:
            if not (REPO / "models" / "bundles" / b / "manifest.json").is_file():
                raise EvalError(f"unknown bundle {b!r}: no models/bundles/{b}/manifest.json")


QUICK = EvalConfig(sources=("human_walk", "chicken_walk"), styles=("old",), prompt_kinds=("motion", "text_unseen"),
                   model="cpu", steps=20, batch=2, max_minutes=1.0, samples=2, sample_steps=4, workers=1,
                   classifier_cap=1, classifier_styles=("neutral", "old", "zombie", "proud"), include_zeroad=False,
                   probe_bundles=("wuson-walk",), probe_species=("chicken_walk",), probe_steps=10, probe_minutes=0.5,
                   probe_reuse=False)


@dataclass(frozen=True)
class Prompt:
    """One style prompt of the protocol (the runtime's ``Prompt`` is a user's prompt; this
    is the evaluation's bookkeeping: key, style and kind)."""

    key: str                   # e.g. "old/motion"
    style: str
    kind: str                  # "motion" | "text" | "text_unseen"
    text: str | None

    @property
    def file_key(self) -> str:
        """The key as a file name (``old-motion``)."""
        return self.key.replace("/", "-")


def build_prompts(cfg: EvalConfig) -> list[Prompt]:
    """Per style and prompt kind one :class:`Prompt`: motion prompts have no text, text
    prompts the style's first training phrase, unseen-text ones its first held-out one."""
    from motions_training.style_ops import STYLES

    out = []
    for s in cfg.styles:
        if s not in STYLES:
            raise EvalError(f"unknown style {s!r}; known: {sorted(STYLES)}")
        for kind in cfg.prompt_kinds:
            text = None if kind == "motion" else (STYLES[s].labels[0] if kind == "text" else STYLES[s].held_out_labels[0])
            out.append(Prompt(f"{s}/{kind}", s, kind, text))
    return out


def probe_prompts(cfg: EvalConfig) -> list[Prompt]:
    """The probe study's prompts: one text prompt per style (the issue's "text prompts at
    the default α"), whatever ``cfg.prompt_kinds`` holds."""
    from motions_training.style_ops import STYLES

    return [Prompt(f"{s}/text", s, "text", STYLES[s].labels[0]) for s in cfg.styles]
