"""Keep an eval artifact's results in the repository, so that docs/reproduction.md can be rebuilt anywhere.

    python tools/keep_results.py outputs/eval/table1/v1 --name table1-900s      # -> results/table1-900s/

Writes ``results.json.gz``, ``episodes.csv.gz`` and, where eval wrote one, ``graph_controls.csv.gz`` (gzip
without a timestamp: the same eval gives the same bytes), the artifact's ``manifest.json`` (commit, parameters,
upstream runs) and ``runs.json`` (each evaluated run's ``kgtool train`` line, from its manifest in the store:
kgtool.train.config.train_command) into ``--into``/NAME, through a temporary folder renamed into place, so a
kept folder is never half written.
``tools/reproduction_page.py --results results/NAME/results.json.gz`` reads them as it reads an eval
artifact.
"""

from __future__ import annotations

import argparse
import gzip
import json
import shutil
import sys
import tempfile
from pathlib import Path

from kgtool.jsonio import load_json
from kgtool.train.config import TrainConfig, train_command

FILES = ("results.json", "episodes.csv")
OPTIONAL = ("graph_controls.csv",)  # eval --graph-controls: the runs' episodes with a control graph


def run_commands(manifest: dict) -> list[dict]:
    """Each run the eval read (its manifest's upstream ``runs``): label, run and the ``kgtool train`` line
    that trained it, from the run's own manifest (its parameters and the features it read)."""
    out = []
    for up in manifest.get("upstream", []):
        if up.get("stage") != "runs":
            continue
        run_manifest = Path(up["path"]) / "manifest.json"
        try:
            run = load_json(run_manifest)
            cfg = TrainConfig.from_dict(run["params"])
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise SystemExit(f"error: {run_manifest}: cannot read the run's parameters ({exc})") from None
        features = next((u["name"] for u in run.get("upstream", []) if u.get("stage") == "features"), None)
        out.append({"label": up["name"], "run": f"runs/{up['name']}/v{up['version']}",
                    "train": train_command(cfg, features)})
    return out


def keep(eval_dir: Path, name: str, into: Path) -> Path:
    """Copy ``eval_dir``'s results (compressed) and manifest into ``into / name``; returns that folder."""
    missing = [f for f in (*FILES, "manifest.json") if not (eval_dir / f).is_file()]
    if missing:
        raise SystemExit(f"error: {eval_dir}: not a kgtool eval artifact (no {', '.join(missing)})")
    if not name or "/" in name or name.startswith("."):
        raise SystemExit(f"error: --name must be a plain folder name, not {name!r}")
    into.mkdir(parents=True, exist_ok=True)
    target = into / name
    tmp = Path(tempfile.mkdtemp(prefix=f".{name}-", dir=into))
    try:
        for f in FILES + tuple(o for o in OPTIONAL if (eval_dir / o).is_file()):
            with open(eval_dir / f, "rb") as src, open(tmp / f"{f}.gz", "wb") as raw:
                with gzip.GzipFile(filename="", mode="wb", fileobj=raw, mtime=0) as out:
                    shutil.copyfileobj(src, out)
        shutil.copyfile(eval_dir / "manifest.json", tmp / "manifest.json")
        runs = run_commands(load_json(eval_dir / "manifest.json"))
        (tmp / "runs.json").write_text(json.dumps({"runs": runs}, indent=1) + "\n")
        if target.exists():
            shutil.rmtree(target)
        tmp.rename(target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return target


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("eval_dir", type=Path, help="an eval artifact version, e.g. outputs/eval/table1/v1")
    ap.add_argument("--name", required=True, help="folder name under --into")
    ap.add_argument("--into", type=Path, default=Path("results"))
    args = ap.parse_args(argv)
    target = keep(args.eval_dir, args.name, args.into)
    print(f"kept {args.eval_dir} as {target}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
