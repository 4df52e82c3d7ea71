"""`safechem-shield train`: train a BC-RNN ensemble on a robomimic-layout dataset.

    safechem-shield train --dataset demos.hdf5 --preset quick --members 5 --out ensemble.pt

Settings come from the preset, then a JSON or YAML config file (`--config`), then the flags;
any field of `BcRnnTrainConfig` can be set with `--set FIELD=VALUE` (dotted for nested fields,
VALUE parsed as JSON when it can be), applied last.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from ..ensemble.config import PRESETS, train_config
from ..errors import ConfigError
from .common import add_json_flag, add_progress_flags, emit_json, show_progress
from .config_flags import apply_sets, read_config_file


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
    p.add_argument("--members", type=int, default=None, help="ensemble size M (the preset's)")
    p.add_argument("--epochs", type=int, default=None, help="training epochs (the preset's)")
    p.add_argument("--seed", type=int, default=None, help="base seed (the preset's)")
    p.add_argument(
        "--device", default=None, help="'auto', 'cpu', 'cuda', 'cuda:1' (the preset's: auto)"
    )
    p.add_argument(
        "--strategy",
        default=None,
        choices=["auto", "sequential", "grouped", "processes"],
        help="how members are trained (the preset's: auto, from the benchmark)",
    )
    p.add_argument(
        "--obs-keys",
        default=None,
        help="JSON mapping of layout blocks to dataset keys, or @FILE.json, e.g. "
        '\'{"tcp_pose": ["robot0_eef_pos", "robot0_eef_quat[3,0,1,2]"]}\'',
    )
    p.add_argument(
        "--config",
        type=Path,
        default=None,
        help="JSON or YAML file of BcRnnTrainConfig fields (over the preset)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=None,
        metavar="KEY=VALUE",
        help="override any config field by its dotted path (repeatable, applied last), e.g. "
        "--set hidden_dim=128",
    )
    add_progress_flags(p)
    add_json_flag(p, "the checkpoint written and each member's final losses")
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
        fields.update(read_config_file(args.config))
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
    apply_sets(
        fields, args.set, example="--set hidden_dim=128"
    )  # last: --set wins over the file and the flags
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
            ".hdf5 file (safechem-shield collect-demos writes one)."
        )
    require("torch", "torch")
    from ..ensemble.train import train_ensemble

    result = train_ensemble(args.dataset, config, args.out, progress=show_progress(args))
    if args.json:
        emit_json({
            "checkpoint": str(result.checkpoint), "content_hash": result.content_hash,
            "strategy": result.strategy, "device": str(result.device),
            "seconds": result.seconds, "log_dir": str(result.log_dir),
            "members": [
                {"train_nll": row.get("train_nll"), "valid_nll": row.get("valid_nll")}
                for row in result.final()
            ],
        })  # fmt: skip
        return 0
    print(f"wrote {result.checkpoint} (content hash {result.content_hash})")
    print(f"strategy {result.strategy} on {result.device}, {result.seconds:.1f} s")
    for m, row in enumerate(result.final()):
        valid = row.get("valid_nll")
        shown = "n/a" if valid is None else f"{valid:.4f}"
        print(f"  member {m:2d}: train nll {row['train_nll']:.4f}  valid nll {shown}")
    print(f"logs in {result.log_dir}")
    return 0
