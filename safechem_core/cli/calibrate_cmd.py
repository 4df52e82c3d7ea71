"""`safechem-shield calibrate ROLLOUTS`: saved variances + outcomes -> a thresholds JSON."""

from __future__ import annotations

import argparse
from typing import Any

from ..errors import CalibrationError, ConfigError
from ..layout import MONITORED_COMPONENTS


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "calibrate",
        help="KDE thresholds from saved per-step variances (.npz or HDF5)",
        description=(
            "Fit a Gaussian KDE (Scott's bandwidth) to the non-zero variances of the "
            "successful episodes and write theta per quantile and component as JSON. "
            "Input layouts: spec/CALIBRATION.md."
        ),
    )
    p.add_argument("rollouts", help=".npz (sigma2 + success [+ episode]) or HDF5 (data/<ep>/)")
    p.add_argument("--out", default="thresholds.json", help="output JSON (written atomically)")
    p.add_argument("--quantiles", default="0.9,0.95,0.99", help="comma-separated, increasing")
    p.add_argument("--method", default="exact", help="exact | binned")
    p.add_argument("--n-bins", type=int, default=4096, help="minimum grid size for binned")
    p.add_argument(
        "--components",
        default=None,
        help="comma-separated component indices (default: 0..6, or all if fewer than 7)",
    )
    p.add_argument("--checkpoint-hash", default=None, help="hash of the estimator checkpoint")
    from ..pipeline.cli_args import add_component_flags

    add_component_flags(p)  # --config, --set, --calibrator, --switcher (used with --grid)
    p.add_argument(
        "--grid",
        action="store_true",
        help="also the (window, n_peaks) grid search with lead times (safechem_core.pipeline): "
        "ROLLOUTS is a run directory (all its rollouts) or one pipeline rollouts .hdf5 (then "
        "the outputs go beside --out); exits 3 when some size could not be calibrated",
    )
    p.set_defaults(func=run)


def _grid_config(args: argparse.Namespace, base: Any) -> Any:
    """The pipeline config of `calibrate --grid`: the run's (or the defaults), then --config,
    the component flags and --set."""
    from ..pipeline.cli_args import config_from_args

    return config_from_args(args, base)


def _int_list(text: str, option: str) -> list[int]:
    try:
        return [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ConfigError(
            f"{option} {text!r} is not a comma-separated list of integers. Fix: e.g. "
            f"{option} 0,1,2,3,4,5,6"
        ) from None


def _float_list(text: str, option: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        values = []
    if not values:
        raise ConfigError(
            f"{option} {text!r} is not a comma-separated list of numbers. Fix: e.g. "
            f"{option} 0.9,0.95,0.99"
        )
    return values


def _run_grid(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ..atomic import check_output_file
    from ..pipeline.config import PipelineConfig
    from ..pipeline.run_dir import RunDir
    from ..pipeline.stages import calibrate_cli

    target = Path(args.rollouts)
    if target.is_dir():
        run = RunDir(target)
        with run.session(create=False):
            cfg = _grid_config(args, run.config())
            run.write_config(cfg, print)  # a changed config is kept beside, and said
            return calibrate_cli(args.rollouts, args.out, print, cfg=cfg)
    out = Path(args.out)
    out_dir = out.parent if out.suffix == ".json" else out
    for name in ("thresholds.json", "calibration.json", "grid.md", "grid.csv"):
        check_output_file(out_dir / name, inputs=[target])
    return calibrate_cli(args.rollouts, args.out, print, cfg=_grid_config(args, PipelineConfig()))


def run(args: argparse.Namespace) -> int:
    if args.grid:
        return _run_grid(args)
    pipeline_only = [
        f for f in ("config", "set", "switcher", "switcher_config") if getattr(args, f)
    ]
    if pipeline_only:
        flag = "--" + pipeline_only[0].replace("_", "-")
        raise ConfigError(
            f"{flag} sets the pipeline's grid search. Fix: add --grid (or drop {flag}); "
            "without --grid only the thresholds are computed (--calibrator chooses how)."
        )
    from ..atomic import check_output_file
    from ..calibration import KdeCalibrator
    from ..calibration.rollouts import load_rollout_variances
    from ..schemas import CalibratorConfig, Thresholds, validate_model

    quantiles = _float_list(args.quantiles, "--quantiles")
    cfg = validate_model(
        CalibratorConfig, {"method": args.method, "n_bins": args.n_bins}, source="calibrate"
    )
    check_output_file(args.out, inputs=[args.rollouts])  # before the work, never the input
    data = load_rollout_variances(args.rollouts)
    if args.components is None:
        components = list(MONITORED_COMPONENTS[: data.n_components])
    else:
        components = _int_list(args.components, "--components")
        if not components or len(set(components)) != len(components):
            raise ConfigError(
                f"--components {args.components!r} must list distinct indices. Fix: e.g. "
                "--components 0,1,2,3,4,5,6"
            )
    columns = data.columns(components)
    ck = args.checkpoint_hash
    if ck and data.checkpoint_hash and ck != data.checkpoint_hash:
        raise ConfigError(
            f"--checkpoint-hash {ck[:16]}... disagrees with {data.path}'s checkpoint_hash "
            f"{data.checkpoint_hash[:16]}...; thresholds would be bound to the wrong ensemble. "
            "Fix: drop --checkpoint-hash or calibrate on rollouts of that checkpoint."
        )
    ck = ck or data.checkpoint_hash
    calibrator: Any = KdeCalibrator.from_config(cfg)
    if args.calibrator:  # a registered calibrator with its own config (--method is the KDE's)
        from ..pipeline.cli_args import json_arg
        from ..plugins import get_host

        conf = (
            json_arg(args.calibrator_config, "--calibrator-config")
            if args.calibrator_config
            else {}
        )
        calibrator = get_host().create("calibrator", args.calibrator, **conf)
    try:
        rec = calibrator.calibrate(
            columns, tuple(quantiles), checkpoint_hash=ck, components=components
        )
    except CalibrationError as exc:
        raise CalibrationError(
            f"{data.path}: {exc} ({data.n_success} successful of {data.n_episodes} episodes)"
        ) from None
    # the structured identity and the samples' range travel with theta (validated again)
    rec = validate_model(
        Thresholds,
        {
            **rec.model_dump(mode="json"),
            "estimator": data.estimator.model_dump(mode="json") if data.estimator else None,
            "sample_range": data.sample_range(components),
        },
        source=f"thresholds from {data.path}",
    )
    if ck is None:
        print(
            "warning: the rollouts name no estimator and --checkpoint-hash was not given; a "
            "bound estimator will refuse these thresholds (Thresholds.allow_unbound overrides)"
        )
    rec.save(args.out)
    print(
        f"calibrated {len(components)} components on {data.n_success} successful of "
        f"{data.n_episodes} episodes ({rec.method}); checkpoint "
        f"{(ck or 'unknown')[:16]}"
    )
    header = ["component", "n", "bandwidth"] + [f"theta@{q:g}" for q in rec.quantiles]
    print("  ".join(f"{h:>12}" for h in header))
    for i, comp in enumerate(rec.components):
        bw = f"{rec.bandwidths[i]:.4g}" if rec.bandwidths is not None else "-"
        row = [str(comp), str(rec.n_samples[i]), bw]
        row += [f"{rec.theta[r][i]:.6g}" for r in range(len(rec.quantiles))]
        print("  ".join(f"{v:>12}" for v in row))
    print(f"wrote {args.out}")
    return 0
