"""The evaluation report: tables shaped like the paper's, figures, and the machine-readable results.

Everything is first laid out as a list of *blocks* (:mod:`kgtool.evaluate.blocks`), then rendered to Markdown
(``report.md``, always) and, with ``--report html``, to a self-contained HTML page (``report.html``) from the
same blocks, so the two never disagree. The figures are drawn by :mod:`kgtool.evaluate.plots`.

Files written into the eval artifact:

- ``report.md`` / ``report.html``;
- ``results.json``: configuration, models, artifacts used, Table 1 numbers (flat), every aggregate with
  intervals and seed spread, per stopping rule; ``convergence``: per model kind, the training-floorplan gap;
- ``episodes.csv``: one row per (stopping rule, model, seed, episode);
- ``graph_controls.csv`` (``--graph-controls``): the same rows for each run evaluated with a control graph
  (model ``"<label> [rewired]"``, ``"<label> [empty]"``), under the first stopping rule;
- ``failures.csv``: per (stopping rule, model, seed, episode) its outcome, first sight of the target, parents
  seen and actions (``kgtool.evaluate.failures``, the report's "Where episodes fail" section);
- ``trajectories.json``: the visited state keys of every episode of the first stopping rule and seed;
- ``savn_results.json``: per stopping rule and model, the means in the layout of SAVN / MJOLNIR's released
  evaluation (``GreaterThan/1/success``...), for scripts written for their outputs;
- ``figures/*.png``: learning curves, convergence (SR on training against validation floorplans, when the
  runs measured it), SR/SPL bars per room and model, top-down trajectory maps, the action mix over time.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

from kgtool.evaluate import failures, paper
from kgtool.evaluate.blocks import Block, fmt, pair, paper_pair, render_html, render_markdown, room_title
from kgtool.evaluate.convergence import convergence_section
from kgtool.evaluate.graph_controls import graph_control_blocks
from kgtool.evaluate.metrics import (
    END_KINDS,
    aggregate,
    episodes_ended_otherwise,
    paired_difference,
)
from kgtool.evaluate.order import order_blocks
from kgtool.evaluate.plots import pick_trajectories, plot_learning_curves, plot_room_bars, plot_trajectories
from kgtool.evaluate.report_files import (
    results_json,
    write_episode_rows,
    write_json_results,
    write_trajectories,
)
from kgtool.evaluate.versus_random import versus_random
from kgtool.train.curve import read_run_curves


def write_report(
    folder: Path,
    *,
    cfg,
    models: Sequence[Any],
    episodes: Sequence[Any],
    traces: dict[str, list[Any]],
    scene_set,
    episodes_artifact,
    m_artifacts: dict[str, Any],
    rooms: dict[str, Any],
    episode_targets: Sequence[str] | None = None,
    graph_controls: dict[str, Any] | None = None,
    control_traces: Sequence[Any] = (),
) -> dict[str, Any]:
    """Write every report file into ``folder``; returns the ``results.json`` content.

    ``episode_targets``: the target types the episode list was drawn for (``kgtool episodes --targets``);
    ``graph_controls``: kgtool.evaluate.graph_controls's rows (``--graph-controls``), ``control_traces`` the
    traces they were computed from (written to ``graph_controls.csv``)."""
    folder = Path(folder)
    figs = folder / "figures"
    figs.mkdir(parents=True, exist_ok=True)
    main_stop = cfg.stop[0]
    present_rooms = list(dict.fromkeys(e.room for e in episodes))
    room_order = [r for r in paper.ROOM_ORDER if r in present_rooms] + [r for r in present_rooms
                                                                         if r not in paper.ROOM_ORDER]
    aggs = {stop: aggregate([t.result for t in traces[stop]], room_order, n_resamples=cfg.bootstrap,
                            seed=cfg.seed) for stop in cfg.stop}
    agg = aggs[main_stop]

    write_episode_rows(folder / "episodes.csv", cfg.stop, traces)
    if control_traces:
        write_episode_rows(folder / "graph_controls.csv", cfg.stop[:1], {cfg.stop[0]: list(control_traces)})
    worlds = write_trajectories(folder, traces[main_stop], main_stop, cfg.seed, scene_set)
    figures, traj_model = _plot_figures(figs, cfg, models, agg, room_order, traces[main_stop], worlds, scene_set,
                                        {r: tuple(rooms[r].parents) if r in rooms else () for r in present_rooms})

    blocks = _intro_blocks(cfg, episodes, room_order, episodes_artifact, scene_set)
    table_blocks, sections = _tables(cfg, models, traces, aggs, room_order, graph_controls)
    blocks += table_blocks
    conv_blocks, sections["convergence"] = convergence_section(models, figs, figures)  # kgtool.evaluate.convergence
    blocks += conv_blocks
    blocks += _per_target(agg, traces[main_stop], room_order, main_stop, cfg.seeds)
    blocks += _endings(cfg.stop, aggs)
    fail_blocks, fails = _failures(folder, cfg.stop, traces, room_order, figures)
    blocks += fail_blocks
    blocks += _figure_blocks(figures, traj_model)
    blocks += _artifact_blocks(models, episodes_artifact, scene_set, m_artifacts)
    blocks += _paper_blocks()

    (folder / "report.md").write_text(render_markdown(blocks), encoding="utf-8")
    if cfg.report == "html":
        (folder / "report.html").write_text(render_html(blocks, "kgtool evaluation report"), encoding="utf-8")

    results = results_json(cfg, models=models, episodes=episodes, episode_targets=episode_targets,
                           episodes_artifact=episodes_artifact, scene_set=scene_set, sections=sections,
                           graph_controls=graph_controls, aggs=aggs, fails=fails, figures=figures)
    write_json_results(folder, results, cfg.stop, traces, aggs)
    return results


def _tables(cfg, models: Sequence[Any], traces: dict[str, list[Any]], aggs: dict[str, dict[str, Any]],
            room_order: Sequence[str], graph_controls: dict[str, Any] | None
            ) -> tuple[list[Block], dict[str, Any]]:
    """Tables 1-3, the paired differences, the comparison with Random, the graph controls and Table 3's claims
    under each stopping rule: their blocks, and their rows for results.json."""
    main_stop = cfg.stop[0]
    agg = aggs[main_stop]
    by_label = {m.label: m for m in models}
    table1_blocks, table1 = _table1(agg, by_label, main_stop)
    blocks = table1_blocks
    blocks += _table2(agg, by_label, room_order, main_stop)
    table3_blocks, table3_rows = _table3(cfg, aggs, models, by_label)
    blocks += table3_blocks
    paired_blocks, paired_rows = _paired_differences(agg, traces[main_stop], main_stop, cfg)
    blocks += paired_blocks
    random_blocks, random_rows = versus_random(traces[main_stop], main_stop, cfg)
    blocks += random_blocks
    blocks += graph_control_blocks(graph_controls or {}, main_stop, cfg.graph_control_seed)
    order_rows: list[dict[str, Any]] = []
    for stop in cfg.stop:  # Table 3's claims, under each stopping rule
        stop_blocks, rows = order_blocks(models, [t.result for t in traces[stop]], stop, cfg.bootstrap, cfg.seed)
        blocks += stop_blocks
        order_rows += [{"stop": stop, **r} for r in rows]
    return blocks, {"table1": table1, "table3": table3_rows, "paired": paired_rows, "versus_random": random_rows,
                    "table3_order": order_rows}


def _failures(folder: Path, stops: Sequence[str], traces: dict[str, list[Any]], room_order: Sequence[str],
              figures: dict[str, str]) -> tuple[list[Block], dict[str, Any]]:
    """Where episodes fail: failures.csv, the action-mix figure (added to ``figures``), the section's blocks
    and the summary per stopping rule."""
    main_stop = stops[0]
    fails = {stop: failures.failure_summary(traces[stop], room_order) for stop in stops}
    failures.write_failures_csv(folder / "failures.csv", traces)
    failures.plot_action_mix(fails[main_stop], folder / "figures" / "action_mix.png")
    figures["action_mix"] = "figures/action_mix.png"
    return failures.failure_blocks(fails[main_stop], main_stop, room_title, figures["action_mix"]), fails


# ----------------------------------------------------------------------------------------------------------
# the figures
# ----------------------------------------------------------------------------------------------------------
def _plot_figures(figs: Path, cfg, models: Sequence[Any], agg: dict[str, Any], room_order: Sequence[str],
                  traces: Sequence[Any], worlds: dict[int, Any], scene_set,
                  parents: dict[str, Sequence[str]]) -> tuple[dict[str, str], str]:
    """The learning curves, room bars and trajectory maps; ``({figure: relative path}, the mapped model)``."""
    figures: dict[str, str] = {}
    curves = {}
    for m in models:
        if m.run is not None:
            c = read_run_curves(m.run.path)
            if c is not None:
                curves[m.label] = c
    if curves:
        plot_learning_curves(curves, figs / "learning_curves.png")
        figures["learning_curves"] = "figures/learning_curves.png"
    plot_room_bars(agg, room_order, figs / "sr_spl_by_room.png")
    figures["rooms"] = "figures/sr_spl_by_room.png"
    traj_model = next((m.label for m in models if m.model_name != "random"), models[0].label)
    picked = pick_trajectories([t for t in traces if t.result.seed == cfg.seed], traj_model, cfg.trajectory_maps)
    if picked:
        plot_trajectories([(t, worlds[t.result.floorplan]) for t in picked], scene_set, parents,
                          figs / "trajectories.png",
                          f"{traj_model}: successful and failed episodes (stop: {cfg.stop[0]}, seed {cfg.seed})")
        figures["trajectories"] = "figures/trajectories.png"
    return figures, traj_model


# ----------------------------------------------------------------------------------------------------------
# the report's sections, in order
# ----------------------------------------------------------------------------------------------------------
def _intro_blocks(cfg, episodes: Sequence[Any], room_order: Sequence[str], episodes_artifact, scene_set) -> list[Block]:
    seeds_note = (f"{cfg.seeds} evaluation seeds: values are means over seeds, ±sd their spread"
                  if cfg.seeds > 1 else "one evaluation seed")
    blocks: list[Block] = [("h1", "kgtool evaluation report")]
    blocks.append(("p", (
        f"{len({e.id for e in episodes})} episodes "
        f"({', '.join(f'{sum(e.room == r for e in episodes)} {room_title(r).lower()}' for r in room_order)}) "
        f"from `{episodes_artifact.ref}`, scenes `{scene_set.artifact.ref}`. Stopping rule of Tables 1 and 2: "
        f"**{cfg.stop[0]}**; step limit {cfg.max_steps} ({cfg.max_steps_living_room} in living rooms); the policy "
        f"samples its actions; {seeds_note}. SR and SPL in %, with 95 % bootstrap intervals over episodes "
        f"({cfg.bootstrap} resamples) in brackets. Path lengths count nodes; the agent's length includes Done.")))
    blocks.append(("p", f"Rows marked *paper* are the published figures — {paper.PAPER_SOURCE}. "
                        "They are printed for orientation only: the scenes, detector and simulator differ."))
    return blocks


def _table1(agg: dict[str, Any], by_label: dict[str, Any], stop: str
            ) -> tuple[list[Block], dict[str, dict[str, float]]]:
    """Table 1 (model comparison) and its numbers by model."""
    rows = []
    table1: dict[str, dict[str, float]] = {}
    for label, parts in agg.items():
        s1, s5 = parts["overall"][1], parts["overall"][5]
        rows.append([label, fmt(s1.sr), fmt(s1.spl), fmt(s5.sr), fmt(s5.spl), s1.n, s5.n])
        table1[label] = {"SR L>=1": 100 * s1.sr.value, "SPL L>=1": 100 * s1.spl.value,
                         "SR L>=5": 100 * s5.sr.value if s5.n else float("nan"),
                         "SPL L>=5": 100 * s5.spl.value if s5.n else float("nan")}
        key = by_label[label].model_name
        if key in paper.TABLE1:
            p = paper.TABLE1[key]
            rows.append([f"*paper: {paper.PAPER_NAMES[key]} (AI2-THOR, not our scenes)*", f"{p[0]}", f"{p[1]}",
                         f"{p[2]}", f"{p[3]}", "", ""])
    return [("h2", f"Table 1: model comparison (stop: {stop})"),
            ("table", ["Model", "SR L>=1", "SPL L>=1", "SR L>=5", "SPL L>=5", "n L>=1", "n L>=5"], rows)], table1


def _table2(agg: dict[str, Any], by_label: dict[str, Any], room_order: Sequence[str], stop: str) -> list[Block]:
    """Table 2: per room type."""
    headers = ["Model"] + [room_title(r) + " SR / SPL" for r in room_order] + ["Average SR / SPL"]
    rows = []
    for label, parts in agg.items():
        cells = [pair(parts["rooms"][r][1]) for r in room_order]
        srs = [parts["rooms"][r][1].sr.value for r in room_order if parts["rooms"][r][1].n]
        spls = [parts["rooms"][r][1].spl.value for r in room_order if parts["rooms"][r][1].n]
        avg = f"{100 * np.mean(srs):.1f} / {100 * np.mean(spls):.1f}" if srs else "—"
        rows.append([label] + cells + [avg])
        key = by_label[label].model_name
        if key in paper.TABLE2:
            p = paper.TABLE2[key]
            rows.append([f"*paper: {paper.PAPER_NAMES[key]} (AI2-THOR, not our scenes)*"]
                        + [paper_pair(p.get(r)) for r in room_order] + [paper_pair(p.get("average"))])
    return [("h2", f"Table 2: per room type (L>=1, stop: {stop})"), ("table", headers, rows),
            ("p", "Average = the mean of the room values, as in the paper's Table 2.")]


def _table3(cfg, aggs: dict[str, dict[str, Any]], models: Sequence[Any], by_label: dict[str, Any]
            ) -> tuple[list[Block], list[dict[str, Any]]]:
    """Table 3 (ablations), when an ablation model or a second stopping rule is given; and its rows."""
    table3_rows: list[dict[str, Any]] = []
    if not (any(m.model_name in paper.ABLATIONS for m in models) or len(cfg.stop) > 1):
        return [], table3_rows
    rows = []
    for stop in cfg.stop:
        for label, parts in aggs[stop].items():
            key = by_label[label].model_name
            if key == "random":
                continue
            s1, s5 = parts["overall"][1], parts["overall"][5]
            rows.append([stop, label, pair(s1), pair(s5)])
            table3_rows.append({"stop": stop, "model": label, "L>=1": [s1.sr.value, s1.spl.value],
                                "L>=5": [s5.sr.value, s5.spl.value]})
            if (stop, key) in paper.TABLE3:
                p1, p5 = paper.TABLE3[(stop, key)]
                rows.append([stop, f"*paper: {paper.PAPER_NAMES[key]} (AI2-THOR, not our scenes)*",
                             paper_pair(p1), paper_pair(p5)])
    return [("h2", "Table 3: ablations"),
            ("table", ["Done action", "Model", "L>=1 SR / SPL", "L>=5 SR / SPL"], rows),
            ("p", "`sampled`: only the agent's Done ends a successful episode. `sampled+env`: the episode "
                  "also ends, as a success, when the environment sees the target.")], table3_rows


def _paired_differences(agg: dict[str, Any], traces: Sequence[Any], stop: str, cfg
                        ) -> tuple[list[Block], list[dict[str, Any]]]:
    """Paired differences against the first model (every model ran the same episodes), and their rows."""
    paired_rows: list[dict[str, Any]] = []
    if len(agg) <= 1:
        return [], paired_rows
    rows = []
    results_by: dict[str, list[Any]] = {}
    for t in traces:
        results_by.setdefault(t.result.model, []).append(t.result)
    ref_label = list(agg)[0]
    identical_pairs = []
    for label in list(agg)[1:]:
        same = episodes_ended_otherwise(results_by[ref_label], results_by[label]) == 0
        if same:
            identical_pairs.append(label)
        cells = [f"{ref_label} − {label}" + (" (identical episodes)" if same else "")]
        entry: dict[str, Any] = {"a": ref_label, "b": label}
        for thr in (1, 5):
            for metric in ("success", "spl"):
                d = paired_difference(results_by[ref_label], results_by[label], metric, thr,
                                      n_resamples=cfg.bootstrap, seed=cfg.seed)
                cells.append(fmt(d))
                entry[f"{'SR' if metric == 'success' else 'SPL'} L>={thr}"] = d.to_dict()
        rows.append(cells)
        paired_rows.append(entry)
    blocks: list[Block] = [
        ("h2", f"Paired differences against {ref_label} (stop: {stop})"),
        ("table", ["Models", "ΔSR L>=1", "ΔSPL L>=1", "ΔSR L>=5", "ΔSPL L>=5"], rows),
        ("p", "Differences in percentage points over the same episodes, with paired bootstrap 95 % "
              "intervals; an interval that excludes 0 means the two models differ on this episode list.")]
    if identical_pairs:
        blocks.append(("p", f"{', '.join(identical_pairs)}: every episode ended exactly as for {ref_label} "
                            "(same outcome and length). Every model samples from the same seeded random "
                            "streams (common random numbers), so policies that are still close to uniform, "
                            "as after a short training budget, take the same actions."))
    return blocks, paired_rows


def _per_target(agg: dict[str, Any], traces: Sequence[Any], room_order: Sequence[str], stop: str,
                seeds: int) -> list[Block]:
    """SR per target and model."""
    by_target: dict[tuple[str, str], dict[str, list[bool]]] = {}
    for t in traces:
        r = t.result
        by_target.setdefault((r.room, r.target), {}).setdefault(r.model, []).append(r.success)
    labels = list(agg)
    rows = []
    for room in room_order:
        for (rm, target), per_model in sorted(by_target.items()):
            if rm != room:
                continue
            n = len(next(iter(per_model.values()))) // max(1, seeds)
            rows.append([room_title(room), target, n] + [f"{100 * np.mean(per_model.get(m, [np.nan])):.1f}"
                                                         for m in labels])
    return [("h2", f"SR per target (L>=1, stop: {stop}, %)"),
            ("table", ["Room", "Target", "episodes"] + labels, rows)]


def _endings(stops: Sequence[str], aggs: dict[str, dict[str, Any]]) -> list[Block]:
    """How episodes ended, per stopping rule and model."""
    rows = []
    for stop in stops:
        for label, parts in aggs[stop].items():
            s1 = parts["overall"][1]
            rows.append([stop, label, f"{s1.mean_length:.1f}", f"{s1.mean_reward:.2f}"]
                        + [f"{100 * s1.ended_by.get(k, 0):.1f}" for k in END_KINDS])
    return [("h2", "How episodes ended (L>=1, % of episodes)"),
            ("table", ["Stop", "Model", "mean length", "mean reward"] + list(END_KINDS), rows)]


def _figure_blocks(figures: dict[str, str], traj_model: str) -> list[Block]:
    blocks: list[Block] = [("h2", "Figures")]
    if "learning_curves" in figures:
        blocks.append(("img", figures["learning_curves"], "Validation SR against training episodes, per run"))
    else:
        blocks.append(("p", "No learning curves: none of the runs has a validation log."))
    blocks.append(("img", figures["rooms"], "SR and SPL per room type and model (L>=1, 95 % intervals)"))
    if "trajectories" in figures:
        blocks.append(("img", figures["trajectories"],
                       f"Top-down trajectories of {traj_model}: path (orange; start o, end x), target (*), the "
                       "room's parents (squares, filled when seen)"))
    return blocks


def _artifact_line(role: str, a: Any) -> str:
    return f"{role}: `{a.ref}` ({a.path})"


def _artifact_blocks(models: Sequence[Any], episodes_artifact, scene_set, m_artifacts: dict[str, Any]) -> list[Block]:
    items = [_artifact_line("episode list", episodes_artifact), _artifact_line("scenes", scene_set.artifact)]
    for m in models:
        if m.run is None:
            items.append(f"{m.label}: uniform random policy (no artifact)")
            continue
        extra = f", checkpoint `{m.checkpoint.name}`" if m.checkpoint else ""
        if m.episodes_trained is not None:
            extra += f" after {m.episodes_trained} training episodes"
        items.append(f"run {m.label} ({m.model_name}): `{m.run.ref}`{extra}")
        trained_on = [f"`{up.ref}`" for role, up in sorted(m.upstream.items(), key=lambda kv: str(kv[0]))
                      if hasattr(up, "ref")]
        if trained_on:
            items.append(f"{m.label} was trained on: {', '.join(trained_on)}")
    for room, a in m_artifacts.items():
        items.append(f"partial rewards for the reward column ({room}): `{a.ref}`")
    return [("h2", "Artifacts used"), ("ul", items)]


def _paper_blocks() -> list[Block]:
    """The paper's Table 1 in full."""
    rows = [[paper.PAPER_NAMES[k]] + [str(v) for v in vals] for k, vals in paper.TABLE1.items()]
    return [("h2", "The paper's Table 1 in full (measured on AI2-THOR, not on our scenes)"),
            ("table", ["Model", "SR L>=1", "SPL L>=1", "SR L>=5", "SPL L>=5"], rows),
            ("p", f"Source: {paper.PAPER_SOURCE}.")]


