"""Mapping another dataset's observation keys onto the SDK's 29-D layout (`safechem_core.layout`).

A mapping says, for each block of the layout, which source keys (in order) fill it::

    {"tcp_pose": ["robot0_eef_pos", "robot0_eef_quat[3,0,1,2]"],
     "gripper": ["robot0_gripper_qpos"],
     "object_pos": ["object[0:3]"]}

A source spec is a key, optionally followed by a column selection: ``[i,j,...]`` (indices, in the
order given, e.g. robomimic's (x, y, z, w) quaternion to our (w, x, y, z)) or ``[a:b]`` (a
slice). Blocks the mapping leaves out are read from the key of the same name.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..layout import OBS_BLOCKS

_SPEC_RE = re.compile(r"^(?P<key>[^\[\]]+?)(?:\[(?P<sel>[^\[\]]*)\])?$")
_BLOCK_WIDTH = dict(OBS_BLOCKS)


@dataclass(frozen=True)
class SourceColumns:
    """One source key and the columns taken from it (None: all of them, in order)."""

    key: str
    columns: tuple[int, ...] | slice | None = None

    def take(self, array: np.ndarray) -> np.ndarray:
        """`(T, width)` the selected columns of a `(T, ...)` dataset (flattened per step)."""
        flat = np.asarray(array).reshape(array.shape[0], -1)
        if self.columns is None:
            return flat
        if isinstance(self.columns, slice):
            return flat[:, self.columns]
        return flat[:, list(self.columns)]

    def width(self, source_width: int) -> int:
        """How many columns this spec takes from a source of `source_width` columns."""
        if self.columns is None:
            return source_width
        if isinstance(self.columns, slice):
            return len(range(*self.columns.indices(source_width)))
        return len(self.columns)


def parse_source(spec: str) -> SourceColumns:
    """Parse ``"key"``, ``"key[3,0,1,2]"`` or ``"key[0:3]"``; a `ConfigError` names a bad one."""
    match = _SPEC_RE.match(spec.strip()) if isinstance(spec, str) else None
    if match is None:
        raise ConfigError(
            f"obs_keys: source {spec!r} is not 'key', 'key[i,j,...]' or 'key[a:b]'. "
            "Fix: e.g. 'robot0_eef_quat[3,0,1,2]'."
        )
    key, sel = match.group("key").strip(), match.group("sel")
    if sel is None:
        return SourceColumns(key)
    try:
        if ":" in sel:
            parts = [p.strip() for p in sel.split(":")]
            if len(parts) != 2:
                raise ValueError(sel)
            start = int(parts[0]) if parts[0] else None
            stop = int(parts[1]) if parts[1] else None
            return SourceColumns(key, slice(start, stop))
        cols = tuple(int(p) for p in sel.split(",") if p.strip())
    except ValueError:
        raise ConfigError(
            f"obs_keys: column selection [{sel}] of {key!r} is not integers 'i,j,...' or a "
            "slice 'a:b'. Fix: e.g. 'robot0_eef_quat[3,0,1,2]'."
        ) from None
    if not cols:
        raise ConfigError(f"obs_keys: {spec!r} selects no columns. Fix: name at least one index.")
    return SourceColumns(key, cols)


def resolve_obs_keys(
    mapping: Mapping[str, str | Sequence[str]] | None,
) -> dict[str, tuple[SourceColumns, ...]]:
    """Every layout block -> its parsed source specs (identity for blocks not in `mapping`)."""
    mapping = dict(mapping or {})
    unknown = sorted(set(mapping) - set(_BLOCK_WIDTH))
    if unknown:
        raise ConfigError(
            f"obs_keys: unknown target block(s) {unknown}. Fix: use the layout's blocks "
            f"{[name for name, _ in OBS_BLOCKS]}."
        )
    out: dict[str, tuple[SourceColumns, ...]] = {}
    for block, _ in OBS_BLOCKS:
        raw = mapping.get(block, block)
        specs = [raw] if isinstance(raw, str) else list(raw)
        if not specs:
            raise ConfigError(f"obs_keys: block {block!r} maps to no keys. Fix: name its keys.")
        out[block] = tuple(parse_source(s) for s in specs)
    return out


def block_width(block: str) -> int:
    """The width of one layout block (e.g. 7 for ``tcp_pose``)."""
    return _BLOCK_WIDTH[block]
