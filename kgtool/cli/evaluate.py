"""CLI commands of the evaluate stage (registered by `register`): `kgtool episodes`, `kgtool eval`."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Optional

import typer

from kgtool.cli.common import DEFAULT_OUT, ChoicesHelp, ForceOption, OutOption, echo, echo_reused, handle_errors
from kgtool.evaluate.config import EpisodesConfig, EvalConfig
from kgtool.vocab import parse_name_list


def table_lines(table: dict[str, dict[str, float]]) -> list[str]:
    """The results table of ``kgtool eval`` / ``kgtool pipeline`` as printed lines."""
    def f(v):
        return "   —" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:5.1f}"

    lines = [f"  {'model':24s} SR L>=1  SPL L>=1  SR L>=5  SPL L>=5"]
    for label, row in table.items():
        lines.append(f"  {label:24s} {f(row.get('SR L>=1'))}    {f(row.get('SPL L>=1'))}     "
                     f"{f(row.get('SR L>=5'))}    {f(row.get('SPL L>=5'))}")
    return lines


@handle_errors
def episodes_cmd(
    per_room: Annotated[int, typer.Option(
        "--per-room", help="Episodes per room type (paper: 250).")] = EpisodesConfig.per_room,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the draw.")] = EpisodesConfig.seed,
    rooms: Annotated[str, typer.Option(
        "--rooms", help="Comma-separated room types ({rooms}), in this order.")] = ",".join(EpisodesConfig.rooms),
    floorplans: Annotated[Optional[str], typer.Option(
        "--floorplans", help="Floorplans to draw from, e.g. 21-30,221-230. Default: each room's test split.")] = None,
    scenes: Annotated[Optional[str], typer.Option(
        "--scenes", help="Scenes artifact (e.g. builtin, alfred/v2, a version folder). Default: the latest.")] = None,
    targets: Annotated[Optional[str], typer.Option(
        "--targets", help="Comma-separated target types: only episodes of these (e.g. the --holdout-targets of "
                          "a run), or a named split's held-out types (ssnet-18-4, ssnet-14-8); rooms with none of "
                          "them are skipped. Default: every target.")] = None,
    savn: Annotated[Optional[list[Path]], typer.Option(
        "--savn", exists=True, dir_okay=False, readable=True,
        help="Read SAVN episode lists (<room>_test.json) or MJOLNIR's (test_val_split/<room>_test.pkl, "
             "read as data only) instead of drawing; repeatable.")] = None,
    name: Annotated[Optional[str], typer.Option(
        "--name", help="Artifact name (default: 'default', or 'savn' with --savn).")] = None,
    out: OutOption = DEFAULT_OUT,
    force: ForceOption = False,
) -> None:
    """Draw (or import from SAVN) the evaluation episode list every model is evaluated on."""
    from kgtool.artifacts import ArtifactStore  # lazy: CLI start-up
    from kgtool.cli.rewards import parse_floorplans  # lazy: CLI start-up
    from kgtool.errors import KgtoolError  # lazy: CLI start-up
    from kgtool.evaluate.episodes import generate_episodes  # lazy: CLI start-up
    from kgtool.evaluate.savn_episodes import import_savn_episodes  # lazy: CLI start-up
    from kgtool.vocab import room_by_name  # lazy: CLI start-up

    store = ArtifactStore(out)
    if savn and targets is not None:
        raise KgtoolError("--targets cannot be given with --savn (SAVN's lists are read as they are)")
    if savn:
        res = import_savn_episodes(store, list(savn), name=name or "savn", scenes=scenes, force=force)
    else:
        room_names = tuple(room_by_name(r).name for r in parse_name_list(rooms) or ())
        target_names = parse_name_list(targets)
        cfg = EpisodesConfig(per_room=per_room, seed=seed, rooms=room_names,
                             floorplans=parse_floorplans(floorplans) if floorplans else None, targets=target_names,
                             name=name or "default", scenes=scenes)
        res = generate_episodes(store, cfg, force=force)
    if res.reused:
        echo_reused(res.artifact.ref)
    else:
        echo(f"wrote {res.artifact.ref}: {len(res.episodes)} episodes "
             f"({', '.join(f'{n} {r}' for r, n in res.counts.items())})")
    for room_name, reason in res.skipped.items():
        echo(f"  skipped {room_name}: {reason}")
    echo(f"  {res.artifact.path / 'episodes.json'}")

@handle_errors
def eval_cmd(
    run: Annotated[Optional[list[str]], typer.Option(
        "--run", help="A training run to evaluate (name, name/vN or a version folder); repeatable.")] = None,
    random: Annotated[bool, typer.Option("--random", help="Also evaluate the Random baseline.")] = EvalConfig.random,
    checkpoint: Annotated[str, typer.Option(
        "--checkpoint", help="best (chosen on validation), last, or a checkpoint file.")] = EvalConfig.checkpoint,
    episodes: Annotated[Optional[str], typer.Option(
        "--episodes",
        help="Episode list artifact (default: episodes/default, drawn when missing).")] = EvalConfig.episodes,
    scenes: Annotated[Optional[str], typer.Option(
        "--scenes", help="Scenes artifact (default: the one the episode list was drawn from).")] = EvalConfig.scenes,
    stop: Annotated[Optional[list[str]], typer.Option(
        "--stop", help="Stopping rule, one of {stops}: sampled (only Done ends a success), sampled+env (the "
                       "environment also ends the episode when it sees the target); repeatable, the first fills "
                       "Tables 1 and 2 (default sampled).")] = None,
    seeds: Annotated[int, typer.Option("--seeds", help="Evaluation seeds (the policy samples).")] = EvalConfig.seeds,
    seed: Annotated[int, typer.Option("--seed", help="First evaluation seed.")] = EvalConfig.seed,
    workers: Annotated[int, typer.Option("--workers", help="Processes; 0 = every core.")] = EvalConfig.workers,
    report: Annotated[str, typer.Option("--report", help="Report format: {reports}.")] = EvalConfig.report,
    max_steps: Annotated[int, typer.Option("--max-steps", help="Step limit of an episode.")] = EvalConfig.max_steps,
    max_steps_living_room: Annotated[int, typer.Option(
        "--max-steps-living-room", help="Step limit in living rooms.")] = EvalConfig.max_steps_living_room,
    bootstrap: Annotated[int, typer.Option(
        "--bootstrap", help="Bootstrap resamples of the 95 % intervals.")] = EvalConfig.bootstrap,
    name: Annotated[str, typer.Option("--name", help="Eval artifact name.")] = EvalConfig.name,
    graph_controls: Annotated[bool, typer.Option(
        "--graph-controls", help="Also evaluate every run that has a graph with it replaced by a degree-preserving "
                                 "rewiring and by an empty graph, on the same episodes and seeds (the report's "
                                 "'What the graph buys').")] = EvalConfig.graph_controls,
    graph_control_seed: Annotated[int, typer.Option(
        "--graph-control-seed", help="Seed of the rewiring.")] = EvalConfig.graph_control_seed,
    out: OutOption = DEFAULT_OUT,
    force: ForceOption = False,
) -> None:
    """Evaluate runs (and Random) on one episode list; write report.md, results.json, episodes.csv."""
    from kgtool.artifacts import ArtifactStore  # lazy: CLI start-up
    from kgtool.evaluate.stage import evaluate  # lazy: CLI start-up

    cfg = EvalConfig(runs=tuple(run or ()), random=random, checkpoint=checkpoint, episodes=episodes,
                     scenes=scenes, stop=tuple(stop or EvalConfig.stop), seeds=seeds, seed=seed,
                     max_steps=max_steps, max_steps_living_room=max_steps_living_room, report=report,
                     bootstrap=bootstrap, name=name, workers=workers, graph_controls=graph_controls,
                     graph_control_seed=graph_control_seed)
    res = evaluate(ArtifactStore(out), cfg, force=force)
    for note in res.notes:
        echo(note)
    if res.reused:
        echo_reused(res.artifact.ref)
    else:
        echo(f"wrote {res.artifact.ref}: {res.n_episodes} episodes from {res.episodes.ref if res.episodes else '?'}")
    for line in table_lines(res.table):
        echo(line)
    from kgtool.evaluate.versus_random import not_better_lines  # lazy: CLI start-up

    for line in not_better_lines(res.versus_random):
        echo(line)
    for line in graph_control_lines(res.graph_controls):
        echo(line)
    echo(f"report: {res.report}")


def graph_control_lines(rows: dict[str, dict]) -> list[str]:
    """The lines ``kgtool eval --graph-controls`` prints: per run, own graph minus each control (SR L>=1)."""
    lines = []
    for label, e in rows.items():
        parts = [f"{label}: own graph SR {e['own']['SR L>=1']:.1f}"]
        for control in ("rewired", "empty"):
            v, lo, hi = e[f"own_minus_{control}"]
            parts.append(f"minus {control} {v:+.1f} [{lo:+.1f}, {hi:+.1f}]")
        lines.append("  graph controls: " + ", ".join(parts))
    return lines


def register(app: typer.Typer) -> None:
    """Add this stage's commands to the main app."""
    app.command("episodes", cls=ChoicesHelp)(episodes_cmd)
    app.command("eval", cls=ChoicesHelp)(eval_cmd)
