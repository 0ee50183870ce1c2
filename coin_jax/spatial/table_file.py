"""The spatial table file: `save_spatial_table` / `load_spatial_table` (versioned .npz).

A `SpatialTable` is written field by field from `dataclasses.fields(SpatialTable)`, so a
field added to the table is saved with no change here as long as its value is of a kind
this module knows: numpy or JAX arrays and numpy scalars, Python bool/int/float/str, None,
tuples of those scalars, and the containers `PolyFit` (a NamedTuple) and `SpatialChain` (a
dataclass), whose fields are saved the same way. A JSON manifest records each value's kind,
so loading rebuilds the types the table was saved with (JAX arrays stay JAX arrays) and the
arrays bit for bit. Writes are atomic (`files.atomic_write`). Every load error is a one-line
ValueError that names the file, as `training.TrainingTable.load`'s are.
"""

from __future__ import annotations

import dataclasses
import io
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ..files import atomic_write
from ..training import PolyFit
from .chain import SpatialChain
from .coin import SpatialTable

FORMAT = "coin_jax.SpatialTable"
FORMAT_VERSION = 1
CONTAINERS = {"PolyFit": PolyFit, "SpatialChain": SpatialChain}
SCALARS = {"bool": bool, "int": int, "float": float, "str": str}


def save_spatial_table(table: SpatialTable, path: str | Path) -> None:
    """Write `table` to `path` (.npz) atomically: an interrupted save keeps the old file."""
    if not isinstance(table, SpatialTable):
        raise TypeError(f"expected a SpatialTable, got {type(table).__name__}")
    arrays = {}
    manifest = {f.name: _encode(getattr(table, f.name), f.name, arrays)
                for f in dataclasses.fields(SpatialTable)}
    buffer = io.BytesIO()
    np.savez(buffer, format=np.asarray(FORMAT), format_version=np.asarray(FORMAT_VERSION),
             manifest=np.asarray(json.dumps(manifest)), **arrays)
    atomic_write(path, buffer.getvalue())


def load_spatial_table(path: str | Path, chain: SpatialChain | None = None) -> SpatialTable:
    """Read a table saved by `save_spatial_table`; with `chain`, check that the table was
    trained for that chain (same arrays, name and joint names)."""
    path = Path(path)
    arrays = _read_npz(path)
    _check_format(path, arrays)
    try:
        table = _decode_table(json.loads(str(arrays["manifest"])), arrays)
        _check_table(table)
    except KeyError as exc:
        raise ValueError(f"{path}: truncated or corrupt spatial table (missing entry "
                         f"{exc})") from None
    except (ValueError, TypeError, AttributeError) as exc:
        raise ValueError(f"{path}: invalid spatial table: {exc}") from None
    if chain is not None:
        difference = chain_difference(table.chain, chain)
        if difference:
            raise ValueError(f"{path}: trained for chain {table.chain.name!r} "
                             f"({table.chain.n} joints), not for {chain.name!r} "
                             f"({chain.n} joints): {difference}")
    return table


def table_kind(path: str | Path) -> str:
    """'spatial' or 'planar': which coin_jax table a file holds (ValueError for neither)."""
    path = Path(path)
    arrays = _read_npz(path, lazy=True)
    if "format" in arrays:
        return "spatial"
    if "arm_json" in arrays:  # `TrainingTable.save` (planar) writes no format tag
        return "planar"
    raise ValueError(f"{path}: not a coin_jax table (no 'format' or 'arm_json' entry)")


def chain_difference(a: SpatialChain, b: SpatialChain) -> str:
    """'' when a and b are the same chain, else the first difference, in words."""
    for f in dataclasses.fields(SpatialChain):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, (str, tuple)):
            if x != y:
                return f"{f.name} {x!r} != {y!r}"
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
    raise TypeError(f"field {key}: cannot save a {kind} (extend spatial/table_file.py)")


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


def _decode_table(manifest: dict, arrays: dict) -> SpatialTable:
    fields = {f.name: f for f in dataclasses.fields(SpatialTable)}
    unknown = sorted(set(manifest) - set(fields))
    if unknown:
        raise ValueError(f"fields {unknown} are not SpatialTable fields of this coin_jax")
    missing = [name for name, f in fields.items() if name not in manifest
               and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    if missing:
        raise ValueError(f"missing fields {missing}")
    return SpatialTable(**{name: _decode(spec, name, arrays) for name, spec in manifest.items()})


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
    except Exception as exc:  # zip, pickle and format errors of a corrupt or truncated file
        raise ValueError(f"{path}: not a readable table file, truncated or corrupt "
                         f"({type(exc).__name__}: {exc})") from None


def _check_format(path: Path, arrays: dict) -> None:
    if "format" not in arrays:
        what = "a planar training table" if "arm_json" in arrays else "not a coin_jax table"
        raise ValueError(f"{path}: {what}, not a coin_jax spatial table (train one with "
                         "`coin-jax train --arm spatial11|turntable4|ROBOT.urdf`)")
    if str(arrays["format"]) != FORMAT:
        raise ValueError(f"{path}: not a coin_jax spatial table (format "
                         f"{str(arrays['format'])!r})")
    try:
        version = int(arrays["format_version"])
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"{path}: truncated or corrupt spatial table (no format_version)") \
            from None
    if version != FORMAT_VERSION:
        raise ValueError(f"{path}: spatial table format_version {version}, this coin_jax "
                         f"reads {FORMAT_VERSION}")


def _check_table(table: SpatialTable) -> None:
    """The chain is valid (`SpatialChain.create` validates every field) and the arrays fit
    it: trailing axes only, so leading axes (e.g. training rays) may be added to the table."""
    chain = table.chain
    SpatialChain.create(**{f.name: getattr(chain, f.name)
                           for f in dataclasses.fields(SpatialChain)})
    n = chain.n
    if np.shape(table.centre) != (3,):
        raise ValueError(f"centre: expected shape (3,), got {np.shape(table.centre)}")
    if np.shape(table.q)[-1:] != (n,) or np.shape(table.lam)[-1:] != (3,):
        raise ValueError(f"q, lam: expected trailing axes {n} and 3, got {np.shape(table.q)} "
                         f"and {np.shape(table.lam)}")
    for f in dataclasses.fields(SpatialTable):
        fit = getattr(table, f.name)
        if not isinstance(fit, PolyFit):
            continue
        k = np.shape(fit.center)[-1]
        if np.shape(fit.breaks)[-1] != k + 1 or np.shape(fit.coeffs)[-3:-1] != (k, n + 3):
            raise ValueError(f"{f.name}: inconsistent shapes for a {n}-joint chain")
        if not all(np.all(np.isfinite(np.asarray(a))) for a in fit):
            raise ValueError(f"{f.name}: non-finite values")
    # one fit and one row of samples per training ray: a mismatch would gather another
    # ray's posture (jnp indexing clamps) instead of failing
    rays, samples = len(table.directions), len(table.radii)
    if np.shape(table.directions) != (rays, 3) or np.shape(table.fits.center)[0] != rays \
            or np.shape(table.eta) != (rays, samples) or np.shape(table.q)[:2] != (rays, samples):
        raise ValueError(f"directions, fits, eta, q: expected {rays} rays x {samples} radii, got "
                         f"{np.shape(table.directions)}, {np.shape(table.fits.center)}, "
                         f"{np.shape(table.eta)}, {np.shape(table.q)}")
