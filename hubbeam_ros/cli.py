"""``hubbeam``: the command line over the layers (thin: parse, call, print)."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Sequence

__all__ = ["main"]


def _cmd_model(args: argparse.Namespace) -> int:
    from .rig import load_rig, mode_table

    doc = mode_table(load_rig(args.rig), args.modes)
    if args.json:
        print(json.dumps(doc, indent=2))
        return 0
    print(f"hub-beam model, {args.modes} modes per beam; total hub inertia {doc['hub_inertia_total']:.4f} kg m^2")
    titles = {
        "hub_free": "hub free",
        "hub_spring": f"hub on its presliding spring (k_p = {doc['presliding_stiffness']:.0f} N m/rad)",
        "hub_clamped": "hub clamped",
    }
    for key, title in titles.items():
        print(f"\n{title}:")
        print(f"  {'Hz':>9} {'zeta':>7}  turns hub  controllable  observable by")
        for m in doc[key]:
            obs = ", ".join(k for k, v in m["observable"].items() if v) or "-"
            print(
                f"  {m['hz']:9.4f} {m['damping_ratio']:7.4f}  {'yes' if m['turns_hub'] else 'no':>9}"
                f"  {'yes' if m['controllable'] else 'no':>12}  {obs}"
            )
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hubbeam", description="Hub-beam pointing rig: model, simulation, diagnosis.")
    sub = p.add_subparsers(dest="command", required=True)
    m = sub.add_parser("model", help="print the model's modes (hub free, on its spring, clamped)")
    m.add_argument("--json", action="store_true", help="print the JSON document")
    m.add_argument("--modes", type=int, default=2, help="cantilever modes per beam (default 2, the nominal model)")
    m.add_argument("--rig", default=None, help="rig YAML (default config/rig.yaml)")
    m.set_defaults(func=_cmd_model)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # typed project errors carry their own advice
        from .rig.params import RigConfigError

        if isinstance(e, (RigConfigError, FileNotFoundError, ValueError)):
            print(f"hubbeam {args.command}: error: {e}", file=sys.stderr)
            return 2
        raise


if __name__ == "__main__":
    sys.exit(main())
