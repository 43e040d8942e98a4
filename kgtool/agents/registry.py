"""The model registry: one name -> one factory, so the trainer and the evaluator only know names.

Registering a model is one decorator::

    @register_model("my-model", needs_features=True, description="...")
    def _make_my_model(*, adjacency, word_vectors, **_):
        return MyModel(adjacency, word_vectors)

Every factory is called with keyword arguments only and must accept (and may ignore) all of these:

* ``types``: tuple of V node types (graph order);
* ``adjacency``: int/float (V, V) 0/1 graph adjacency (row = VG subject), un-normalised;
* ``adjacency_weighted``: (V, V) relationship counts, un-normalised;
* ``word_vectors``: float32 (V, D) word vectors in node order;
* ``train_adjacency``: bool, make the normalised adjacency a trainable parameter;
* ``hidden_size`` (512), ``dropout`` (absent: the model's own default; MJOLNIR-o 0, as its release);
* ``prev_action``: ``"index"`` (an embedding of the previous action) or ``"probs"`` (the release: ReLU(Linear)
  of the previous step's action probabilities); models without the choice ignore it.

``needs_features`` marks models that read ``ObsBatch.features`` (the 512x7x7 ResNet map); ``trainable``
is False for models without parameters (Random).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Any, Callable

from torch import nn

from kgtool.agents.base import RandomAgent
from kgtool.agents.mjolnir import MjolnirO
from kgtool.agents.zeroshot import MjolnirZS
from kgtool.errors import KgtoolError


@dataclass(frozen=True)
class ModelSpec:
    """A registered model: its factory and what it needs. Calling the spec calls the factory."""

    name: str
    factory: Callable[..., nn.Module]
    needs_features: bool = False
    trainable: bool = True
    description: str = ""
    defaults: dict[str, Any] = field(default_factory=dict)
    rollout: str = ""  # "module:function" replacing kgtool.train.rollout.run_batch (models adapting within an episode)
    default_lr: float | None = None  # learning rate `kgtool train` uses when --lr is not given
    graph_input: str = ""  # the input carrying the model's graph ("adjacency"...; "" none): eval's graph controls

    def __call__(self, **inputs: Any) -> nn.Module:
        return self.factory(**{**self.defaults, **inputs})


MODELS: dict[str, ModelSpec] = {}


def register_model(
    name: str, *, needs_features: bool = False, trainable: bool = True, description: str = "",
    rollout: str = "", default_lr: float | None = None, graph_input: str = "", **defaults: Any,
) -> Callable[[Callable[..., nn.Module]], Callable[..., nn.Module]]:
    """Decorator registering ``factory`` under ``name`` (a later registration of the same name replaces it)."""

    def deco(factory: Callable[..., nn.Module]) -> Callable[..., nn.Module]:
        MODELS[name] = ModelSpec(name, factory, needs_features, trainable, description, dict(defaults), rollout,
                                 default_lr, graph_input)
        return factory

    return deco


def model_spec(name: str) -> ModelSpec:
    """The spec of a registered model; one clear error naming the known models otherwise."""
    _load_optional_models()
    try:
        return MODELS[name]
    except KeyError:
        raise KgtoolError(f"unknown model {name!r}; known: {', '.join(sorted(MODELS))}") from None


def model_names() -> list[str]:
    """Every registered model name, sorted (the visual models included when their package is present)."""
    _load_optional_models()
    return sorted(MODELS)


def make_model(name: str, **inputs: Any) -> nn.Module:
    """Build the registered model ``name`` from the inputs listed in the module docstring."""
    return model_spec(name)(**inputs)


def rollout_function(model: nn.Module) -> Callable[..., Any] | None:
    """The spec's own batch loop of ``model`` (by its ``model_name``), or None for the standard A3C loop."""
    spec = MODELS.get(getattr(model, "model_name", ""))
    if spec is None or not spec.rollout:
        return None
    module, _, func = spec.rollout.partition(":")
    return getattr(importlib.import_module(module), func)


def _load_optional_models() -> None:
    """Import modules of other packages that register models (the visual models) when they exist."""
    for module in ("kgtool.agents.visual", "kgtool.agents.released", "kgtool.agents.savn"):
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name != module:
                raise


# ----- the models of this package -----
@register_model("random", trainable=False, description="uniform over the six actions (the paper's Random)")
def _make_random(**_: Any) -> nn.Module:
    return RandomAgent()


def _mjolnir(*, adjacency, word_vectors, use_context_layer=True, train_adjacency=False, hidden_size=512,
             dropout=0.0, prev_action="index", graph_unit="relu", graph_init="default", **_: Any) -> nn.Module:
    if adjacency is None or word_vectors is None:
        raise KgtoolError("MJOLNIR-o needs the graph adjacency and the word vectors")
    if {"node_size", "node_input", "attention_query", "target_row", "node_cosine"} & set(_):
        raise KgtoolError("--node-size, --node-input, --attention-query, --target-row and --no-node-cosine are "
                          "mjolnir-zs's (its per-node features, its attention and its LSTM input); MJOLNIR-o has "
                          "none")
    return MjolnirO(adjacency, word_vectors, hidden_size=hidden_size, dropout=dropout,
                    use_context_layer=use_context_layer, train_adjacency=train_adjacency, prev_action=prev_action,
                    graph_unit=graph_unit, graph_init=graph_init)


@register_model("mjolnir-o", graph_input="adjacency",
                description="MJOLNIR-o: context matrix + Contextualized Graph Network, A3C")
def _make_mjolnir_o(*, adjacency=None, word_vectors=None, **kw: Any) -> nn.Module:
    return _mjolnir(adjacency=adjacency, word_vectors=word_vectors, **kw)


@register_model("mjolnir-o-no-g", graph_input="adjacency",
                description="MJOLNIR-o without the third GCN layer over the context")
def _make_mjolnir_o_no_g(*, adjacency=None, word_vectors=None, **kw: Any) -> nn.Module:
    kw.pop("use_context_layer", None)
    return _mjolnir(adjacency=adjacency, word_vectors=word_vectors, use_context_layer=False, **kw)


@register_model("mjolnir-o-w", graph_input="adjacency_weighted",
                description="MJOLNIR-o over the weighted (relationship-count) adjacency")
def _make_mjolnir_o_w(*, adjacency_weighted=None, word_vectors=None, **kw: Any) -> nn.Module:
    kw.pop("adjacency", None)
    return _mjolnir(adjacency=adjacency_weighted, word_vectors=word_vectors, **kw)


@register_model("mjolnir-zs", graph_input="adjacency",
                description="kgtool's zero-shot model: shared per-node layers over the graph, attention keyed by "
                            "the target")
def _make_mjolnir_zs(*, adjacency=None, word_vectors=None, train_adjacency=False, hidden_size=512, dropout=0.0,
                     prev_action="index", graph_unit="relu", graph_init="default", node_size=64,
                     node_input="words", attention_query="target", target_row=False, node_cosine=True,
                     **_: Any) -> nn.Module:
    if adjacency is None or word_vectors is None:
        raise KgtoolError("mjolnir-zs needs the graph adjacency and the word vectors")
    if train_adjacency or graph_unit != "relu" or graph_init != "default":
        raise KgtoolError("mjolnir-zs has no trainable adjacency, graph unit or graph initialisation to choose "
                          "(--train-adjacency, --graph-unit and --graph-init are MJOLNIR-o's)")
    return MjolnirZS(adjacency, word_vectors, hidden_size=hidden_size, dropout=dropout, prev_action=prev_action,
                     node_size=node_size, node_input=node_input, query=attention_query,
                     target_row=target_row, node_cosine=node_cosine)
