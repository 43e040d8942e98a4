"""The single streaming pass over Visual Genome relationships (and objects): counts of (subject type, canonical
predicate, object type), with every name's match recorded for mapping.csv."""

from __future__ import annotations

import gc
from dataclasses import dataclass, field
from operator import itemgetter
from pathlib import Path
from typing import Callable, Optional

from kgtool.errors import KgtoolError
from kgtool.graph.aliases import AliasTable
from kgtool.graph.names import Match, NameMapper
from kgtool.graph.vg_reader import FastPathUnavailable, ReadPosition, image_id, iter_record_texts, iter_records
from kgtool.graph.words import normalise


@dataclass
class Counts:
    """The single pass over the relationships."""

    triples: dict[tuple[int, int, int], int]
    predicates: list[str]  # canonical predicate per predicate id
    name_matches: dict[str, Match]  # raw VG name -> match by name alone
    name_occurrences: dict[str, int]  # raw VG name -> occurrences as a relationship end
    synset_matches: dict[tuple[str, str], Match]  # (raw name, synset) -> match, for names no name rule matched
    synset_occurrences: dict[tuple[str, str], int]  # only for (name, synset) that matched
    object_occurrences: dict[str, int]
    images: int = 0
    relationships: int = 0
    matched: int = 0
    skipped: dict[str, int] = field(default_factory=dict)
    raw_predicates: int = 0


class PredicateCanon:
    """Raw VG predicate -> canonical predicate (normalised, then the alias group's first term)."""

    def __init__(self, aliases: AliasTable):
        self.aliases = aliases

    def __call__(self, raw: str) -> str:
        p = normalise(raw)
        return self.aliases.canonical.get(p, p)


class _FastPathFailed(Exception):
    """The fast path met something it does not handle; the exact reader takes over."""


def _struct_decoder():
    """A msgspec decoder for one image record that reads only the fields build-graph needs (None if absent)."""
    try:
        import msgspec  # lazy: msgspec
    except ImportError:  # pragma: no cover - msgspec is a dependency; the exact reader still works without it
        return None

    # defstruct, not class bodies: this module's postponed annotations could not see local classes
    end = msgspec.defstruct("End", [("name", Optional[str], None), ("names", Optional[list], None),
                                    ("synsets", Optional[list], None)], gc=False)
    rel = msgspec.defstruct("Rel", [("predicate", str), ("subject", end), ("object", end)], gc=False)
    image = msgspec.defstruct("Image", [("relationships", list[rel])], gc=False)
    return msgspec.json.Decoder(image).decode


def count_relationships(
    path: Path,
    mapper: NameMapper,
    canon: PredicateCanon,
    predicate_filter: frozenset[str] | None,
    on_progress: Callable[[int, int], None] | None = None,
    fast: bool = True,
) -> Counts:
    """One streaming pass over a VG relationships file; raises KgtoolError naming the record at fault.

    The fast path splits the file into image records itself and decodes each with msgspec, reading only the
    names, synsets and predicates. Anything it does not expect (a malformed file, an unusual layout) makes it
    give up, and the exact path - the stdlib C decoder, one record at a time - reads the file from the start
    and names the record at fault. Both give identical counts.
    """
    decode = _struct_decoder() if fast else None
    if decode is not None:
        try:
            return _count(path, mapper, canon, predicate_filter, on_progress, decode)
        except _FastPathFailed:
            pass
    return _count(path, mapper, canon, predicate_filter, on_progress, None)


def _count(path, mapper, canon, predicate_filter, on_progress, decode) -> Counts:
    """The counting pass: the fast path's loop over msgspec structs when ``decode`` is given, else the exact
    path's over dicts; raises _FastPathFailed when the fast path meets what it does not handle.

    Kept whole for speed: its loops run once per relationship (tens of millions on Visual Genome), reading the
    name, synset and predicate tables through local variables and local closures, and they are written out
    twice (structs, dicts) so that no relationship pays a function call. Splitting the body would turn those
    locals into attribute or argument lookups on every relationship. Timed by benchmarks/vg_benchmark.py (its
    "counting pass alone" contender), figures in BENCHMARKS.md's "build-graph" section.
    """
    v = len(mapper.types)
    names: dict[str, list] = {}  # raw VG name -> [type index (-1: none), occurrences, Match]
    synset_idx: dict[str, int] = {}  # synset -> type index of its lemma (-1: none)
    synset_info: dict[str, Match] = {}
    syn_matches: dict[tuple[str, str], Match] = {}
    syn_occ: dict[tuple[str, str], int] = {}
    pred_idx: dict[str, int] = {}
    pred_ids: dict[str, int] = {}
    pred_names: list[str] = []
    triples: dict[int, int] = {}
    n_images = n_rel = n_matched = 0
    skip_s = skip_o = skip_both = skip_pred = 0
    where = ReadPosition()

    def new_name(raw: str) -> list:
        m = mapper.map(normalise(raw))
        entry = names[raw] = [m.index, 0, m]
        return entry

    def by_synset(raw: str, syn: str, i: int) -> int:
        """A name no rule matched, whose occurrence has synset ``syn`` (``i``: its cached lemma match, -2 if not
        looked up yet): the synset may still match, unless the overrides forbid the name on that type."""
        if i == -2:
            m = mapper.synset_match(syn)
            synset_info[syn] = m
            synset_idx[syn] = i = m.index
        if i < 0:
            return -1
        key = (raw, syn)
        m = syn_matches.get(key)
        if m is None:
            m = syn_matches[key] = synset_info[syn] if mapper.allowed(normalise(raw), i) else Match(-1, "forbidden")
        if m.index < 0:
            return -1
        syn_occ[key] = syn_occ.get(key, 0) + 1
        return i

    def new_predicate(raw: str) -> int:
        if not isinstance(raw, str):
            raise TypeError("predicate is not a string")
        c = canon(raw)
        if predicate_filter is not None and c not in predicate_filter:
            pid = -1
        else:
            known = pred_ids.get(c)
            if known is None:
                known = pred_ids[c] = len(pred_names)
                pred_names.append(c)
            pid = known
        pred_idx[raw] = pid
        return pid

    names_get = names.get
    syn_get = synset_idx.get
    pred_get = pred_idx.get
    tri_get = triples.get
    ends = itemgetter("subject", "object", "predicate")
    gc_was_enabled = gc.isenabled()
    gc.disable()  # the loop makes no reference cycles; collections would only rescan the records
    try:
        if decode is not None:
            try:
                texts = iter_record_texts(path, on_progress=on_progress)
                for text in texts:
                    try:
                        rels = decode(text).relationships
                    except Exception:  # any surprise: the exact reader re-reads and explains
                        raise _FastPathFailed from None
                    n_images += 1
                    try:
                        # The same steps as the exact path's loop below, written out twice on purpose: this
                        # runs once per relationship (tens of millions), here on msgspec structs, there on
                        # dicts, and a shared per-relationship function would add a call to every one.
                        for rel in rels:
                            s = rel.subject
                            o = rel.object
                            p = rel.predicate
                            sn = s.name or s.names[0]
                            on = o.name or o.names[0]
                            e = names_get(sn) or new_name(sn)
                            e[1] += 1
                            si = e[0]
                            e = names_get(on) or new_name(on)
                            e[1] += 1
                            oi = e[0]
                            if si < 0:
                                ss = s.synsets
                                if ss:
                                    si = syn_get(ss[0], -2)
                                    if si != -1:
                                        si = by_synset(sn, ss[0], si)
                            if oi < 0:
                                ss = o.synsets
                                if ss:
                                    oi = syn_get(ss[0], -2)
                                    if oi != -1:
                                        oi = by_synset(on, ss[0], oi)
                            pid = pred_get(p)
                            if pid is None:
                                pid = new_predicate(p)
                            if si < 0 or oi < 0:
                                if si < 0 and oi < 0:
                                    skip_both += 1
                                elif si < 0:
                                    skip_s += 1
                                else:
                                    skip_o += 1
                            elif pid < 0:
                                skip_pred += 1
                            else:
                                key = (pid * v + si) * v + oi
                                triples[key] = tri_get(key, 0) + 1
                                n_matched += 1
                    except Exception:
                        raise _FastPathFailed from None
                    n_rel += len(rels)
            except FastPathUnavailable:
                raise _FastPathFailed from None
        else:
            for rec in iter_records(path, "relationships", on_progress=on_progress, position=where):
                n_images += 1
                rels = rec["relationships"]
                try:
                    for rel in rels:
                        s, o, p = ends(rel)
                        sn = s.get("name") or s["names"][0]
                        on = o.get("name") or o["names"][0]
                        e = names_get(sn) or new_name(sn)
                        e[1] += 1
                        si = e[0]
                        e = names_get(on) or new_name(on)
                        e[1] += 1
                        oi = e[0]
                        if si < 0:
                            ss = s.get("synsets")
                            if ss:
                                si = syn_get(ss[0], -2)
                                if si != -1:
                                    si = by_synset(sn, ss[0], si)
                        if oi < 0:
                            ss = o.get("synsets")
                            if ss:
                                oi = syn_get(ss[0], -2)
                                if oi != -1:
                                    oi = by_synset(on, ss[0], oi)
                        pid = pred_get(p)
                        if pid is None:
                            pid = new_predicate(p)
                        if si < 0 or oi < 0:
                            if si < 0 and oi < 0:
                                skip_both += 1
                            elif si < 0:
                                skip_s += 1
                            else:
                                skip_o += 1
                        elif pid < 0:
                            skip_pred += 1
                        else:
                            key = (pid * v + si) * v + oi
                            triples[key] = tri_get(key, 0) + 1
                            n_matched += 1
                except (KeyError, TypeError, AttributeError, IndexError) as exc:
                    raise _diagnose(path, rec, where.record, exc) from None
                n_rel += len(rels)
    finally:
        if gc_was_enabled:
            gc.enable()
    if n_rel == 0:
        raise KgtoolError(
            f"{path}: empty corpus: {n_images} image records and no relationships"
        )
    decoded: dict[tuple[int, int, int], int] = {}
    for key, n in triples.items():
        rest, oi = divmod(key, v)
        pid, si = divmod(rest, v)
        decoded[(si, pid, oi)] = n
    return Counts(
        triples=decoded, predicates=pred_names, name_matches={k: e[2] for k, e in names.items()},
        name_occurrences={k: e[1] for k, e in names.items()},
        synset_matches=syn_matches, synset_occurrences=syn_occ, object_occurrences={}, images=n_images,
        relationships=n_rel, matched=n_matched, raw_predicates=len(pred_idx),
        skipped={"subject_unmatched": skip_s, "object_unmatched": skip_o, "both_unmatched": skip_both,
                 "predicate_filtered": skip_pred},
    )


def _diagnose(path: Path, rec: dict, record: int, exc: Exception) -> KgtoolError:
    """Find the first malformed relationship of an image record and say precisely what it lacks."""
    for k, rel in enumerate(rec["relationships"]):
        err = _record_error(path, rec, record, k, rel, exc)
        if err is not None:
            return err
    return KgtoolError(f"{path}: image record {record} (image id {image_id(rec)}) is malformed"
                       f" ({type(exc).__name__}: {exc})")


def _record_error(path: Path, rec: dict, record: int, k: int, rel: object, exc: Exception) -> KgtoolError | None:
    """What a malformed relationship lacks; None when this one is well-formed."""
    where = f"image record {record} (image id {image_id(rec)}), relationship {k + 1}"
    if not isinstance(rel, dict):
        return KgtoolError(f"{path}: {where} is not a JSON object")
    for key in ("subject", "object", "predicate"):
        if key not in rel:
            return KgtoolError(f"{path}: {where} is missing the required key '{key}'")
    if not isinstance(rel["predicate"], str):
        return KgtoolError(f"{path}: {where}: 'predicate' is not a string")
    for key in ("subject", "object"):
        end = rel[key]
        if not isinstance(end, dict):
            return KgtoolError(f"{path}: {where}: '{key}' is not a JSON object")
        name = end.get("name")
        names = end.get("names")
        if not name and not (isinstance(names, list) and names and isinstance(names[0], str) and names[0]):
            return KgtoolError(f"{path}: {where}: '{key}' has neither a 'name' nor a non-empty 'names' list")
        if name is not None and not isinstance(name, str):
            return KgtoolError(f"{path}: {where}: '{key}.name' is not a string")
        if not name and isinstance(names, list) and not isinstance(names[0], str):
            return KgtoolError(f"{path}: {where}: '{key}.names' holds a non-string")
        syns = end.get("synsets")
        if syns is not None and not (isinstance(syns, list) and all(isinstance(x, str) for x in syns)):
            return KgtoolError(f"{path}: {where}: '{key}.synsets' is not a list of strings")
    return None


def count_objects(path: Path, on_progress: Callable[[int, int], None] | None = None) -> tuple[dict[str, int], int]:
    """Occurrences of every raw object name in a VG objects.json (``names`` list, or ``name``)."""
    occ: dict[str, int] = {}
    n = 0
    where = ReadPosition()
    for rec in iter_records(path, "objects", on_progress=on_progress, position=where):
        for k, obj in enumerate(rec["objects"]):
            try:
                names = obj.get("names") or [obj["name"]]
                for nm in names:
                    occ[nm] = occ.get(nm, 0) + 1
                n += 1
            except (KeyError, TypeError, AttributeError) as exc:
                raise KgtoolError(
                    f"{path}: image record {where.record} (image id {image_id(rec)}), object {k + 1} has neither"
                    f" 'names' nor 'name' ({type(exc).__name__})"
                ) from None
    return occ, n
