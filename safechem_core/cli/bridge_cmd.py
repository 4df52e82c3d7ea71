"""`safechem-shield bridge-listen`: the reference receiver of the robot bridge, on a terminal."""

from __future__ import annotations

import argparse
import json
import sys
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
            "applied target, every dropped datagram and the hold status, then the final "
            "counters. Stop with --duration or Ctrl-C."
        ),
    )
    p.add_argument("--host", default="127.0.0.1", help="local address to bind (127.0.0.1)")
    p.add_argument("--port", type=int, required=True, help="UDP port; 0 binds any free port")
    p.add_argument(
        "--timeout",
        type=float,
        default=0.1,
        help="seconds without a valid packet before holding the last safe targets (0.1)",
    )
    p.add_argument("--duration", type=float, default=None, help="listen this many seconds")
    p.add_argument("--json", action="store_true", help="one JSON object per line")
    p.add_argument(
        "--quiet", action="store_true", help="no line per applied packet (status and drops only)"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..bridge import BridgeConfig, BridgeReceiver

    config = validate_model(
        BridgeConfig,
        {"host": args.host, "port": args.port, "timeout_s": args.timeout},
        source="bridge-listen options",
    )
    if args.duration is not None and not args.duration > 0:
        raise ConfigError(f"--duration {args.duration} must be > 0 s (or omitted: until Ctrl-C)")
    out = sys.stdout

    with BridgeReceiver(config.host, config.port, config.timeout_s) as receiver:
        host, port = receiver.address
        _emit(
            out,
            args.json,
            {"event": "listening", "host": host, "port": port, "timeout_s": config.timeout_s},
            f"listening on {host}:{port} (hold after {config.timeout_s * 1e3:.0f} ms)",
        )
        _emit(out, args.json, {"event": "waiting"}, receiver.status().message)

        def show(v: Verdict) -> None:
            if v.applied and args.quiet and v.resumed_after_s is None:
                return
            _emit(out, args.json, _verdict_record(v), _verdict_line(v))

        try:
            counters = receiver.run(args.duration, on_verdict=show)
        except KeyboardInterrupt:
            counters = receiver.counters()
        status = receiver.status()
    _emit(
        out,
        args.json,
        {"event": "status", "state": status.state, "message": status.message},
        f"at exit: {status.message}",
    )
    record = {"event": "counters", **counters.model_dump(), "dropped": counters.dropped()}
    drops = " ".join(f"{k}={n}" for k, n in counters.drops().items())
    _emit(
        out,
        args.json,
        record,
        f"counters: received={counters.received} applied={counters.applied} "
        f"dropped={counters.dropped()} ({drops}) holds={counters.holds} "
        f"resumes={counters.resumes} session_changes={counters.session_changes}",
    )
    return 0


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
    return record


def _verdict_line(v: Verdict) -> str:
    p = v.packet
    if v.applied and p is not None:
        q = " ".join(f"{x:+.4f}" for x in p.joint_targets)
        line = (
            f"applied seq={p.sequence} session={p.session_id:#010x} source={p.source.label} "
            f"q=[{q}] rad gripper={p.gripper_width_m:.4f} m"
        )
        if v.resumed_after_s is not None:
            line += f"  (resume: after {v.resumed_after_s * 1e3:.0f} ms)"
        return line
    return v.message


def _emit(out: TextIO, as_json: bool, record: dict[str, Any], line: str) -> None:
    out.write((json.dumps(record) if as_json else line) + "\n")
    out.flush()
