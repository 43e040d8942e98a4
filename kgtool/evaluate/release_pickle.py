"""MJOLNIR's episode lists, ``test_val_split/<room>_{test,val}.pkl``: read without running code, and written.

The released ``episodes/test_val_episode.py`` unpickles a list of records ``{"scene": "FloorPlan21",
"state": ThorAgentState, "task_data": [goal objectIds], "goal_object_type": "Mug", "room": "Kitchen",
"glove_embedding": the target's word vector}`` and assigns ``state`` to its offline controller, so the start
state is an instance of its class ``datasets.offline_controller_with_small_rotation.ThorAgentState``.

:func:`read_release_pickle` unpickles with a restricted unpickler: plain dicts, lists, tuples, strings, numbers,
None and bools, plus three things a list of episodes holds as data, each rebuilt by kgtool's own code from
its fields (nothing named by the file is imported or called): ``ThorAgentState`` (its five numbers),
numeric numpy arrays and numpy scalars (dtype code and raw bytes; protocol 2 spells bytes as
``_codecs.encode(text, 'latin1')``, admitted for exactly that). Anything else is refused, naming the file
and the record. :func:`write_release_pickle` writes the same records as a protocol-2 pickle, emitted opcode
by opcode so that ``ThorAgentState`` is named without importing the release.
"""

from __future__ import annotations

import io
import math
import pickle
import struct
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from kgtool.errors import KgtoolError

STATE_MODULE, STATE_CLASS = "datasets.offline_controller_with_small_rotation", "ThorAgentState"
STATE_FIELDS = ("x", "y", "z", "rotation", "horizon")
RECORD_KEYS = ("scene", "state", "task_data", "goal_object_type", "room", "glove_embedding")
_NUMERIC_KINDS = set("fiub")


class StateRecord:
    """The fields of a released ``ThorAgentState`` (x, y, z in metres, rotation and horizon in degrees)."""

    def __init__(self, x: float = 0.0, y: float = 0.0, z: float = 0.0, rotation: float = 0.0, horizon: float = 0.0):
        self.x, self.y, self.z, self.rotation, self.horizon = x, y, z, rotation, horizon

    def __setstate__(self, state: Any) -> None:
        if not isinstance(state, dict) or not set(STATE_FIELDS) <= set(state):
            raise KgtoolError(f"a {STATE_CLASS} without {', '.join(STATE_FIELDS)}")
        for k in STATE_FIELDS:
            v = state[k]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise KgtoolError(f"a {STATE_CLASS} whose {k} is {v!r}, not a finite number")
            setattr(self, k, v)


class _Refused:
    """Stands in for anything the file names that is not data; the record holding it is then refused."""

    name = "?"

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        pass

    def __setstate__(self, state: Any) -> None:
        pass


def _refused(name: str) -> type:
    return type("Refused", (_Refused,), {"name": name})


class _Dtype:
    """A numpy dtype named by code (``f4``, ``<f8``...); only numeric kinds."""

    def __init__(self, code: Any = "", *_: Any) -> None:
        code = str(code)
        if (not code or code.lstrip("<>|=")[:1] not in _NUMERIC_KINDS
                or any(c not in "<>|=fiub0123456789" for c in code)):
            raise KgtoolError(f"a numpy dtype {code!r}, not a plain number type")
        self.code, self.order = code, "="

    def __setstate__(self, state: Any) -> None:
        if isinstance(state, tuple) and len(state) > 1 and state[1] in ("<", ">", "|", "="):
            self.order = state[1]

    def numpy(self) -> np.dtype:
        return np.dtype((self.order if self.order != "|" else "=") + self.code.lstrip("<>|="))


class _ArrayRecord:
    """A numeric numpy array: shape, dtype and raw bytes from ``ndarray.__reduce__``'s state."""

    def __init__(self, *_: Any) -> None:
        self.value: np.ndarray | None = None

    def __setstate__(self, state: Any) -> None:
        if not (isinstance(state, tuple) and len(state) == 5 and isinstance(state[2], _Dtype)
                and isinstance(state[4], (bytes, bytearray))):
            raise KgtoolError("a numpy array whose state is not (version, shape, dtype, fortran, bytes)")
        shape = tuple(int(n) for n in state[1])
        self.value = np.frombuffer(bytes(state[4]), dtype=state[2].numpy()).reshape(
            shape, order="F" if state[3] else "C").copy()


def _scalar(dtype: Any, raw: Any = b"") -> Any:
    if not isinstance(dtype, _Dtype) or not isinstance(raw, (bytes, bytearray)):
        raise KgtoolError("a numpy scalar that is not (dtype, bytes)")
    return np.frombuffer(bytes(raw), dtype=dtype.numpy())[0].item()


def _reconstruct(cls: Any, shape: Any = (0,), code: Any = b"b") -> _ArrayRecord:
    if cls is not _ArrayRecord:
        raise KgtoolError("numpy's _reconstruct of something other than an ndarray")
    return _ArrayRecord()


def _encode(text: Any, encoding: Any = "utf-8") -> bytes:
    """``_codecs.encode``, as protocol-2 pickles spell bytes: only str in latin-1 (or UTF-8)."""
    if not isinstance(text, str) or encoding not in ("latin1", "latin-1", "utf-8", "utf8"):
        raise KgtoolError("a call of _codecs.encode other than bytes as text")
    return text.encode(encoding)


class _Object:
    """``builtins.object`` as protocols 0 and 1 name it in ``copy_reg._reconstructor(cls, object, None)``."""


def _copyreg_reconstructor(cls: Any, base: Any = None, state: Any = None) -> Any:
    if cls is not StateRecord or base is not _Object or state is not None:
        raise KgtoolError("copy_reg._reconstructor of something other than a ThorAgentState")
    return StateRecord()


_ALLOWED: dict[tuple[str, str], Any] = {("copy_reg", "_reconstructor"): _copyreg_reconstructor,
                                        ("copyreg", "_reconstructor"): _copyreg_reconstructor,
                                        ("__builtin__", "object"): _Object, ("builtins", "object"): _Object,
                                        (STATE_MODULE, STATE_CLASS): StateRecord, ("_codecs", "encode"): _encode}
for _m in ("numpy.core.multiarray", "numpy._core.multiarray"):
    _ALLOWED[(_m, "_reconstruct")] = _reconstruct
    _ALLOWED[(_m, "scalar")] = _scalar
_ALLOWED[("numpy", "ndarray")] = _ArrayRecord
_ALLOWED[("numpy", "dtype")] = _Dtype


class _DataUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        return _ALLOWED.get((module, name)) or _refused(f"{module}.{name}")

    def persistent_load(self, pid: Any) -> Any:
        return _refused(f"persistent id {pid!r}")()


def _plain(value: Any, where: str) -> Any:
    """``value`` with stand-ins replaced by data; the first thing that is not data raises."""
    if isinstance(value, _ArrayRecord):
        return value.value
    if isinstance(value, _Refused):
        raise KgtoolError(f"{where} holds {type(value).name}, which is not data; refused, nothing of it was run")
    if isinstance(value, type) or callable(value) and not isinstance(value, StateRecord):
        name = getattr(value, "name", getattr(value, "__name__", type(value).__name__))
        raise KgtoolError(f"{where} holds {name}, which is not data; refused, nothing of it was run")
    if isinstance(value, dict):
        return {k: _plain(v, where) for k, v in value.items()}
    if isinstance(value, list):
        return [_plain(v, where) for v in value]
    if isinstance(value, tuple):
        return tuple(_plain(v, where) for v in value)
    if value is None or isinstance(value, (bool, int, float, str, bytes, StateRecord)):
        return value
    raise KgtoolError(f"{where} holds a {type(value).__name__}, which is not data; refused")


def read_release_pickle(path: Path | str) -> list[dict[str, Any]]:
    """The records of a released ``test_val_split/*.pkl`` (restricted unpickling; see the module docstring)."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise KgtoolError(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        data = _DataUnpickler(io.BytesIO(raw)).load()
    except KgtoolError as exc:
        raise KgtoolError(f"{path}: {exc}") from None
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError, AttributeError, IndexError, KeyError,
            struct.error, UnicodeDecodeError, MemoryError, RecursionError) as exc:
        raise KgtoolError(f"{path}: not a pickled episode list ({type(exc).__name__}: {str(exc)[:100]})") from None
    try:
        if not isinstance(data, (list, tuple)):
            _plain(data, f"{path}: the top-level value")
            raise KgtoolError(f"{path}: expected a list of episode records, found a {type(data).__name__}")
        return [_plain(rec, f"{path}: record {i}") for i, rec in enumerate(data, 1)]
    except RecursionError:
        raise KgtoolError(f"{path}: nested too deeply to be an episode list") from None


# ----------------------------------------------------------------------------------------------------- writing
def _emit(out: io.BytesIO, value: Any) -> None:
    if value is None:
        out.write(pickle.NONE)
    elif value is True or value is False:
        out.write(pickle.NEWTRUE if value else pickle.NEWFALSE)
    elif isinstance(value, int):
        if not -2**31 <= value < 2**31:
            raise KgtoolError(f"integer {value} does not fit the episode list's 4-byte integers")
        out.write(pickle.BININT + struct.pack("<i", value))
    elif isinstance(value, float):
        out.write(pickle.BINFLOAT + struct.pack(">d", value))
    elif isinstance(value, str):
        b = value.encode("utf-8")
        out.write(pickle.BINUNICODE + struct.pack("<I", len(b)) + b)
    elif isinstance(value, (list, tuple)):
        out.write(pickle.EMPTY_LIST + pickle.MARK)
        for v in value:
            _emit(out, v)
        out.write(pickle.APPENDS)
    elif isinstance(value, dict):
        out.write(pickle.EMPTY_DICT + pickle.MARK)
        for k, v in value.items():
            _emit(out, str(k))
            _emit(out, v)
        out.write(pickle.SETITEMS)
    elif isinstance(value, StateRecord):  # ThorAgentState.__new__(cls); then its __dict__, as pickle does
        out.write(pickle.GLOBAL + f"{STATE_MODULE}\n{STATE_CLASS}\n".encode() + pickle.EMPTY_TUPLE + pickle.NEWOBJ)
        _emit(out, {k: getattr(value, k) for k in STATE_FIELDS})
        out.write(pickle.BUILD)
    else:
        raise KgtoolError(f"cannot write a {type(value).__name__} into an episode list")


def release_pickle_bytes(records: Sequence[dict[str, Any]]) -> bytes:
    """Protocol-2 pickle of ``records`` (str, int, float, bool, None, lists, dicts and :class:`StateRecord`)."""
    out = io.BytesIO()
    out.write(pickle.PROTO + b"\x02")
    _emit(out, list(records))
    out.write(pickle.STOP)
    return out.getvalue()


def write_release_pickle(path: Path, records: Sequence[dict[str, Any]]) -> None:
    """Write ``records`` as a released episode list (a pickle the release's ``pickle.load`` reads)."""
    Path(path).write_bytes(release_pickle_bytes(records))
