"""`safechem-shield bridge-listen`: the reference receiver of the robot bridge, on a terminal."""

from __future__ import annotations

import argparse
import json
import signal
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any, TextIO

from ..errors import ConfigError
from ..schemas import validate_model

if TYPE_CHECKING:
    from ..bridge import Verdict


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "bridge-listen",
        help="receive bridge packets over UDP and print what a robot would apply",
        description=(
            "Bind a UDP port and run the reference receiver of spec/BRIDGE.md: print every "
            "applied target, every dropped datagram, every hold with its start and end, then "
            "the final counters (also on Ctrl-C and SIGTERM). With --key it demands "
            "authenticated version 2 packets."
        ),
    )
    p.add_argument(
        "--host", default=None, help="local address to bind (config: host, default: 127.0.0.1)"
    )
    p.add_argument(
        "--port", type=int, default=None, help="UDP port, 0 binds any free port (config: port)"
    )
    p.add_argument(
        "--timeout",
        type=float,
        default=None,
        help="seconds without a valid packet before holding the last safe targets (config: "
        "timeout_s, default: 0.1)",
    )
    p.add_argument("--duration", type=float, default=None, help="listen this many seconds")
    p.add_argument(
        "--key",
        default=None,
        metavar="FILE",
        help="shared HMAC-SHA256 key file (hex, 32+ bytes): accept only authenticated "
        "version 2 packets",
    )
    p.add_argument(
        "--allow-v1",
        action="store_true",
        default=None,
        help="with --key: accept unauthenticated version 1 packets too (migration only)",
    )
    p.add_argument(
        "--config", default=None, help="JSON or YAML file of BridgeConfig fields (port, host, ...)"
    )
    p.add_argument(
        "--set",
        action="append",
        default=None,
        metavar="KEY=VALUE",
        help="override a BridgeConfig field (repeatable, applied last), e.g. timeout_s=0.2",
    )
    p.add_argument("--json", action="store_true", help="one JSON object per line")
    p.add_argument(
        "--quiet", action="store_true", help="no line per applied packet (status and drops only)"
    )
    p.set_defaults(func=run)


class _Terminated(Exception):
    """SIGTERM arrived: stop listening and print the final counters."""


@contextmanager
def _sigterm_stops() -> Iterator[None]:
    def stop(signum: int, frame: Any) -> None:
        raise _Terminated()

    try:
        previous = signal.signal(signal.SIGTERM, stop)
    except ValueError:  # not the main thread (an embedding host): leave signals alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _config(args: argparse.Namespace) -> Any:
    """The validated `BridgeConfig` of the options, and the options' own rules."""
    from ..bridge import BridgeConfig
    from .config_flags import apply_sets, read_config_file

    data: dict[str, Any] = read_config_file(args.config) if args.config else {}
    flags = {
        "host": args.host,
        "port": args.port,
        "timeout_s": args.timeout,
        "key_file": args.key,
        "allow_v1": args.allow_v1,
    }
    data.update({k: v for k, v in flags.items() if v is not None})
    apply_sets(data, args.set, example="--set timeout_s=0.2")
    if data.get("port") is None:
        raise ConfigError(
            "bridge-listen needs a UDP port. Fix: --port PORT (0 binds any free port), or "
            "'port' in the --config file."
        )
    config = validate_model(BridgeConfig, data, source="bridge-listen options")
    if args.duration is not None and not args.duration > 0:
        raise ConfigError(f"--duration {args.duration} must be > 0 s (or omitted: until Ctrl-C)")
    if config.allow_v1 and config.key_file is None:
        raise ConfigError("--allow-v1 needs --key FILE (without a key only version 1 is read)")
    return config


def _warn_exposure(out: TextIO, as_json: bool, config: Any) -> None:
    """A key file others can read; a socket bound to every interface."""
    from ..bridge import all_interfaces
    from ..bridge.wire import key_file_is_private

    if config.key_file and not key_file_is_private(config.key_file):
        _warn(
            out,
            as_json,
            f"key file {config.key_file} is readable by group or others; chmod 600 it",
        )
    if all_interfaces(config.host):
        _warn(
            out,
            as_json,
            f"listening on all interfaces ({config.host}): anyone who can reach this port can "
            "send packets; bind the robot network's interface (spec/BRIDGE.md section 8)",
        )


def run(args: argparse.Namespace) -> int:
    from ..bridge import BridgeReceiver, load_key

    config = _config(args)
    key = load_key(config.key_file) if config.key_file else None
    out = sys.stdout
    _warn_exposure(out, args.json, config)

    receiver = BridgeReceiver(
        config.host, config.port, config.timeout_s, key=key, allow_v1=config.allow_v1
    )
    with receiver, _sigterm_stops():
        host, port = receiver.address
        auth = (
            "authenticated v2 only"
            if key and not config.allow_v1
            else ("v2 and unauthenticated v1" if key else "unauthenticated v1")
        )
        _emit(
            out,
            args.json,
            {
                "event": "listening",
                "host": host,
                "port": port,
                "timeout_s": config.timeout_s,
                "auth": auth,
            },
            f"listening on {host}:{port} (hold after {config.timeout_s * 1e3:.0f} ms)",
        )
        _emit(out, args.json, {"event": "waiting"}, receiver.status().message)

        def show(v: Verdict) -> None:
            if v.applied and args.quiet and v.resumed_after_s is None and not v.rate_limited:
                return
            if v.applied and v.resumed_after_s is not None and v.hold_start_s is not None:
                _emit(out, args.json, _hold_end_record(v), _hold_end_line(v))
            _emit(out, args.json, _verdict_record(v), _verdict_line(v))

        stopped_by = "duration"
        try:
            receiver.run(args.duration, on_verdict=show)
        except KeyboardInterrupt:
            stopped_by = "SIGINT"
        except _Terminated:
            stopped_by = "SIGTERM"
        for v in receiver.core.take_events():
            show(v)
        counters = receiver.counters()
        status = receiver.status()
    _report_exit(out, args.json, stopped_by, status, counters)
    return 0


def _report_exit(out: TextIO, as_json: bool, stopped_by: str, status: Any, counters: Any) -> None:
    """The receiver's last state and its counters, as the final two lines (or records)."""
    _emit(
        out,
        as_json,
        {
            "event": "status",
            "state": status.state,
            "message": status.message,
            "stopped_by": stopped_by,
        },
        ("at exit: " if stopped_by == "duration" else f"at exit ({stopped_by}): ") + status.message,
    )
    record = {"event": "counters", **counters.model_dump(), "dropped": counters.dropped()}
    drops = " ".join(f"{k}={n}" for k, n in counters.drops().items())
    _emit(
        out,
        as_json,
        record,
        f"counters: received={counters.received} applied={counters.applied} "
        f"dropped={counters.dropped()} ({drops}) holds={counters.holds} "
        f"resumes={counters.resumes} session_changes={counters.session_changes} "
        f"rate_limited={counters.rate_limited}",
    )


def _warn(out: TextIO, as_json: bool, message: str) -> None:
    _emit(out, as_json, {"event": "warning", "message": message}, f"warning: {message}")
    print(f"warning: {message}", file=sys.stderr)


def _hold_end_record(v: Verdict) -> dict[str, Any]:
    assert v.hold_start_s is not None
    return {
        "event": "hold_end",
        "t_s": round(v.now_s, 6),
        "hold_start_s": round(v.hold_start_s, 6),
        "hold_end_s": round(v.now_s, 6),
        "duration_s": round(v.now_s - v.hold_start_s, 6),
    }


def _hold_end_line(v: Verdict) -> str:
    assert v.hold_start_s is not None
    return (
        f"hold ended: from t={v.hold_start_s:.3f} s to t={v.now_s:.3f} s "
        f"({(v.now_s - v.hold_start_s) * 1e3:.0f} ms)"
    )


def _verdict_record(v: Verdict) -> dict[str, Any]:
    record: dict[str, Any] = {"event": v.kind, "t_s": round(v.now_s, 6), "message": v.message}
    p = v.packet
    if p is not None:
        record.update(
            session_id=p.session_id,
            seq=p.sequence,
            source=p.source.label,
            joint_targets=list(p.joint_targets),
            gripper_width_m=p.gripper_width_m,
        )
    if v.resumed_after_s is not None:
        record["resumed_after_s"] = v.resumed_after_s
    if v.hold_start_s is not None:
        record["hold_start_s"] = round(v.hold_start_s, 6)
    if v.targets is not None:
        record["applied_targets"] = list(v.targets)
        record["rate_limited"] = v.rate_limited
    return record


def _verdict_line(v: Verdict) -> str:
    p = v.packet
    if v.applied and p is not None:
        q = " ".join(f"{x:+.4f}" for x in p.joint_targets)
        line = (
            f"applied seq={p.sequence} session={p.session_id:#010x} source={p.source.label} "
            f"q=[{q}] rad gripper={p.gripper_width_m:.4f} m"
        )
        if v.rate_limited and v.targets is not None:
            line += " rate-limited to [" + " ".join(f"{x:+.4f}" for x in v.targets) + "]"
        if v.resumed_after_s is not None:
            line += f"  (resume: after {v.resumed_after_s * 1e3:.0f} ms)"
        return line
    if v.kind == "hold" and v.hold_start_s is not None:
        return f"{v.message} [hold started t={v.hold_start_s:.3f} s]"
    return v.message


def _emit(out: TextIO, as_json: bool, record: dict[str, Any], line: str) -> None:
    out.write((json.dumps(record) if as_json else line) + "\n")
    out.flush()
