"""CLI commands of the train stage (registered by `register`)."""

from __future__ import annotations

from typing import Annotated, Optional

import typer

from kgtool.cli.common import DEFAULT_OUT, ChoicesHelp, ForceOption, OutOption, echo, handle_errors
from kgtool.train.config import DEFAULT_LR, PAPER_EPISODES, TrainConfig, preset_config


@handle_errors
def train_cmd(
    model: Annotated[Optional[str], typer.Option("--model", help="Registered model: {models} (default "
                                                 f"{TrainConfig.model}).")] = None,
    episodes: Annotated[Optional[int], typer.Option("--episodes", help="Total training episodes of the run "
                                                    f"(default {PAPER_EPISODES:,} when no --minutes).")] = None,
    minutes: Annotated[Optional[float], typer.Option("--minutes", help="Wall-clock budget of this invocation.")] = None,
    workers: Annotated[Optional[int], typer.Option("--workers", help="A3C worker processes (default: cores).")] = None,
    seed: Annotated[Optional[int], typer.Option("--seed", help=f"Master seed (default {TrainConfig.seed}).")] = None,
    name: Annotated[Optional[str], typer.Option("--name", help="Run name (default: the model name).")] = None,
    graph: Annotated[Optional[str], typer.Option("--graph", help="Graph artifact (default: latest).")] = None,
    graph_control: Annotated[Optional[str], typer.Option(
        "--graph-control", help="Train on a control graph in place of --graph's: rewired (degree-preserving, "
                                "seeded by --graph-control-seed) or empty (no edge).")] = None,
    graph_control_seed: Annotated[Optional[int], typer.Option(
        "--graph-control-seed", help=f"Seed of the rewiring (default {TrainConfig.graph_control_seed}).")] = None,
    embeddings: Annotated[Optional[str], typer.Option(
        "--embeddings", help="Embeddings artifact (default: latest).")] = None,
    scenes: Annotated[Optional[str], typer.Option("--scenes", help="Scene set artifact (default: latest).")] = None,
    features: Annotated[Optional[str], typer.Option(
        "--features", help="Visual models: the features artifact to read (default: the latest of the scene "
                           "set).")] = None,
    no_partial_reward: Annotated[bool, typer.Option("--no-partial-reward", help="Train without MJOLNIR's partial "
                                                    "rewards (the plain SAVN reward).")] = False,
    train_adjacency: Annotated[bool, typer.Option("--train-adjacency", help="Train the normalised adjacency "
                                                  "(the released code did, silently).")] = False,
    resume: Annotated[Optional[str], typer.Option("--resume", help="Continue a run: NAME (its unfinished "
                                                  "folder, else its latest version) or NAME/vN; only budgets, "
                                                  "workers, --lr, checkpoint and validation options may be "
                                                  "given with it.")] = None,
    lr: Annotated[Optional[float], typer.Option("--lr", help="Learning rate (default: the model's own, chosen on "
                                                 f"validation floorplans, else {DEFAULT_LR:g}; the paper's 1e-4 "
                                                 "is --preset paper).")] = None,
    lr_schedule: Annotated[Optional[str], typer.Option("--lr-schedule", help="constant or linear (from --lr to "
                                                       "zero at the end of the budget: --minutes, else "
                                                       f"--episodes; default {TrainConfig.lr_schedule}).")] = None,
    envs_per_worker: Annotated[Optional[int], typer.Option("--envs-per-worker", help="Episodes stepped together "
                                                           "per worker (default 16; SAVN 8).")] = None,
    rollout_steps: Annotated[Optional[int], typer.Option("--rollout-steps", help="Steps per update "
                                                         f"(default {TrainConfig.rollout_steps}).")] = None,
    refill: Annotated[Optional[bool], typer.Option("--refill/--no-refill", help="A row whose episode ends starts "
                                                   "the next one at once (default); --no-refill: each batch "
                                                   "of episodes runs to its end.")] = None,
    checkpoint_every: Annotated[Optional[int], typer.Option("--checkpoint-every", help="Episodes between "
                                                            "checkpoints + validation (default "
                                                            f"{TrainConfig.checkpoint_every}).")] = None,
    checkpoint_minutes: Annotated[Optional[float], typer.Option(
        "--checkpoint-minutes", help="... or minutes "
                                     f"(default {TrainConfig.checkpoint_minutes:g}).")] = None,
    val_episodes: Annotated[Optional[int], typer.Option("--val-episodes", help="Validation episodes per room "
                                                        f"type (default {TrainConfig.val_episodes_per_room}).")] = None,
    train_sr_episodes: Annotated[Optional[int], typer.Option(
        "--train-sr-episodes", help="At every validation also N episodes per room type on the training "
                                    "floorplans (a fixed list), their SR beside the validation SR in "
                                    "validation.csv and the eval report's convergence figure (default 0: "
                                    "off).")] = None,
    dropout: Annotated[Optional[float], typer.Option("--dropout", help="Dropout on the LSTM input (default: the "
                                                     "model's own; MJOLNIR-o 0 as its release, the visual models "
                                                     "0.25).")] = None,
    prev_action: Annotated[Optional[str], typer.Option("--prev-action", help="MJOLNIR-o's previous-action input: "
                                                       f"index or probs (the release's; default "
                                                       f"{TrainConfig.prev_action}).")] = None,
    graph_unit: Annotated[Optional[str], typer.Option("--graph-unit", help="The unit of MJOLNIR-o's graph "
                                                        "stages: relu (the release's), leaky or norm "
                                                        f"(default {TrainConfig.graph_unit}).")] = None,
    graph_init: Annotated[Optional[str], typer.Option("--graph-init", help="How MJOLNIR-o's graph embedding "
                                                      "starts: default or zero (it adds nothing until training "
                                                      f"makes it; default {TrainConfig.graph_init}).")] = None,
    vectors: Annotated[Optional[str], typer.Option("--vectors", help="How the word vectors are prepared: raw "
                                                   "(as exported, the paper's), center, standardize, or pca:K "
                                                   "(K principal directions; a 300-d table at a 50-d cost) "
                                                   f"(default {TrainConfig.vectors}).")] = None,
    start_method: Annotated[Optional[str], typer.Option(
        "--start-method", help="Worker start method: fork or spawn (default "
                               f"{TrainConfig.start_method}).")] = None,
    rooms: Annotated[Optional[str], typer.Option("--rooms", help="Comma-separated room types to train on, of "
                                                 "{rooms} (default: all; rooms the scene set lacks are "
                                                 "skipped).")] = None,
    holdout_targets: Annotated[Optional[str], typer.Option("--holdout-targets", help="Comma-separated target "
                                                           "types no training or validation episode has, e.g. "
                                                           "Mug,CD,Towel,Vase, or a named split: ssnet-18-4, "
                                                           "ssnet-14-8 (they stay in the graph and the "
                                                           "vocabulary; evaluate on them with kgtool episodes "
                                                           "--targets).")] = None,
    backend: Annotated[str, typer.Option("--backend", help="local (worker processes on this machine) or ray "
                                         "(a Ray cluster; pip install 'kgtool\\[ray]', docs/ray.md).")] = "local",
    address: Annotated[Optional[str], typer.Option("--address", help="--backend ray: auto or HOST:PORT of a "
                                                   "running cluster (default: a private local instance).")] = None,
    max_staleness: Annotated[Optional[int], typer.Option("--max-staleness", help="--backend ray: drop gradients "
                                                         "computed on weights more than K versions old "
                                                         "(default 2 x workers).")] = None,
    preset: Annotated[Optional[str], typer.Option("--preset", help="Settings to start from: kgtool (the "
                                                  "defaults, chosen for CPU-hour budgets) or paper (the paper's "
                                                  "hyper-parameters and the release's forward pass); options "
                                                  "given beside it win.")] = None,
    finish: Annotated[bool, typer.Option("--finish", help="With --resume NAME of an unfinished (interrupted) "
                                         "run: train nothing, make it the version runs/NAME/vN as it is.")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", help="No live progress display.")] = False,
    out: OutOption = DEFAULT_OUT,
    force: ForceOption = False,
) -> None:
    """Train an A3C agent (MJOLNIR-o by default) on the scene set; writes outputs/runs/<name>/vN."""
    from kgtool.artifacts import ArtifactStore  # lazy: CLI start-up
    from kgtool.errors import KgtoolError  # lazy: CLI start-up
    from kgtool.train.ray_connect import backend_options  # lazy: CLI start-up
    from kgtool.train.runs import train  # lazy: CLI start-up

    ray_options = backend_options(backend, address, max_staleness)
    given = {
        "model": model, "episodes": episodes, "minutes": minutes, "workers": workers, "seed": seed, "name": name,
        "graph": graph, "graph_control": graph_control, "graph_control_seed": graph_control_seed,
        "embeddings": embeddings, "scenes": scenes, "lr": lr, "lr_schedule": lr_schedule,
        "envs_per_worker": envs_per_worker, "rollout_steps": rollout_steps, "refill": refill,
        "checkpoint_every": checkpoint_every, "checkpoint_minutes": checkpoint_minutes,
        "val_episodes_per_room": val_episodes, "train_sr_episodes_per_room": train_sr_episodes,
        "start_method": start_method, "dropout": dropout,
        "prev_action": prev_action, "vectors": vectors, "graph_unit": graph_unit, "graph_init": graph_init,
    }
    if rooms is not None:
        given["rooms"] = tuple(r.strip() for r in rooms.split(",") if r.strip())
    if holdout_targets is not None:
        given["holdout_targets"] = tuple(t.strip() for t in holdout_targets.split(",") if t.strip())
    if no_partial_reward:
        given["partial_reward"] = False
    if train_adjacency:
        given["train_adjacency"] = True
    store = ArtifactStore(out)
    if resume is not None:  # every option given is applied or refused (train.config.RESUME_CHANGEABLE)
        if preset is not None:
            raise KgtoolError(f"{resume}: --preset cannot be given with --resume (a resumed run keeps its own)")
        overrides = {k: v for k, v in given.items() if v is not None}
        result = train(store, TrainConfig(), resume=resume, force=force, progress=not quiet,
                       overrides=overrides, log=echo, backend=backend, ray_options=ray_options,
                       features=features, finish=finish)
    else:
        if finish:
            raise KgtoolError("--finish needs --resume NAME of an unfinished run")
        cfg = preset_config(preset or "kgtool", **{k: v for k, v in given.items() if v is not None})
        result = train(store, cfg, force=force, progress=not quiet, log=echo, backend=backend,
                       ray_options=ray_options, features=features)
    if result.reused:
        return
    for m in result.messages:
        echo(m)
    if result.best:
        echo(f"best checkpoint (validation floorplans): {result.best['checkpoint']}  "
             f"SR {100 * result.best['sr']:.1f}%  SPL {100 * result.best['spl']:.1f}%")
    if result.artifact is None:  # interrupted: nothing became a version
        name = result.run_dir.parent.name
        echo(f"interrupted; continue with: kgtool train --resume {name} (or keep it as a version as it is: "
             f"kgtool train --resume {name} --finish)")
        raise typer.Exit(130)
    echo(f"wrote {result.artifact.path}")


def register(app: typer.Typer) -> None:
    """Add this stage's commands to the main app."""
    app.command("train", cls=ChoicesHelp)(train_cmd)
