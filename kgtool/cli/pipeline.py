"""CLI command of the pipeline (registered by `register`): `kgtool pipeline`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from kgtool.cli.common import DEFAULT_OUT, ChoicesHelp, ForceOption, OutOption, echo, handle_errors
from kgtool.cli.evaluate import graph_control_lines, table_lines
from kgtool.vocab import parse_name_list


@handle_errors
def pipeline_cmd(
    budget: Annotated[str, typer.Option(
        "--budget", help="A preset, one of {budgets} (tiny: CI, about 2 min; small: about 15 min on 2 cores; "
                         "repro: the Table 3 reproduction, one hour per MJOLNIR-o variant; paper: 3M episodes per "
                         "model), or a number of training episodes per model.")] = "small",
    models: Annotated[Optional[str], typer.Option(
        "--models", help="Comma-separated models to train and evaluate, of {models}. Default: mjolnir-o and its "
                         "ablations mjolnir-o-no-g, mjolnir-o-w (repro: also mjolnir-o:no-pr, MJOLNIR-o without "
                         "partial rewards). all: every trained row of Table 1 (mjolnir-o, mjolnir-r, savn, "
                         "scene-priors, baseline). Visual models (mjolnir-r, savn, baseline, "
                         "scene-priors) add the encoder and features stages, built once for all of them.")] = None,
    random: Annotated[bool, typer.Option("--random/--no-random", help="Evaluate the Random baseline.")] = True,
    graph_controls: Annotated[bool, typer.Option(
        "--graph-controls/--no-graph-controls", help="Evaluate each run with a graph again with it rewired "
                                                     "and emptied (the report's 'What the graph buys').")] = True,
    workers: Annotated[int, typer.Option(
        "--workers", help="Processes for training and evaluation; 0 = every core.")] = 0,
    seed: Annotated[int, typer.Option("--seed", help="Seed of scenes, training and the episode draw.")] = 0,
    report: Annotated[str, typer.Option("--report", help="Report format: {reports}.")] = "md",
    resnet_weights: Annotated[Optional[Path], typer.Option(
        "--resnet-weights", exists=True, dir_okay=False, readable=True,
        help="Visual models: a torchvision-format ResNet-18 checkpoint (e.g. ImageNet's) to encode frames "
             "with, instead of the stand-in pretrained on the built-in scenes.")] = None,
    graph: Annotated[Optional[str], typer.Option(
        "--graph", help="Train on this graph artifact (e.g. mjolnir, imported from MJOLNIR's adjmat.npy by "
                        "kgtool build-graph --adjacency) instead of building one from the demo corpus (or "
                        "./data/vg).")] = None,
    out: OutOption = DEFAULT_OUT,
    force: ForceOption = False,
) -> None:
    """Every stage in order on the embedded defaults (graph -> embeddings -> scenes -> M -> train -> eval)."""
    from kgtool.artifacts import ArtifactStore  # lazy: CLI start-up
    from kgtool.pipeline import (  # lazy: CLI start-up
        DEFAULT_MODELS,
        PipelineConfig,
        budget_from,
        expand_models,
        run_pipeline,
    )

    chosen = parse_name_list(models)
    cfg = PipelineConfig(budget=budget, models=chosen, random=random, graph_controls=graph_controls,
                         workers=workers, seed=seed, report=report,
                         resnet_weights=str(resnet_weights) if resnet_weights is not None else None, graph=graph)
    b = budget_from(budget)
    per_model = (f"{b.train_minutes:g} training minutes" if b.train_minutes else f"{b.train_episodes:,} training "
                 "episodes")
    echo(f"pipeline, budget {b.name}: {per_model} per model "
         f"({', '.join(expand_models(chosen or b.models or DEFAULT_MODELS))}), {b.eval_per_room} evaluation episodes "
         f"per room; artifacts under {out}")
    res = run_pipeline(ArtifactStore(out), cfg, force=force, log=echo)
    for line in table_lines(res.table):
        echo(line)
    for line in graph_control_lines(res.graph_controls):
        echo(line)
    echo(f"report: {res.report}")


def register(app: typer.Typer) -> None:
    """Add this stage's commands to the main app."""
    app.command("pipeline", cls=ChoicesHelp)(pipeline_cmd)
