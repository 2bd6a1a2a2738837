"""The style and action classifiers of the evaluation (style accuracy, content accuracy):
softmax regression on a fixed-length clip descriptor, trained on the style library."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from motions_runtime import paths
from motions_runtime.features import motion_to_features
from motions_runtime.motion import Motion

from motions_training.evaluation.data import load_source
from motions_training.evaluation.protocol import SOURCES, EvalConfig, EvalError


def motion_descriptor(canon: Motion) -> np.ndarray:
    """A fixed-length description of a canonical clip for the classifiers: per joint the
    temporal mean and std of its 6-D rotation, the root channels' mean and std, and per
    joint the mean speed and mean height above the root (FK, metres)."""
    f = motion_to_features(canon, 1.0)
    pos = canon.positions()
    speed = np.linalg.norm(np.diff(pos, axis=0), axis=-1).mean(0) * canon.fps if len(pos) > 1 else np.zeros(pos.shape[1])
    height = (pos[..., 1] - pos[:, :1, 1]).mean(0)
    return np.concatenate([f.mean(0), f.std(0), speed, height]).astype(np.float32)


class Classifier:
    """Softmax regression on standardised :func:`motion_descriptor` vectors (torch, L2)."""

    def __init__(self, classes: list[str]):
        self.classes = list(classes)

    def fit(self, x: np.ndarray, y: np.ndarray, *, weight_decay: float = 1e-3, steps: int = 300, seed: int = 0):
        import torch

        self.mean, self.std = x.mean(0), x.std(0) + 1e-6
        xt = torch.from_numpy(((x - self.mean) / self.std).astype(np.float32))
        yt = torch.from_numpy(y.astype(np.int64))
        g = torch.Generator().manual_seed(seed)
        w = torch.nn.Linear(x.shape[1], len(self.classes))
        with torch.no_grad():
            w.weight.normal_(0, 0.01, generator=g)
            w.bias.zero_()
        opt = torch.optim.LBFGS(w.parameters(), max_iter=steps, line_search_fn="strong_wolfe")

        def closure():
            opt.zero_grad()
            loss = torch.nn.functional.cross_entropy(w(xt), yt) + weight_decay * (w.weight ** 2).sum()
            loss.backward()
            return loss

        opt.step(closure)
        self.w = w.weight.detach().numpy().T.copy()
        self.b = w.bias.detach().numpy().copy()
        return self

    def predict(self, x: np.ndarray) -> np.ndarray:
        return np.argmax(((x - self.mean) / self.std) @ self.w + self.b, axis=-1)

    def accuracy(self, x: np.ndarray, y: np.ndarray) -> float:
        return float(np.mean(self.predict(x) == y)) if len(y) else float("nan")


@dataclass
class Classifiers:
    """The fitted style and action classifiers, their held-out accuracies and the style
    library they were trained on."""

    style: Classifier
    action: Classifier
    style_heldout_acc: float
    action_heldout_acc: float
    windows: int
    library: list = field(repr=False, default_factory=list)


def build_classifiers(cfg: EvalConfig, seed: int = 0) -> Classifiers:
    """Style and action classifiers on the style library: the operators applied to the
    bundled DeepMimic clips (and, with ``include_zeroad``, the 0 A.D. biped walks, runs and
    idles of the shared data, ``classifier_cap`` per action), 60-frame windows; accuracy
    on held-out source clips (``style_library.split``)."""
    from motions_training.style_data import _cap_per_action
    from motions_training.style_library import build_style_library, load_default_sources, split

    srcs = load_default_sources(paths.data_dir(), include=("deepmimic",))
    shared = paths.shared_data_dir()
    if cfg.include_zeroad and shared.is_dir():
        srcs += _cap_per_action(load_default_sources(shared, include=("zeroad",),
                                                     zeroad_actions=("walk", "run", "idle")), cfg.classifier_cap, seed)
    elif not cfg.include_zeroad:
        keep = {"walk", "run", "jump"}
        srcs = [s for s in srcs if s[1] in keep]
        srcs = _cap_per_action(srcs, cfg.classifier_cap, seed)
    # the spearman's idle (the human idle source) stands for idle when 0 A.D. bipeds are absent
    if not any(a == "idle" for _, a, _ in srcs):
        srcs.append((load_source(SOURCES["human_idle"]), "idle", "spearman/idle"))
    lib = build_style_library(srcs, window=60, stride=30, styles=cfg.classifier_styles, intensities=(1.0,), seed=seed)
    if not lib:
        raise EvalError("the classifiers' style library is empty")
    train, test = split(lib, 0.2, seed=seed)
    styles = sorted({s.style for s in lib})
    actions = sorted({s.action for s in lib})
    xd = {id(s): motion_descriptor(s.motion) for s in lib}

    def arr(ss, names, attr):
        return (np.stack([xd[id(s)] for s in ss]), np.array([names.index(getattr(s, attr)) for s in ss]))

    xs, ys = arr(train, styles, "style")
    xa, ya = arr(train, actions, "action")
    sc = Classifier(styles).fit(xs, ys, seed=seed)
    ac = Classifier(actions).fit(xa, ya, seed=seed)
    ts = arr(test, styles, "style") if test else (np.zeros((0, xs.shape[1])), np.zeros(0, int))
    ta = arr(test, actions, "action") if test else (np.zeros((0, xa.shape[1])), np.zeros(0, int))
    return Classifiers(sc, ac, sc.accuracy(*ts), ac.accuracy(*ta), len(lib), lib)


def window_descriptors(canon: Motion, window: int = 60, stride: int = 30) -> np.ndarray:
    """:func:`motion_descriptor` of every ``window``-frame window (stride ``stride``)."""
    w = min(window, canon.num_frames)
    return np.stack([motion_descriptor(canon.slice(s, s + w)) for s in range(0, canon.num_frames - w + 1, stride)])
