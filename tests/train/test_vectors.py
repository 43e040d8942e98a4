"""`kgtool train --vectors`: how the word vectors are prepared, on hand-computed tables; the run keeps them."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

import _train_world as tw
from kgtool.artifacts import ArtifactStore
from kgtool.embeddings.transform import parse_vector_mode, prepare_vectors
from kgtool.errors import KgtoolError
from kgtool.train.config import PRESETS, TrainConfig
from kgtool.train.inputs import inputs_line, with_vectors

torch.set_num_threads(1)

# three types, two dimensions: mean (2, 3); centred rows (-1, -3), (-1, 3), (2, 0); spreads sqrt(2), sqrt(6)
TABLE = np.array([[1.0, 0.0], [1.0, 6.0], [4.0, 3.0]])


def test_raw_keeps_the_table_and_center_subtracts_the_mean_over_types():
    assert prepare_vectors(TABLE, "raw").tolist() == TABLE.tolist()
    assert prepare_vectors(TABLE, "raw").dtype == np.float32
    assert prepare_vectors(TABLE, "center").tolist() == [[-1.0, -3.0], [-1.0, 3.0], [2.0, 0.0]]


def test_standardize_divides_each_dimension_by_its_spread_and_keeps_a_constant_one_at_zero():
    got = prepare_vectors(TABLE, "standardize")
    want = [[-1 / np.sqrt(2), -3 / np.sqrt(6)], [-1 / np.sqrt(2), 3 / np.sqrt(6)], [2 / np.sqrt(2), 0.0]]
    np.testing.assert_allclose(got, want, rtol=1e-6)
    constant = np.array([[1.0, 5.0], [3.0, 5.0]])
    assert prepare_vectors(constant, "standardize").tolist() == [[-1.0, 0.0], [1.0, 0.0]]


def test_pca_projects_on_the_principal_directions_with_the_largest_loading_positive():
    # centred rows (-1, -3), (-1, 3), (2, 0): covariance diag(6, 18) / 3, so the first direction is the second
    # axis (0, 1) and the second the first axis (1, 0); the coordinates are the centred columns, swapped
    np.testing.assert_allclose(prepare_vectors(TABLE, "pca:1"), [[-3.0], [3.0], [0.0]], atol=1e-6)
    np.testing.assert_allclose(prepare_vectors(TABLE, "pca:2"), [[-3.0, -1.0], [3.0, -1.0], [0.0, 2.0]], atol=1e-6)
    swapped = TABLE[:, ::-1]  # the order of the input's dimensions does not matter
    np.testing.assert_allclose(prepare_vectors(swapped, "pca:2"), prepare_vectors(TABLE, "pca:2"), atol=1e-6)


@pytest.mark.parametrize("text, mode", [("raw", "raw"), (" Center ", "center"), ("PCA:050", "pca:50")])
def test_modes_are_normalised(text, mode):
    assert parse_vector_mode(text) == mode


@pytest.mark.parametrize("text", ["", "centre", "pca", "pca:0", "pca:-3", "pca:2.5", "pca:x"])
def test_an_unknown_mode_is_one_error_naming_the_allowed_ones(text):
    with pytest.raises(KgtoolError) as exc:
        TrainConfig(vectors=text)
    assert str(exc.value) == (f"--vectors must be one of raw, center, standardize, pca:K (K a whole number > 0), "
                              f"not {text!r}")


def test_more_directions_than_the_table_has_is_refused():
    with pytest.raises(KgtoolError, match=r"--vectors pca:3: the table has 3 types of 2 values, so at most 2"):
        prepare_vectors(TABLE, "pca:3")


def test_the_default_is_center_the_paper_preset_raw_and_earlier_runs_load_as_raw():
    assert TrainConfig().vectors == "center"
    assert PRESETS["paper"]["vectors"] == "raw"
    assert TrainConfig().to_dict()["vectors"] == "center"
    assert "vectors" not in TrainConfig(vectors="raw").to_dict()  # an earlier run's fingerprint is unchanged
    earlier = {k: v for k, v in TrainConfig().to_dict().items() if k != "vectors"}
    assert TrainConfig.from_dict(earlier).vectors == "raw"


def test_with_vectors_prepares_the_inputs_once_and_the_inputs_line_says_how():
    inputs = tw.tiny_inputs(dim=4)
    centred = with_vectors(inputs, "center")
    np.testing.assert_allclose(centred.word_vectors, inputs.word_vectors - inputs.word_vectors.mean(axis=0), atol=1e-6)
    assert with_vectors(inputs, "raw") is inputs
    assert inputs_line(centred) == "inputs: graph given, word vectors given (4-d, center)"
    assert inputs_line(with_vectors(inputs, "pca:2")) == "inputs: graph given, word vectors given (2-d, pca:2)"
    with pytest.raises(KgtoolError, match="already prepared"):
        with_vectors(centred, "center")


def test_a_run_trains_and_checkpoints_on_the_prepared_vectors(tmp_path):
    from kgtool.train.checkpoints import load_trained_agent
    from kgtool.train.runs import train

    inputs = tw.tiny_inputs()
    store = ArtifactStore(tmp_path / "out")
    cfg = TrainConfig(model="mjolnir-o", episodes=16, workers=1, hidden_size=16, envs_per_worker=8,
                      checkpoint_every=16, val_episodes_per_room=4, val_max_steps=5, lr=1e-3, rooms=("kitchen",),
                      vectors="pca:3", name="p")
    result = train(store, cfg, inputs=inputs, progress=False)
    assert result.artifact.manifest["params"]["vectors"] == "pca:3"
    agent = load_trained_agent(store, "p")
    want = prepare_vectors(inputs.word_vectors, "pca:3")
    np.testing.assert_allclose(agent.observation_builder.word_vectors, want, atol=1e-6)
    np.testing.assert_allclose(agent.model.word_vectors.numpy(), want, atol=1e-6)


def test_cli_bad_value_is_one_line_and_leaves_no_run(tmp_path):
    from kgtool.cli import app

    out = tmp_path / "out"
    tw.tiny_store(out)
    res = CliRunner().invoke(app, ["train", "--vectors", "whiten", "--episodes", "8", "--workers", "1",
                                   "--val-episodes", "0", "--rooms", "kitchen", "--out", str(out), "--quiet"])
    assert res.exit_code == 2, res.output
    assert res.output.strip().splitlines() == [
        "error: --vectors must be one of raw, center, standardize, pca:K (K a whole number > 0), not 'whiten'"]
    assert not (out / "runs").exists()
