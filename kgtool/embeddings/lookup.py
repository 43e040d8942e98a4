"""How a vocabulary type is turned into word-vector tokens: the lookup rules, in their fixed order.

For each type the rules are tried in this order and the first that finds every token it needs wins; the
winning rule and the tokens it used are recorded per type in the table and the manifest.

1. ``alias``: the type has a line in the user's ``--aliases`` file (``TableTop -> table top``); the vectors
   of the listed words are averaged (each word as written, then lower-cased). An alias is an instruction: when
   its words are not all found the type is missing; the other rules are not tried behind the user's back.
2. ``exact``: the type name itself (``CoffeeMachine`` in MJOLNIR's own vector file).
3. ``lower``: the lower-cased name (``Apple`` -> ``apple``, ``CD`` -> ``cd``).
4. ``compound``: the words of a CamelCase / snake_case / hyphenated name, averaged (``CoffeeMachine`` ->
   ``coffee`` + ``machine``, ``TVStand`` -> ``tv`` + ``stand``); each word lower-cased first, then as written.
5. ``compound-split``: a one-word name made of two dictionary words (``Glassbottle`` -> ``glass`` +
   ``bottle``): every split of the lower-cased name into two parts of at least 3 characters is tried, and the
   most balanced split whose two parts both have vectors wins.

A type that no rule resolves is missing: an error listing every missing type, or with ``allow_missing`` a
zero vector with rule ``missing``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from kgtool.errors import KgtoolError
from kgtool.jsonio import read_text, rule_lines

RULE_ORDER: tuple[str, ...] = ("alias", "exact", "lower", "compound", "compound-split")
MISSING = "missing"
MIN_SPLIT_PART = 3

_WORD = re.compile(r"[A-Z]+(?=[A-Z][a-z])|[A-Z]?[a-z]+|[A-Z]+|[0-9]+|[^A-Za-z0-9_\- ]+")


def ascii_split(text: str) -> list[str]:
    """Split on ASCII spaces and tabs only: a non-breaking space stays inside its word."""
    return [w for w in re.split(r"[ \t]+", text) if w]


def split_compound(name: str) -> list[str]:
    """The words of a compound type name: ``CoffeeMachine`` -> [Coffee, Machine], ``TVStand`` -> [TV, Stand].

    Underscores, hyphens and ASCII spaces separate words too; a name with one word gives a one-item list.
    """
    words: list[str] = []
    for chunk in re.split(r"[_\- ]+", name):
        if chunk:
            words.extend(_WORD.findall(chunk) or [chunk])
    return words or [name]


@dataclass(frozen=True)
class Candidate:
    """One way to build a type's vector: the average of ``words``, each word the first found alternative."""

    rule: str
    words: tuple[tuple[str, ...], ...]


def _alternatives(word: str, lower_first: bool) -> tuple[str, ...]:
    low = word.lower()
    if low == word:
        return (word,)
    return (low, word) if lower_first else (word, low)


def candidates_for(type_name: str, alias: tuple[str, ...] | None = None) -> list[Candidate]:
    """The candidates of one type, in rule order (only those that apply to the name)."""
    if alias is not None:
        return [Candidate("alias", tuple(_alternatives(w, lower_first=False) for w in alias))]
    out = [Candidate("exact", ((type_name,),))]
    low = type_name.lower()
    if low != type_name:
        out.append(Candidate("lower", ((low,),)))
    parts = split_compound(type_name)
    if len(parts) > 1:
        out.append(Candidate("compound", tuple(_alternatives(p, lower_first=True) for p in parts)))
    elif len(low) >= 2 * MIN_SPLIT_PART and low.isalpha():
        # most balanced splits first: the first one found wins
        cuts = sorted(range(MIN_SPLIT_PART, len(low) - MIN_SPLIT_PART + 1),
                      key=lambda c: (abs(len(low) - 2 * c), c))
        for c in cuts:
            out.append(Candidate("compound-split", ((low[:c],), (low[c:],))))
    return out


def tokens_needed(cands: list[Candidate]) -> set[str]:
    return {alt for c in cands for word in c.words for alt in word}


def resolve(cands: list[Candidate], found: set[str] | dict) -> tuple[str, tuple[str, ...]] | None:
    """The first candidate whose words all have a token in ``found``: (rule, tokens used), or None."""
    for c in cands:
        chosen = []
        for word in c.words:
            hit = next((alt for alt in word if alt in found), None)
            if hit is None:
                break
            chosen.append(hit)
        else:
            return c.rule, tuple(chosen)
    return None


def describe_tried(cands: list[Candidate]) -> str:
    """A short human list of what was looked for (for the missing-types error)."""
    shown = []
    for c in cands[:4]:
        shown.append("+".join(word[0] for word in c.words))
    more = f", +{len(cands) - 4} splits" if len(cands) > 4 else ""
    return ", ".join(shown) + more


def load_aliases(path: Path | str) -> dict[str, tuple[str, ...]]:
    """Read an aliases file: ``Type -> word word`` per line, ``#`` comments, blank lines ignored.

    The right-hand words are split on ASCII spaces and tabs only (a non-breaking space stays inside a token).
    """
    path = Path(path)
    aliases: dict[str, tuple[str, ...]] = {}
    for lineno, line in rule_lines(read_text(path, "aliases file"), strip=" \t\r"):
        if "->" not in line:
            raise KgtoolError(f"{path}: expected 'Type -> word [word ...]' (line {lineno})")
        left, right = line.split("->", 1)
        name = left.strip(" \t")
        words = ascii_split(right.strip(" \t"))
        if not name or not words or len(ascii_split(name)) != 1:
            raise KgtoolError(f"{path}: expected 'Type -> word [word ...]' (line {lineno})")
        if name in aliases:
            raise KgtoolError(f"{path}: type {name!r} has a second alias (line {lineno})")
        aliases[name] = tuple(words)
    return aliases
