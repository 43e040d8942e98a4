
import pytest

from kgtool.artifacts import ArtifactStore, sha256_file
from kgtool.errors import KgtoolError


def _build(store, params, src, payload="x"):
    build = store.begin("demo", "default", params=params, inputs={"src": src})
    if build.existing is not None:
        return build.existing, True
    with build as work:
        (work / "out.txt").write_text(payload)
        build.extra["stats"] = {"n": 1}
    return build.artifact, False


def test_build_writes_manifest_and_reuses(tmp_path):
    src = tmp_path / "in.txt"
    src.write_text("hello")
    store = ArtifactStore(tmp_path / "outputs")
    a, reused = _build(store, {"k": 1}, src)
    assert not reused and a.version == 1 and a.path == tmp_path / "outputs" / "demo" / "default" / "v1"
    m = a.manifest
    assert m["stage"] == "demo" and m["version"] == 1 and m["params"] == {"k": 1}
    assert m["inputs"]["src"]["sha256"] == sha256_file(src) and m["inputs"]["src"]["size"] == 5
    assert m["outputs"]["out.txt"]["size"] == 1 and m["stats"] == {"n": 1}
    again, reused = _build(store, {"k": 1}, src)
    assert reused and again.version == 1
    other, reused = _build(store, {"k": 2}, src)
    assert not reused and other.version == 2
    src.write_text("changed")
    third, reused = _build(store, {"k": 1}, src)
    assert not reused and third.version == 3
    assert [v.version for v in store.versions("demo", "default")] == [1, 2, 3]
    assert store.resolve(None, "demo").version == 3
    assert store.resolve("default/v2", "demo").version == 2
    assert store.resolve(str(a.path), "demo").version == 1


def test_failed_or_interrupted_build_leaves_nothing(tmp_path):
    store = ArtifactStore(tmp_path / "outputs")
    for exc in (ValueError("boom"), KeyboardInterrupt()):
        build = store.begin("demo", "default", params={})
        with pytest.raises(type(exc)):
            with build as work:
                (work / "half.txt").write_text("partial")
                raise exc
    folder = tmp_path / "outputs" / "demo" / "default"
    assert list(folder.iterdir()) == []
    with pytest.raises(KgtoolError, match="no demo artifact"):
        store.latest("demo")


def test_upstream_recorded_and_changes_fingerprint(tmp_path):
    store = ArtifactStore(tmp_path / "o")
    b = store.begin("up", "default", params={})
    with b as w:
        (w / "f").write_text("1")
    up1 = b.artifact
    b = store.begin("up", "default", params={"v": 2})
    with b as w:
        (w / "f").write_text("2")
    up2 = b.artifact
    d1 = store.begin("down", "default", params={}, upstream=[up1])
    d2 = store.begin("down", "default", params={}, upstream=[up2])
    assert d1.fingerprint != d2.fingerprint
    with d1 as w:
        (w / "g").write_text("")
    assert d1.artifact.manifest["upstream"][0]["version"] == 1


def test_bad_references(tmp_path):
    store = ArtifactStore(tmp_path / "o")
    with pytest.raises(KgtoolError, match="use vN"):
        store.resolve("default/latestish", "demo")
    with pytest.raises(KgtoolError, match="input not found"):
        store.begin("demo", "default", params={}, inputs={"x": tmp_path / "nope"})


def test_version_folder_permissions_follow_umask(tmp_path):
    import os
    import stat

    store = ArtifactStore(tmp_path / "o")
    old = os.umask(0o022)
    try:
        b = store.begin("demo", "default", params={})
        with b as w:
            (w / "f").write_text("")
    finally:
        os.umask(old)
    assert stat.S_IMODE(b.artifact.path.stat().st_mode) == 0o755


def test_large_input_hash_is_cached_until_the_file_changes(tmp_path):
    import os

    big = tmp_path / "big.bin"
    big.write_bytes(b"a" * (1 << 20))
    store = ArtifactStore(tmp_path / "o")
    assert store.known_sha256(big) is None
    first = store.describe_input(big)["sha256"]
    assert first == sha256_file(big) and store.known_sha256(big) == first
    big.write_bytes(b"b" * (1 << 20))
    os.utime(big, ns=(1, 1))  # a new mtime: the cached hash no longer applies
    assert store.known_sha256(big) is None
    assert store.describe_input(big)["sha256"] == sha256_file(big) != first


def test_a_hash_cache_temporary_left_by_a_dead_writer_is_collected(tmp_path, monkeypatch):
    """A writer killed between writing its temporary and renaming it leaves ``.hash-cache.json.<pid>.tmp``:
    the name ``kgtool artifacts gc`` removes once that process is gone (never while it lives)."""
    import os

    from kgtool import hashes
    from kgtool.verify import collect_garbage

    big = tmp_path / "big.bin"
    big.write_bytes(b"a" * (1 << 20))
    store = ArtifactStore(tmp_path / "o")

    def killed(src, dst):  # the rename never happens
        raise OSError("killed")

    monkeypatch.setattr(hashes.os, "replace", killed)
    store.describe_input(big)
    monkeypatch.undo()
    mine = store.root / f".hash-cache.json.{os.getpid()}.tmp"
    assert [p.name for p in store.root.iterdir()] == [mine.name]
    collect_garbage(store)
    assert mine.exists()  # this process is alive
    dead = store.root / ".hash-cache.json.999999999.tmp"
    mine.rename(dead)
    collect_garbage(store)
    assert not dead.exists()
