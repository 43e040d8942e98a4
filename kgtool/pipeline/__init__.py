"""`kgtool pipeline`: every stage in order on the embedded defaults, reusing what is up to date.

    build-graph (demo VG corpus) -> export-glove (offline source) -> scenes (built-in) -> build-m (four
    rooms) -> [encoder -> features, when a visual model is chosen] -> train (MJOLNIR-o and its ablations by
    default, within a budget) -> episodes -> eval (vs Random) -> report

Each stage is called as a FUNCTION (no subprocesses), with its artifact passed explicitly to the next stage,
so a stage is reused exactly when its own fingerprint (parameters, inputs, upstream versions) is unchanged:
a second run with the same options only re-reads the artifacts.

Budgets (``--budget``):

- ``tiny``: for CI and smoke tests, about 2 minutes on 2 cores, most of it generating the built-in scenes
  (48 training episodes per model, 5 evaluation episodes per room);
- ``small`` (default): about 15 minutes in total on 2 cores (MJOLNIR-o alone, 70,000 training episodes at
  the trainer's defaults, 250 evaluation episodes per room);
- ``repro``: Table 3's four MJOLNIR-o variants, an hour each on every core (about 4 hours), each
  validation also on the training floorplans (the eval report's convergence figure);
- ``paper``: the paper's protocol (3M training episodes per model, 250 evaluation episodes per room, three
  evaluation seeds) — days on a workstation;
- an integer N: N training episodes per model, otherwise ``small``.

Visual models (``--models mjolnir-r,baseline,scene-priors``) add two stages before training: the stand-in
ResNet-18 encoder (pretrained on the built-in scenes' training floorplans; skipped with ``--resnet-weights``)
and the feature maps of every state of every built-in floorplan. Both are computed once and reused. The
budget sets their size (``small``: frames rendered at 112 x 112, encoded at 112, float16 maps: about half an
hour and 12 GB on 2 free cores; ``paper``: AI2-THOR's 300 x 300 frames at 224, float32).
"""

from kgtool.pipeline.budgets import (
                                     BUDGETS,
                                     DEFAULT_MODELS,
                                     MODEL_PRESETS,
                                     ROOMS,
                                     Budget,
                                     PipelineConfig,
                                     PipelineResult,
                                     StageLine,
                                     budget_from,
                                     expand_models,
                                     split_variant,
)
from kgtool.pipeline.stages import STAGES, run_pipeline, visual_stages

__all__ = ["BUDGETS", "DEFAULT_MODELS", "MODEL_PRESETS", "ROOMS", "STAGES", "Budget", "PipelineConfig",
           "PipelineResult", "StageLine", "budget_from", "expand_models", "run_pipeline", "split_variant",
           "visual_stages"]
