"""The page of verdicts (kgtool.evaluate.verdicts, tools/reproduction_page.py) on hand-made results."""

from __future__ import annotations

import csv
import json
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from kgtool.errors import KgtoolError
from kgtool.evaluate.pooling import figure_verdict, load_results, order_verdict, pooled_difference
from kgtool.evaluate.verdicts import build_rows, render_page

REPO = Path(__file__).resolve().parents[2]


def _results(models, outcomes, stop="sampled", scenes="scenes/builtin/v1", length=3, **extra):
    """A results dict: ``models`` [(label, kind)], ``outcomes`` {label: [success per episode]} (SPL = success)."""
    rows = [{"stop": stop, "model": label, "seed": 0, "episode_id": f"e{i}", "target": "Mug",
             "optimal_length": length, "success": bool(s), "spl": float(s)}
            for label, seq in outcomes.items() for i, s in enumerate(seq)]
    return {"models": [{"label": lab, "model": kind.split(":")[0], "variant": kind} for lab, kind in models],
            "config": {"runs": [lab for lab, _ in models], "stop": [stop], "seeds": 1}, "episodes": "episodes/default/v1",
            "scenes": scenes, "episode_rows": rows, **extra}


@pytest.fixture
def files():
    # file 1: two MJOLNIR-o runs (seeds), MJOLNIR-r and SAVN on four episodes
    one = _results([("o-s0", "mjolnir-o"), ("o-s1", "mjolnir-o"), ("r", "mjolnir-r"), ("savn", "savn")],
                   {"o-s0": [1, 1, 1, 1], "o-s1": [1, 1, 1, 0], "r": [0, 0, 0, 0], "savn": [1, 1, 1, 1]})
    # file 2: MJOLNIR-o against w, each winning half of the episodes
    two = _results([("o", "mjolnir-o"), ("w", "mjolnir-o-w")], {"o": [1, 0, 1, 0], "w": [0, 1, 0, 1]})
    return [one, two]


def test_verdicts_of_intervals():
    assert order_verdict(0.01, 0.2) == "holds"
    assert order_verdict(-0.3, -0.1) == "reversed"
    assert order_verdict(-0.1, 0.2) == "not shown: interval crosses 0"
    assert figure_verdict(50.0, 70.0, 65.3) == "matches"
    assert figure_verdict(10.0, 20.0, 65.3) == "below the paper"
    assert figure_verdict(70.0, 80.0, 65.3) == "above the paper"


def test_pooled_paired_difference_averages_the_runs_of_a_model(files):
    m, lo, hi, n, used = pooled_difference(files, "mjolnir-o", "mjolnir-r")
    assert (m, n, used) == (0.875, 4, 1)  # per episode (1 + 1) / 2 - 0, ..., (1 + 0) / 2 - 0
    assert 0.5 <= lo <= m <= hi == 1.0
    assert pooled_difference(files, "mjolnir-o", "scene-priors") is None


def test_rows_hold_reverse_cross_zero_and_not_measured(files):
    rows = {r.claim: r for r in build_rows(files)}
    held = rows["MJOLNIR-o > MJOLNIR-r (SR L>=1, sampled)"]
    assert held.verdict == "holds" and held.figure.startswith("+87.5 [") and "(4 episodes, 1 file(s))" in held.figure
    assert held.paper == "65.3 vs 54.8 (+10.5 pp)"
    assert held.command == "kgtool eval --run o-s0 --run o-s1 --run r --run savn --episodes episodes/default/v1 " \
                           "--stop sampled --seeds 1"
    rev = rows["MJOLNIR-r > SAVN (SR L>=1, sampled)"]
    assert rev.verdict == "reversed" and rev.figure == "-100.0 [-100.0, -100.0] pp (4 episodes, 1 file(s))"
    tie = rows["MJOLNIR-o > w (SR L>=1, sampled)"]
    assert tie.verdict == "not shown: interval crosses 0" and tie.figure.startswith("+0.0 [")
    assert tie.paper == "65.3 vs 64.7 (+0.6 pp)"
    missing = rows["SAVN > Scene Priors (SR L>=1, sampled)"]
    assert (missing.figure, missing.verdict) == ("not measured: no results file with scene-priors", "not measured")
    assert rows["MJOLNIR-o > no-g (SR L>=1, sampled)"].figure == "not measured: no results file with mjolnir-o-no-g"
    # Table 2's figures: MJOLNIR-o pooled over both files (8 episodes), R at 0 against the paper's 54.8
    o_sr = rows["MJOLNIR-o SR L>=1 (Tables 1-2)"]
    assert o_sr.figure.startswith("68.8 [") and "(8 episodes, 3 run(s))" in o_sr.figure and o_sr.paper == "65.3"
    assert o_sr.verdict == "matches"
    r_sr = rows["MJOLNIR-r SR L>=1 (Tables 1-2)"]
    assert r_sr.figure == "0.0 [0.0, 0.0] (4 episodes, 1 run(s))" and r_sr.verdict == "below the paper"
    assert rows["MJOLNIR-o SR L>=5 (Tables 1-2)"].figure == "not measured: no episode of optimal length >= 5"
    for claim in ("convergence: training and validation SR rise together (MJOLNIR); Scene Priors overfits",
                  "sampled+env raises MJOLNIR-o's SR over sampled (L>=1)",
                  "held-out targets: MJOLNIR-o > no-g (SR L>=1)",
                  "MJOLNIR-o on real iTHOR layouts (ALFRED test floorplans), SR L>=1"):
        assert rows[claim].verdict == "not measured" and rows[claim].figure.startswith("not measured: "), claim


def test_held_out_rows_use_only_runs_that_held_the_targets_out():
    f = _results([("o", "mjolnir-o"), ("g", "mjolnir-o-no-g"), ("g-trained", "mjolnir-o-no-g")],
                 {"o": [1, 1, 1], "g": [0, 0, 0], "g-trained": [1, 1, 1]}, episode_targets=["Mug"])
    for m in f["models"]:
        m["evaluated_held_out"] = [] if m["label"] == "g-trained" else ["Mug"]
    row = {r.claim: r for r in build_rows([f])}["held-out targets: MJOLNIR-o > no-g (SR L>=1)"]
    assert row.verdict == "holds" and row.figure == "+100.0 [+100.0, +100.0] pp (3 episodes, 1 file(s))"


def _eval_folder(tmp_path, results):
    """``results`` written as an eval artifact version (results.json, episodes.csv, manifest.json); returns the
    folder, the results without their rows, and the rows."""
    folder = tmp_path / "eval" / "v1"
    folder.mkdir(parents=True)
    data = dict(results)
    rows = data.pop("episode_rows")
    (folder / "results.json").write_text(json.dumps(data))
    (folder / "manifest.json").write_text('{"stage": "eval"}')
    with open(folder / "episodes.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=["stop", "model", "seed", "episode_id", "room", "floorplan", "target",
                                           "optimal_length", "success", "length", "spl"])
        w.writeheader()
        for r in rows:
            w.writerow({**r, "room": "kitchen", "floorplan": 21, "length": 3})
    return folder, data, rows


def test_script_writes_the_page_from_results_files(tmp_path, files):
    folder, data, rows = _eval_folder(tmp_path, files[0])
    out = tmp_path / "reproduction.md"
    proc = subprocess.run([sys.executable, "tools/reproduction_page.py", "--results", str(folder / "results.json"),
                           "--out", str(out)], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    page = out.read_text()
    assert "| MJOLNIR-o > MJOLNIR-r (SR L>=1, sampled) | +87.5 [" in page
    assert "| SAVN > Scene Priors (SR L>=1, sampled) | not measured: no results file with scene-priors |" in page
    loaded = {**data, "episode_rows": rows}
    command = f"python tools/reproduction_page.py --results {folder / 'results.json'} --out {out}"
    assert page == render_page(build_rows([loaded]), [str(folder / "results.json")], files=[loaded], command=command)
    assert f"\n\nGenerated by `{command}`; do not edit by hand.\n" in page
    # each row's command refers to the section that gives the file's eval line (its runs' train lines unrecorded)
    assert "| MJOLNIR-o > MJOLNIR-r (SR L>=1, sampled) | +87.5 [" in page and " | holds | [1](#commands) |" in page
    assert page.endswith(f"## Commands\n\n[1] `{folder / 'results.json'}`:\n\n```bash\n"
                         "# the runs' train lines are not recorded beside this file\n"
                         "kgtool eval --run o-s0 --run o-s1 --run r --run savn --episodes episodes/default/v1 "
                         "--stop sampled --seeds 1\n```\n")
    bad = subprocess.run([sys.executable, "tools/reproduction_page.py", "--results", str(tmp_path / "no.json"),
                          "--out", str(tmp_path / "x.md")], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1
    assert bad.stderr.startswith(f"error: {tmp_path / 'no.json'}: cannot read eval results")
    assert not (tmp_path / "x.md").exists()


def test_kept_results_rebuild_the_same_page(tmp_path, files):
    folder, data, rows = _eval_folder(tmp_path, files[0])
    keep = [sys.executable, "tools/keep_results.py", str(folder), "--name", "t1", "--into", str(tmp_path / "kept")]
    proc = subprocess.run(keep, cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    kept = tmp_path / "kept" / "t1"
    assert sorted(p.name for p in kept.iterdir()) == ["episodes.csv.gz", "manifest.json", "results.json.gz",
                                                      "runs.json"]
    first = (kept / "results.json.gz").read_bytes()
    assert subprocess.run(keep, cwd=REPO, capture_output=True, timeout=120).returncode == 0
    assert (kept / "results.json.gz").read_bytes() == first  # no timestamp in the gzip header
    assert sorted(p.name for p in (tmp_path / "kept").iterdir()) == ["t1"]  # no temporary folder left
    loaded = load_results(kept / "results.json.gz")
    assert loaded["episode_rows"] == rows
    assert build_rows([loaded]) == build_rows([{**data, "episode_rows": rows}])
    bad = subprocess.run([sys.executable, "tools/keep_results.py", str(tmp_path), "--name", "x", "--into",
                          str(tmp_path / "kept")], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 1 and bad.stderr.strip() == (f"error: {tmp_path}: not a kgtool eval artifact (no "
                                                          f"results.json, episodes.csv, manifest.json)")
    (kept / "episodes.csv.gz").write_bytes(b"not gzip")
    with pytest.raises(KgtoolError, match="episodes.csv.gz: cannot read the episode rows"):
        load_results(kept / "results.json.gz")


# ----------------------------------------------------------------------------------------------- convergence
CONVERGENCE_CLAIM = "convergence: training and validation SR rise together (MJOLNIR); Scene Priors overfits"


def _conv(kind, *runs):
    """A results file whose ``convergence`` entry of ``kind`` holds ``runs`` (run, train k/n, validation k/n)."""
    return {"models": [{"label": r, "model": kind, "variant": kind} for r, *_ in runs],
            "config": {"runs": [r for r, *_ in runs], "stop": ["sampled"], "seeds": 1}, "episodes": "episodes/default/v1",
            "episode_rows": [],
            "convergence": {kind: {"runs": [{"run": r, "label": r, "episode": 100, "train_successes": kt,
                                             "train_episodes": nt, "val_successes": kv, "val_episodes": nv,
                                             "gap": kt / nt - kv / nv} for r, kt, nt, kv, nv in runs]}}}


def _convergence_row(files):
    return {r.claim: r for r in build_rows(files)}[CONVERGENCE_CLAIM]


def test_convergence_row_holds_when_scene_priors_gap_is_the_larger():
    row = _convergence_row([_conv("mjolnir-o", ("o-s0", 10, 20, 9, 20), ("o-s1", 10, 20, 10, 20)),
                            _conv("scene-priors", ("sp", 45, 50, 10, 50))])
    # Wilson 95 %: 20/40 [.3520, .6480], 19/40 [.3294, .6250], 45/50 [.7864, .9565], 10/50 [.1124, .3304].
    # MJOLNIR-o pooled 20/40 - 19/40 = .025 - sqrt(.148^2 + .150^2) = -.1857, .025 + sqrt(.148^2 + .1456^2) = .2327;
    # Scene Priors .9 - .2 = .7 - sqrt(.1136^2 + .1304^2) = .5271, .7 + sqrt(.0565^2 + .0876^2) = .8042;
    # Scene Priors - MJOLNIR-o = .675 - sqrt(.1729^2 + .2077^2) = .4048, .675 + sqrt(.1042^2 + .2107^2) = .9101
    assert row.verdict == "holds"
    assert row.figure == ("gap (training − validation floorplans SR): MJOLNIR-o +2.5 [-18.6, +23.3] pp (2 run(s)), "
                          "Scene Priors +70.0 [+52.7, +80.4] pp (1 run(s)); Scene Priors − MJOLNIR-o "
                          "+67.5 [+40.5, +91.0] pp")
    assert row.paper == "Scene Priors about 90 % train vs 35 % test; MJOLNIR's gap small"


def test_convergence_row_reversed_not_shown_and_not_measured():
    rev = _convergence_row([_conv("mjolnir-o", ("o", 45, 50, 10, 50)), _conv("scene-priors", ("sp", 20, 40, 19, 40))])
    assert rev.verdict == "reversed" and rev.figure.endswith("Scene Priors − MJOLNIR-o -67.5 [-91.0, -40.5] pp")
    # 34/40 - 13/40 = +52.5 [+31.6, +67.2] against 45/50 - 18/50 = +54.0 [+36.1, +67.1]: +1.5 [-21.7, +26.2]
    tie = _convergence_row([_conv("mjolnir-o", ("o", 34, 40, 13, 40)), _conv("scene-priors", ("sp", 45, 50, 18, 50))])
    assert tie.verdict == "not shown: interval crosses 0" and tie.figure.endswith("+1.5 [-21.7, +26.2] pp")
    missing = _convergence_row([_conv("mjolnir-o", ("o", 34, 40, 13, 40))])
    assert (missing.figure, missing.verdict) == ("not measured: no results file has SR on training floorplans for "
                                                 "scene-priors (runs trained with --train-sr-episodes N)", "not measured")
    none = _convergence_row([{"models": [], "config": {}, "episode_rows": []}])
    assert none.figure.endswith("for mjolnir-o or scene-priors (runs trained with --train-sr-episodes N)")
    assert "--train-sr-episodes" in none.command


def test_convergence_row_counts_a_run_evaluated_twice_once():
    twice = [_conv("mjolnir-o", ("o", 34, 40, 13, 40)), _conv("mjolnir-o", ("o", 34, 40, 13, 40)),
             _conv("scene-priors", ("sp", 45, 50, 18, 50))]
    assert _convergence_row(twice).figure == _convergence_row(twice[1:]).figure
    assert "MJOLNIR-o +52.5 [+31.6, +67.2] pp (1 run(s))" in _convergence_row(twice).figure


def test_alfred_results_have_their_own_rows_and_never_pool_into_the_others(files):
    """An ALFRED results file fills the ALFRED rows only; Table 1's MJOLNIR-o figure stays the built-in files'."""
    alfred = _results([("ao", "mjolnir-o"), ("ag", "mjolnir-o-no-g")], {"ao": [0, 0, 0, 0], "ag": [1, 1, 1, 1]},
                      scenes="scenes/alfred/v1", episodes="episodes/alfred-test/v1")
    rows = {r.claim: r for r in build_rows([*files, alfred])}
    without = {r.claim: r for r in build_rows(files)}
    assert rows["MJOLNIR-o SR L>=1 (Tables 1-2)"].figure == without["MJOLNIR-o SR L>=1 (Tables 1-2)"].figure
    assert rows["MJOLNIR-o SR L>=1 (Tables 1-2)"].figure.startswith("68.8 [")  # (1 + 1 + 1 + 0.5 + 1 + 0 + 1 + 0) / 8
    al = rows["MJOLNIR-o on real iTHOR layouts (ALFRED test floorplans), SR L>=1"]
    assert al.figure.startswith("0.0 [") and "(4 episodes, 1 run(s))" in al.figure
    order = rows["ALFRED's layouts: MJOLNIR-o > no-g (SR L>=1, sampled)"]
    assert order.verdict == "reversed" and order.figure.startswith("-100.0 [")
    assert rows["MJOLNIR-o > no-g (SR L>=1, sampled)"].verdict == "not measured"


def test_a_file_of_some_targets_fills_the_held_out_rows_only(files):
    """Episodes drawn with --targets are not the paper's test set: Tables 1-3 stay the other files' figures."""
    ho = _results([("ho", "mjolnir-o"), ("hg", "mjolnir-o-no-g"), ("full", "mjolnir-o")],
                  {"ho": [0, 0, 1, 1], "hg": [0, 0, 0, 1], "full": [0, 0, 0, 0]}, episode_targets=["Mug"])
    for m in ho["models"]:
        m["evaluated_held_out"] = [] if m["label"] == "full" else ["Mug"]
    rows = {r.claim: r for r in build_rows([*files, ho])}
    without = {r.claim: r for r in build_rows(files)}
    for claim in ("MJOLNIR-o SR L>=1 (Tables 1-2)", "MJOLNIR-o > no-g (SR L>=1, sampled)",
                  "MJOLNIR-o > MJOLNIR-r (SR L>=1, sampled)"):
        assert rows[claim].figure == without[claim].figure
    assert rows["MJOLNIR-o > no-g (SR L>=1, sampled)"].verdict == "not measured"
    held = rows["held-out targets: MJOLNIR-o > no-g (SR L>=1)"]
    assert held.figure.startswith("+25.0 [") and "(4 episodes, 1 file(s))" in held.figure  # (0+0+1+0) / 4
    assert without["held-out targets: MJOLNIR-o > no-g (SR L>=1)"].verdict == "not measured"


def test_notes_are_paragraphs_under_the_heading():
    page = render_page([], ["results/a/results.json.gz"], ["First note.", "Second note."])
    assert page.startswith("# Reproducing MJOLNIR's claims\n\nFirst note.\n\nSecond note.\n\nGenerated by ")
    assert render_page([], []).startswith("# Reproducing MJOLNIR's claims\n\nGenerated by ")


def test_note_files_give_paragraphs_and_the_page_names_them_in_its_command(tmp_path, files):
    folder, _, _ = _eval_folder(tmp_path, files[0])
    note = tmp_path / "note.md"
    note.write_text("First paragraph,\n  wrapped over two lines.\n\n\nSecond one.\n", encoding="utf-8")
    out = tmp_path / "page.md"
    args = ["--results", str(folder / "results.json"), "--note-file", str(note), "--note", "Inline, it's last.",
            "--out", str(out)]
    proc = subprocess.run([sys.executable, "tools/reproduction_page.py", *args], cwd=REPO, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert out.read_text().startswith(
        "# Reproducing MJOLNIR's claims\n\nFirst paragraph, wrapped over two lines.\n\nSecond one.\n\n"
        "Inline, it's last.\n\nGenerated by `python tools/reproduction_page.py --results "
        f"{folder / 'results.json'} --note-file {note} --note 'Inline, it'\"'\"'s last.' --out {out}`; "
        "do not edit by hand.\n")
    latin = tmp_path / "latin.md"
    latin.write_bytes("Caf\u00e9.\n".encode("latin-1"))
    for bad_note, why in ((tmp_path / "none.md", "note file not found"),
                          (tmp_path, "note file is a folder, not a file"), (latin, "not UTF-8 text (byte 3)")):
        bad = subprocess.run([sys.executable, "tools/reproduction_page.py", "--results",
                              str(folder / "results.json"), "--note-file", str(bad_note), "--out",
                              str(tmp_path / "x.md")], cwd=REPO, capture_output=True, text=True, timeout=120)
        assert bad.returncode == 2, bad.stderr
        assert bad.stderr == f"error: {bad_note}: {why}\n"
        assert not (tmp_path / "x.md").exists()


def test_the_committed_page_is_what_its_own_command_writes(tmp_path):
    # docs/reproduction.md names the command line that wrote it; run that line and compare, byte for byte
    page = (REPO / "docs" / "reproduction.md").read_text(encoding="utf-8")
    line = next(ln for ln in page.splitlines() if ln.startswith("Generated by `"))
    argv = shlex.split(line[len("Generated by `"):line.index("`; do not edit by hand.")])
    assert argv[:2] == ["python", "tools/reproduction_page.py"] and argv[-2] == "--out"
    out = tmp_path / "reproduction.md"
    proc = subprocess.run([sys.executable, argv[1], *argv[2:-1], str(out)], cwd=REPO, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert out.read_text(encoding="utf-8") == page.replace(f"--out {argv[-1]}`", f"--out {out}`")


def test_a_run_evaluated_in_two_files_counts_once_in_its_figure():
    # Table 1's file and Table 3's file both evaluate the same MJOLNIR-o checkpoint on the same episodes
    same = {"run": "runs/o-s0/v1", "checkpoint": "ckpt-10.pt"}
    one = _results([("o-s0", "mjolnir-o"), ("r", "mjolnir-r")], {"o-s0": [1, 1, 0, 0], "r": [0, 0, 0, 0]})
    two = _results([("o-s0", "mjolnir-o"), ("w", "mjolnir-o-w")], {"o-s0": [1, 1, 0, 0], "w": [0, 0, 0, 0]})
    three = _results([("o-s0", "mjolnir-o")], {"o-s0": [1, 1, 1, 1]}, episodes="episodes/other/v1")
    for f in (one, two, three):
        f["models"][0].update(same)
    rows = {r.claim: r for r in build_rows([one, two])}
    assert rows["MJOLNIR-o SR L>=1 (Tables 1-2)"].figure.startswith("50.0 [")
    assert "(4 episodes, 1 run(s))" in rows["MJOLNIR-o SR L>=1 (Tables 1-2)"].figure
    # on another episode list it is another evaluation, pooled: (2 + 4) / 8
    rows = {r.claim: r for r in build_rows([one, two, three])}
    assert rows["MJOLNIR-o SR L>=1 (Tables 1-2)"].figure.startswith("75.0 [")
    assert "(8 episodes, 2 run(s))" in rows["MJOLNIR-o SR L>=1 (Tables 1-2)"].figure


def test_kept_results_record_each_runs_train_line(tmp_path, files):
    from kgtool.train.config import TrainConfig

    run = tmp_path / "store" / "runs" / "o-s1" / "v1"
    run.mkdir(parents=True)
    params = TrainConfig(model="mjolnir-o", seed=1, workers=2, minutes=7.5, name="o-s1").to_dict()
    run.joinpath("manifest.json").write_text(json.dumps({"params": params, "upstream": [
        {"stage": "features", "name": "builtin", "version": 1}]}))
    folder, _, _ = _eval_folder(tmp_path, files[0])
    (folder / "manifest.json").write_text(json.dumps({"stage": "eval", "upstream": [
        {"stage": "episodes", "name": "test", "version": 1, "path": str(tmp_path / "nowhere")},
        {"stage": "runs", "name": "o-s1", "version": 1, "path": str(run)}]}))
    keep = [sys.executable, "tools/keep_results.py", str(folder), "--name", "t1", "--into", str(tmp_path / "kept")]
    assert subprocess.run(keep, cwd=REPO, capture_output=True, timeout=120).returncode == 0
    assert json.loads((tmp_path / "kept" / "t1" / "runs.json").read_text()) == {"runs": [
        {"label": "o-s1", "run": "runs/o-s1/v1",
         "train": "kgtool train --model mjolnir-o --seed 1 --workers 2 --name o-s1 --minutes 7.5 --features builtin"}]}
    page = render_page([], ["kept"], files=[load_results(tmp_path / "kept" / "t1" / "results.json.gz")])
    assert "kgtool train --model mjolnir-o --seed 1 --workers 2 --name o-s1 --minutes 7.5 --features builtin\n" \
           "kgtool eval --run o-s0" in page
    # a run whose manifest cannot be read: one line, exit 1, the kept folder as it was
    (run / "manifest.json").write_text("{")
    bad = subprocess.run(keep, cwd=REPO, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 1 and bad.stderr.startswith(f"error: {run / 'manifest.json'}: cannot read the run's")
    assert len(bad.stderr.strip().splitlines()) == 1
    assert sorted(p.name for p in (tmp_path / "kept").iterdir()) == ["t1"]
    assert "--features builtin" in (tmp_path / "kept" / "t1" / "runs.json").read_text()
