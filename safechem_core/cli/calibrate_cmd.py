"""`safechem-shield calibrate ROLLOUTS`: saved variances + outcomes -> a thresholds JSON."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Any

from ..errors import CalibrationError, ConfigError
from ..layout import MONITORED_COMPONENTS
from .exit_codes import EXIT_INCOMPLETE, EXIT_OK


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
    p.add_argument("--method", default="exact", help="KDE method: exact or binned")
    p.add_argument("--n-bins", type=int, default=4096, help="minimum grid size for binned")
    p.add_argument(
        "--components",
        default=None,
        help="comma-separated component indices (default: 0..6, or all if fewer than 7)",
    )
    p.add_argument(
        "--estimator-key",
        default=None,
        help="the estimator's identity key to bind the thresholds to (default: the one the "
        "rollouts record)",
    )
    from .common import add_alias, add_json_flag

    # renamed: the value is the estimator's identity key, not a bare checkpoint hash
    add_alias(p, "--checkpoint-hash", "--estimator-key", "estimator_key", help=argparse.SUPPRESS)
    from .config_flags import add_component_flags

    add_json_flag(p, "the thresholds written (with --grid: each size's calibration report)")
    add_component_flags(p)  # --config, --set, --calibrator, --switcher (used with --grid)
    p.add_argument(
        "--grid",
        action="store_true",
        help="also the (window, n_peaks) grid search with lead times (safechem_core.pipeline): "
        "ROLLOUTS is a run directory (all its rollouts) or one pipeline rollouts .hdf5 (then "
        "the outputs go beside --out); exits 3 when some size could not be calibrated",
    )
    p.set_defaults(func=run)


def _grid_config(args: argparse.Namespace, base: Any, in_run: bool = False) -> Any:
    """The pipeline config of `calibrate --grid`: the run's (or the defaults), then --config,
    the component flags and --set; in a run, what made its rollouts stays the run's."""
    from .config_flags import FIXED_AFTER_ROLLOUTS, config_from_args

    return config_from_args(args, base, keep=FIXED_AFTER_ROLLOUTS if in_run else ())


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


def calibrate_cli(
    target: str,
    out: str,
    say: Callable[[str], None] = print,
    cfg: Any = None,
    as_json: bool = False,
) -> int:
    """`calibrate --grid`: a run directory (every rollouts file) or one rollouts file.

    Returns 0, or 3 when some size of a run directory could not be calibrated (its reason is
    in ``calibration_error.txt``; the hybrid rows of that size will be reported ``n/c``)."""
    from pathlib import Path

    from ..pipeline.calibrate import calibrate_rollouts
    from ..pipeline.config import PipelineConfig
    from ..pipeline.run_dir import RunDir
    from ..pipeline.stages import stage_calibrate

    path = Path(target)
    missing = 0
    if path.is_dir():
        run = RunDir(path)
        cfg = cfg or run.config()
        reports = stage_calibrate(run, cfg, say)
        missing = len(cfg.simulators) * len(cfg.tasks) * len(cfg.calibration_sizes())
        missing -= len(reports)
    else:
        cfg = cfg or PipelineConfig()
        out_dir = Path(out).parent if Path(out).suffix == ".json" else Path(out)
        reports = [calibrate_rollouts(cfg, path, out_dir)]
        say(
            f"wrote {out_dir / 'thresholds.json'} (window={reports[0].window}, "
            f"n_peaks={reports[0].n_peaks}) and the grid in {out_dir}"
        )
    for rep in reports:
        say(
            (Path(target) / rep.thresholds).parent.joinpath("grid.md").read_text(encoding="utf-8")
            if path.is_dir()
            else ""
        )
    if as_json:
        from .common import emit_json

        emit_json({"target": str(path), "n_missing": missing,
                   "reports": [r.model_dump(mode="json") for r in reports]})  # fmt: skip
    if missing:
        say(
            f"{missing} (simulator, task, size) could not be calibrated: see their "
            "calibration_error.txt. Fix: more rollouts (successful ones are what the "
            "thresholds are fitted on), a better-trained ensemble, or nominal.source 'auto' "
            "with the demonstrations (spec/CALIBRATION.md, section 3.1)."
        )
        return EXIT_INCOMPLETE
    return EXIT_OK


def _run_grid(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ..atomic import check_output_file
    from ..pipeline.config import PipelineConfig
    from ..pipeline.run_dir import RunDir
    from .common import say_for

    say = say_for(args)
    target = Path(args.rollouts)
    if target.is_dir():
        run = RunDir(target)
        with run.session(create=False):
            cfg = _grid_config(args, run.config(), in_run=True)
            run.write_config(cfg, say)  # a changed config is kept beside, and said
            return calibrate_cli(args.rollouts, args.out, say, cfg=cfg, as_json=args.json)
    out = Path(args.out)
    out_dir = out.parent if out.suffix == ".json" else out
    for name in ("thresholds.json", "calibration.json", "grid.md", "grid.csv"):
        check_output_file(out_dir / name, inputs=[target])
    cfg = _grid_config(args, PipelineConfig())
    return calibrate_cli(args.rollouts, args.out, say, cfg=cfg, as_json=args.json)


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
    from ..calibration.rollouts import load_rollout_variances
    from ..schemas import CalibratorConfig, Thresholds, validate_model
    from .common import emit_json, say_for

    quantiles = _float_list(args.quantiles, "--quantiles")
    cfg = validate_model(
        CalibratorConfig, {"method": args.method, "n_bins": args.n_bins}, source="calibrate"
    )
    check_output_file(args.out, inputs=[args.rollouts])  # before the work, never the input
    data = load_rollout_variances(args.rollouts)
    components = _components(args.components, data.n_components)
    columns = data.columns(components)
    ck = args.estimator_key
    if ck and data.estimator_key and ck != data.estimator_key:
        raise ConfigError(
            f"--estimator-key {ck[:16]}... disagrees with {data.path}'s estimator_key "
            f"{data.estimator_key[:16]}...; thresholds would be bound to the wrong ensemble. "
            "Fix: drop --estimator-key or calibrate on rollouts of that estimator."
        )
    ck = ck or data.estimator_key
    calibrator = _calibrator(args, cfg)
    try:
        # the key positionally: a third-party calibrator may still call it checkpoint_hash
        rec = calibrator.calibrate(columns, tuple(quantiles), ck, components=components)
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
    say = say_for(args)
    if ck is None:
        say(
            "warning: the rollouts name no estimator and --estimator-key was not given; a "
            "bound estimator will refuse these thresholds (Thresholds.allow_unbound overrides)"
        )
    rec.save(args.out)
    if args.json:
        record = {"out": str(args.out), "n_success": data.n_success}
        record["n_episodes"] = data.n_episodes
        emit_json({**record, "thresholds": rec.model_dump(mode="json")})
        return 0
    print(
        f"calibrated {len(components)} components on {data.n_success} successful of "
        f"{data.n_episodes} episodes ({rec.method}); estimator "
        f"{(ck or 'unknown')[:16]}"
    )
    _print_thresholds(rec)
    print(f"wrote {args.out}")
    return 0


def _components(text: str | None, n_components: int) -> list[int]:
    """--components, or the monitored components the rollouts have."""
    if text is None:
        return list(MONITORED_COMPONENTS[:n_components])
    components = _int_list(text, "--components")
    if not components or len(set(components)) != len(components):
        raise ConfigError(
            f"--components {text!r} must list distinct indices. Fix: e.g. "
            "--components 0,1,2,3,4,5,6"
        )
    return components


def _calibrator(args: argparse.Namespace, cfg: Any) -> Any:
    """The KDE from --method / --n-bins, or a registered --calibrator with its own config."""
    from ..calibration import KdeCalibrator

    if not args.calibrator:
        return KdeCalibrator.from_config(cfg)
    from ..plugins import get_host
    from .config_flags import json_arg

    conf = json_arg(args.calibrator_config, "--calibrator-config") if args.calibrator_config else {}
    return get_host().create("calibrator", args.calibrator, **conf)


def _print_thresholds(rec: Any) -> None:
    """One row per component: samples, bandwidth and theta per quantile."""
    header = ["component", "n", "bandwidth"] + [f"theta@{q:g}" for q in rec.quantiles]
    print("  ".join(f"{h:>12}" for h in header))
    for i, comp in enumerate(rec.components):
        bw = f"{rec.bandwidths[i]:.4g}" if rec.bandwidths is not None else "-"
        row = [str(comp), str(rec.n_samples[i]), bw]
        row += [f"{rec.theta[r][i]:.6g}" for r in range(len(rec.quantiles))]
        print("  ".join(f"{v:>12}" for v in row))
