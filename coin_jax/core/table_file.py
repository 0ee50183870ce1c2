"""Training-table files: one versioned .npz format for every kind of table.

A table (a frozen dataclass registered with `register`) is written field by field from
`dataclasses.fields`, so a field added to a table is saved with no change here as long as
its value is of a kind this module knows: numpy or JAX arrays and numpy scalars, Python
bool/int/float/str, None, tuples of those scalars, and registered containers (NamedTuples
such as `PolyFit`, dataclasses such as the arms), whose fields are saved the same way. A JSON
manifest records each value's kind, so loading rebuilds the types the table was saved with
(JAX arrays stay JAX arrays) and the arrays bit for bit; the `format` entry names the
table's class, so `load_table` returns a planar or a spatial table as the file says. Writes
are atomic (`files.atomic_write`). Every load error is a one-line ValueError naming the file.
"""

from __future__ import annotations

import dataclasses
import io
import json
import zipfile
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from .files import atomic_write
from .fits import PolyFit

FORMAT_PREFIX = "coin_jax."
FORMAT_VERSION = 2  # 1: the first wave's planar and spatial formats
TABLES: dict[str, type] = {}
CONTAINERS: dict[str, type] = {"PolyFit": PolyFit}
SCALARS = {"bool": bool, "int": int, "float": float, "str": str}


def register(*containers: type):
    """Class decorator: a table type (saved and loaded by its name; its `KIND` and its arm
    type's name the kind of arm in messages), with the container types (arms, their parts)
    its fields hold."""
    def decorate(cls):
        TABLES[cls.__name__] = cls
        CONTAINERS.update({c.__name__: c for c in containers})
        return cls
    return decorate


def save_table(table, path: str | Path) -> None:
    """Write `table` to `path` (.npz) atomically: an interrupted save keeps the old file."""
    kind = type(table).__name__
    if TABLES.get(kind) is not type(table):
        raise TypeError(f"expected a coin_jax table, got {kind}")
    arrays = {}
    manifest = {f.name: _encode(getattr(table, f.name), f.name, arrays)
                for f in dataclasses.fields(table)}
    buffer = io.BytesIO()
    np.savez(buffer, format=np.asarray(FORMAT_PREFIX + kind),
             format_version=np.asarray(FORMAT_VERSION), manifest=np.asarray(json.dumps(manifest)),
             **arrays)
    atomic_write(path, buffer.getvalue())


def load_table(path: str | Path, arm=None, kind: type | None = None):
    """Read a table saved by `save_table`; with `kind`, it must be of that class; with `arm`,
    it must have been trained for that arm (every array field, joint names included)."""
    path = Path(path)
    arrays = _read_npz(path)
    cls = _table_class(path, arrays)
    if arm is not None and type(arm).KIND != cls.KIND:
        raise ValueError(f"{path}: a {cls.KIND} table, but the arm {arm.name!r} is a "
                         f"{type(arm).KIND} arm")
    if kind is not None and cls is not kind:
        raise ValueError(f"{path}: a {cls.KIND} table, not a {kind.KIND} one")
    try:
        table = _decode_table(cls, json.loads(str(arrays["manifest"])), arrays)
        table.check()
    except KeyError as exc:
        raise ValueError(f"{path}: truncated or corrupt table (missing entry {exc})") from None
    except (ValueError, TypeError, AttributeError) as exc:
        raise ValueError(f"{path}: invalid table: {exc}") from None
    if arm is not None:
        difference = arm_difference(table.arm, arm)
        if difference:
            raise ValueError(f"{path}: trained for arm {table.arm.name!r} ({table.arm.n} "
                             f"joints), not for {arm.name!r} ({arm.n} joints): {difference}")
    return table


def table_class(path: str | Path) -> type:
    """The table class a file holds (ValueError when it holds none)."""
    path = Path(path)
    return _table_class(path, _read_npz(path, lazy=True) | _read_header(path))


def arm_difference(a, b) -> str:
    """'' when a and b are the same arm (every array field, and joint names), else the first
    difference, in words. Names and base metadata are not compared."""
    if type(a) is not type(b):
        return f"a {type(a).__name__}, not a {type(b).__name__}"
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if f.name == "joint_names":
            if x != y:
                return f"joint_names {x!r} != {y!r}"
            continue
        if not isinstance(x, (jax.Array, np.ndarray)):
            continue
        x, y = np.asarray(x), np.asarray(y)
        if x.shape != y.shape:
            return f"{f.name} has shape {x.shape}, not {y.shape}"
        if not np.allclose(x, y, rtol=1e-12, atol=0):
            return f"{f.name} differs"
    return ""


# ---------------------------------------------------------------------------- encoding
def _encode(value, key: str, arrays: dict) -> dict:
    """Put the arrays of `value` into `arrays` under `key` (dotted inside containers) and
    return its manifest entry."""
    kind = type(value).__name__
    if isinstance(value, CONTAINERS.get(kind, ())):
        names = value._fields if isinstance(value, tuple) else \
            [f.name for f in dataclasses.fields(value)]
        return {"kind": kind, "fields": {name: _encode(getattr(value, name), f"{key}.{name}",
                                                       arrays) for name in names}}
    if value is None:
        return {"kind": "none"}
    if kind in SCALARS:
        return {"kind": kind, "value": value}
    if isinstance(value, tuple) and all(type(v).__name__ in SCALARS for v in value):
        return {"kind": "tuple", "value": list(value)}
    if isinstance(value, (jax.Array, np.ndarray, np.generic)):
        array = np.asarray(value)
        if array.dtype == object:
            raise TypeError(f"field {key}: cannot save an object array")
        arrays[key] = array
        return {"kind": "jax" if isinstance(value, jax.Array) else
                "numpy_scalar" if isinstance(value, np.generic) else "numpy"}
    raise TypeError(f"field {key}: cannot save a {kind} (register it in core/table_file.py)")


def _decode(spec: dict, key: str, arrays: dict):
    """The value of one manifest entry (the inverse of `_encode`)."""
    kind = spec["kind"]
    if kind in CONTAINERS:
        return CONTAINERS[kind](**{name: _decode(s, f"{key}.{name}", arrays)
                                   for name, s in spec["fields"].items()})
    if kind in SCALARS:
        return SCALARS[kind](spec["value"])
    decoders = {"none": lambda: None, "tuple": lambda: tuple(spec["value"]),
                "jax": lambda: jnp.asarray(arrays[key]), "numpy": lambda: arrays[key],
                "numpy_scalar": lambda: arrays[key][()]}
    if kind not in decoders:
        raise ValueError(f"field {key}: unknown kind {kind!r}")
    return decoders[kind]()


def _decode_table(cls: type, manifest: dict, arrays: dict):
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(manifest) - set(fields))
    if unknown:
        raise ValueError(f"fields {unknown} are not {cls.__name__} fields of this coin_jax")
    missing = [name for name, f in fields.items() if name not in manifest
               and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    if missing:
        raise ValueError(f"missing fields {missing}")
    return cls(**{name: _decode(spec, name, arrays) for name, spec in manifest.items()})


# ---------------------------------------------------------------------------- checks
def _read_npz(path: Path, lazy: bool = False) -> dict:
    """Every array of the .npz (only the names, mapped to None, when `lazy`)."""
    try:
        with np.load(path, allow_pickle=False) as data:  # a lone .npy array has no `with`
            return dict.fromkeys(data.files) if lazy else {k: data[k] for k in data.files}
    except FileNotFoundError:
        raise ValueError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise ValueError(f"{path}: is a directory, not a table file") from None
    except (OSError, EOFError, ValueError, KeyError, UnicodeError, zipfile.BadZipFile) as exc:
        # zip, pickle and format errors of a corrupt or truncated file (not internal errors)
        raise ValueError(f"{path}: not a readable table file, truncated or corrupt "
                         f"({type(exc).__name__}: {exc})") from None


def _read_header(path: Path) -> dict:
    """The small entries of the .npz that name its format (what `table_class` needs)."""
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in ("format", "format_version") if k in data.files}
    except (OSError, ValueError, zipfile.BadZipFile):
        return {}


def _table_class(path: Path, arrays: dict) -> type:
    if "format" not in arrays:
        if "arm_json" in arrays:  # the first wave's planar format had no format tag
            raise ValueError(f"{path}: a planar table of an older coin_jax (format 1); train it "
                             "again with `coin-jax train`")
        raise ValueError(f"{path}: not a coin_jax table (train one with `coin-jax train`)")
    name = str(arrays["format"])
    cls = TABLES.get(name.removeprefix(FORMAT_PREFIX)) if name.startswith(FORMAT_PREFIX) else None
    if cls is None:
        raise ValueError(f"{path}: not a coin_jax table (format {name!r})")
    try:
        version = int(arrays["format_version"])
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"{path}: truncated or corrupt table (no format_version)") from None
    if version != FORMAT_VERSION:
        raise ValueError(f"{path}: table format_version {version}, this coin_jax reads "
                         f"{FORMAT_VERSION}; train it again with `coin-jax train`")
    return cls
