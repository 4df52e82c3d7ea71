"""The ensemble checkpoint: one torch file holding every member, the normalisation, the config
and the dataset's identity, with a content hash (`spec/SPEC.md`, "Files on disk").

On disk it is a dict of primitives and tensors only, so `torch.load(weights_only=True)` reads it::

    {"format": "safechem/bc-rnn-ensemble", "format_version": 1,
     "config": "<BcRnnTrainConfig JSON>", "meta": "<JSON: dataset identity, shapes, logs>",
     "content_hash": "<sha256 hex>", "tensors": {"w0": (M, D+H, 4H), ..., "obs_mean": (D,), ...}}

The content hash covers the config, the metadata and every tensor's name, dtype, shape and
bytes; loading recomputes it, so a flipped byte is refused like a truncated file.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from ..atomic import atomic_path
from ..errors import CheckpointError, ConfigError
from ..schemas import validate_model
from .config import BcRnnTrainConfig
from .model import NetShape

FORMAT = "safechem/bc-rnn-ensemble"
FORMAT_VERSION = 1
NORM_KEYS = ("obs_mean", "obs_std", "act_mean", "act_std")


@dataclass(frozen=True)
class EnsembleCheckpoint:
    """A trained ensemble in memory.

    Attributes:
        config: the training config (architecture included).
        tensors: stacked member weights (`safechem_core.ensemble.model`) and the normalisation
            ``obs_mean``/``obs_std`` `(D,)`, ``act_mean``/``act_std`` `(A,)`, float32, CPU;
            ``act_vel_gain`` `(7,)` for ``action_frame="joint_delta_vel"``. `D` is the width
            of the config's ``features`` (`safechem_core.ensemble.features`).
        meta: JSON-able metadata: ``obs_dim``, ``action_dim``, ``n_members``, ``dataset``
            (``path``, ``sha256``, ``n_demos``), per-member subsets and final losses;
            ``raw_obs_dim`` the observation width before the features (absent in older
            files: then ``obs_dim``).
    """

    config: BcRnnTrainConfig
    tensors: dict[str, torch.Tensor]
    meta: dict[str, Any]

    @property
    def shape(self) -> NetShape:
        return NetShape(
            obs_dim=int(self.meta["obs_dim"]),
            action_dim=int(self.meta["action_dim"]),
            hidden_dim=self.config.hidden_dim,
            n_layers=self.config.n_layers,
            n_modes=self.config.n_modes,
        )

    @property
    def n_members(self) -> int:
        return int(self.meta["n_members"])

    @property
    def content_hash(self) -> str:
        return content_hash(_config_json(self.config), _meta_json(self.meta), self.tensors)

    def save(self, path: str | os.PathLike[str]) -> str:
        """Write atomically; return the content hash."""
        self.validate(Path(path))
        config_json, meta_json = _config_json(self.config), _meta_json(self.meta)
        digest = content_hash(config_json, meta_json, self.tensors)
        payload = {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "config": config_json,
            "meta": meta_json,
            "content_hash": digest,
            "tensors": {k: v.detach().cpu().contiguous() for k, v in self.tensors.items()},
        }
        with atomic_path(path) as tmp:
            torch.save(payload, tmp)
        return digest

    def validate(self, path: Path) -> None:
        """Raise `CheckpointError` unless every tensor has the shape the config implies."""
        expected = self.shape.stacked_shapes(self.n_members)
        d, a = self.shape.obs_dim, self.shape.action_dim
        expected.update({"obs_mean": (d,), "obs_std": (d,), "act_mean": (a,), "act_std": (a,)})
        if self.config.action_frame == "joint_delta_vel":
            expected["act_vel_gain"] = (7,)  # data.velocity_gain, fitted on the train demos
        missing = sorted(set(expected) - set(self.tensors))
        extra = sorted(set(self.tensors) - set(expected))
        if missing or extra:
            raise CheckpointError(
                f"{path}: tensors do not match a {self.n_members}-member ensemble of this "
                f"config (missing {missing}, unexpected {extra}). Fix: use a checkpoint written "
                "by `safechem-shield train`."
            )
        for name, shape in expected.items():
            got = tuple(self.tensors[name].shape)
            if got != shape:
                raise CheckpointError(
                    f"{path}: tensor {name!r} has shape {got}, but the checkpoint's config "
                    f"(hidden {self.config.hidden_dim}, {self.config.n_layers} layers, "
                    f"{self.config.n_modes} modes, {self.n_members} members) needs {shape}. "
                    "Fix: the file mixes two ensembles; retrain or restore it."
                )
        for name in expected:
            _check_values(path, name, self.tensors[name])


def _check_values(path: Path, name: str, tensor: torch.Tensor) -> None:
    """Refuse a tensor that is not float32 or holds NaN / inf (why: training on bad data
    diverges silently, and NaN weights make every action NaN, the backup's job for good)."""
    if tensor.dtype != torch.float32:
        raise CheckpointError(
            f"{path}: tensor {name!r} has dtype {tensor.dtype}, expected torch.float32. Fix: "
            "use a checkpoint written by `safechem-shield train` (cast it with .float())."
        )
    bad = ~torch.isfinite(tensor)
    if bool(bad.any()):
        where = tuple(int(i) for i in torch.nonzero(bad)[0])
        raise CheckpointError(
            f"{path}: tensor {name!r} holds {int(bad.sum())} NaN/inf values (first at index "
            f"{where}: {float(tensor[where])}). Fix: retrain; check the dataset for NaN/inf and "
            "the learning rate for divergence."
        )


def _config_json(config: BcRnnTrainConfig) -> str:
    return json.dumps(config.model_dump(mode="json"), sort_keys=True)


def _meta_json(meta: dict[str, Any]) -> str:
    return json.dumps(meta, sort_keys=True)


def content_hash(config_json: str, meta_json: str, tensors: dict[str, torch.Tensor]) -> str:
    """sha256 hex over the format, config, metadata and every tensor (name, dtype, shape,
    bytes)."""
    digest = hashlib.sha256()
    for part in (FORMAT, str(FORMAT_VERSION), config_json, meta_json):
        digest.update(part.encode())
        digest.update(b"\0")
    for name in sorted(tensors):
        t = tensors[name].detach().cpu().contiguous()
        digest.update(f"{name}|{t.dtype}|{tuple(t.shape)}".encode())
        digest.update(t.numpy().tobytes())
    return digest.hexdigest()


def load_checkpoint(path: str | os.PathLike[str]) -> tuple[EnsembleCheckpoint, str]:
    """Read and verify a checkpoint; return it and its content hash.

    Raises:
        CheckpointError: the file is missing, truncated, corrupted, not a torch file, a torch
            file of something else, or its tensors disagree with its config or its hash.
    """
    p = Path(path)
    if not p.is_file():
        raise CheckpointError(
            f"{p}: checkpoint not found. Fix: check the path (train one "
            "with `safechem-shield train`)."
        )
    try:
        payload = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as exc:  # the unpickler may raise anything on arbitrary bytes
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(
            f"{p}: cannot be read as a torch checkpoint with weights_only=True "
            f"({type(exc).__name__}: {first[:200]}). The file is truncated, corrupted or not a "
            "safechem ensemble checkpoint. Fix: re-copy it or retrain with "
            "`safechem-shield train`."
        ) from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        keys = sorted(map(str, payload))[:8] if isinstance(payload, dict) else type(payload)
        raise CheckpointError(
            f"{p}: a torch file but not a {FORMAT} checkpoint (top-level keys: {keys}). Fix: "
            "pass the .pt file written by `safechem-shield train`."
        )
    version = payload.get("format_version")
    if version != FORMAT_VERSION:
        raise CheckpointError(
            f"{p}: checkpoint format_version {version!r} is not supported (this SDK reads "
            f"{FORMAT_VERSION}). Fix: retrain with this version or upgrade safechem-shield."
        )
    config_json, meta_json, tensors = (
        payload.get("config"),
        payload.get("meta"),
        payload.get("tensors"),
    )
    if not (
        isinstance(config_json, str)
        and isinstance(meta_json, str)
        and isinstance(tensors, dict)
        and all(isinstance(v, torch.Tensor) for v in tensors.values())
    ):
        raise CheckpointError(
            f"{p}: the checkpoint's config/meta/tensors entries are malformed. Fix: retrain."
        )
    digest = content_hash(config_json, meta_json, tensors)
    if digest != payload.get("content_hash"):
        raise CheckpointError(
            f"{p}: content hash mismatch (stored {str(payload.get('content_hash'))[:16]}..., "
            f"computed {digest[:16]}...): the file was modified or corrupted after it was "
            "written. Fix: restore it from a good copy or retrain."
        )
    try:
        config = validate_model(BcRnnTrainConfig, json.loads(config_json), source=f"{p} config")
        meta = json.loads(meta_json)
    except (ConfigError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"{p}: the stored config is not valid here: {exc}") from None
    ckpt = EnsembleCheckpoint(config=config, tensors=dict(tensors), meta=meta)
    for key in ("obs_dim", "action_dim", "n_members"):
        if not isinstance(meta.get(key), int):
            raise CheckpointError(f"{p}: metadata lacks integer {key!r}. Fix: retrain.")
    ckpt.validate(p)
    return ckpt, digest
