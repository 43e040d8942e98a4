import subprocess
import sys

from typer.testing import CliRunner

from kgtool.artifacts import ArtifactStore
from kgtool.cli import app

runner = CliRunner()


def test_artifacts_list_and_show(tmp_path):
    out = tmp_path / "outputs"
    store = ArtifactStore(out)
    b = store.begin("graph", "default", params={"threshold": 5})
    with b as w:
        (w / "adjacency.npy").write_bytes(b"\0" * 10)
    r = runner.invoke(app, ["artifacts", "list", "--out", str(out)])
    assert r.exit_code == 0 and "graph/default/v1" in r.output
    r = runner.invoke(app, ["artifacts", "show", "graph", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "threshold = 5" in r.output and "adjacency.npy" in r.output
    r = runner.invoke(app, ["artifacts", "show", "graph/default/v7", "--out", str(out)])
    assert r.exit_code == 2 and "no artifact graph/default/v7" in r.output


def test_console_script_runs():
    r = subprocess.run([sys.executable, "-m", "kgtool", "--version"], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.startswith("kgtool ")
