"""Name normalisation and the explainable mapping of Visual Genome names onto vocabulary types.

Every VG name goes through :func:`kgtool.graph.words.normalise` (lower case, punctuation and underscores to
spaces, apostrophes dropped, whitespace collapsed). :class:`NameMapper` then tries, in this order, and records
which rule matched (rules chain with ``+``, e.g. ``plural+camelcase-split`` for "arm chairs" -> ArmChair):

``override``         the overrides file forces the name onto a type (``Type = name, ...``)
``exact``            the name equals the type in lower case ("armchair" -> ArmChair, "cd" -> CD)
``camelcase-split``  the name equals the type split at its capitals ("coffee machine" -> CoffeeMachine)
``compound``         the name's words written together equal the type ("glass bottle" -> Glassbottle,
                     "bath tub" -> Bathtub)
``plural``           the name is a plural of one of the above ("knives" -> Knife, "shelves" -> Shelf), or the
                     type is plural and the name singular ("curtain" -> Curtains)
``alias``            another term of the name's VG object-alias group matches ("vas" -> "vases" -> Vase)
``head-noun``        (opt-in) a multi-word name whose trailing words match ("coffee mug" -> Mug)
``fuzzy``            (opt-in) a close spelling of a type form ("toastr" -> Toaster): difflib ratio >= 0.88
                     on names of at least 5 letters
``synset``           the lemma of the occurrence's WordNet synset matches (VG v1.2+: "couch" with
                     ``sofa.n.01``), only for names no rule above matched; decided per (name, synset)

Matching is always on whole words: "pot" never matches "potato", "pen" never "pencil", "cup" never
"cupboard". Forbid rules in the overrides file (``Type != name`` or ``* != name``) veto a match.
"""

from __future__ import annotations

import difflib
import functools
import re
from dataclasses import dataclass, field
from pathlib import Path

from kgtool.errors import KgtoolError
from kgtool.graph.aliases import EMPTY, AliasTable
from kgtool.graph.words import normalise
from kgtool.jsonio import read_text, rule_lines

_CAMEL = re.compile(r"(?<=[a-z0-9])(?=[A-Z])|(?<=[A-Z])(?=[A-Z][a-z])")
_IRREGULAR = {
    "men": "man", "women": "woman", "feet": "foot", "teeth": "tooth", "mice": "mouse", "people": "person",
    "children": "child", "geese": "goose", "ottomen": "ottoman", "dice": "die",
}
_NO_STRIP = ("ss", "us", "is", "ous")


def camel_split(type_name: str) -> str:
    """``CoffeeMachine`` -> ``coffee machine``; ``CD`` -> ``cd``; ``TVStand`` -> ``tv stand``."""
    return " ".join(_CAMEL.sub(" ", type_name).lower().split())


@functools.lru_cache(maxsize=1 << 17)
def singular_candidates(name: str) -> list[str]:
    """Possible singular forms of a normalised name (its last word de-pluralised), most likely first.

    Memoised (names repeat across rules and synset lemmas); callers must not modify the returned list.
    """
    if not name:
        return []
    head, _, last = name.rpartition(" ")
    prefix = head + " " if head else ""
    out: list[str] = []
    if last in _IRREGULAR:
        out.append(_IRREGULAR[last])
    elif len(last) > 3 and last.endswith("ies"):
        out.append(last[:-3] + "y")
    elif len(last) > 3 and last.endswith("ves"):
        out += [last[:-3] + "f", last[:-3] + "fe", last[:-1]]
    elif len(last) > 3 and last.endswith("oes"):
        out += [last[:-2], last[:-1]]
    elif len(last) > 3 and last.endswith(("ses", "xes", "zes", "ches", "shes")):
        out += [last[:-2], last[:-1]]
    elif len(last) > 2 and last.endswith("s") and not last.endswith(_NO_STRIP):
        out.append(last[:-1])
    return [prefix + w for w in out if w and prefix + w != name]


@dataclass(frozen=True)
class Match:
    """How one VG name was matched: the type index (-1: none), the rule chain and a readable detail."""

    index: int
    rule: str
    detail: str = ""


NO_MATCH = Match(-1, "", "")


@dataclass
class Overrides:
    """The ``--mapping-overrides`` file: forced matches and forbidden ones.

    Format, one rule per line, ``#`` comments::

        TableTop = table, coffee table     # force these VG names onto TableTop
        Pot != flower pot, pot holder      # never match these names to Pot (other rules may still apply)
        * != toilet water                  # never match this name to any type

    Names are normalised like VG names. A type that is not in the vocabulary is an error (with the line).
    """

    force: dict[str, str] = field(default_factory=dict)  # normalised name -> type
    forbid: dict[str, set[str]] = field(default_factory=dict)  # normalised name -> types ("*" = all)
    source: str = "none"

    def forbidden(self, name: str, type_name: str) -> bool:
        f = self.forbid.get(name)
        if not f:
            return False
        return "*" in f or type_name in f


def load_overrides(path: Path | str | None, types: tuple[str, ...]) -> Overrides:
    if path is None:
        return Overrides()
    path = Path(path)
    text = read_text(path, "mapping overrides file")
    known = set(types)
    ov = Overrides(source=str(path))
    for lineno, line in rule_lines(text):
        if "!=" in line:
            left, right = line.split("!=", 1)
            forbid = True
        elif "=" in line:
            left, right = line.split("=", 1)
            forbid = False
        else:
            raise KgtoolError(
                f"{path}: line {lineno}: expected 'Type = name, ...' or 'Type != name, ...', got {line[:60]!r}"
            )
        type_name = left.strip()
        if type_name != "*" and type_name not in known:
            raise KgtoolError(f"{path}: line {lineno}: {type_name!r} is not a vocabulary type")
        if type_name == "*" and not forbid:
            raise KgtoolError(f"{path}: line {lineno}: '*' is only allowed in a forbid rule ('* != name')")
        names = [normalise(n) for n in right.split(",")]
        names = [n for n in names if n]
        if not names:
            raise KgtoolError(f"{path}: line {lineno}: no VG names after '{'!=' if forbid else '='}'")
        for n in names:
            if forbid:
                ov.forbid.setdefault(n, set()).add(type_name)
            else:
                if n in ov.force and ov.force[n] != type_name:
                    raise KgtoolError(
                        f"{path}: line {lineno}: {n!r} is forced onto both {ov.force[n]} and {type_name}"
                    )
                ov.force[n] = type_name
    return ov


class NameMapper:
    """Maps VG names (and their synsets) onto vocabulary indices, remembering why.

    ``map(name, synset)`` is memoised by the caller; it is called once per distinct raw name.
    """

    _PRIORITY = {"exact": 0, "camelcase-split": 1, "compound": 2, "plural": 3}

    def __init__(
        self,
        types: tuple[str, ...],
        object_aliases: AliasTable | None = None,
        overrides: Overrides | None = None,
        fuzzy: bool = False,
        head_nouns: bool = False,
        fuzzy_cutoff: float = 0.88,
    ):
        self.types = tuple(types)
        self.index = {t: i for i, t in enumerate(self.types)}
        self.aliases = object_aliases or EMPTY
        self.overrides = overrides or Overrides()
        self.fuzzy = fuzzy
        self.head_nouns = head_nouns
        self.fuzzy_cutoff = fuzzy_cutoff
        # form -> (type index, rule); lower priority value wins, then vocabulary order
        forms: dict[str, tuple[int, str]] = {}
        compact: dict[str, tuple[int, str]] = {}

        def put(table: dict, key: str, i: int, rule: str) -> None:
            if not key:
                return
            old = table.get(key)
            if old is None or self._PRIORITY[rule] < self._PRIORITY[old[1]]:
                table[key] = (i, rule)

        for i, t in enumerate(self.types):
            lower = normalise(t)
            split = normalise(camel_split(t))
            put(forms, lower, i, "exact")
            put(forms, split, i, "camelcase-split")
            put(compact, split.replace(" ", ""), i, "compound")
            # a plural type ("Curtains", "Blinds") also matches its singular
            for s in singular_candidates(split)[:1]:
                put(forms, s, i, "plural")
                put(compact, s.replace(" ", ""), i, "plural")
        self._forms = forms
        self._compact = compact
        self._fuzzy_keys = sorted(set(forms) | set(compact))
        self._memo: dict[str, tuple[int, str] | None] = {}

    # ----- the rules -----
    def _direct(self, name: str) -> tuple[int, str] | None:
        """exact / camelcase-split / compound / plural, without aliases, synsets or overrides (memoised)."""
        memo = self._memo
        if name in memo:
            return memo[name]
        hit = memo[name] = self._direct_uncached(name)
        return hit

    def _direct_uncached(self, name: str) -> tuple[int, str] | None:
        hit = self._forms.get(name)
        if hit is not None:
            return hit
        hit = self._compact.get(name.replace(" ", ""))
        if hit is not None:
            return hit[0], "compound" if hit[1] != "plural" else "plural"
        for cand in singular_candidates(name):
            hit = self._forms.get(cand) or self._compact.get(cand.replace(" ", ""))
            if hit is not None:
                return hit[0], "plural" if hit[1] in ("exact", "plural") else f"plural+{hit[1]}"
        return None

    def _allowed(self, name: str, hit: tuple[int, str] | None) -> bool:
        return hit is not None and not self.overrides.forbidden(name, self.types[hit[0]])

    def _forced(self, name: str) -> Match | None:
        t = self.overrides.force.get(name)
        if t is not None:
            return Match(self.index[t], "override", f"{name} forced onto {t}")
        for cand in singular_candidates(name):
            t = self.overrides.force.get(cand)
            if t is not None and not self.overrides.forbidden(name, t):
                return Match(self.index[t], "plural+override", f"plural of {cand!r}, forced onto {t}")
        return None

    def map(self, name: str, synset: str | None = None) -> Match:
        """The type a normalised VG name maps onto, with the rule; ``NO_MATCH`` when none applies."""
        if not name:
            return NO_MATCH
        forced = self._forced(name)
        if forced is not None:
            return forced
        if self.overrides.forbidden(name, "*"):
            return Match(-1, "forbidden", "forbidden by the overrides file")
        hit = self._direct(name)
        if hit is not None and self._allowed(name, hit):
            return Match(hit[0], hit[1], "")
        vetoed = hit is not None
        # alias: the canonical term of the name's group first, then the other members in file order
        members = self.aliases.members(name)
        if members:
            for m in members:
                if m == name:
                    continue
                forced = self._forced(m)
                if forced is not None and not self.overrides.forbidden(name, self.types[forced.index]):
                    return Match(forced.index, "alias+" + forced.rule, f"via alias {m!r}")
                hit = self._direct(m)
                if hit is not None and self._allowed(name, hit):
                    return Match(hit[0], f"alias+{hit[1]}", f"via alias {m!r}")
        if self.head_nouns and " " in name:
            words = name.split(" ")
            for k in range(1, len(words)):
                tail = " ".join(words[k:])
                hit = self._direct(tail)
                if hit is not None and self._allowed(name, hit):
                    return Match(hit[0], f"head-noun+{hit[1]}", f"trailing words {tail!r}")
        if self.fuzzy:
            key = name.replace(" ", "")
            if len(key) >= 5:
                for cand in difflib.get_close_matches(key, self._fuzzy_keys, n=3, cutoff=self.fuzzy_cutoff):
                    c = cand.replace(" ", "")
                    hit = self._forms.get(cand) or self._compact.get(cand)
                    if hit is not None and self._allowed(name, hit):
                        ratio = difflib.SequenceMatcher(None, key, c).ratio()
                        return Match(hit[0], "fuzzy", f"close to {cand!r} (ratio {ratio:.2f})")
        if synset:
            sm = self.synset_match(synset)
            if sm.index >= 0 and not self.overrides.forbidden(name, self.types[sm.index]):
                return sm
        if vetoed:
            return Match(-1, "forbidden", "forbidden by the overrides file")
        return NO_MATCH

    def synset_match(self, synset: str) -> Match:
        """The type the lemma of a WordNet synset ("sofa.n.01" -> "sofa") matches, directly or via its alias."""
        if not isinstance(synset, str):
            return NO_MATCH
        lemma = normalise(synset.split(".", 1)[0])
        if not lemma:
            return NO_MATCH
        hit = self._direct(lemma)
        if hit is None:
            for m in self.aliases.members(lemma):
                hit = self._direct(m)
                if hit is not None:
                    break
        if hit is None:
            return NO_MATCH
        return Match(hit[0], f"synset+{hit[1]}", f"synset {synset}")

    def allowed(self, name: str, index: int) -> bool:
        """False when the overrides file forbids this (normalised) name on this type."""
        return not self.overrides.forbidden(name, self.types[index])
