"""`safechem-shield train`: train a BC-RNN ensemble on a robomimic-layout dataset.

    safechem-shield train --dataset demos.hdf5 --preset quick --members 5 --out ensemble.pt

Settings come from the preset, then a JSON config file (`--config`), then the flags; any field
of `BcRnnTrainConfig` can be set with `--set FIELD=VALUE` (VALUE parsed as JSON when it can be).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from ..ensemble.config import PRESETS, train_config
from ..errors import ConfigError


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "train",
        help="train a BC-RNN ensemble on a robomimic-layout HDF5 dataset",
        description="Train M BC-RNN-GMM members (each on its own random subset of the demos) "
        "and write one checkpoint with every member, the normalisation and the dataset's "
        "identity; training logs go to <out stem>.logs/ beside it.",
    )
    p.add_argument("--dataset", required=True, type=Path, help="robomimic-layout .hdf5 file")
    p.add_argument("--out", required=True, type=Path, help="checkpoint to write (.pt)")
    p.add_argument("--preset", default="quick", choices=sorted(PRESETS), help="starting point")
    p.add_argument("--members", type=int, default=None, help="ensemble size M")
    p.add_argument("--epochs", type=int, default=None, help="training epochs")
    p.add_argument("--seed", type=int, default=None, help="base seed")
    p.add_argument("--device", default=None, help="'auto' (default), 'cpu', 'cuda', 'cuda:1'")
    p.add_argument(
        "--strategy",
        default=None,
        choices=["auto", "sequential", "grouped", "processes"],
        help="how members are trained (default: auto, from the benchmark)",
    )
    p.add_argument(
        "--obs-keys",
        default=None,
        help="JSON mapping of layout blocks to dataset keys, or @FILE.json, e.g. "
        '\'{"tcp_pose": ["robot0_eef_pos", "robot0_eef_quat[3,0,1,2]"]}\'',
    )
    p.add_argument("--config", type=Path, default=None, help="JSON file of config fields")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override any config field (repeatable), e.g. --set hidden_dim=128",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _read_json_arg(value: str, what: str) -> Any:
    text = value
    if value.startswith("@"):
        path = Path(value[1:])
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise ConfigError(f"{what}: cannot read {path} ({exc}). Fix: check the path.") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(
            f"{what}: not valid JSON ({exc.msg} at column {exc.colno}): {text[:80]!r}. Fix: quote "
            "keys and strings with double quotes."
        ) from None


def build_config(args: argparse.Namespace) -> Any:
    """The validated `BcRnnTrainConfig` from preset, config file, flags and --set."""
    fields: dict[str, Any] = {}
    if args.config is not None:
        data = _read_json_arg(f"@{args.config}", "--config")
        if not isinstance(data, dict):
            raise ConfigError(f"--config {args.config}: expected a JSON object of fields.")
        fields.update(data)
    for item in args.overrides:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set {item!r}: expected FIELD=VALUE, e.g. --set hidden_dim=128")
        try:
            fields[key.strip()] = json.loads(raw)
        except json.JSONDecodeError:
            fields[key.strip()] = raw
    flags = {
        "n_members": args.members,
        "epochs": args.epochs,
        "seed": args.seed,
        "device": args.device,
        "strategy": args.strategy,
    }
    fields.update({k: v for k, v in flags.items() if v is not None})
    if args.obs_keys is not None:
        fields["obs_keys"] = _read_json_arg(args.obs_keys, "--obs-keys")
    return train_config(args.preset, **fields)


def run(args: argparse.Namespace) -> int:
    config = build_config(args)
    from ..atomic import check_output_file, check_writable_dir
    from ..errors import require

    # before any training: never the dataset, a regular file, a writable place (logs too)
    out = check_output_file(args.out, inputs=[args.dataset])
    check_writable_dir(out.parent / f"{out.stem}.logs", option="--out (its logs directory)")
    if not Path(args.dataset).is_file():
        raise ConfigError(
            f"--dataset {str(args.dataset)!r} is not a file. Fix: pass a robomimic-layout "
            ".hdf5 file (safechem-shield demos writes one)."
        )
    require("torch", "torch")
    from ..ensemble.train import train_ensemble

    result = train_ensemble(args.dataset, config, args.out, progress=not args.no_progress)
    print(f"wrote {result.checkpoint} (content hash {result.content_hash})")
    print(f"strategy {result.strategy} on {result.device}, {result.seconds:.1f} s")
    for m, row in enumerate(result.final()):
        valid = row.get("valid_nll")
        shown = "n/a" if valid is None else f"{valid:.4f}"
        print(f"  member {m:2d}: train nll {row['train_nll']:.4f}  valid nll {shown}")
    print(f"logs in {result.log_dir}")
    return 0
