"""The evaluation protocol of paper §4.2 / Table 1 on our data (DESIGN §10): our TSD model
against SinMDM, SinMDM* and the ablations, on human (canonical) and non-human sources,
with motion and text style prompts.

Protocol (``EvalConfig``; ``motions-eval`` runs it):

1. **Sources**: canonical-skeleton walk, run, jump and idle clips (DeepMimic walk / run /
   jump and the 0 A.D. spearman's idle, retargeted) and non-human characters (Wuson, the
   0 A.D. horse, chicken and deer walks).
2. **Prompts**: per style, a *motion* prompt (the style operator applied to the DeepMimic
   walker's forward walk, 60 frames), a *text* prompt (a training phrase of the style) and
   an *unseen text* prompt (a held-out paraphrase, never used in stage 1 or 2).
3. **Methods** (same budget: steps, batch, crop, learning-rate schedule, seed; GenMM is
   training-free):
   ``motions`` (TSD), ``sinmdm`` (QnA diffusion trained on the style motion retargeted to
   the character, stylised by ILVR harmonisation with the source; text prompts retrieve
   their style motion from the prompt bank, our substitute for the paper's MDM step),
   ``sinmdm_star`` (trained on the source only, prompt ignored), ``genmm`` (GenMM, Li et
   al. 2023, ``motions_training.genmm``: patches of the style motion retargeted to the
   character, its coarsest level started from the source: the patch analogue of SinMDM's
   ILVR), ``genmm_star`` (GenMM on the source only, prompt ignored), and the ablations
   ``motions_clip`` (MotionCLIP-style: no f_p key), ``motions_no_tet``, ``motions_no_gcl``.
4. **Samples**: N per (source, prompt) of twice the source's length, seeds 0..N-1 (one
   batch, ``seed`` fixed), DDIM.
5. **Metrics** (``motions_training.metrics``), generated motion taken into the canonical
   space the same way for every method (``retarget_to_canonical``; human sources already
   are canonical):
   content FMD (E's content features, mean-pooled f_m per window, vs the source's),
   style FMD (E's f_p vs the style operator applied to the canonical source), Glo-D / Loc-D /
   coverage (GANimator, on the character's own per-frame features vs the source), style
   accuracy (a classifier on the style library's labels), content accuracy (an action
   classifier), foot skating and jitter on the character's own skeleton; the motion probe
   (``motions_training.probe``: speed and spread ratios, seed distance, style separation).
6. **Probe study**: the committed default bundles sampled as a user gets them (the
   runtime, the manifest's default α) and further species trained with the default preset
   (``CharacterTrainConfig()``, capped at ``probe_minutes``), on one text prompt per style.

Ranking (``mean_rank``): per (source, prompt) group and metric, methods are ranked (1 =
best; ties share the mean rank) and ranks are averaged over groups and metrics. Ranked
metrics and directions: :data:`RANKED`. ``mean_rank`` ranks all methods together;
``mean_rank_vs_baselines`` ranks ours against SinMDM, SinMDM*, GenMM and GenMM* only
(:data:`BASELINE_SET`, the comparison of the paper's Table 1 with GenMM added; the
ablations are a separate study).

Modules, by job: ``protocol`` (what runs: methods, metrics, sources, config, prompts),
``data`` (sources, prompt conditioning, sample files), ``methods`` (train and sample each
method; :func:`~motions_training.evaluation.methods.sample_tsd` is the one call into the
TSD sampler), ``runner`` (the job plan and the process pool), ``classifier``, ``measure``
(the metrics' rows), ``probe_section``, ``ranking``, ``report``, ``pipeline``
(:func:`evaluate`, the whole protocol) and ``cli`` (``motions-eval``).
"""

from motions_training.evaluation.classifier import Classifier, Classifiers, build_classifiers, motion_descriptor
from motions_training.evaluation.pipeline import evaluate
from motions_training.evaluation.protocol import (BASELINE_SET, METHODS, METRICS, QUICK, RANKED, SOURCES, EvalConfig,
                                                  EvalError, Prompt, Source)
from motions_training.evaluation.ranking import bootstrap_best, mean_ranks

__all__ = ["BASELINE_SET", "METHODS", "METRICS", "QUICK", "RANKED", "SOURCES", "Classifier", "Classifiers", "EvalConfig",
           "EvalError", "Prompt", "Source", "bootstrap_best", "build_classifiers", "evaluate", "mean_ranks",
           "motion_descriptor"]
