"""The evaluation report: tables shaped like the paper's, figures, and the machine-readable results.

Everything is first laid out as a list of *blocks* (headings, paragraphs, tables, images), then rendered to
Markdown (``report.md``, always) and, with ``--report html``, to a self-contained HTML page
(``report.html``) from the same blocks, so the two never disagree.

Files written into the eval artifact:

- ``report.md`` / ``report.html``;
- ``results.json``: configuration, models, artifacts used, Table 1 numbers (flat), every aggregate with
  intervals and seed spread, per stopping rule;
- ``episodes.csv``: one row per (stopping rule, model, seed, episode);
- ``failures.csv``: per (stopping rule, model, seed, episode) its outcome, first sight of the target, parents
  seen and actions (``kgtool.evaluate.failures``, the report's "Where episodes fail" section);
- ``trajectories.json``: the visited state keys of every episode of the first stopping rule and seed;
- ``savn_results.json``: per stopping rule and model, the means in the layout of SAVN / MJOLNIR's released
  evaluation (``GreaterThan/1/success``...), for scripts written for their outputs;
- ``figures/*.png``: learning curves, SR/SPL bars per room and model, top-down trajectory maps, the action
  mix over episode time.
"""

from __future__ import annotations

import csv
import html
import json
import math
from dataclasses import asdict
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from kgtool.evaluate import paper
from kgtool.evaluate.metrics import (
    END_KINDS, Metric, Summary, aggregate, aggregate_to_json, paired_difference,
)
from kgtool.figures import moving_mean

# ----------------------------------------------------------------------------------------------------------
# blocks and their rendering
# ----------------------------------------------------------------------------------------------------------
Block = tuple  # ("h1"|"h2"|"h3", text) | ("p", text) | ("table", headers, rows) | ("img", path, alt) | ("ul", items)


def render_markdown(blocks: Sequence[Block]) -> str:
    out: list[str] = []
    for b in blocks:
        kind = b[0]
        if kind in ("h1", "h2", "h3"):
            out.append("#" * int(kind[1]) + " " + b[1])
        elif kind == "p":
            out.append(b[1])
        elif kind == "ul":
            out.append("\n".join(f"- {item}" for item in b[1]))
        elif kind == "table":
            headers, rows = b[1], b[2]
            lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
            lines += ["| " + " | ".join(str(c).replace("|", "\\|") for c in r) + " |" for r in rows]
            out.append("\n".join(lines))
        elif kind == "img":
            out.append(f"![{b[2]}]({b[1]})")
        else:  # pragma: no cover - programming error
            raise ValueError(kind)
    return "\n\n".join(out) + "\n"


def _inline_html(text: str) -> str:
    """Escape, then the two Markdown inlines the report uses: **bold** and `code`."""
    t = html.escape(text)
    parts = t.split("**")
    t = "".join(f"<b>{p}</b>" if i % 2 else p for i, p in enumerate(parts))
    parts = t.split("*")
    t = "".join(f"<i>{p}</i>" if i % 2 else p for i, p in enumerate(parts))
    parts = t.split("`")
    return "".join(f"<code>{p}</code>" if i % 2 else p for i, p in enumerate(parts))


def render_html(blocks: Sequence[Block], title: str) -> str:
    body: list[str] = []
    for b in blocks:
        kind = b[0]
        if kind in ("h1", "h2", "h3"):
            body.append(f"<{kind}>{_inline_html(b[1])}</{kind}>")
        elif kind == "p":
            body.append(f"<p>{_inline_html(b[1])}</p>")
        elif kind == "ul":
            body.append("<ul>" + "".join(f"<li>{_inline_html(i)}</li>" for i in b[1]) + "</ul>")
        elif kind == "table":
            head = "".join(f"<th>{_inline_html(str(h))}</th>" for h in b[1])
            rows = "".join("<tr>" + "".join(f"<td>{_inline_html(str(c))}</td>" for c in r) + "</tr>" for r in b[2])
            body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
        elif kind == "img":
            body.append(f'<figure><img src="{html.escape(b[1])}" alt="{html.escape(b[2])}">'
                        f"<figcaption>{html.escape(b[2])}</figcaption></figure>")
    style = ("body{font-family:sans-serif;max-width:70em;margin:2em auto;padding:0 1em}"
             "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:.25em .6em;"
             "text-align:left}th{background:#eee}img{max-width:100%}code{background:#f4f4f4}")
    return (f"<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>{html.escape(title)}</title>"
            f"<style>{style}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n")


# ----------------------------------------------------------------------------------------------------------
# number formatting
# ----------------------------------------------------------------------------------------------------------
def fmt(m: Metric, with_ci: bool = True) -> str:
    """``"65.3 [62.3, 68.2]"`` (percent), ``"± sd"`` added over several seeds, ``"—"`` when undefined."""
    if m.value is None or math.isnan(m.value):
        return "—"
    text = f"{100 * m.value:.1f}"
    if with_ci:
        text += f" [{100 * m.ci_low:.1f}, {100 * m.ci_high:.1f}]"
    if len(m.per_seed) > 1:
        text += f" ±{100 * m.seed_std:.1f}"
    return text


def _pair(s: Summary) -> str:
    return f"{fmt(s.sr)} / {fmt(s.spl)}" if s.n else "—"


def _paper_pair(v: tuple[float, float] | None) -> str:
    return "—" if v is None else f"{v[0]} / {v[1]}"


def room_title(room: str) -> str:
    return room.replace("_", " ").capitalize()


# ----------------------------------------------------------------------------------------------------------
# figures
# ----------------------------------------------------------------------------------------------------------
def _pyplot():
    from kgtool.figures import pyplot as p

    return p()


def _read_csv_columns(path: Path, x: str, y: str) -> tuple[np.ndarray, np.ndarray] | None:
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = [r for r in csv.DictReader(fh) if r.get(x) not in (None, "") and r.get(y) not in (None, "")]
        xs = np.array([float(r[x]) for r in rows])
        ys = np.array([float(r[y]) for r in rows])
    except (OSError, ValueError, KeyError):
        return None
    return (xs, ys) if xs.size else None


def learning_curve(run_path: Path) -> dict[str, tuple[list[float], list[float]]] | None:
    """A run's learning curve from its logs: ``{"val": (episodes, SR %), "train": (episodes, SR %)}``.

    ``validation.csv`` (columns ``episode`` = training episodes so far, ``sr``) gives the validation curve;
    ``episodes.csv`` (``episode``, ``success``) a moving mean of the training success. None when the run has
    neither (the runs stage writes both).
    """
    out: dict[str, tuple[list[float], list[float]]] = {}
    val = _read_csv_columns(run_path / "validation.csv", "episode", "sr")
    if val is not None:
        order = np.argsort(val[0], kind="stable")
        out["val"] = (val[0][order].tolist(), (100 * val[1][order]).tolist())
    train = _read_csv_columns(run_path / "episodes.csv", "episode", "success")
    if train is not None:
        order = np.argsort(train[0], kind="stable")
        x, s = train[0][order], train[1][order]
        xm, sm = moving_mean(x, s)
        out["train"] = (xm.tolist(), (100 * sm).tolist())
    return out or None


def plot_learning_curves(curves: dict[str, dict[str, tuple[list[float], list[float]]]], path: Path) -> Path:
    """Validation SR (solid, markers) and training SR (dashed moving mean) against training episodes."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=110)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, (label, parts) in enumerate(curves.items()):
        c = colors[k % len(colors)]
        if "val" in parts:
            ax.plot(*parts["val"], "o-", markersize=3, color=c, label=f"{label} (validation)")
        if "train" in parts:
            ax.plot(*parts["train"], "--", color=c, alpha=0.6, linewidth=1, label=f"{label} (training, moving mean)")
    ax.set_xlabel("training episodes")
    ax.set_ylabel("SR (%)")
    ax.set_title("Learning curves (cf. the paper's Figure 3)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_room_bars(agg: dict[str, Any], rooms: Sequence[str], path: Path) -> Path:
    """SR and SPL (L>=1) per room type and model, with the 95 % intervals as error bars."""
    plt = _pyplot()
    models = list(agg)
    groups = list(rooms) + ["overall"]
    width = min(14.0, max(7.0, 2.0 + 0.6 * len(groups) * max(1, len(models))))
    fig, axes = plt.subplots(1, 2, figsize=(width, 3.8), dpi=110)
    width = 0.8 / max(1, len(models))
    x = np.arange(len(groups))
    for ax, metric in zip(axes, ("sr", "spl")):
        for k, model in enumerate(models):
            vals, lo, hi = [], [], []
            for g in groups:
                s: Summary = agg[model]["overall"][1] if g == "overall" else agg[model]["rooms"][g][1]
                m: Metric = getattr(s, metric)
                v = 0.0 if math.isnan(m.value) else 100 * m.value
                vals.append(v)
                lo.append(0.0 if math.isnan(m.ci_low) else v - 100 * m.ci_low)
                hi.append(0.0 if math.isnan(m.ci_high) else 100 * m.ci_high - v)
            ax.bar(x + (k - (len(models) - 1) / 2) * width, vals, width, yerr=[lo, hi], capsize=2, label=model)
        ax.set_xticks(x)
        ax.set_xticklabels([room_title(g) for g in groups], fontsize=8)
        ax.set_ylabel(f"{metric.upper()} (%)")
        ax.set_title(f"{metric.upper()}, L>=1, 95 % bootstrap intervals", fontsize=9)
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_trajectories(picked: Sequence[tuple[Any, Any]], scene_set, parents: dict[str, Sequence[str]],
                      path: Path, title: str) -> Path:
    """Top-down maps: reachable grid, the agent's path (start o, end x), target instances (*), the room's
    parents (squares; filled = seen during the episode)."""
    plt = _pyplot()
    n = len(picked)
    cols = min(3, n)
    rows_n = math.ceil(n / cols)
    fig, axes = plt.subplots(rows_n, cols, figsize=(4.2 * cols, 4.2 * rows_n), dpi=100, squeeze=False)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    for ax, (trace, world) in zip(axes.ravel(), picked):
        r = trace.result
        scene = scene_set.scenes[r.floorplan]
        ax.scatter(scene.reachable[:, 0], scene.reachable[:, 1], s=6, marker="s", color="#dddddd", zorder=1)
        room_parents = set(parents.get(r.room, ()))
        seen = set(r.parents_seen)
        labelled: set[str] = set()
        for o in scene.objects:
            x, _, z = o.center
            if o.type == r.target:
                ax.scatter([x], [z], s=160, marker="*", color="crimson", edgecolor="black", zorder=4)
            elif o.type in room_parents:
                filled = o.type in seen
                ax.scatter([x], [z], s=50, marker="s", zorder=3, edgecolor="tab:blue",
                           facecolor="tab:blue" if filled else "none")
                if o.type not in labelled:  # one label per type (burners, drawers come in rows)
                    labelled.add(o.type)
                    ax.annotate(o.type, (x, z), fontsize=6, color="tab:blue", xytext=(3, 3),
                                textcoords="offset points")
        pts = np.array([[world.pose(s)[0], world.pose(s)[2]] for s in trace.states])
        ax.plot(pts[:, 0], pts[:, 1], "-", color="tab:orange", linewidth=1.5, zorder=2)
        ax.scatter(pts[:1, 0], pts[:1, 1], s=50, marker="o", color="green", zorder=5)
        ax.scatter(pts[-1:, 0], pts[-1:, 1], s=60, marker="x", color="black", zorder=5)
        _, _, _, rot, _ = world.pose(trace.states[-1])
        ax.arrow(pts[-1, 0], pts[-1, 1], 0.2 * math.sin(math.radians(rot)), 0.2 * math.cos(math.radians(rot)),
                 head_width=0.08, color="black", zorder=5)
        verdict = "success" if r.success else f"failure ({r.ended_by})"
        ax.set_title(f"FloorPlan{r.floorplan}, {r.target}: {verdict}\nlength {r.length}, optimal {r.optimal_length}",
                     fontsize=8)
        ax.set_aspect("equal")
        ax.tick_params(labelsize=6)
        ax.set_xlabel("x (m)", fontsize=7)
        ax.set_ylabel("z (m)", fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def pick_trajectories(traces: Sequence[Any], label: str, k: int) -> list[Any]:
    """Up to ``k`` successes and ``k`` failures of one model, spread over rooms, deterministic."""
    own = [t for t in traces if t.result.model == label]
    chosen: list[Any] = []
    for want in (True, False):
        pool = sorted((t for t in own if t.result.success == want), key=lambda t: t.result.episode_id)
        by_room: dict[str, list[Any]] = {}
        for t in pool:
            by_room.setdefault(t.result.room, []).append(t)
        picked: list[Any] = []
        while len(picked) < k and any(by_room.values()):
            for room in list(by_room):
                if by_room[room] and len(picked) < k:
                    picked.append(by_room[room].pop(0))
        chosen += picked
    return chosen


# ----------------------------------------------------------------------------------------------------------
# the report
# ----------------------------------------------------------------------------------------------------------
def _artifact_line(role: str, a: Any) -> str:
    return f"{role}: `{a.ref}` ({a.path})"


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
) -> dict[str, Any]:
    """Write every report file into ``folder``; returns the ``results.json`` content."""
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
    by_label = {m.label: m for m in models}

    # ----- per-episode rows -----
    with open(folder / "episodes.csv", "w", newline="", encoding="utf-8") as fh:
        fields = ["stop", "model", "seed", "episode_id", "room", "floorplan", "target", "optimal_length", "success",
                  "length", "spl", "reward", "ended_by", "parents_seen"]
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        for stop in cfg.stop:
            for t in traces[stop]:
                w.writerow({"stop": stop, **t.result.row()})
    first_seed = cfg.seed
    traj: dict[str, dict[str, list[str]]] = {}
    worlds: dict[int, Any] = {}
    for t in traces[main_stop]:
        if t.result.seed != first_seed:
            continue
        w_ = worlds.setdefault(t.result.floorplan, scene_set.world(t.result.floorplan))
        traj.setdefault(t.result.model, {})[t.result.episode_id] = [w_.states[s] for s in t.states]
    (folder / "trajectories.json").write_text(json.dumps({"stop": main_stop, "seed": first_seed, "states": traj}),
                                              encoding="utf-8")

    # ----- figures -----
    figures: dict[str, str] = {}
    curves = {}
    for m in models:
        if m.run is not None:
            c = learning_curve(m.run.path)
            if c is not None:
                curves[m.label] = c
    if curves:
        plot_learning_curves(curves, figs / "learning_curves.png")
        figures["learning_curves"] = "figures/learning_curves.png"
    plot_room_bars(agg, room_order, figs / "sr_spl_by_room.png")
    figures["rooms"] = "figures/sr_spl_by_room.png"
    traj_model = next((m.label for m in models if m.model_name != "random"), models[0].label)
    picked = pick_trajectories([t for t in traces[main_stop] if t.result.seed == first_seed], traj_model,
                               cfg.trajectory_maps)
    if picked:
        parents = {r: tuple(rooms[r].parents) if r in rooms else () for r in present_rooms}
        plot_trajectories([(t, worlds[t.result.floorplan]) for t in picked], scene_set, parents,
                          figs / "trajectories.png",
                          f"{traj_model}: successful and failed episodes (stop: {main_stop}, seed {first_seed})")
        figures["trajectories"] = "figures/trajectories.png"

    # ----- tables -----
    seeds_note = (f"{cfg.seeds} evaluation seeds: values are means over seeds, ±sd their spread"
                  if cfg.seeds > 1 else "one evaluation seed")
    blocks: list[Block] = [("h1", "kgtool evaluation report")]
    blocks.append(("p", (
        f"{len({e.id for e in episodes})} episodes ({', '.join(f'{sum(e.room == r for e in episodes)} {room_title(r).lower()}' for r in room_order)}) "
        f"from `{episodes_artifact.ref}`, scenes `{scene_set.artifact.ref}`. Stopping rule of Tables 1 and 2: "
        f"**{main_stop}**; step limit {cfg.max_steps} ({cfg.max_steps_living_room} in living rooms); the policy "
        f"samples its actions; {seeds_note}. SR and SPL in %, with 95 % bootstrap intervals over episodes "
        f"({cfg.bootstrap} resamples) in brackets. Path lengths count nodes; the agent's length includes Done.")))
    blocks.append(("p", f"Rows marked *paper* are the published figures — {paper.PAPER_SOURCE}. "
                        "They are printed for orientation only: the scenes, detector and simulator differ."))

    # Table 1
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
    blocks += [("h2", f"Table 1: model comparison (stop: {main_stop})"),
               ("table", ["Model", "SR L>=1", "SPL L>=1", "SR L>=5", "SPL L>=5", "n L>=1", "n L>=5"], rows)]

    # Table 2
    headers = ["Model"] + [room_title(r) + " SR / SPL" for r in room_order] + ["Average SR / SPL"]
    rows = []
    for label, parts in agg.items():
        cells = [_pair(parts["rooms"][r][1]) for r in room_order]
        srs = [parts["rooms"][r][1].sr.value for r in room_order if parts["rooms"][r][1].n]
        spls = [parts["rooms"][r][1].spl.value for r in room_order if parts["rooms"][r][1].n]
        avg = f"{100 * np.mean(srs):.1f} / {100 * np.mean(spls):.1f}" if srs else "—"
        rows.append([label] + cells + [avg])
        key = by_label[label].model_name
        if key in paper.TABLE2:
            p = paper.TABLE2[key]
            rows.append([f"*paper: {paper.PAPER_NAMES[key]} (AI2-THOR, not our scenes)*"]
                        + [_paper_pair(p.get(r)) for r in room_order] + [_paper_pair(p.get("average"))])
    blocks += [("h2", f"Table 2: per room type (L>=1, stop: {main_stop})"), ("table", headers, rows),
               ("p", "Average = the mean of the room values, as in the paper's Table 2.")]

    # Table 3
    ablation_given = any(m.model_name in paper.ABLATIONS for m in models)
    table3_rows: list[dict[str, Any]] = []
    if ablation_given or len(cfg.stop) > 1:
        rows = []
        for stop in cfg.stop:
            for label, parts in aggs[stop].items():
                key = by_label[label].model_name
                if key == "random":
                    continue
                s1, s5 = parts["overall"][1], parts["overall"][5]
                rows.append([stop, label, _pair(s1), _pair(s5)])
                table3_rows.append({"stop": stop, "model": label, "L>=1": [s1.sr.value, s1.spl.value],
                                    "L>=5": [s5.sr.value, s5.spl.value]})
                if (stop, key) in paper.TABLE3:
                    p1, p5 = paper.TABLE3[(stop, key)]
                    rows.append([stop, f"*paper: {paper.PAPER_NAMES[key]} (AI2-THOR, not our scenes)*",
                                 _paper_pair(p1), _paper_pair(p5)])
        blocks += [("h2", "Table 3: ablations"),
                   ("table", ["Done action", "Model", "L>=1 SR / SPL", "L>=5 SR / SPL"], rows),
                   ("p", "`sampled`: only the agent's Done ends a successful episode. `sampled+env`: the episode "
                         "also ends, as a success, when the environment sees the target.")]

    # paired differences against the first model (every model ran the same episodes)
    paired_rows: list[dict[str, Any]] = []
    if len(agg) > 1:
        rows = []
        results_by = {}
        for t in traces[main_stop]:
            results_by.setdefault(t.result.model, []).append(t.result)
        ref_label = list(agg)[0]
        identical_pairs = []
        for label in list(agg)[1:]:
            key = {(r.episode_id, r.seed): (r.success, r.length, r.ended_by) for r in results_by[label]}
            same = all(key.get((r.episode_id, r.seed)) == (r.success, r.length, r.ended_by)
                       for r in results_by[ref_label])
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
        blocks += [("h2", f"Paired differences against {ref_label} (stop: {main_stop})"),
                   ("table", ["Models", "ΔSR L>=1", "ΔSPL L>=1", "ΔSR L>=5", "ΔSPL L>=5"], rows),
                   ("p", "Differences in percentage points over the same episodes, with paired bootstrap 95 % "
                         "intervals; an interval that excludes 0 means the two models differ on this episode list.")]
        if identical_pairs:
            blocks.append(("p", f"{', '.join(identical_pairs)}: every episode ended exactly as for {ref_label} "
                                "(same outcome and length). Every model samples from the same seeded random "
                                "streams (common random numbers), so policies that are still close to uniform, "
                                "as after a short training budget, take the same actions."))

    # per target
    by_target: dict[tuple[str, str], dict[str, list[bool]]] = {}
    for t in traces[main_stop]:
        r = t.result
        by_target.setdefault((r.room, r.target), {}).setdefault(r.model, []).append(r.success)
    labels = list(agg)
    rows = []
    for room in room_order:
        for (rm, target), per_model in sorted(by_target.items()):
            if rm != room:
                continue
            n = len(next(iter(per_model.values()))) // max(1, cfg.seeds)
            rows.append([room_title(room), target, n] + [f"{100 * np.mean(per_model.get(m, [np.nan])):.1f}"
                                                         for m in labels])
    blocks += [("h2", f"SR per target (L>=1, stop: {main_stop}, %)"),
               ("table", ["Room", "Target", "episodes"] + labels, rows)]

    # how episodes ended
    rows = []
    for stop in cfg.stop:
        for label, parts in aggs[stop].items():
            s1 = parts["overall"][1]
            rows.append([stop, label, f"{s1.mean_length:.1f}", f"{s1.mean_reward:.2f}"]
                        + [f"{100 * s1.ended_by.get(k, 0):.1f}" for k in END_KINDS])
    blocks += [("h2", "How episodes ended (L>=1, % of episodes)"),
               ("table", ["Stop", "Model", "mean length", "mean reward"] + list(END_KINDS), rows)]

    # where episodes fail
    from kgtool.evaluate import failures

    fails = {stop: failures.failure_summary(traces[stop], room_order) for stop in cfg.stop}
    failures.write_failures_csv(folder / "failures.csv", traces)
    failures.plot_action_mix(fails[main_stop], figs / "action_mix.png")
    figures["action_mix"] = "figures/action_mix.png"
    blocks += failures.failure_blocks(fails[main_stop], main_stop, room_title, figures["action_mix"])

    # figures
    blocks.append(("h2", "Figures"))
    if "learning_curves" in figures:
        blocks.append(("img", figures["learning_curves"], "Validation SR against training episodes, per run"))
    else:
        blocks.append(("p", "No learning curves: none of the runs has a validation log."))
    blocks.append(("img", figures["rooms"], "SR and SPL per room type and model (L>=1, 95 % intervals)"))
    if "trajectories" in figures:
        blocks.append(("img", figures["trajectories"],
                       f"Top-down trajectories of {traj_model}: path (orange; start o, end x), target (*), the "
                       "room's parents (squares, filled when seen)"))

    # artifacts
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
    blocks += [("h2", "Artifacts used"), ("ul", items)]

    # the paper's tables in full
    rows = [[paper.PAPER_NAMES[k]] + [str(v) for v in vals] for k, vals in paper.TABLE1.items()]
    blocks += [("h2", "The paper's Table 1 in full (measured on AI2-THOR, not on our scenes)"),
               ("table", ["Model", "SR L>=1", "SPL L>=1", "SR L>=5", "SPL L>=5"], rows),
               ("p", f"Source: {paper.PAPER_SOURCE}.")]

    (folder / "report.md").write_text(render_markdown(blocks), encoding="utf-8")
    if cfg.report == "html":
        (folder / "report.html").write_text(render_html(blocks, "kgtool evaluation report"), encoding="utf-8")

    results = {
        "config": {**asdict(cfg), "stop": list(cfg.stop), "runs": list(cfg.runs)},
        "episodes": episodes_artifact.ref,
        "scenes": scene_set.artifact.ref,
        "models": [{"label": m.label, "model": m.model_name, "run": m.run.ref if m.run else None,
                    "checkpoint": str(m.checkpoint) if m.checkpoint else None, "episodes_trained": m.episodes_trained}
                   for m in models],
        "table1": table1,
        "table3": table3_rows,
        "paired": paired_rows,
        "results": {stop: aggregate_to_json(a) for stop, a in aggs.items()},
        "failures": fails,
        "figures": figures,
        "paper_source": paper.PAPER_SOURCE,
    }
    (folder / "results.json").write_text(json.dumps(_jsonable(results), indent=1) + "\n", encoding="utf-8")
    # the released SAVN / MJOLNIR evaluation's layout, one object per stopping rule and model
    from kgtool.evaluate.savn_format import savn_summary

    savn = {stop: {label: savn_summary([t.result for t in traces[stop] if t.result.model == label],
                                       seconds=sum(t.seconds for t in traces[stop] if t.result.model == label))
                   for label in aggs[stop]} for stop in cfg.stop}
    (folder / "savn_results.json").write_text(json.dumps(_jsonable(savn), indent=1) + "\n", encoding="utf-8")
    return results


def _jsonable(x: Any) -> Any:
    """NaN -> None (JSON has no NaN), tuples -> lists, paths -> strings."""
    if isinstance(x, float):
        return None if math.isnan(x) else x
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, Path):
        return str(x)
    return x
